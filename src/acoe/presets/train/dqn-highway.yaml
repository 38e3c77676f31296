# DQN for highway-env with an MLP Q-network on normalized Kinematics observations. Checkpoints
# every 10,000 steps: highway-env steps at well under 20 env steps/s per core here.
version: 1
defaults:
  steps: 20000
  n_envs: 1
  normalize_obs: true
  checkpoint_every: 10000
  learning_rate: 5.0e-4
  buffer_size: 15000
  learning_starts: 200
  batch_size: 32
  gamma: 0.8
  train_freq: 1
  gradient_steps: 1
  target_update_interval: 50
  exploration_fraction: 0.7
  net_arch: [256, 256]
