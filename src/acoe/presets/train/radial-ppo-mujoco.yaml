# RADIAL-PPO for MuJoCo v5: the PPO preset plus RADIAL-PPO's robust surrogate, from
# tuomaso/radial_rl_v2 MuJoCo/src/config_{hopper,walker,halfcheetah}_radial_ppo.json: ε
# (normalized-observation units) Hopper 0.075, Walker2d 0.075, HalfCheetah 0.15; the ε schedule
# start=500, length=1000 of 2000 iterations = from 0.25 to 0.75 of the run; scheduler "smooth"
# (Hopper) and "expo" (Walker2d, HalfCheetah); 0.5 clean + 0.5 adversarial surrogate. RADIAL has
# no Ant or Humanoid config: their ε below is this project's choice (SA-PPO's ε for those envs).
version: 1
inherit: ppo-mujoco
defaults:
  radial_start: 0.25
  radial_length: 0.5
  radial_schedule: smoothed
  radial_weight: 0.5
envs:
  Hopper-v5: {radial_eps: 0.075, radial_schedule: smoothed}
  Walker2d-v5: {radial_eps: 0.075, radial_schedule: expo}
  HalfCheetah-v5: {radial_eps: 0.15, radial_schedule: expo}
  Ant-v5: {radial_eps: 0.15}          # no RADIAL config (ours)
  Humanoid-v5: {radial_eps: 0.075}    # no RADIAL config (ours)
