# baselines-mujoco's trained runs in the env's raw observation units, at the MAD ε 0.15 (MAD and
# the per-episode worst, whose members are played here too). The rows and their training are
# baselines-mujoco's (same algo, --set, steps and seeds: the same training cells), so only
# evaluations run once those runs are trained; its priority rows come first.
version: 1
name: baselines-mujoco-raw
mirrors: "baselines-mujoco's runs (HalfCheetah-v5, Walker2d-v5, Ant-v5; 1M steps × 3 seeds) under random, PGD, PGD-action, MAD and their per-episode worst at ε 0.15 in raw observation units"
envs: [HalfCheetah-v5, Walker2d-v5, Ant-v5]
methods:
  - {name: PPO, algo: ppo}
  - {name: SA-PPO (SGLD), algo: sa-ppo, set: {solver: sgld}}
  - {name: RADIAL-PPO, algo: radial-ppo}
  - {name: WocaR-PPO, algo: wocar-ppo}
  - {name: RAD-PPO, algo: rad-ppo}
  - {name: "Protected†", algo: protected-ppo, set: {policies: 3}, steps: 1500000, rounds: 1}
  - {name: "Protected (T=10)", algo: protected-ppo, set: {policies: 3}, steps: 1500000, rounds: 10}
  - {name: A2B, algo: a2b-ppo}
  - {name: A3B (official), algo: a3b-ppo, set: {profile: official}}
  - {name: "smoothness only (SA-PPO, κ 0.1)", algo: sa-ppo, set: {kappa: 0.1, sa_eps: 0.075, sa_warmup: 0.75}}
  - {name: A3B (reference), algo: a3b-ppo, set: {profile: reference}}
priority: [PPO, WocaR-PPO, A3B (official), "smoothness only (SA-PPO, κ 0.1)"]
seeds: 3
steps: 1000000
evaluation:
  episodes: 50
  seed: 0
  n_envs: 25
  attacks: [random, pgd, pgd-action, mad, "worst:members=random+pgd+pgd-action+mad"]
  eps: [0.15]
  eps_units: [raw]
columns: [mad, worst]
