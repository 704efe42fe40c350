"""The interfaces the trainers call, written down as :class:`typing.Protocol` classes.

A learner (:data:`dher.agents.REGISTRY`) is a :class:`GoalAgent`, a correction
(:data:`dher.corrections.REGISTRY`) a :class:`CorrectionHooks`, a goal selector
(:data:`dher.replay.selectors.REGISTRY`) a :class:`SelectorHooks`.  The trainer and the corrections use
these members and no others; ``tests/test_protocols.py`` checks every registry entry against its
protocol, member by member and argument by argument, so a new entry that misses one fails there
rather than in the middle of a run.  Subclassing :class:`~dher.agents.DDPG`,
:class:`~dher.corrections.Correction` or :class:`~dher.replay.selectors.Selector` gives all of them.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np
import torch
from torch import nn


@runtime_checkable
class GoalAgent(Protocol):
    """A goal-conditioned off-policy learner, as the online trainer, the corrections, the
    value-bias diagnostic and :class:`dher.Policy` use it."""

    obs_dim: int
    goal_dim: int
    act_dim: int
    max_u: float  #: the action bound: actions lie in [-max_u, max_u]
    gamma: float
    v_miss: float  #: the never-reaching value, MISS / (1 - gamma)
    v_hit: float  #: the value of reaching the goal at every step, HIT / (1 - gamma)
    clip: tuple[float, float] | None  #: the range TD targets are clipped to (None: no clip)
    actor: nn.Module  #: mu(preprocess(s, g)) -> action; corrections run it over segments
    actor_target: nn.Module
    critic_target: nn.Module

    @property
    def policy_critic(self) -> nn.Module:
        """The critic the actor maximises and :meth:`q_value` reads."""

    @classmethod
    def with_head(cls) -> type | None:
        """This learner with a head learning the corrected target from the plain critic's
        (``--dh-bootstrap once``); None where it has none."""

    def preprocess(self, obs: Any, g: Any, stats: list | None = None) -> torch.Tensor:
        """Clipped, normalised ``[obs, g]``, the networks' input."""

    def update_normalizers(self, obs: np.ndarray, goals: np.ndarray) -> None:
        ...

    def act(self, obs: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Deterministic actions for a batch."""

    def frozen_policy(self) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """``act`` on a copy of today's actor and statistics (collection beside updates)."""

    def q_value(self, obs: np.ndarray, g: np.ndarray, actions: np.ndarray) -> np.ndarray:
        ...

    def target_value(self, obs: np.ndarray, g: np.ndarray, actions: np.ndarray, own: np.ndarray) -> np.ndarray:
        """The target critic at the given actions, or at the target policy's where ``own``."""

    def update(self, batch: Any) -> dict[str, float]:
        """One gradient step on a relabelled batch, honouring ``batch.weight`` and the target
        hook ``batch.target``; returns metrics (``critic_loss``, ``actor_loss``, ``q_mean``,
        ``target_mean`` at least)."""

    def update_target(self) -> None:
        """Polyak-average the target networks (once per cycle)."""

    def state_dict(self) -> dict:
        ...

    def load_state_dict(self, state: dict) -> None:
        ...


@runtime_checkable
class CorrectionHooks(Protocol):
    """A hindsight-bias correction, as the trainer calls it (see :mod:`dher.corrections`)."""

    needs_finite_miss: bool  #: refuse an env whose never-reaching value is unknown
    uses_segment_pass: bool  #: runs the actor over segments (in ``--dh-precision``)

    @classmethod
    def label(cls, cfg: dict) -> str:
        """Its name in plots and tables, from a stored config."""

    @classmethod
    def check_run(cls, cfg: Any, learners: dict, selected: bool) -> None:
        """Refuse a run config it cannot accept (called for every registered correction)."""

    @classmethod
    def upgrade_config(cls, data: dict) -> None:
        """Bring a stored config of an earlier version to today's fields, in place."""

    def learner(self, agent_cls: type) -> type:
        """The learner class it trains with."""

    def reward_range(self, low: float, high: float) -> tuple[float, float]:
        ...

    def reward_scale(self, batch: Any) -> np.ndarray | None:
        """Each row's fixed factor on the env's reward (ARCHER's), or None."""

    def on_store(self, slots: np.ndarray, ctx: Any) -> None:
        ...

    def resample(self, batch: Any, ctx: Any) -> dict[str, float]:
        ...

    def apply(self, batch: Any, ctx: Any) -> dict[str, float]:
        """Change the batch before the update: rewards, ``weight``, the target hook ``target``."""

    def state_dict(self) -> dict:
        ...

    def load_state_dict(self, state: dict) -> None:
        ...


@runtime_checkable
class SelectorHooks(Protocol):
    """A goal selector, as the trainer calls it (see :mod:`dher.replay.selectors`)."""

    @classmethod
    def from_config(cls, cfg: Any) -> Any:
        ...

    def on_epoch(self, buffer: Any, rng: np.random.Generator) -> None:
        ...

    def sample(self, sampler: Any, buffer: Any, batch_size: int, rng: np.random.Generator) -> Any:
        ...

    def state_dict(self) -> dict:
        ...

    def load_state_dict(self, state: dict) -> None:
        ...
