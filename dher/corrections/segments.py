"""The actor pass over the steps of each relabelled row's segment, shared by BHER and
Decayed-HER (the segment and arithmetic readings: docs/decisions.md)."""

from __future__ import annotations

import numpy as np
import torch

from ..replay.buffer import EpisodeBuffer
from ..core.decay import segment_sum
from ..replay.her import Batch

BF16_ROWS = 512  # row quantum of the bf16 segment pass (see segment_distances)


def segments(batch: Batch, rule: str, ep_lengths: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flattened (row, episode, step) of every step i of every relabelled row's segment.

    ``to_goal``: t .. j-1 (j the goal's step; t alone when the goal is not later in the same
    episode); ``step``: t alone; ``episode``: every stored step 0 .. L-1 of the row's episode,
    as BHER sums (``ep_lengths[B]``: L of each row's episode).  Only valid steps are listed (no
    padding); rows that were not relabelled have none.
    """
    rows = np.flatnonzero(batch.relabelled)
    t = batch.t[rows]
    same_ep = batch.goal_episode[rows] == batch.episode[rows]
    j = batch.goal_index[rows]
    start = t
    if rule == "to_goal":
        length = np.where(same_ep & (j > t), j - t, 1)
    elif rule == "step":
        length = np.ones_like(t)
    elif rule == "episode":
        if ep_lengths is None:
            raise ValueError("the episode segment needs the episodes' lengths")
        length = np.asarray(ep_lengths)[rows].astype(t.dtype)
        start = np.zeros_like(t)
    else:
        raise ValueError(f"unknown segment rule {rule!r}")
    seg_row = np.repeat(rows, length)
    starts = np.cumsum(length) - length
    offset = np.arange(length.sum()) - np.repeat(starts, length)
    step = np.repeat(start, length) + offset
    return seg_row, batch.episode[seg_row], step


def segment_distances(actor, buffer: EpisodeBuffer, batch: Batch, seg_row, seg_ep, seg_step,
                      preprocess, precision: str = "fp32") -> tuple[np.ndarray, np.ndarray]:
    """Per segment step, float32: ``||a_i - mu(s_i, g_o)||^2`` and ``||a_i - mu(s_i, g_h)||^2``,
    from one batched actor pass over both goals (under bfloat16 autocast if ``precision='bf16'``)."""
    obs = buffer.obs[seg_ep, seg_step]
    act = torch.as_tensor(buffer.actions[seg_ep, seg_step])
    g_h = batch.g[seg_row]
    g_o = buffer.g[seg_ep, seg_step]
    n = len(seg_row)
    with torch.no_grad():
        x = torch.cat([preprocess(obs, g_h), preprocess(obs, g_o)])
        if precision != "bf16":
            mu = actor(x)
        else:
            # oneDNN's bf16 kernels are built per row count: a new count every batch costs
            # more than the pass itself, so the rows are zero-padded to a multiple of BF16_ROWS
            x = torch.cat([x, x.new_zeros((-len(x)) % BF16_ROWS, x.shape[1])])
            with torch.autocast("cpu", dtype=torch.bfloat16):
                mu = actor(x)
            mu = mu[: 2 * n].float()
        d_h = (act - mu[:n]).pow(2).sum(-1)
        d_o = (act - mu[n:]).pow(2).sum(-1)
    return d_o.numpy(), d_h.numpy()


def segment_distance_gap(actor, buffer: EpisodeBuffer, batch: Batch, rule: str, preprocess,
                         precision: str = "fp32") -> np.ndarray:
    """``sum_i ||a_i - mu(s_i, g_o)||^2 - ||a_i - mu(s_i, g_h)||^2`` per row (0 if not relabelled):
    a sum of squared distances, which a Gaussian density turns into a log-ratio (times
    ``1 / (2 sigma^2)``) and BHER scales by its ``r_bias``."""
    seg_row, seg_ep, seg_step = segments(batch, rule, buffer.lengths[batch.episode])
    if not len(seg_row):
        return np.zeros(len(batch), np.float64)
    d_o, d_h = segment_distances(actor, buffer, batch, seg_row, seg_ep, seg_step, preprocess, precision)
    return segment_sum(d_o - d_h, seg_row, len(batch))


def segment_distance_gap_naive(actor, buffer: EpisodeBuffer, batch: Batch, rule: str, preprocess) -> np.ndarray:
    """Reference implementation, one row at a time; used to test :func:`segment_distance_gap`."""
    out = np.zeros(len(batch), np.float64)
    for r in range(len(batch)):
        if not batch.relabelled[r]:
            continue
        e, t, j = batch.episode[r], batch.t[r], batch.goal_index[r]
        same = batch.goal_episode[r] == e
        stop = j if (rule == "to_goal" and same and j > t) else t + 1
        start = t
        if rule == "episode":
            start, stop = 0, buffer.lengths[e]
        total = 0.0
        for i in range(start, stop):
            a = torch.as_tensor(buffer.actions[e, i])
            with torch.no_grad():
                mu_h = actor(preprocess(buffer.obs[e, i][None], batch.g[r][None]))[0]
                mu_o = actor(preprocess(buffer.obs[e, i][None], buffer.g[e, i][None]))[0]
            total += float((a - mu_o).pow(2).sum() - (a - mu_h).pow(2).sum())
        out[r] = total
    return out
