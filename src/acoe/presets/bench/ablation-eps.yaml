version: 1
name: ablation-eps
mirrors: "the appendix's attack-ε ablation: MAD at ε 0.15, 0.175, 0.2, 0.3 on HalfCheetah and Hopper"
envs: [HalfCheetah-v5, Hopper-v5]
methods:
  - {name: PPO, algo: ppo}
  - {name: A3B, algo: a3b-ppo}
  - {name: Protected, algo: protected-ppo}
seeds: 5
evaluation: {episodes: 50, seed: 0, n_envs: 10, attacks: [mad], eps: [0.15, 0.175, 0.2, 0.3]}
