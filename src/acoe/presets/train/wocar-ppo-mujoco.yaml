# WocaR-PPO for MuJoCo v5: the PPO preset plus WocaR-PPO's settings, from umd-huang-lab/WocaR-RL
# WocaR-PPO/src/config_{hopper,walker,halfcheetah,ant}_robust_q_ppo*.json: ε (normalized-observation
# units; the SGLD term's), q_weight and its
# schedule, the SGLD term's κ (robust_ppo_reg) with 10 steps and its ε ramp over iterations 1 → 732
# of 976 (0.75 of the run), Q̲'s learning rate, 10 Q̲ epochs × 32 minibatches, soft target τ 0.001.
# Version 2: the attacker set's radius ε_w (worst_eps) is 0.01 on every env, the released code's
# value. At the paper's reading (ε_w = the training ε) the IBP box of μ over the ball is wider than
# the whole action range on Hopper (1.8-2.0 of it at 0.075; 0.24-0.27 at 0.01), so Q̲ learns the
# value against an attacker that picks any action and does not track attacked returns
# (docs/results.md, "Is the worst-case critic informative?"). --set worst_eps=EPS gives the
# paper's literal setting; version 1 (ε_w = ε) trained the committed baselines-hopper rows.
# HalfCheetah and Ant use an LSTM history of 10 in the code; here the MLP policy (no history).
version: 2
inherit: ppo-mujoco
defaults:
  sa_steps: 10
  sa_warmup: 0.75
  q_epochs: 10
  q_minibatches: 32
  q_tau: 0.001
  worst_steps: 50
  worst_eps: 0.01
envs:
  Hopper-v5: {sa_eps: 0.075, q_weight: 0.8, q_schedule: linear, kappa: 0.1, q_lr: 4.0e-4}
  Walker2d-v5: {sa_eps: 0.05, q_weight: 0.8, q_schedule: exp, kappa: 0.1, q_lr: 4.0e-4}
  HalfCheetah-v5: {sa_eps: 0.15, q_weight: 0.5, q_schedule: linear, kappa: 0.1, q_lr: 4.0e-4}
  Ant-v5: {sa_eps: 0.15, q_weight: 0.8, q_schedule: linear, kappa: 0.003, q_lr: 3.0e-5}
