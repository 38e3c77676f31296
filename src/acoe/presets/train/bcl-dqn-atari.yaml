# BCL for Atari: RADIAL-DQN's Atari preset (BCL-RADIAL uses the RADIAL loss, κ 0.8, batch 128;
# jlwu002/BCL README and BCL_RADIAL) on a curriculum of phases of 1/255 each, every phase run
# ramping its ε by 1/255 on the smoothed schedule over 50k → 4M of its 4.5M frames (BCL's per-phase
# training). Three phases reach 3/255. The number of runs per phase and the skip rule are not in
# a source we could read: 3 runs, selection by PGD return, and the 0.9 tolerance are ours.
version: 1
inherit: radial-dqn-atari
defaults:
  bcl_eps: 0.011764705882352941
  bcl_phases: 3
  bcl_runs: 3
  bcl_skip: opportunistic
  bcl_tolerance: 0.9
  bcl_attack: pgd
  bcl_episodes: 5
