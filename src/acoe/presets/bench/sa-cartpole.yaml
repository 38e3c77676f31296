# SA-DQN against DQN and A3B-DQN on CartPole-v1 (the DQN classic preset), attacked in raw
# observation units (CartPole is not normalized).
version: 1
name: sa-cartpole
mirrors: "SA-DQN (certified-margin hinge) against DQN and A3B-DQN on CartPole-v1 × 3 seeds, under random, PGD and MAD"
envs: [CartPole-v1]
methods:
  - {name: DQN, algo: dqn}
  - {name: SA-DQN, algo: sa-dqn}
  - {name: A3B-DQN, algo: a3b-dqn}
seeds: 3
evaluation:
  episodes: 50
  seed: 0
  n_envs: 10
  attacks: [none, random, pgd, mad]
  eps: [0.05, 0.1]
  certify: [0.01, 0.05]
  certify_bound: crown-ibp
