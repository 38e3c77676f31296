# SA-DQN for Atari: the DQN preset plus SA-DQN's regularizer, from chenhongge/SA_DQN
# defaults.json and config/*_cov.json: ε 1/255 in [0, 1] pixels, hinge c 1, convex (CROWN-IBP
# mixed into IBP) solver, ε ramped from 1.5M to 5.5M of 6M frames on its "smoothed" curve (here as
# fractions of the run), κ 0.005 (Pong, Freeway), 0.02 (BankHeist),
# 0.01 (RoadRunner). SA-DQN's dueling network, PER, single-frame input and Adam ε are not mirrored.
version: 1
inherit: dqn-atari
defaults:
  solver: convex
  sa_eps: 0.00392156862745098
  hinge_c: 1.0
  sa_start: 0.25
  sa_length: 0.6666666666666666
  kappa: 0.005
envs:
  ALE/BankHeist-v5: {kappa: 0.02}
  ALE/RoadRunner-v5: {kappa: 0.01}
