version: 1
name: cacoe-hopper
mirrors: "where C-ACoE's robustness comes from, on Hopper-v5 (cf. Table 3's Hopper column): PPO, A2B, A3B, A3B with Â and δ̂ normalized separately (without it λ·δ̂ is about 1% of Â's spread), A3B with the official code's Q proxy for the reward (δ_R from Q-differences, tens of times larger), A3B with the official code's recipe (profile=reference), that recipe with the L∞ ball instead of its relative neighbourhood (C-ACoE plus the smoothness term), and the smoothness term alone (SA-PPO at the recipe's κ 0.1, ε 0.075), 1M steps × 3 seeds, under random, PGD, PGD-action and MAD"
envs: [Hopper-v5]
methods:
  - {name: PPO, algo: ppo}
  - {name: A2B, algo: a2b-ppo}
  - {name: A3B, algo: a3b-ppo}
  - {name: A3B (normalized terms), algo: a3b-ppo, set: {normalize_terms: true}}
  - {name: A3B (Q proxy), algo: a3b-ppo, set: {reward_estimator: q_proxy}}
  - {name: A3B (reference), algo: a3b-ppo, set: {profile: reference}}
  - {name: "A3B (reference, L∞ ball)", algo: a3b-ppo, set: {profile: reference, neighbourhood: uniform}}
  - {name: "smoothness only (SA-PPO, κ 0.1)", algo: sa-ppo, set: {kappa: 0.1, sa_eps: 0.075, sa_warmup: 0.75}}
seeds: 3
steps: 1000000
evaluation:
  episodes: 50
  seed: 0
  n_envs: 25
  attacks: [none, random, pgd, pgd-action, mad, "worst:members=random+pgd+pgd-action+mad"]   # worst: from the members' stored episodes
