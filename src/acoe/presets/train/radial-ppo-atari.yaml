# RADIAL-PPO (atari): the PPO preset with RADIAL-PPO's surrogate and schedule shape (smoothed from
# 0.25 to 0.75 of the run, 0.5 clean + 0.5 adversarial surrogate) at RADIAL's Atari radius, ε 1/255
# of [0, 1] pixels (radial_rl_v2 Atari/DQN main.py, ε_end). RADIAL publishes no PPO settings for
# Atari (its Atari results are DQN and A3C); discrete actions use this project's categorical
# log-likelihood bounds (RADIAL defines only the Gaussian ones).
version: 1
inherit: ppo-atari
defaults:
  radial_eps: 0.00392156862745098
