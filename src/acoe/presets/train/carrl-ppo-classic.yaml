# CARRL on PPO (classic, ours: no source states how CARRL was applied to PPO-based tables): the plain PPO
# preset, acting at evaluation on the argmax of CROWN-IBP lower bounds of the categorical policy's
# logits over the defender's ball ε_rob (0.05 in policy-input units, this project's choice). At ε_rob 0 it is PPO.
version: 1
inherit: ppo-classic
defaults:
  carrl_eps: 0.05
  carrl_bound: crown-ibp
