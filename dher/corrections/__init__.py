"""Hindsight-bias corrections (paper Table 1): one file each, behind one interface.

A correction is a :class:`~dher.corrections.base.Correction` in :data:`REGISTRY`: it may widen
the reward range (``reward_range``), resample rows of a batch (``resample``) and change the
batch before the update (``apply``: its rewards, or its optional per-row ``weight`` and
``decay``); every agent has a single ``update(batch)`` that honours them.  Adding a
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

Decisions for Decayed-HER (the points where the paper is ambiguous, see docs/decisions.md), each tested:

1. Frame (``dh_frame``; sign of the decay).  The paper's target ``m (r + gamma eta)`` shrinks
   values toward 0, which with {-1, 0} rewards is the *optimistic* end.  ``literal`` (the
   default) applies it as printed, on the env's own rewards: ``y_DH = m * y_HER``, so a decayed
   hindsight target rises toward 0.  ``shifted`` applies it to the shifted reward ``r + 1`` in
   {0, 1} and value ``eta + 1/(1-gamma)`` >= 0, where 0 is "never reaches the goal"; shifting
   back gives ``y_DH = m * y_HER + (1 - m) * (-1/(1-gamma))``: a convex combination of HER's
   (clipped) target and the pessimistic value, so DH never raises a target above HER's; without
   ``clip_return`` a target can fall below -1/(1-gamma), and the agent keeps ``min(y_HER, y_DH)``
   there.  Rows that were not relabelled keep m = 1.  For an env with another reward range the
   pessimistic value is that range's never-reaching value ``MISS / (1 - gamma)``
   (``--reward-range``, measured from ``compute_reward``): 0 for the {0, 1} rewards of the mazes,
   where both frames coincide.  ``shifted`` was the default until the readings study: through
   the compounding bootstrap it erases hindsight values whatever m does (fixed point -21.4
   against HER's -4.80 on a 5-step chain with m = 0.99, gamma = 0.98), and it learnt nothing on
   the point env, the stochastic testbed or the robotics tasks, where ``literal`` learns at
   least as well as HER (docs/decisions.md, ``results/readings/``, ``results/risky/``).
2. Density.  pi(a|s,g) is the exploration Gaussian around the deterministic actor with
   std ``sigma = dh_sigma * max_u`` (default 0.2, the exploration noise):
   ``log pi(a_i|s_i,g_h) - log pi(a_i|s_i,g_o) = (||a_i - mu_o||^2 - ||a_i - mu_h||^2) / (2 sigma^2)``.
   BHER's exponent is the case ``1 / (2 sigma^2) = r_bias`` (0.002: sigma = 15.8 max_u).  With ``dh_density = mixture`` the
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

from .archer import ARCHER, archer_rewards
from .base import (BOOTSTRAPS, DENSITIES, FRAME_BEFORE_CHOICE, FRAMES, PRECISIONS, REDUCTIONS, SEGMENT_RULES, Context, Correction, CorrectionConfig,
                   weight_stats)
from .bher import BHER, BHER_MODES, bher_rewards, bher_weight
from .decayed import DecayedHER, DecayedTarget, decay_factor, decay_from_log_ratio, decayed_target, dh_log_ratio, mixture_log_density
from .filtered import Filtered, filtered_rejects
from .her import HER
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
    cfg.validate()
    return REGISTRY[cfg.correction](cfg)


__all__ = ["ARCHER", "BF16_ROWS", "BHER", "BHER_MODES", "BOOTSTRAPS", "bher_rewards", "CORRECTIONS", "DENSITIES", "FRAME_BEFORE_CHOICE", "FRAMES", "HER", "PRECISIONS", "REDUCTIONS", "REGISTRY",
           "SEGMENT_RULES", "Context", "Correction", "CorrectionConfig", "DecayedHER", "DecayedTarget", "Filtered", "archer_rewards",
           "bher_weight", "decay_factor", "decay_from_log_ratio", "decayed_target", "dh_log_ratio", "filtered_rejects",
           "make", "mixture_log_density", "segment_distances", "segment_distance_gap", "segment_distance_gap_naive",
           "segments", "weight_stats"]
