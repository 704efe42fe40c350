"""dher.envs.lean_fetch against gymnasium-robotics 1.4.2 (``gymnasium.make(env_id)``), bit for bit.

For each of the four Fetch ids: thousands of seeded random steps over many resets (actions
partly outside [-1, 1], as float32, float64 and lists; seeded and unseeded resets; steps past the
time limit) with every observation, reward, terminated, truncated and is_success compared exactly
(``np.array_equal`` on the float64 arrays, and the types and signs of the scalars); the batched
``compute_reward``; StateIO get / set round trips on both envs; the spaces, the set-up state, the
errors.  Also the two numerical shortcuts of the lean step (goal distance and Euler angles on
Python floats) against numpy and gymnasium-robotics' own functions on random inputs.
"""

from __future__ import annotations

import contextlib
import io

import gymnasium as gym
import numpy as np
import pytest

from dher.online.diagnostic import StateIO, mc_return
from dher.envs.lean_fetch import LEAN_IDS, LeanFetchEnv, goal_distance, make_lean

with contextlib.redirect_stderr(io.StringIO()):  # gymnasium-robotics prints a notice on import
    import gymnasium_robotics
    from gymnasium_robotics.utils import rotations
gym.register_envs(gymnasium_robotics)

IDS = list(LEAN_IDS)
BLOCKED = ["FetchReach-v4", "FetchPush-v4", "FetchSlide-v4"]  # the tasks with the finger reset

_PAIRS: dict[str, tuple] = {}


def pair(env_id: str):
    """(reference, lean) envs of ``env_id``, made once per test session (every test resets them with
    a seed first, and a reset clears the whole simulator state, so tests do not depend on each other)."""
    if env_id not in _PAIRS:
        _PAIRS[env_id] = (gym.make(env_id), make_lean(env_id))
    return _PAIRS[env_id]


def assert_obs_equal(o_ref: dict, o_lean: dict, where: str) -> None:
    assert list(o_ref) == list(o_lean), where
    for k, a in o_ref.items():
        b = o_lean[k]
        assert a.dtype == b.dtype == np.float64 and a.shape == b.shape, (where, k)
        if not np.array_equal(a, b):
            bad = np.flatnonzero(a != b)
            raise AssertionError(f"{where}: {k}[{bad.tolist()}] differ: {a[bad]} vs {b[bad]} (diff {(a - b)[bad]})")


def assert_step_equal(r_ref: tuple, r_lean: tuple, where: str) -> None:
    o1, rew1, term1, trunc1, info1 = r_ref
    o2, rew2, term2, trunc2, info2 = r_lean
    assert_obs_equal(o1, o2, where)
    assert type(rew1) is type(rew2) is np.float32, where
    assert rew1 == rew2 and np.signbit(rew1) == np.signbit(rew2), (where, rew1, rew2)
    assert term1 is term2 is False, where
    assert trunc1 == trunc2 and type(trunc1) is type(trunc2) is bool, (where, trunc1, trunc2)
    assert list(info1) == list(info2) == ["is_success"], where
    s1, s2 = info1["is_success"], info2["is_success"]
    assert type(s1) is type(s2) is np.float32 and s1 == s2, (where, s1, s2)


def random_action(rng: np.random.Generator, t: int):
    """Actions of every kind the reference accepts: mostly in [-2, 2] (so about half of the
    components are clipped), some exactly at the bounds or 0, as float32, float64 or a list."""
    a = rng.uniform(-2.0, 2.0, size=4)
    if t % 11 == 3:
        a = rng.choice([-1.0, 0.0, 1.0, -5.0, 5.0], size=4)
    kind = t % 3
    if kind == 0:
        return a.astype(np.float32)
    if kind == 1:
        return a
    return [float(x) for x in a]


def run_compared(ref, lean, rng: np.random.Generator, episodes: int, where: str, steps: int = 50) -> int:
    """``episodes`` episodes on both envs with the same seeds and actions; returns the step count."""
    n = 0
    for ep in range(episodes):
        if ep % 5 == 4:  # unseeded: both go on with the stream of their last seed
            o1, i1 = ref.reset()
            o2, i2 = lean.reset()
        else:
            seed = int(rng.integers(2**31 - 1))
            o1, i1 = ref.reset(seed=seed)
            o2, i2 = lean.reset(seed=seed)
        assert i1 == i2 == {}
        assert_obs_equal(o1, o2, f"{where} reset {ep}")
        length = steps + 10 if ep == 1 else steps  # once past the time limit: truncated stays True
        for t in range(length):
            a = random_action(rng, t)
            assert_step_equal(ref.step(a), lean.step(a), f"{where} episode {ep} step {t}")
            n += 1
    return n


@pytest.mark.parametrize("env_id", IDS)
def test_steps_bit_identical(env_id):
    ref, lean = pair(env_id)
    rng = np.random.default_rng(IDS.index(env_id))
    n = run_compared(ref, lean, rng, episodes=50, where=env_id)
    assert n >= 2500


@pytest.mark.parametrize("env_id", BLOCKED)
def test_kinematics_only_forward_bit_identical(env_id):
    ref = pair(env_id)[0]
    lean = make_lean(env_id, full_forward=False)
    n = run_compared(ref, lean, np.random.default_rng(100 + IDS.index(env_id)), episodes=8, where=f"{env_id} kin")
    assert n >= 400


def test_time_limit_and_truncation():
    ref, lean = pair("FetchReach-v4")
    short = make_lean("FetchReach-v4", max_episode_steps=3)
    short.reset(seed=0)
    assert [short.step(np.zeros(4))[3] for _ in range(4)] == [False, False, True, True]
    ref.reset(seed=1)
    lean.reset(seed=1)
    flags = [(ref.step(np.zeros(4))[3], lean.step(np.zeros(4))[3]) for _ in range(52)]
    assert [f[0] for f in flags] == [f[1] for f in flags] == [False] * 49 + [True] * 3
    assert lean.spec.max_episode_steps == ref.spec.max_episode_steps == 50
    assert lean.unwrapped is lean


@pytest.mark.parametrize("env_id", IDS)
def test_compute_reward_batches(env_id):
    ref, lean = pair(env_id)
    rng = np.random.default_rng(7)
    g = rng.uniform(0.5, 1.5, size=(4000, 3))
    ag = g + rng.normal(scale=0.04, size=g.shape)  # distances around the 0.05 threshold
    ag[:10] = g[:10]  # exact hits
    ag[10:20] = g[10:20] + np.array([0.05, 0.0, 0.0])  # at the threshold, up to rounding
    for a, b in [(ag, g), (ag.reshape(40, 100, 3), g.reshape(40, 100, 3)), (ag[0], g[0]), (ag[30], g[30])]:
        r1 = ref.unwrapped.compute_reward(a, b, None)
        r2 = lean.compute_reward(a, b, None)
        assert r1.dtype == r2.dtype == np.float32 and r1.shape == r2.shape
        assert np.array_equal(r1, r2) and np.array_equal(np.signbit(r1), np.signbit(r2))
    r = lean.compute_reward(ag, g, {})
    assert set(np.unique(r)) == {-1.0, 0.0}


@pytest.mark.parametrize("env_id", IDS)
def test_state_io_round_trip(env_id):
    ref, lean = pair(env_id)
    rng = np.random.default_rng(11)
    acts = rng.uniform(-1.5, 1.5, size=(30, 4))
    ref.reset(seed=5)
    lean.reset(seed=5)
    io_ref, io_lean = StateIO(ref), StateIO(lean)
    assert io_ref.size == io_lean.size
    assert np.array_equal(io_ref.get(), io_lean.get())
    saved = None
    for t in range(20):
        assert_step_equal(ref.step(acts[t]), lean.step(acts[t]), f"{env_id} step {t}")
        s1, s2 = io_ref.get(), io_lean.get()
        assert np.array_equal(s1, s2), f"{env_id}: states differ after step {t}"
        if t == 9:
            saved = s2
    # the lean env's state restored into both envs (and the reference's, which is the same array)
    o1, o2 = io_ref.set(saved), io_lean.set(saved)
    assert_obs_equal(o1, o2, f"{env_id} set")
    assert np.array_equal(io_ref.get(), saved) and np.array_equal(io_lean.get(), saved)
    assert np.array_equal(lean.goal, ref.unwrapped.goal)
    for t in range(20, 30):  # the diagnostic steps the unwrapped env
        r1, r2 = io_ref.step(acts[t]), io_lean.step(acts[t])
        assert_obs_equal(r1[0], r2[0], f"{env_id} restored step {t}")
        assert r1[1] == r2[1] and r1[4] == r2[4]
    # the diagnostic's Monte-Carlo return from a restored state
    goal = saved[-3:]
    policy = lambda o, g: np.clip(10.0 * (g - o[:, :3]), -1.0, 1.0)[:, [0, 1, 2, 2]]
    reward_fn = lean.compute_reward
    rets = [mc_return(x, saved, acts[0], goal, policy, reward_fn, 0.98, 15) for x in (io_ref, io_lean)]
    assert rets[0] == rets[1]


@pytest.mark.parametrize("env_id", IDS)
def test_spaces_setup_and_errors(env_id):
    ref, lean = pair(env_id)
    u = ref.unwrapped
    assert lean.observation_space == ref.observation_space
    assert list(lean.observation_space.spaces) == list(ref.observation_space.spaces)
    assert lean.action_space == ref.action_space
    assert lean.dt == u.dt and lean.n_substeps == u.n_substeps and lean.distance_threshold == u.distance_threshold
    assert lean.fullpath == u.fullpath
    for name in ("initial_qpos", "initial_qvel", "initial_gripper_xpos"):
        assert np.array_equal(getattr(lean, name), getattr(u, name)), name
    assert lean.initial_time == u.initial_time
    if lean.has_object:
        assert lean.height_offset == u.height_offset
    assert np.array_equal(lean.model.eq_data, u.model.eq_data)
    fresh = LeanFetchEnv(env_id)
    with pytest.raises(gym.error.ResetNeeded):
        fresh.step(np.zeros(4))
    fresh.reset(seed=0)
    ref.reset(seed=0)
    for bad in (np.zeros(3), np.zeros((1, 4)), 0.5, [0.1] * 5):
        for env in (ref, fresh):
            with pytest.raises(ValueError):
                env.step(bad)
    o_a = fresh.step(np.zeros(4))[0]
    o_b = fresh.step(np.zeros(4))[0]
    assert not any(np.shares_memory(o_a[k], o_b[k]) for k in o_a), "observations must be fresh arrays"


def test_unsupported_id():
    for bad in ("FetchPushDense-v4", "FetchPush-v1", "CartPole-v1"):
        with pytest.raises(ValueError, match="supported: FetchReach-v4, FetchPush-v4, FetchSlide-v4, "
                                             "FetchPickAndPlace-v4"):
            make_lean(bad)
    with pytest.raises(ValueError, match="supported"):
        LeanFetchEnv("HandReach-v3")


def test_goal_distance_rounds_like_numpy():
    rng = np.random.default_rng(3)
    a = rng.uniform(0.0, 2.0, size=(20000, 3))
    b = a + rng.normal(scale=rng.choice([1e-3, 0.05, 1.0], size=(20000, 1)), size=a.shape)
    expected = np.linalg.norm(a - b, axis=-1)
    got = np.array([goal_distance(x, y) for x, y in zip(a, b)])
    assert np.array_equal(got, expected)


def test_euler_angles_match_reference():
    """The object's Euler angles on random rotations (and at gimbal lock) against gymnasium-robotics'
    mat2euler, by writing rotation matrices into the object site of a lean env."""
    env = make_lean("FetchPush-v4")
    env.reset(seed=0)
    rng = np.random.default_rng(4)
    q = rng.normal(size=(3000, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    mats = rotations.quat2mat(q)
    lock = rotations.euler2mat(np.array([[0.3, np.pi / 2, -0.2], [-1.0, -np.pi / 2, 2.0], [0.0, np.pi / 2, 0.0]]))
    mats = np.concatenate([mats, lock, rotations.euler2mat(rng.uniform(-np.pi, np.pi, size=(1000, 3)))])
    xmat = env.data.site_xmat[env._obj_sid]
    saved = xmat.copy()
    try:
        for mat in mats:
            xmat[:] = mat.ravel()
            env._euler()
            assert np.array_equal(env._buf[11:14], rotations.mat2euler(mat)), mat
    finally:
        xmat[:] = saved
