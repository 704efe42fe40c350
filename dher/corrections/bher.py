"""BHER (Bai et al. 2021) as this project runs it: the critic loss of a relabelled row is weighted
by a unit-scale trajectory likelihood ratio over the Decayed-HER segment (package docstring)."""

from __future__ import annotations

import numpy as np

from ..her import Batch
from .base import Context, Correction, weight_stats
from .segments import segment_log_ratio


def bher_weight(sq_ratio: np.ndarray, relabelled: np.ndarray, clip: float) -> np.ndarray:
    """Unit-scale likelihood ratio ``exp(sq_ratio)`` clipped to [0, clip]; 1 for real rows."""
    w = np.exp(np.minimum(sq_ratio, np.log(clip)))
    return np.where(relabelled, w, 1.0).astype(np.float32)



class BHER(Correction):
    def apply(self, batch: Batch, ctx: Context) -> dict[str, float]:
        c = self.cfg
        sq = segment_log_ratio(ctx.agent.actor, ctx.buffer, batch, c.dh_segment, ctx.agent.preprocess, c.dh_precision)
        batch.weight = bher_weight(sq, batch.relabelled, c.bher_clip)
        return weight_stats("bher_w", batch.weight, batch.relabelled, c.bher_clip)
