"""The interface of a correction: the hooks the trainer calls (its protocol is
:class:`dher.core.protocols.CorrectionHooks`) and the context they receive."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from ..replay.buffer import EpisodeBuffer
from ..core.decay import weight_stats  # noqa: F401  (the corrections' name for it)
from ..core.nets import require_bf16
from ..replay.her import Batch

if TYPE_CHECKING:
    from .config import CorrectionConfig

@dataclass
class Context:
    """What a correction may use, besides the batch.

    agent: the learner (``actor`` and ``preprocess`` are read); buffer: the replay buffer;
    max_u: the action bound; random_eps: the exploration's share of uniform actions;
    reward_fn: the env's vectorised reward; reward_hit: its reward for a reached goal;
    resample: ``resample(n) -> Batch`` of n fresh rows from the plain HER sampler;
    gamma: the discount; v_miss: the never-reaching value; replay_k: HER's relabel ratio;
    rng: the run's generator; regoal: ``regoal(batch, rows)`` draws a new hindsight goal, by the
    sampler's strategy, for ``rows`` of ``batch`` in place, keeping their transitions.
    """

    agent: Any
    buffer: EpisodeBuffer
    max_u: float
    random_eps: float
    reward_fn: Callable
    reward_hit: float
    resample: Callable[[int], Batch]
    gamma: float = 0.98
    v_miss: float = -50.0
    replay_k: float = 4.0
    rng: Any = None
    regoal: Callable[[Batch, np.ndarray], None] | None = None


class Correction:
    """A hindsight-bias correction.  Subclasses override what they change; the defaults are HER's."""

    #: a finite never-reaching value is needed (Decayed-HER decays toward it)
    needs_finite_miss = False

    #: the correction runs the actor over segments (in ``--dh-precision``)
    uses_segment_pass = False

    #: the config fields only this correction reads (a name ending in ``_``: every field it begins), so
    #: that one given to a run of another correction is said to do nothing (:func:`dher.online.config.idle_fields`)
    fields: tuple[str, ...] = ()

    def __init__(self, cfg: CorrectionConfig):
        self.cfg = cfg
        if cfg.dh_precision == "bf16" and self.uses_segment_pass:
            require_bf16("--dh-precision")

    @classmethod
    def label(cls, cfg: dict) -> str:
        """The correction's name in plots and tables, from a run's stored config (a plain dict,
        possibly written by an earlier version: read fields with their defaults)."""
        return str(cfg.get("correction", "her")).upper()

    @classmethod
    def upgrade_config(cls, data: dict) -> None:
        """Bring a stored config of an earlier version of dher to today's fields, in place (most
        corrections have nothing to bring)."""

    @classmethod
    def check_run(cls, cfg: Any, learners: dict[str, tuple[type, type]], selected: bool) -> None:
        """Raise ValueError for a run config this correction cannot accept: called for every
        registered correction, ``selected`` for the one the run uses (a correction's own options
        may be refused when another one is selected); ``learners`` is the learner registry."""

    def learner(self, agent_cls: type) -> type:
        """The learner class this correction trains with (default: the configured one; a correction
        whose target needs another learner returns it, so that the trainer knows no correction)."""
        return agent_cls

    def reward_range(self, low: float, high: float) -> tuple[float, float]:
        """The per-step reward range after the correction (the target clip follows it)."""
        return low, high

    def reward_scale(self, batch: Batch) -> np.ndarray | None:
        """Each row's fixed factor on the env's reward, where the correction multiplies rewards by
        constants (ARCHER), so that its critic learns values on that scale; None: the env's own
        scale.  The value-bias diagnostic divides Q by it to compare Q with the env's returns.
        (BHER's weights are not such a factor: they are its correction of the value.)"""
        return None

    def on_store(self, slots: np.ndarray, ctx: Context) -> None:
        """Called when new episodes were written to the buffer slots ``slots``."""

    def state_dict(self) -> dict:
        """What a checkpoint must keep of the correction (most keep nothing)."""
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass

    def resample(self, batch: Batch, ctx: Context) -> dict[str, float]:
        """Replace rows of ``batch`` in place (before ``apply``); returns stats to log."""
        return {}

    def apply(self, batch: Batch, ctx: Context) -> dict[str, float]:
        """Change ``batch`` in place before the update (rewards, ``weight``, ``decay``); returns stats."""
        return {}
