# WocaR-DQN (classic): the DQN preset with WocaR-DQN's losses (double-DQN, min(δ², |δ|), RADIAL's
# approach-1 loss with κ from 1 to 0.5 over the run, Q̲ every 10 batches, ρ 0.05). WocaR publishes
# no settings for this family: ε 0.05 in policy-input units (attacker set and loss) is this
# project's choice, as the other DQN baselines here.
version: 1
inherit: dqn-classic
defaults:
  wocar_eps: 0.05
  worst_eps: 0.05
