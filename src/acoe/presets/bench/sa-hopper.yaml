# SA-PPO against PPO and A3B on Hopper-v5: the state-adversarial regularizer with both of its
# solvers (SA-PPO's Hopper configs: ε 0.075 ramped over 0.75 of the run; κ 1.0 with SGLD, κ 0.1
# with the convex bound), next to A3B with the official code's recipe.
version: 1
name: sa-hopper
mirrors: "SA-PPO (SGLD and convex relaxation) against PPO and A3B (reference profile) on Hopper-v5, 1M steps × 3 seeds, under random, PGD, PGD-action and MAD (cf. Table 3's Hopper column)"
envs: [Hopper-v5]
methods:
  - {name: PPO, algo: ppo}
  - {name: SA-PPO (SGLD), algo: sa-ppo, set: {solver: sgld, kappa: 1.0}}
  - {name: SA-PPO (convex), algo: sa-ppo, set: {solver: convex, kappa: 0.1}}
  - {name: A3B (reference), algo: a3b-ppo, set: {profile: reference}}
seeds: 3
steps: 1000000
evaluation:
  episodes: 50
  seed: 0
  n_envs: 25
  attacks: [none, random, pgd, pgd-action, mad, "worst:members=random+pgd+pgd-action+mad"]   # worst: from the members' stored episodes
  certify: [0.075]
