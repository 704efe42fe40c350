"""The interface of a correction and its configuration (see the package docstring)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..buffer import EpisodeBuffer
from ..her import Batch

SEGMENT_RULES = ("to_goal", "step", "episode")
DENSITIES = ("gaussian", "mixture", "scaled")
FRAMES = ("shifted", "literal")
BOOTSTRAPS = ("compound", "once")
TIMINGS = ("sample", "store")
REDUCTIONS = ("sum", "mean")
PRECISIONS = ("fp32", "bf16")


@dataclass
class CorrectionConfig:
    """Private parameters of each correction (paper Table 1 variants)."""

    name: str = "her"
    archer_lambda_real: float = 2.0
    archer_lambda_hindsight: float = 1.0
    filtered_max_rounds: int = 10
    bher_mode: str = "projection"
    bher_r_bias: float = 0.002
    bher_clip_low: float = 0.0
    bher_clip_high: float = 10.0
    dh_c: float = 0.99
    dh_sigma: float = 0.2
    dh_temperature: float = 0.002
    dh_frame: str = "shifted"
    dh_bootstrap: str = "compound"
    dh_timing: str = "sample"
    dh_segment: str = "to_goal"
    dh_density: str = "gaussian"
    dh_reduce: str = "sum"
    dh_precision: str = "fp32"

    def validate(self) -> None:
        from ..config import check_finite_fields, choice, require

        check_finite_fields(self)
        from . import REGISTRY

        if self.name not in REGISTRY:
            raise ValueError(f"--correction must be one of {', '.join(REGISTRY)}, got {self.name!r}")
        choice(self, "dh_segment", SEGMENT_RULES)
        choice(self, "dh_density", DENSITIES)
        choice(self, "dh_frame", FRAMES)
        choice(self, "dh_bootstrap", BOOTSTRAPS)
        choice(self, "dh_timing", TIMINGS)
        if self.dh_timing == "store" and self.dh_bootstrap != "compound":
            raise ValueError("--dh-timing store stores plain rewards: it has no --dh-bootstrap once")
        require(self, "dh_temperature", self.dh_temperature > 0, "> 0")
        choice(self, "dh_reduce", REDUCTIONS)
        choice(self, "dh_precision", PRECISIONS)
        require(self, "dh_c", 0.0 < self.dh_c <= 1.0, "in (0, 1]")
        require(self, "dh_sigma", self.dh_sigma > 0, "> 0")
        from .bher import BHER_MODES

        choice(self, "bher_mode", BHER_MODES)
        require(self, "bher_r_bias", self.bher_r_bias >= 0, ">= 0")
        require(self, "bher_clip_low", self.bher_clip_low >= 0, ">= 0")
        require(self, "bher_clip_high", self.bher_clip_high > self.bher_clip_low, "> --bher-clip-low")
        require(self, "archer_lambda_real", self.archer_lambda_real > 0, "> 0")
        require(self, "archer_lambda_hindsight", self.archer_lambda_hindsight > 0, "> 0")



@dataclass
class Context:
    """What a correction may use, besides the batch.

    agent: the learner (``actor`` and ``preprocess`` are read); buffer: the replay buffer;
    max_u: the action bound; random_eps: the exploration's share of uniform actions;
    reward_fn: the env's vectorised reward; reward_hit: its reward for a reached goal;
    resample: ``resample(n) -> Batch`` of n fresh rows from the plain HER sampler;
    gamma: the discount; v_miss: the never-reaching value; replay_k: HER's relabel ratio;
    rng: the run's generator.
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


class Correction:
    """A hindsight-bias correction.  Subclasses override what they change; the defaults are HER's."""

    #: a finite never-reaching value is needed (Decayed-HER decays toward it)
    needs_finite_miss = False

    def __init__(self, cfg: CorrectionConfig):
        self.cfg = cfg

    def reward_range(self, low: float, high: float) -> tuple[float, float]:
        """The per-step reward range after the correction (the target clip follows it)."""
        return low, high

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


def weight_stats(name: str, w: np.ndarray, relabelled: np.ndarray, c: float) -> dict[str, float]:
    """Distribution of a correction's per-row factor over the relabelled rows."""
    x = w[relabelled]
    if len(x) == 0:
        return {}
    stats = {f"{name}_mean": float(x.mean()), f"{name}_below_1e-3": float((x < 1e-3).mean())}
    stats[f"{name}_at_clip"] = float((x >= c * (1 - 1e-6)).mean())
    return stats
