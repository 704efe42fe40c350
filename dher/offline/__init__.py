"""Offline goal-conditioned RL (paper sections 3.5 and 4.2): dataset files so far."""

from .datasets import (Dataset, DatasetError, Trajectory, d4rl_to_trajectories, load, read_d4rl, read_minari,
                       trajectories_to_d4rl, write_d4rl, write_minari)

__all__ = ["Dataset", "DatasetError", "Trajectory", "d4rl_to_trajectories", "load", "read_d4rl", "read_minari",
           "trajectories_to_d4rl", "write_d4rl", "write_minari"]
