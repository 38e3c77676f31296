"""Layer 0, no RL: errors, coercion of user values, files written atomically, locks, paths, progress, threads."""
