# The appendix's training ablation, neighbourhood row (tab:training-ablation): A3B (the paper's
# profile) on HalfCheetah with n = 2, 10 and 20 neighbourhood samples, 3 seeds, unperturbed and
# under MAD ε 0.15 (policy-input units). n 10 is the preset default and is left unset, so its runs
# are the A3B cells of ablation-eps and ablation-lambda (λ 0.2), trained once.
version: 1
name: ablation-neighbours
mirrors: "the appendix's training ablation, neighbourhood row: A3B on HalfCheetah with n = 2, 10, 20 samples, 1M steps × 3 seeds, unperturbed and MAD ε 0.15"
envs: [HalfCheetah-v5]
methods:
  - {name: "n 2", algo: a3b-ppo, set: {neighbours: 2}}
  - {name: "n 10", algo: a3b-ppo}   # the default: ablation-eps's A3B cells
  - {name: "n 20", algo: a3b-ppo, set: {neighbours: 20}}
priority: ["n 10"]
seeds: 3
steps: 1000000
evaluation: {episodes: 50, seed: 0, n_envs: 25, attacks: [none, mad]}
