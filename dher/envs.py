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

import difflib
from dataclasses import dataclass
from typing import Any, Callable

import gymnasium as gym
import numpy as np

RewardFn = Callable[[np.ndarray, np.ndarray, Any], np.ndarray]

#: Horizons used when the env's spec has none (highway-env's parking counts time in seconds).
DEFAULT_HORIZON = {"parking-v0": 100}

POINT_ENV_ID = "dher/PointGoal-v0"


class GoalEnvError(ValueError):
    """An env cannot be used for goal-conditioned learning; the message says why."""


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
    """

    env_id: str
    obs_dim: int
    goal_dim: int
    act_dim: int
    max_u: float
    horizon: int
    reward_fn: RewardFn


# --------------------------------------------------------------------------- point env
class PointGoalEnv(gym.Env):
    """A point in the square [-1, 1]^2 that must reach a goal; sparse {-1, 0} reward.

    Observation: position (2) and velocity (2); achieved goal: position; the action (2, in
    [-1, 1]) is a velocity command, the point moves by ``step_size * action``.  Success when
    the position is within ``distance_threshold`` of the goal.  Episodes end only by the time
    limit (20 steps), as in the Fetch tasks.
    """

    metadata = {"render_modes": []}

    def __init__(self, step_size: float = 0.2, distance_threshold: float = 0.15):
        self.step_size = step_size
        self.distance_threshold = distance_threshold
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
        # written as "not within", so that a NaN position is a failure, never a success
        return -(~(d <= self.distance_threshold)).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._pos = self.np_random.uniform(-1.0, 1.0, size=2)
        self._vel = np.zeros(2)
        self._goal = self.np_random.uniform(-1.0, 1.0, size=2)
        return self._obs(), {"is_success": 0.0}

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
        return obs, reward, False, False, {"is_success": float(reward == 0.0)}


if POINT_ENV_ID not in gym.registry:
    gym.register(POINT_ENV_ID, entry_point=PointGoalEnv, max_episode_steps=20)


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
def _register_optional_suites(env_id: str) -> None:
    """Import the packages that register the paper's envs, only when needed."""
    if env_id in gym.registry:
        return
    if env_id.startswith(("Fetch", "Hand")):
        import contextlib
        import io

        # its import prints a notice about the Adroit envs to stderr, which dher does not use
        with contextlib.redirect_stderr(io.StringIO()):
            import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
    elif env_id.startswith(("parking", "highway", "intersection", "racetrack")):
        import highway_env

        gym.register_envs(highway_env)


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
    env_id: str, seed: int | None = None, max_episode_steps: int | None = None
) -> tuple[gym.Env, GoalEnvSpec]:
    """Build a goal env and describe it.

    Raises :class:`GoalEnvError` for an unknown id (with close matches), an env without the
    three goal keys, a non-box action space, or a reward function that is not vectorised.
    """
    _register_optional_suites(env_id)
    if env_id not in gym.registry:
        close = difflib.get_close_matches(env_id, list(gym.registry), n=3, cutoff=0.6)
        hint = f" Did you mean {', '.join(close)}?" if close else ""
        raise GoalEnvError(f"unknown env id {env_id!r}.{hint}")
    horizon = max_episode_steps or gym.spec(env_id).max_episode_steps
    horizon = horizon or DEFAULT_HORIZON.get(env_id)
    if horizon is None:
        raise GoalEnvError(f"{env_id} has no time limit: pass max_episode_steps")
    kwargs = {} if gym.spec(env_id).max_episode_steps == horizon else {"max_episode_steps": horizon}
    env = gym.make(env_id, **kwargs)
    space = env.observation_space
    keys = {"observation", "achieved_goal", "desired_goal"}
    if not isinstance(space, gym.spaces.Dict) or not keys <= set(space.spaces):
        env.close()
        raise GoalEnvError(
            f"{env_id} is not a goal env: its observation must be a dict with keys "
            f"{sorted(keys)}, got {space}"
        )
    if not isinstance(env.action_space, gym.spaces.Box):
        env.close()
        raise GoalEnvError(f"{env_id}: dher needs a continuous (Box) action space")
    unwrapped = env.unwrapped
    if not callable(getattr(unwrapped, "compute_reward", None)):
        env.close()
        raise GoalEnvError(f"{env_id} has no compute_reward(achieved_goal, desired_goal, info)")
    if env_id.startswith("HandManipulate"):
        reward_fn = hand_reward_fn(unwrapped)
    else:
        reward_fn = _env_reward_fn(unwrapped)

    obs, _ = env.reset(seed=seed)
    goals = [obs["achieved_goal"], obs["desired_goal"]]
    act_rng = np.random.default_rng(0 if seed is None else seed)
    low, high = env.action_space.low, env.action_space.high
    for _ in range(8):
        obs, *_ = env.step(act_rng.uniform(low, high).astype(env.action_space.dtype))
        goals.append(obs["achieved_goal"])
    goal_arr = np.array(goals, dtype=np.float64)
    _check_vectorised(env_id, reward_fn, goal_arr, np.random.default_rng(0))
    env.reset(seed=seed)
    high = env.action_space.high
    if not np.allclose(high, -env.action_space.low) or not np.allclose(high, high.flat[0]):
        env.close()
        raise GoalEnvError(f"{env_id}: dher needs a symmetric action box with one bound")
    spec = GoalEnvSpec(
        env_id=env_id,
        obs_dim=int(np.prod(space["observation"].shape)),
        goal_dim=int(np.prod(space["desired_goal"].shape)),
        act_dim=int(np.prod(env.action_space.shape)),
        max_u=float(high.flat[0]),
        horizon=int(horizon),
        reward_fn=reward_fn,
    )
    return env, spec
