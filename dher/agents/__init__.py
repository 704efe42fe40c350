"""Goal-conditioned off-policy learners, each a :class:`dher.core.protocols.GoalAgent`:
``update(batch) -> metrics`` (honouring the batch's optional ``weight`` and target hook
``target``, and knowing no correction), ``act``, ``update_target`` and a state dict.  A new learner
is its file and a line in :data:`REGISTRY`, with its own parameters a section of the run config
(docs/extending.md)."""

from .ddpg import DDPG, DDPGConfig
from .once import DDPGOnce
from .td3 import TD3, TD3Config

DDPG.head_learner = DDPGOnce  # DDPG's head variant (DDPGOnce inherits the link: its own head is itself)

#: Every learner by its ``--algo`` name: (agent class, its config dataclass).
REGISTRY = {
    "ddpg": (DDPG, DDPGConfig),
    "td3": (TD3, TD3Config),
}
ALGOS = tuple(REGISTRY)

__all__ = ["ALGOS", "DDPG", "DDPGConfig", "DDPGOnce", "REGISTRY", "TD3", "TD3Config"]
