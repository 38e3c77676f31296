# Why A3B does or does not hold on highway-fast-v0 (the highway table issue, item 3): A3B at
# λ 0.2 (the paper's), 1 and 5, each with and without `normalize_terms` (Â and δ̂ each scaled to
# unit spread before λ weighs them, the official code's choice), at table1-highway's budget and
# evaluation; its PPO and A3B (λ 0.2, the preset default) rows are table1-highway's runs. Read
# against PPO with `--baseline PPO`: is there a λ whose worst column beats PPO's with P(> PPO)
# ≥ 0.9 while losing ≤ 10% of the clean return? `benchmarks/correction_scale.py` measures how far
# λ·δ̂ moves the advantages on these runs.
version: 1
name: lambda-highway
mirrors: "no paper table: A3B on highway-fast-v0 at λ 0.2, 1 and 5, with and without normalize_terms, against PPO, 400k steps × 3 seeds, unperturbed, MAD ε 0.15, PGD ε 0.1 and the per-episode worst of random, PGD and MAD"
envs: [highway-fast-v0]
methods:
  - {name: PPO, algo: ppo, set: {checkpoint_every: 25600, keep_checkpoints: 16}}   # highway-budget's runs
  - {name: A3B, algo: a3b-ppo}                                                     # λ 0.2: table1-highway's
  - {name: "A3B (λ 1)", algo: a3b-ppo, set: {robust_lambda: 1.0}}
  - {name: "A3B (λ 5)", algo: a3b-ppo, set: {robust_lambda: 5.0}}
  - {name: "A3B (λ 0.2, normalized)", algo: a3b-ppo, set: {normalize_terms: true}}
  - {name: "A3B (λ 1, normalized)", algo: a3b-ppo, set: {robust_lambda: 1.0, normalize_terms: true}}
  - {name: "A3B (λ 5, normalized)", algo: a3b-ppo, set: {robust_lambda: 5.0, normalize_terms: true}}
priority: [PPO, A3B]
seeds: 3
steps: 400000
evaluation: {episodes: 50, seed: 0, n_envs: 10, attacks: [none, random, pgd, mad, "worst:members=random+pgd+mad"]}
columns: [none, mad, pgd, worst]
