"""Goal-conditioned environments: one ``make_env`` for every task of the paper.

A goal env here is any Gymnasium env whose observation is a dict with ``observation``,
``achieved_goal`` and ``desired_goal`` and whose unwrapped env has a vectorised
``compute_reward(achieved_goal, desired_goal, info)`` (Plappert et al. 2018, the
multi-goal API that HER assumes; paper section 3.1, eq. for r_t).

``make_env`` returns the env together with a :class:`GoalEnvSpec` that holds everything the
rest of the library needs (dimensions, action bound, horizon T and the reward function), so
that the replay buffer never has to hold the env.

Deviation from the upstream env, written down where it happens: gymnasium-robotics'
``HandManipulate*`` envs with ``ignore_z_target_rotation`` (the Pen tasks) compute a wrong
reward on batches of three or more goals (their ``_goal_distance`` writes
``euler_a[2] = euler_b[2]``, which replaces the third *row*, not the z angle).  For all Hand
envs :func:`hand_reward_fn` recomputes the same sparse reward with the z angle handled
per row; the vectorisation check of :func:`make_env` catches the upstream behaviour.
"""

from __future__ import annotations

import contextlib
import difflib
from dataclasses import dataclass
from typing import Any, Callable

import gymnasium as gym
import numpy as np

RewardFn = Callable[[np.ndarray, np.ndarray, Any], np.ndarray]

#: The prefix of the ids ``dher.learn`` registers for an env given as a factory or an instance
#: changed from its registration: such an id exists only in the process that registered it (and
#: in forks of it).
API_PREFIX = "dher-api/"

#: What each id under :data:`API_PREFIX` was made from in this process (``dher.learn``'s env: an
#: instance's id, kwargs and time limit, or a factory's name), which ``run.json`` records as
#: ``env_made_from`` so that the env given again to load, evaluate or resume can be checked.
ENV_ORIGINS: dict[str, dict] = {}

#: Horizons used when the env's spec has none (highway-env's parking counts time in seconds).
DEFAULT_HORIZON = {"parking-v0": 100}

POINT_ENV_ID = "dher/PointGoal-v0"
#: The same task with a {0, 1} reward and success in ``info['success']``, as the mazes report it.
POINT_POSITIVE_ENV_ID = "dher/PointGoalPositive-v0"


class GoalEnvError(ValueError):
    """An env cannot be used for goal-conditioned learning; the message says why.  An env given to
    ``dher.learn`` as a factory or an instance is named as the user gave it, not by the id dher
    registered it under (:func:`shown_env`)."""

    def __str__(self) -> str:
        import re

        return re.sub(re.escape(API_PREFIX) + r"env\d+-[0-9a-f]+-v0", lambda m: shown_env(m.group(0)),
                      super().__str__())


def shown_env(env_id: str) -> str:
    """``env_id`` as a user knows it: an id dher registered for a factory or an instance given to
    ``dher.learn`` (:data:`API_PREFIX`) as what it was made from; any other id as it is."""
    made = ENV_ORIGINS.get(env_id)
    if not str(env_id).startswith(API_PREFIX):
        return env_id
    if made and "factory" in made:
        return f"the env factory {made['factory']} given to dher.learn"
    if made and "instance" in made:
        return f"the {made['instance']} instance given to dher.learn"
    if made and made.get("id"):
        return f"the {made['id']} env given to dher.learn"
    return "the env given to dher.learn"


def user_origin(exc: BaseException) -> str:
    """Where in the user's own code (a file neither in dher nor in the installed packages or the
    standard library) ``exc`` was raised, as `` (raised at FILE:LINE)``; "" when it was not."""
    import os
    import sys
    import traceback

    if isinstance(exc, SyntaxError) and exc.filename:
        frames = [(exc.filename, exc.lineno)]
    else:
        frames = [(f.filename, f.lineno) for f in traceback.extract_tb(exc.__traceback__)]
    import site
    import sysconfig

    ours = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep
    roots = {sys.prefix, sys.base_prefix, sys.exec_prefix, *sysconfig.get_paths().values()}
    with contextlib.suppress(AttributeError):  # a virtualenv's old site module may lack these
        roots |= {*site.getsitepackages(), site.getusersitepackages()}
    installed = tuple(os.path.abspath(p) + os.sep for p in roots if p)
    for filename, line in reversed(frames):
        path = os.path.abspath(filename)
        if filename.startswith("<") or path.startswith(ours) or path.startswith(installed) or "site-packages" in path \
                or "dist-packages" in path:
            continue
        return f" (raised at {filename}:{line})"
    return ""


@dataclass(frozen=True)
class GoalEnvSpec:
    """What the learner needs to know about a goal env.

    Attributes:
        env_id: the Gymnasium id.
        obs_dim, goal_dim, act_dim: sizes of ``observation``, ``desired_goal`` and actions.
        max_u: bound of the (symmetric) action box.
        horizon: T, the maximum number of steps of an episode.
        reward_fn: vectorised ``reward_fn(achieved_goal[B, G], desired_goal[B, G], info)``
            returning ``float32[B]``.
        success_key: the ``info`` key of the success flag (``is_success``, ``success`` or a
            configured one), or None for an env that reports none (success is then missing,
            never 0).
        reward_range: ``(miss, hit)``: the per-step reward when the goal is not reached and
            when it is, measured from ``compute_reward`` (a sparse reward takes exactly these two
            values); for a dense reward ``miss`` is -inf unless given (see :func:`reward_range`).
        sparse: whether ``compute_reward`` took exactly two values on the measured goal pairs.
        reward_probe: fingerprints of the goals the env was probed with (from its seed) and of
            ``compute_reward`` on every pair of them (:func:`reward_probe`): a run records it, and an
            env given again whose goals match but whose rewards do not has another reward.
    """

    env_id: str
    obs_dim: int
    goal_dim: int
    act_dim: int
    max_u: float
    horizon: int
    reward_fn: RewardFn
    success_key: str | None = "is_success"
    reward_range: tuple[float, float] = (-1.0, 0.0)
    sparse: bool = True
    reward_probe: dict | None = None


# --------------------------------------------------------------------------- point env
class PointGoalEnv(gym.Env):
    """A point in the square [-1, 1]^2 that must reach a goal; sparse {-1, 0} reward.

    Observation: position (2) and velocity (2); achieved goal: position; the action (2, in
    [-1, 1]) is a velocity command, the point moves by ``step_size * action``.  Success when
    the position is within ``distance_threshold`` of the goal.  Episodes end only by the time
    limit (20 steps), as in the Fetch tasks.

    With ``positive=True`` the reward is 1 at the goal and 0 elsewhere, and success is reported
    as ``info['success']`` (the convention of gymnasium-robotics' mazes), to test that dher reads
    such envs right.
    """

    metadata = {"render_modes": []}

    def __init__(self, step_size: float = 0.2, distance_threshold: float = 0.15, positive: bool = False,
                 render_mode: str | None = None):
        if render_mode is not None:  # gymnasium.make(..., render_mode=...) had failed with "unexpected keyword"
            raise ValueError(f"PointGoalEnv draws nothing: render_mode must be None, got {render_mode!r}")
        self.render_mode = None
        self.step_size = step_size
        self.distance_threshold = distance_threshold
        self.positive = positive
        self._success_key = "success" if positive else "is_success"
        box = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float64)
        self.observation_space = gym.spaces.Dict(
            {
                "observation": gym.spaces.Box(-2.0, 2.0, shape=(4,), dtype=np.float64),
                "achieved_goal": box,
                "desired_goal": box,
            }
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._pos = np.zeros(2)
        self._vel = np.zeros(2)
        self._goal = np.zeros(2)

    def _obs(self) -> dict[str, np.ndarray]:
        return {
            "observation": np.concatenate([self._pos, self._vel]),
            "achieved_goal": self._pos.copy(),
            "desired_goal": self._goal.copy(),
        }

    def compute_reward(self, achieved_goal, desired_goal, info=None) -> np.ndarray:
        d = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
        # written as "within", so that a NaN position is a failure, never a success
        hit = (d <= self.distance_threshold).astype(np.float32)
        return hit if self.positive else hit - 1.0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._pos = self.np_random.uniform(-1.0, 1.0, size=2)
        self._vel = np.zeros(2)
        self._goal = self.np_random.uniform(-1.0, 1.0, size=2)
        return self._obs(), {self._success_key: 0.0}

    def get_state(self) -> np.ndarray:
        """The full simulator state (position, velocity, goal), for restoring rollouts."""
        return np.concatenate([self._pos, self._vel, self._goal])

    def set_state(self, state: np.ndarray) -> None:
        self._pos, self._vel, self._goal = state[:2].copy(), state[2:4].copy(), state[4:6].copy()

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        new = np.clip(self._pos + self.step_size * a, -1.0, 1.0)
        self._vel = new - self._pos
        self._pos = new
        obs = self._obs()
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"]))
        hit = reward == (1.0 if self.positive else 0.0)
        return obs, reward, False, False, {self._success_key: float(hit)}


if POINT_ENV_ID not in gym.registry:
    gym.register(POINT_ENV_ID, entry_point="dher.envs.goal:PointGoalEnv", max_episode_steps=20)
from . import stochastic as _stochastic  # noqa: E402,F401  registers dher/RiskyLine-v0

if POINT_POSITIVE_ENV_ID not in gym.registry:
    gym.register(POINT_POSITIVE_ENV_ID, entry_point="dher.envs.goal:PointGoalEnv", max_episode_steps=20,
                 kwargs={"positive": True})


# --------------------------------------------------------------------------- reward fixes
def hand_reward_fn(unwrapped: Any) -> RewardFn:
    """Sparse reward of gymnasium-robotics' HandManipulate envs, correct on batches.

    Same formula as the env (success when position error < ``distance_threshold`` and angle
    error < ``rotation_threshold``), with the z-angle override applied per row.
    """
    from gymnasium_robotics.utils import rotations

    target_position = unwrapped.target_position
    target_rotation = unwrapped.target_rotation
    ignore_z = unwrapped.ignore_z_target_rotation
    d_thr, r_thr = unwrapped.distance_threshold, unwrapped.rotation_threshold
    if unwrapped.reward_type != "sparse":
        raise GoalEnvError("only the sparse reward of the Hand envs is supported")

    def reward_fn(achieved_goal, desired_goal, info=None):
        a = np.asarray(achieved_goal, dtype=np.float64)
        b = np.asarray(desired_goal, dtype=np.float64)
        d_pos = np.zeros(a.shape[:-1])
        d_rot = np.zeros(a.shape[:-1])
        if target_position != "ignore":
            d_pos = np.linalg.norm(a[..., :3] - b[..., :3], axis=-1)
        if target_rotation != "ignore":
            qa, qb = a[..., 3:], b[..., 3:]
            if ignore_z:
                ea, eb = rotations.quat2euler(qa), rotations.quat2euler(qb)
                ea[..., 2] = eb[..., 2]
                qa = rotations.euler2quat(ea)
            qd = rotations.quat_mul(qa, rotations.quat_conjugate(qb))
            d_rot = 2 * np.arccos(np.clip(qd[..., 0], -1.0, 1.0))
        success = (d_pos < d_thr) & (d_rot < r_thr)
        return success.astype(np.float32) - 1.0

    return reward_fn


def _env_reward_fn(unwrapped: Any) -> RewardFn:
    def reward_fn(achieved_goal, desired_goal, info=None):
        # Fetch and Hand accept info=None; highway-env's parking ignores it.
        return np.asarray(unwrapped.compute_reward(achieved_goal, desired_goal, info), np.float32)

    return reward_fn


# --------------------------------------------------------------------------- make_env
#: Packages that register goal envs, with the id prefixes of their envs.  An id that is not
#: registered yet makes dher import the package its prefix names (or, for an unknown prefix,
#: every installed one); an id of a package that is not installed is an error naming it.
SUITES: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("gymnasium_robotics", "gymnasium-robotics",
     ("Fetch", "Hand", "PointMaze", "AntMaze", "Adroit", "FrankaKitchen")),
    ("highway_env", "highway-env",
     ("parking", "highway", "intersection", "racetrack", "merge", "roundabout", "exit", "u-turn", "two-way",
      "lane-keeping")),
    ("panda_gym", "panda-gym", ("Panda",)),
)

#: Reward ranges (miss, hit) of dense-reward envs whose lower end cannot be measured.
#: parking-v0: ``-||(ag - g) * w||_{1/2}`` with w = (1, 0.3, 0, 0, 0.02, 0.02) on observations
#: scaled to the lot; 20,000 random goal pairs of random episodes gave [-0.84, -0.10], so -1 is
#: the bound dher has always clipped at (a reward below it is an error, see ``reward_range``).
DEFAULT_REWARD_RANGE = {"parking-v0": (-1.0, 0.0)}

#: Success keys read from ``info`` when ``success_key`` is ``auto``, in this order.
SUCCESS_KEYS = ("is_success", "success")


def _import_quietly(module: str):
    import contextlib
    import importlib
    import io

    # gymnasium-robotics prints a notice about its Adroit envs to stderr on import
    with contextlib.redirect_stderr(io.StringIO()):
        return importlib.import_module(module)


def import_env_module(module: str) -> None:
    """Import a user's module that registers goal envs (``--env-module pkg.envs``), looked up
    in the current folder too (the console script, unlike ``python -m``, does not put it on the
    import path)."""
    import os
    import sys

    here = os.getcwd()
    if here not in sys.path and "" not in sys.path:
        sys.path.insert(0, here)
    try:
        _import_quietly(module)
    except ModuleNotFoundError as exc:
        if exc.name and (exc.name == module or module.startswith(exc.name + ".")):  # the module (or its package)
            raise GoalEnvError(f"cannot import env module {module!r}: {exc} (modules are looked up in the current "
                               f"folder, {here}, and on PYTHONPATH)") from exc
        raise GoalEnvError(f"cannot import env module {module!r}: {exc}{user_origin(exc)}") from exc
    except Exception as exc:  # the module itself fails: a bug of the user's, said with where it is
        raise GoalEnvError(f"env module {module!r} failed while it was imported: {type(exc).__name__}: "
                           f"{' '.join(str(exc).split())}{user_origin(exc)}") from exc


def _register_optional_suites(env_id: str) -> None:
    """Import the package that registers ``env_id`` (only when it is not registered yet)."""
    if env_id in gym.registry:
        return
    wanted = [s for s in SUITES if env_id.startswith(s[2])]
    for module, package, _ in wanted or SUITES:
        try:
            mod = _import_quietly(module)
        except ImportError as exc:
            if wanted:
                raise GoalEnvError(f"{env_id} is provided by the package {package}, which is not installed "
                                   f"(pip install {package})") from exc
            continue
        gym.register_envs(mod)
        if env_id in gym.registry:
            return


def folder_name(env_id: str) -> str:
    """``env_id`` as a part of a run folder's name: ``/`` and ``:`` as ``-`` (``mypkg.envs:mine/Reach-v0``
    as ``mypkg.envs-mine-Reach-v0``; a colon in a path is misread by TensorBoard's ``--logdir name:path``,
    scp and rsync)."""
    return str(env_id).replace("/", "-").replace(":", "-")


def split_env_id(env_id: str) -> tuple[str | None, str]:
    """``'pkg.module:Env-v0'`` -> ``('pkg.module', 'Env-v0')``; a plain id has no module."""
    if ":" in env_id:
        module, _, name = env_id.partition(":")
        return module, name
    return None, env_id


def goal_dict_arrays(observation, what: str) -> tuple[np.ndarray, np.ndarray]:
    """A goal env's observation dict's ``observation`` and ``desired_goal`` as float32 arrays; a
    dict without one of them, or with a NaN or an infinity in one (the policy would answer NaN
    actions), is refused, ``what`` (what the caller takes) saying what it should be."""
    missing = [k for k in ("observation", "desired_goal") if k not in observation]
    if missing:
        raise ValueError(f"{what}: the dict has no {', '.join(map(repr, missing))} (its keys: {sorted(map(str, observation))})")
    out = np.asarray(observation["observation"], np.float32), np.asarray(observation["desired_goal"], np.float32)
    for key, arr in zip(("observation", "desired_goal"), out):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{what}: its {key!r} holds NaN or inf")
    return out


def trust_env_modules(env_module: str | None, env_id: str, source, named) -> None:
    """Refuse a stored config (``source``: the file it came from) that names an env module
    (``env_module``, or the module of a ``MODULE:ID`` env id) the caller did not name in ``named``:
    importing it runs its code, and a folder one was sent must not run code by being resumed,
    evaluated or loaded.  A module already imported needs no naming; a named one is announced
    before it is imported.  Every module the caller names is imported, also one the config does
    not name (a run on an env the caller's module registers records only the id)."""
    import sys

    if isinstance(named, str):
        named = (named,)
    for module in env_modules(env_module, env_id):
        if module in sys.modules:
            continue
        if module not in named:
            from ..core.runio import RunDirError

            raise RunDirError(
                f"{source} names the env module {module!r}; importing it runs its code, so dher imports it only "
                f"when you name it: --env-module {module} (Python: env_module={module!r}), or import it first")
        print(f"dher: importing {module!r}, the env module {source} names", file=sys.stderr, flush=True)
    for module in named:
        if module not in sys.modules:
            import_env_module(module)


def env_modules(env_module: str | None, env_id: str) -> tuple[str, ...]:
    """The modules a config makes dher import: its ``env_module`` and the module of a
    ``MODULE:ID`` env id (each once, in that order)."""
    return tuple(dict.fromkeys(filter(None, (env_module, split_env_id(str(env_id))[0]))))


def reward_range(env_id: str, reward_fn: RewardFn, goals: np.ndarray) -> tuple[tuple[float, float], bool]:
    """Measure ``(miss, hit)`` from ``compute_reward`` on the env's own goals.

    ``hit`` is the reward of every goal paired with itself (it must be one value); the other
    pairs give the rewards of unreached goals.  Two distinct values in all: a sparse reward,
    ``(miss, hit)`` exactly ({-1, 0} for Fetch and Hand, {0, 1} for the mazes).  More: a dense
    reward, whose lower end is unknown: :data:`DEFAULT_REWARD_RANGE`, else ``(-inf, hit)``.
    """
    hits = np.asarray(reward_fn(goals, goals.copy(), None), np.float64)
    if not np.allclose(hits, hits[0]):
        raise GoalEnvError(f"{env_id}: compute_reward of a goal with itself is not one value "
                           f"({np.unique(hits)[:5].tolist()}): pass --reward-range MISS,HIT")
    hit = float(hits[0]) + 0.0  # + 0.0 turns -0.0 into 0.0
    n = len(goals)
    i, j = np.triu_indices(n, 1)
    far = np.asarray(reward_fn(goals[i], goals[j], None), np.float64)
    values = np.unique(np.round(np.concatenate([far, [hit]]), 9))
    if len(values) == 2:
        miss = float(values[values != hit][0])
        return (min(miss, hit) + 0.0, max(miss, hit) + 0.0), True
    if env_id in DEFAULT_REWARD_RANGE:
        return DEFAULT_REWARD_RANGE[env_id], False
    return (-np.inf, hit), False


def parse_reward_range(text: str) -> tuple[float, float] | None:
    """``'auto'`` -> None; ``'LO,HI'`` -> (LO, HI) with LO < HI finite."""
    if text == "auto":
        return None
    try:
        lo, hi = (float(x) for x in text.split(","))
    except ValueError as exc:
        raise ValueError(f"--reward-range must be auto or LO,HI (e.g. -1,0), got {text!r}") from exc
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ValueError(f"--reward-range needs finite LO < HI, got {text!r}")
    return lo, hi


def _check_vectorised(env_id: str, reward_fn: RewardFn, goals: np.ndarray, rng) -> None:
    """Compare batched rewards with row-by-row rewards on goal pairs drawn from the env."""
    n = len(goals)
    first = rng.permutation(16) % n
    a = goals[first]
    b = goals[(first + n // 2) % n]  # goals from distant steps, mostly far apart ...
    b[-4:] = a[-4:]  # ... and some exact hits, so that both reward values appear
    try:
        batched = np.asarray(reward_fn(a, b, None))
    except Exception as exc:  # noqa: BLE001 - the message must say what the env did
        raise GoalEnvError(
            f"{env_id}: compute_reward failed on a batch of 16 goals ({exc!r}); dher needs a "
            "vectorised compute_reward(achieved_goal[B, G], desired_goal[B, G], info)"
        ) from exc
    if batched.shape != (16,):
        raise GoalEnvError(
            f"{env_id}: compute_reward on a batch of 16 goals returned shape {batched.shape}, "
            "expected (16,): it is not vectorised"
        )
    rows = np.array([float(np.asarray(reward_fn(a[i], b[i], None))) for i in range(16)])
    if not np.allclose(batched, rows, atol=1e-5):
        raise GoalEnvError(
            f"{env_id}: compute_reward on a batch differs from row-by-row calls "
            f"(rows {np.flatnonzero(~np.isclose(batched, rows, atol=1e-5)).tolist()}): "
            "it is not correctly vectorised"
        )


def make_env(
    env_id: str, seed: int | None = None, max_episode_steps: int | None = None, env_module: str = "",
    success_key: str = "auto", lean: bool = False,
) -> tuple[gym.Env, GoalEnvSpec]:
    """Build a goal env and describe it.

    Any registered Gymnasium goal env works: the paper's, every other gymnasium-robotics and
    highway-env one, and a user's own, registered by ``env_module`` (imported first) or named
    ``'module:Id'``.  Raises :class:`GoalEnvError` for an unknown id (with close matches), an id
    of a package that is not installed, an env without the three goal keys, a non-box action
    space, a reward function that is not vectorised, or a ``success_key`` the env does not report.
    """
    env_id = _resolve_id(env_id, env_module)
    horizon = _horizon(env_id, max_episode_steps)
    with _env_calls(env_id, "making the env"):
        built = _build(env_id, horizon, lean)
    env = _checked_goal_env(built, env_id)
    reward_fn = hand_reward_fn(env.unwrapped) if env_id.startswith("HandManipulate") else _env_reward_fn(env.unwrapped)
    with _env_calls(env_id, "resetting and stepping the env for a few random steps", env):
        goal_arr, infos, stepped = _probe(env, seed, env_id)
    _check_vectorised(env_id, reward_fn, goal_arr, np.random.default_rng(0))
    _check_step_rewards(env_id, reward_fn, stepped)
    rrange, sparse = reward_range(env_id, reward_fn, goal_arr)
    probe = reward_probe(reward_fn, goal_arr) if seed is not None else None  # unseeded: other goals each time
    key = _success_key(env_id, success_key, infos)
    env.reset(seed=seed)
    space = env.observation_space
    spec = GoalEnvSpec(
        env_id=env_id,
        obs_dim=int(np.prod(space["observation"].shape)),
        goal_dim=int(np.prod(space["desired_goal"].shape)),
        act_dim=int(np.prod(env.action_space.shape)),
        max_u=float(env.action_space.high.flat[0]),
        horizon=int(horizon),
        reward_fn=reward_fn,
        success_key=key,
        reward_range=rrange,
        sparse=sparse,
        reward_probe=probe,
    )
    return env, spec


def reward_probe(reward_fn: RewardFn, goals: np.ndarray) -> dict:
    """``{"goals": ..., "rewards": ...}``: SHA-256 prefixes of the probed goals (float64, as
    measured) and of ``compute_reward`` (float32) on every ordered pair of them, hits included.
    The same env with the same seed probes the same goals; a different pair of fingerprints
    over the same goals is a different reward function (another threshold, reward type or code).
    Goals that differ (an env that ignores its seed, another CPU's last bits) tell nothing."""
    import hashlib

    g = np.ascontiguousarray(goals, np.float64)
    i, j = np.meshgrid(np.arange(len(g)), np.arange(len(g)), indexing="ij")
    r = np.ascontiguousarray(np.asarray(reward_fn(g[i.ravel()], g[j.ravel()], None), np.float32))
    return {"goals": hashlib.sha256(g.tobytes()).hexdigest()[:16],
            "rewards": hashlib.sha256(r.tobytes()).hexdigest()[:16], "pairs": int(r.size)}


def _resolve_id(env_id: str, env_module: str) -> str:
    """Import what registers the env (``env_module``, the ``module:`` of ``module:Id``, an optional
    suite) and return the bare id, refusing one Gymnasium does not know (with close matches)."""
    if env_module:
        import_env_module(env_module)
    module, name = split_env_id(env_id)
    if module:
        import_env_module(module)
    _register_optional_suites(name)
    if name not in gym.registry:
        # Gymnasium's own envs (classic control, MuJoCo locomotion, ...) and the old locomotion versions
        # gymnasium-robotics registers are no goal envs: never suggested
        goalish = [e for e, spec in gym.registry.items() if not (isinstance(spec.entry_point, str) and spec.entry_point
                   .startswith(("gymnasium.envs.", "gymnasium_robotics.envs.mujoco.")))]
        space, _, _ = name.rpartition("/")
        if space and not any(e.startswith(space + "/") for e in gym.registry):  # a namespace of the user's own:
            raise GoalEnvError(f"unknown env id {name!r}: no env of the namespace {space!r} is registered in this "
                               "process (name the module that registers it: --env-module MODULE, or MODULE:ID; "
                               "in Python, import it first)")  # other namespaces' ids are no near miss
        close = difflib.get_close_matches(name, goalish, n=3, cutoff=0.6)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise GoalEnvError(f"unknown env id {name!r}{hint} (a goal env of your own: --env-module MODULE "
                           "that registers it, or MODULE:ID)")
    return name


def _horizon(env_id: str, max_episode_steps: int | None) -> int:
    """The episode length T: the one asked for, else the registered time limit, else dher's default.
    An env with none is made once without a limit first, so that one that is no goal env says so
    (asking for a time limit first sent the user to give one, only to learn the env cannot serve)."""
    horizon = max_episode_steps or gym.spec(env_id).max_episode_steps or DEFAULT_HORIZON.get(env_id)
    if horizon is None:
        with _env_calls(env_id, "making the env"):
            built = _build(env_id, None, False)
        _checked_goal_env(built, env_id).close()
        from ..core.fields import CLI_CALLER

        # each caller's own spelling alone (a flag quoted in a Python message was rewritten as a keyword)
        raise GoalEnvError(f"{env_id} has no time limit: pass "
                           + ("--max-episode-steps T" if CLI_CALLER.get() else "max_episode_steps=T"))
    return horizon


def _build(env_id: str, horizon: int | None, lean: bool) -> gym.Env:
    """The env itself: Gymnasium's, or dher's lean step of a Fetch task (``lean``)."""
    if lean:
        from .lean_fetch import LEAN_IDS, make_lean

        if env_id not in LEAN_IDS:
            raise GoalEnvError(f"--lean-env has a lean step for {', '.join(LEAN_IDS)} only, not {env_id}")
        return make_lean(env_id, max_episode_steps=horizon)
    kwargs = {} if gym.spec(env_id).max_episode_steps == horizon else {"max_episode_steps": horizon}
    try:
        return gym.make(env_id, **kwargs)
    except gym.error.Error as exc:
        raise GoalEnvError(f"cannot make {env_id}: {exc}") from exc


def _checked_goal_env(env: gym.Env, env_id: str) -> gym.Env:
    """Refuse (closing it) an env that is not a goal env with a bounded box of actions and a
    ``compute_reward``; an asymmetric box is rescaled to [-1, 1]."""
    def refuse(why: str):
        env.close()
        raise GoalEnvError(why)

    space = env.observation_space
    keys = {"observation", "achieved_goal", "desired_goal"}
    if not isinstance(space, gym.spaces.Dict) or not keys <= set(space.spaces):
        refuse(f"{env_id} is not a goal env: its observation must be a dict with keys {sorted(keys)}, got {space}")
    for key in sorted(keys):  # the buffer and the networks take flat vectors (a (2, 2) broadcast into (4,) failed)
        shape = getattr(space.spaces[key], "shape", None)
        if not isinstance(space.spaces[key], gym.spaces.Box) or shape is None or len(shape) != 1:
            refuse(f"{env_id}: dher takes flat goal observations (each a 1-D Box); its {key!r} is "
                   f"{space.spaces[key]}: flatten it in the env (e.g. with gymnasium.wrappers.TransformObservation)")
    if not isinstance(env.action_space, gym.spaces.Box):
        refuse(f"{env_id}: dher needs a continuous (Box) action space")
    box = env.action_space
    if not (np.isfinite(box.low).all() and np.isfinite(box.high).all()):
        refuse(f"{env_id}: dher needs a bounded action box, got low {box.low} and high {box.high}")
    if not np.allclose(box.high, -box.low) or not np.allclose(box.high, box.high.flat[0]):
        # an asymmetric box (e.g. [0, 1]) or one with several bounds: the actor acts in [-1, 1] and
        # each action is mapped linearly onto the env's box (as Stable-Baselines3 does)
        from gymnasium.wrappers import RescaleAction

        env = RescaleAction(env, min_action=-1.0, max_action=1.0)
    if not callable(getattr(env.unwrapped, "compute_reward", None)):
        refuse(f"{env_id} has no compute_reward(achieved_goal, desired_goal, info)")
    return env


@contextlib.contextmanager
def _env_calls(env_id: str, doing: str, env: gym.Env | None = None):
    """An env's own failure while dher makes or probes it (its constructor, ``reset`` or ``step``
    raising, or gymnasium's checks of what they return) as one :class:`GoalEnvError` naming the
    env, what dher was doing and where the error was raised (``env``, when given, is closed);
    dher's own errors pass unchanged."""
    try:
        yield
    except Exception as exc:
        if env is not None:
            with contextlib.suppress(Exception):
                env.close()
        if isinstance(exc, GoalEnvError):
            raise
        raise GoalEnvError(f"{env_id}: {doing} failed: {type(exc).__name__}: {' '.join(str(exc).split())}"
                           f"{user_origin(exc)}") from exc


def _probe(env: gym.Env, seed: int | None, env_id: str = "the env") -> tuple[np.ndarray, list[dict], list[tuple]]:
    """Goals and infos from a few random steps and resets (seeded from ``seed``), from which the
    reward range, its vectorisation and the success key are measured, and each step's
    ``(achieved_goal, desired_goal, reward)`` (:func:`_check_step_rewards`); each observation is checked
    against the sizes the env's observation space declares (a mismatch failed later, deep in a
    rollout, as a bare numpy broadcast error)."""
    def seen(obs, by: str):
        for key in ("observation", "achieved_goal", "desired_goal"):
            want, got = env.observation_space[key].shape, np.shape(obs[key])
            if int(np.prod(got)) != int(np.prod(want)):
                raise GoalEnvError(f"{env_id}: {by} gave {key!r} of shape {got}, but the env's observation_space "
                                   f"declares {want} for it: make the space match what the env returns")
        return obs

    obs, info = env.reset(seed=seed)
    seen(obs, "reset")
    goals = [obs["achieved_goal"], obs["desired_goal"]]
    act_rng = np.random.default_rng(0 if seed is None else seed)
    low, high = env.action_space.low, env.action_space.high
    infos = [info]
    stepped = []
    for _ in range(8):
        acted_on = np.asarray(obs["desired_goal"], np.float64).copy()  # the goal the step was taken for
        obs, reward, term, trunc, info = env.step(act_rng.uniform(low, high).astype(env.action_space.dtype))
        seen(obs, "step")
        goals.append(obs["achieved_goal"])
        stepped.append((np.asarray(obs["achieved_goal"], np.float64).copy(), acted_on, reward))
        infos.append(info)
        if term or trunc:
            obs = seen(env.reset(seed=None if seed is None else seed + 1)[0], "reset")
            goals.append(obs["desired_goal"])
    for k in range(3):  # more desired goals, so that unreached pairs are many
        obs = seen(env.reset(seed=None if seed is None else seed + 100 + k)[0], "reset")
        goals.append(obs["desired_goal"])
    if seed is not None:  # the same seed twice: an env that ignores it makes no run repeatable
        again = env.reset(seed=seed + 102)[0]
        if any(not np.array_equal(np.asarray(obs[k]), np.asarray(again[k])) for k in ("observation", "desired_goal")):
            import warnings

            warnings.warn(f"{shown_env(env_id)}: two resets with the same seed gave different observations, so dher's seeds do "
                          "not make its runs repeatable (nor a resumed run the one it continues): draw the env's "
                          "randomness from self.np_random, which reset(seed=...) seeds (super().reset(seed=seed))",
                          UserWarning, stacklevel=2)
    return np.array(goals, dtype=np.float64), infos, stepped


#: The env ids :func:`_check_step_rewards` has warned about in this process.
_WARNED_STEP_REWARD: set[str] = set()


def _check_step_rewards(env_id: str, reward_fn: RewardFn, stepped: list[tuple]) -> None:
    """Warn when the reward ``step`` returned differs from ``compute_reward`` of the goal the step
    achieved and the goal it was taken for (the one before the step, as dher stores a transition:
    ``r(ag_{t+1}, g_t)``).  dher learns from ``compute_reward`` alone (every relabelled transition
    needs it), so an env whose two rewards disagree (a sign flipped in one, a penalty only ``step``
    adds) trains on a reward other than the one it reports, without a word.  Eight random steps
    seldom reach a goal, so a disagreement on reached goals alone mostly goes unseen."""
    if not stepped or any(np.size(s[2]) != 1 for s in stepped):
        return  # a reward that is not one number is the env checker's concern
    ag = np.stack([s[0] for s in stepped])
    g = np.stack([s[1] for s in stepped])
    try:
        got = np.asarray([float(np.asarray(s[2]).reshape(-1)[0]) for s in stepped])
    except (TypeError, ValueError):
        return
    want = np.asarray(reward_fn(ag, g, None), np.float64).reshape(-1)
    if want.shape != got.shape:
        return
    off = np.flatnonzero(~np.isclose(got, want, rtol=1e-5, atol=1e-5))
    if len(off) and env_id not in _WARNED_STEP_REWARD:  # once per env id: a run makes its env several times
        _WARNED_STEP_REWARD.add(env_id)
        import warnings

        i = int(off[0])
        warnings.warn(f"{shown_env(env_id)}: the reward step() returned differs from compute_reward(achieved_goal, "
                      f"desired_goal) on {len(off)} of {len(got)} probed steps (e.g. step {i + 1}: step() "
                      f"{got[i]:g}, compute_reward {want[i]:g}); dher learns from compute_reward alone (hindsight "
                      "relabelling needs it), so make step() return compute_reward's value, or fold any extra "
                      "term into compute_reward", UserWarning, stacklevel=3)


def _success_key(env_id: str, success_key: str, infos: list[dict]) -> str | None:
    """The info key of the success flag: the configured one (which the env must report), or
    with ``auto`` the first of :data:`SUCCESS_KEYS` the env reports, or None."""
    seen = set().union(*(set(i) for i in infos))
    if success_key != "auto":
        if success_key not in seen:
            raise GoalEnvError(f"{env_id}: --success-key {success_key!r} is not in the env's info "
                               f"(it reports: {', '.join(sorted(seen)) or 'nothing'})")
        return success_key
    return next((k for k in SUCCESS_KEYS if k in seen), None)
