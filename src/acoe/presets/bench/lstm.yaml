version: 1
name: lstm
mirrors: "the appendix's LSTM table: single-state PPO and A3B against A3B-LSTM on highway-fast-v0, merge-v0, HalfCheetah and Hopper"
envs: [highway-fast-v0, merge-v0, HalfCheetah-v5, Hopper-v5]
methods:
  - {name: PPO, algo: ppo}
  - {name: A3B, algo: a3b-ppo}
  - {name: A3B-LSTM, algo: a3b-lstm-ppo}
seeds: 5
evaluation: {episodes: 50, seed: 0, n_envs: 10, attacks: [none, mad, pgd]}
columns: [none, mad, pgd]
