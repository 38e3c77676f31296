# RAD-PPO for MuJoCo v5: the PPO preset plus RAD-PPO's settings, from romanbelaire/robust-ccer
# code_mujoco/ccer/configs/config_{hopper,halfcheetah,ant}_robust_q_ppo_sgld.json: ε (normalized-
# observation units; the SGLD term's), the regret weight (q_weight there) on a linear schedule,
# the SGLD term's κ 0.1 (robust_ppo_reg) with 10 steps and its ε ramp over iterations 1 → 732 of
# 976 (0.75 of the run), the critics' learning rate 4e-4 (q_lr, shared by Q̲ and the regret
# network), 10 epochs × 32 minibatches, soft targets τ 0.001. The HalfCheetah and Ant configs also
# set initial std 0.5 and lr 1e-4. No Walker2d config was released: its ε 0.05 is WocaR's Walker2d
# ε and its weight Hopper's 0.8 (ours).
# Version 2: the attacker set's radius ε_w (worst_eps) is 0.01 on every env, the released code's
# value. At the paper's reading (ε_w = the training ε) the IBP box of μ over the ball is wider than
# the whole action range on Hopper (1.8-2.0 of it at 0.075; 0.24-0.27 at 0.01), so Q̲ learns the
# value against an attacker that picks any action and does not track attacked returns
# (docs/results.md, "Is the worst-case critic informative?"). --set worst_eps=EPS gives the
# paper's literal setting; version 1 (ε_w = ε) trained the committed baselines-hopper rows.
version: 2
inherit: ppo-mujoco
defaults:
  kappa: 0.1
  sa_steps: 10
  sa_warmup: 0.75
  q_lr: 4.0e-4
  q_epochs: 10
  q_minibatches: 32
  q_tau: 0.001
  worst_steps: 50
  worst_eps: 0.01
  rad_lr: 4.0e-4
  rad_epochs: 10
  rad_minibatches: 32
  rad_tau: 0.001
  rad_schedule: linear
envs:
  Hopper-v5: {sa_eps: 0.075, rad_weight: 0.8}
  Walker2d-v5: {sa_eps: 0.05, rad_weight: 0.8}
  HalfCheetah-v5: {sa_eps: 0.1, rad_weight: 0.5, log_std_init: -0.693147, learning_rate: 1.0e-4}
  Ant-v5: {sa_eps: 0.1, rad_weight: 0.5, log_std_init: -0.693147, learning_rate: 1.0e-4}
