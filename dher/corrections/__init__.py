"""Hindsight-bias corrections (paper Table 1): one file each, behind one interface.

A correction is a :class:`~dher.corrections.base.Correction` in :data:`REGISTRY`: it may widen
the reward range (``reward_range``), resample rows of a batch (``resample``) and change the
batch before the update (``apply``: its rewards, its optional per-row ``weight``, or its target
hook ``target``, which the learner applies to its TD target); every learner has a single
``update(batch)`` that honours them and knows no correction (dher/core/protocols.py).  Adding a
correction is one file with a subclass and one line in :data:`REGISTRY` (docs/extending.md).
The formulas stay pure functions on arrays, each tested by hand.

Each correction changes how a relabelled sample enters the critic update:

- ``her``: nothing (Andrychowicz et al. 2017).
- ``archer`` (Lanka & Wu 2018): rewards of real rows are scaled by ``lambda_real`` and of
  hindsight rows by ``lambda_hindsight``.  Decision: with the {-1, 0} rewards of these tasks,
  "aggressive" hindsight rewards must be numerically greater (less negative) than real ones,
  so the defaults scale real rewards by 2.0 and hindsight rewards by 1.0 (the two factors of
  the public runs).  The reward range, and with it the target clip, is scaled by the factors.
- ``filtered`` (Filtered-HER): a relabelled row whose hindsight goal was already achieved
  before the action (``reward_fn(ag_t, g_h)`` equals the env's reward for a reached goal) is
  rejected and resampled.
- ``bher`` (Bai et al. 2021) as its public code runs it: a per-row weight
  ``w = clip(exp(r_bias * sum_i ||mu_o - u_i||^2 - ||mu_h - u_i||^2), low, high)`` over every
  step of the row's episode changes the *rewards*: by default the real rows' rewards are divided
  by the relabelled rows' mean w ("batch projection"), or every reward is multiplied by its w
  (``bher_mode = multiply``); see :mod:`dher.corrections.bher` for the source.
- ``decayed`` (the paper, section 3.3): ``m(e) = min(exp(sum_i log pi(a_i|s_i,g_h) -
  log pi(a_i|s_i,g_o)), c)`` and the target ``m * (r + gamma * eta(e'))``, see
  :func:`decayed_target` for the sign convention.

The points where the paper is ambiguous, the readings dher offers as options (``dh_frame``,
``dh_density``, ``dh_segment``, ``dh_reduce``, ``dh_bootstrap``, ``dh_timing``, ``dh_precision``) and
the evidence that chose each default are written down in docs/decisions.md ("Decayed hindsight");
each reading is tested.
"""

from __future__ import annotations

from .archer import ARCHER, archer_rewards
from .base import Context, Correction, weight_stats
from .bher import BHER, bher_rewards, bher_weight
from .config import (BHER_MODES, BOOTSTRAPS, DENSITIES, FRAME_BEFORE_CHOICE, FRAMES, PRECISIONS, REDUCTIONS,
                     SEGMENT_RULES, CorrectionConfig)
from .decayed import DecayedHER, DecayedTarget, decay_factor, decay_from_log_ratio, decayed_target, dh_log_ratio, mixture_log_density
from .filtered import Filtered, filtered_rejects
from .her import HER
from ..core.fields import choice
from .segments import BF16_ROWS, segment_distances, segment_distance_gap, segment_distance_gap_naive, segments

#: Every correction by its ``--correction`` name.  A new correction: its file, and a line here.
REGISTRY: dict[str, type[Correction]] = {
    "her": HER,
    "archer": ARCHER,
    "filtered": Filtered,
    "bher": BHER,
    "decayed": DecayedHER,
}
CORRECTIONS = tuple(REGISTRY)


def make(cfg: CorrectionConfig) -> Correction:
    """The correction that ``cfg.correction`` names, configured by ``cfg``."""
    choice(cfg, "correction", tuple(REGISTRY))
    cfg.validate()
    return REGISTRY[cfg.correction](cfg)


__all__ = ["ARCHER", "BF16_ROWS", "BHER", "BHER_MODES", "BOOTSTRAPS", "bher_rewards", "CORRECTIONS", "DENSITIES", "FRAME_BEFORE_CHOICE", "FRAMES", "HER", "PRECISIONS", "REDUCTIONS", "REGISTRY",
           "SEGMENT_RULES", "Context", "Correction", "CorrectionConfig", "DecayedHER", "DecayedTarget", "Filtered", "archer_rewards",
           "bher_weight", "decay_factor", "decay_from_log_ratio", "decayed_target", "dh_log_ratio", "filtered_rejects",
           "make", "mixture_log_density", "segment_distances", "segment_distance_gap", "segment_distance_gap_naive",
           "segments", "weight_stats"]
