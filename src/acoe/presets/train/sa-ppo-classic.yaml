# SA-PPO (classic): the PPO preset with SA-PPO's default regularizer (SGLD, κ 1, ε 0.075 ramped over
# 0.75 of the run). SA-PPO publishes no settings for this family; tune sa_eps and kappa per env.
version: 1
inherit: ppo-classic
