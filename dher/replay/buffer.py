"""Episode replay buffer (HER, Andrychowicz et al. 2017; paper section 3.4, Figure 3 BUFFER).

Each stored episode keeps T+1 observations and achieved goals and T actions, desired goals,
``terminated`` and ``truncated`` flags, so that every one of the T transitions can be
replayed (the refactored OpenAI baselines drops the last one; this buffer does not).
Episodes may be shorter than T (an env that terminates early): ``lengths`` holds each
episode's number of transitions and rows past it are never sampled.

Capacity is counted in transitions, as in the paper (|R| = 1e6): the buffer holds
``capacity // T`` episodes and overwrites the oldest first.  The buffer never holds the env.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Episodes:
    """A batch of E episodes padded to horizon T.

    Shapes: obs [E, T+1, O], ag [E, T+1, G], g [E, T, G], actions [E, T, A],
    terminated [E, T], truncated [E, T], lengths [E] (transitions per episode, 1..T);
    optional states [E, T+1, S]: flat simulator states, for the value-bias diagnostic.
    """

    obs: np.ndarray
    ag: np.ndarray
    g: np.ndarray
    actions: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    lengths: np.ndarray
    states: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.lengths)


FIELDS = ("obs", "ag", "g", "actions", "terminated", "truncated")


class EpisodeBuffer:
    """Ring buffer of whole episodes.

    Args:
        capacity: transitions to keep (default of the paper: 1e6).
        horizon: T, the maximum episode length.
        obs_dim, goal_dim, act_dim: sizes of the arrays.
        state_dim: size of a flat simulator state to keep per step (0: none).
    """

    @staticmethod
    def estimate_bytes(capacity: int, horizon: int, obs_dim: int, goal_dim: int, act_dim: int,
                       state_dim: int = 0) -> int:
        """Bytes the arrays of such a buffer take when full (float32 obs/goals/actions, float64 states)."""
        t = horizon
        per_episode = (4 * ((t + 1) * (obs_dim + goal_dim) + t * (goal_dim + act_dim)) + 2 * t + 8
                       + 8 * (t + 1) * state_dim)
        return (capacity // max(horizon, 1)) * per_episode

    def __init__(self, capacity: int, horizon: int, obs_dim: int, goal_dim: int, act_dim: int,
                 state_dim: int = 0):
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if capacity < horizon:
            raise ValueError(f"capacity ({capacity} transitions) is below one episode ({horizon})")
        self.horizon = horizon
        self.max_episodes = capacity // horizon
        n, t = self.max_episodes, horizon
        self.obs = np.zeros((n, t + 1, obs_dim), np.float32)
        self.ag = np.zeros((n, t + 1, goal_dim), np.float32)
        self.g = np.zeros((n, t, goal_dim), np.float32)
        self.actions = np.zeros((n, t, act_dim), np.float32)
        self.terminated = np.zeros((n, t), bool)
        self.truncated = np.zeros((n, t), bool)
        self.lengths = np.zeros(n, np.int64)
        self.fields = FIELDS
        if state_dim:
            self.states = np.zeros((n, t + 1, state_dim), np.float64)
            self.fields = (*FIELDS, "states")
        self.ptr = 0  # next slot to write
        self.size = 0  # episodes stored
        self.episodes_added = 0  # total ever added, for logging

    @property
    def n_transitions(self) -> int:
        return int(self.lengths[: self.size].sum())

    def add(self, eps: Episodes) -> np.ndarray:
        """Store episodes; returns the slots they were written to."""
        e = len(eps)
        if e > self.max_episodes:
            raise ValueError(f"cannot add {e} episodes to a buffer of {self.max_episodes}")
        if eps.obs.shape[1] != self.horizon + 1:
            raise ValueError(f"episodes have {eps.obs.shape[1] - 1} steps, buffer T={self.horizon}")
        lengths = np.asarray(eps.lengths)
        if lengths.min() < 1 or lengths.max() > self.horizon:
            raise ValueError(f"episode lengths must lie in [1, {self.horizon}]")
        idx = (self.ptr + np.arange(e)) % self.max_episodes
        if "states" in self.fields and eps.states is None:
            raise ValueError("this buffer keeps simulator states: the episodes must carry them")
        for name in self.fields:
            getattr(self, name)[idx] = getattr(eps, name)
        self.lengths[idx] = lengths
        self.ptr = int((self.ptr + e) % self.max_episodes)
        self.size = min(self.size + e, self.max_episodes)
        self.episodes_added += e
        return idx

    def episodes(self, idx: np.ndarray | None = None) -> Episodes:
        """Copies of stored episodes (all of them by default)."""
        idx = np.arange(self.size) if idx is None else np.asarray(idx)
        return Episodes(**{k: getattr(self, k)[idx].copy() for k in self.fields}, lengths=self.lengths[idx].copy())

    def state_dict(self) -> dict:
        """The filled part of the buffer, for checkpoints."""
        n = self.size
        state = {k: getattr(self, k)[:n].copy() for k in self.fields}
        state.update(lengths=self.lengths[:n].copy(), ptr=self.ptr, size=n, episodes_added=self.episodes_added)
        return state

    def load_state_dict(self, state: dict) -> None:
        n = int(state["size"])
        if n > self.max_episodes:
            raise ValueError(f"checkpoint holds {n} episodes, buffer capacity is {self.max_episodes}")
        for k in (*self.fields, "lengths"):
            getattr(self, k)[:n] = state[k]
            getattr(self, k)[n:] = 0
        self.ptr, self.size = int(state["ptr"]), n
        self.episodes_added = int(state["episodes_added"])
