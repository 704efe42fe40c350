"""A static replay buffer over a dataset's trajectories, plain or goal-conditioned (paper
sections 3.5 and 4.2.1: "we adopt a goal-conditioned policy and random sample states with high
accumulated rewards as goals").

Observations are normalised by the dataset's per-dimension mean and standard deviation (the
same statistics at evaluation).  Goal-conditioned sampling, for a step ``t`` of trajectory ``i``:

- the *original* goal ``g_o`` is a state drawn uniformly from the ``goal_top_frac`` trajectories
  of highest return (normalised, the goal space being the normalised state);
- with probability ``relabel_p`` the sample is a *hindsight* sample: its goal is ``g_h``, the
  state ``L`` steps later in the same trajectory, ``L`` uniform in ``1..min(window, T_i - t)``
  (the future strategy restricted to a window, so that the segment whose likelihood ratio
  gives m stays short); otherwise its goal is ``g_o``;
- the reward is the dataset's external reward plus ``goal_reward_weight`` times the sparse
  goal signal ``0`` if the next state is within ``goal_tol`` of the goal, ``-1`` otherwise;
  the distance is the root-mean-square over dimensions of the normalised states.

:func:`segment_m` gives offline Decayed-HER's
``m(e) = min(exp(sum_{j=t}^{t+L-1} log pi(a_j | s_j, g_h) - log pi(a_j | s_j, g_o)), c)`` with the
current policy's density (a tanh-Gaussian, so no exploration-scale parameter is needed).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ..core.decay import decay_from_log_ratio, segment_sum
from .datasets import Trajectory


def _moments(x: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    """The normaliser's mean and std (+ 1e-3) of ``x``'s rows (float32).  Where float32 overflows
    (the squares of values near 1e20: the std became inf and every normalised input 0, a run that
    trained on nothing without a word) they are summed in float64; moments beyond float32 even
    so are refused.  Other data get the float32 moments they always had (runs stay as they were)."""
    with np.errstate(over="ignore", invalid="ignore"):
        mean, std = x.mean(0), x.std(0) + np.float32(1e-3)
    if np.all(np.isfinite(mean)) and np.all(np.isfinite(std)):
        return mean, std
    x64 = np.asarray(x, np.float64)
    mean, std = x64.mean(0), x64.std(0) + 1e-3
    with np.errstate(over="ignore"):
        mean, std = mean.astype(np.float32), std.astype(np.float32)
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(std))):
        raise ValueError(f"the dataset's {what} reach {np.abs(x64).max():.3g}: their mean or spread is beyond "
                         "float32, so they cannot be normalised (rescale them)")
    return mean, std


@dataclass
class OfflineBatch:
    """A sampled offline batch, in the online batch's words (:class:`dher.replay.her.Batch`): ``actions``,
    ``reward``, ``mask`` (1 - terminal: time-limit ends bootstrap), ``relabelled`` (bool, the
    hindsight rows) and ``decay`` (offline DH's m(e), set by the trainer).  The learners' inputs are
    ``x`` / ``next_x`` (the normalised observation, then the goal when goal-conditioned) and
    ``obs`` / ``next_obs`` (the normalised observation alone, the cloned behaviour's input).
    Goal-conditioned batches also carry ``g`` (the goal used), ``g_orig`` (the original goal),
    ``g_hind`` (the hindsight goal) and m(e)'s segment, ``seg_idx`` / ``seg_mask``.  Arrays are
    numpy as sampled; :meth:`tensors` gives the learner-facing fields as torch tensors."""

    x: Any
    obs: Any
    actions: Any
    reward: Any
    next_x: Any
    next_obs: Any
    mask: Any
    relabelled: Any = None
    decay: Any = None
    g: Any = None
    g_orig: Any = None
    g_hind: Any = None
    seg_idx: Any = None
    seg_mask: Any = None

    #: The fields the learners read.
    LEARNER_FIELDS = ("x", "obs", "actions", "reward", "next_x", "next_obs", "mask", "relabelled", "decay")

    def tensors(self) -> "OfflineBatch":
        return OfflineBatch(**{k: None if getattr(self, k) is None else torch.as_tensor(getattr(self, k))
                               for k in self.LEARNER_FIELDS})

    def replace(self, **changes: Any) -> "OfflineBatch":
        return dataclasses.replace(self, **changes)


def goal_distance(states: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Root-mean-square difference over the last axis (normalised state units)."""
    return np.sqrt(np.mean((np.asarray(states) - np.asarray(goals)) ** 2, axis=-1))


class OfflineReplay:
    def __init__(self, trajs: list[Trajectory], goal_conditioned: bool = False, relabel_p: float = 0.8,
                 window: int = 10, goal_top_frac: float = 0.1, goal_tol: float = 0.5,
                 goal_reward_weight: float = 1.0):
        if not trajs:
            raise ValueError("the dataset has no trajectories")
        if not 0.0 <= relabel_p <= 1.0:
            raise ValueError(f"relabel_p must be in [0, 1], got {relabel_p}")
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        if not 0.0 < goal_top_frac <= 1.0:
            raise ValueError(f"goal_top_frac must be in (0, 1], got {goal_top_frac}")
        self.goal_conditioned, self.relabel_p, self.window = goal_conditioned, relabel_p, window
        self.goal_tol, self.goal_reward_weight = goal_tol, goal_reward_weight
        lengths = np.array([len(t) for t in trajs])
        all_obs = np.concatenate([t.observations for t in trajs]).astype(np.float32)
        self.mean, self.std = _moments(all_obs, "observations")
        self.all_obs = self.normalize(all_obs)  # T_i + 1 states per trajectory, back to back
        self.obs_start = np.concatenate([[0], np.cumsum(lengths + 1)[:-1]])
        self.traj_id = np.repeat(np.arange(len(trajs)), lengths)
        self.pos = np.concatenate([np.arange(n) for n in lengths])
        self.lengths = lengths
        # 1 where an episode's last observation is the env's, 0 where it stands in for an unknown one
        self.last_known = np.array([bool(getattr(t, "last_known", True)) for t in trajs], np.int64)
        self.obs_index = self.obs_start[self.traj_id] + self.pos  # row of s_t in all_obs
        self.act = np.concatenate([t.actions for t in trajs]).astype(np.float32)
        self.rew = np.concatenate([t.rewards for t in trajs]).astype(np.float32)
        self.mask = 1.0 - np.concatenate([t.terminations for t in trajs]).astype(np.float32)
        returns = np.array([t.ret for t in trajs])
        n_top = max(1, int(np.ceil(goal_top_frac * len(trajs))))
        self.goal_trajs = np.argsort(-returns, kind="stable")[:n_top]
        self.goal_pool = np.concatenate([self.all_obs[self.obs_start[i]: self.obs_start[i] + lengths[i]
                                                      + self.last_known[i]] for i in self.goal_trajs])
        self.obs_dim = all_obs.shape[1]
        self.goal_dim = self.obs_dim if goal_conditioned else 0

    def __len__(self) -> int:
        return len(self.act)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        return ((np.asarray(obs, np.float32) - self.mean) / self.std).astype(np.float32)

    def goal_reward(self, next_states: np.ndarray, goals: np.ndarray) -> np.ndarray:
        return (goal_distance(next_states, goals) < self.goal_tol).astype(np.float32) - 1.0

    def sample(self, batch_size: int, rng: np.random.Generator) -> OfflineBatch:
        idx = rng.integers(len(self), size=batch_size)
        oi = self.obs_index[idx]
        obs, next_obs = self.all_obs[oi], self.all_obs[oi + 1]
        common = dict(obs=obs, next_obs=next_obs, actions=self.act[idx], mask=self.mask[idx])
        if not self.goal_conditioned:
            return OfflineBatch(x=obs, next_x=next_obs, reward=self.rew[idx], **common)
        g_o = self.goal_pool[rng.integers(len(self.goal_pool), size=batch_size)]
        hind, seg_len = self._hindsight(idx, rng)
        g_h = self.all_obs[oi + np.maximum(seg_len, 1)]
        g = np.where(hind[:, None], g_h, g_o)
        rew = self.rew[idx] + self.goal_reward_weight * self.goal_reward(next_obs, g)
        return self._goal_batch(idx, g, g_o, g_h, hind, seg_len, rew, common)

    def _hindsight(self, idx: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Which rows are hindsight ones (``relabel_p``) and their segment lengths ``L``, uniform in
        ``1..min(window, T_i - t)`` (0 for the others).  An episode whose last observation stands in
        for an unknown one (``last_known`` 0) gives no goal from it: its last step is no hindsight row
        (its goal would be its own state, a success by construction)."""
        hind = rng.random(len(idx)) < self.relabel_p
        ep = self.traj_id[idx]
        max_l = np.minimum(self.window, self.lengths[ep] - self.pos[idx] - (1 - self.last_known[ep]))
        hind &= max_l >= 1
        return hind, np.where(hind, 1 + (rng.random(len(idx)) * max_l).astype(np.int64), 0)

    def _goal_batch(self, idx, g, g_o, g_h, hind, seg_len, rew, common: dict) -> OfflineBatch:
        """A goal-conditioned batch: the goal appended to the state, and m(e)'s segments."""
        steps = np.arange(self.window)
        seg_mask = steps[None, :] < seg_len[:, None]
        seg_idx = np.where(seg_mask, idx[:, None] + steps[None, :], idx[:, None])
        return OfflineBatch(x=np.concatenate([common["obs"], g], 1), next_x=np.concatenate([common["next_obs"], g], 1),
                            reward=rew, relabelled=hind, g=g, g_orig=g_o, g_hind=g_h, seg_idx=seg_idx,
                            seg_mask=seg_mask, **common)

    def segment_obs(self, seg_idx: np.ndarray) -> np.ndarray:
        return self.all_obs[self.obs_index[seg_idx]]


class DatasetGoalReplay(OfflineReplay):
    """Goal-conditioned replay over a goal env's dataset with its own goals (Minari's dict
    observations: observation, achieved_goal, desired_goal), as online hindsight replay does:

    - the state is the ``observation`` part, normalised; goals are normalised by the achieved
      goals' statistics (one goal space for desired and achieved goals);
    - the original goal ``g_o`` is the episode's own desired goal at step ``t``; with probability
      ``relabel_p`` the sample is a hindsight one whose goal ``g_h`` is the achieved goal ``L``
      steps later (``L`` uniform in ``1..min(window, T_i - t)``, the future strategy in a window);
    - the reward is the env's own ``compute_reward(achieved_goal_{t+1}, g)`` (``reward_fn``,
      vectorised) on raw goals, for every row; the dataset's reward column is not used.

    ``segment_m`` (offline Decayed-HER) works unchanged: its segments are the observation part."""

    def __init__(self, trajs: list[Trajectory], reward_fn, relabel_p: float = 0.8, window: int = 10):
        if not trajs or any(t.achieved_goals is None for t in trajs):
            raise ValueError("the dataset's own goals need achieved goals in every episode")
        gd = trajs[0].goal_dim
        states = [dataclasses.replace(t, observations=t.observations[:, :-gd]) for t in trajs]
        super().__init__(states, goal_conditioned=False, relabel_p=relabel_p, window=window)
        self.goal_conditioned, self.reward_fn = True, reward_fn
        ag = np.concatenate([t.achieved_goals for t in trajs]).astype(np.float32)
        dg = np.concatenate([t.observations[:, -gd:] for t in trajs]).astype(np.float32)
        self.g_mean, self.g_std = _moments(ag, "achieved goals")
        self.raw_ag, self.raw_dg = ag, dg  # T_i + 1 rows per episode, as all_obs
        self.all_ag, self.all_dg = self.normalize_goal(ag), self.normalize_goal(dg)
        self.goal_dim = gd
        self.goal_pool = self.all_dg  # (unused for evaluation: the env gives its goal)
        self.reward_mismatch = self._compare_rewards()

    def _compare_rewards(self) -> tuple[int, int]:
        """Compare the dataset's reward column with ``compute_reward(achieved_goal_{t+1}, g_t)`` on
        every transition whose next state is the env's (a last step standing in for an unknown one
        is left out), and warn when they differ: this replay learns from ``compute_reward`` alone,
        so a dataset whose rewards are another function (a shaped or rescaled reward, a penalty the
        env's step adds) trains on a reward other than the column says.  Returns ``(differ, compared)``."""
        end = self.pos == self.lengths[self.traj_id] - 1
        keep = ~(end & (self.last_known[self.traj_id] == 0))
        oi = self.obs_index[keep]
        want = np.asarray(self.reward_fn(self.raw_ag[oi + 1], self.raw_dg[oi]), np.float64).reshape(-1)
        got = self.rew[keep].astype(np.float64)
        if want.shape != got.shape:
            return 0, 0
        off = np.flatnonzero(~np.isclose(got, want, rtol=1e-5, atol=1e-5))
        if len(off):
            import warnings

            i = int(off[0])
            warnings.warn(f"the dataset's rewards differ from the env's compute_reward(achieved_goal, desired_goal) on "
                          f"{len(off)} of {len(got)} transitions (e.g. {got[i]:g} against {want[i]:g}): with its own "
                          "goals dher learns from compute_reward alone (hindsight relabelling needs it), not from "
                          "the dataset's reward column", UserWarning, stacklevel=3)
        return int(len(off)), int(len(got))

    def normalize_goal(self, g: np.ndarray) -> np.ndarray:
        return ((np.asarray(g, np.float32) - self.g_mean) / self.g_std).astype(np.float32)

    def sample(self, batch_size: int, rng: np.random.Generator) -> OfflineBatch:
        idx = rng.integers(len(self), size=batch_size)
        oi = self.obs_index[idx]
        common = dict(obs=self.all_obs[oi], next_obs=self.all_obs[oi + 1], actions=self.act[idx], mask=self.mask[idx])
        hind, seg_len = self._hindsight(idx, rng)
        future = oi + np.maximum(seg_len, 1)
        g_o, g_h = self.all_dg[oi], self.all_ag[future]
        g = np.where(hind[:, None], g_h, g_o)
        raw_g = np.where(hind[:, None], self.raw_ag[future], self.raw_dg[oi])
        rew = np.asarray(self.reward_fn(self.raw_ag[oi + 1], raw_g), np.float32)
        return self._goal_batch(idx, g, g_o, g_h, hind, seg_len, rew, common)


@torch.no_grad()
def segment_log_ratio(log_prob, seg_obs: torch.Tensor, seg_act: torch.Tensor, seg_mask: torch.Tensor,
                      g_h: torch.Tensor, g_o: torch.Tensor) -> torch.Tensor:
    """``sum_j mask_j [log pi(a_j | s_j, g_h) - log pi(a_j | s_j, g_o)]`` per row, evaluated on the
    valid (unpadded) entries only, in one batched call per goal (the sum is Decayed-HER's shared
    :func:`dher.core.decay.segment_sum`).  ``log_prob(x, a)`` is the policy's log-density; shapes
    ``seg_obs [B, W, O]``, ``seg_act [B, W, A]``, ``g [B, G]``."""
    b, w = seg_mask.shape
    rows, cols = seg_mask.nonzero(as_tuple=True)
    if len(rows) == 0:
        return torch.zeros(b)
    s, a = seg_obs[rows, cols], seg_act[rows, cols]
    diff = log_prob(torch.cat([s, g_h[rows]], -1), a) - log_prob(torch.cat([s, g_o[rows]], -1), a)
    return segment_sum(diff, rows, b)


def segment_m(log_prob, replay: OfflineReplay, batch: OfflineBatch, clip: float = 0.99,
              floor: float = 0.0) -> np.ndarray:
    """Offline DH's ``m(e) = clamp(exp(log-ratio), floor, clip)`` for hindsight rows; 1 elsewhere
    (:func:`dher.core.decay.decay_from_log_ratio`, the online rule).  ``floor = 0`` is the paper's
    ``(0, c]`` (in float32 ``exp`` of a log-ratio below about -104 is exactly 0)."""
    mask = torch.as_tensor(batch.seg_mask & batch.relabelled[:, None])
    seg_obs = torch.as_tensor(replay.segment_obs(batch.seg_idx))
    seg_act = torch.as_tensor(replay.act[batch.seg_idx])
    lr = segment_log_ratio(log_prob, seg_obs, seg_act, mask, torch.as_tensor(batch.g_hind),
                           torch.as_tensor(batch.g_orig))
    return decay_from_log_ratio(lr, batch.relabelled, clip, floor)
