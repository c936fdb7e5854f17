"""Evaluation: the paper's simulation experiments as commands (ATE per terrain, circle
following, dribble-and-stop, learning curves) and a report of several policies."""
