# CARRL (atari): the plain DQN preset, acting at evaluation on CROWN-IBP lower bounds of Q over the
# defender's ball ε_rob (CARRL's only hyperparameter, which its paper sweeps; no setting is published
# for this family: ε_rob 1/255 of [0, 1] pixels, the attack radius of the Atari tables, is this
# project's choice). Sweep it with --set carrl_eps=…, or wrap a trained DQN run with --from RUN.
version: 1
inherit: dqn-atari
defaults:
  carrl_eps: 0.00392156862745098
  carrl_bound: crown-ibp
