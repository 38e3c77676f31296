# The PPO-family baselines on highway-fast-v0 (the paper's Table 1) at a CPU budget: 50k steps per
# run. highway-env is pure Python: with two runs on a 2-core machine, one torch thread each, a
# 50k-step run took 1,394–1,534 s (A2B, RADIAL), 1,552–1,622 s (WocaR) and 1,781–2,287 s (A3B),
# about 35 env steps/s per core at best, so the 27 trained runs of this grid (9 trained rows × 3
# seeds) are about 6 hours of two cores; the paper states no highway budget. Under MAD ε 0.15
# and PGD ε 0.1 (the env family's ε presets). CARRL is this project's PPO variant (no source says
# how the paper applied it to PPO); it wraps the PPO row's runs (`from: PPO`), so nothing is trained
# again. The second RAD row replaces the released code's reward under attack Q̲(s, a⁻) − Q̲(s', a'⁻)
# by the Bellman identity's Q̲(s, a⁻) − γ·Q̲(s', a'⁻): at highway's γ 0.8 the code's estimate is
# about 0 on average, so its regret is about the discounted return, and as the regret's weight
# ramps to 0.8 the policy learns to crash; the third runs RAD at the author page's 1:4 weighting
# (docs/methods.md, "RAD-PPO and RAD-DQN"). Both probes were run for seed 0 only.
# The Protected rows (not in the paper's Table 1) share one trained set of 3 members per
# seed, 50k member steps in all (its adversaries' rollouts add about 1.8× as many env steps;
# 1,920–2,017 s per set), and differ only in their test-time EXP3 rounds. Add merge-v0 with --set
# or a copy of this file where the budget allows.
version: 1
name: baselines-highway
mirrors: "Table 1's highway-fast-v0 column at 50k steps × 3 seeds: PPO, RADIAL-PPO, WocaR-PPO, CARRL (PPO, ours), RAD-PPO (discrete: ours; with the Bellman R̲, ours, and at w 0.2, one seed each), Protected (T = 1, 10, 100; discrete: ours), A2B, A3B under none, MAD ε 0.15 and PGD ε 0.1"
envs: [highway-fast-v0]
methods:
  - {name: PPO, algo: ppo}
  - {name: "CARRL (PPO, ours)", algo: carrl-ppo, from: PPO}   # the PPO row's runs: nothing trained again
  - {name: RADIAL, algo: radial-ppo}
  - {name: WocaR, algo: wocar-ppo}
  - {name: RAD, algo: rad-ppo}
  - {name: "RAD (Bellman R̲, ours)", algo: rad-ppo, set: {rad_attack_reward: bellman}}   # see the note above
  - {name: "RAD (w 0.2)", algo: rad-ppo, set: {rad_weight: 0.2}}   # the author page's 1:4 weighting of regret and reward
  - {name: "Protected†", algo: protected-ppo, rounds: 1}
  - {name: "Protected (T=10)", algo: protected-ppo, rounds: 10}
  - {name: "Protected (T=100)", algo: protected-ppo, rounds: 100, grey: true}
  - {name: A2B, algo: a2b-ppo}
  - {name: A3B, algo: a3b-ppo}
seeds: 3
steps: 50000
evaluation: {episodes: 50, seed: 0, n_envs: 10, attacks: [none, mad, pgd]}
columns: [none, mad, pgd]
