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
    envs: list,
    horizon: int,
    policy: Callable[[np.ndarray, np.ndarray], np.ndarray],
    rng: np.random.Generator,
    dims: tuple[int, int, int],
    state_ios: list | None = None,
    success_key: str | None = "is_success",
) -> tuple[Episodes, RolloutStats]:
    """One episode on each env; ``policy(obs[E, O], g[E, G]) -> actions[E, A]``.

    With ``state_ios`` (one :class:`~dher.diagnostic.StateIO` per env) the simulator state of
    every step is recorded too.  Success is ``info[success_key]`` at the last step; with
    ``success_key=None`` (an env that reports no success) it is NaN, never 0.  An episode whose policy gives a non-finite action, or whose env
    returns a non-finite observation, goal or reward, ends there, counts as a failure whatever the
    env says, and is flagged in ``RolloutStats.nonfinite`` (its stored rows stay finite: the
    action is zeroed and the last finite observation repeated).
    """
    e, (od, gd, ad) = len(envs), dims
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
    states = None if state_ios is None else np.zeros((e, horizon + 1, state_ios[0].size), np.float64)
    for i, env in enumerate(envs):
        o, _ = env.reset(seed=int(rng.integers(2**31 - 1)))
        obs[i, 0], ag[i, 0], cur_g[i] = o["observation"], o["achieved_goal"], o["desired_goal"]
        if states is not None:
            states[i, 0] = state_ios[i].get()
    alive = np.ones(e, bool)
    nonfinite = np.zeros(e, bool)
    steps = 0
    for t in range(horizon):
        idx = np.flatnonzero(alive)
        if len(idx) == 0:
            break
        act = policy(obs[idx, t], cur_g[idx])
        for j, i in enumerate(idx):
            if not np.isfinite(act[j]).all():
                _end_nonfinite(i, t, obs, ag, g, actions, states, cur_g, lengths, alive, nonfinite, success)
                continue
            o, r, term, trunc, info = envs[i].step(act[j])
            if not (np.isfinite(o["observation"]).all() and np.isfinite(o["achieved_goal"]).all()
                    and np.isfinite(o["desired_goal"]).all() and np.isfinite(r)):
                steps += 1
                _end_nonfinite(i, t, obs, ag, g, actions, states, cur_g, lengths, alive, nonfinite, success)
                continue
            steps += 1
            actions[i, t], g[i, t] = act[j], cur_g[i]
            obs[i, t + 1], ag[i, t + 1] = o["observation"], o["achieved_goal"]
            cur_g[i] = o["desired_goal"]
            terminated[i, t], truncated[i, t] = term, trunc
            if states is not None:
                states[i, t + 1] = state_ios[i].get()
            returns[i] += r
            success[i] = float(info.get(success_key, np.nan)) if success_key else np.nan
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
