# WocaR-PPO (classic, discrete actions: ours): the PPO preset with WocaR-PPO's Hopper settings (q_weight
# 0.8 linear, SGLD κ 0.1 over 0.75 of the run, Q̲ lr 4e-4, 10 × 32 Q̲ minibatches, τ 0.001). WocaR
# defines no discrete PPO: the attacker set is the actions not dominated under IBP bounds of the
# logits (as WocaR-DQN's mask). ε 0.075 in policy-input units is this project's choice.
version: 1
inherit: ppo-classic
defaults:
  sa_eps: 0.075
  worst_eps: 0.075
