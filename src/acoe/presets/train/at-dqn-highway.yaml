# AT-DQN (highway: ours): RADIAL-DQN's highway preset (natural variant, κ 0.8, its ε) with BCL-AT's
# RI-FGSM step 0.375 (jlwu002/BCL BCL_DQN_Atari/BCL_AT/train.py, calculate_grad).
version: 1
inherit: radial-dqn-highway
