# RADIAL-PPO (classic): the PPO preset with RADIAL-PPO's Hopper schedule (ε 0.075 in policy-input
# units, smoothed from 0.25 to 0.75 of the run, 0.5 clean + 0.5 adversarial surrogate). RADIAL
# publishes no PPO settings for this family; a discrete-action policy uses this
# project's categorical log-likelihood bounds (RADIAL defines only the Gaussian ones).
version: 1
inherit: ppo-classic
