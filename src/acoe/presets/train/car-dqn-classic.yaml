# CAR-DQN (classic): the DQN preset with CAR-DQN's IBP loss (dueling streams of the preset's net_arch,
# double-DQN target, h(x) = min(x², x), softmax batch weights λ 1, no natural TD term, smoothed ε ramp
# over the same fractions of the run as its Atari schedule). CAR-DQN publishes no settings for this
# family: ε 0.05 in policy-input units is this project's choice (as the other DQN baselines here).
version: 1
inherit: dqn-classic
defaults:
  car_eps: 0.05
