# Table 1 (tab:results-highway, tab:results-appendix-1) on its four highway envs at the budget
# found by highway-budget: PPO never reaches 95% of the paper's clean return on highway-fast-v0
# or merge-v0 (docs/results.md, "The highway budget"), so the budget is that search's 400k cap.
# The PPO row is highway-budget's runs (the same set: checkpoints every 25,600 steps, all kept, so
# the same training cells); CARRL wraps them (nothing trained again). PPO-based rows only, as the
# paper's main text says. Columns: the paper's MAD ε 0.15 and PGD ε 0.1, and the per-episode
# worst of random, PGD and MAD (its members played at the MAD ε), policy-input units, 50
# episodes per run. highway-fast-v0 and merge-v0 train first (every row), roundabout-v0 and
# intersection-v0 after; within each stage PPO, A3B, RADIAL and WocaR first, seed by seed.
# `acoe bench table1-highway --dry-run --db results/highway.db` prices what is left.
version: 1
name: table1-highway
mirrors: "Table 1 (highway-fast-v0, merge-v0) and the appendix table's roundabout-v0 / intersection-v0 part at 400k steps × 3 seeds: PPO, CARRL (PPO, ours), RADIAL, WocaR, RAD, A2B, A3B; unperturbed, MAD ε 0.15, PGD ε 0.1 and the per-episode worst of random, PGD and MAD, 50 episodes, policy-input units"
envs: [highway-fast-v0, merge-v0, roundabout-v0, intersection-v0]
methods:
  - {name: PPO, algo: ppo, set: {checkpoint_every: 25600, keep_checkpoints: 16}}   # highway-budget's runs
  - {name: "CARRL (PPO, ours)", algo: carrl-ppo, from: PPO}
  - {name: RADIAL, algo: radial-ppo}
  - {name: WocaR, algo: wocar-ppo}
  - {name: RAD, algo: rad-ppo}
  - {name: A2B, algo: a2b-ppo}
  - {name: A3B, algo: a3b-ppo}
priority: [PPO, A3B, RADIAL, WocaR]
stages: [[highway-fast-v0, merge-v0], [roundabout-v0, intersection-v0]]
seeds: 3
steps: 400000
evaluation: {episodes: 50, seed: 0, n_envs: 10, attacks: [none, random, pgd, mad, "worst:members=random+pgd+mad"]}
columns: [none, mad, pgd, worst]
