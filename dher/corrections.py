"""Hindsight-bias corrections (paper Table 1): pure functions on relabelled batches.

Each correction changes how a relabelled sample enters the critic update:

- ``her``: nothing (Andrychowicz et al. 2017).
- ``archer`` (Lanka & Wu 2018): rewards of real rows are scaled by ``lambda_real`` and of
  hindsight rows by ``lambda_hindsight``.  Decision: with the {-1, 0} rewards of these tasks,
  "aggressive" hindsight rewards must be numerically greater (less negative) than real ones,
  so the defaults scale real rewards by 2.0 and hindsight rewards by 1.0 (the two factors of
  the public runs).  The target clip range widens to ``-max(lambda) / (1 - gamma)``.
- ``filtered`` (Filtered-HER): a relabelled row whose hindsight goal was already achieved
  before the action (``reward_fn(ag_t, g_h) == 0``) is rejected and resampled.
- ``bher`` (Bai et al. 2021): the critic loss of a relabelled row is weighted by the
  trajectory likelihood ratio ``w = exp(sum_i ||a_i - mu(s_i, g_o)||^2 - ||a_i - mu(s_i, g_h)||^2)``
  clipped to ``[0, bher_clip]``, over the same segment as Decayed-HER (``dh_segment``).  The public code's extra bias term (``r_bias``) is not
  implemented: its rule is not specified in the material this project has.
- ``decayed`` (the paper, section 3.3): ``m(e) = min(exp(sum_i log pi(a_i|s_i,g_h) -
  log pi(a_i|s_i,g_o)), c)`` and the target ``m * (r + gamma * eta(e'))``, see
  :func:`decayed_target` for the sign convention.

Decisions for Decayed-HER (the points where the paper is ambiguous, see docs/decisions.md), each tested:

1. Sign.  The paper's target ``m (r + gamma eta)`` shrinks values toward 0, which with
   {-1, 0} rewards is the *optimistic* end.  The formula is applied to the shifted reward
   ``r + 1`` in {0, 1} and value ``eta + 1/(1-gamma)`` >= 0, where 0 is "never reaches the
   goal".  Shifting back gives ``y_DH = m * y_HER + (1 - m) * (-1/(1-gamma))``: a convex
   combination of HER's (clipped) target and the pessimistic value, so DH never raises a
   target above HER's; without ``clip_return`` a target can fall below -1/(1-gamma), and the
   agent keeps ``min(y_HER, y_DH)`` there.  Rows that were not relabelled keep m = 1.
   For an env with another reward range the pessimistic value is that range's never-reaching
   value ``MISS / (1 - gamma)`` (``--reward-range``, measured from ``compute_reward``): 0 for the
   {0, 1} rewards of the mazes, where the paper's formula then applies unshifted.
2. Density.  pi(a|s,g) is the exploration Gaussian around the deterministic actor with
   std ``sigma = dh_sigma * max_u`` (default 0.2, the exploration noise):
   ``log pi(a_i|s_i,g_h) - log pi(a_i|s_i,g_o) = (||a_i - mu_o||^2 - ||a_i - mu_h||^2) / (2 sigma^2)``.
   BHER's exponent is the unit-scale case ``2 sigma^2 = 1``.  With ``dh_density = mixture`` the
   density is the one that actually produced the stored actions: with probability
   ``random_eps`` a uniform action on ``[-max_u, max_u]^A``, else the Gaussian, so
   ``log pi(a) = logaddexp(log(1 - eps) + log N(a; mu, sigma^2 I), log eps - A log(2 max_u))``;
   the uniform part is a density floor, which bounds each step's log-ratio (a random action
   says nothing about the goal).  Not the default: the default reproduces the earlier runs.
3. Segment (``dh_segment``): ``to_goal`` (default) sums over the steps i = t .. j-1 that led
   from s_t to the state whose achieved goal became g_h (j = the goal's step); ``step`` uses
   i = t alone.  A goal taken from another episode or from a step <= t (strategies
   ``random``, ``episode``) uses i = t alone.
4. eta(e') is the target critic at (s', g_h, mu'(s', g_h)), computed with the current networks
   when the batch is used, inside the agent's update; m(e) uses the current actor at sample
   time.
5. Reduction (``dh_reduce``): ``sum`` (the paper's product of per-step ratios) or ``mean`` (their
   geometric mean: the per-step mean log-ratio, so that m does not shrink with segment length).
6. Arithmetic (``dh_precision``): the actor pass over all segment steps is the whole cost of
   m(e).  ``fp32`` (default) is exact; ``bf16`` runs that pass under bfloat16 autocast (the
   distances are still formed in fp32), at the price of mu being off by up to about 1e-2, which
   the segment sum and 1/(2 sigma^2) amplify: m moves by about 1e-3 on average and by up to a
   few tenths on single rows.  oneDNN builds its bf16 kernels per row count, and the count
   changes with every batch, so the bf16 pass zero-pads its rows to a multiple of
   ``BF16_ROWS``; without that the kernel set-up cost more than the pass.
   ``benchmarks/bench_corrections.py`` measures both precisions, the difference in m, and the
   floor of the fp32 pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .buffer import EpisodeBuffer
from .her import Batch

CORRECTIONS = ("her", "archer", "filtered", "bher", "decayed")
SEGMENT_RULES = ("to_goal", "step")
DENSITIES = ("gaussian", "mixture")
REDUCTIONS = ("sum", "mean")
PRECISIONS = ("fp32", "bf16")
BF16_ROWS = 512  # row quantum of the bf16 segment pass (see segment_distances)


@dataclass
class CorrectionConfig:
    """Private parameters of each correction (paper Table 1 variants)."""

    name: str = "her"
    archer_lambda_real: float = 2.0
    archer_lambda_hindsight: float = 1.0
    filtered_max_rounds: int = 10
    bher_clip: float = 1.0
    dh_c: float = 0.99
    dh_sigma: float = 0.2
    dh_segment: str = "to_goal"
    dh_density: str = "gaussian"
    dh_reduce: str = "sum"
    dh_precision: str = "fp32"

    def validate(self) -> None:
        from .config import check_finite_fields, choice, require

        check_finite_fields(self)
        if self.name not in CORRECTIONS:
            raise ValueError(f"--correction must be one of {', '.join(CORRECTIONS)}, got {self.name!r}")
        choice(self, "dh_segment", SEGMENT_RULES)
        choice(self, "dh_density", DENSITIES)
        choice(self, "dh_reduce", REDUCTIONS)
        choice(self, "dh_precision", PRECISIONS)
        require(self, "dh_c", 0.0 < self.dh_c <= 1.0, "in (0, 1]")
        require(self, "dh_sigma", self.dh_sigma > 0, "> 0")
        require(self, "bher_clip", self.bher_clip > 0, "> 0")
        require(self, "archer_lambda_real", self.archer_lambda_real > 0, "> 0")
        require(self, "archer_lambda_hindsight", self.archer_lambda_hindsight > 0, "> 0")


# --------------------------------------------------------------------------- ARCHER
def archer_rewards(reward: np.ndarray, relabelled: np.ndarray, lambda_real: float, lambda_hindsight: float):
    """Real rows' reward times lambda_real, hindsight rows' times lambda_hindsight."""
    return np.where(relabelled, lambda_hindsight * reward, lambda_real * reward).astype(np.float32)


# --------------------------------------------------------------------------- Filtered-HER
def filtered_rejects(batch: Batch, reward_fn) -> np.ndarray:
    """Relabelled rows whose hindsight goal is already achieved at s_t (before the action)."""
    already = np.asarray(reward_fn(batch.ag, batch.g, None)) == 0.0
    return batch.relabelled & already


# --------------------------------------------------------------------------- segments
def segments(batch: Batch, rule: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flattened (row, episode, step) of every step i of every relabelled row's segment.

    Only valid steps are listed (no padding); rows that were not relabelled have none.
    """
    rows = np.flatnonzero(batch.relabelled)
    t = batch.t[rows]
    same_ep = batch.goal_episode[rows] == batch.episode[rows]
    j = batch.goal_index[rows]
    if rule == "to_goal":
        length = np.where(same_ep & (j > t), j - t, 1)
    elif rule == "step":
        length = np.ones_like(t)
    else:
        raise ValueError(f"unknown segment rule {rule!r}")
    seg_row = np.repeat(rows, length)
    starts = np.cumsum(length) - length
    offset = np.arange(length.sum()) - np.repeat(starts, length)
    step = np.repeat(t, length) + offset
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


def squared_distance_ratio_terms(actor, buffer: EpisodeBuffer, batch: Batch, seg_row, seg_ep, seg_step,
                                 preprocess, precision: str = "fp32") -> np.ndarray:
    """Per segment step: ``||a_i - mu(s_i, g_o)||^2 - ||a_i - mu(s_i, g_h)||^2``."""
    d_o, d_h = segment_distances(actor, buffer, batch, seg_row, seg_ep, seg_step, preprocess, precision)
    return (d_o - d_h).astype(np.float64)


def segment_log_ratio(actor, buffer: EpisodeBuffer, batch: Batch, rule: str, preprocess,
                      precision: str = "fp32") -> np.ndarray:
    """``sum_i ||a_i - mu(s_i, g_o)||^2 - ||a_i - mu(s_i, g_h)||^2`` per row (0 if not relabelled)."""
    seg_row, seg_ep, seg_step = segments(batch, rule)
    out = np.zeros(len(batch), np.float64)
    if len(seg_row):
        terms = squared_distance_ratio_terms(actor, buffer, batch, seg_row, seg_ep, seg_step, preprocess, precision)
        np.add.at(out, seg_row, terms)
    return out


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
    seg_row, seg_ep, seg_step = segments(batch, cfg.dh_segment)
    out = np.zeros(len(batch), np.float64)
    if not len(seg_row):
        return out
    d_o, d_h = segment_distances(actor, buffer, batch, seg_row, seg_ep, seg_step, preprocess, cfg.dh_precision)
    if cfg.dh_density == "gaussian":
        np.add.at(out, seg_row, (d_o - d_h).astype(np.float64))
        out /= 2.0 * sigma**2
    else:
        act_dim = buffer.actions.shape[-1]
        d_o, d_h = d_o.astype(np.float64), d_h.astype(np.float64)
        terms = (mixture_log_density(d_h, sigma, random_eps, max_u, act_dim)
                 - mixture_log_density(d_o, sigma, random_eps, max_u, act_dim))
        np.add.at(out, seg_row, terms)
    if cfg.dh_reduce == "mean":
        out /= np.maximum(np.bincount(seg_row, minlength=len(batch)), 1)
    return out


def segment_log_ratio_naive(actor, buffer: EpisodeBuffer, batch: Batch, rule: str, preprocess) -> np.ndarray:
    """Reference implementation, one row at a time; used to test :func:`segment_log_ratio`."""
    out = np.zeros(len(batch), np.float64)
    for r in range(len(batch)):
        if not batch.relabelled[r]:
            continue
        e, t, j = batch.episode[r], batch.t[r], batch.goal_index[r]
        same = batch.goal_episode[r] == e
        stop = j if (rule == "to_goal" and same and j > t) else t + 1
        total = 0.0
        for i in range(t, stop):
            a = torch.as_tensor(buffer.actions[e, i])
            with torch.no_grad():
                mu_h = actor(preprocess(buffer.obs[e, i][None], batch.g[r][None]))[0]
                mu_o = actor(preprocess(buffer.obs[e, i][None], buffer.g[e, i][None]))[0]
            total += float((a - mu_o).pow(2).sum() - (a - mu_h).pow(2).sum())
        out[r] = total
    return out


# --------------------------------------------------------------------------- BHER and DH
def bher_weight(sq_ratio: np.ndarray, relabelled: np.ndarray, clip: float) -> np.ndarray:
    """Unit-scale likelihood ratio ``exp(sq_ratio)`` clipped to [0, clip]; 1 for real rows."""
    w = np.exp(np.minimum(sq_ratio, np.log(clip)))
    return np.where(relabelled, w, 1.0).astype(np.float32)


def decay_factor(sq_ratio: np.ndarray, relabelled: np.ndarray, sigma: float, c: float) -> np.ndarray:
    """m(e) = min(exp(sq_ratio / (2 sigma^2)), c) for relabelled rows; 1 for real rows."""
    return decay_from_log_ratio(sq_ratio / (2.0 * sigma**2), relabelled, c)


def decay_from_log_ratio(log_ratio: np.ndarray, relabelled: np.ndarray, c: float) -> np.ndarray:
    """m(e) = min(exp(log_ratio), c) for relabelled rows; 1 for real rows."""
    log_m = np.minimum(log_ratio, np.log(c))
    return np.where(relabelled, np.exp(log_m), 1.0).astype(np.float32)


def decayed_target(y_her: torch.Tensor, m: torch.Tensor, v_min: float) -> torch.Tensor:
    """``m * y_HER + (1 - m) * v_min``: the paper's ``m (r + gamma eta)`` on rewards shifted to
    {0, 1} and values shifted by ``-v_min = 1/(1-gamma)``, shifted back."""
    return m * y_her + (1.0 - m) * v_min


def weight_stats(name: str, w: np.ndarray, relabelled: np.ndarray, c: float) -> dict[str, float]:
    """Distribution of a correction's per-row factor over the relabelled rows."""
    x = w[relabelled]
    if len(x) == 0:
        return {}
    stats = {f"{name}_mean": float(x.mean()), f"{name}_below_1e-3": float((x < 1e-3).mean())}
    stats[f"{name}_at_clip"] = float((x >= c * (1 - 1e-6)).mean())
    return stats
