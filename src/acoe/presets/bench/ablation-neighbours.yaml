version: 1
name: ablation-neighbours
mirrors: "the appendix's training ablation, neighbourhood row: A3B on HalfCheetah with n = 2, 10, 20 samples, unperturbed and MAD ε 0.15"
envs: [HalfCheetah-v5]
methods:
  - {name: "n 2", algo: a3b-ppo, set: {neighbours: 2}}
  - {name: "n 10", algo: a3b-ppo, set: {neighbours: 10}}
  - {name: "n 20", algo: a3b-ppo, set: {neighbours: 20}}
seeds: 5
evaluation: {episodes: 50, seed: 0, n_envs: 10, attacks: [none, mad]}
