# AT-DQN (Atari): RADIAL-DQN's Atari preset, which BCL's code shares (jlwu002/BCL BCL_DQN_Atari/
# BCL_AT/main.py: 4.5M frames, ε ramp 'smoothed' to 4M, batch 128, κ 0.8 constant), with BCL-AT's
# RI-FGSM step 0.375 (train.py, calculate_grad).
version: 1
inherit: radial-dqn-atari
