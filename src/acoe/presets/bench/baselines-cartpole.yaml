# The DQN-family baselines on CartPole-v1 (the DQN classic presets), attacked and certified in raw
# observation units (CartPole is not normalized). DQN, SA-DQN and A3B-DQN share their training
# cells with the sa-cartpole grid (same algo and --set). CARRL acts on its preset's ε_rob 0.05
# (this project's choice) around the DQN row's runs (`from: DQN`): nothing is trained again.
version: 1
name: baselines-cartpole
mirrors: "DQN, SA-DQN, RADIAL-DQN, WocaR-DQN, CAR-DQN, CARRL, RAD-DQN (ours), BCL and A3B-DQN on CartPole-v1 × 3 seeds, under random, PGD and MAD, with the certified-action rate (RADIAL's ACR)"
envs: [CartPole-v1]
methods:
  - {name: DQN, algo: dqn}
  - {name: SA-DQN, algo: sa-dqn}
  - {name: RADIAL-DQN, algo: radial-dqn}
  - {name: WocaR-DQN, algo: wocar-dqn}
  - {name: CAR-DQN, algo: car-dqn}
  - {name: CARRL, algo: carrl, from: DQN}   # the DQN row's runs, acting on certified bounds
  - {name: RAD-DQN (ours), algo: rad-dqn}
  - {name: BCL, algo: bcl-dqn}          # one training cell: 3 phases × 2 RADIAL-DQN runs, each of the grid's steps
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
