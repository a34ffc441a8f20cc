"""Training and rendering runs: configs, checkpoints, the optimisation loop."""
