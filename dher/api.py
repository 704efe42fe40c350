"""dher from Python, as a Stable-Baselines3 user expects it: an env in; a trained agent, its history
and ``predict`` out.

    import dher

    result = dher.learn("dher/PointGoal-v0", correction="decayed", epochs=5, n_cycles=10, n_workers=1)
    result.success                    # the last epoch's test success rate
    result.history[-1]["q_mean"]      # every column of progress.csv, epoch by epoch
    action, _ = result.predict(obs)   # obs: the env's goal dict (observation, achieved_goal, desired_goal)

    policy = dher.load(result.run_dir)       # a finished run (online or offline), later: predict with it
    dher.evaluate(result.run_dir, episodes=100)

The env is a registered id (``"FetchPush-v4"``, ``"mypkg.envs:mine/Reach-v0"``), a factory (a
function of no arguments that returns a new goal env; dher makes one per rollout) or an instance
made by ``gymnasium.make`` (dher makes new ones from its spec, as it needs several) or without it
(``MyGoalEnv()``: dher deep-copies it as given, and never steps the instance itself).  Every keyword
is a field of :class:`~dher.online.config.TrainConfig` (``dher train --help`` lists them); the defaults
are the paper's.  ``learn_offline`` does the same for an offline learner on a dataset.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import math
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

# the prefix of the ids registered for an env given as a factory or an instance (:func:`_bind`)
from .envs.goal import API_PREFIX, DEFAULT_HORIZON

__all__ = ["RunResult", "Policy", "learn", "resume", "learn_offline", "resume_offline", "load", "evaluate"]

_factories = itertools.count()


def _env_id(env: Any) -> str:
    """An id ``make_env`` can make: the id given, or one registered for a factory (with its time
    limit) or for an instance made with kwargs."""
    import gymnasium as gym

    if isinstance(env, str):
        return env
    if isinstance(env, gym.Env):
        spec = env.spec
        if spec is not None and spec.id is not None and _as_registered(spec):
            return spec.id
    # a factory, an instance made with kwargs, another max_episode_steps or wrappers (its own spec makes
    # the copies), or an instance made without gymnasium.make (copies of it as it was given)
    factory, limit, made = _factory_of(env)
    return _register(factory, limit, made=made)


def _as_registered(spec: Any) -> bool:
    """Whether an instance's spec is its id's registered one (made by ``gymnasium.make(id)`` with
    nothing changed): then the id alone makes its copies."""
    import gymnasium as gym

    try:
        return bool(spec == gym.registry.get(spec.id))
    except Exception:  # noqa: BLE001 - kwargs holding arrays compare element-wise: not provably the same
        return False


def _limit_of(env_id: str) -> int | None:
    """The time limit registered for ``env_id`` (for a factory or an instance: the one it makes)."""
    import gymnasium as gym

    spec = gym.registry.get(env_id)
    return spec.max_episode_steps if spec is not None else None


#: Stable-Baselines3's keywords (``model = DDPG(...)``, ``model.learn(...)``) and what does their
#: work in dher, said when one is given.
SB3_KEYWORDS = {
    "callback": "on_epoch= (a function of each epoch's log row; returning False stops the run)",
    "verbose": "progress= (the progress bar; on_epoch= sees every epoch's row)",
    "device": "nothing: dher trains on the CPU (precision='bf16' on a CPU with native bfloat16)",
    "learning_rate": "lr_actor= and lr_critic=",
    "policy_kwargs": "hidden= and layers= (the actor's and the critics' sizes)",
    "policy": "nothing: the actor and critic are dher's (hidden=, layers=)",
    "replay_buffer_class": "correction= (her, archer, filtered, bher, decayed) and selector=",
    "replay_buffer_kwargs": "replay_strategy=, replay_k= (n_sampled_goal) and buffer_size=",
    "n_sampled_goal": "replay_k=", "goal_selection_strategy": "replay_strategy=",
    "tensorboard_log": "tensorboard=True (events go to the run folder's tb/) and run_dir=",
    "tau": "polyak= (the reference HER's 0.95 keeps 95 % of the target: SB3's tau = 1 - polyak)",
    "gradient_steps": "n_batches= (updates per cycle)", "train_freq": "n_cycles= and rollouts_per_worker=",
    "action_noise": "noise_eps= and random_eps=", "learning_starts": "nothing: updates start with the first cycle",
    "total_timesteps": "epochs= (a run counts epochs of n_cycles x n_workers x rollouts_per_worker episodes)",
}

#: The same for :func:`learn_offline` (Stable-Baselines3's and d3rlpy's keywords; the online
#: answers name fields the offline config does not have).
OFFLINE_KEYWORDS = {
    "callback": "log= (a function of each line the trainer writes, evaluations among them)",
    "verbose": "progress= and log=",
    "device": "nothing: dher trains on the CPU",
    "learning_rate": "lr_q= (critics, BCQ's VAE), lr_pi= (the policy) and lr_bc= (behaviour cloning)",
    "actor_learning_rate": "lr_pi=", "critic_learning_rate": "lr_q=",
    "policy_kwargs": "q_hidden=, pi_hidden= and vae_hidden=", "policy": "algo= (bc, brac, bcq, bear)",
    "total_timesteps": "steps= (gradient steps; offline there are no env steps)", "n_steps": "steps=",
    "n_steps_per_epoch": "eval_every=", "env": "env_id= (the env evaluations run in; the dataset's own by default)",
    "tensorboard_log": "tensorboard=True (events go to the run folder's tb/) and run_dir=",
    "lr_actor": "lr_pi=", "lr_critic": "lr_q=", "hidden": "q_hidden= and pi_hidden=", "layers": "nothing: two hidden layers",
}


def _refuse_unknown(config: dict, cls: type, command: str, hints: dict | None = None) -> None:
    """Keywords that are not fields of the config ``cls`` (``command --help`` lists them); a
    Stable-Baselines3 keyword is answered with dher's way (``hints``: :data:`SB3_KEYWORDS`, or
    :data:`OFFLINE_KEYWORDS` for the offline config)."""
    hints = SB3_KEYWORDS if hints is None else hints
    import difflib

    fields = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(config) - set(fields))
    if unknown:
        close = [m for u in unknown for m in difflib.get_close_matches(u, fields, n=1, cutoff=0.75)]
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        sb3 = [f"{u}: {hints[u]}" for u in unknown if hints.get(u)]
        if sb3:
            hint += f"; {'Stable-Baselines3 and d3rlpy' if hints is OFFLINE_KEYWORDS else 'Stable-Baselines3'}'s " \
                    f"keywords in dher: {'; '.join(sb3)}"
        raise TypeError(f"unknown config fields {unknown} ({command} --help lists them){hint}")
    # a value of the wrong type would be written into config.json, where the run's own resume and
    # evaluation then refuse it (epochs=1.0): refused here; numpy scalars count as the Python ones
    from .core.fields import check_types

    for k, v in config.items():
        if isinstance(v, np.generic):
            config[k] = v.item()
    try:
        check_types(config, cls, "")
    except ValueError as exc:  # said in Python's words: None, not JSON's null
        text = str(exc).replace(" is null, ", " is None, ").replace(" or null (auto)", " or None (auto)")
        raise TypeError(f"{text} (a config field of {command})") from None


def _register(factory: Callable, limit: int | None, env_id: str | None = None, made: dict | None = None) -> str:
    """Register ``factory`` under ``env_id`` or a new id, unique across processes: a run folder
    naming it can never be rebuilt, in another process, with an env that merely took its number.
    ``made``: what it was made from (:data:`~dher.envs.goal.ENV_ORIGINS`, recorded in ``run.json``)."""
    import uuid

    import gymnasium as gym

    from .envs.goal import ENV_ORIGINS

    env_id = env_id or f"{API_PREFIX}env{next(_factories)}-{uuid.uuid4().hex[:8]}-v0"
    gym.registry.pop(env_id, None)  # _bind: the run's own id, now for the env the user gives
    gym.register(env_id, entry_point=lambda **_: factory(), max_episode_steps=limit)
    if made is not None:
        ENV_ORIGINS[env_id] = made
    return env_id


def _factory_of(env: Any) -> tuple[Callable, int | None, dict]:
    """A factory of new copies of ``env`` (an id, an instance made by gymnasium.make, or a
    factory), its time limit, and what it was made from: ``{"id", "kwargs", "max_episode_steps"}``
    of an instance or an id (kwargs as JSON writes them), ``{"factory": module.name}`` of a
    factory, with ``dims`` (observation, goal, action) of a goal env."""
    import json

    import gymnasium as gym

    if isinstance(env, str):
        factory = lambda: gym.make(env)  # noqa: E731
    elif isinstance(env, gym.Env) and (env.spec is None or env.spec.id is None):
        factory = _copies_of(env)
    elif isinstance(env, gym.Env):
        spec = env.spec
        # the whole spec: its kwargs and the time limit it was made with (max_episode_steps=...)
        factory = lambda: gym.make(spec)  # noqa: E731
    elif callable(env):
        factory = env
    else:
        raise TypeError(f"env must be an env id, a gymnasium env or a factory of envs, got {type(env).__name__}")
    try:
        probe = factory()
    except ValueError as exc:  # gymnasium: a wrapper that records no arguments "cannot be recreated"
        if not isinstance(env, gym.Env) or "recreated" not in str(exc):
            raise
        raise ValueError(f"dher cannot make copies of this env from its spec ({exc}); "
                         "pass a factory instead, a function that returns a new env") from exc
    try:
        limit = probe.spec.max_episode_steps if probe.spec is not None else None
        limit = limit or getattr(probe, "_max_episode_steps", None)
        space = probe.observation_space
        keys = ("observation", "desired_goal")
        dims = ([int(np.prod(space[k].shape)) for k in keys] + [int(np.prod(probe.action_space.shape))]
                if isinstance(space, gym.spaces.Dict) and all(k in space.spaces for k in keys) else None)
        inner = type(probe.unwrapped)
        made_class = f"{inner.__module__}.{inner.__qualname__}"  # what the env is, however it was given
    finally:
        probe.close()
    if callable(env) and not isinstance(env, gym.Env):
        made: dict = {"factory": f"{getattr(env, '__module__', '?')}.{getattr(env, '__qualname__', type(env).__name__)}"}
    elif env.spec is None or env.spec.id is None:
        inner = env.unwrapped
        made = {"instance": f"{type(inner).__module__}.{type(inner).__qualname__}", "max_episode_steps": limit}
    else:
        spec = gym.spec(env) if isinstance(env, str) else env.spec
        kwargs = {k: v for k, v in (spec.kwargs or {}).items() if k != "render_mode"}  # rendering changes no result
        made = {"id": spec.id, "kwargs": json.loads(json.dumps(kwargs, default=repr)), "max_episode_steps": limit}
    return factory, limit, {**made, "dims": dims, "class": made_class}


def _copies_of(env: Any) -> Callable:
    """A factory of copies of an instance made without ``gymnasium.make`` (``MyGoalEnv()``, perhaps
    wrapped): deep copies of the env as it was given, taken now, so that what the caller does
    with it afterwards changes no copy.  dher never steps the instance itself."""
    import copy

    try:
        pristine = copy.deepcopy(env)
    except Exception as exc:  # noqa: BLE001 - whatever the env holds that cannot be copied
        name = type(env.unwrapped).__name__
        raise ValueError(f"dher needs several copies of the env (one per rollout) and cannot copy this {name} "
                         f"instance ({type(exc).__name__}: {exc}): pass a factory instead, a function that returns "
                         "a new env (e.g. the class itself), or register it and pass its id") from exc
    return lambda: copy.deepcopy(pristine)


def _check_made_from(run_dir: str | Path, made: dict, recorded: dict) -> None:
    """Refuse an env given again to load, evaluate or resume that is not the one the run was
    trained on, as far as ``run.json`` says: other observation, goal or action sizes, or an
    instance of another id, kwargs or time limit (a factory's code cannot be compared)."""
    was = recorded.get("env_made_from") or {}
    dims = [recorded.get(k) for k in ("obs_dim", "goal_dim", "act_dim")]
    if made.get("dims") is not None and None not in dims and made["dims"] != dims:
        raise ValueError(f"the env given has observation, goal and action sizes {made['dims']}; {run_dir} was trained "
                         f"on an env with {dims}: pass the env it was trained on")
    # the env's own class, as an instance or a factory's env (a run of before 2026-12-24 recorded an
    # instance's alone): compared whichever way the env is given again
    trained, given = was.get("class") or was.get("instance"), made.get("class") or made.get("instance")
    same = trained == given
    if trained and given and "__main__." in (trained[:9], given[:9]):  # a script's class, imported elsewhere
        same = trained.rsplit(".", 1)[-1] == given.rsplit(".", 1)[-1]  # (or the other way round): by its name
    if trained and given and not same:
        raise ValueError(f"the env given is a {given} env; {run_dir} was trained on a {trained} env: pass that env")
    if "id" in was and "id" in made:
        keys = ("id", "kwargs", "max_episode_steps")
        if any(was.get(k) != made.get(k) for k in keys):
            def show(d):
                return f"{d.get('id')} with kwargs {d.get('kwargs')} and T = {d.get('max_episode_steps')}"
            raise ValueError(f"the env given is {show(made)}; {run_dir} was trained on {show(was)}: pass that env "
                             "(gymnasium.make with the same arguments)")


def _bind(run_dir: str | Path, env: Any) -> None:
    """Make the env a run folder names buildable here.  A run trained on a factory or an instance
    (an id under :data:`API_PREFIX`) needs ``env`` again in a new process; one trained on a
    registered id needs nothing, and ``env`` is refused there (the folder's id is what it ran)."""
    import json

    import gymnasium as gym

    try:
        cfg = json.loads((Path(run_dir) / "config.json").read_text())
        recorded = str(cfg.get("env_id", "")) if isinstance(cfg, dict) else ""
    except (OSError, ValueError):
        recorded = ""  # the trainer gives the error that names the file
    if not recorded:  # no folder, no config.json, or one without an env id: that error, not one about env=
        return
    if env is None:
        if recorded.startswith(API_PREFIX) and recorded not in gym.registry:
            from .core.fields import CLI_CALLER

            how = ("the command line cannot give it: evaluate, load or resume the run from Python, "
                   f"dher.evaluate({str(run_dir)!r}, env=<the same factory or env>)" if CLI_CALLER.get() else
                   "pass it again, env=..., to load, evaluate or resume")
            raise ValueError(f"{run_dir} was trained on an env given to dher.learn as a factory or an instance "
                             f"({recorded} exists only in the process that trained it): {how}")
        return
    if not recorded.startswith(API_PREFIX):
        same = env == recorded if isinstance(env, str) else (
            isinstance(env, gym.Env) and env.spec is not None and env.spec.id == recorded and _as_registered(env.spec))
        if same:  # the env it was trained on, given again: nothing to bind
            return
        raise ValueError(f"{run_dir} was trained on {recorded!r}, which dher makes itself: leave env out")
    factory, limit, made = _factory_of(env)
    try:
        meta = json.loads((Path(run_dir) / "run.json").read_text())
        meta = meta if isinstance(meta, dict) else {}
    except (OSError, ValueError):
        meta = {}
    horizon = meta.get("horizon")
    if horizon is not None and limit is None:  # no limit of its own: the run's T, as dher.learn's
        limit = horizon  # max_episode_steps gave it (the same factory given again was refused)
    if horizon is not None and limit != horizon:
        raise ValueError(f"the env given has a time limit of {limit} steps; {run_dir} was trained with T = {horizon}")
    _check_made_from(run_dir, made, meta)
    _register(factory, limit, recorded, made)


@dataclasses.dataclass
class Policy:
    """A trained goal-conditioned policy: ``predict`` gives the deterministic action for a goal
    observation (a dict with ``observation`` and ``desired_goal``, or a batch of them), in the env's
    own action box (an asymmetric box, which the actor sees as [-1, 1], is mapped back onto it)."""

    agent: Any
    low: np.ndarray | None = None  # the env's box where dher rescaled it, else None
    high: np.ndarray | None = None

    def predict(self, observation: dict, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """``(action, None)``, as Stable-Baselines3's ``predict`` returns ``(action, state)``: the
        policies here keep no recurrent state (``state`` and ``episode_start`` are accepted and
        unused).  ``deterministic=False`` gives the same action, as Stable-Baselines3's DDPG and
        TD3 do (their exploration noise is for collecting, not for ``predict``); evaluation loops
        written for them run unchanged (the keyword was refused)."""
        obs, goal = _goal_inputs(observation, self.agent.obs_dim, self.agent.goal_dim)
        single = obs.ndim == 1
        a = np.asarray(self.agent.act(obs[None] if single else obs, goal[None] if single else goal))
        if self.low is not None:
            a = self.low + (a + 1.0) * 0.5 * (self.high - self.low)
        return (a[0] if single else a), None


def _goal_inputs(observation: Any, obs_dim: int, goal_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """A goal env's observation dict (one, or a batch) as float32 arrays, checked: a flat array, a
    dict without ``desired_goal`` or arrays of other sizes are one clear error each."""
    from collections.abc import Mapping

    want = f"a goal env's observation dict, {{'observation': ({obs_dim},), 'desired_goal': ({goal_dim},)}} (or a batch)"
    if not isinstance(observation, Mapping):
        raise ValueError(f"predict takes {want}, not {type(observation).__name__}"
                         + (f" of shape {np.shape(observation)}" if hasattr(observation, "shape") else ""))
    from .envs.goal import goal_dict_arrays

    obs, goal = goal_dict_arrays(observation, f"predict takes {want}")
    if obs.ndim not in (1, 2) or obs.shape[-1] != obs_dim or goal.ndim != obs.ndim or goal.shape[-1] != goal_dim \
            or (obs.ndim == 2 and len(obs) != len(goal)):
        raise ValueError(f"predict takes {want}: got 'observation' {obs.shape} and 'desired_goal' {goal.shape}")
    return obs, goal


def _policy_of(trainer) -> Policy:
    from gymnasium.wrappers import RescaleAction

    env = trainer.envs.local[0]
    if isinstance(env, RescaleAction):  # see make_env: an asymmetric box
        return Policy(trainer.agent, env.env.action_space.low, env.env.action_space.high)
    return Policy(trainer.agent)


@dataclasses.dataclass
class RunResult:
    """What :func:`learn` gives back: the run's per-epoch history (``progress.csv``'s rows), its
    last test success rate, its run directory (``dher train --resume`` / :func:`load` take it) and
    the trained policy."""

    history: list[dict]
    success: float
    run_dir: Path
    policy: Any  # Policy (online) or dher.offline.policy.OfflinePolicy
    config: Any

    @property
    def agent(self):
        return self.policy.agent

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True, goal: Any = None) -> tuple[np.ndarray, None]:
        """The trained policy's ``(action, None)``: :meth:`Policy.predict` for an online run,
        :meth:`~dher.offline.policy.OfflinePolicy.predict` for an offline one (``goal``: a state to
        reach, for an offline policy goal-conditioned on states)."""
        if isinstance(self.policy, Policy):
            if goal is not None:
                raise ValueError("an online policy takes its goal in the observation dict's 'desired_goal'")
            return self.policy.predict(observation, state, episode_start, deterministic)
        return self.policy.predict(observation, state, episode_start, deterministic, goal=goal)

    def save(self, path: str | Path) -> Path:
        """A copy of the run's folder at ``path`` (Stable-Baselines3's ``model.save``): the run is
        saved already, in :attr:`run_dir`, and :func:`load`, :func:`evaluate` and :func:`resume`
        take either folder.  An existing ``path`` is refused; the copy leaves out the run's lock."""
        import shutil

        target = Path(path)
        if target.exists() or target.is_symlink():
            raise FileExistsError(f"{target} exists: give a new path (the run itself is saved in {self.run_dir})")
        shutil.copytree(self.run_dir, target, symlinks=True,
                        ignore=shutil.ignore_patterns("run.lock", "*.tmp", "*.tmp.*"))
        return target


def learn(env: Any, *budget: Any, run_dir: str | Path | None = None, overwrite: bool = False, progress: bool = True,
          on_epoch: Callable[[dict], None] | None = None, on_start: Callable[..., None] | None = None,
          preset: str | None = None, **config: Any) -> RunResult:
    """Train an online agent on ``env`` (an id, an instance or a factory) with the config fields
    given as keywords (``correction``, ``selector``, ``algo``, ``epochs``, ...); returns a
    :class:`RunResult`.  ``on_epoch(row)`` is called after every epoch with its logged row;
    ``on_start(run_dir, config, epoch)`` once, before the first epoch.  ``preset``: named settings
    under the keywords given (``dher train --preset``: ``paper``, ``dh-text``, ...; its env, if it
    names one, is not taken: ``env`` is).  ``reward_range`` may be a pair, ``(-1, 0)``.  An
    interrupted run continues with :func:`resume` (``dher train --resume RUN_DIR``)."""
    from .online.config import TrainConfig
    from .online.train import Trainer

    if "env_id" in config:
        raise TypeError("learn takes the env as its first argument (an id, a factory or a gymnasium env), not env_id=")
    given = dict(config)  # the caller's own keywords (the idle-field warning speaks of these alone)
    if preset is not None:
        from .online.config import PRESETS

        if preset not in PRESETS:
            raise ValueError(f"preset must be one of {', '.join(sorted(PRESETS))}, got {preset!r}")
        config = {**{k: v for k, v in PRESETS[preset].items() if k != "env_id"}, **config}
    if budget or "total_timesteps" in config:  # after the preset: its epoch size is the one to count in
        _refuse_timesteps(budget[0] if budget else config["total_timesteps"], config, env, bool(budget))
    _callbacks(on_epoch=on_epoch, on_start=on_start)
    if isinstance(config.get("reward_range"), (tuple, list)) and len(config["reward_range"]) == 2:
        config["reward_range"] = ",".join(repr(float(x)) for x in config["reward_range"])  # the CLI's MISS,HIT
    env_id = _env_id(env)
    _refuse_unknown(config, TrainConfig, "dher train")
    # a factory's (or a changed instance's) copies carry their own time limit, which a longer T cannot undo
    own = _limit_of(env_id) if env_id.startswith(API_PREFIX) else getattr(getattr(env, "spec", None),
                                                                          "max_episode_steps", None)
    asked = config.get("max_episode_steps")
    if own and asked and asked > own:
        raise ValueError(f"the env given ends its episodes at {own} steps (its own time limit), so "
                         f"max_episode_steps={asked} cannot hold: leave it out, or give an env with that limit")
    where = {"run_dir": str(run_dir)} if run_dir else {}
    cfg = TrainConfig(**{"tensorboard": False, **config, "env_id": env_id, "progress": progress, **where})
    with _keywords(TrainConfig):
        cfg.validate()
    from .core.fields import CLI_CALLER

    if not CLI_CALLER.get():  # the command line says its own, of the flags given (it passes every field)
        import warnings

        for line in cfg.idle_fields(given):
            warnings.warn(f"learn: {line}", UserWarning, stacklevel=2)
    with _keywords(TrainConfig):  # the run's own checks (a buffer below one episode) name the keywords too
        trainer = Trainer(cfg, overwrite=overwrite)
    return _train(trainer, on_epoch, on_start)


def _refuse_timesteps(steps: Any, config: dict, env: Any, positional: bool = True) -> None:
    """``learn(env, 100_000)`` or ``total_timesteps=`` (a Stable-Baselines3 habit): dher counts a run in
    epochs, as the paper does; the message says how many env steps an epoch is and, where the
    episode length T is known (``max_episode_steps``, an id's or an instance's time limit), which
    ``epochs`` comes closest.  Another second positional argument (SB3's ``learn("MultiInputPolicy",
    env)``, a run folder) is named as such."""
    import gymnasium as gym

    from .online.config import TrainConfig

    number = isinstance(steps, (int, float, np.integer, np.floating)) and not isinstance(steps, (bool, np.bool_))
    if number and not math.isfinite(float(steps)):
        raise TypeError(f"dher.learn counts a run in epochs, not env steps ({steps!r} was given): pass epochs=N")
    if not number and not positional:
        raise TypeError(f"dher.learn counts a run in epochs (total_timesteps={steps!r} was given): pass epochs=N")
    if not number:
        what = ("an env" if isinstance(steps, gym.Env) or callable(steps) else f"{type(steps).__name__} {steps!r}")
        raise TypeError(f"dher.learn takes the env alone as its positional argument ({what} came second): pass "
                        "the rest as keywords, dher.learn(env, epochs=N, run_dir=...); there is no policy argument "
                        "(the actor and critic are dher's, sized by hidden= and layers=)")
    defaults = TrainConfig()
    per = {k: config.get(k, getattr(defaults, k)) for k in ("n_cycles", "n_workers", "rollouts_per_worker")}
    episodes = per["n_cycles"] * per["n_workers"] * per["rollouts_per_worker"]
    shown = f"{int(steps):,}" if float(steps).is_integer() else f"{float(steps):,}"
    T = config.get("max_episode_steps")
    if T is None and isinstance(env, str):
        try:
            from .envs.goal import _register_optional_suites

            _register_optional_suites(env)
            T = _limit_of(env) or DEFAULT_HORIZON.get(env)
        except Exception:  # noqa: BLE001 - an id to import or a bad one: learn's own check names it
            T = None
    elif T is None and isinstance(env, gym.Env):
        T = (env.spec.max_episode_steps if env.spec is not None else None) or getattr(env, "_max_episode_steps", None)
    hint = ""
    if isinstance(T, int) and T > 0:
        hint = f": {shown} steps at T = {T} is epochs={max(1, round(float(steps) / (episodes * T)))}"
    raise TypeError(f"dher.learn counts a run in epochs, not env steps ({shown} env steps was given); an epoch is "
                    f"n_cycles x n_workers x rollouts_per_worker = {per['n_cycles']} x {per['n_workers']} x "
                    f"{per['rollouts_per_worker']} = {episodes} episodes of T steps each (T: the env's time limit, "
                    f"or max_episode_steps=){hint}; pass epochs=N (and n_cycles=... for shorter epochs)")


@contextlib.contextmanager
def _keywords(cls: type):
    """A config error raised inside names the keywords a Python caller wrote (``epochs``), not
    the CLI's flags (``--epochs``); unchanged when the CLI is the caller."""
    from .core.fields import CLI_CALLER, python_names

    try:
        yield
    except ValueError as exc:
        if not CLI_CALLER.get() and exc.args and isinstance(exc.args[0], str):
            exc.args = (python_names(exc.args[0], cls), *exc.args[1:])
        raise


def resume(run_dir: str | Path, *, env: Any = None, on_epoch: Callable[[dict], None] | None = None,
           on_start: Callable[..., None] | None = None, env_module: str | Sequence[str] = (),
           **changes: Any) -> RunResult:
    """Continue an online run from its last checkpoint, under the config it was trained with;
    ``changes`` may set only the fields that do not alter what is learnt (``epochs``, never below
    the epochs done, ``progress``, ``tensorboard``, ``env_procs``, ``lean_env``).  ``env``: the env
    again, for a run trained on a factory or an instance in another process.  ``env_module``: the
    env modules to import first: the one the run's config names, if any and not imported yet (a
    folder's config can name code; dher imports only what you name), or the module that
    registers the run's env id, for a run whose env was registered by an import of yours."""
    run_dir = _run_dir(run_dir, "resume")
    from .online.train import Trainer

    if _is_offline(run_dir):
        raise ValueError(_continued_by(run_dir, "an offline", "dher offline --resume", "dher.resume_offline(run_dir, steps=...)"))
    from .online.config import TrainConfig

    _refuse_unknown(changes, TrainConfig, "dher train")  # and a value of the wrong type, before config.json
    _callbacks(on_epoch=on_epoch, on_start=on_start)
    _refuse_diverged(run_dir)
    _bind(run_dir, env)
    with _keywords(TrainConfig):
        trainer = Trainer.resume(run_dir, env_modules=_names(env_module), **changes)
    return _train(trainer, on_epoch, on_start)


def _refuse_diverged(run_dir: str | Path) -> None:
    """A diverged run stays diverged: resuming it would train past the place it diverged (the
    range guard's checkpoint is of the epoch that tripped it) and could end as a clean run."""
    from .core import guards

    record = guards.diverged(Path(run_dir))
    if record:
        raise ValueError(f"{run_dir} diverged ({record.get('where', '?')}: {record.get('what', '?')}) and is kept "
                         "as diverged, never resumed: start it afresh with --overwrite (Python: overwrite=True)")


def _names(env_module: str | Sequence[str]) -> tuple[str, ...]:
    return (env_module,) if isinstance(env_module, str) else tuple(env_module)


def _continued_by(run_dir, kind: str, command: str, call: str) -> str:
    """"RUN is an online run: X continues it", X the command-line form first on the command line and
    the Python call first from Python."""
    from .core.fields import CLI_CALLER

    if CLI_CALLER.get():
        return f"{run_dir} is {kind} run: {command} {run_dir} continues it"
    return f"{run_dir} is {kind} run: {call} continues it ({command} {run_dir})"


def _is_offline(run_dir: str | Path) -> bool:
    """Whether a run folder's config.json is an offline run's (False when it cannot be read: the
    trainer then gives the error that names the file)."""
    import json

    from .core import runio

    try:
        return runio.is_offline_config(json.loads((Path(run_dir) / "config.json").read_text()))
    except (OSError, ValueError):
        return False


def _callbacks(**given: Any) -> None:
    """Refuse a callback that cannot be called before a run starts (it was called only after the
    first epoch, minutes or hours in)."""
    for name, fn in given.items():
        if fn is not None and not callable(fn):
            raise TypeError(f"{name} must be a function (called with each epoch's log row), got {type(fn).__name__}")


def _interrupted(exc: KeyboardInterrupt, trainer, call: str) -> None:
    """A note on a Ctrl-C in Python: where the run is kept and the call that continues it (the
    command line prints its own line)."""
    from .envs.goal import API_PREFIX as prefix

    env = ", env=<the same env>" if str(getattr(trainer.cfg, "env_id", "")).startswith(prefix) else ""
    note = (f"dher: interrupted; the run is kept in {trainer.run_dir} up to its last checkpoint: "
            f"dher.{call}({str(trainer.run_dir)!r}{env}) continues it")
    if hasattr(exc, "add_note"):
        exc.add_note(note)
    else:  # Python 3.10 (no add_note): the notes a 3.11 traceback prints, for callers that read them
        exc.__notes__ = [*getattr(exc, "__notes__", []), note]


def _train(trainer, on_epoch, on_start) -> RunResult:
    """Train a built trainer to its last epoch and close it; its :class:`RunResult`."""
    try:
        if on_start is not None:
            on_start(trainer.run_dir, trainer.cfg, trainer.epoch)
        history = trainer.train(on_epoch=on_epoch)
        policy = _policy_of(trainer)
    except KeyboardInterrupt as exc:
        _interrupted(exc, trainer, "resume")
        raise
    finally:
        trainer.close()
    success = float(history[-1]["test_success"]) if history else float("nan")
    return RunResult(history, success, trainer.run_dir, policy, trainer.cfg)


def _run_dir(run: Any, caller: str) -> Path:
    """A run folder from what a user hands over: a path, or the result :func:`learn` (or
    :func:`learn_offline`) gave back (its ``run_dir``); anything else is one clear error."""
    import os

    if isinstance(run, RunResult):
        return Path(run.run_dir)
    if isinstance(run, (str, os.PathLike)):
        return Path(run)
    what = type(run).__name__
    hint = (": a loaded policy keeps no run folder; pass the folder it was loaded from" if "Policy" in what else "")
    raise TypeError(f"dher.{caller} takes a run folder (a path, or the result dher.learn gave back), not {what}{hint}")


def load(run_dir: str | Path, env: Any = None, env_module: str | Sequence[str] = ()):
    """The policy of a run's last checkpoint, without its replay buffer: a :class:`Policy` for an
    online run, an :class:`~dher.offline.policy.OfflinePolicy` for an offline one (from the
    checkpoint alone; one written before dher kept the policy's inputs there reads the run's
    dataset again, for the normalisation it was trained under).  ``env``: the env again, for
    an online run trained on a factory or an instance in another process; ``env_module``: the env
    module its config names, as for :func:`resume`."""
    run_dir = _run_dir(run_dir, "load")
    from .online.train import Trainer

    if _is_offline(run_dir):
        if env is not None:
            raise ValueError(f"{run_dir} is an offline run: its env is its dataset's, leave env out")
        return _load_offline(run_dir, env_module)
    from .core import runio

    _bind(run_dir, env)
    with runio.live_view(Path(run_dir)) as (view, _):  # a run training now: its last checkpoint, from a copy
        trainer = Trainer.for_evaluation(view, _names(env_module))
        try:
            return _policy_of(trainer)
        finally:
            trainer.close()


#: The most evaluation episodes one evaluation runs (a million Fetch episodes are hours).
MAX_EVAL_EPISODES = 100_000


def _refuse_nonfinite(agent, where: str) -> None:
    from .core.guards import DivergedError, modules_finite

    if not modules_finite(agent):
        raise DivergedError("the checkpoint's network weights are not finite, so it has no score", where)


def evaluate(run_dir: str | Path, episodes: int = 100, seed: int = 12345, env: Any = None,
             env_module: str | Sequence[str] = ()) -> dict:
    """``dher evaluate``: success rate and mean return of a run's last checkpoint (online or
    offline) over ``episodes`` seeded episodes, as the dict the CLI prints (``success_rate`` and
    ``mean_return`` for both kinds; an offline run's also has its scores, ``success`` and
    ``return_mean``).  A run training in another process is evaluated at its last checkpoint, from a
    scratch copy (``live`` is then True).  Raises ValueError for a bad input and
    :class:`~dher.core.guards.DivergedError` for a checkpoint with non-finite weights.  ``env``: the
    env again, for an online run trained on a factory or an instance in another process;
    ``env_module``: the env module its config names, as for :func:`resume`."""
    run_dir = _run_dir(run_dir, "evaluate")
    from .core import guards

    from .core.fields import CLI_CALLER

    def named(name: str) -> str:
        return f"--{name}" if CLI_CALLER.get() else name

    episodes, seed = (v.item() if isinstance(v, np.integer) else v for v in (episodes, seed))
    for name, value in (("episodes", episodes), ("seed", seed)):
        if not isinstance(value, int) or isinstance(value, bool):
            raise TypeError(f"{named(name)} must be an integer, got {value!r}")
    if not 1 <= episodes <= MAX_EVAL_EPISODES:
        raise ValueError(f"{named('episodes')} must be an integer in [1, {MAX_EVAL_EPISODES}], got {episodes}")
    if seed < 0:
        raise ValueError(f"{named('seed')} must be an integer >= 0, got {seed}")
    from .core import runio

    offline = _is_offline(run_dir)
    if not offline:
        _bind(run_dir, env)
    # a run training now: its last checkpoint, from a scratch copy (the run is neither waited for nor touched)
    with runio.live_view(Path(run_dir)) as (view, live):
        out = (_evaluate_offline(view, run_dir, episodes, seed, env_module) if offline
               else _evaluate_online(view, run_dir, episodes, seed, env_module))
    return {**out, "live": live, "diverged": bool(guards.diverged(run_dir))}


def _evaluate_offline(view: Path, run_dir, episodes: int, seed: int, env_module: str | Sequence[str] = ()) -> dict:
    from .core import runio
    from .offline.train import OfflineTrainer

    trainer = OfflineTrainer.resume(view, _names(env_module), _evaluate_only=True, progress=False, tensorboard=False)
    try:
        if not trainer.history:
            raise ValueError(f"{run_dir} has no evaluated step to evaluate")
        _refuse_nonfinite(trainer.agent, f"the checkpoint of {run_dir} (step {trainer.step})")
        trainer.cfg = dataclasses.replace(trainer.cfg, eval_seed=seed)
        res = trainer.evaluate(episodes, progress=True)
    finally:
        trainer.close()
    # success_rate and mean_return as an online run's evaluation names them, beside the offline names
    same = {"success_rate": res.get("success", float("nan")), "mean_return": res.get("return_mean", float("nan"))}
    return {"run_dir": str(run_dir), "offline": True, "step": trainer.step, "planned_steps": trainer.cfg.steps,
            "finished": trainer.step >= trainer.cfg.steps, "episodes": episodes, **res, **same,
            "log_sha256": runio.log_digest(view)}


def _evaluate_online(view: Path, run_dir, episodes: int, seed: int, env_module: str | Sequence[str] = ()) -> dict:
    from .core import runio
    from .online.train import Trainer

    trainer = Trainer.for_evaluation(view, _names(env_module))
    try:
        if trainer.epoch == 0:
            raise ValueError(f"{run_dir} has no finished epoch to evaluate")
        _refuse_nonfinite(trainer.agent, f"the checkpoint of {run_dir} (epoch {trainer.epoch})")
        trainer.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state
        succ, ret = trainer.evaluate(episodes, progress=True)
    finally:
        trainer.close()
    # an unfinished run says so (its JSON alone read as a finished run's score)
    return {"run_dir": str(run_dir), "epoch": trainer.epoch, "planned_epochs": trainer.cfg.epochs,
            "finished": trainer.epoch >= trainer.cfg.epochs, "episodes": episodes, "success_rate": succ,
            "mean_return": ret, "nonfinite_episodes": trainer.last_nonfinite, "log_sha256": runio.log_digest(view)}


def learn_offline(dataset: str | Path, algo: str = "brac", *, run_dir: str | Path | None = None,
                  overwrite: bool = False, progress: bool = True, log: Callable[[str], None] | None = None,
                  on_start: Callable[..., None] | None = None, **config: Any) -> RunResult:
    """Train an offline learner (``bc``, ``brac``, ``bcq``, ``bear``; offline Decayed-HER with
    ``goal_conditioned=True, correction="decayed"``) on a D4RL file, a Minari folder or a Minari
    id; returns a :class:`RunResult` whose history has one row per evaluation and whose
    ``success`` is the final evaluation's (NaN for an env that reports none).  ``log(line)``
    receives the trainer's lines (None: silent); ``on_start(run_dir, config, step)`` is called once
    before the first step.  An interrupted run continues with :func:`resume_offline`."""
    from .offline.agents import REGISTRY as LEARNERS
    from .offline.train import OfflineConfig, OfflineTrainer

    _refuse_unknown(config, OfflineConfig, "dher offline", OFFLINE_KEYWORDS)
    _callbacks(log=log, on_start=on_start)
    cfg = OfflineConfig(**{"tensorboard": False, **config, "dataset": str(dataset), "algo": algo,
                           "progress": progress, **({"run_dir": str(run_dir)} if run_dir else {})})
    with _keywords(OfflineConfig):
        cfg.validate()
    from .core.fields import CLI_CALLER

    if not CLI_CALLER.get():  # the command line says its own, of the flags given (it passes every field)
        import warnings

        for line in cfg.idle_fields(config):
            warnings.warn(f"learn_offline: {line}", UserWarning, stacklevel=2)
    if LEARNERS[cfg.algo].clones_first and cfg.bc_steps > cfg.steps:  # what the CLI's plan line says
        import warnings

        from .core.fields import CLI_CALLER

        how = "--bc-steps N" if CLI_CALLER.get() else "bc_steps=N (dher offline --bc-steps)"
        warnings.warn(f"{'' if CLI_CALLER.get() else 'learn_offline: '}{cfg.plan()}; the behaviour cloning (bc_steps) "
                      f"is longer than the steps: pass {how} for a shorter run", UserWarning, stacklevel=2)
    with _keywords(OfflineConfig):
        trainer = OfflineTrainer(cfg, overwrite=overwrite)
    return _train_offline(trainer, log, on_start)


def resume_offline(run_dir: str | Path, *, log: Callable[[str], None] | None = None,
                   on_start: Callable[..., None] | None = None, env_module: str | Sequence[str] = (),
                   **changes: Any) -> RunResult:
    """Continue an offline run from its last checkpoint, under the config it was trained with
    (``changes``: only the fields that do not alter what is learnt, e.g. ``steps``).
    ``env_module``: the module of a ``MODULE:ID`` env id the run's config names (a folder's
    config can name code; dher imports only what you name)."""
    run_dir = _run_dir(run_dir, "resume_offline")
    from .offline.train import OfflineTrainer

    if not _is_offline(run_dir) and (Path(run_dir) / "config.json").exists():
        raise ValueError(_continued_by(run_dir, "an online", "dher train --resume", "dher.resume(run_dir, epochs=...)"))
    from .offline.train import OfflineConfig

    _refuse_unknown(changes, OfflineConfig, "dher offline", OFFLINE_KEYWORDS)  # and a value of the wrong type, before config.json
    _callbacks(log=log, on_start=on_start)
    _refuse_diverged(run_dir)
    with _keywords(OfflineConfig):
        trainer = OfflineTrainer.resume(run_dir, _names(env_module), **changes)
    return _train_offline(trainer, log, on_start)


def _load_offline(run_dir: str | Path, env_module: str | Sequence[str] = ()):
    from .core import runio
    from .offline.policy import OfflinePolicy
    from .offline.train import OfflineTrainer, stored_config

    state = runio.load_checkpoint(Path(run_dir))
    saved = state.get("config")
    policy = OfflinePolicy.from_checkpoint(state, stored_config(saved if isinstance(saved, dict) else {}))
    if policy is not None:  # the checkpoint alone: no dataset, no env, and no lock (a running run loads too)
        if not state.get("step"):
            raise ValueError(f"{run_dir} has no trained step to load (only behaviour cloning, or nothing, ran)")
        return policy
    # a checkpoint from before the policy's inputs were kept: its dataset gives them
    trainer = OfflineTrainer.resume(run_dir, _names(env_module), _evaluate_only=True, progress=False, tensorboard=False)
    try:
        if not trainer.step:
            raise ValueError(f"{run_dir} has no trained step to load (only behaviour cloning, or nothing, ran)")
        return OfflinePolicy.of(trainer)
    finally:
        trainer.close()


def _train_offline(trainer, log, on_start) -> RunResult:
    from .offline.policy import OfflinePolicy

    try:
        if on_start is not None:
            on_start(trainer.run_dir, trainer.cfg, trainer.step)
        history = trainer.train(log=log if log is not None else (lambda *_: None))
        policy = OfflinePolicy.of(trainer)
    except KeyboardInterrupt as exc:
        _interrupted(exc, trainer, "resume_offline")
        raise
    finally:
        trainer.close()
    success = float(history[-1].get("success", float("nan"))) if history else float("nan")
    return RunResult(history, success, trainer.run_dir, policy, trainer.cfg)
