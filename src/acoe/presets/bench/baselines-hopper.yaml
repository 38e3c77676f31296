# The baselines against A3B on Hopper-v5 (issue table: cf. Table 3's Hopper column). PPO, SA-PPO
# (SGLD), A3B (reference) and the smoothness term alone share their training cells with the
# sa-hopper and cacoe-hopper grids (same algo and --set, so the same keys): a run trained for one
# is reused by the others. A3B (official) is the official code's whole recipe, WocaR's critic
# included (profile=official); A3B (reference) is that recipe without its WocaR base. The three
# Protected rows share one trained set per seed (3 members × 500k steps, 1.5M in all: the paper's
# 10 × 5M is out of reach on a CPU) and differ only in their test-time EXP3 rounds (100 standing in
# for the paper's 800).
version: 1
name: baselines-hopper
mirrors: "PPO, SA-PPO, RADIAL-PPO, WocaR-PPO, RAD-PPO, Protected (T = 1, 10, 100), A3B (official and reference profiles) and the smoothness term alone on Hopper-v5, 1M steps × 3 seeds (Protected: a set of 3 × 500k), under random, PGD, PGD-action and MAD in policy units and in raw units, and a PA-AD attacker per victim of PPO, WocaR, RAD, Protected† and A3B (cf. Table 3's Hopper column and the PA-AD table); compare with --baseline PPO and --baseline WocaR-PPO"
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
# the decisive rows' training first, seed by seed: PPO, the strongest baseline, the paper's method
priority: [PPO, WocaR-PPO, A3B (official)]
seeds: 3
steps: 1000000
evaluation:
  episodes: 50
  seed: 0
  n_envs: 25
  # worst: the per-episode worst of the four attacks, from their own cells' stored episodes (and
  # a Protected row's stored adaptations): no episode is played again
  attacks: [none, random, pgd, pgd-action, mad, "worst:members=random+pgd+pgd-action+mad"]
  eps: [0.075]          # Hopper's ε (SA-PPO, RADIAL, WocaR), in both units
  eps_units: [policy, raw]
  certify: [0.075]
# the PA-AD column: a PA-AD attacker per victim of these rows, 200k steps each (the paper trains
# its long-horizon attackers for 500 episodes; a CPU budget here), at the table's ε. Protected†'s
# attacker is trained against the set's last member and evaluated against the set (rounds 1). The
# director's PPO takes the lineage's adversary settings (Protected's Hopper config: clip 0.4,
# entropy 3e-4, annealed lr, rewards normalized by their return; lr 3e-3, inside ATLA's attacker
# scan, for SB3's one optimizer) and γ 0.999 instead of the lineage's 0.99: at γ 0.99 a director
# sees about 100 steps ahead, lowers the hopper's reward per step and so makes it fall less (see
# docs/results.md, the PA-AD bullet of the Hopper baselines).
adversaries:
  - {kind: paad, steps: 200000, eps: 0.075, methods: [PPO, WocaR-PPO, RAD-PPO, "Protected†", A3B (official), A3B (reference)],
     set: {lr: 3e-3, lr_schedule: linear, clip_range: 0.4, ent_coef: 3e-4, normalize_reward: true, gamma: 0.999}}
