"""Training: data generation, labelling, SL and RL training, the `sli-train` and `sli-eval` CLIs."""
