"""Layer 7, evaluating runs: the attack suite, test-time adaptation (EXP3), certification,
rendering and learning curves."""
