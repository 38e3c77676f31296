"""The paper's method (C-ACoE): its blocks (eq:c-acoe), A2B/A3B beliefs, δ-PPO, δ-DQN and the
LSTM variant."""
