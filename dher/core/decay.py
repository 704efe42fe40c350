"""Decayed-HER's arithmetic, written once for the online correction
(:class:`dher.corrections.DecayedHER`) and offline Decayed-HER (:mod:`dher.offline`):

- the segment sum: ``log m(e)`` before its clip is the sum, over the steps of a row's segment, of
  ``log pi(a_i | s_i, g_h) - log pi(a_i | s_i, g_o)`` (paper section 3.3: the product of per-step
  likelihood ratios);
- m(e) itself: ``min(exp(log-ratio), c)`` for relabelled rows (clipped from below at ``floor``
  where one is asked for), 1 for the others;
- the decayed target ``m y + (1 - m) v``, where ``y`` is the undecayed TD target and ``v`` the value
  the decay pulls toward (online: the never-reaching value in the ``shifted`` frame, 0 in the
  ``literal`` one; offline: ``-alpha``, the paper's section 3.5 penalty);
- the statistics of m that both log, under the same names (``dh_m_mean``, ``dh_m_below_1e-3``,
  ``dh_m_at_clip``).

Online and offline differ only in the density pi (online: the exploration Gaussian or mixture
around the deterministic actor; offline: the tanh-Gaussian policy itself) and in the array
library they run on: online arithmetic is numpy (the segment sum in float64), offline torch
(float32).  Each function takes either and keeps its precision, so both paths compute exactly
what they computed before they shared this module.
"""

from __future__ import annotations

import numpy as np
import torch

#: The names both online and offline Decayed-HER log m(e)'s distribution under.
STAT_KEYS = ("dh_m_mean", "dh_m_below_1e-3", "dh_m_at_clip")


def segment_sum(per_step, seg_row, n_rows: int):
    """Per row, the sum of ``per_step`` over its segment's steps (``seg_row[i]``: the row of step
    i); 0 for a row without steps.  numpy in, float64 out; a tensor in, a tensor of its dtype out."""
    if torch.is_tensor(per_step):
        return torch.zeros(n_rows, dtype=per_step.dtype).index_add_(0, seg_row, per_step)
    out = np.zeros(n_rows, np.float64)
    np.add.at(out, seg_row, np.asarray(per_step, np.float64))
    return out


def decay_from_log_ratio(log_ratio, relabelled: np.ndarray, c: float, floor: float = 0.0) -> np.ndarray:
    """m(e) = ``clip(exp(log_ratio), floor, c)`` for relabelled rows; 1 for the others (float32).
    ``floor = 0`` is the paper's ``(0, c]``.  ``log_ratio``: numpy or a tensor."""
    if torch.is_tensor(log_ratio):
        low = float(np.log(floor)) if floor > 0 else None
        m = torch.exp(log_ratio.clamp(min=low, max=float(np.log(c)))).numpy()
    else:
        log_m = np.minimum(log_ratio, np.log(c))
        m = np.exp(np.maximum(log_m, np.log(floor)) if floor > 0 else log_m)
    return np.where(relabelled, m, 1.0).astype(np.float32)


def decayed_target(y, m, toward: float):
    """``m y + (1 - m) toward``: the paper's ``m (r + gamma eta)`` in the frame where ``toward`` is 0
    (see :class:`dher.corrections.DecayedTarget` and offline's :func:`dher.offline.agents.offline_dh_target`)."""
    return m * y + (1.0 - m) * toward


def weight_stats(name: str, w: np.ndarray, relabelled: np.ndarray, c: float) -> dict[str, float]:
    """Distribution of a correction's per-row factor over the relabelled rows: ``NAME_mean``,
    ``NAME_below_1e-3`` and ``NAME_at_clip`` (the share at the clip ``c``); {} when none was
    relabelled.  BHER's weight and Decayed-HER's m both log it."""
    x = np.asarray(w)[np.asarray(relabelled)]
    if len(x) == 0:
        return {}
    stats = {f"{name}_mean": float(x.mean()), f"{name}_below_1e-3": float((x < 1e-3).mean())}
    stats[f"{name}_at_clip"] = float((x >= c * (1 - 1e-6)).mean())
    return stats


def decay_stats(m: np.ndarray, relabelled: np.ndarray, c: float) -> dict[str, float]:
    """m(e)'s distribution over the relabelled rows, under :data:`STAT_KEYS`."""
    return weight_stats("dh_m", m, relabelled, c)
