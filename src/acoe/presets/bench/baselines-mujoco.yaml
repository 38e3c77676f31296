# Table 3 and the PA-AD table on the other three MuJoCo envs, with baselines-hopper's rows and
# budget (1M steps × 3 seeds; Protected: a set of 3 × 500k), at the paper's ε (MAD 0.15, PGD 0.1;
# random, PGD-action and the per-episode worst of the four at the MAD ε, as paper-mujoco) in
# policy-input units. Each row trains with its method's per-env preset (SA-PPO, RADIAL, WocaR,
# RAD and Protected configs; WocaR-PPO and RAD-PPO at version 2, ε_w 0.01). The smoothness row is
# A3B's own smoothness term alone (κ 0.1 at ε 0.075 on every env, the profiles' values), so it
# differs from A3B by the C-ACoE term only. Raw-unit evaluations of these runs are the sibling
# grid baselines-mujoco-raw (the same training cells). Envs in the issue's order; the priority
# rows train first, seed by seed, on every env (seed 0 of each on HalfCheetah, Walker2d and Ant,
# then seed 1, ...). Estimate what is left with `acoe bench baselines-mujoco --dry-run --db results/mujoco.db`.
version: 1
name: baselines-mujoco
mirrors: "Table 3 (unperturbed, MAD ε 0.15, PGD ε 0.1) and the PA-AD table on HalfCheetah-v5, Walker2d-v5 and Ant-v5: PPO, SA-PPO (SGLD), RADIAL-PPO, WocaR-PPO, RAD-PPO, Protected† and Protected (T=10) over one trained set, A2B, A3B (official and reference profiles) and the smoothness term alone, 1M steps × 3 seeds (Protected: a set of 3 × 500k), 50 episodes, policy-input units, with the per-episode worst of random, PGD, PGD-action and MAD, certify's KL bound at ε 0.15, and a PA-AD attacker per victim of PPO, WocaR, RAD, Protected† and both A3B profiles; compare with --baseline PPO and --baseline WocaR-PPO"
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
# the decisive rows first: PPO, the strongest Hopper baseline, the paper's method, and its
# smoothness term alone (what A3B adds over it is the C-ACoE term)
priority: [PPO, WocaR-PPO, A3B (official), "smoothness only (SA-PPO, κ 0.1)"]
seeds: 3
steps: 1000000
evaluation:
  episodes: 50
  seed: 0
  n_envs: 25
  eps_preset: paper
  attacks: [none, random, pgd, pgd-action, mad, "worst:members=random+pgd+pgd-action+mad"]
  eps_units: [policy]
  certify: [0.15]
# baselines-hopper's PA-AD settings (see there), at the MAD ε
adversaries:
  - {kind: paad, steps: 200000, eps: 0.15, methods: [PPO, WocaR-PPO, RAD-PPO, "Protected†", A3B (official), A3B (reference)],
     set: {lr: 3e-3, lr_schedule: linear, clip_range: 0.4, ent_coef: 3e-4, normalize_reward: true, gamma: 0.999}}
columns: [none, mad, pgd, worst, paad]
