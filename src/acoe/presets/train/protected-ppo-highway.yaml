# Protected (highway, discrete meta-actions: ours; Protected releases MuJoCo configs only): the PPO
# preset with Protected's Hopper settings (SGLD κ 0.3 with 2 steps, ε over 0.75 of the first member,
# adversary lr 1e-2 / value lr 1e-3, clip 0.4, entropy 3e-4, 10 epochs, the best earlier member
# re-chosen every 10 adversary updates; umd-huang-lab/PROTECTED configs/config_hopper.json), 3 members,
# ε 0.075 in policy-input units (as the other highway baselines' presets), 8 director minibatches of
# 64 per epoch (the code's 32 × 64 on 2,048-step rollouts; these rollouts are 512 steps), and EXP3
# returns divided by the env's best return (reward ≤ 1 per step: highway-fast-v0's 30 steps,
# highway-v0's 40, roundabout-v0's 11, intersection-v0's 13; merge-v0 has no fixed duration: 15,
# about the best return the paper reports there) instead of MuJoCo's 6000.
version: 1
inherit: ppo-highway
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
  adv_minibatches: 8
  exp3_normalizer: 30.0
envs:
  highway-v0: {exp3_normalizer: 40.0}
  merge-v0: {exp3_normalizer: 15.0}
  roundabout-v0: {exp3_normalizer: 11.0}
  intersection-v0: {exp3_normalizer: 13.0}
