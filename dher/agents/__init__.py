"""Goal-conditioned off-policy agents.  Each has ``update(batch) -> metrics`` (honouring the
batch's optional ``weight`` and ``decay``), ``act``, ``update_target`` and a state dict; a new
learner is its file and one line in :data:`REGISTRY` (docs/extending.md)."""

from .ddpg import DDPG, DDPGConfig
from .td3 import TD3, TD3Config

#: Every learner by its ``--algo`` name: (agent class, its config dataclass).
REGISTRY = {
    "ddpg": (DDPG, DDPGConfig),
    "td3": (TD3, TD3Config),
}
ALGOS = tuple(REGISTRY)

__all__ = ["ALGOS", "DDPG", "DDPGConfig", "REGISTRY", "TD3", "TD3Config"]
