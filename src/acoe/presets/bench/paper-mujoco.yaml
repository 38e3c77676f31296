version: 1
name: paper-mujoco
mirrors: "Table 3 (Hopper, Walker2d, HalfCheetah, Ant: unperturbed, MAD ε 0.15, PGD ε 0.1) and the PA-AD table (a PA-AD attacker trained per victim): PPO-based methods, 5 seeds × 50 episodes"
envs: [Hopper-v5, Walker2d-v5, HalfCheetah-v5, Ant-v5]
methods:
  - {name: PPO, algo: ppo}
  - {name: RADIAL, algo: radial-ppo}
  - {name: WocaR, algo: wocar-ppo}
  - {name: Protected, algo: protected-ppo, grey: true}      # test-time EXP3 for the run's 800 rounds (grey in the paper)
  - {name: "Protected†", algo: protected-ppo, rounds: 1}     # the same sets, no adaptation
  - {name: "Protected (T=10)", algo: protected-ppo, rounds: 10}
  - {name: RAD, algo: rad-ppo}
  - {name: A2B, algo: a2b-ppo}
  - {name: A3B, algo: a3b-ppo}
priority: [PPO, WocaR, A3B]   # these rows train first, seed by seed, on every env
seeds: 5
# besides the paper's columns, random, pgd-action and the per-episode worst of the four (at the MAD
# ε, 0.15: its members are played there too); conclusions come from the worst column
evaluation: {episodes: 50, seed: 0, n_envs: 10,
             attacks: [none, random, pgd, pgd-action, mad, "worst:members=random+pgd+pgd-action+mad"]}
adversaries:
  - {kind: paad, steps: 500000, eps: 0.15}
columns: [none, mad, pgd, worst, paad]
