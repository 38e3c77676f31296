version: 1
name: long-horizon
mirrors: "the appendix's long-horizon figures: return against Critical-Point search depth, Strategically-Timed attack length and PA-AD attacker level (checkpoints 1–5), on MuJoCo PPO-based agents"
envs: [Hopper-v5, HalfCheetah-v5]
methods:
  - {name: PPO, algo: ppo}
  - {name: A2B, algo: a2b-ppo}
  - {name: A3B, algo: a3b-ppo}
seeds: 5
evaluation:
  episodes: 50
  seed: 0
  n_envs: 10
  attacks: [none, "critical:depth=1", "critical:depth=3", "critical:depth=5", "critical:depth=10",
            "timed:budget=10", "timed:budget=50", "timed:budget=100", "timed:budget=200"]
adversaries:
  - {kind: paad, steps: 500000, eps: 0.15, levels: [1, 2, 3, 4, 5]}
columns: [none, critical, timed, paad]
