# Protected for MuJoCo v5: the PPO preset plus Protected's settings, from umd-huang-lab/PROTECTED
# configs/config_{hopper,walker,halfcheetah,ant}.json: 10 members ("iteration"), each trained for
# train_steps × t = 2441 × 2048 victim steps (4882 × 2048 for Ant), so `steps` is the set's total;
# ε (robust_ppo_eps; the adversary's adv_eps is "same"), the SGLD term κ 0.3 with 2 steps
# (robust_ppo_reg, robust_ppo_pgd_steps), its ε ramped over 1831 of the first member's 2441
# iterations (0.75; the code builds one scheduler for the run); the PA-AD adversary's lr / value
# lr (adv_ppo_lr_adam / adv_val_lr), clip 0.4 (adv_clip_eps), entropy 3e-4 (adv_entropy_coeff);
# the best earlier member re-chosen every 10 adversary updates (policy_gradients/agent.py). EXP3 at test time: lr 5.0, returns / 6000, as dynamic_attack.py; the
# paper's 800 rounds. The released HalfCheetah config uses an LSTM history of 10: this project
# trains MLP sets (history -1) everywhere.
version: 1
inherit: ppo-mujoco
defaults:
  policies: 10
  kappa: 0.3
  sa_steps: 2
  sa_warmup: 0.75
  adv_actor_steps: 10
  adv_clip_range: 0.4
  adv_ent_coef: 3.0e-4
  adv_epochs: 10
  adv_minibatches: 32
  best_every: 10
  rounds: 800
  exp3_lr: 5.0
  exp3_normalizer: 6000.0
envs:
  Hopper-v5: {steps: 49991680, sa_eps: 0.075, adv_eps: 0.075, adv_lr: 1.0e-2, adv_value_lr: 1.0e-3}
  Walker2d-v5: {steps: 49991680, sa_eps: 0.05, adv_eps: 0.05, adv_lr: 1.0e-3, adv_value_lr: 1.0e-4}
  HalfCheetah-v5: {steps: 49991680, sa_eps: 0.15, adv_eps: 0.15, adv_lr: 1.0e-2, adv_value_lr: 1.0e-2}
  Ant-v5: {steps: 99983360, sa_eps: 0.15, adv_eps: 0.15, adv_lr: 1.0e-3, adv_value_lr: 3.0e-4}
