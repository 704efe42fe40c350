"""Offline goal-conditioned RL (paper sections 3.5 and 4.2): datasets (D4RL files, Minari folders,
the D4RL recipe), the learners (BC, BRAC, BCQ, BEAR, offline Decayed-HER), their trainer and
reports."""

from .datasets import (Dataset, DatasetError, Trajectory, d4rl_to_trajectories, load, read_d4rl, read_minari,
                       trajectories_to_d4rl, write_d4rl, write_minari)

__all__ = ["Dataset", "DatasetError", "Trajectory", "d4rl_to_trajectories", "load", "read_d4rl", "read_minari",
           "trajectories_to_d4rl", "write_d4rl", "write_minari"]
