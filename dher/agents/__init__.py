"""Goal-conditioned off-policy agents."""

from .ddpg import DDPG, DDPGConfig

__all__ = ["DDPG", "DDPGConfig"]
