# Protected (classic control: ours, for tests and small runs): the PPO preset with Protected's
# Hopper settings (SGLD κ 0.3 with 2 steps, ε over 0.75 of the first member, adversary lr 1e-2 / value lr
# 1e-3, clip 0.4, entropy 3e-4; umd-huang-lab/PROTECTED configs/config_hopper.json), 3 members, ε
# 0.075 in policy-input units, one director minibatch per epoch (the rollouts are 256 steps), and
# EXP3 returns divided by the env's best return (CartPole 500, Acrobot and MountainCar 200,
# Pendulum 1600) instead of MuJoCo's 6000.
version: 1
inherit: ppo-classic
defaults:
  policies: 3
  kappa: 0.3
  sa_steps: 2
  sa_warmup: 0.75
  sa_eps: 0.075
  adv_eps: 0.075
  adv_lr: 1.0e-2
  adv_value_lr: 1.0e-3
  adv_clip_range: 0.4
  adv_ent_coef: 3.0e-4
  adv_minibatches: 1
  exp3_normalizer: 500.0
envs:
  Acrobot-v1: {exp3_normalizer: 200.0}
  MountainCar-v0: {exp3_normalizer: 200.0}
  Pendulum-v1: {exp3_normalizer: 1600.0}
