# BCL (classic control: ours, for tests and CartPole-scale tables): RADIAL-DQN's classic preset on
# a curriculum of 3 phases to ε 0.05 (policy-input units, RADIAL-DQN's classic ε), 2 runs per
# phase, selection by PGD return over 5 held-out episodes, opportunistic skips at tolerance 0.9.
version: 1
inherit: radial-dqn-classic
defaults:
  bcl_eps: 0.05
  bcl_phases: 3
  bcl_runs: 2
  bcl_skip: opportunistic
  bcl_tolerance: 0.9
  bcl_attack: pgd
  bcl_episodes: 5
