# The demo (`make demo`): does C-ACoE keep PPO's return under attack on Hopper, on a laptop CPU?
version: 1
name: quick
mirrors: "a one-seed, 300k-step slice of Table 3 (MuJoCo, Hopper column): PPO, A2B, A3B under random, PGD, MAD and their per-episode worst"
envs: [Hopper-v5]
methods:
  - {name: PPO, algo: ppo}
  - {name: A2B, algo: a2b-ppo}
  - {name: A3B, algo: a3b-ppo}
seeds: 1
steps: 300000
evaluation:
  episodes: 50
  seed: 0
  n_envs: 25
  attacks: [none, random, pgd, mad, "worst:members=random+pgd+mad"]
columns: [none, random, pgd, mad, worst]
