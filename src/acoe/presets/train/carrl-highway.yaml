# CARRL (highway): the plain DQN preset, acting at evaluation on CROWN-IBP lower bounds of Q over the
# defender's ball ε_rob (CARRL's only hyperparameter, which its paper sweeps; no setting is published
# for this family: ε_rob 0.05 in policy-input units, the radius the other DQN baselines here train at, is this
# project's choice). Sweep it with --set carrl_eps=…, or wrap a trained DQN run with --from RUN.
version: 1
inherit: dqn-highway
defaults:
  carrl_eps: 0.05
  carrl_bound: crown-ibp
