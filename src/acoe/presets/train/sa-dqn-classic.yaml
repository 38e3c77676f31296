# SA-DQN (classic): the DQN preset with SA-DQN's regularizer. SA-DQN publishes settings for Atari
# only; here ε 0.05 in policy-input units and κ 0.05 are this project's choice (no source), ramped
# over the middle of the run as SA-DQN's Atari schedule (from 0.25 of the run, over 2/3 of it).
version: 1
inherit: dqn-classic
defaults:
  sa_eps: 0.05
  kappa: 0.05
