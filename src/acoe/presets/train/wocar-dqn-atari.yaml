# WocaR-DQN for Atari: the DQN preset with WocaR-DQN's settings, from umd-huang-lab/WocaR-RL
# WocaR-DQN/RA-DQN (train.py, main.py defaults): double-DQN target, min(δ², |δ|), RADIAL's approach-1
# IBP loss at ε 1/255 of [0, 1] pixels ramped linearly with κ from 1 to 0.5 over the run (the code
# ramps over max(3M, total) frames, so a 2M-frame run stops at ⅔ of ε: here the ramp spans the run),
# Q̲ updated every 10 batches, ρ 0.05 of Q̲ in the double-DQN action, lr 1.25e-4, batch 16, an
# update every step, target copy every 500 steps. The attacker set uses the training ε (the paper;
# the code: 1e-3). WocaR-DQN warm-starts from a natural model; here runs train from scratch.
version: 1
inherit: dqn-atari
defaults:
  double_q: true
  td_loss: min-sq-abs
  wocar_eps: 0.00392156862745098
  worst_eps: 0.00392156862745098
  wocar_start: 0.0
  wocar_length: 1.0
  wocar_schedule: linear
  kappa_end: 0.5
  worst_ratio: 0.05
  worst_rate: 10
  learning_rate: 1.25e-4
  worst_lr: 1.25e-4
  batch_size: 16
  train_freq: 1
  target_update_interval: 500
