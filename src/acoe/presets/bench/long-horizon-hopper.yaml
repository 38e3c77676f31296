# The appendix's long-horizon figures (fig:results-critical, fig:results-timed,
# fig:results-strategic) on baselines-hopper's trained runs: the rows and their training are
# baselines-hopper's (same algo, --set, steps and seeds: the same training cells), and so are its
# PA-AD attackers (same victim, kind, steps, ε, seed and settings: the same adversary cells, whose
# five saved levels this grid evaluates). So only evaluations run, except for rows not trained yet
# (WocaR-PPO and RAD-PPO at their preset's version 2, shared with baselines-hopper's rerun).
# Protected is left out, as in the paper: these attackers face a fixed victim, while Protected
# adapts over episodes. The inner attack of Critical-Point and Strategically-Timed is MAD rather
# than the attacks' default `pgd` (the paper does not name one): on these robust rows `pgd`, the
# critic attack, is the weakest myopic attack (docs/results.md), so a long-horizon attack built on
# it would say more about `pgd` than about planning. ε 0.075 in policy units, baselines-hopper's.
version: 1
name: long-horizon-hopper
mirrors: "the appendix's long-horizon figures on Hopper-v5: return against Critical-Point search depth (1–5), Strategically-Timed attack length (10–500 attacked steps) and PA-AD attacker level (its 5 saved checkpoints), on baselines-hopper's runs (1M steps × 3 seeds) and PA-AD attackers, ε 0.075, policy-input units"
envs: [Hopper-v5]
methods:
  - {name: PPO, algo: ppo}
  - {name: SA-PPO (SGLD), algo: sa-ppo, set: {solver: sgld, kappa: 1.0}}
  - {name: RADIAL-PPO, algo: radial-ppo}
  - {name: WocaR-PPO, algo: wocar-ppo}
  - {name: RAD-PPO, algo: rad-ppo}
  - {name: A3B (official), algo: a3b-ppo, set: {profile: official}}
  - {name: A3B (reference), algo: a3b-ppo, set: {profile: reference}}
  - {name: "smoothness only (SA-PPO, κ 0.1)", algo: sa-ppo, set: {kappa: 0.1, sa_eps: 0.075, sa_warmup: 0.75}}
priority: [PPO, A3B (official), "smoothness only (SA-PPO, κ 0.1)", SA-PPO (SGLD), A3B (reference), RADIAL-PPO]
seeds: 3
steps: 1000000
evaluation:
  episodes: 50
  seed: 0
  n_envs: 25
  attacks: [none,
            "critical:depth=1,inner=mad", "critical:depth=2,inner=mad", "critical:depth=3,inner=mad",
            "critical:depth=4,inner=mad", "critical:depth=5,inner=mad",
            "timed:budget=10,inner=mad", "timed:budget=50,inner=mad", "timed:budget=100,inner=mad",
            "timed:budget=200,inner=mad", "timed:budget=500,inner=mad"]
  eps: [0.075]
  eps_units: [policy]
adversaries:
  - {kind: paad, steps: 200000, eps: 0.075, levels: [1, 2, 3, 4, 5],
     methods: [PPO, WocaR-PPO, RAD-PPO, A3B (official), A3B (reference)],
     set: {lr: 3e-3, lr_schedule: linear, clip_range: 0.4, ent_coef: 3e-4, normalize_reward: true, gamma: 0.999}}
columns: [none, critical, timed, paad]
