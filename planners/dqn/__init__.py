"""Learned planners: the paper's DQN (four moves) and a target-picking variant, with training."""
