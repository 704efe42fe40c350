"""Goal-conditioned off-policy agents."""

from .ddpg import DDPG, DDPGConfig
from .td3 import TD3, TD3Config

ALGOS = ("ddpg", "td3")

__all__ = ["ALGOS", "DDPG", "DDPGConfig", "TD3", "TD3Config"]
