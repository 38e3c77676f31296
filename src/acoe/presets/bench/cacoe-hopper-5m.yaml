version: 1
name: cacoe-hopper-5m
mirrors: "the official Hopper budget (≈5M steps for its A3B agent): PPO and the C-ACoE variant (λ > 0) with the best worst-case return over the attacks at 1M in cacoe-hopper (the official recipe with the L∞ ball: C-ACoE with normalized terms and λ ramped from 0, plus the smoothness term), one seed each; training cells resume from their checkpoints when the grid is rerun"
envs: [Hopper-v5]
methods:
  - {name: PPO, algo: ppo}
  - {name: "A3B (reference, L∞ ball)", algo: a3b-ppo, set: {profile: reference, neighbourhood: uniform}}
seeds: 1
steps: 5000000
evaluation:
  episodes: 50
  seed: 0
  n_envs: 25
  attacks: [none, random, pgd, pgd-action, mad]
