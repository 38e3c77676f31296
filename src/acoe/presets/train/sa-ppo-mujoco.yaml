# SA-PPO for MuJoCo v5: the PPO preset plus SA-PPO's per-env regularizer settings, from
# huanzhang12/SA_PPO src/config_{hopper,walker,halfcheetah,ant,humanoid}_robust_ppo_{sgld,convex}.json:
# ε (normalized-observation units), κ (`robust_ppo_reg`, SA-PPO's KL without the ½) for the
# solver its config uses, and the ε schedule start=1, length=732 of 976 iterations (3662 of 4882
# for Ant and Humanoid) = 0.75 of the run. κ below is the SGLD config's where one exists; with
# `--set solver=convex` set κ as in the note per env. SA-PPO's separate value learning rates and
# Adam ε 1e-5 are not mirrored (one optimizer here, as in our PPO).
version: 1
inherit: ppo-mujoco
defaults:
  solver: sgld
  sa_steps: 10
  sa_beta: 1.0e-5
  sa_warmup: 0.75
envs:
  Hopper-v5: {sa_eps: 0.075, kappa: 1.0}         # SGLD κ 1.0; convex config κ 0.1
  Walker2d-v5: {sa_eps: 0.05, kappa: 0.1}        # SGLD κ 0.1
  HalfCheetah-v5: {sa_eps: 0.15, kappa: 0.1}     # only a convex config (κ 0.1); used for both
  Ant-v5: {sa_eps: 0.15, kappa: 0.003}           # only a convex config (κ 0.003)
  Humanoid-v5: {sa_eps: 0.075, kappa: 0.01}      # SGLD κ 0.01
