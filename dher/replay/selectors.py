"""Goal selectors: which replayed goals (CHER) or episodes (MEP) enter a batch (paper Table 1).

Any selector combines with any correction, so the paper's CHER_DH and MEP_DH are
``--selector cher --correction decayed`` and ``--selector mep --correction decayed``.

- ``uniform``: the HER sampler as it is.
- ``cher`` (Fang et al. 2019, curriculum-guided HER): candidates are drawn in groups of
  ``cher_candidates`` (128) relabelled transitions; from each group ``cher_keep`` (64) are kept
  by greedy maximisation of ``F(A) = sum_v max_{a in A} sim(v, a) - lambda * sum_{a in A} prox(a)``:
  a facility-location diversity term on the 1-nearest-neighbour graph of the candidates' goals,
  minus ``lambda`` times the proximity ``||g_h - ag_t||``.  ``lambda`` grows as
  ``lambda_0 * (1 + 1e-4)^updates``.  The greedy steps are vectorised over candidates.  The graph
  (``cher_graph``): ``directed`` (the default, the authors' public code): goal v is covered only
  by its nearest neighbour a = nn(v), with ``sim(v, a) = exp(-d_v^2 / mean(d)^2)``, d_v = ||v -
  nn(v)|| and the mean over every candidate's d_v, and by nothing else (not by itself);
  ``symmetric`` (dher before 2026-12-21): the 1-NN edges both ways, the mean over the distinct
  edges, and every goal covering itself with similarity 1.  The two give different F.
  Deviations from the public code, written down here: there each greedy step takes the best of
  3 randomly drawn candidates ("lazier than lazy" greedy), here every step is exact over all
  remaining candidates; there a worker's batch is always 64 rows of 128 candidates, here a batch
  of any size is built from groups of ``cher_candidates`` (the last group gives a prefix of its
  greedy order); there the normaliser's sample also passes through the curriculum (one more
  lambda step per cycle), here it is plain HER's; there a tie for the nearest neighbour is broken
  by the k-d tree, here by the lower index.
- ``mep`` (Zhao et al. 2019, maximum-entropy prioritisation): a 3-component Bayesian Gaussian
  mixture is fitted to whole achieved-goal trajectories (refitted by ``on_epoch``, once per
  epoch, on at most ``fit_max`` episodes); episodes are ranked by ``-log p`` (rarest last,
  rank 1..N) and drawn with probability proportional to ``rank ** (1 / (temperature + 0.01))``.
  With ``mep_score_stored`` (the default, the authors' public code) every episode is scored by the
  last fitted density when it is stored and the whole buffer is re-ranked; without (dher before
  2026-12-21), every episode stored since the last fit gets the mean priority until the next
  refit, also one written over a fitted episode once the buffer has wrapped round.  Episodes
  stored before the first fit, or after a resume before the next, get the mean priority.  The
  weights are computed in log space, so no temperature overflows them.  Deviations from the
  public code, written down here: diagonal covariances (full ones on 150-dim trajectories are
  costly and ill-conditioned with few episodes); sklearn's default Dirichlet-process weight prior
  and 200 iterations (public: a Dirichlet distribution prior, 100); the fit on at most
  ``fit_max`` stored episodes (public: all); ranks 1..N, ties broken by slot (public: dense ranks
  from 0, so the most likely episode is never drawn); the refit at the start of an epoch (public:
  at its last cycle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .buffer import EpisodeBuffer
from ..core.fields import check_finite_fields, choice, doc, require
from .her import Batch

#: CHER's two goal graphs (``cher_graph``).
CHER_GRAPHS = ("directed", "symmetric")
#: The graph of a CHER config written before ``cher_graph`` existed.
CHER_GRAPH_BEFORE_CHOICE = "symmetric"


@dataclass
class SelectorConfig:
    """The goal-selector section of a run."""

    selector: str = doc("goal selector: uniform, cher (curriculum by diversity and proximity), mep (episode "
                        "priority by trajectory density)", "uniform")
    cher_candidates: int = doc("CHER: candidate transitions per group", 128)
    cher_keep: int = doc("CHER: transitions kept per group", 64)
    cher_lambda0: float = doc("CHER: initial weight of the proximity term, grows as (1 + 1e-4)^updates", 1.0)
    cher_graph: str = doc("CHER: the goal graph of its diversity term: directed (goal v covered only by its "
                          "nearest neighbour, with similarity exp(-d_v^2 / mean(d)^2); the authors' public code) or "
                          "symmetric (1-NN edges both ways, each goal covering itself; dher before 2026-12-21)",
                          "directed")
    mep_temperature: float = doc("MEP: rank temperature", 1.0)
    mep_score_stored: bool = doc("MEP: score each episode by the last fitted density when it is stored and re-rank "
                                 "the buffer (the authors' public code); false: episodes stored since the last fit "
                                 "get the mean priority until the next (dher before 2026-12-21)", True)

    def validate(self) -> None:
        check_finite_fields(self, SelectorConfig)
        choice(self, "selector", SELECTORS)
        if not 0 < self.cher_keep <= self.cher_candidates:
            raise ValueError(f"--cher-keep must lie in 1..--cher-candidates ({self.cher_candidates}), "
                             f"got {self.cher_keep}")
        require(self, "cher_lambda0", self.cher_lambda0 >= 0, ">= 0")
        require(self, "mep_temperature", self.mep_temperature >= 0, ">= 0")
        choice(self, "cher_graph", CHER_GRAPHS)


# --------------------------------------------------------------------------- CHER
def one_nn_similarity(goals: np.ndarray, graph: str = "directed") -> np.ndarray:
    """``sim[v, a]``, how much goal ``a`` covers goal ``v``, on the 1-NN graph of ``goals``.

    ``directed``: ``sim[v, nn(v)] = exp(-d_v^2 / mean(d)^2)`` with ``d_v = ||v - nn(v)||`` and the
    mean over every v, 0 elsewhere (diagonal included); ``symmetric``: exp(-d^2 / mean(d)^2) on
    the 1-NN edges taken both ways (the mean over the distinct edges), 1 on the diagonal.  A zero
    mean (every goal equal) gives the scale 1."""
    n = len(goals)
    d = np.linalg.norm(goals[:, None, :] - goals[None, :, :], axis=-1)
    off = d + np.diag(np.full(n, np.inf))
    nn = off.argmin(axis=1)
    if graph == "directed":
        sim = np.zeros((n, n))
        if n < 2:
            return sim
        nn_d = d[np.arange(n), nn]
        mean = float(nn_d.mean())
        sim[np.arange(n), nn] = np.exp(-np.square(nn_d) / (mean ** 2 if mean > 0 else 1.0))
        return sim
    if graph != "symmetric":
        raise ValueError(f"unknown CHER graph {graph!r}; choose from {CHER_GRAPHS}")
    adj = np.zeros((n, n), bool)
    adj[np.arange(n), nn] = True
    adj |= adj.T
    edge_d = d[adj]
    scale = float(np.mean(edge_d) ** 2) if len(edge_d) and np.mean(edge_d) > 0 else 1.0
    sim = np.where(adj, np.exp(-np.square(d) / scale), 0.0)
    np.fill_diagonal(sim, 1.0)
    return sim


def cher_select(goals: np.ndarray, proximity: np.ndarray, k: int, lam: float, graph: str = "directed") -> np.ndarray:
    """Indices of ``k`` goals chosen greedily for diversity minus ``lam`` * proximity."""
    n = len(goals)
    k = min(k, n)
    sim = one_nn_similarity(goals, graph)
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

    #: the config fields only this selector reads (as :attr:`dher.corrections.Correction.fields`)
    fields: tuple[str, ...] = ()

    @classmethod
    def from_config(cls, cfg) -> "Selector":
        raise NotImplementedError

    def on_epoch(self, buffer: EpisodeBuffer, rng: np.random.Generator) -> None:
        pass

    def on_store(self, buffer: EpisodeBuffer, slots: np.ndarray) -> None:
        """Called after each cycle's episodes are stored in ``slots``."""

    def sample(self, sampler, buffer: EpisodeBuffer, batch_size: int, rng: np.random.Generator) -> Batch:
        raise NotImplementedError

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


class CHERSelector(Selector):
    fields = ("cher_",)

    @classmethod
    def from_config(cls, cfg) -> "CHERSelector":
        return cls(cfg.cher_candidates, cfg.cher_keep, cfg.cher_lambda0, graph=cfg.cher_graph)

    def __init__(self, candidates: int = 128, keep: int = 64, lambda0: float = 1.0, growth: float = 1e-4,
                 graph: str = "directed"):
        if not 0 < keep <= candidates:
            raise ValueError(f"CHER needs 0 < keep <= candidates, got {keep} and {candidates}")
        if graph not in CHER_GRAPHS:
            raise ValueError(f"unknown CHER graph {graph!r}; choose from {CHER_GRAPHS}")
        self.candidates, self.keep, self.lambda0, self.growth, self.graph = candidates, keep, lambda0, growth, graph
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
            sel = cher_select(cand.g[lo:lo + self.candidates], prox[lo:lo + self.candidates], self.keep, self.lam,
                              self.graph)
            rows.append(lo + sel)
        self.steps += 1
        return cand.select(np.concatenate(rows)[:batch_size])

    def state_dict(self) -> dict:
        return {"steps": self.steps}

    def load_state_dict(self, state: dict) -> None:
        self.steps = int(state["steps"])


# --------------------------------------------------------------------------- MEP
def rank_probabilities(neg_log_p: np.ndarray, temperature: float) -> np.ndarray:
    """p_i proportional to rank_i^(1/(temperature + 0.01)), rank 1 = most likely episode; computed
    as ``exp(a (log rank - log N))``, so that no exponent a overflows (at temperature 0, a = 100)."""
    n = len(neg_log_p)
    ranks = np.empty(n)
    ranks[np.argsort(neg_log_p, kind="stable")] = np.arange(1, n + 1)
    w = np.exp((np.log(ranks) - np.log(n)) / (temperature + 0.01))  # the top rank's weight is 1
    return w / w.sum()


class MEPSelector(Selector):
    fields = ("mep_",)

    @classmethod
    def from_config(cls, cfg) -> "MEPSelector":
        return cls(cfg.mep_temperature, seed=cfg.seed, score_stored=cfg.mep_score_stored)

    def __init__(self, temperature: float = 1.0, components: int = 3, fit_max: int = 2000, seed: int = 0,
                 score_stored: bool = True):
        self.temperature, self.components, self.fit_max, self.seed = temperature, components, fit_max, seed
        self.score_stored = score_stored
        self.probs: np.ndarray | None = None
        self.fitted_at: int | None = None  # the buffer's episodes_added when probs were fitted
        self.model = None  # the last fitted density (not checkpointed: refitted at the next epoch)
        self.neg_log_p: np.ndarray | None = None  # score_stored: -log p of every slot (NaN: not scored)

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
            self.probs = self.model = self.neg_log_p = None
            return
        fit_idx = rng.choice(n, size=min(n, self.fit_max), replace=False)
        model = BayesianGaussianMixture(n_components=self.components, covariance_type="diag", max_iter=200,
                                        random_state=self.seed, reg_covar=1e-6)
        model.fit(self.trajectories(buffer, fit_idx))
        neg_log_p = -model.score_samples(self.trajectories(buffer, np.arange(n)))
        self.probs = rank_probabilities(neg_log_p, self.temperature)
        if self.score_stored:
            self.model = model
            self.neg_log_p = np.full(buffer.max_episodes, np.nan)
            self.neg_log_p[:n] = neg_log_p

    def on_store(self, buffer: EpisodeBuffer, slots: np.ndarray) -> None:
        """``mep_score_stored``: score the stored episodes by the last fitted density (NaN before
        the first fit, or after a resume before the next: the mean priority) and re-rank."""
        if not self.score_stored or self.neg_log_p is None:
            return
        slots = np.asarray(slots, np.int64)
        if self.model is None:
            self.neg_log_p[slots] = np.nan
        else:
            self.neg_log_p[slots] = -self.model.score_samples(self.trajectories(buffer, slots))
    def sample(self, sampler, buffer: EpisodeBuffer, batch_size: int, rng: np.random.Generator) -> Batch:
        episodes = None
        if self.probs is not None:
            episodes = rng.choice(buffer.size, size=batch_size, p=self.priorities(buffer))
        return sampler.sample(buffer, batch_size, rng, episodes=episodes)

    def priorities(self, buffer: EpisodeBuffer) -> np.ndarray:
        """The probabilities over the stored episodes.  ``mep_score_stored``: the ranks of every
        scored episode's -log p, and the mean priority for an episode not scored.  Otherwise the
        fitted probabilities, where every episode stored since the fit gets the mean priority:
        those in slots beyond the fitted ones, and, once the buffer has wrapped round, those written
        over a fitted episode (whose priority was the old one's)."""
        if self.score_stored and self.neg_log_p is not None:
            nlp = self.neg_log_p[: buffer.size]
            scored = ~np.isnan(nlp)  # NaN: not scored; an infinite -log p is the rarest
            probs = np.full(buffer.size, 1.0 / max(int(scored.sum()), 1))
            if scored.any():
                probs[scored] = rank_probabilities(nlp[scored], self.temperature)
            return probs / probs.sum()
        mean = 1.0 / len(self.probs)
        probs = np.full(buffer.size, mean)
        kept = min(len(self.probs), buffer.size)
        probs[:kept] = self.probs[:kept]
        if self.fitted_at is not None:
            new = min(buffer.episodes_added - self.fitted_at, buffer.size)
            probs[(buffer.ptr - 1 - np.arange(new)) % buffer.max_episodes] = mean
        return probs / probs.sum()

    def state_dict(self) -> dict:
        return {"probs": self.probs, "fitted_at": self.fitted_at, "neg_log_p": self.neg_log_p}

    def load_state_dict(self, state: dict) -> None:
        self.probs = state["probs"]
        self.fitted_at = state.get("fitted_at")  # a checkpoint from before it was kept: slots beyond the fit only
        self.neg_log_p = state.get("neg_log_p")  # the density itself is refitted at the next epoch


#: Every goal selector by its ``--selector`` name (None: the hindsight sampler as it is).
REGISTRY: dict[str, type[Selector] | None] = {
    "uniform": None,
    "cher": CHERSelector,
    "mep": MEPSelector,
}
SELECTORS = tuple(REGISTRY)


def upgrade_config(data: dict) -> None:
    """Bring a stored run config of an earlier version up to today's selector fields, in place: a
    CHER run from before ``cher_graph`` ran the symmetric graph, a MEP run from before
    ``mep_score_stored`` gave new episodes the mean priority until the next fit."""
    if data.get("selector") == "cher":
        data.setdefault("cher_graph", CHER_GRAPH_BEFORE_CHOICE)
    if data.get("selector") == "mep":
        data.setdefault("mep_score_stored", False)


def make(cfg) -> Selector | None:
    """The selector that ``cfg.selector`` names, configured by ``cfg`` (None for ``uniform``)."""
    cls = REGISTRY[cfg.selector]
    return None if cls is None else cls.from_config(cfg)
