# The speed options of docs/methods.md ("Cheaper settings") against their defaults on Hopper-v5:
# each option row trains with fewer search steps than its paper (10 instead of 50) and is evaluated
# exactly as baselines-hopper evaluates its rows (policy units), so the default rows here are
# baselines-hopper's own cells (same algo, --set, steps, seeds and evaluation: the same keys),
# reused, not rerun. Only the option rows train, seed by seed: A3B (reference) first (its option
# meets the 2x target), then A3B (official), then WocaR-PPO's and RAD-PPO's worst_steps options,
# beside their rows at the worst-case critic's ε_w default of preset version 2 (docs/results.md,
# "Is the worst-case critic informative?"; baselines-hopper retrains those rows). A3B at its own
# (paper) defaults is cacoe-hopper's A3B row (its cells; those runs are not in results/mujoco.db,
# so they train here, shared with ablation-eps), and Protected (T=10) baselines-hopper's set: their
# options (`pgd_steps 10`; PA-AD trained on the member's own rollouts, `adv_rollouts: shared`)
# train beside them, last. Cost (registry weights x PPO's 1M steps, about 1,350 s with two runs on two cores): about
# 5,100 s of one core a seed for the two A3B options, 5,400 s for the WocaR and RAD ones: 8.8
# core-hours for the 12 option runs, plus their evaluations.
version: 1
name: speed-options-hopper
mirrors: "no table of the paper: the effect on Hopper-v5 returns (clean and the per-episode worst of random, PGD, PGD-action and MAD at ε 0.075) of the cheaper search settings, 1M steps × 3 seeds, beside the defaults"
envs: [Hopper-v5]
methods:
  - {name: PPO, algo: ppo}
  - {name: A3B (reference), algo: a3b-ppo, set: {profile: reference}}
  - {name: "A3B (reference, pgd_steps 10)", algo: a3b-ppo, set: {profile: reference, pgd_steps: 10}}
  - {name: A3B (official), algo: a3b-ppo, set: {profile: official}}
  - {name: "A3B (official, 10 + 10 steps)", algo: a3b-ppo, set: {profile: official, worst_steps: 10, pgd_steps: 10}}
  - {name: WocaR-PPO, algo: wocar-ppo}
  - {name: "WocaR-PPO (worst_steps 10)", algo: wocar-ppo, set: {worst_steps: 10}}
  - {name: RAD-PPO, algo: rad-ppo}
  - {name: "RAD-PPO (worst_steps 10)", algo: rad-ppo, set: {worst_steps: 10}}
  - {name: A3B, algo: a3b-ppo}                                    # cacoe-hopper's runs
  - {name: "A3B (pgd_steps 10)", algo: a3b-ppo, set: {pgd_steps: 10}}
  - {name: "Protected (T=10)", algo: protected-ppo, set: {policies: 3}, steps: 1500000, rounds: 10}   # baselines-hopper's sets
  - {name: "Protected (T=10, shared rollouts)", algo: protected-ppo, set: {policies: 3, adv_rollouts: shared},
     steps: 1500000, rounds: 10}
seeds: 3
steps: 1000000
priority: ["A3B (reference, pgd_steps 10)", "A3B (official, 10 + 10 steps)", "WocaR-PPO (worst_steps 10)",
           "RAD-PPO (worst_steps 10)", "A3B (pgd_steps 10)", "Protected (T=10, shared rollouts)"]
evaluation:
  episodes: 50
  seed: 0
  n_envs: 25
  attacks: [none, random, pgd, pgd-action, mad, "worst:members=random+pgd+pgd-action+mad"]
  eps: [0.075]
  eps_units: [policy]
