# WocaR-PPO for MuJoCo v5: the PPO preset plus WocaR-PPO's settings, from umd-huang-lab/WocaR-RL
# WocaR-PPO/src/config_{hopper,walker,halfcheetah,ant}_robust_q_ppo*.json: ε (normalized-observation
# units; the SGLD term's and, as the paper defines it, the attacker set's), q_weight and its
# schedule, the SGLD term's κ (robust_ppo_reg) with 10 steps and its ε ramp over iterations 1 → 732
# of 976 (0.75 of the run), Q̲'s learning rate, 10 Q̲ epochs × 32 minibatches, soft target τ 0.001.
# The released code fixes the attacker set's IBP ε at 0.01 (--set worst_eps=0.01 restores it).
# HalfCheetah and Ant use an LSTM history of 10 in the code; here the MLP policy (no history).
version: 1
inherit: ppo-mujoco
defaults:
  sa_steps: 10
  sa_warmup: 0.75
  q_epochs: 10
  q_minibatches: 32
  q_tau: 0.001
  worst_steps: 50
envs:
  Hopper-v5: {sa_eps: 0.075, worst_eps: 0.075, q_weight: 0.8, q_schedule: linear, kappa: 0.1, q_lr: 4.0e-4}
  Walker2d-v5: {sa_eps: 0.05, worst_eps: 0.05, q_weight: 0.8, q_schedule: exp, kappa: 0.1, q_lr: 4.0e-4}
  HalfCheetah-v5: {sa_eps: 0.15, worst_eps: 0.15, q_weight: 0.5, q_schedule: linear, kappa: 0.1, q_lr: 4.0e-4}
  Ant-v5: {sa_eps: 0.15, worst_eps: 0.15, q_weight: 0.8, q_schedule: linear, kappa: 0.003, q_lr: 3.0e-5}
