"""Decayed-HER (paper sections 3.3-3.4): ``m(e)`` from the policy's density over the segment,
and the target decayed toward the never-reaching value (its readings: docs/decisions.md, "Decayed hindsight")."""

from __future__ import annotations

import numpy as np
import torch

from ..replay.buffer import EpisodeBuffer
from ..core.decay import decay_from_log_ratio, decay_stats, decayed_target, segment_sum
from ..replay.her import Batch
from .base import Context, Correction
from .config import FRAME_BEFORE_CHOICE, CorrectionConfig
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
        out = segment_sum(d_o - d_h, seg_row, len(batch)) / (2.0 * sigma**2)
    elif cfg.dh_density == "scaled":  # BHER's scale: a temperature instead of 1 / (2 sigma^2)
        out = segment_sum(d_o - d_h, seg_row, len(batch)) * cfg.dh_temperature
    else:
        act_dim = buffer.actions.shape[-1]
        d_o, d_h = d_o.astype(np.float64), d_h.astype(np.float64)
        terms = (mixture_log_density(d_h, sigma, random_eps, max_u, act_dim)
                 - mixture_log_density(d_o, sigma, random_eps, max_u, act_dim))
        out = segment_sum(terms, seg_row, len(batch))
    if cfg.dh_reduce == "mean":
        out /= np.maximum(np.bincount(seg_row, minlength=len(batch)), 1)
    return out


def decay_factor(sq_ratio: np.ndarray, relabelled: np.ndarray, sigma: float, c: float) -> np.ndarray:
    """m(e) = min(exp(sq_ratio / (2 sigma^2)), c) for relabelled rows; 1 for real rows."""
    return decay_from_log_ratio(sq_ratio / (2.0 * sigma**2), relabelled, c)


class DecayedTarget:
    """Decayed-HER's target hook (``batch.target``): HER's TD target ``y`` in, ``m y + (1 - m)
    toward`` out.  ``toward`` is the never-reaching value in the ``shifted`` frame, where the
    target never rises above HER's, also without the clip (where y can fall below it and the
    convex combination would lift it: ``min(y, ...)`` is kept); it is 0 in the ``literal`` frame,
    where a decayed target may rise."""

    def __init__(self, m: np.ndarray, toward: float, never_above: bool):
        self.m, self.toward, self.never_above = m, toward, never_above

    def __call__(self, y: torch.Tensor) -> torch.Tensor:
        m = torch.as_tensor(self.m, dtype=torch.float32)
        out = decayed_target(y, m, self.toward)
        return torch.minimum(y, out) if self.never_above else out



def stored_reward(r: np.ndarray, m: np.ndarray, eta: np.ndarray, gamma: float, frame: str,
                  v_miss: float) -> np.ndarray:
    """Algorithm 1, line 16: ``r~ = m r - gamma (1 - m) eta(s', g_h, a')``, stored as a plain reward.

    ``literal``: on the env's own rewards.  ``shifted``: the same on rewards and values shifted so
    that the never-reaching value is 0 (``r - r_miss``, ``eta - v_miss``, ``r_miss = v_miss (1 -
    gamma)``), shifted back, so that ``r~ + gamma eta`` is ``m (r + gamma eta) + (1 - m) v_miss``,
    the sample-time target of the same frame.
    """
    if frame == "literal":
        return m * r - gamma * (1.0 - m) * eta
    r_miss = v_miss * (1.0 - gamma)
    return m * (r - r_miss) - gamma * (1.0 - m) * (eta - v_miss) + r_miss


class DecayedHER(Correction):
    """Sets the batch's target hook to :class:`DecayedTarget` with m per row: the learner's
    target becomes ``m y + (1 - m) toward`` (toward 0 in the ``literal`` frame, toward the
    never-reaching value in the ``shifted`` one).

    With ``dh_timing = store`` (Algorithm 1, lines 10-17) r~ is computed when an episode is
    stored instead: for every step t and each of ceil(replay_k) goals drawn by the future
    strategy, with m(e) from the actor of that moment and eta the target critic at the stored next
    action a_{t+1} (at mu'(s_T, g_h) for the last step, which the paper's loop does not store; the
    deviation keeps all T transitions, as everywhere in dher).  A replayed hindsight row then takes
    one of its step's stored goals and r~ as a plain reward, with no decay at update time.
    """

    uses_segment_pass = True
    fields = ("dh_",)

    def __init__(self, cfg: CorrectionConfig):
        super().__init__(cfg)
        self.needs_finite_miss = cfg.dh_frame == "shifted"
        self.goal_index: np.ndarray | None = None  # [episodes, T, K] stored goals (store timing)
        self.reward: np.ndarray | None = None  # [episodes, T, K] stored r~
        self.m: np.ndarray | None = None  # [episodes, T, K] m of the stored goals

    @classmethod
    def label(cls, cfg: dict) -> str:
        """``DH``, with every reading that is not the default in brackets."""
        cfg = dict(cfg)
        cls.upgrade_config(cfg)  # a config written before the frame was a choice
        opts = [f"sigma {cfg['dh_sigma']:g}"] if cfg.get("dh_sigma", 0.2) != 0.2 else []
        opts += [cfg[k] for k, default in (("dh_frame", "literal"), ("dh_bootstrap", "compound"),
                                           ("dh_timing", "sample"), ("dh_density", "gaussian"), ("dh_reduce", "sum"),
                                           ("dh_segment", "to_goal")) if cfg.get(k, default) != default]
        if cfg.get("dh_density") == "scaled":
            opts.append(f"temperature {cfg.get('dh_temperature', 0.002):g}")
        return "DH" + (f" ({', '.join(opts)})" if opts else "")

    @classmethod
    def upgrade_config(cls, data: dict) -> None:
        """A config written before ``dh_frame`` was a choice ran the only frame there was then."""
        data.setdefault("dh_frame", FRAME_BEFORE_CHOICE)

    @classmethod
    def check_run(cls, cfg, learners: dict[str, tuple[type, type]], selected: bool) -> None:
        if cfg.dh_bootstrap != "compound" and not selected:
            raise ValueError(f"--dh-bootstrap {cfg.dh_bootstrap} applies to --correction decayed only")
        if selected and cfg.dh_bootstrap == "once" and learners[cfg.algo][0].with_head() is None:
            able = ", ".join(name for name, (agent, _) in learners.items() if agent.with_head() is not None)
            raise ValueError(f"--dh-bootstrap once needs a learner with a decayed head: --algo {able}, not {cfg.algo}")

    def learner(self, agent_cls: type) -> type:
        """``--dh-bootstrap once``: the learner's head variant, whose head learns the decayed
        target from an undecayed critic (:mod:`dher.agents.once`; the config checks it has one)."""
        if self.cfg.dh_bootstrap == "once":
            return agent_cls.with_head()
        return agent_cls

    # ------------------------------------------------------------------ store timing
    def on_store(self, slots: np.ndarray, ctx: Context) -> None:
        if self.cfg.dh_timing != "store":
            return
        buf = ctx.buffer
        k = max(1, int(np.ceil(ctx.replay_k)))
        if self.goal_index is None:
            shape = (buf.max_episodes, buf.horizon, k)
            self.goal_index = np.zeros(shape, np.int64)
            self.reward = np.zeros(shape, np.float32)
            self.m = np.ones(shape, np.float32)
        slots = np.asarray(slots)
        lengths = buf.lengths[slots]
        ep = np.repeat(slots, lengths * k)
        t = np.concatenate([np.repeat(np.arange(n), k) for n in lengths]).astype(np.int64)
        n = len(t)
        j = t + 1 + (ctx.rng.random(n) * (buf.lengths[ep] - t)).astype(np.int64)  # the future strategy
        g = buf.ag[ep, j]
        batch = Batch(obs=buf.obs[ep, t], ag=buf.ag[ep, t], g=g, g_orig=buf.g[ep, t], actions=buf.actions[ep, t],
                      next_obs=buf.obs[ep, t + 1], next_ag=buf.ag[ep, t + 1],
                      reward=np.asarray(ctx.reward_fn(buf.ag[ep, t + 1], g, None), np.float32),
                      mask=1.0 - buf.terminated[ep, t].astype(np.float32), episode=ep, t=t, goal_index=j,
                      goal_episode=ep, relabelled=np.ones(n, bool))
        c = self.cfg
        lr = dh_log_ratio(ctx.agent.actor, buf, batch, c, ctx.agent.preprocess, c.dh_sigma * ctx.max_u,
                          ctx.random_eps, ctx.max_u)
        m = decay_from_log_ratio(lr, batch.relabelled, c.dh_c)
        last = t + 1 >= buf.lengths[ep]  # no stored next action: the target policy's
        eta = ctx.agent.target_value(batch.next_obs, g, buf.actions[ep, np.minimum(t + 1, buf.horizon - 1)], last)
        r_t = stored_reward(batch.reward.astype(np.float64), m.astype(np.float64), eta * batch.mask, ctx.gamma,
                            c.dh_frame, ctx.v_miss)
        kk = np.tile(np.arange(k), len(t) // k)
        self.goal_index[ep, t, kk] = j
        self.reward[ep, t, kk] = r_t
        self.m[ep, t, kk] = m

    def state_dict(self) -> dict:
        if self.goal_index is None:
            return {}
        return {"goal_index": self.goal_index, "reward": self.reward, "m": self.m}

    def load_state_dict(self, state: dict) -> None:
        if state:
            self.goal_index, self.reward, self.m = state["goal_index"], state["reward"], state["m"]

    def resample(self, batch: Batch, ctx: Context) -> dict[str, float]:
        """Store timing: relabelled rows take one of their step's stored goals and r~."""
        if self.cfg.dh_timing != "store" or self.goal_index is None:
            return {}
        rows = np.flatnonzero(batch.relabelled & (batch.goal_episode == batch.episode))
        pick = ctx.rng.integers(self.goal_index.shape[2], size=len(rows))
        ep, t = batch.episode[rows], batch.t[rows]
        batch.goal_index[rows] = self.goal_index[ep, t, pick]
        batch.g[rows] = ctx.buffer.ag[ep, batch.goal_index[rows]]
        batch.reward[rows] = self.reward[ep, t, pick]
        m = self.m[ep, t, pick]
        return decay_stats(m, np.ones(len(m), bool), self.cfg.dh_c)

    # ------------------------------------------------------------------ sample timing
    def apply(self, batch: Batch, ctx: Context) -> dict[str, float]:
        c = self.cfg
        if c.dh_timing == "store":
            return {}
        lr = dh_log_ratio(ctx.agent.actor, ctx.buffer, batch, c, ctx.agent.preprocess, c.dh_sigma * ctx.max_u,
                          ctx.random_eps, ctx.max_u)
        m = decay_from_log_ratio(lr, batch.relabelled, c.dh_c)
        literal = c.dh_frame == "literal"
        batch.target = DecayedTarget(m, 0.0 if literal else ctx.v_miss, never_above=not literal)
        return decay_stats(m, batch.relabelled, c.dh_c)
