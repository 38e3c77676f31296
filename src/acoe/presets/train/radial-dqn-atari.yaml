# RADIAL-DQN for Atari: the DQN preset with RADIAL-DQN's settings, from tuomaso/radial_rl_v2
# Atari/DQN/main.py defaults and its README command table: dueling Nature-CNN,
# double-DQN target, min(δ², |δ|) TD loss, κ 0.8 constant, ε 1/255 of [0, 1] pixels on the smoothed
# schedule from 50k to 4M of 4.5M frames (here fractions of the run), Adam lr 1.25e-4, batch 128
# with one update every 4 steps, target copy every 4000 steps, buffer 200k, exploration fixed at
# 0.01 (`--exp-epsilon-decay 1`). RADIAL warm-starts from SA-DQN's natural model; here every run
# trains from scratch, so exploration anneals over the first 10% as in our DQN preset (a deviation),
# and SB3's Nature CNN ends in its own 512-unit layer, shared by the two streams (RADIAL gives each
# stream its own 512 units on the 3136 conv features).
version: 1
inherit: dqn-atari
defaults:
  steps: 4500000
  dueling: true
  double_q: true
  td_loss: min-sq-abs
  kappa: 0.8
  radial_eps: 0.00392156862745098
  radial_start: 0.011111111111111112
  radial_length: 0.8777777777777778
  radial_schedule: smoothed
  learning_rate: 1.25e-4
  batch_size: 128
  train_freq: 4
  target_update_interval: 4000
  buffer_size: 200000
  learning_starts: 50000
