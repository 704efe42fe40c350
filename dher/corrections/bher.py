"""BHER (Bai et al. 2021, "Addressing Hindsight Bias in Multigoal Reinforcement Learning") as
its public code runs it (``review-anon/BHER``, stored as ``Baichenjia/BHER``: the rule is
``DDPG.recompute_reward`` in ``BHER/bher/ddpg.py``, fed by ``BHER/bher/her.py``, with the
defaults of ``BHER/bher/experiment/train.py``).

For every row of a batch, over *every* stored step i of the row's episode, with u_i the stored
action and the online actor under the episode's own goal (mu_o) and under the row's goal (mu_h):

    r_b = r_bias * sum_i (||mu_o(s_i) - u_i||^2 - ||mu_h(s_i) - u_i||^2),   w = clip(exp(r_b), low, high)

(a row that keeps its own goal has r_b = 0 and w = 1).  Then, on the rewards, never on loss weights:

- ``projection`` (the public default, "batch projection"): the rewards of the rows that keep
  their own goal are divided by the mean w of the relabelled rows;
- ``multiply`` (the public ``--ismuti``): every row's reward is multiplied by its w.

The critic target is the reference HER's clipped one.  Public defaults: r_bias = 0.002, clip
[0, 10], projection; their README runs the Egg tasks with r_bias 0.001 and high 5.
"""

from __future__ import annotations

import numpy as np

from ..replay.her import Batch
from .base import Context, Correction, weight_stats
from .config import BHER_MODES
from .segments import segment_distance_gap



def bher_weight(sq_ratio: np.ndarray, relabelled: np.ndarray, r_bias: float, low: float, high: float) -> np.ndarray:
    """``clip(exp(r_bias * sq_ratio), low, high)`` for relabelled rows, 1 for the others (their
    r_b is 0 by construction: the goal is the episode's own)."""
    w = np.clip(np.exp(r_bias * sq_ratio), low, high)
    return np.where(relabelled, w, 1.0)


def bher_rewards(reward: np.ndarray, w: np.ndarray, relabelled: np.ndarray, mode: str) -> np.ndarray:
    """The rewards after BHER: ``projection`` divides the real rows' rewards by the mean weight of
    the relabelled rows (unchanged when the batch has none); ``multiply`` scales every row by w."""
    if mode == "multiply":
        return (reward * w).astype(np.float32)
    if mode != "projection":
        raise ValueError(f"bher_mode must be one of {', '.join(BHER_MODES)}, got {mode!r}")
    if not relabelled.any():
        return reward.astype(np.float32)
    return np.where(relabelled, reward, reward / w[relabelled].mean()).astype(np.float32)


class BHER(Correction):
    fields = ("bher_", "dh_precision")

    @classmethod
    def label(cls, cfg: dict) -> str:
        mode = cfg.get("bher_mode", "projection")
        return "BHER" if mode == "projection" else f"BHER ({mode})"

    uses_segment_pass = True

    def apply(self, batch: Batch, ctx: Context) -> dict[str, float]:
        c = self.cfg
        sq = segment_distance_gap(ctx.agent.actor, ctx.buffer, batch, "episode", ctx.agent.preprocess, c.dh_precision)
        w = bher_weight(sq, batch.relabelled, c.bher_r_bias, c.bher_clip_low, c.bher_clip_high)
        batch.reward = bher_rewards(batch.reward, w, batch.relabelled, c.bher_mode)
        stats = weight_stats("bher_w", w.astype(np.float32), batch.relabelled, c.bher_clip_high)
        if c.bher_mode == "projection" and batch.relabelled.any():
            stats["bher_projection"] = float(w[batch.relabelled].mean())
        return stats
