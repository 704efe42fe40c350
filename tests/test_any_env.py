"""Any Gymnasium goal env: ids outside the paper's suites, a user's own module, {0, 1} rewards,
success under another info key or none at all, the measured reward range and its clip, threads."""

import json
import math
import shutil
import textwrap

import numpy as np
import pytest

from dher.core import runio
from dher.cli import main
from dher.envs.goal import GoalEnvError, make_env, parse_reward_range, reward_range
from dher.core.runio import read_csv

TINY = ["--n-workers", "1", "--n-cycles", "2", "--n-batches", "3", "--batch-size", "16", "--hidden", "16",
        "--layers", "1", "--n-test-rollouts", "2", "--progress", "false", "--tensorboard", "false",
        "--torch-threads", "1"]


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """A module of the user's that registers two goal envs: one without a success flag, one
    with a dense reward."""
    (tmp_path / "my_goal_envs.py").write_text(textwrap.dedent('''
        import gymnasium as gym
        import numpy as np
        from dher.envs.goal import PointGoalEnv

        class Silent(PointGoalEnv):
            """Reports no success at all."""
            def reset(self, **kw):
                obs, _ = super().reset(**kw)
                return obs, {}
            def step(self, action):
                obs, r, term, trunc, _ = super().step(action)
                return obs, r, term, trunc, {}

        class Dense(PointGoalEnv):
            def compute_reward(self, achieved_goal, desired_goal, info=None):
                d = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
                return -d.astype(np.float32)

        for name, cls in (("Silent", Silent), ("Dense", Dense)):
            if f"mine/{name}-v0" not in gym.registry:
                gym.register(f"mine/{name}-v0", entry_point=cls, max_episode_steps=20)
    '''))
    monkeypatch.syspath_prepend(str(tmp_path))
    return "my_goal_envs"


def test_maze_env_is_a_goal_env_with_its_own_success_key_and_reward():
    env, spec = make_env("PointMaze_UMaze-v3", seed=0)
    env.close()
    assert spec.success_key == "success"
    assert spec.reward_range == (0.0, 1.0) and spec.sparse
    assert (spec.obs_dim, spec.goal_dim, spec.act_dim) == (4, 2, 2)


def test_maze_trains_through_the_cli_and_its_success_is_read(tmp_path):
    run = tmp_path / "maze"
    assert main(["train", "--env-id", "PointMaze_UMaze-v3", "--max-episode-steps", "30", "--epochs", "1",
                 *TINY, "--run-dir", str(run)]) == 0
    row = read_csv(run / "progress.csv")[-1]
    assert math.isfinite(row["test_success"]) and math.isfinite(row["train_success"])
    meta = json.loads((run / "run.json").read_text())
    gamma = meta["gamma"]
    assert meta["success_key"] == "success" and meta["reward_range"] == [0.0, 1.0]
    assert meta["target_clip"] == pytest.approx([0.0, 1.0 / (1.0 - gamma)])


def test_positive_rewards_are_clipped_to_their_own_range():
    from dher.online.config import TrainConfig
    from dher.online.train import Trainer

    t = Trainer(TrainConfig(env_id="dher/PointGoalPositive-v0", n_workers=1, progress=False, tensorboard=False),
                "/tmp/unused-run-dir-positive")
    assert t.agent.clip == pytest.approx((0.0, 20.0))  # T = 20: gamma 0.95, 1 / (1 - gamma) = 20
    assert t.agent.v_miss == 0.0 and t.spec.success_key == "success"
    t.close()


def test_a_zero_one_reward_env_learns(tmp_path):
    """HER on the {0, 1} point env (success in info['success']), the budget of the {-1, 0}
    learning test (about 40 s): measured 0.97 and 0.98 (seeds 0, 1) over 100 episodes, final mean Q 6.6."""
    import contextlib
    import io

    from dher.online.config import PRESETS, TrainConfig
    from dher.online.train import Trainer

    cfg = TrainConfig(**{**PRESETS["point"], "env_id": "dher/PointGoalPositive-v0", "epochs": 20, "hidden": 64,
                         "progress": False, "tensorboard": False, "torch_threads": 1})
    t = Trainer(cfg, tmp_path / "pos")
    with contextlib.redirect_stdout(io.StringIO()):
        t.train()
    success, _ = t.evaluate(100)
    t.close()
    assert success >= 0.9, success
    assert t.history[-1]["q_mean"] > 0  # values of a {0, 1} reward are positive, not clipped to 0


def test_user_module_env_without_success_logs_it_as_missing(tmp_path, user_module, capsys):
    run = tmp_path / "silent"
    assert main(["train", "--env-module", user_module, "--env-id", "mine/Silent-v0", "--epochs", "1", *TINY,
                 "--run-dir", str(run)]) == 0
    assert "final test success rate missing" in capsys.readouterr().out
    row = read_csv(run / "progress.csv")[-1]
    assert math.isnan(row["test_success"]) and math.isnan(row["train_success"])  # missing, never 0
    assert main(["evaluate", str(run), "--episodes", "2"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["success_rate"] is None  # strict JSON: null, not NaN


def test_module_colon_id_and_a_configured_success_key(tmp_path, user_module):
    env, spec = make_env(f"{user_module}:mine/Silent-v0", seed=0)
    env.close()
    assert spec.env_id == "mine/Silent-v0" and spec.success_key is None
    _, spec = make_env("dher/PointGoal-v0", seed=0, success_key="is_success")
    assert spec.success_key == "is_success"
    with pytest.raises(GoalEnvError, match="--success-key 'reached' is not in the env's info"):
        make_env("dher/PointGoal-v0", seed=0, success_key="reached")
    with pytest.raises(GoalEnvError, match="cannot import env module 'no_such_module_xyz'"):
        make_env("no_such_module_xyz:Foo-v0")


def test_an_id_of_a_missing_package_names_the_package():
    try:
        import panda_gym  # noqa: F401
        pytest.skip("panda-gym is installed here")
    except ImportError:
        pass
    with pytest.raises(GoalEnvError, match="provided by the package panda-gym, which is not installed"):
        make_env("PandaReach-v3")


def test_reward_range_by_hand():
    goals = np.array([[0.0], [1.0], [3.0]])

    def sparse(a, b, info=None):  # {0, 1}: hit within 0.5
        return (np.abs(a - b)[..., 0] <= 0.5).astype(np.float32)

    def dense(a, b, info=None):
        return -np.abs(a - b)[..., 0]

    assert reward_range("s", sparse, goals) == ((0.0, 1.0), True)
    assert reward_range("s", lambda a, b, i=None: sparse(a, b) - 1.0, goals) == ((-1.0, 0.0), True)
    (lo, hi), is_sparse = reward_range("d", dense, goals)  # pairs give -1, -3, -2: dense
    assert lo == -np.inf and hi == 0.0 and not is_sparse
    assert parse_reward_range("auto") is None and parse_reward_range("-1,0") == (-1.0, 0.0)
    for bad in ("0,0", "1,0", "a,b", "-inf,0"):
        with pytest.raises(ValueError, match="--reward-range"):
            parse_reward_range(bad)


def test_reward_outside_the_range_is_an_error_not_a_clip(tmp_path, capsys):
    code = main(["train", "--preset", "point", "--reward-range=-0.5,0", "--epochs", "1", *TINY,
                 "--run-dir", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and "outside the reward range [-0.5, 0] in use (given)" in err


def test_dense_reward_needs_a_range_for_decayed_her(tmp_path, user_module, capsys):
    # the shifted frame decays toward the never-reaching value, which a dense reward does not define
    args = ["train", "--env-module", user_module, "--env-id", "mine/Dense-v0", "--correction", "decayed",
            "--dh-frame", "shifted", "--epochs", "1", *TINY]
    assert main([*args, "--run-dir", str(tmp_path / "a")]) == 2
    assert "pass --reward-range" in capsys.readouterr().err
    assert main([*args, "--reward-range=-3,0", "--run-dir", str(tmp_path / "b")]) == 0
    assert json.loads((tmp_path / "b" / "run.json").read_text())["reward_range"] == [-3.0, 0.0]
    # the literal frame (the default) decays toward 0 and needs no range
    literal = [a for a in args if a not in ("--dh-frame", "shifted")]
    assert main([*literal, "--run-dir", str(tmp_path / "c")]) == 0


def test_auto_threads_never_oversubscribe(monkeypatch, tmp_path):
    monkeypatch.setattr(runio, "usable_cores", lambda: 2)
    monkeypatch.setenv(runio.JOBS_ENV, "2")
    assert runio.auto_threads()[0] == 1
    monkeypatch.setenv(runio.JOBS_ENV, "1")
    assert runio.auto_threads()[0] == 2
    # a comparison started beside another busy process: its lone run takes the idle core only
    monkeypatch.setenv(runio.BUSY_ENV, "1")
    assert runio.auto_threads()[0] == 1
    monkeypatch.setenv(runio.BUSY_ENV, "2")
    assert runio.auto_threads()[0] == 1  # never below 1
    monkeypatch.setenv(runio.JOBS_ENV, "2")
    assert runio.auto_threads()[0] == 1
    monkeypatch.delenv(runio.BUSY_ENV)
    monkeypatch.delenv(runio.JOBS_ENV)
    monkeypatch.setattr(runio.os, "getloadavg", lambda: (1.2, 0.0, 0.0))
    assert runio.auto_threads()[0] == 1  # one core busy elsewhere
    monkeypatch.setattr(runio.os, "getloadavg", lambda: (5.0, 0.0, 0.0))
    assert runio.auto_threads()[0] == 1
    assert runio.resolve_threads(3) == (3, "set by torch_threads")


def test_a_users_broken_module_or_env_is_one_line_naming_where(tmp_path, monkeypatch, capsys):
    """A module that fails while it is imported (an exception, a syntax error), an env whose reset
    returns a dict without a goal key, or whose step raises: one ``dher: error:`` line (exit 2) that
    names the module or env, what dher was doing and the user's file and line, not a traceback."""
    (tmp_path / "boom_mod.py").write_text('raise RuntimeError("boom in my module")\n')
    (tmp_path / "syntax_mod.py").write_text("def f(:\n    pass\n")
    (tmp_path / "broken_envs.py").write_text(textwrap.dedent('''
        import gymnasium as gym
        import numpy as np
        from dher.envs.goal import PointGoalEnv

        class NoAchieved(PointGoalEnv):
            def reset(self, **kw):
                obs, info = super().reset(**kw)
                return {"observation": obs["observation"], "desired_goal": obs["desired_goal"]}, info

        CLOSED = []

        class StepFails(PointGoalEnv):
            def step(self, action):
                raise ValueError("my env step failed")
            def close(self):
                CLOSED.append(True)
                super().close()

        class FailsLater(PointGoalEnv):
            steps = 0
            def step(self, action):
                FailsLater.steps += 1
                if FailsLater.steps > 30:  # past dher's probe: in the run's first cycle
                    raise ValueError("my env failed mid-run")
                return super().step(action)

        class WrongSize(PointGoalEnv):  # its observation has 3 numbers, its space declares 4
            def reset(self, **kw):
                obs, info = super().reset(**kw)
                return {**obs, "observation": obs["observation"][:3]}, info

        for name, cls in (("NoAchieved", NoAchieved), ("StepFails", StepFails), ("FailsLater", FailsLater),
                          ("WrongSize", WrongSize)):
            if f"broken/{name}-v0" not in gym.registry:
                gym.register(f"broken/{name}-v0", entry_point=cls, max_episode_steps=20)
    '''))
    monkeypatch.syspath_prepend(str(tmp_path))

    def error(env_id):
        code = main(["train", "--env-id", env_id, "--epochs", "1", *TINY, "--run-dir", str(tmp_path / "r")])
        lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
        assert code == 2 and len(lines) == 1 and lines[0].startswith("dher: error: "), lines
        assert not (tmp_path / "r").exists()
        return lines[0]

    line = error("boom_mod:x/Y-v0")
    assert "env module 'boom_mod' failed while it was imported: RuntimeError: boom in my module" in line
    assert line.endswith(f"(raised at {tmp_path / 'boom_mod.py'}:1)")
    assert "SyntaxError: invalid syntax" in error("syntax_mod:x/Y-v0")
    line = error("broken_envs:broken/NoAchieved-v0")
    assert "broken/NoAchieved-v0: resetting and stepping the env for a few random steps failed" in line
    assert "achieved_goal" in line
    line = error("broken_envs:broken/WrongSize-v0")
    assert ("broken/WrongSize-v0: reset gave 'observation' of shape (3,), but the env's observation_space declares "
            "(4,) for it") in line, line
    line = error("broken_envs:broken/StepFails-v0")
    assert "ValueError: my env step failed (raised at " in line and "broken_envs.py:" in line
    import broken_envs

    assert broken_envs.CLOSED  # the env that failed is closed, not left open
    # failing mid-run, before the first checkpoint: the error names the user's line, and the run's start is
    # undone, so the same command starts afresh once the env is fixed (no "already holds a run")
    line = error("broken_envs:broken/FailsLater-v0")
    assert "my env failed mid-run (raised at " in line and "broken_envs.py:" in line
    assert main(["train", "--env-id", "dher/PointGoal-v0", "--epochs", "1", *TINY, "--run-dir", str(tmp_path / "r")]) == 0
    assert (tmp_path / "r" / "checkpoint.pt").exists()
    shutil.rmtree(tmp_path / "r")
    line = error("no_such_mod_zz:x/Y-v0")  # a module not found says where modules are looked up
    assert "No module named 'no_such_mod_zz' (modules are looked up in the current folder" in line
    (tmp_path / "outer_mod_q.py").write_text("import missing_inner_q\n")  # found, but it imports what is not
    line = error("outer_mod_q:x/Y-v0")
    assert "No module named 'missing_inner_q'" in line and "looked up" not in line
    assert line.endswith(f"(raised at {tmp_path / 'outer_mod_q.py'}:1)")


def test_user_origin_names_the_users_files_only(tmp_path, monkeypatch):
    """A file in an installed package's folder is not the user's (an error raised there is placed at
    the user's call into it); a folder whose name merely starts like dher's is the user's."""
    from dher.envs.goal import user_origin

    for folder, name in ((tmp_path / "lib" / "site-packages", "thirdparty_q"), (tmp_path / "dher_envs", "mine_q")):
        folder.mkdir(parents=True)
        (folder / f"{name}.py").write_text("def fail():\n    raise ValueError('x')\n")
        monkeypatch.syspath_prepend(str(folder))
    import mine_q
    import thirdparty_q

    try:
        thirdparty_q.fail()
    except ValueError as exc:
        assert "thirdparty_q" not in user_origin(exc) and "test_any_env.py" in user_origin(exc)
    try:
        mine_q.fail()
    except ValueError as exc:
        assert user_origin(exc) == f" (raised at {tmp_path / 'dher_envs' / 'mine_q.py'}:2)"


def test_a_step_reward_that_compute_reward_does_not_give_is_warned():
    """dher learns from compute_reward alone: an env whose step() reward disagrees with it (here the
    step reward is compute_reward - 1: -1 for a miss where compute_reward gives 0 with positive=True)
    is warned at make time, with the counts and a pair of values; an env whose two agree is not."""
    import warnings

    from dher.envs.goal import PointGoalEnv

    class Off(PointGoalEnv):
        def step(self, action):
            obs, r, term, trunc, info = super().step(action)
            return obs, r - 1.0, term, trunc, info

    import gymnasium as gym

    for name, cls in (("StepOff", Off), ("StepOn", PointGoalEnv)):
        if f"test/{name}-v0" not in gym.registry:
            gym.register(f"test/{name}-v0", entry_point=cls, max_episode_steps=20, kwargs={"positive": True})
    with pytest.warns(UserWarning, match=r"step\(\) returned differs from compute_reward.* on 8 of 8 probed steps "
                                         r"\(e\.g\. step 1: step\(\) -1, compute_reward 0\)"):
        make_env("test/StepOff-v0", seed=0)[0].close()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        make_env("test/StepOn-v0", seed=0)[0].close()
        make_env("test/StepOff-v0", seed=1)[0].close()  # warned once per env id: a run makes its env often


def test_the_step_reward_is_compared_for_the_goal_the_step_was_taken_for():
    """dher stores r(ag_{t+1}, g_t), the goal before the step.  With a goal that moves every step, an
    env whose step() returns r(ag_{t+1}, g_t) agrees with it (no warning) and one returning
    r(ag_{t+1}, g_{t+1}) does not (warned); pairing with the goal after the step had it backwards."""
    import warnings

    import gymnasium as gym
    import numpy as np

    from dher.envs.goal import PointGoalEnv

    class Moving(PointGoalEnv):
        new = False

        def compute_reward(self, achieved_goal, desired_goal, info=None):  # dense: every step tells
            return -np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1).astype(np.float32)

        def step(self, action):
            obs, r, term, trunc, info = super().step(action)  # r = r(ag', g_t)
            self._goal = np.clip(self._goal + 0.1, -1.0, 1.0)
            obs = self._obs()
            return obs, float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"])) if self.new else r, \
                term, trunc, info

    class MovingNew(Moving):
        new = True

    for name, cls in (("MovingOld", Moving), ("MovingNew", MovingNew)):
        if f"test/{name}-v0" not in gym.registry:
            gym.register(f"test/{name}-v0", entry_point=cls, max_episode_steps=20)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        make_env("test/MovingOld-v0", seed=0)[0].close()
    with pytest.warns(UserWarning, match=r"step\(\) returned differs from compute_reward"):
        make_env("test/MovingNew-v0", seed=0)[0].close()
