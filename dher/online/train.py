"""The online training loop (paper Algorithm 1 and Table 3; reference HER ``her/her.py``).

    for epoch in epochs:
        for cycle in n_cycles:                       # the paper's M episodes
            collect W * rollouts_per_worker episodes with exploration, store them
            update the normalisers with relabelled samples of the new episodes
            N times: sample a relabelled batch of W * batch_size, update the agent
            Polyak-update the target networks
        n_test_rollouts deterministic episodes -> test success rate
        checkpoint (atomic), CSV, TensorBoard, learning-curve PNG

Everything a run needs to continue is in the checkpoint (networks, optimisers, normalisers,
replay buffer, RNG states, counters, history), so ``Trainer.resume(run_dir)`` continues a
run killed at any moment from its last finished epoch.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from ..agents import REGISTRY as AGENTS
from ..replay.buffer import EpisodeBuffer
from .diagnostic import StateIO, value_bias
from .config import TrainConfig, pick
from ..core.fields import check_types
from ..envs.goal import ENV_ORIGINS, GoalEnvSpec, make_env, parse_reward_range, trust_env_modules
from ..replay.her import HindsightSampler
from ..core.protocols import GoalAgent
from .rollout import explore, run_episodes
from .vecenv import EnvFactory, EnvGroup
from .. import corrections
from ..core import guards, lifecycle, runio
from ..replay import selectors
from ..core.guards import DivergedError

#: Config fields of earlier versions that no longer exist; a config.json holding one still loads.
#: bher_clip: the loss-weight clip of the former BHER variant (replaced by the published rule).
RETIRED = ("bher_clip",)
#: What earlier versions wrote for "automatic" before these fields took ``None`` (auto).
AUTO_BEFORE = {"gamma": 0.0, "max_episode_steps": 0, "torch_threads": 0, "run_dir": "", "env_module": ""}
#: Config fields a resumed run may change: they do not alter what is learnt.
RESUMABLE = ("epochs", "progress", "tensorboard", "env_procs", "lean_env")


def _one_torch_thread() -> None:
    """Make the calling thread run torch on one thread.  A second OpenMP team (a collection
    thread's, of the run's size) would outnumber the cores, and libgomp then stops spinning for
    every team of the process: the learner's updates became about 2.5x slower (measured at W = 1).
    torch sets a new thread's OpenMP size from the process-wide setting on the thread's first
    query, so that query is made before the setting."""
    torch.get_num_threads()
    torch.set_num_threads(1)


_size = runio.size_text


def replay_shares(cfg: TrainConfig) -> int:
    """How many times ``buffer_size`` the replay buffer holds: once for each virtual worker (the
    reference's workers each keep a buffer of their own; one buffer W times as large, sampled
    uniformly, holds what theirs hold together), or once for all (``buffer_per_worker`` false)."""
    return cfg.n_workers if cfg.buffer_per_worker else 1


def config_from_json(path: Path) -> TrainConfig:
    """The config of a run directory; a damaged or foreign ``config.json`` is a clear error."""
    try:
        data = json.loads(Path(path).read_text())
    except ValueError as exc:
        raise runio.RunDirError(f"{path} is not valid JSON ({exc})") from exc
    return config_from_dict(data, path)


def config_from_dict(data, path) -> TrainConfig:
    """A run config from what a ``config.json`` or a checkpoint holds (``path`` names it in errors),
    configs of earlier versions brought to today's fields."""
    if not isinstance(data, dict):
        raise runio.RunDirError(f"{path} does not hold a config object")
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    for key in RETIRED:
        data.pop(key, None)
    if "env_procs" not in data:  # written before "auto" became None (every later config has env_procs)
        for key, auto in AUTO_BEFORE.items():
            if key in data and data[key] == auto:
                data[key] = None
    if "correction" not in data and "name" in data:  # never written; a guard for hand-made configs
        data["correction"] = data.pop("name")
    if "buffer_per_worker" not in data:  # written before the field: one buffer of buffer_size for all
        # workers, which is the per-worker capacity when there is one worker
        data["buffer_per_worker"] = data.get("n_workers") == 1
    selectors.upgrade_config(data)  # the selector's fields from before they were choices
    if data.get("correction") in corrections.REGISTRY:  # the correction brings its own fields up to date
        corrections.REGISTRY[data["correction"]].upgrade_config(data)
    unknown = sorted(set(data) - known)
    if unknown and runio.is_offline_config(data):
        raise runio.RunDirError(f"{path} is an offline run's (it names a dataset): dher offline --resume continues "
                                "such a run and dher evaluate scores it, not as an online run")
    if unknown:
        raise runio.RunDirError(f"{path} has unknown keys {unknown} (written by another version of dher?)")
    try:
        check_types(data, TrainConfig, "")
        cfg = TrainConfig(**data)
        cfg.validate()
    except (TypeError, ValueError) as exc:
        raise runio.RunDirError(f"{path}: {exc}") from exc
    return cfg


def _logged_epochs(run_dir: Path) -> int:
    """Epochs ``progress.csv`` logs (0 without one); a log that cannot be read is refused, never
    read as empty (a resume would then restart the run and rewrite it)."""
    path = run_dir / "progress.csv"
    if not path.exists():
        return 0
    try:
        return len(runio.read_csv(path))
    except (OSError, ValueError) as exc:
        raise runio.RunDirError(f"{path} cannot be read ({exc}) and {run_dir} has no {runio.CHECKPOINT}: resuming "
                                "would restart the run from epoch 0 over its log; restore the file, or start it "
                                "afresh with --overwrite") from None


def default_run_dir(cfg: TrainConfig) -> Path:
    from ..envs.goal import folder_name

    return runio.timestamped_dir(Path("runs") / f"{folder_name(cfg.env_id)}-s{cfg.seed}")


def trusted_modules(cfg: TrainConfig, cfg_path: Path, named: Sequence[str]) -> None:
    """:func:`dher.envs.goal.trust_env_modules` on a run's config: refuse an env module the
    caller did not name, import those named."""
    trust_env_modules(cfg.env_module, cfg.env_id, cfg_path, named)


class Trainer(lifecycle.RunLifecycle):
    """One online run.  A new run refuses a ``run_dir`` that already holds one unless
    ``overwrite``; :meth:`resume` continues one.  Its life (lock, start, log, checkpoint,
    divergence, resume, close) is :class:`~dher.core.lifecycle.RunLifecycle`'s, shared with the
    offline trainer."""

    UNIT, BUDGET, RESUMABLE = "epoch", "epochs", RESUMABLE

    def __init__(self, cfg: TrainConfig, run_dir: Path | None = None, overwrite: bool = False,
                 _resuming: bool = False, _evaluate_only: bool = False):
        cfg.validate()
        self.cfg = cfg
        self.evaluate_only = _evaluate_only  # built to evaluate a checkpoint: a one-episode buffer, no training
        self.run_dir = Path(run_dir) if run_dir else (Path(cfg.run_dir) if cfg.run_dir else default_run_dir(cfg))
        runio.open_locked(self, self.run_dir, lambda: self._build(cfg, overwrite, _resuming))  # one process a folder

    def _build(self, cfg: TrainConfig, overwrite: bool, _resuming: bool) -> None:
        """The run's parts, in order: its folder and random streams, the envs, then (closing the
        envs on any error) the replay, the correction and the learner, and the counters."""
        if not _resuming:
            self.claim(overwrite, "dher train --resume")
        self.threads, self.threads_why = runio.run_threads(self.run_dir, cfg.torch_threads, _resuming)
        self.rng = runio.seed_run(cfg.seed, self.threads)
        self._build_envs(cfg)
        try:  # from here on an error must not leave env worker processes behind
            self._build_replay(cfg)
            self._build_learner(cfg)
            self._start_counters(cfg)
        except BaseException:
            self.close()
            raise

    def _build_envs(self, cfg: TrainConfig) -> None:
        """The env group (this process's envs and, with --env-procs, the workers'), the env's spec
        with the reward range and discount the run uses, and the diagnostic's state access."""
        n_envs = cfg.n_workers * cfg.rollouts_per_worker
        env_kw = dict(env_module=cfg.env_module, success_key=cfg.success_key, lean=cfg.lean_env)
        first, spec = make_env(cfg.env_id, seed=cfg.seed, max_episode_steps=cfg.max_episode_steps, **env_kw)
        # the envs this process steps; with --env-procs P > 1 worker processes build and step the rest
        local = [first] + [
            make_env(cfg.env_id, seed=cfg.seed + i, max_episode_steps=spec.horizon, **env_kw)[0]
            for i in range(1, EnvGroup.local_count(n_envs, cfg.env_procs))
        ]
        self.envs = local  # until the group is built (close() closes them on an error before)
        given = parse_reward_range(cfg.reward_range)
        if given is not None:
            spec = dataclasses.replace(spec, reward_range=given)
        self.spec: GoalEnvSpec = spec
        self.reward_miss, self.reward_hit = spec.reward_range
        self.gamma = cfg.gamma if cfg.gamma is not None else 1.0 - 1.0 / spec.horizon
        self.state_ios = [StateIO(env) for env in local] if cfg.diagnostic_pairs else None
        self.state_io = self.state_ios[0] if self.state_ios else None  # env 0, always in this process
        factory = EnvFactory(cfg.env_id, [cfg.seed + i for i in range(n_envs)], spec.horizon, cfg.env_module,
                             cfg.success_key, cfg.lean_env)
        self.envs = EnvGroup(local, (spec.obs_dim, spec.goal_dim, spec.act_dim), spec.success_key, cfg.env_procs,
                             factory, self.state_ios, n=n_envs)

    def _build_replay(self, cfg: TrainConfig) -> None:
        """The replay buffer (refused when it and the networks would not fit in memory), the
        hindsight sampler and the goal selector."""
        spec = self.spec
        shares = replay_shares(cfg)
        size = spec.horizon if self.evaluate_only else cfg.buffer_size * shares  # evaluating needs no replay
        need = EpisodeBuffer.estimate_bytes(size, spec.horizon, spec.obs_dim, spec.goal_dim, spec.act_dim,
                                            self.state_io.size if self.state_io else 0)
        od, gd, ad, h = spec.obs_dim, spec.goal_dim, spec.act_dim, cfg.hidden
        params = (runio.mlp_params([od + gd] + [h] * cfg.layers + [ad])
                  + runio.mlp_params([od + gd + ad] + [h] * cfg.layers + [1]))
        batch = cfg.batch_size * cfg.n_workers
        nets = runio.training_bytes(params, batch, max(h, od + gd + ad), cfg.layers + 1)
        scope = " x --n-workers" if shares > 1 else ""
        what = (f"--buffer-size {cfg.buffer_size}{scope} ({_size(need)} for {cfg.env_id}, T={spec.horizon}) with "
                f"--hidden {h} x --layers {cfg.layers} and batches of {batch} (--batch-size x --n-workers)")
        runio.refuse_if_too_big(need + nets, what)
        per_cycle = cfg.n_workers * cfg.rollouts_per_worker
        if not self.evaluate_only and size // spec.horizon < per_cycle:  # before the buffer, whose own check
            least = -(-per_cycle * spec.horizon // shares)  # names no flag; each share holds its workers' episodes
            raise ValueError(f"--buffer-size {cfg.buffer_size}{scope} holds {size // spec.horizon} episodes of "
                             f"{spec.horizon} steps, below the {per_cycle} a cycle collects (--n-workers x "
                             f"--rollouts-per-worker): at least {least}")
        self.buffer = EpisodeBuffer(size, spec.horizon, spec.obs_dim, spec.goal_dim, spec.act_dim,
                                    state_dim=self.state_io.size if self.state_io else 0)
        strategy, k = (cfg.replay_strategy, cfg.replay_k) if cfg.replay_strategy != "none" else ("future", 0.0)
        self.sampler = HindsightSampler(spec.reward_fn, strategy, k)
        self.selector = selectors.make(cfg)

    def _build_learner(self, cfg: TrainConfig) -> None:
        """The correction, the learner it trains with (over the correction's reward range), and
        the context the correction's hooks receive."""
        spec = self.spec
        self.ccfg = cfg.correction_config()
        self.correction = corrections.make(self.ccfg)
        if self.correction.needs_finite_miss and not np.isfinite(self.reward_miss):
            raise ValueError(f"{cfg.env_id} has a dense reward whose never-reaching value {cfg.correction} decays "
                             "toward cannot be measured: pass --reward-range MISS,HIT")
        low, high = self.correction.reward_range(self.reward_miss, self.reward_hit)
        agent_cls, cfg_cls = AGENTS[cfg.algo]
        agent_cls = self.correction.learner(agent_cls)  # e.g. DH's --dh-bootstrap once
        dcfg = pick(cfg, cfg_cls)  # the learner's section of the run config
        self.agent: GoalAgent = agent_cls(spec.obs_dim, spec.goal_dim, spec.act_dim, spec.max_u, self.gamma, dcfg,
                                          reward_range=(low, high))
        # what a correction may use; every part is loaded in place on resume, so one serves the run
        self.context = corrections.Context(
            agent=self.agent, buffer=self.buffer, max_u=spec.max_u, random_eps=cfg.random_eps,
            reward_fn=spec.reward_fn, reward_hit=self.reward_hit,
            resample=lambda n: self.sampler.sample(self.buffer, n, self.rng), gamma=self.gamma,
            v_miss=self.agent.v_miss, replay_k=cfg.replay_k, rng=self.rng,
            regoal=lambda batch, rows: self.sampler.regoal(self.buffer, batch, rows, self.rng))

    def _start_counters(self, cfg: TrainConfig) -> None:
        """Epoch 0: counters, history and the side generators (collection beside the updates, the
        diagnostic), each seeded from the run's seed."""
        self.epoch = 0
        self.counters = {"env_steps": 0, "episodes": 0, "updates": 0, "wall_s": 0.0}
        self.history: list[dict] = []
        self._where = "start"  # where the run is, for divergence messages
        self._saved_epoch = 0  # epoch of the checkpoint on disk
        self.last_nonfinite = 0  # test episodes of the last evaluation that met a non-finite number
        # --overlap: episodes collected beside the updates draw from their own generator
        self.collect_rng = np.random.default_rng([cfg.seed, 1])
        # the value-bias diagnostic draws its pairs from its own generator, so that measuring
        # leaves the run's own random stream, hence what it learns, as it would be without
        self.diag_rng = np.random.default_rng([cfg.seed, 2])
        self._pool = None

    # ------------------------------------------------------------------ pieces
    @property
    def dims(self) -> tuple[int, int, int]:
        return self.spec.obs_dim, self.spec.goal_dim, self.spec.act_dim

    def explore_policy(self, obs: np.ndarray, g: np.ndarray) -> np.ndarray:
        c = self.cfg
        return explore(self.agent.act(obs, g), self.spec.max_u, c.noise_eps, c.random_eps, self.rng)

    def collect(self):
        """Collect one cycle's episodes with the current policy and store them.  With env worker
        processes the policy runs on one torch thread meanwhile, so that no spinning OpenMP
        thread of the learner takes the core a worker steps on."""
        threads = torch.get_num_threads()
        if self.envs.procs > 1 and threads > 1:
            torch.set_num_threads(1)
        try:
            out = run_episodes(self.envs, self.spec.horizon, self.explore_policy, self.rng, self.dims,
                               bool(self.state_ios), self.spec.success_key)
        finally:
            torch.set_num_threads(threads)
        return self.store(*out)

    def collect_async(self):
        """Start collecting one cycle's episodes in a thread, with a frozen copy of the current
        policy and the collection generator (``--overlap``); ``.result()`` gives what
        :meth:`store` takes.  The learner may update meanwhile: the episodes lag it by one cycle."""
        from concurrent.futures import ThreadPoolExecutor

        act, c, rng = self.agent.frozen_policy(), self.cfg, self.collect_rng

        def policy(obs, g):
            return explore(act(obs, g), self.spec.max_u, c.noise_eps, c.random_eps, rng)

        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="dher-collect",
                                            initializer=_one_torch_thread)
            self._pool.submit(lambda: None).result()
            torch.set_num_threads(self.threads)  # the learner's setting, for threads started later
        return self._pool.submit(run_episodes, self.envs, self.spec.horizon, policy, rng, self.dims,
                                 bool(self.state_ios), self.spec.success_key)

    def store(self, eps, stats):
        """Store collected episodes: buffer, correction, normalisers, counters."""
        if stats.nonfinite.any():
            raise DivergedError(f"{int(stats.nonfinite.sum())} of {len(eps)} exploring episodes met a non-finite "
                                "action, observation or reward", self._where)
        slots = self.buffer.add(eps)
        self.correction.on_store(slots, self.context)
        if self.selector is not None:  # e.g. MEP scores the new episodes by its density
            self.selector.on_store(self.buffer, slots)
        # reference HER: normalise with relabelled samples of the new episodes
        n = int(eps.lengths.sum())
        norm_batch = self.sampler.sample(self.buffer, n, self.rng, episodes=self.rng.choice(slots, size=n))
        self.agent.update_normalizers(norm_batch.obs, norm_batch.g)
        self.counters["env_steps"] += stats.steps
        self.counters["episodes"] += len(eps)
        return stats

    def sample_batch(self, batch_size: int):
        """A relabelled batch (through the goal selector, if any, then the correction's
        resampling) and the correction's sampling stats."""
        batch = self._draw(batch_size, self.rng)
        self.check_rewards(batch.reward)
        return batch, self.correction.resample(batch, self.context)

    def _draw(self, n: int, rng: np.random.Generator):
        if self.selector is None:
            return self.sampler.sample(self.buffer, n, rng)
        return self.selector.sample(self.sampler, self.buffer, n, rng)

    def diagnostic_batch(self, n: int, rng: np.random.Generator):
        """``n`` replayed pairs drawn as the updates draw theirs (the goal selector, then the
        correction's resampling, e.g. Filtered-HER's), from the generator ``rng`` alone, leaving the
        run as it was: the selector's state (CHER's step count) is put back, and the correction
        resamples with a context bound to ``rng``.  With ``--diagnostic-draw sampler``: the plain HER
        sampler's pairs, for every variant."""
        if self.cfg.diagnostic_draw == "sampler":
            return self.sampler.sample(self.buffer, n, rng)
        kept = self.selector.state_dict() if self.selector is not None else None
        batch = self._draw(n, rng)
        if kept is not None:
            self.selector.load_state_dict(kept)
        ctx = dataclasses.replace(self.context, rng=rng,
                                  resample=lambda k: self.sampler.sample(self.buffer, k, rng),
                                  regoal=lambda b, rows: self.sampler.regoal(self.buffer, b, rows, rng))
        self.correction.resample(batch, ctx)
        return batch

    def check_rewards(self, reward: np.ndarray) -> None:
        """A relabelled reward outside the reward range in use is an error, never a silent clip."""
        lo, hi = self.reward_miss, self.reward_hit
        bad = (reward < lo - 1e-6) | (reward > hi + 1e-6)
        if bad.any():
            v = float(reward[np.flatnonzero(bad)[0]])
            raise ValueError(f"{self.cfg.env_id}: compute_reward gave {v:.6g}, outside the reward range "
                             f"[{lo:g}, {hi:g}] in use ({'given' if self.cfg.reward_range != 'auto' else 'measured'}"
                             "); pass --reward-range MISS,HIT that holds every reward")

    def corrected_update(self, batch) -> dict:
        """Apply the configured correction to a batch and update the agent."""
        stats = self.correction.apply(batch, self.context)
        try:
            metrics = {**self.agent.update(batch), **stats}
        except RuntimeError as exc:
            guards.diverged_on_error(self._where, self.agent, exc)
            raise
        guards.check_metrics(self._where, metrics, self.cfg.q_limit)
        return metrics

    def train_cycle(self) -> list[dict]:
        bs = self.cfg.batch_size * self.cfg.n_workers
        metrics = []
        where = self._where
        for i in range(self.cfg.n_batches):
            self._where = f"{where}, update {i + 1}"
            batch, stats = self.sample_batch(bs)
            metrics.append({**self.corrected_update(batch), **stats})
        self._where = where
        self.agent.update_target()
        self.counters["updates"] += self.cfg.n_batches
        return metrics

    def q_range_excess(self, q: float) -> float:
        """How far a mean critic estimate lies outside the values the rewards allow, [v_miss,
        v_hit] = [miss, hit] / (1 - gamma), in units of that range's width (0 inside it)."""
        lo, hi = self.agent.v_miss, self.agent.v_hit
        width = hi - lo
        if not (np.isfinite(width) and width > 0 and np.isfinite(q)):
            return 0.0
        return float(max(lo - q, q - hi, 0.0) / width)

    def check_q_range(self) -> None:
        """Stop as diverged when the mean critic estimate has been out of range (beyond
        ``q_range_tolerance``) for ``q_range_patience`` epochs in a row."""
        n, tol = self.cfg.q_range_patience, self.cfg.q_range_tolerance
        recent = [r.get("q_range_excess", 0.0) for r in self.history[-n:]] if n else []
        if n and len(recent) == n and all(x > tol for x in recent):
            q = self.history[-1]["q_mean"]
            self._q_tripped = self.epoch  # checked after its checkpoint: that checkpoint is the one kept
            raise DivergedError(f"mean Q {q:.4g} has been outside the values the rewards allow "
                                f"[{self.agent.v_miss:.4g}, {self.agent.v_hit:.4g}] by more than "
                                f"{tol:g} of their range for {n} epochs", f"epoch {self.epoch}",
                                "--q-range-tolerance / --q-range-patience set this guard")

    def evaluate(self, n_episodes: int, progress: bool = False) -> tuple[float, float]:
        """Deterministic episodes; returns (success rate, mean return).  An episode that met a
        non-finite action or observation counts as a failure; their number is ``self.last_nonfinite``.
        ``progress``: a bar of the episodes on stderr, where stderr is a terminal."""
        from tqdm import tqdm

        if n_episodes < 1:
            raise ValueError(f"the number of evaluation episodes must be >= 1, got {n_episodes}")
        succ, rets, bad = [], [], 0
        with tqdm(total=n_episodes, desc="evaluating", unit="episode", disable=None if progress else True,
                  leave=False) as bar:
            while len(succ) < n_episodes:
                n = min(len(self.envs), n_episodes - len(succ))
                _, stats = run_episodes(self.envs, self.spec.horizon, self.agent.act, self.rng, self.dims,
                                        success_key=self.spec.success_key, n=n)
                succ += stats.success.tolist()
                rets += stats.returns.tolist()
                bad += int(stats.nonfinite.sum())
                bar.update(n)
        self.last_nonfinite = bad
        return float(np.mean(succ)), float(np.mean(rets))

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        return {
            "format": 1,
            "config": dataclasses.asdict(self.cfg),
            "epoch": self.epoch,
            "agent": self.agent.state_dict(),
            "buffer": self.buffer.state_dict(),
            "rng": self.rng.bit_generator.state,
            "collect_rng": self.collect_rng.bit_generator.state,
            "diag_rng": None if self.diag_rng is self.rng else self.diag_rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "counters": dict(self.counters),
            "selector": self.selector.state_dict() if self.selector else None,
            "correction": self.correction.state_dict(),
            "history": list(self.history),
        }

    def load_state_dict(self, state: dict) -> None:
        self.epoch = self._saved_epoch = int(state["epoch"])
        self.agent.load_state_dict(state["agent"])
        if self.evaluate_only:  # the policy and its normalisers are all an evaluation needs
            self.history = list(state["history"])
            return
        self.buffer.load_state_dict(state["buffer"])
        self.rng.bit_generator.state = state["rng"]
        if "collect_rng" in state:
            self.collect_rng.bit_generator.state = state["collect_rng"]
        if state.get("diag_rng") is not None:
            self.diag_rng.bit_generator.state = state["diag_rng"]
        else:  # a run checkpointed before the diagnostic had its own generator goes on as it began
            self.diag_rng = self.rng
        torch.set_rng_state(state["torch_rng"])
        self.counters = dict(state["counters"])
        if self.selector is not None:
            self.selector.load_state_dict(state["selector"])
        self.correction.load_state_dict(state.get("correction") or {})
        self.history = list(state["history"])

    @classmethod
    def for_evaluation(cls, run_dir: str | Path, env_modules: Sequence[str] = ()) -> "Trainer":
        """A run's last checkpoint, ready for :meth:`evaluate`: the policy and normalisers loaded,
        the replay buffer neither allocated nor read (a 2 GB buffer costs an evaluation nothing)."""
        return cls.resume(run_dir, progress=False, tensorboard=False, _evaluate_only=True, env_modules=env_modules)

    @classmethod
    def resume(cls, run_dir: str | Path, _evaluate_only: bool = False, env_modules: Sequence[str] = (),
               **overrides) -> "Trainer":
        """Rebuild a run from its directory and load its last checkpoint, under the run's lock from
        before the checkpoint is read (a run ending its last epoch elsewhere cannot be read half-way
        and then written back an epoch): :meth:`_resume`."""
        with runio.locked_if_there(run_dir):
            return cls._resume(run_dir, _evaluate_only, env_modules, **overrides)

    @classmethod
    def _resume(cls, run_dir: str | Path, _evaluate_only: bool = False, env_modules: Sequence[str] = (),
                **overrides) -> "Trainer":
        """Rebuild a run from its directory and load its last checkpoint.

        ``overrides`` may change only :data:`RESUMABLE` fields, which do not alter what is learnt
        (``epochs`` to train longer, never below the epochs done; ``progress``; ``tensorboard``;
        ``env_procs`` and ``lean_env``, bit-identical to the defaults).  ``env_modules``: the env
        modules the caller names, which a run folder's config may then import (:func:`trusted_modules`).
        """
        run_dir = Path(run_dir)
        cfg_path = run_dir / "config.json"
        if not cfg_path.exists():
            raise FileNotFoundError(f"{run_dir} does not exist" if not run_dir.exists() else
                                    f"{run_dir} is a file, not a run folder" if not run_dir.is_dir() else
                                    f"{run_dir} is not a dher run directory (no config.json)")
        cfg = config_from_json(cfg_path)
        cls.refuse_changes(overrides, TrainConfig, dataclasses.asdict(cfg))
        ckpt = run_dir / runio.CHECKPOINT
        state = runio.load_checkpoint(run_dir) if ckpt.exists() else None
        if state is None:
            logged = _logged_epochs(run_dir)
            if logged:
                raise runio.RunDirError(f"{run_dir} logs {logged} epochs but its {runio.CHECKPOINT} is gone: resuming "
                                        "would restart it from epoch 0; start it afresh with --overwrite")
        else:
            trained = state.get("config")
            if not isinstance(trained, dict):
                raise runio.RunDirError(f"{ckpt} does not record the config it was trained with")
            runio.refuse_config_mismatch(dataclasses.asdict(config_from_dict(trained, ckpt)), dataclasses.asdict(cfg),
                                         RESUMABLE, ckpt, cfg_path)
        trusted_modules(cfg, cfg_path, env_modules)
        cfg = dataclasses.replace(cfg, **overrides)
        cls.refuse_short_budget(cfg, int(state["epoch"]) if state else 0, run_dir)
        trainer = cls(cfg, run_dir, _resuming=True, _evaluate_only=_evaluate_only)
        trainer.refuse_other_reward(_evaluate_only)
        return trainer.continued(state, cfg_path, repair=not _evaluate_only) if state is not None else trainer

    def refuse_other_reward(self, evaluate_only: bool) -> None:
        """The env built again probes the goals the run's env probed (same id, seed and code) but
        its ``compute_reward`` gives other rewards on them (``run.json``'s ``reward_probe``): an
        instance given again with another threshold, a reward type changed, the env's code edited.
        A resume would train on another reward than the run's: refused; an evaluation or a load,
        which train nothing, warn (success is the env's own, so it scores another task)."""
        try:
            was = json.loads((self.run_dir / "run.json").read_text()).get("reward_probe")
        except (OSError, ValueError, AttributeError):
            return
        now = self.spec.reward_probe
        if not (isinstance(was, dict) and now) or was.get("goals") != now["goals"] or was.get("rewards") == now["rewards"]:
            return
        what = (f"the env's compute_reward gives other rewards than when {self.run_dir} was trained, on the same "
                f"{now['pairs']} pairs of probed goals: its reward changed (another distance threshold or reward "
                "type given to the env, or its code edited)")
        if evaluate_only:
            import warnings

            warnings.warn(f"{what}; this scores the policy on that other task", UserWarning, stacklevel=4)
            return
        self.close()
        raise runio.RunDirError(f"{what}; resuming would train on another reward than the run's: pass the env it was "
                                "trained on, or start a new run")

    def saved(self) -> None:
        self._saved_epoch = self.epoch

    def kept_note(self) -> str | None:
        tripped = getattr(self, "_q_tripped", None)
        if tripped is not None and tripped == self._saved_epoch:
            return f"the checkpoint of epoch {tripped}, the epoch that tripped the guard, is kept"
        return None

    def last_saved(self) -> int:
        return self._saved_epoch

    # ------------------------------------------------------------------ loop
    def _plot(self, rows: list[dict]) -> None:
        runio.plot_curve(self.run_dir / "curve.png", rows, f"{self.cfg.env_id} (seed {self.cfg.seed})")

    def _run_meta(self) -> dict:
        """What ``run.json`` records besides the versions."""
        sp = self.spec
        meta = {"gamma": self.gamma, "horizon": sp.horizon,
                "obs_dim": sp.obs_dim, "goal_dim": sp.goal_dim, "act_dim": sp.act_dim,
                "success_key": sp.success_key, "reward_range": list(sp.reward_range), "sparse_reward": sp.sparse,
                "reward_probe": sp.reward_probe,
                "target_clip": list(self.agent.clip) if self.agent.clip else None,
                "torch_threads": self.threads, "torch_threads_why": self.threads_why}
        if self.cfg.env_id in ENV_ORIGINS:  # an env dher.learn was given as an instance or a factory
            meta["env_made_from"] = ENV_ORIGINS[self.cfg.env_id]
        return meta

    def train(self, on_epoch=None) -> list[dict]:
        """Train from the current epoch to ``cfg.epochs``; returns the history.  ``on_epoch(row)`` is
        called with each epoch's log row (the CLI prints a line with it when the bar is off;
        ``progress=False`` alone is silent); when it returns ``False`` the run stops after that
        epoch (checkpointed, so a resume continues it).

        Raises :class:`~dher.core.guards.DivergedError` (after writing ``diverged.json``) when a number
        stops being finite; the checkpoint of the last finished epoch is left as it was."""
        if self.evaluate_only:
            raise RuntimeError("this trainer was built for evaluation (Trainer.for_evaluation): resume the run to train")
        return self.run(self._run_meta(), lambda: self._train(on_epoch))

    def _train(self, on_epoch=None) -> list[dict]:
        from tqdm import tqdm

        c = self.cfg
        log = lifecycle.RunLog(self.run_dir, c.tensorboard, self.epoch, "epoch", self._plot)
        bar = tqdm(total=c.epochs * c.n_cycles, initial=self.epoch * c.n_cycles, disable=not c.progress,
                   desc=f"{c.env_id} s{c.seed}", unit="cycle", dynamic_ncols=True)
        try:
            while self.epoch < c.epochs:
                t0 = time.perf_counter()
                t_roll = t_upd = 0.0
                steps0, upd0 = self.counters["env_steps"], self.counters["updates"]
                train_succ, metrics = [], []
                if self.selector is not None:  # e.g. MEP refits its trajectory density
                    self.selector.on_epoch(self.buffer, self.rng)
                pending = None
                for cycle in range(c.n_cycles):
                    self._where = f"epoch {self.epoch + 1}, cycle {cycle + 1}"
                    ta = time.perf_counter()
                    if pending is None:
                        stats = self.collect()
                    else:  # collected during the previous cycle's updates
                        stats = self.store(*pending.result())
                    train_succ += stats.success.tolist()
                    tb_ = time.perf_counter()
                    pending = self.collect_async() if c.overlap and cycle + 1 < c.n_cycles else None
                    metrics += self.train_cycle()
                    t_roll += tb_ - ta
                    t_upd += time.perf_counter() - tb_
                    bar.update(1)
                self._where = f"epoch {self.epoch + 1}, test episodes"
                bar.set_postfix_str(f"{c.n_test_rollouts} test episodes")  # the bar stands at the epoch's last cycle
                test_succ, test_ret = self.evaluate(c.n_test_rollouts)
                if self.last_nonfinite:
                    raise DivergedError(f"{self.last_nonfinite} of {c.n_test_rollouts} test episodes met a non-finite "
                                        "action or observation", self._where)
                if c.diagnostic_pairs:  # Monte-Carlo returns of replayed pairs: seconds to minutes an epoch
                    bar.set_postfix_str(f"value-bias diagnostic, {c.diagnostic_pairs} pairs")
                diag = value_bias(self, c.diagnostic_pairs, self.diag_rng) if c.diagnostic_pairs else {}
                self.epoch += 1
                dt = time.perf_counter() - t0
                self.counters["wall_s"] += dt
                def mean(k):  # over the updates that logged k (TD3 logs its actor loss on its delayed steps only)
                    vals = [m[k] for m in metrics if k in m]
                    return float(np.mean(vals)) if vals else float("nan")
                row = {
                    "epoch": self.epoch,
                    "env_steps": self.counters["env_steps"],
                    "episodes": self.counters["episodes"],
                    "updates": self.counters["updates"],
                    "test_success": test_succ,
                    "test_return": test_ret,
                    "train_success": float(np.mean(train_succ)),
                    "q_mean": mean("q_mean"),
                    "target_mean": mean("target_mean"),
                    "critic_loss": mean("critic_loss"),
                    "actor_loss": mean("actor_loss"),
                    "env_steps_per_s": (self.counters["env_steps"] - steps0) / max(t_roll, 1e-9),
                    "updates_per_s": (self.counters["updates"] - upd0) / max(t_upd, 1e-9),
                    "epoch_s": dt,
                    "wall_s": self.counters["wall_s"],
                }
                extra = sorted({k for m in metrics for k in m} - {"q_mean", "target_mean", "critic_loss", "actor_loss"})
                row.update({k: float(np.mean([m[k] for m in metrics if k in m])) for k in extra})
                row.update(diag)
                row["q_range_excess"] = self.q_range_excess(row["q_mean"])
                log.record(self.history, row, self.save)
                self.check_q_range()
                bar.set_postfix(test_success=f"{test_succ:.2f}", q=f"{row['q_mean']:.1f}")
                said = on_epoch(row) if on_epoch is not None else None
                if said is False or (isinstance(said, np.bool_) and not said):  # as an SB3 callback stops
                    break  # the epoch is checkpointed: a resume goes on from here (None goes on)
        finally:
            bar.close()
            log.close()
        return self.history

    def close_parts(self) -> None:
        """Stop the env workers and close the envs (:meth:`close` also frees the lock)."""
        if getattr(self, "_pool", None) is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        envs = getattr(self, "envs", None)
        if isinstance(envs, EnvGroup):
            envs.close()
        elif envs:
            for env in envs:
                env.close()
        self.envs = []
