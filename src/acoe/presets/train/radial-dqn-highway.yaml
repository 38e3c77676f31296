# RADIAL-DQN (highway): the DQN preset with RADIAL-DQN's natural variant (dueling streams of the
# preset's net_arch, double-DQN target, min(δ², |δ|)) and robust loss (κ 0.8, smoothed ε ramp over
# the same fractions of the run as its Atari schedule). RADIAL publishes no settings for this
# family: ε 0.05 of the normalized Kinematics observation is this project's choice.
version: 1
inherit: dqn-highway
defaults:
  radial_eps: 0.05
