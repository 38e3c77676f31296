"""Layer 6, training runs: config, run directories, the Agent, training, SB3 import, the results
database and BCL's curriculum."""
