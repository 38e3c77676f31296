# The appendix's training ablation, λ row (tab:training-ablation): A3B (the paper's profile) on
# HalfCheetah with λ 0.1, 0.19, 0.2, 0.21, 0.3 and 0.5, 3 seeds, unperturbed and under MAD
# ε 0.15 (policy-input units). λ 0.2 is the preset default and is left unset, so its runs are the
# A3B cells of ablation-eps and ablation-neighbours (n 10), trained once.
version: 1
name: ablation-lambda
mirrors: "the appendix's training ablation, λ row: A3B on HalfCheetah with λ 0.1, 0.19, 0.2, 0.21, 0.3, 0.5, 1M steps × 3 seeds, unperturbed and MAD ε 0.15"
envs: [HalfCheetah-v5]
methods:
  - {name: "λ 0.1", algo: a3b-ppo, set: {robust_lambda: 0.1}}
  - {name: "λ 0.19", algo: a3b-ppo, set: {robust_lambda: 0.19}}
  - {name: "λ 0.2", algo: a3b-ppo}   # the default: ablation-eps's A3B cells
  - {name: "λ 0.21", algo: a3b-ppo, set: {robust_lambda: 0.21}}
  - {name: "λ 0.3", algo: a3b-ppo, set: {robust_lambda: 0.3}}
  - {name: "λ 0.5", algo: a3b-ppo, set: {robust_lambda: 0.5}}
priority: ["λ 0.2"]
seeds: 3
steps: 1000000
evaluation: {episodes: 50, seed: 0, n_envs: 25, attacks: [none, mad]}
