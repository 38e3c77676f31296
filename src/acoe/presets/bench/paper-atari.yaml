version: 1
name: paper-atari
mirrors: "Table 2 (Pong, Freeway) and the appendix table's BankHeist / RoadRunner part: DQN-based methods, unperturbed, MAD ε 0.15, PGD ε 0.1, 5 seeds × 50 episodes (a GPU job)"
envs: [ALE/Pong-v5, ALE/Freeway-v5, ALE/BankHeist-v5, ALE/RoadRunner-v5]
methods:
  - {name: DQN, algo: dqn}
  - {name: CARRL, algo: carrl, from: DQN}
  - {name: RADIAL, algo: radial-dqn}
  - {name: WocaR, algo: wocar-dqn}
  - {name: CAR-DQN, algo: car-dqn}
  - {name: RAD, algo: rad-dqn}
  - {name: A2B, algo: a2b-dqn}
  - {name: A3B, algo: a3b-dqn}
  - {name: BCL, algo: bcl-dqn}             # curriculum learning (Pong, Freeway, BankHeist, RoadRunner rows)
seeds: 5
evaluation: {episodes: 50, seed: 0, n_envs: 8, attacks: [none, mad, pgd]}
columns: [none, mad, pgd]
