"""Hindsight relabelling at sample time (HER, Andrychowicz et al. 2017, section 3.3 and 4.5;
paper section 3.4 "RELABEL").

A batch is drawn uniformly over stored transitions; a share ``1 - 1/(1+k)`` of its rows gets
a hindsight goal, chosen by a strategy:

- ``future``: ``g_h = ag[t + 1 + floor(U * (L - t))]``, an achieved goal of a later step of the
  same episode, index in [t+1, L] (L = the episode's length; the reference HER with T = L);
- ``final``: ``g_h = ag[L]``, the last achieved goal of the episode;
- ``episode``: an achieved goal of any step of the same episode, index in [1, L];
- ``random``: an achieved goal of any step of any stored episode.

Rewards are recomputed for the whole batch by the injected ``reward_fn(ag[t+1], g)``, so
rows whose goal was not replaced get the env's own reward too.  Everything is vectorised.

Bootstrapping: ``mask = 1 - terminated[t]``.  Relabelling keeps the env's ``terminated``
flag; for an env whose termination depends on the goal (highway-env's parking ends on
success) this is the usual approximation of HER implementations and is written down here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .buffer import EpisodeBuffer
from ..core.fields import check_finite_fields, choice, doc, require

STRATEGIES = ("future", "final", "episode", "random")


@dataclass
class ReplayConfig:
    """The replay section of a run: capacity and hindsight relabelling (paper Table 3)."""

    buffer_size: int = doc("replay capacity in transitions, |R| (paper: 1e6)", 1_000_000)
    buffer_per_worker: bool = doc("|R| is each virtual worker's, as in the reference, whose workers each keep "
                                  "a buffer of their own: one buffer of buffer_size x n_workers transitions; "
                                  "false: one buffer of buffer_size shared by all workers (dher's runs before "
                                  "2026-12-20 with n_workers > 1)", True)
    replay_strategy: str = doc("hindsight goal strategy: future, final, episode, random, none", "future")
    replay_k: float = doc("relabel ratio k: a share 1 - 1/(1+k) of each batch is relabelled", 4.0)

    def validate(self) -> None:
        check_finite_fields(self, ReplayConfig)
        require(self, "buffer_size", self.buffer_size >= 1, "an integer >= 1")
        choice(self, "replay_strategy", (*STRATEGIES, "none"))
        require(self, "replay_k", self.replay_k >= 0, ">= 0")


@dataclass
class Batch:
    """A replay batch of B transitions.

    obs [B, O], ag [B, G] (achieved goal at t), g [B, G] (goal used: hindsight or original),
    g_orig [B, G], actions [B, A], next_obs [B, O], next_ag [B, G], reward [B] (float32),
    mask [B] (1 = bootstrap), episode [B] and t [B] (where the row came from),
    goal_index [B] (index into the achieved goals of ``goal_episode``; -1 when not relabelled),
    goal_episode [B], relabelled [B] (bool).  Set by a correction's ``apply`` before the update
    (None: not used): ``weight`` [B] scales each row's critic loss (none of the built-in corrections
    sets it: BHER scales rewards); ``target`` is the correction's target hook, ``target(y) -> y'``
    on the learner's TD target ``y`` [B] (a tensor), which the learner calls and knows nothing
    else of (Decayed-HER's decay is one).
    """

    obs: np.ndarray
    ag: np.ndarray
    g: np.ndarray
    g_orig: np.ndarray
    actions: np.ndarray
    next_obs: np.ndarray
    next_ag: np.ndarray
    reward: np.ndarray
    mask: np.ndarray
    episode: np.ndarray
    t: np.ndarray
    goal_index: np.ndarray
    goal_episode: np.ndarray
    relabelled: np.ndarray
    weight: np.ndarray | None = None
    target: Callable | None = None

    def __len__(self) -> int:
        return len(self.reward)

    def select(self, rows: np.ndarray) -> "Batch":
        return Batch(**{k: v[rows] if isinstance(v, np.ndarray) else v for k, v in self.__dict__.items()})

    def replace_rows(self, rows: np.ndarray, other: "Batch") -> None:
        """Overwrite ``rows`` (in place) with the rows of ``other``, in order."""
        for k, v in self.__dict__.items():
            if isinstance(v, np.ndarray):
                v[rows] = getattr(other, k)


def sample_transitions(
    buffer: EpisodeBuffer, batch_size: int, rng: np.random.Generator, episodes: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Episode and step indices, uniform over stored transitions.

    ``episodes`` (optional) fixes the episode of every row (a goal selector's choice); the
    step is then uniform within that episode.
    """
    if buffer.size == 0:
        raise ValueError("cannot sample from an empty buffer")
    lengths = buffer.lengths[: buffer.size]
    if episodes is None:
        if lengths.min() == lengths.max():  # the common fixed-horizon case
            episodes = rng.integers(buffer.size, size=batch_size)
        else:
            cum = np.cumsum(lengths)
            flat = rng.integers(cum[-1], size=batch_size)
            episodes = np.searchsorted(cum, flat, side="right")
    t = (rng.random(batch_size) * lengths[episodes]).astype(np.int64)
    return episodes, t


def hindsight_goal_index(
    strategy: str, t: np.ndarray, lengths: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """Index into the achieved goals of the same episode for strategies future/final/episode."""
    if strategy == "future":
        return t + 1 + (rng.random(len(t)) * (lengths - t)).astype(np.int64)
    if strategy == "final":
        return lengths.copy()
    if strategy == "episode":
        return 1 + (rng.random(len(t)) * lengths).astype(np.int64)
    raise ValueError(f"unknown strategy {strategy!r}")


class HindsightSampler:
    """Draws relabelled batches from an :class:`EpisodeBuffer`.

    Args:
        reward_fn: vectorised ``reward_fn(achieved_goal, desired_goal, info) -> float32[B]``.
        strategy: one of ``future``, ``final``, ``episode``, ``random``.
        k: replay ratio; ``1 - 1/(1+k)`` of each batch is relabelled (k = 0: none).
    """

    def __init__(self, reward_fn: Callable, strategy: str = "future", k: float = 4.0):
        if strategy not in STRATEGIES:
            raise ValueError(f"unknown relabelling strategy {strategy!r}; choose from {STRATEGIES}")
        if k < 0:
            raise ValueError(f"replay ratio k must be >= 0, got {k}")
        self.reward_fn = reward_fn
        self.strategy = strategy
        self.k = k
        self.relabel_prob = 1.0 - 1.0 / (1.0 + k)

    def _draw_goals(self, buffer: EpisodeBuffer, ep: np.ndarray, t: np.ndarray,
                    rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Where the hindsight goals of transitions ``(ep, t)`` come from, by the sampler's strategy:
        (goal episode, goal index into its achieved goals).  ``random``: a transition's next
        achieved goal anywhere in the buffer; otherwise a step of the transition's own episode."""
        if self.strategy == "random":
            other, u = sample_transitions(buffer, len(ep), rng)
            return other, u + 1
        return ep.copy(), hindsight_goal_index(self.strategy, t, buffer.lengths[ep], rng)

    def regoal(self, buffer: EpisodeBuffer, batch: Batch, rows: np.ndarray, rng: np.random.Generator) -> None:
        """Draw a new hindsight goal, by the sampler's strategy, for ``rows`` of ``batch`` (in place),
        each keeping its transition (episode and step); their rewards are recomputed.  A row that was
        not relabelled becomes relabelled."""
        rows = np.asarray(rows, np.int64)
        if len(rows) == 0:
            return
        batch.goal_episode[rows], batch.goal_index[rows] = self._draw_goals(buffer, batch.episode[rows],
                                                                            batch.t[rows], rng)
        batch.g[rows] = buffer.ag[batch.goal_episode[rows], batch.goal_index[rows]]
        batch.relabelled[rows] = True
        batch.reward[rows] = np.asarray(self.reward_fn(batch.next_ag[rows], batch.g[rows], None), dtype=np.float32)

    def sample(
        self,
        buffer: EpisodeBuffer,
        batch_size: int,
        rng: np.random.Generator,
        episodes: np.ndarray | None = None,
    ) -> Batch:
        ep, t = sample_transitions(buffer, batch_size, rng, episodes)
        g_orig = buffer.g[ep, t]
        relabel = rng.random(batch_size) < self.relabel_prob
        goal_index = np.full(batch_size, -1, np.int64)
        goal_episode = ep.copy()
        rows = np.flatnonzero(relabel)
        goal_episode[rows], goal_index[rows] = self._draw_goals(buffer, ep[rows], t[rows], rng)
        g = g_orig.copy()
        g[rows] = buffer.ag[goal_episode[rows], goal_index[rows]]
        next_ag = buffer.ag[ep, t + 1]
        reward = np.asarray(self.reward_fn(next_ag, g, None), dtype=np.float32)
        return Batch(
            obs=buffer.obs[ep, t],
            ag=buffer.ag[ep, t],
            g=g,
            g_orig=g_orig,
            actions=buffer.actions[ep, t],
            next_obs=buffer.obs[ep, t + 1],
            next_ag=next_ag,
            reward=reward,
            mask=1.0 - buffer.terminated[ep, t].astype(np.float32),
            episode=ep,
            t=t,
            goal_index=goal_index,
            goal_episode=goal_episode,
            relabelled=relabel,
        )
