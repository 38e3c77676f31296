# CAR-DQN for Atari: the DQN preset with CAR-DQN's IBP settings, from leoranlmia/CAR-DQN IBP/main.py:
# dueling Nature-CNN, double-DQN target, h(x) = min(x², x), softmax batch weights λ 1 with no
# natural TD term, ε 1/255 of [0, 1] pixels on the smoothed schedule from 50k to 4M of 4.5M frames
# (here fractions of the run), batch 32 with one update per step, lr 1.25e-4, exploration fixed
# at 0.01. CAR-DQN warm-starts from SA-DQN's natural model; here every run trains from scratch, so
# exploration anneals over the first 10% as in our DQN preset (a deviation). For its PGD variant
# (PGD/defaults.json: 5 steps, smooth L1, lr 6.25e-5, target update 2000, ε ramp from 80k over 4M
# of 6M frames) pass --set solver=pgd --set td_loss=huber --set learning_rate=6.25e-5
# --set target_update_interval=2000 --set car_start=0.0133 --set car_length=0.6667.
version: 1
inherit: dqn-atari
defaults:
  steps: 4500000
  dueling: true
  double_q: true
  td_loss: min-sq-abs
  solver: ibp
  car_eps: 0.00392156862745098
  car_lambda: 1.0
  td_weight: 0.0
  car_start: 0.011111111111111112
  car_length: 0.8777777777777778
  car_schedule: smoothed
  learning_rate: 1.25e-4
  batch_size: 32
  train_freq: 1
  learning_starts: 50000
