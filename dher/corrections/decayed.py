"""Decayed-HER (paper sections 3.3-3.4): ``m(e)`` from the policy's density over the segment,
and the target decayed toward the never-reaching value (decisions 1-6 of the package docstring)."""

from __future__ import annotations

import numpy as np
import torch

from ..buffer import EpisodeBuffer
from ..her import Batch
from .base import Context, Correction, CorrectionConfig, weight_stats
from .segments import segment_distances, segments


def mixture_log_density(sq_dist: np.ndarray, sigma: float, random_eps: float, max_u: float, act_dim: int):
    """``log[(1 - eps) N(a; mu, sigma^2 I) + eps U(a; [-max_u, max_u]^A)]`` from ``||a - mu||^2``."""
    log_gauss = -sq_dist / (2.0 * sigma**2) - 0.5 * act_dim * np.log(2.0 * np.pi * sigma**2)
    if random_eps <= 0.0:
        return log_gauss
    return np.logaddexp(np.log1p(-random_eps) + log_gauss, np.log(random_eps) - act_dim * np.log(2.0 * max_u))


def dh_log_ratio(actor, buffer: EpisodeBuffer, batch: Batch, cfg: CorrectionConfig, preprocess, sigma: float,
                 random_eps: float, max_u: float) -> np.ndarray:
    """Decayed-HER's per-row ``log pi(segment | g_h) - log pi(segment | g_o)`` under the configured
    density (``dh_density``), segment (``dh_segment``) and reduction (``dh_reduce``); 0 for real rows."""
    seg_row, seg_ep, seg_step = segments(batch, cfg.dh_segment, buffer.lengths[batch.episode])
    out = np.zeros(len(batch), np.float64)
    if not len(seg_row):
        return out
    d_o, d_h = segment_distances(actor, buffer, batch, seg_row, seg_ep, seg_step, preprocess, cfg.dh_precision)
    if cfg.dh_density == "gaussian":
        np.add.at(out, seg_row, (d_o - d_h).astype(np.float64))
        out /= 2.0 * sigma**2
    elif cfg.dh_density == "scaled":  # BHER's scale: a temperature instead of 1 / (2 sigma^2)
        np.add.at(out, seg_row, (d_o - d_h).astype(np.float64))
        out *= cfg.dh_temperature
    else:
        act_dim = buffer.actions.shape[-1]
        d_o, d_h = d_o.astype(np.float64), d_h.astype(np.float64)
        terms = (mixture_log_density(d_h, sigma, random_eps, max_u, act_dim)
                 - mixture_log_density(d_o, sigma, random_eps, max_u, act_dim))
        np.add.at(out, seg_row, terms)
    if cfg.dh_reduce == "mean":
        out /= np.maximum(np.bincount(seg_row, minlength=len(batch)), 1)
    return out


def decay_factor(sq_ratio: np.ndarray, relabelled: np.ndarray, sigma: float, c: float) -> np.ndarray:
    """m(e) = min(exp(sq_ratio / (2 sigma^2)), c) for relabelled rows; 1 for real rows."""
    return decay_from_log_ratio(sq_ratio / (2.0 * sigma**2), relabelled, c)


def decay_from_log_ratio(log_ratio: np.ndarray, relabelled: np.ndarray, c: float) -> np.ndarray:
    """m(e) = min(exp(log_ratio), c) for relabelled rows; 1 for real rows."""
    log_m = np.minimum(log_ratio, np.log(c))
    return np.where(relabelled, np.exp(log_m), 1.0).astype(np.float32)


def decayed_target(y_her: torch.Tensor, m: torch.Tensor, v_min: float) -> torch.Tensor:
    """``m * y_HER + (1 - m) * v_min``: the paper's ``m (r + gamma eta)`` on rewards shifted to
    {0, 1} and values shifted by ``-v_min = 1/(1-gamma)``, shifted back (the ``shifted`` frame).
    With ``v_min = 0`` it is the printed formula on the env's own rewards (the ``literal`` frame)."""
    return m * y_her + (1.0 - m) * v_min



class DecayedHER(Correction):
    """Sets ``batch.decay`` (m per row) and, for the ``literal`` frame, ``batch.decay_toward = 0``:
    the agent's target becomes ``m y + (1 - m) toward``, toward the never-reaching value by default."""

    def __init__(self, cfg: CorrectionConfig):
        super().__init__(cfg)
        self.needs_finite_miss = cfg.dh_frame == "shifted"

    def apply(self, batch: Batch, ctx: Context) -> dict[str, float]:
        c = self.cfg
        lr = dh_log_ratio(ctx.agent.actor, ctx.buffer, batch, c, ctx.agent.preprocess, c.dh_sigma * ctx.max_u,
                          ctx.random_eps, ctx.max_u)
        batch.decay = decay_from_log_ratio(lr, batch.relabelled, c.dh_c)
        batch.decay_toward = 0.0 if c.dh_frame == "literal" else None
        return weight_stats("dh_m", batch.decay, batch.relabelled, c.dh_c)
