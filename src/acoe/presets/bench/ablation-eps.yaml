# The appendix's attack-ε ablation (tab:attack-eps-ablation): A3B and Protected (T = 10) under MAD
# at ε 0.15, 0.175, 0.2 and 0.3 (policy-input units) on HalfCheetah and Hopper, 3 seeds. A3B is
# the paper's profile (the preset defaults); on Hopper its runs are cacoe-hopper's A3B row (the
# same training cells), on HalfCheetah ablation-lambda's and ablation-neighbours' default rows.
# Protected (T = 10) is the baselines grids' set (3 members × 500k steps; the paper's 10 × 5M is
# out of reach on a CPU), PPO and A3B (official) their rows too: on Hopper those three only
# evaluate.
version: 1
name: ablation-eps
mirrors: "the appendix's attack-ε ablation: A3B and Protected (T=10) (with PPO and A3B official beside them) under MAD at ε 0.15, 0.175, 0.2, 0.3 on HalfCheetah and Hopper, 1M steps × 3 seeds (Protected: a set of 3 × 500k)"
envs: [HalfCheetah-v5, Hopper-v5]
methods:
  - {name: PPO, algo: ppo}
  - {name: A3B, algo: a3b-ppo}
  - {name: "Protected (T=10)", algo: protected-ppo, set: {policies: 3}, steps: 1500000, rounds: 10}
  - {name: A3B (official), algo: a3b-ppo, set: {profile: official}}
priority: [A3B, "Protected (T=10)"]
seeds: 3
steps: 1000000
evaluation: {episodes: 50, seed: 0, n_envs: 25, attacks: [none, mad], eps: [0.15, 0.175, 0.2, 0.3]}
