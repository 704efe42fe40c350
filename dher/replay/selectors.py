"""Goal selectors: which replayed goals (CHER) or episodes (MEP) enter a batch (paper Table 1).

Any selector combines with any correction, so the paper's CHER_DH and MEP_DH are
``--selector cher --correction decayed`` and ``--selector mep --correction decayed``.

- ``uniform``: the HER sampler as it is.
- ``cher`` (Fang et al. 2019, curriculum-guided HER): candidates are drawn in groups of
  ``cher_candidates`` (128) relabelled transitions; from each group ``cher_keep`` (64) are kept
  by greedy maximisation of ``F(A) = sum_v max_{a in A} sim(v, a) - lambda * sum_{a in A} prox(a)``:
  a facility-location diversity term on the symmetric 1-nearest-neighbour graph of the
  candidates' goals, with similarity ``exp(-d^2 / mean(d)^2)`` on its edges and 1 on the
  diagonal, minus ``lambda`` times the proximity ``||g_h - ag_t||``.  ``lambda`` grows as
  ``lambda_0 * (1 + 1e-4)^updates``.  The greedy steps are vectorised over candidates.
  Deviations from the authors' public code, written down here: there the neighbour graph is
  directed (an edge from each goal to its nearest neighbour only) and each greedy step takes the
  best of a few randomly drawn candidates; here the graph is symmetric and every greedy step is
  exact over all remaining candidates.  Both change which goals are kept, not the objective.
- ``mep`` (Zhao et al. 2019, maximum-entropy prioritisation): a 3-component Bayesian Gaussian
  mixture is fitted to whole achieved-goal trajectories (refitted by ``on_epoch``, once per
  epoch, on at most ``fit_max`` episodes); episodes are ranked by ``-log p`` (rarest last,
  rank 1..N) and drawn with probability proportional to ``rank ** (1 / (temperature + 0.01))``.
  Every episode stored since the last fit gets the mean priority until the next refit, also one
  written over a fitted episode once the buffer has wrapped round (its slot's priority was the
  old episode's).  Deviation, written down here: diagonal covariances (full ones on 150-dim
  trajectories are costly and ill-conditioned with few episodes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .buffer import EpisodeBuffer
from ..core.fields import check_finite_fields, choice, doc, require
from .her import Batch

@dataclass
class SelectorConfig:
    """The goal-selector section of a run."""

    selector: str = doc("goal selector: uniform, cher (curriculum by diversity and proximity), mep (episode "
                        "priority by trajectory density)", "uniform")
    cher_candidates: int = doc("CHER: candidate transitions per group", 128)
    cher_keep: int = doc("CHER: transitions kept per group", 64)
    cher_lambda0: float = doc("CHER: initial weight of the proximity term, grows as (1 + 1e-4)^updates", 1.0)
    mep_temperature: float = doc("MEP: rank temperature", 1.0)

    def validate(self) -> None:
        check_finite_fields(self, SelectorConfig)
        choice(self, "selector", SELECTORS)
        if not 0 < self.cher_keep <= self.cher_candidates:
            raise ValueError(f"--cher-keep must lie in 1..--cher-candidates ({self.cher_candidates}), "
                             f"got {self.cher_keep}")
        require(self, "cher_lambda0", self.cher_lambda0 >= 0, ">= 0")
        require(self, "mep_temperature", self.mep_temperature >= 0, ">= 0")


# --------------------------------------------------------------------------- CHER
def one_nn_similarity(goals: np.ndarray) -> np.ndarray:
    """Similarity on the symmetric 1-NN graph of ``goals``: exp(-d^2 / mean(d)^2) on edges, 1 on the diagonal."""
    n = len(goals)
    d = np.linalg.norm(goals[:, None, :] - goals[None, :, :], axis=-1)
    off = d + np.diag(np.full(n, np.inf))
    nn = off.argmin(axis=1)
    adj = np.zeros((n, n), bool)
    adj[np.arange(n), nn] = True
    adj |= adj.T
    edge_d = d[adj]
    scale = float(np.mean(edge_d) ** 2) if len(edge_d) and np.mean(edge_d) > 0 else 1.0
    sim = np.where(adj, np.exp(-np.square(d) / scale), 0.0)
    np.fill_diagonal(sim, 1.0)
    return sim


def cher_select(goals: np.ndarray, proximity: np.ndarray, k: int, lam: float) -> np.ndarray:
    """Indices of ``k`` goals chosen greedily for diversity minus ``lam`` * proximity."""
    n = len(goals)
    k = min(k, n)
    sim = one_nn_similarity(goals)
    cover = np.zeros(n)
    chosen = np.zeros(n, bool)
    order = []
    for _ in range(k):
        gain = np.maximum(cover[:, None], sim).sum(axis=0) - cover.sum() - lam * proximity
        gain[chosen] = -np.inf
        j = int(np.argmax(gain))
        order.append(j)
        chosen[j] = True
        cover = np.maximum(cover, sim[:, j])
    return np.array(order, np.int64)


class Selector:
    """A goal selector: ``sample`` draws a batch through the hindsight sampler; ``on_epoch`` is
    called before every epoch; ``state_dict`` is what a checkpoint keeps of it."""

    @classmethod
    def from_config(cls, cfg) -> "Selector":
        raise NotImplementedError

    def on_epoch(self, buffer: EpisodeBuffer, rng: np.random.Generator) -> None:
        pass

    def sample(self, sampler, buffer: EpisodeBuffer, batch_size: int, rng: np.random.Generator) -> Batch:
        raise NotImplementedError

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


class CHERSelector(Selector):
    @classmethod
    def from_config(cls, cfg) -> "CHERSelector":
        return cls(cfg.cher_candidates, cfg.cher_keep, cfg.cher_lambda0)

    def __init__(self, candidates: int = 128, keep: int = 64, lambda0: float = 1.0, growth: float = 1e-4):
        if not 0 < keep <= candidates:
            raise ValueError(f"CHER needs 0 < keep <= candidates, got {keep} and {candidates}")
        self.candidates, self.keep, self.lambda0, self.growth = candidates, keep, lambda0, growth
        self.steps = 0

    @property
    def lam(self) -> float:
        return self.lambda0 * (1.0 + self.growth) ** self.steps

    def sample(self, sampler, buffer: EpisodeBuffer, batch_size: int, rng: np.random.Generator) -> Batch:
        groups = -(-batch_size // self.keep)
        cand = sampler.sample(buffer, groups * self.candidates, rng)
        prox = np.linalg.norm(cand.g - cand.ag, axis=-1)
        rows = []
        for i in range(groups):
            lo = i * self.candidates
            sel = cher_select(cand.g[lo:lo + self.candidates], prox[lo:lo + self.candidates], self.keep, self.lam)
            rows.append(lo + sel)
        self.steps += 1
        return cand.select(np.concatenate(rows)[:batch_size])

    def state_dict(self) -> dict:
        return {"steps": self.steps}

    def load_state_dict(self, state: dict) -> None:
        self.steps = int(state["steps"])


# --------------------------------------------------------------------------- MEP
def rank_probabilities(neg_log_p: np.ndarray, temperature: float) -> np.ndarray:
    """p_i proportional to rank_i^(1/(temperature + 0.01)), rank 1 = most likely episode."""
    ranks = np.empty(len(neg_log_p))
    ranks[np.argsort(neg_log_p, kind="stable")] = np.arange(1, len(neg_log_p) + 1)
    w = ranks ** (1.0 / (temperature + 0.01))
    return w / w.sum()


class MEPSelector(Selector):
    @classmethod
    def from_config(cls, cfg) -> "MEPSelector":
        return cls(cfg.mep_temperature, seed=cfg.seed)

    def __init__(self, temperature: float = 1.0, components: int = 3, fit_max: int = 2000, seed: int = 0):
        self.temperature, self.components, self.fit_max, self.seed = temperature, components, fit_max, seed
        self.probs: np.ndarray | None = None
        self.fitted_at: int | None = None  # the buffer's episodes_added when probs were fitted

    @staticmethod
    def trajectories(buffer: EpisodeBuffer, idx: np.ndarray) -> np.ndarray:
        return buffer.ag[idx].reshape(len(idx), -1).astype(np.float64)

    def on_epoch(self, buffer: EpisodeBuffer, rng: np.random.Generator) -> None:
        """Refit the density on stored achieved-goal trajectories and recompute priorities (once per
        epoch)."""
        from sklearn.mixture import BayesianGaussianMixture

        n = buffer.size
        self.fitted_at = buffer.episodes_added
        if n < self.components + 1:
            self.probs = None
            return
        fit_idx = rng.choice(n, size=min(n, self.fit_max), replace=False)
        model = BayesianGaussianMixture(n_components=self.components, covariance_type="diag", max_iter=200,
                                        random_state=self.seed, reg_covar=1e-6)
        model.fit(self.trajectories(buffer, fit_idx))
        neg_log_p = -model.score_samples(self.trajectories(buffer, np.arange(n)))
        self.probs = rank_probabilities(neg_log_p, self.temperature)

    def sample(self, sampler, buffer: EpisodeBuffer, batch_size: int, rng: np.random.Generator) -> Batch:
        episodes = None
        if self.probs is not None:
            episodes = rng.choice(buffer.size, size=batch_size, p=self.priorities(buffer))
        return sampler.sample(buffer, batch_size, rng, episodes=episodes)

    def priorities(self, buffer: EpisodeBuffer) -> np.ndarray:
        """The fitted probabilities over the stored episodes, where every episode stored since the
        fit gets the mean priority: those in slots beyond the fitted ones, and, once the buffer
        has wrapped round, those written over a fitted episode (whose priority was the old one's)."""
        mean = 1.0 / len(self.probs)
        probs = np.full(buffer.size, mean)
        kept = min(len(self.probs), buffer.size)
        probs[:kept] = self.probs[:kept]
        if self.fitted_at is not None:
            new = min(buffer.episodes_added - self.fitted_at, buffer.size)
            probs[(buffer.ptr - 1 - np.arange(new)) % buffer.max_episodes] = mean
        return probs / probs.sum()

    def state_dict(self) -> dict:
        return {"probs": self.probs, "fitted_at": self.fitted_at}

    def load_state_dict(self, state: dict) -> None:
        self.probs = state["probs"]
        self.fitted_at = state.get("fitted_at")  # a checkpoint from before it was kept: slots beyond the fit only


#: Every goal selector by its ``--selector`` name (None: the hindsight sampler as it is).
REGISTRY: dict[str, type[Selector] | None] = {
    "uniform": None,
    "cher": CHERSelector,
    "mep": MEPSelector,
}
SELECTORS = tuple(REGISTRY)


def make(cfg) -> Selector | None:
    """The selector that ``cfg.selector`` names, configured by ``cfg`` (None for ``uniform``)."""
    cls = REGISTRY[cfg.selector]
    return None if cls is None else cls.from_config(cfg)
