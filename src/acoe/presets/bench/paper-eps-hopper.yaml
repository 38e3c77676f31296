# baselines-hopper's trained runs at the paper's ε (Table 3: MAD ε 0.15, PGD ε 0.1; the other
# attacks at the MAD ε, as paper-mujoco), in policy-input units. The rows and their training are
# baselines-hopper's (same algo, --set, steps and seeds: the same training cells), so only
# evaluations run, except for rows whose runs are not trained yet: WocaR-PPO and RAD-PPO at their
# preset's version 2 (ε_w 0.01), shared with baselines-hopper's rerun of those rows. No PA-AD
# column: its attackers were trained at ε 0.075 (baselines-hopper).
version: 1
name: paper-eps-hopper
mirrors: "Table 3's Hopper column at the paper's ε (unperturbed, MAD ε 0.15, PGD ε 0.1; random, PGD-action and the per-episode worst at 0.15) on baselines-hopper's runs, 1M steps × 3 seeds, in policy-input units"
envs: [Hopper-v5]
methods:
  - {name: PPO, algo: ppo}
  - {name: SA-PPO (SGLD), algo: sa-ppo, set: {solver: sgld, kappa: 1.0}}
  - {name: RADIAL-PPO, algo: radial-ppo}
  - {name: WocaR-PPO, algo: wocar-ppo}
  - {name: RAD-PPO, algo: rad-ppo}
  - {name: "Protected†", algo: protected-ppo, set: {policies: 3}, steps: 1500000, rounds: 1}
  - {name: "Protected (T=10)", algo: protected-ppo, set: {policies: 3}, steps: 1500000, rounds: 10}
  - {name: "Protected (T=100)", algo: protected-ppo, set: {policies: 3}, steps: 1500000, rounds: 100, grey: true}
  - {name: A3B (official), algo: a3b-ppo, set: {profile: official}}
  - {name: A3B (reference), algo: a3b-ppo, set: {profile: reference}}
  - {name: "smoothness only (SA-PPO, κ 0.1)", algo: sa-ppo, set: {kappa: 0.1, sa_eps: 0.075, sa_warmup: 0.75}}
# the trained rows first; the two rows that train again come last
priority: [PPO, A3B (official), SA-PPO (SGLD), "smoothness only (SA-PPO, κ 0.1)", A3B (reference)]
seeds: 3
steps: 1000000
evaluation:
  episodes: 50
  seed: 0
  n_envs: 25
  eps_preset: paper
  attacks: [none, random, pgd, pgd-action, mad, "worst:members=random+pgd+pgd-action+mad"]
  eps_units: [policy]   # the paper's ε are policy-input (normalized observation) units
columns: [none, mad, pgd, worst]
