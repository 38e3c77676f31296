version: 1
name: ablation-lambda
mirrors: "the appendix's training ablation, λ row: A3B on HalfCheetah with λ 0.1, 0.19, 0.2, 0.21, 0.3, 0.5, unperturbed and MAD ε 0.15"
envs: [HalfCheetah-v5]
methods:
  - {name: "λ 0.1", algo: a3b-ppo, set: {robust_lambda: 0.1}}
  - {name: "λ 0.19", algo: a3b-ppo, set: {robust_lambda: 0.19}}
  - {name: "λ 0.2", algo: a3b-ppo, set: {robust_lambda: 0.2}}
  - {name: "λ 0.21", algo: a3b-ppo, set: {robust_lambda: 0.21}}
  - {name: "λ 0.3", algo: a3b-ppo, set: {robust_lambda: 0.3}}
  - {name: "λ 0.5", algo: a3b-ppo, set: {robust_lambda: 0.5}}
seeds: 5
evaluation: {episodes: 50, seed: 0, n_envs: 10, attacks: [none, mad]}
