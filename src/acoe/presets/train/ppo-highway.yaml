# PPO for highway-env (Kinematics observations, discrete meta-actions), normalized inputs.
# Checkpoints every 10,240 steps (20 rollouts): highway-fast-v0 steps at about 14 env steps/s per
# core inside PPO here, so the default 50,000 would leave an hour of work between checkpoints.
version: 1
defaults:
  steps: 200000
  n_envs: 1
  normalize_obs: true
  clip_obs: 10.0
  checkpoint_every: 10240
  learning_rate: 5.0e-4
  lr_schedule: constant
  n_steps: 512
  n_minibatches: 8
  n_epochs: 10
  gamma: 0.8
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  pi_layers: [256, 256]
  vf_layers: [256, 256]
  activation: tanh
