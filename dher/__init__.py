"""dher: goal-conditioned RL with hindsight relabelling and hindsight-bias corrections.

Implements Decayed Hindsight Experience Replay (Feng 2022, Machines 10, 856) and the
baselines it is compared with.  The package follows the data, from env to update:

- ``envs``: make and describe any Gymnasium goal env (the lean Fetch step, the stochastic testbed);
- ``replay``: the episode buffer, hindsight relabelling, goal selectors (CHER, MEP);
- ``corrections``: the hindsight-bias corrections (HER, ARCHER, Filtered-HER, BHER, Decayed-HER);
- ``agents``: the learners (DDPG, TD3), which know no correction (``core.protocols``);
- ``online``: rollouts, the env group, the trainer, the value-bias diagnostic, the run config;
- ``offline``: datasets, offline learners (BC, BRAC, BCQ, BEAR, offline Decayed-HER), their trainer;
- ``compare``: several runs (variants x seeds) and their reports; ``plots``: curves and tables;
- ``core``: what every layer shares (fields, networks, normalisers, run folders, guards, Decayed-HER's
  arithmetic, the protocols);
- ``api`` (``dher.learn``, ``dher.load``, ...) and ``cli`` on top.

The layers are import-linter contracts in pyproject.toml, checked by ``tests/test_layers.py``.
"""

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

from .api import Policy, RunResult, evaluate, learn, learn_offline, load, resume, resume_offline
from .core.normalizer import Normalizer
from .envs.goal import GoalEnvError, GoalEnvSpec, PointGoalEnv, make_env
from .replay.buffer import EpisodeBuffer, Episodes
from .replay.her import Batch, HindsightSampler

#: Modules that moved when the package took its layered layout (issue 27), by their old names.
MOVED = {
    "dher.fields": "dher.core.fields", "dher.nets": "dher.core.nets", "dher.normalizer": "dher.core.normalizer",
    "dher.runio": "dher.core.runio", "dher.guards": "dher.core.guards", "dher.decay": "dher.core.decay",
    "dher.protocols": "dher.core.protocols", "dher.pool": "dher.compare.pool",
    "dher.lean_fetch": "dher.envs.lean_fetch", "dher.stochastic": "dher.envs.stochastic",
    "dher.buffer": "dher.replay.buffer", "dher.her": "dher.replay.her", "dher.selectors": "dher.replay.selectors",
    "dher.train": "dher.online.train", "dher.rollout": "dher.online.rollout", "dher.vecenv": "dher.online.vecenv",
    "dher.diagnostic": "dher.online.diagnostic", "dher.config": "dher.online.config",
    "dher.experiments": "dher.compare.online", "dher.offline.experiments": "dher.compare.offline",
}


class _MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """``import dher.train`` (an old name) gives the module under its new name, with a
    DeprecationWarning: code written against the old layout keeps working."""

    def find_spec(self, name, path=None, target=None):
        return importlib.util.spec_from_loader(name, self) if name in MOVED else None

    def create_module(self, spec):
        warnings.warn(f"{spec.name} is now {MOVED[spec.name]}", DeprecationWarning, stacklevel=2)
        module = importlib.import_module(MOVED[spec.name])
        self._spec = module.__spec__
        return module

    def exec_module(self, module):
        module.__spec__ = self._spec  # the module keeps its own spec (importlib set the alias's)


sys.meta_path.append(_MovedModules())

__version__ = "0.1.0"

__all__ = ["Batch", "EpisodeBuffer", "Episodes", "GoalEnvError", "GoalEnvSpec", "HindsightSampler",
           "Normalizer", "Policy", "PointGoalEnv", "RunResult", "evaluate", "learn", "learn_offline", "load", "make_env",
           "resume", "resume_offline",
           "__version__"]
