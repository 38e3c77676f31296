"""Layer 2, environments: the factory and env families, the fast highway paths, the episode loop."""
