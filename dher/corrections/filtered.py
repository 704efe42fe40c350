"""Filtered-HER: a relabelled row whose goal was already achieved before the action is rejected
and resampled.

What is resampled is a reading (``filtered_resample``): ``row`` replaces the rejected row with a
whole new row of the plain HER sampler (not of a goal selector), transition and goal, so the kept
transitions lean toward those where the achieved goal moves; ``goal`` keeps the transition and
draws it a new hindsight goal by the sampler's strategy, so the transitions stay uniform and a row
whose later achieved goals all equal its own falls back to its own goal.  The rule itself (reject
``reward(ag_t, g_h) == hit``) says nothing of which; ``row`` is the default, the study's reading."""

from __future__ import annotations

import numpy as np

from ..replay.her import Batch
from .base import Context, Correction


def filtered_rejects(batch: Batch, reward_fn, hit: float = 0.0) -> np.ndarray:
    """Relabelled rows whose hindsight goal is already achieved at s_t (before the action):
    ``reward_fn(ag_t, g_h)`` is the reward of a reached goal, ``hit``."""
    already = np.asarray(reward_fn(batch.ag, batch.g, None)) == hit
    return batch.relabelled & already


class Filtered(Correction):
    fields = ("filtered_",)

    @classmethod
    def label(cls, cfg: dict) -> str:
        return "FILTERED" if cfg.get("filtered_resample", "row") == "row" else "FILTERED (goal resample)"

    def resample(self, batch: Batch, ctx: Context) -> dict[str, float]:
        """Resample rejected rows up to ``filtered_max_rounds`` times; a row still rejected keeps
        its own goal.  Logs the share of relabelled rows rejected in the first round."""
        def rejects():
            return filtered_rejects(batch, ctx.reward_fn, ctx.reward_hit)

        first = rejects()
        stats = {"filtered_rejected": float(first[batch.relabelled].mean()) if batch.relabelled.any() else 0.0}
        for _ in range(self.cfg.filtered_max_rounds):
            rows = np.flatnonzero(rejects())
            if len(rows) == 0:
                return stats
            if self.cfg.filtered_resample == "row":
                batch.replace_rows(rows, ctx.resample(len(rows)))
            elif ctx.regoal is None:
                raise ValueError("--filtered-resample goal needs a context with regoal (the trainer gives one)")
            else:
                ctx.regoal(batch, rows)
        rows = np.flatnonzero(rejects())
        if len(rows):  # still rejected: keep the row with its own goal
            batch.g[rows] = batch.g_orig[rows]
            batch.relabelled[rows] = False
            batch.goal_index[rows] = -1
            batch.goal_episode[rows] = batch.episode[rows]
            batch.reward[rows] = ctx.reward_fn(batch.next_ag[rows], batch.g[rows], None)
        return stats
