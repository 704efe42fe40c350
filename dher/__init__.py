"""dher: goal-conditioned RL with hindsight relabelling and hindsight-bias corrections.

Implements Decayed Hindsight Experience Replay (Feng 2022, Machines 10, 856) and the
baselines it is compared with.
"""

from .api import Policy, RunResult, evaluate, learn, learn_offline, load
from .buffer import EpisodeBuffer, Episodes
from .envs import GoalEnvError, GoalEnvSpec, PointGoalEnv, make_env
from .her import Batch, HindsightSampler
from .normalizer import Normalizer

__version__ = "0.1.0"

__all__ = ["Batch", "EpisodeBuffer", "Episodes", "GoalEnvError", "GoalEnvSpec", "HindsightSampler",
           "Normalizer", "Policy", "PointGoalEnv", "RunResult", "evaluate", "learn", "learn_offline", "load", "make_env",
           "__version__"]
