version: 1
name: paper-highway
mirrors: "Table 1 (highway-fast-v0, merge-v0) and the appendix table's roundabout-v0 / intersection-v0 part: PPO-based methods, unperturbed, MAD ε 0.15, PGD ε 0.1, 5 seeds × 50 episodes"
envs: [highway-fast-v0, merge-v0, roundabout-v0, intersection-v0]
methods:
  - {name: PPO, algo: ppo}
  - {name: "CARRL (PPO, ours)", algo: carrl-ppo, from: PPO}
  - {name: RADIAL, algo: radial-ppo}
  - {name: WocaR, algo: wocar-ppo}
  - {name: RAD, algo: rad-ppo}
  - {name: A2B, algo: a2b-ppo}
  - {name: A3B, algo: a3b-ppo}
priority: [PPO, A3B, RADIAL, WocaR]   # these rows train first, seed by seed, on every env
seeds: 5
evaluation: {episodes: 50, seed: 0, n_envs: 10, attacks: [none, mad, pgd]}
columns: [none, mad, pgd]
