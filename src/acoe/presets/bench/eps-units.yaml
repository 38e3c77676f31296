# ε units (`--eps-units`): vanilla PPO on Hopper attacked at the same nominal ε stated in
# policy-input units (normalized observations) and in the env's raw observation units.
version: 1
name: eps-units
mirrors: "measures vanilla PPO's robustness at ε 0.05 and 0.1 in both units, policy-input and raw observation (Table 3's Hopper PPO row)"
envs: [Hopper-v5]
methods:
  - {name: PPO, algo: ppo}
seeds: 3
steps: 1000000
evaluation:
  episodes: 50
  seed: 0
  n_envs: 25
  attacks: [none, random, pgd, pgd-action, mad]
  eps: [0.05, 0.1]
  eps_units: [policy, raw]
