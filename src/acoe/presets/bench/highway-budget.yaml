# The highway budget search: PPO alone, 3 seeds, 400k steps on each env of Table 1, a
# checkpoint every 25,600 steps (50 rollouts of the preset's 512 steps, so each checkpoint is a
# rollout boundary) and all 16 kept, so that the grid's curve cells (`acoe curve`) evaluate each one (50 deterministic
# episodes) and name the first budget at which the mean clean return over seeds reaches 95% of
# the paper's (highway-fast 24.8, merge 14.94, roundabout 10.33, intersection 9.26; Table 1's PPO
# row, intersection-v0 in the paper's v0 spaces). The paper states no highway budget. PPO keeps the
# highway preset's hyperparameters (ppo-highway.yaml) untuned. Measured here: PPO trains at about
# 145 env steps/s (highway-fast-v0) and 150 (merge-v0) on an idle core with acoe's fast highway
# path, so a 400k-step run is about 46 minutes of one core. roundabout-v0 and intersection-v0 step
# about 100 and 55 random-action steps/s (benchmarks/highway_step.py): their six runs are about 10
# more core-hours. Cells start seed by seed, so seed 0 of every env comes first.
version: 1
name: highway-budget
mirrors: "no table: the budget at which PPO reaches 95% of the paper's clean return in Table 1 (its four highway envs), from PPO's learning curves"
envs: [highway-fast-v0, merge-v0, roundabout-v0, intersection-v0]
methods:
  - {name: PPO, algo: ppo}
seeds: 3
steps: 400000
set: {checkpoint_every: 25600, keep_checkpoints: 16}
evaluation: {episodes: 50, seed: 0, n_envs: 10, attacks: [none], curve: true}
budget: {targets: {highway-fast-v0: 24.8, merge-v0: 14.94, roundabout-v0: 10.33, intersection-v0: 9.26}, fraction: 0.95}
columns: [none]
priority: [PPO]   # seed by seed: seed 0 of every env first
