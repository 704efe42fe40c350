"""make_env on the paper's envs, the built-in point env, and clear errors for bad input."""

import gymnasium as gym
import numpy as np
import pytest

from dher.envs.goal import POINT_ENV_ID, GoalEnvError, PointGoalEnv, _check_vectorised, _env_reward_fn, make_env
from dher.replay.her import HindsightSampler
from dher.online.rollout import run_episodes
from dher.replay.buffer import EpisodeBuffer


class ScalarRewardEnv(PointGoalEnv):
    """compute_reward that only handles one goal pair at a time."""

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        return -float(np.linalg.norm(np.asarray(achieved_goal) - desired_goal) > 0.1)


class RowMixingEnv(PointGoalEnv):
    """A batched compute_reward with the wrong axis: returns the right shape, wrong values."""

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        a, b = np.asarray(achieved_goal), np.asarray(desired_goal)
        if a.ndim == 1:
            return super().compute_reward(a, b)
        return -(np.linalg.norm(a - b[::-1], axis=-1) > 0.1).astype(np.float32)


gym.register("test/ScalarReward-v0", entry_point=ScalarRewardEnv, max_episode_steps=5)
gym.register("test/RowMixing-v0", entry_point=RowMixingEnv, max_episode_steps=5)
gym.register("test/NoLimit-v0", entry_point=PointGoalEnv)


def test_point_env_spec_and_reward():
    env, spec = make_env(POINT_ENV_ID, seed=0)
    assert (spec.obs_dim, spec.goal_dim, spec.act_dim, spec.horizon, spec.max_u) == (4, 2, 2, 20, 1.0)
    r = spec.reward_fn(np.array([[0.0, 0.0], [0.0, 0.0]]), np.array([[0.1, 0.0], [0.2, 0.0]]), None)
    np.testing.assert_array_equal(r, [0.0, -1.0])
    assert r.dtype == np.float32


def test_unknown_env_id_suggests():
    with pytest.raises(GoalEnvError, match="unknown env id 'FetchPsh-v4'.*FetchPush-v4"):
        make_env("FetchPsh-v4")
    # no env dher would refuse as not a goal env (Gymnasium's locomotion, and its old versions) is suggested
    for typo in ("Hoper-v5", "Nope-v0"):
        with pytest.raises(GoalEnvError) as err:
            make_env(typo)
        assert "Hopper" not in str(err.value) and "did you mean" not in str(err.value)
    with pytest.raises(GoalEnvError, match="; did you mean parking-v0"):
        make_env("parkin-v0")



def test_an_id_of_an_unregistered_namespace_names_the_module_not_other_envs():
    """An id in a namespace nothing registered here (a user's own, whose module was not imported) is
    told to name that module, never offered other namespaces' ids (HandReach for mine/Reach1D)."""
    from dher.envs.goal import GoalEnvError, make_env

    # a namespace no other test registers ('mine' is registered by tests that run in the same process)
    with pytest.raises(GoalEnvError, match=r"^unknown env id 'nobodys/Reach1D-v0': no env of the namespace 'nobodys' "
                                           r"is registered in this process \(name the module that registers it"):
        make_env("nobodys/Reach1D-v0")
    with pytest.raises(GoalEnvError, match="did you mean dher/PointGoal-v0"):
        make_env("dher/PointGol-v0")


def test_non_goal_env():
    with pytest.raises(GoalEnvError, match="not a goal env"):
        make_env("CartPole-v1")


def test_scalar_reward_rejected():
    with pytest.raises(GoalEnvError, match="not vectorised"):
        make_env("test/ScalarReward-v0")


def test_wrong_vectorisation_rejected():
    with pytest.raises(GoalEnvError, match="differs from row-by-row"):
        make_env("test/RowMixing-v0")


def test_no_time_limit():
    with pytest.raises(GoalEnvError, match="no time limit"):
        make_env("test/NoLimit-v0")
    _, spec = make_env("test/NoLimit-v0", max_episode_steps=7)
    assert spec.horizon == 7


PAPER_ENVS = [
    ("FetchReach-v4", 10, 3, 4, 50),
    ("FetchPush-v4", 25, 3, 4, 50),
    ("FetchSlide-v4", 25, 3, 4, 50),
    ("FetchPickAndPlace-v4", 25, 3, 4, 50),
    ("HandManipulateBlockRotateXYZ-v1", 61, 7, 20, 100),
    ("HandManipulateEggRotate-v1", 61, 7, 20, 100),
    ("HandManipulatePenRotate-v1", 61, 7, 20, 100),
    ("parking-v0", 6, 6, 2, 100),
]


@pytest.mark.parametrize("env_id,od,gd,ad,horizon", PAPER_ENVS)
def test_paper_envs(env_id, od, gd, ad, horizon):
    env, spec = make_env(env_id, seed=1)
    assert (spec.obs_dim, spec.goal_dim, spec.act_dim, spec.horizon) == (od, gd, ad, horizon)
    # the sampler's recomputed reward equals the env's own reward, row by row
    rng = np.random.default_rng(0)
    eps, _ = run_episodes([env], min(horizon, 10), lambda o, g: rng.uniform(-1, 1, (len(o), ad)), rng, (od, gd, ad))
    buf = EpisodeBuffer(horizon * 2, min(horizon, 10), od, gd, ad)
    buf.add(eps)
    b = HindsightSampler(spec.reward_fn, "future", k=4).sample(buf, 64, rng)
    own = np.array([float(env.unwrapped.compute_reward(b.next_ag[i], b.g[i], {})) for i in range(64)])
    np.testing.assert_allclose(b.reward, own, atol=1e-6)
    env.close()


def test_upstream_pen_reward_is_not_vectorised():
    """gymnasium-robotics' Pen compute_reward mixes rows on batches; make_env uses a fixed one."""
    env, spec = make_env("HandManipulatePenRotate-v1", seed=0)
    o, _ = env.reset(seed=0)
    goals = [o["desired_goal"]]
    rng = np.random.default_rng(0)
    for _ in range(8):
        goals.append(env.step(rng.uniform(-1, 1, 20).astype(np.float32))[0]["achieved_goal"])
    goals = np.array(goals, dtype=np.float64)
    with pytest.raises(GoalEnvError, match="not correctly vectorised|differs"):
        _check_vectorised("pen", _env_reward_fn(env.unwrapped), goals, np.random.default_rng(0))
    _check_vectorised("pen", spec.reward_fn, goals, np.random.default_rng(0))


def test_an_env_without_a_time_limit_is_asked_for_one_only_if_it_is_a_goal_env():
    """No time limit: a goal env is asked for one; an env that is no goal env says that first (it was
    asked for a time limit, and once given one, told it can never serve)."""
    import gymnasium as gym
    import pytest

    from dher.envs.goal import GoalEnvError, make_env

    gym.register("dhertest/PointNoLimit-v0", entry_point="dher.envs.goal:PointGoalEnv")
    gym.register("dhertest/PendulumNoLimit-v0", entry_point="gymnasium.envs.classic_control:PendulumEnv")
    try:
        with pytest.raises(GoalEnvError, match="PointNoLimit-v0 has no time limit: pass max_episode_steps=T$"):
            make_env("dhertest/PointNoLimit-v0")
        env, spec = make_env("dhertest/PointNoLimit-v0", max_episode_steps=7)
        assert spec.horizon == 7
        env.close()
        with pytest.raises(GoalEnvError, match="PendulumNoLimit-v0 is not a goal env"):
            make_env("dhertest/PendulumNoLimit-v0")
    finally:
        gym.registry.pop("dhertest/PointNoLimit-v0", None)
        gym.registry.pop("dhertest/PendulumNoLimit-v0", None)
