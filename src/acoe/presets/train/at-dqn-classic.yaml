# AT-DQN (classic: ours, for tests and CartPole-scale tables): RADIAL-DQN's classic preset (natural
# variant, κ 0.8 constant as BCL_AT's default --kappa-end without --linear-kappa, ε 0.05 in
# policy-input units on the smoothed ramp) with BCL-AT's RI-FGSM step 0.375 (jlwu002/BCL
# BCL_DQN_Atari/BCL_AT/train.py, calculate_grad).
version: 1
inherit: radial-dqn-classic
