"""Offline training: one dataset file, one learner, a run directory like the online side.

    dher offline --dataset datasets/hopper/hopper-medium.hdf5 --algo brac --steps 500000
    dher offline --dataset ... --algo brac --goal-conditioned true --correction decayed   # offline DH
    dher offline --resume RUN_DIR

The run directory holds ``config.json``, ``run.json`` (versions, dataset metadata, reference
returns), ``progress.csv`` (one row per evaluation: mean return, D4RL-normalised score against
D4RL's reference returns and against locally measured ones, goal success for goal-conditioned
runs, training metrics), ``curve.png``, TensorBoard events under ``tb/``, an atomically written ``checkpoint.pt`` after every
evaluation (``--resume`` continues from it) and ``final.json``: the *final* policy evaluated on
``final_episodes`` seeded episodes (the paper: 100 rollouts), not the best evaluation.

Evaluation episodes are seeded (``eval_seed + k`` for episode k), so every evaluation of every
learner meets the same initial states and, goal-conditioned, the same goals.  Goal-conditioned
evaluation draws each episode's goal from the same high-return pool as training; an episode is
a success when some state comes within ``goal_tol`` of its goal.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from typing import Optional, Sequence
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from ..core import decay, guards, lifecycle, runio
from ..envs.goal import SUCCESS_KEYS, split_env_id, trust_env_modules
from ..core.fields import check_finite_fields, check_types, choice, doc, pick, require, sections_of
from .agents import REGISTRY as LEARNERS
from .agents import OfflineAgentConfig, make_agent
from .datasets import DatasetError, dataset_name, env_spec_of, fingerprint, load
from .replay import DatasetGoalReplay, OfflineReplay, goal_distance, segment_m
from .scores import D4RL_REF, normalized_score


@dataclass
class OfflineRunConfig:
    """The offline run: the dataset, goal conditioning and offline DH's decay, budget, evaluation."""

    dataset: str = doc("a D4RL-layout .hdf5 file, a Minari folder, or a Minari dataset id under "
                       "MINARI_DATASETS_PATH", "")
    env_id: Optional[str] = doc("env to evaluate in; auto: the dataset's (Minari env_spec / eval_env_spec, or "
                                "the metadata's env_id); a different id is an error", None)
    goal_conditioned: bool = doc("learn a goal-conditioned policy (its goals: --goals)", False)
    goals: str = doc("goal-conditioned: whose goals; states: states of high-return trajectories (the paper's recipe "
                     "for datasets without goals); dataset: a goal env's own desired goals, relabelled with its "
                     "achieved goals and rewarded by its compute_reward, success from its info (as online); auto: "
                     "dataset when the data holds achieved goals, else states", "auto")
    correction: str = doc("goal-conditioned only: her (plain hindsight) or decayed (offline Decayed-HER)", "her")
    relabel_p: float = doc("share of hindsight samples (goal = a later state of the same trajectory)", 0.8)
    window: int = doc("hindsight goals lie 1..window steps ahead; also the longest m(e) segment", 10)
    goal_top_frac: float = doc("goals are drawn from this top fraction of trajectories by return", 0.1)
    goal_tol: float = doc("success tolerance: RMS distance of normalised states", 0.5)
    goal_reward_weight: float = doc("weight of the sparse goal signal added to the external reward", 1.0)
    dh_c: float = doc("offline DH: c, the upper clip of m(e) (the online --dh-c)", 0.99)
    dh_min: float = doc("offline DH: lower clip of m(e); 0 keeps the paper's (0, c], where m can underflow to 0",
                        0.0)
    steps: int = doc("gradient steps of the main learner (BRAC: 5e5, the paper: 1e6)", 500_000)
    batch_size: int = doc("minibatch size", 256)
    eval_every: int = doc("steps between evaluations (BRAC: 5000)", 5_000)
    eval_episodes: int = doc("episodes per evaluation during training", 10)
    final_episodes: int = doc("episodes of the final evaluation (the paper: 100)", 100)
    eval_seed: int = doc("seed of evaluation episode k is eval_seed + k", 100_000)
    max_episode_steps: Optional[int] = doc("evaluation time limit; auto: the env's (1000 for MuJoCo locomotion)",
                                           None)
    seed: int = doc("seed of networks and sampling", 0)
    torch_threads: Optional[int] = doc("torch intra-op threads; auto: the cores divided by the runs sharing them "
                                       "(the number used is in run.json)", None)
    run_dir: Optional[str] = doc("run directory; auto: runs/offline/<dataset>-<algo>-s<seed>-<date>-<time>", None)
    progress: bool = doc("show a progress bar", True)
    tensorboard: bool = doc("write TensorBoard event files (run_dir/tb)", True)

    def validate(self) -> None:
        if not self.dataset:
            raise ValueError("--dataset is required")
        check_finite_fields(self, OfflineRunConfig)
        require(self, "relabel_p", 0.0 <= self.relabel_p <= 1.0, "in [0, 1]")
        require(self, "goal_top_frac", 0.0 < self.goal_top_frac <= 1.0, "in (0, 1]")
        require(self, "goal_tol", self.goal_tol > 0, "> 0")
        require(self, "goal_reward_weight", self.goal_reward_weight >= 0, ">= 0")
        for name in ("seed", "eval_seed"):
            require(self, name, getattr(self, name) >= 0, "an integer >= 0")
        for name in ("torch_threads", "max_episode_steps"):
            require(self, name, getattr(self, name) is None or getattr(self, name) >= 1, "an integer >= 1 or auto")
        choice(self, "correction", tuple(DECAYS))
        choice(self, "goals", GOAL_SOURCES)
        require(self, "dh_c", 0.0 < self.dh_c <= 1.0, "in (0, 1]")
        require(self, "dh_min", 0.0 <= self.dh_min < self.dh_c, "in [0, --dh-c)")
        for name in ("steps", "batch_size", "eval_every", "eval_episodes", "final_episodes", "window"):
            require(self, name, getattr(self, name) >= 1, "an integer >= 1")


@dataclass
class OfflineConfig(OfflineAgentConfig, OfflineRunConfig):
    """An offline run's configuration: the run section and the learner section
    (:class:`~dher.offline.agents.OfflineAgentConfig`), one flat namespace of flags."""

    def validate(self) -> None:
        for section in sections_of(OfflineConfig):
            section.validate(self)
        learner = LEARNERS[self.algo]
        if DECAYS[self.correction] and not (self.goal_conditioned and learner.takes_decay):
            able = ", ".join(name for name, cls in LEARNERS.items() if cls.takes_decay)
            raise ValueError(f"offline Decayed-HER (--correction {self.correction}) needs --algo {able} "
                             "--goal-conditioned true")
        if learner.warm_started and self.warm_start >= self.steps:
            raise ValueError(f"--warm-start {self.warm_start} leaves no step of --steps {self.steps} in which the Q term "
                             f"enters {self.algo}'s policy loss: give --warm-start below --steps")

    #: Fields only a goal-conditioned run reads, and only offline Decayed-HER.
    GOAL_FIELDS = ("goals", "correction", "relabel_p", "window", "goal_top_frac", "goal_tol", "goal_reward_weight")
    DECAY_FIELDS = ("dh_c", "dh_min", "dh_value_penalty")

    def idle_fields(self, given) -> list[str]:
        """The fields among ``given`` (those the user set) this run never reads, each as a sentence:
        a learner's parameter under another learner (``bcq_phi`` with BRAC; each learner names the
        fields it reads, ``reads``), a goal-conditioned run's without ``goal_conditioned``, offline
        DH's without ``correction decayed``."""
        learner_fields = set().union(*(cls.reads for cls in LEARNERS.values()))
        idle = []
        for name in given:
            if name in learner_fields and name not in LEARNERS[self.algo].reads:
                owners = [k for k, cls in LEARNERS.items() if name in cls.reads]
                idle.append(f"{name} does nothing in this run: it is read by algo {' or '.join(owners)} only "
                            f"(this run: algo {self.algo})")
            elif name in self.GOAL_FIELDS and not self.goal_conditioned:
                idle.append(f"{name} does nothing in this run: it is read by goal-conditioned runs only (this run: "
                            "goal_conditioned false)")
            elif name in self.DECAY_FIELDS and not DECAYS.get(self.correction):
                idle.append(f"{name} does nothing in this run: it is read by correction decayed only (this run: "
                            f"correction {self.correction})")
        return idle

    def plan(self) -> str:
        """What a run of this config does in all, said before it starts (BRAC's cloning comes on top
        of ``--steps``)."""
        parts, learner = [], LEARNERS[self.algo]
        if learner.clones_first and self.bc_steps:
            parts.append(f"{self.bc_steps:,} steps of behaviour cloning, then")
        parts.append(f"{self.steps:,} steps of {self.algo}")
        if learner.warm_started and self.warm_start:
            parts.append(f"(the Q term enters the policy loss after {self.warm_start:,} of them)")
        total = self.steps + (self.bc_steps if learner.clones_first else 0)
        return " ".join(parts) + (f": {total:,} gradient steps in all" if total != self.steps else "")


def refuse_unsupported_actions(space, env_id: str) -> None:
    """The offline learners act in ``[-h, h]`` on every dimension (``h`` the box's high): a
    discrete space (an IndexError before) and a box of another shape (``[0, 1] x [-3, 3]``, whose
    actions were clipped to ``[-1, 1]`` without a word) are refused, with the way round."""
    low, high = getattr(space, "low", None), getattr(space, "high", None)
    shape = getattr(space, "shape", None)
    if low is None or high is None or not shape or len(shape) != 1:
        what = f"{type(space).__name__} actions" + (f" of shape {shape}" if shape else "")
        raise ValueError(f"{env_id} has {what}; dher's offline learners take a flat continuous (Box) action "
                         "space only")
    lo, hi = np.asarray(low, np.float64), np.asarray(high, np.float64)
    if not (np.all(np.isfinite(hi)) and np.all(hi > 0) and np.allclose(lo, -hi) and np.allclose(hi, hi[0])):
        raise ValueError(f"{env_id}'s action box is [{', '.join(f'{a:.3g}' for a in lo)}] to "
                         f"[{', '.join(f'{b:.3g}' for b in hi)}]; dher's offline learners act in [-h, h] on every "
                         "dimension (one h for all): register the env wrapped in gymnasium.wrappers.RescaleAction(env, "
                         "-1, 1) under an id of your own (--env-id MODULE:ID), and rescale the dataset's actions the "
                         "same way")


def refuse_actions_outside(trajs, space, name: str, env_id: str, slack: float = 0.01) -> None:
    """Refuse a dataset whose actions leave the env's action box by more than ``slack`` of its
    width: recorded at another action scale, they would be clamped to the box's edge wherever a
    likelihood reads them (behaviour cloning's fit then collapses onto the edge)."""
    lo, hi = np.asarray(space.low, np.float64), np.asarray(space.high, np.float64)
    a_min = np.min([t.actions.min(axis=0) for t in trajs], axis=0)
    a_max = np.max([t.actions.max(axis=0) for t in trajs], axis=0)
    tol = slack * (hi - lo)
    bad = np.flatnonzero((a_min < lo - tol) | (a_max > hi + tol))
    if len(bad):
        d = int(bad[0])
        raise ValueError(f"{name}: actions of dimension {d} span [{a_min[d]:.3g}, {a_max[d]:.3g}], outside {env_id}'s "
                         f"action space [{lo[d]:.3g}, {hi[d]:.3g}]: the data were recorded at another action scale "
                         "(rescale them into the space), and the policy can only take actions inside it")


def _config_json(cfg_path: Path) -> dict:
    """A run's ``config.json`` as a complete config dict, or RunDirError: not JSON, not an
    object, unknown keys (an online run's, said so), wrong types."""
    known = {f.name for f in dataclasses.fields(OfflineConfig)}
    try:
        now = json.loads(cfg_path.read_text())
    except ValueError as exc:
        raise runio.RunDirError(f"{cfg_path} is not valid JSON ({exc})") from exc
    if not isinstance(now, dict):
        raise runio.RunDirError(f"{cfg_path} does not hold a config object")
    now = stored_config(now)
    if set(now) - known:
        online = " (an online run: dher train --resume continues it)" if "env_id" in now and "dataset" not in now \
            else ""
        raise runio.RunDirError(f"{cfg_path} has unknown keys {sorted(set(now) - known)}{online}")
    check_types(now, OfflineConfig, str(cfg_path))
    try:
        return dataclasses.asdict(OfflineConfig(**now))
    except TypeError as exc:
        raise runio.RunDirError(f"{cfg_path}: {exc}") from exc


def stored_config(cfg: dict) -> dict:
    """A stored offline config (a checkpoint's or ``config.json``) in today's fields: renamed keys,
    earlier "automatic" values, and ``goals`` for runs from before it (they learnt from state goals)."""
    out = {RENAMED.get(k, k): (None if AUTO_BEFORE.get(k, object()) == v else v) for k, v in cfg.items()}
    out.setdefault("goals", "states")
    for key, before in ADDED_SINCE.items():  # fields added later: what the run did before them
        out.setdefault(key, before(out))
    return out


def _own_success(info: dict) -> float:
    """The env's own success flag (``info['is_success']`` or ``info['success']``, as online), NaN
    for an env that reports none."""
    return float(next((info[k] for k in SUCCESS_KEYS if k in info), math.nan))


#: Where goal-conditioned goals come from (``--goals``).
GOAL_SOURCES = ("auto", "states", "dataset")
#: Learners whose policy loss takes the Q term only after ``warm_start`` steps.
#: The offline corrections by ``--correction`` name: whether hindsight rows are decayed (offline
#: Decayed-HER, m(e) from the policy's density: :func:`dher.offline.replay.segment_m`) or kept (HER).
DECAYS = {"her": False, "decayed": True}
#: What earlier versions wrote before a field was renamed (dh_clip: the online name is dh_c) or
#: took ``None`` for "automatic".
RENAMED = {"dh_clip": "dh_c"}
AUTO_BEFORE = {"env_id": "", "max_episode_steps": 0, "torch_threads": 0, "run_dir": ""}
#: Learner fields added after runs were kept, and the value that gives what such a run did: BCQ
#: acted with ``n_action_samples`` candidates, BEAR's MMD compared squashed actions (2026-12-21).
ADDED_SINCE = {"bcq_act_samples": lambda cfg: cfg.get("n_action_samples", 10),
               "bear_mmd_space": lambda cfg: "squashed"}
#: Config fields a resumed run may change (they do not alter what is learnt).
RESUMABLE = ("steps", "progress", "tensorboard")


#: Divergence guard of the offline learners: a mean Q beyond this magnitude stops the run.
Q_LIMIT = 1e7


class _FlattenGoal(gym.ObservationWrapper):
    """A goal env seen as a plain env: observation = [observation, desired_goal]."""

    def __init__(self, env):
        super().__init__(env)
        sp = env.observation_space
        lo = np.concatenate([sp["observation"].low, sp["desired_goal"].low])
        hi = np.concatenate([sp["observation"].high, sp["desired_goal"].high])
        self.observation_space = gym.spaces.Box(lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32)

    def observation(self, obs):
        return np.concatenate([obs["observation"], obs["desired_goal"]]).astype(np.float32)


def make_offline_env(env_id: str, max_episode_steps: int | None = None, kwargs: dict | None = None):
    """The evaluation env: a Gymnasium env with Box observations (a goal env is flattened).
    ``kwargs`` are the env's own (from a Minari ``env_spec``)."""
    from ..envs import goal as _envs  # registers dher's own envs

    _envs._register_optional_suites(env_id)
    try:
        env = gym.make(env_id, max_episode_steps=max_episode_steps or None, **(kwargs or {}))
    except (gym.error.Error, ImportError) as exc:  # ImportError: the module of a 'module:Id' is not installed
        raise ValueError(f"cannot make env {env_id!r}: {exc}") from exc
    if isinstance(env.observation_space, gym.spaces.Dict):
        env = _FlattenGoal(env)
    return env


def _unplain(value, where: str = "kwargs", named: Sequence[str] = ()) -> str | None:
    """The first leaf of a dataset's env arguments that is not plain, as ``kwargs[...] = value``
    (None when all are): plain are numbers, booleans, None and strings without a dot, colon or
    slash (a name like ``"sparse"`` or a maze cell ``"g"``; not ``"pkg.mod.Class"`` or a path), and
    a dotted name in a package the caller named (``named``: its env modules)."""
    odd = _first_unplain(value, where, {m.split(".")[0] for m in named})
    return None if odd is None else f"{odd[0]} = {odd[1]!r}"


def _first_unplain(value, where: str, packages: set[str]) -> tuple[str, object] | None:
    """:func:`_unplain`'s leaf as ``(where, value)``."""
    if isinstance(value, dict):
        return next((odd for k, v in value.items() if (odd := _first_unplain(v, f"{where}[{k!r}]", packages))), None)
    if isinstance(value, (list, tuple)):
        return next((odd for i, v in enumerate(value) if (odd := _first_unplain(v, f"{where}[{i}]", packages))), None)
    if value is None or isinstance(value, (bool, int, float)):
        return None
    if isinstance(value, str) and (not any(c in value for c in ".:/\\") or _package_of(value) in packages):
        return None
    return where, value


def _same_file(a: str, b: str) -> bool:
    """Whether two dataset names are one dataset: the same path (resolved) or the same Minari id."""
    import os

    return os.path.realpath(a) == os.path.realpath(b) if Path(a).exists() or Path(b).exists() else a == b


def _package_of(value: str) -> str | None:
    """The top package a dotted or ``module:name`` string names (``"pkg"`` of ``"pkg.mod.Class"``);
    None for a path."""
    if any(c in value for c in "/\\"):
        return None
    return value.replace(":", ".").split(".")[0] or None


def _family(env_id: str) -> str | None:
    low = env_id.lower()
    return next((k for k in D4RL_REF if low.startswith(k)), None)


class OfflineTrainer(lifecycle.RunLifecycle):
    """One offline run, with the online trainer's life (:class:`~dher.core.lifecycle.RunLifecycle`)."""

    UNIT, BUDGET, RESUMABLE = "step", "steps", RESUMABLE

    def __init__(self, cfg: OfflineConfig, run_dir: Path | None = None, _resuming: bool = False,
                 overwrite: bool = False, _env_modules: Sequence[str] = (),
                 _env_named: tuple[str, str] | None = None):
        cfg.validate()
        # a resume's: the env modules the caller named (trust_env_modules), and the env id and dataset it names
        # itself (a comparison's plan): they vouch for the dataset's env arguments only if they are the run's own
        self._env_modules = (_env_modules,) if isinstance(_env_modules, str) else tuple(_env_modules)
        self._env_named = _env_named is not None and cfg.env_id == _env_named[0] and _same_file(cfg.dataset,
                                                                                                  _env_named[1])
        if not _resuming and Path(cfg.dataset).exists():  # a path (not a Minari id): kept absolute, so that the run
            cfg = dataclasses.replace(cfg, dataset=str(Path(cfg.dataset).resolve()))  # resumes from any folder
        self.cfg = cfg
        # the default folder has the time in its name (as online), so the same command twice makes two runs
        self.run_dir = Path(run_dir or cfg.run_dir or runio.timestamped_dir(
            f"runs/offline/{dataset_name(cfg.dataset)}-{cfg.algo}"
            f"{'-gc' if cfg.goal_conditioned else ''}{'-dh' if DECAYS[cfg.correction] else ''}-s{cfg.seed}"))
        runio.open_locked(self, self.run_dir, lambda: self._build(cfg, overwrite, _resuming))  # one process a folder

    def _build(self, cfg: OfflineConfig, overwrite: bool, _resuming: bool) -> None:
        if not _resuming:
            self.claim(overwrite, "dher offline --resume")
        self.threads, self.threads_why = runio.run_threads(self.run_dir, cfg.torch_threads, _resuming)
        self.rng = runio.seed_run(cfg.seed, self.threads)
        ds = load(cfg.dataset)
        self.meta = ds.metadata
        self.data_fingerprint = fingerprint(ds)  # a resume on other data is refused (resume)
        spec = env_spec_of(self.meta, "eval_env_spec") or env_spec_of(self.meta)
        own = spec["id"] if spec else str(self.meta.get("env_id", ""))
        if cfg.env_id and own and cfg.env_id != own:
            raise ValueError(f"--env-id {cfg.env_id} does not match the dataset's env {own} ({cfg.dataset}); "
                             "leave --env-id out to use the dataset's")
        module = split_env_id(own)[0] if own else None
        if module and not cfg.env_id:  # a file's metadata never imports code the user did not name
            raise DatasetError(f"{cfg.dataset}: its env id {own!r} names a module to import ({module!r}); "
                               f"pass --env-id {own} to import it")
        self.env_id = cfg.env_id or own
        if not self.env_id:
            raise ValueError(f"{cfg.dataset}: no env_id in the metadata; pass --env-id")
        kwargs = (spec or {}).get("kwargs") or {}
        # a file's kwargs are the env's own arguments: a module path or a file path in them is code or a file the
        # user did not name (an env may import or open what they name).  A new run's --env-id names the env and
        # takes them; a resume's, an evaluation's or a load's env id comes from the run's folder, which vouches
        # for nothing (a folder one was sent): there a dotted name is taken when its package is a named env module
        odd = None if cfg.env_id and (not _resuming or self._env_named) else _first_unplain(kwargs, "kwargs", {
            m.split(".")[0] for m in self._env_modules})
        if odd and not _resuming:
            raise DatasetError(
                f"{cfg.dataset}: its env's arguments hold {odd[0]} = {odd[1]!r}, which could name a module to import "
                f"or a file to read; pass --env-id {own} to make the env with them")
        if odd:
            package = _package_of(str(odd[1]))
            how = (f"name its package to import it: --env-module {package} (Python: env_module={package!r})" if package
                   else "a run on such a dataset resumes, is evaluated or loaded only in a new run that names the env "
                        "(--env-id)")
            raise DatasetError(f"{cfg.dataset}: its env's arguments hold {odd[0]} = {odd[1]!r}, which could name a "
                               f"module to import or a file to read, and {self.run_dir}'s config does not vouch for "
                               f"them; {how}")
        steps = cfg.max_episode_steps or (spec or {}).get("max_episode_steps") or None
        self.env = make_offline_env(self.env_id, steps, kwargs)
        self.unscored = self._unscored(cfg, spec)
        od = ds.trajectories[0].observations.shape[1]
        if self.env.observation_space.shape[0] != od:
            raise ValueError(f"{cfg.dataset}: observations have {od} dims but {self.env_id} gives "
                             f"{self.env.observation_space.shape[0]}")
        ad_data = ds.trajectories[0].actions.shape[1]
        refuse_unsupported_actions(self.env.action_space, self.env_id)
        if self.env.action_space.shape[0] != ad_data:
            raise ValueError(f"{cfg.dataset}: actions have {ad_data} dims but {self.env_id} takes "
                             f"{self.env.action_space.shape[0]}")
        refuse_actions_outside(ds.trajectories, self.env.action_space, cfg.dataset, self.env_id)
        n = sum(len(t.actions) for t in ds.trajectories)
        if n < cfg.batch_size:
            import sys

            print(f"dher: warning: {cfg.dataset} holds {n} transition{'s' * (n != 1)}, fewer than one batch "
                  f"({cfg.batch_size}): every batch repeats them, and its scores say little", file=sys.stderr)
        has_goals = all(t.achieved_goals is not None for t in ds.trajectories)
        if cfg.goals == "dataset" and not has_goals:
            raise ValueError(f"--goals dataset: {cfg.dataset} holds no achieved goals (a goal env's dict observations "
                             "with observation, achieved_goal and desired_goal); use --goals states")
        self.dataset_goals = cfg.goal_conditioned and has_goals and cfg.goals in ("auto", "dataset")
        if self.dataset_goals:
            from ..envs.goal import _env_reward_fn

            self.reward_fn = _env_reward_fn(self.env.unwrapped)
            self.replay = DatasetGoalReplay(ds.trajectories, self.reward_fn, cfg.relabel_p, cfg.window)
        else:
            self.replay = OfflineReplay(ds.trajectories, cfg.goal_conditioned, cfg.relabel_p, cfg.window,
                                        cfg.goal_top_frac, cfg.goal_tol, cfg.goal_reward_weight)
        self.behaviour_returns = [t.ret for t in ds.trajectories]
        ad = self.env.action_space.shape[0]
        self._act_dim = int(ad)
        self.max_u = float(self.env.action_space.high[0])
        acfg = pick(cfg, OfflineAgentConfig)  # the learner's section of the run config
        od = self.replay.obs_dim  # the state part (a goal env's desired goal is the goal, not the state)
        ind = od + self.replay.goal_dim
        params = (runio.mlp_params([ind, cfg.pi_hidden, cfg.pi_hidden, 2 * ad])  # policy (and its clone)
                  + 2 * runio.mlp_params([ind + ad, cfg.q_hidden, cfg.q_hidden, 1])  # two critics
                  + 2 * runio.mlp_params([ind + ad, cfg.vae_hidden, cfg.vae_hidden, 2 * ad]))  # BCQ / BEAR's VAE
        widest = max(cfg.pi_hidden, cfg.q_hidden, cfg.vae_hidden, ind + ad)
        runio.refuse_if_too_big(2 * runio.training_bytes(params, cfg.batch_size, widest, 3),
                                f"--pi-hidden {cfg.pi_hidden}, --q-hidden {cfg.q_hidden}, --vae-hidden {cfg.vae_hidden} "
                                f"and --batch-size {cfg.batch_size}")
        self.agent = make_agent(cfg.algo, od + self.replay.goal_dim, od, ad, self.max_u, acfg)
        self.bc_step = 0  # pretraining steps done (the agent's pretrain_steps: BRAC's cloning)
        self.step = 0
        self.history: list[dict] = []
        self._saved_step = 0
        self._saved_bc_step = 0  # pretraining steps in the checkpoint on disk

    # ------------------------------------------------------------------ scores
    def _unscored(self, cfg, spec: dict | None) -> str | None:
        """Why no normalised score is comparable (None when it is): the reference returns were
        measured at the env's own time limit (the dataset's recorded one, else the registered one),
        and a run evaluated with another ``--max-episode-steps`` collects returns of another length
        (a shorter limit gives a smaller penalty, a score above the expert's with no success)."""
        if not cfg.max_episode_steps:
            return None
        ref_t = (spec or {}).get("max_episode_steps")
        if not ref_t:
            with contextlib.suppress(Exception):
                ref_t = gym.spec(split_env_id(self.env_id)[1]).max_episode_steps
        if not ref_t or int(ref_t) == int(cfg.max_episode_steps):
            return None
        note = (f"--max-episode-steps {cfg.max_episode_steps} is not the {ref_t} steps the reference returns were "
                "measured at: no normalised score is reported (returns and success are)")
        print(f"dher: warning: {note}", file=sys.stderr)
        return note

    def references(self) -> dict:
        """D4RL's reference returns (when the env is a D4RL task), the locally measured ones
        from the dataset metadata (``local_random_return`` / ``local_expert_return``) and the
        dataset's own (Minari's ``ref_min_score`` / ``ref_max_score``); none of them when the
        run's episodes are of another length than the references' (:meth:`_unscored`)."""
        if getattr(self, "unscored", None):
            return {"d4rl": None, "local": None, "dataset": None, "unscored": self.unscored}
        fam = _family(self.env_id)
        out = {"d4rl": list(D4RL_REF[fam]) if fam else None}
        def pair(lo, hi):
            """Both ends, finite and apart, or None (a dataset with no complete expert episode measures NaN)."""
            ok = lo is not None and hi is not None and math.isfinite(float(lo)) and math.isfinite(float(hi))
            return [float(lo), float(hi)] if ok and float(lo) != float(hi) else None

        out["local"] = pair(self.meta.get("local_random_return"), self.meta.get("local_expert_return"))
        out["dataset"] = pair(self.meta.get("ref_min_score"), self.meta.get("ref_max_score"))
        return out

    def scores(self, returns) -> dict:
        ref = self.references()
        out = {}
        if ref["d4rl"]:
            out["score_d4rl_ref"] = float(np.mean(normalized_score(returns, random_return=ref["d4rl"][0],
                                                                   expert_return=ref["d4rl"][1])))
        if ref["local"]:
            out["score_local_ref"] = float(np.mean(normalized_score(returns, random_return=ref["local"][0],
                                                                    expert_return=ref["local"][1])))
        if ref.get("dataset"):
            out["score_dataset_ref"] = float(np.mean(normalized_score(returns, random_return=ref["dataset"][0],
                                                                      expert_return=ref["dataset"][1])))
        return out

    # ------------------------------------------------------------------ learning
    def update(self) -> dict:
        cfg = self.cfg
        batch = self.replay.sample(cfg.batch_size, self.rng)
        if self.bc_step < self.agent.pretrain_steps:
            self.bc_step += 1
            try:
                metrics = self.agent.pretrain_update(batch.tensors())
            except RuntimeError as exc:
                guards.diverged_on_error(f"behaviour-cloning step {self.bc_step}", self.agent, exc)
                raise
            guards.check_metrics(f"behaviour-cloning step {self.bc_step}", metrics)
            return metrics
        info = {}
        if cfg.goal_conditioned and DECAYS[cfg.correction]:
            batch.decay = segment_m(self.agent.log_prob, self.replay, batch, cfg.dh_c, cfg.dh_min)
            info = dict.fromkeys(decay.STAT_KEYS, math.nan) | decay.decay_stats(batch.decay, batch.relabelled, cfg.dh_c)
        self.step += 1
        try:
            metrics = self.agent.update(batch.tensors(), self.step)
        except RuntimeError as exc:
            guards.diverged_on_error(f"step {self.step}", self.agent, exc)
            raise
        guards.check_metrics(f"step {self.step}", metrics, Q_LIMIT)
        return {**metrics, **info}

    @torch.no_grad()
    def evaluate(self, episodes: int, progress: bool = False) -> dict:
        """``episodes`` seeded episodes of the policy; ``progress``: a bar on stderr, where stderr is a terminal.
        Episode ``k`` seeds the env and the torch generator (BCQ's and BEAR's candidate actions are
        sampled) with ``eval_seed + k``, on a fork of torch's generator: one policy evaluated twice
        gives one result (a BEAR policy scored 104 at its last evaluation and 1015 in final.json),
        and an evaluation takes no draw from the training's generator (how often a run evaluated
        changed what BCQ and BEAR learnt)."""
        with torch.random.fork_rng(devices=[]):
            return self._evaluate(episodes, progress)

    def _evaluate(self, episodes: int, progress: bool) -> dict:
        from tqdm import tqdm

        returns, successes = [], []
        for k in tqdm(range(episodes), desc="evaluating", unit="episode", disable=None if progress else True,
                      leave=False):
            obs, _ = self.env.reset(seed=self.cfg.eval_seed + k)
            torch.default_generator.manual_seed(self.cfg.eval_seed + k)  # the CPU's, the one fork_rng restores
            goal = None
            if self.dataset_goals:  # the env's own goal, its own success flag
                ret, success = self._evaluate_goal_env(obs)
                returns.append(ret)
                successes.append(success)
                continue
            if self.cfg.goal_conditioned:
                g_rng = np.random.default_rng(self.cfg.eval_seed + k)
                goal = self.replay.goal_pool[g_rng.integers(len(self.replay.goal_pool))]
            done, ret, reached, info = False, 0.0, False, {}
            while not done:
                s = self.replay.normalize(obs)
                x = s if goal is None else np.concatenate([s, goal])
                a = self.agent.act(torch.as_tensor(x[None]))[0].numpy()
                guards.check_finite(f"step {self.step}, evaluation episode {k}", action=a)
                obs, r, term, trunc, info = self.env.step(a)
                guards.check_finite(f"step {self.step}, evaluation episode {k}", observation=obs, reward=r)
                ret += float(r)
                if goal is not None:
                    reached |= bool(goal_distance(self.replay.normalize(obs), goal) < self.cfg.goal_tol)
                done = term or trunc
            returns.append(ret)
            # goal-conditioned: the goal was reached; otherwise the env's own flag, if it has one
            successes.append(float(reached) if goal is not None else _own_success(info))
        return {"return_mean": float(np.mean(returns)), "return_std": float(np.std(returns)),
                "success": float(np.mean(successes)), **self.scores(returns)}

    def _evaluate_goal_env(self, obs) -> tuple[float, float]:
        """One episode of a goal env from its first (flattened) observation, toward the env's own
        desired goal: (return, success from the env's info at the last step, as online)."""
        od = self.replay.obs_dim
        done, ret, info = False, 0.0, {}
        while not done:
            x = np.concatenate([self.replay.normalize(obs[:od]), self.replay.normalize_goal(obs[od:])])
            a = self.agent.act(torch.as_tensor(x[None]))[0].numpy()
            guards.check_finite(f"step {self.step}, evaluation", action=a)
            obs, r, term, trunc, info = self.env.step(a)
            guards.check_finite(f"step {self.step}, evaluation", observation=obs, reward=r)
            ret += float(r)
            done = term or trunc
        return ret, _own_success(info)

    # ------------------------------------------------------------------ run directory
    def state_dict(self) -> dict:
        from .policy import OfflinePolicy

        inputs = OfflinePolicy.of(self).inputs_state(self.replay.obs_dim + self.replay.goal_dim, self._act_dim,
                                                     self.max_u)
        return {"config": dataclasses.asdict(self.cfg), "agent": self.agent.state_dict(), "step": self.step,
                "bc_step": self.bc_step, "history": self.history, "rng": self.rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(), "dataset": self.data_fingerprint,
                "policy_inputs": inputs}  # dher.load acts from the checkpoint alone, without the dataset

    def load_state_dict(self, state: dict) -> None:
        self.agent.load_state_dict(state["agent"])
        self.step, self.bc_step = state["step"], state["bc_step"]
        self.history = [runio.current_names(row) for row in state["history"]]  # an older run: today's names
        self.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])

    def saved(self) -> None:
        self._saved_step, self._saved_bc_step = self.step, self.bc_step

    def last_saved(self) -> int:
        return self._saved_step

    def kept_note(self) -> str | None:
        if not self._saved_step and self._saved_bc_step:  # only behaviour cloning was checkpointed
            return f"the checkpoint of behaviour-cloning step {self._saved_bc_step} is kept"
        return None

    @classmethod
    def resume(cls, run_dir: str | Path, env_modules: Sequence[str] = (), _evaluate_only: bool = False,
               env_named: tuple[str, str] | None = None, **overrides) -> "OfflineTrainer":
        """:meth:`_resume` under the run's lock, taken before the checkpoint is read."""
        with runio.locked_if_there(run_dir):
            return cls._resume(run_dir, env_modules, _evaluate_only, env_named, **overrides)

    @classmethod
    def _resume(cls, run_dir: str | Path, env_modules: Sequence[str] = (), _evaluate_only: bool = False,
                env_named: tuple[str, str] | None = None, **overrides) -> "OfflineTrainer":
        """Continue a run from its checkpoint; only :data:`RESUMABLE` fields may change, and
        ``steps`` never below the steps done.  A ``MODULE:ID`` env id in the run's config is imported
        only when the caller names its module in ``env_modules`` (a folder one was sent must not run
        code by being resumed, evaluated or loaded), and a dataset's env arguments that name code or
        files only when the caller names their package there or, ``env_named``, names the run's env
        id and dataset itself (``(env_id, dataset)``: a comparison's plan; a folder whose checkpoint
        names others gets no such trust).  ``_evaluate_only``: for an evaluation or a
        load, which leave the run's files as they are (no log repair)."""
        run_dir = Path(run_dir)
        if not run_dir.is_dir():
            raise FileNotFoundError(f"{run_dir}: no such run folder")
        cfg_path = run_dir / "config.json"
        cls.refuse_changes(overrides, OfflineConfig, _config_json(cfg_path) if cfg_path.exists() else None)
        if not (run_dir / runio.CHECKPOINT).exists() and cfg_path.exists():
            return cls._restart(run_dir, _config_json(cfg_path), overrides, env_modules, env_named)
        state = runio.load_checkpoint(run_dir)
        known = {f.name for f in dataclasses.fields(OfflineConfig)}
        saved = state.get("config", {})
        if isinstance(saved, dict):
            saved = stored_config(saved)
        if not isinstance(saved, dict) or set(saved) - known:
            raise runio.RunDirError(f"{run_dir / runio.CHECKPOINT}: its config has unknown keys "
                                    f"{sorted(set(saved) - known) if isinstance(saved, dict) else saved!r}")
        if cfg_path.exists():  # an edited config.json is refused, never silently overwritten
            runio.refuse_config_mismatch(dataclasses.asdict(OfflineConfig(**saved)), _config_json(cfg_path),
                                         RESUMABLE, run_dir / runio.CHECKPOINT, cfg_path)
        check_types(saved, OfflineConfig, str(run_dir / runio.CHECKPOINT))
        cfg = OfflineConfig(**{**saved, **overrides})
        trust_env_modules(None, cfg.env_id, run_dir / runio.CHECKPOINT, env_modules)
        cls.refuse_short_budget(cfg, int(state["step"]), run_dir)
        try:
            trainer = cls(cfg, run_dir, _resuming=True, _env_modules=env_modules, _env_named=env_named)
        except DatasetError as exc:
            if Path(cfg.dataset).exists():  # there, but refused (damaged, a module to name): its own message
                raise
            raise DatasetError(f"{exc} ({run_dir} was trained on this dataset: resuming or evaluating the run, or "
                               "loading a policy from a checkpoint older than dher keeping its inputs, reads it "
                               "again)") from None
        was = state.get("dataset")  # None: a checkpoint from before datasets were fingerprinted
        if was is not None and was != trainer.data_fingerprint:
            now = trainer.data_fingerprint
            trainer.close()
            from .datasets import legacy_fingerprint

            if was == legacy_fingerprint(cfg.dataset):  # the same file, read otherwise since
                raise runio.RunDirError(
                    f"{cfg.dataset} is the file {run_dir} was trained on, but dher reads it otherwise since "
                    "2026-12-24: it has no 'next_observations', and the row after an episode's end (another "
                    "episode's first state) was taken as that end's next state; the run learnt from those "
                    "transitions, so it does not resume or evaluate on the corrected reading (dher.load still gives "
                    "its policy): start a new run")
            raise runio.RunDirError(
                f"{cfg.dataset} is not the data {run_dir} was trained on ({was['episodes']} episodes, "
                f"{was['transitions']} transitions, sha256 {was['sha256'][:12]} then; {now['episodes']}, "
                f"{now['transitions']}, {now['sha256'][:12]} now): restore that file, or start a new run on this one")
        trainer.continued(state, "its config", repair=not _evaluate_only)
        trainer.saved()  # the checkpoint it resumed from
        return trainer

    @classmethod
    def _restart(cls, run_dir: Path, cfg: dict, overrides: dict, env_modules: Sequence[str] = (),
                 env_named: tuple[str, str] | None = None) -> "OfflineTrainer":
        """A run stopped before its first checkpoint (interrupted, or failed in its first steps)
        starts again from step 0 under its ``config.json``, as an online run does; one whose log
        holds evaluations has lost its checkpoint, and is refused."""
        logged = runio.read_csv(run_dir / "progress.csv") if (run_dir / "progress.csv").exists() else []
        if logged:
            raise runio.RunDirError(f"{run_dir} logs {len(logged)} evaluations but its {runio.CHECKPOINT} is gone: "
                                    "resuming would restart it from step 0; start it afresh with --overwrite")
        cfg = OfflineConfig(**{**cfg, **overrides})
        trust_env_modules(None, cfg.env_id, run_dir / "config.json", env_modules)
        return cls(cfg, run_dir, _resuming=True, _env_modules=env_modules, _env_named=env_named)

    def close_parts(self) -> None:
        """Close the evaluation env (:meth:`close` also frees the lock)."""
        env, self.env = getattr(self, "env", None), None
        if env is not None:
            env.close()

    def final_is_current(self) -> bool:
        """Whether ``final.json`` scores the policy of the step the run stands at (a run resumed
        with more steps, or killed before writing it, needs a new one)."""
        try:
            return json.loads((self.run_dir / "final.json").read_text()).get("step") == self.step
        except (OSError, ValueError, AttributeError):
            return False

    def train(self, log=print) -> list[dict]:
        """Train to ``cfg.steps`` and write ``final.json``.  Raises
        :class:`~dher.core.guards.DivergedError` (after writing ``diverged.json``, and no
        ``final.json``) when a number stops being finite; the last checkpoint is kept."""
        meta = {"env_id": self.env_id, "dataset_metadata": self.meta, "dataset": self.data_fingerprint,
                "references": self.references(),
                "torch_threads": self.threads, "torch_threads_why": self.threads_why}
        return self.run(meta, lambda: self._train(log))

    def _train(self, log=print) -> list[dict]:
        from tqdm import tqdm

        cfg = self.cfg
        pre = self.agent.pretrain_steps
        total = pre + cfg.steps
        done_now = min(self.bc_step, pre) + self.step
        bar = tqdm(total=total, initial=done_now, disable=not cfg.progress, desc=self.run_dir.name, unit="step")
        try:
            with lifecycle.RunLog(self.run_dir, cfg.tensorboard, self.step, "step", self._plot) as run_log:
                self._loop(bar, run_log, log)
        finally:
            bar.close()
        if self.history and not self.final_is_current():
            final = {"step": self.step, "episodes": cfg.final_episodes, **self.evaluate(cfg.final_episodes),
                     "behaviour_return_mean": float(np.mean(self.behaviour_returns)),
                     "references": self.references()}
            runio.write_json(self.run_dir / "final.json", final)
            log(runio.dumps(final))
        return self.history

    def _loop(self, bar, run_log: lifecycle.RunLog, log=lambda *_: None) -> None:
        """The updates; a checkpoint every ``eval_every`` steps, and (progress bar off) a line to
        ``log`` each time, so that a background run's log shows where it is."""
        cfg = self.cfg
        pre = self.agent.pretrain_steps
        quiet = log if not cfg.progress else (lambda *_: None)
        # wall_s counts on from the last logged row: a resumed run's clock does not restart at 0
        t0, metrics = time.time() - (float(self.history[-1].get("wall_s", 0.0)) if self.history else 0.0), {}
        while self.bc_step < pre:
            metrics = self.update()
            bar.update()
            if self.bc_step % cfg.eval_every == 0 or self.bc_step == pre:
                self.save()  # behaviour cloning is not evaluated, but is never lost
                quiet(f"behaviour cloning {self.bc_step}/{pre} (checkpointed)")
        while self.step < cfg.steps:
            metrics = self.update()
            bar.update()
            if self.step % cfg.eval_every == 0 or self.step == cfg.steps:
                row = {"step": self.step, **self.evaluate(cfg.eval_episodes),
                       **{k: float(v) for k, v in metrics.items()}, "wall_s": time.time() - t0}
                run_log.record(self.history, row, self.save)
                bar.set_postfix(ret=f"{row['return_mean']:.1f}", refresh=False)
                score = next((f" {k}={row[k]:.1f}" for k in ("score_dataset_ref", "score_local_ref", "score_d4rl_ref")
                              if k in row), "")
                ok = row.get("success", float("nan"))
                success = f" success={ok:.3f}" if ok == ok else ""  # NaN: the env reports no success
                quiet(f"step {self.step}/{cfg.steps} return_mean={row['return_mean']:.2f}{score}{success} "
                      f"wall_s={row['wall_s']:.1f}")

    def _plot(self, rows: list[dict]) -> None:
        # the dataset's own references first (a Minari dataset's ref_min/max_score), then the locally
        # measured ones, then D4RL's (only a D4RL task has them), else the raw return
        key = next((k for k in ("score_dataset_ref", "score_local_ref", "score_d4rl_ref") if k in rows[0]),
                   "return_mean")
        runio.plot_curve(self.run_dir / "curve.png", rows, f"{dataset_name(self.cfg.dataset)}: {self.cfg.algo}",
                         x="step", panels=((key, ((key, None),), None),), xlabel="gradient step")


