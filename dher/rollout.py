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

from .buffer import Episodes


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
    actions[E, A]``.  ``envs`` is an :class:`~dher.vecenv.EnvGroup` (its envs may step in worker
    processes) or a list of envs, stepped here in order.

    With ``state_ios`` (a list: one :class:`~dher.diagnostic.StateIO` per env; with a group,
    ``True`` records through the group's) the simulator state of every step is recorded too.
    Success is ``info[success_key]`` at the last step; with ``success_key=None`` (an env that
    reports no success) it is NaN, never 0.  An episode whose policy gives a non-finite action,
    or whose env returns a non-finite observation, goal or reward, ends there, counts as a failure
    whatever the env says, and is flagged in ``RolloutStats.nonfinite`` (its stored rows stay
    finite: the action is zeroed and the last finite observation repeated).
    """
    from .vecenv import EnvGroup

    if isinstance(envs, EnvGroup):
        group = envs
    else:
        group = EnvGroup(list(envs), dims, success_key, state_ios=state_ios or None)
    record = bool(state_ios) and group.state_dim > 0
    e, (od, gd, ad) = n or len(group), dims
    obs = np.zeros((e, horizon + 1, od), np.float32)
    ag = np.zeros((e, horizon + 1, gd), np.float32)
    g = np.zeros((e, horizon, gd), np.float32)
    actions = np.zeros((e, horizon, ad), np.float32)
    terminated = np.zeros((e, horizon), bool)
    truncated = np.zeros((e, horizon), bool)
    lengths = np.full(e, horizon, np.int64)
    success = np.zeros(e)
    returns = np.zeros(e)
    cur_g = np.zeros((e, gd), np.float32)
    states = np.zeros((e, horizon + 1, group.state_dim), np.float64) if record else None
    g_obs, g_ag, g_dg = group.obs
    group.reset(np.arange(e), [int(rng.integers(2**31 - 1)) for _ in range(e)], record)
    obs[:, 0], ag[:, 0], cur_g[:] = g_obs[:e], g_ag[:e], g_dg[:e]
    if states is not None:
        states[:, 0] = group.states[:e]
    alive = np.ones(e, bool)
    nonfinite = np.zeros(e, bool)
    steps = 0
    for t in range(horizon):
        idx = np.flatnonzero(alive)
        if len(idx) == 0:
            break
        act = policy(obs[idx, t], cur_g[idx])
        finite = np.isfinite(act).all(axis=1)
        for i in idx[~finite]:
            _end_nonfinite(i, t, obs, ag, g, actions, states, cur_g, lengths, alive, nonfinite, success)
        rows = np.flatnonzero(finite)
        group.step(idx[rows], [act[j] for j in rows], record)
        for j, i in zip(rows, idx[rows]):
            r = group.reward[i]
            steps += 1
            if not (np.isfinite(g_obs[i]).all() and np.isfinite(g_ag[i]).all() and np.isfinite(g_dg[i]).all()
                    and np.isfinite(r)):
                _end_nonfinite(i, t, obs, ag, g, actions, states, cur_g, lengths, alive, nonfinite, success)
                continue
            actions[i, t], g[i, t] = act[j], cur_g[i]
            obs[i, t + 1], ag[i, t + 1] = g_obs[i], g_ag[i]
            cur_g[i] = g_dg[i]
            term, trunc = bool(group.term[i]), bool(group.trunc[i])
            terminated[i, t], truncated[i, t] = term, trunc
            if states is not None:
                states[i, t + 1] = group.states[i]
            returns[i] += r
            success[i] = group.success[i]
            if term or trunc:
                alive[i] = False
                lengths[i] = t + 1
                # pad the unused steps with the last state so that padded rows stay finite
                obs[i, t + 2 :], ag[i, t + 2 :] = obs[i, t + 1], ag[i, t + 1]
                g[i, t + 1 :] = g[i, t]
                if states is not None:
                    states[i, t + 2 :] = states[i, t + 1]
    truncated[np.arange(e), lengths - 1] |= ~terminated[np.arange(e), lengths - 1]
    eps = Episodes(obs, ag, g, actions, terminated, truncated, lengths, states)
    return eps, RolloutStats(success=success, returns=returns, steps=steps, nonfinite=nonfinite)


def _end_nonfinite(i, t, obs, ag, g, actions, states, cur_g, lengths, alive, nonfinite, success) -> None:
    """End episode i at step t with finite padding: a zero action, the last finite observation."""
    actions[i, t] = 0.0
    g[i, t:] = cur_g[i]
    obs[i, t + 1 :], ag[i, t + 1 :] = obs[i, t], ag[i, t]
    if states is not None:
        states[i, t + 1 :] = states[i, t]
    lengths[i] = t + 1
    alive[i] = False
    nonfinite[i] = True
    success[i] = 0.0
