"""Collecting episodes (paper Algorithm 1, "Interact"; reference HER ``rollout.py``).

Several envs step in lockstep so that the policy runs once per step on the whole group.
Exploration of the reference HER: ``a = clip(mu + noise_eps * max_u * N(0, I))``, then with
probability ``random_eps`` a uniform random action instead.  Each episode is reset with a
seed drawn from the run's generator, so that a resumed run replays the same env randomness.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..replay.buffer import Episodes


@dataclass
class RolloutStats:
    success: np.ndarray  # [E] info[success_key] at the last step (NaN if none; 0 for a non-finite episode)
    returns: np.ndarray  # [E] undiscounted env return
    steps: int
    nonfinite: np.ndarray | None = None  # [E] bool: a non-finite action, observation or reward ended it


def explore(mu: np.ndarray, max_u: float, noise_eps: float, random_eps: float, rng: np.random.Generator) -> np.ndarray:
    """Gaussian noise around mu, clipped, and uniform random actions with prob. random_eps."""
    a = np.clip(mu + noise_eps * max_u * rng.standard_normal(mu.shape), -max_u, max_u)
    uniform = rng.uniform(-max_u, max_u, size=mu.shape)
    swap = rng.random(len(mu)) < random_eps
    a[swap] = uniform[swap]
    return a


def run_episodes(
    envs,
    horizon: int,
    policy: Callable[[np.ndarray, np.ndarray], np.ndarray],
    rng: np.random.Generator,
    dims: tuple[int, int, int],
    state_ios: list | None = None,
    success_key: str | None = "is_success",
    n: int | None = None,
) -> tuple[Episodes, RolloutStats]:
    """One episode on each of the first ``n`` (default all) envs; ``policy(obs[E, O], g[E, G]) ->
    actions[E, A]``.  ``envs`` is an :class:`~dher.online.vecenv.EnvGroup` (its envs may step in worker
    processes) or a list of envs, stepped here in order.

    With ``state_ios`` (a list: one :class:`~dher.online.diagnostic.StateIO` per env; with a group,
    ``True`` records through the group's) the simulator state of every step is recorded too.
    Success is ``info[success_key]`` at the last step; with ``success_key=None`` (an env that
    reports no success) it is NaN, never 0.  An episode whose policy gives a non-finite action,
    or whose env returns a non-finite observation, goal or reward, ends there, counts as a failure
    whatever the env says, and is flagged in ``RolloutStats.nonfinite`` (its stored rows stay
    finite: the action is zeroed and the last finite observation repeated).
    """
    from .vecenv import EnvGroup

    group = envs if isinstance(envs, EnvGroup) else EnvGroup(list(envs), dims, success_key,
                                                             state_ios=state_ios or None)
    record = bool(state_ios) and group.state_dim > 0
    ep = _EpisodeArrays(n or len(group), horizon, dims, group.state_dim if record else None)
    e = ep.e
    group.reset(np.arange(e), [int(rng.integers(2**31 - 1)) for _ in range(e)], record)
    ep.start(group)
    steps = 0
    for t in range(horizon):
        idx = np.flatnonzero(ep.alive)
        if len(idx) == 0:
            break
        act = policy(ep.obs[idx, t], ep.cur_g[idx])
        finite = np.isfinite(act).all(axis=1)
        for i in idx[~finite]:
            ep.end_nonfinite(i, t)
        rows = np.flatnonzero(finite)
        group.step(idx[rows], [act[j] for j in rows], record)
        for j, i in zip(rows, idx[rows]):
            steps += 1
            ep.store(i, t, act[j], group)
    ep.truncated[np.arange(e), ep.lengths - 1] |= ~ep.terminated[np.arange(e), ep.lengths - 1]
    eps = Episodes(ep.obs, ep.ag, ep.g, ep.actions, ep.terminated, ep.truncated, ep.lengths, ep.states)
    return eps, RolloutStats(success=ep.success, returns=ep.returns, steps=steps, nonfinite=ep.nonfinite)


class _EpisodeArrays:
    """The arrays :func:`run_episodes` fills, one row per env, and the three things that happen
    to a row: it starts, it stores a step (ending at a termination or truncation), or it ends on a
    non-finite number."""

    def __init__(self, e: int, horizon: int, dims: tuple[int, int, int], state_dim: int | None):
        od, gd, ad = dims
        self.e = e
        self.obs = np.zeros((e, horizon + 1, od), np.float32)
        self.ag = np.zeros((e, horizon + 1, gd), np.float32)
        self.g = np.zeros((e, horizon, gd), np.float32)
        self.actions = np.zeros((e, horizon, ad), np.float32)
        self.terminated = np.zeros((e, horizon), bool)
        self.truncated = np.zeros((e, horizon), bool)
        self.lengths = np.full(e, horizon, np.int64)
        self.success = np.zeros(e)
        self.returns = np.zeros(e)
        self.cur_g = np.zeros((e, gd), np.float32)
        self.states = np.zeros((e, horizon + 1, state_dim), np.float64) if state_dim is not None else None
        self.alive = np.ones(e, bool)
        self.nonfinite = np.zeros(e, bool)

    def start(self, group) -> None:
        """Step 0 from the group's reset."""
        g_obs, g_ag, g_dg = group.obs
        e = self.e
        self.obs[:, 0], self.ag[:, 0], self.cur_g[:] = g_obs[:e], g_ag[:e], g_dg[:e]
        if self.states is not None:
            self.states[:, 0] = group.states[:e]

    def store(self, i: int, t: int, act: np.ndarray, group) -> None:
        """Env i took ``act`` at step t: keep the transition, or end the row on a non-finite
        observation, goal or reward."""
        g_obs, g_ag, g_dg = group.obs
        r = group.reward[i]
        if not (np.isfinite(g_obs[i]).all() and np.isfinite(g_ag[i]).all() and np.isfinite(g_dg[i]).all()
                and np.isfinite(r)):
            self.end_nonfinite(i, t)
            return
        self.actions[i, t], self.g[i, t] = act, self.cur_g[i]
        self.obs[i, t + 1], self.ag[i, t + 1] = g_obs[i], g_ag[i]
        self.cur_g[i] = g_dg[i]
        term, trunc = bool(group.term[i]), bool(group.trunc[i])
        self.terminated[i, t], self.truncated[i, t] = term, trunc
        if self.states is not None:
            self.states[i, t + 1] = group.states[i]
        self.returns[i] += r
        self.success[i] = group.success[i]
        if term or trunc:
            self.alive[i] = False
            self.lengths[i] = t + 1
            # pad the unused steps with the last state so that padded rows stay finite
            self.obs[i, t + 2 :], self.ag[i, t + 2 :] = self.obs[i, t + 1], self.ag[i, t + 1]
            self.g[i, t + 1 :] = self.g[i, t]
            if self.states is not None:
                self.states[i, t + 2 :] = self.states[i, t + 1]

    def end_nonfinite(self, i: int, t: int) -> None:
        """End episode i at step t with finite padding: a zero action, the last finite observation."""
        self.actions[i, t] = 0.0
        self.g[i, t:] = self.cur_g[i]
        self.obs[i, t + 1 :], self.ag[i, t + 1 :] = self.obs[i, t], self.ag[i, t]
        if self.states is not None:
            self.states[i, t + 1 :] = self.states[i, t]
        self.lengths[i] = t + 1
        self.alive[i] = False
        self.nonfinite[i] = True
        self.success[i] = 0.0
