"""What a new user hits (issue 26): asymmetric action boxes, an env module in the current folder
with the console script, an env without a time limit, integer epoch ticks."""

import contextlib
import io
import os
import shutil
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest

from dher.online.config import PRESETS, TrainConfig
from dher.envs.goal import GoalEnvError, PointGoalEnv, make_env
from dher.online.train import Trainer

ASYM = textwrap.dedent("""
    import gymnasium as gym
    import numpy as np
    from dher.envs.goal import PointGoalEnv

    class AsymPoint(PointGoalEnv):
        '''The point env with actions in [0, 1] (velocity 2a - 1): the box an SB3 user may bring.'''
        def __init__(self, **kw):
            super().__init__(**kw)
            self.action_space = gym.spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
            self.seen = []

        def step(self, action):
            self.seen.append(np.asarray(action, float).copy())
            return super().step(2.0 * np.asarray(action) - 1.0)

    class NoLimit(PointGoalEnv):
        pass

    gym.register("asym/Point-v0", entry_point=AsymPoint, max_episode_steps=20)
    gym.register("asym/NoLimit-v0", entry_point=NoLimit)
""")


@pytest.fixture
def asym_module(tmp_path, monkeypatch):
    (tmp_path / "asym_envs.py").write_text(ASYM)
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def test_an_asymmetric_action_box_is_rescaled_and_learnt(asym_module, tmp_path):
    env, spec = make_env("asym/Point-v0", seed=0, env_module="asym_envs")
    assert spec.max_u == 1.0 and np.allclose(env.action_space.low, -1) and np.allclose(env.action_space.high, 1)
    env.reset(seed=0)
    env.step(np.array([-1.0, 1.0], np.float32))
    assert np.allclose(env.unwrapped.seen[-1], [0.0, 1.0])  # the actor's [-1, 1] lands on the env's [0, 1]
    env.close()
    cfg = TrainConfig(**{**PRESETS["point"], "env_id": "asym/Point-v0", "env_module": "asym_envs", "epochs": 20,
                         "hidden": 64, "progress": False, "tensorboard": False, "torch_threads": 1})
    t = Trainer(cfg, tmp_path / "run")
    with contextlib.redirect_stdout(io.StringIO()):
        t.train()
    success, _ = t.evaluate(100)
    t.close()
    assert success >= 0.9, success  # as HER on the symmetric point env (tests/test_learning.py)


def test_an_env_without_a_time_limit_names_the_flag(asym_module):
    """The flag on the command line, the keyword in Python (each alone: a flag quoted in the Python
    message was rewritten into a keyword by the message's own keyword naming)."""
    from dher.core.fields import CLI_CALLER

    with pytest.raises(GoalEnvError, match=r"has no time limit: pass max_episode_steps=T$"):
        make_env("asym/NoLimit-v0", env_module="asym_envs")
    token = CLI_CALLER.set(True)
    try:
        with pytest.raises(GoalEnvError, match="has no time limit: pass --max-episode-steps T$"):
            make_env("asym/NoLimit-v0", env_module="asym_envs")
    finally:
        CLI_CALLER.reset(token)


def test_the_console_script_finds_an_env_module_in_the_current_folder(tmp_path):
    (tmp_path / "myenv.py").write_text(ASYM)
    script = shutil.which("dher", path=os.path.dirname(sys.executable))
    assert script, "the dher console script is installed beside the interpreter"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([script, "train", "--env-module", "myenv", "--env-id", "asym/Point-v0", "--epochs", "1",
                          "--n-cycles", "1", "--n-workers", "1", "--n-batches", "1", "--batch-size", "8",
                          "--hidden", "8", "--n-test-rollouts", "1", "--progress", "false", "--tensorboard",
                          "false", "--run-dir", str(tmp_path / "run")], cwd=tmp_path, env=env,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "run" / "progress.csv").exists()


def test_curve_ticks_are_whole_epochs(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.figure

    from dher.core import runio

    seen = []
    real = matplotlib.figure.Figure.savefig

    def grab(fig, *a, **k):
        seen.extend(t for ax in fig.axes for t in ax.get_xticks())
        return real(fig, *a, **k)

    matplotlib.figure.Figure.savefig = grab
    try:
        rows = [{"epoch": e, "test_success": 0.1 * e, "train_success": 0.0, "q_mean": -1.0} for e in (1, 2, 3)]
        runio.plot_curve(tmp_path / "c.png", rows, "t")
    finally:
        matplotlib.figure.Figure.savefig = real
    assert seen and all(float(t).is_integer() for t in seen), seen


TINY = dict(n_workers=1, n_cycles=2, n_batches=3, batch_size=16, hidden=16, layers=1, n_test_rollouts=2,
            progress=False, tensorboard=False, torch_threads=1)


def _run(path, **kw):
    t = Trainer(TrainConfig(**{**TINY, **kw}), path)
    with contextlib.redirect_stdout(io.StringIO()):
        t.train()
    t.close()
    return path


def test_plots_never_put_runs_of_two_envs_or_two_settings_on_one_line(tmp_path):
    from dher.plots import curves, table

    a = _run(tmp_path / "a", env_id="dher/PointGoal-v0", epochs=1)
    b = _run(tmp_path / "b", env_id="dher/PointGoalPositive-v0", epochs=1)
    text = table([a, b], tmp_path / "t.md")
    assert "dher/PointGoal-v0: DDPG + HER" in text and "dher/PointGoalPositive-v0: DDPG + HER" in text
    c = _run(tmp_path / "c", env_id="dher/PointGoal-v0", epochs=1, lr_actor=3e-4)
    with pytest.raises(ValueError, match="differ in lr_actor"):
        curves([a, c], tmp_path / "c.png")


def test_dher_plots_is_a_subcommand(tmp_path, capsys):
    from dher.cli import main

    a = _run(tmp_path / "a", env_id="dher/PointGoal-v0", epochs=1)
    assert main(["plots", "table", str(a), "--out", str(tmp_path / "t.md")]) == 0
    assert "DDPG + HER" in (tmp_path / "t.md").read_text()
    assert main(["plots", "table", str(tmp_path / "nope"), "--out", str(tmp_path / "t.md")]) == 2
    # a folder for --out that is not there yet is made (as train and compare make theirs), once the runs are read
    assert main(["plots", "curves", str(a), "--key", "q_mean", "--out", str(tmp_path / "figs" / "new" / "q.png")]) == 0
    assert (tmp_path / "figs" / "new" / "q.png").exists()
    assert main(["plots", "table", str(tmp_path / "nope"), "--out", str(tmp_path / "none" / "t.md")]) == 2
    assert not (tmp_path / "none").exists()


def _offline_run(tmp_path, **kw):
    from dher.offline.generate import point_dataset
    from dher.offline.train import OfflineConfig, OfflineTrainer

    data = tmp_path / "point.hdf5"
    if not data.exists():  # made once for the runs of one test
        point_dataset(data, episodes=20, seed=0)
    cfg = OfflineConfig(**{"dataset": str(data), "algo": "bc", "steps": 4, "eval_every": 2, "eval_episodes": 1,
                           "final_episodes": 1, "pi_hidden": 8, "progress": False, "tensorboard": False,
                           "torch_threads": 1, **kw})
    tr = OfflineTrainer(cfg)
    tr.train(log=lambda *_: None)
    tr.close()
    return tr.run_dir


def test_dher_evaluate_scores_an_offline_run(tmp_path, capsys):
    import json

    from dher.cli import main

    run = _offline_run(tmp_path, run_dir=str(tmp_path / "off"))
    capsys.readouterr()
    assert main(["evaluate", str(run), "--episodes", "3"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["offline"] is True and res["episodes"] == 3 and "return_mean" in res


def test_offline_success_reads_the_envs_success_key(tmp_path):
    """The positive point env reports info['success'] (as gymnasium-robotics' mazes do): offline
    evaluation reads it as online training does, instead of logging null."""
    from dher.offline.generate import rollout_trajectories
    from dher.offline.datasets import trajectories_to_d4rl, write_d4rl
    from dher.offline.train import OfflineConfig, OfflineTrainer, make_offline_env

    env = make_offline_env("dher/PointGoalPositive-v0")
    trajs = rollout_trajectories(env, lambda o, rng: rng.uniform(-1, 1, 2).astype(np.float32), 5, seed=0)
    env.close()
    write_d4rl(tmp_path / "pos.hdf5", trajectories_to_d4rl(trajs), {"env_id": "dher/PointGoalPositive-v0"})
    cfg = OfflineConfig(dataset=str(tmp_path / "pos.hdf5"), algo="bc", steps=2, eval_every=2, eval_episodes=2,
                        final_episodes=2, pi_hidden=8, progress=False, tensorboard=False, torch_threads=1,
                        run_dir=str(tmp_path / "off"))
    tr = OfflineTrainer(cfg)
    res = tr.evaluate(2)
    tr.close()
    assert res["success"] == res["success"] and 0.0 <= res["success"] <= 1.0  # a number, not NaN


def test_the_default_offline_run_folder_is_new_each_time(tmp_path, monkeypatch):
    import time as _time

    monkeypatch.chdir(tmp_path)
    first = _offline_run(tmp_path)
    _time.sleep(1.1)
    second = _offline_run(tmp_path)
    assert first != second and first.parent == second.parent == type(first)("runs/offline")


def test_offline_says_what_it_runs_in_all_and_refuses_a_warm_start_beyond_its_steps(tmp_path, capsys):
    from dher.cli import main
    from dher.offline.generate import point_dataset
    from dher.offline.train import OfflineConfig

    data = point_dataset(tmp_path / "point.hdf5", episodes=20, seed=0)
    cfg = OfflineConfig(dataset=str(data), algo="brac", steps=200, bc_steps=300_000, warm_start=100)
    assert cfg.plan() == ("300,000 steps of behaviour cloning, then 200 steps of brac (the Q term enters the policy "
                          "loss after 100 of them): 300,200 gradient steps in all")
    assert OfflineConfig(dataset="x", algo="bc", steps=200).plan() == "200 steps of bc"
    assert main(["offline", "--dataset", str(data), "--algo", "brac", "--steps", "200",
                 "--run-dir", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "--warm-start 20000 leaves no step of --steps 200" in err and not (tmp_path / "r").exists()
    assert main(["offline", "--dataset", str(data), "--algo", "brac", "--steps", "4", "--bc-steps", "2",
                 "--warm-start", "2", "--eval-every", "2", "--eval-episodes", "1", "--final-episodes", "1",
                 "--progress", "false", "--tensorboard", "false", "--run-dir", str(tmp_path / "ok")]) == 0
    assert "plan: 2 steps of behaviour cloning, then 4 steps of brac" in capsys.readouterr().out


def test_generate_writes_minari_folders_that_train_and_that_minari_opens(tmp_path, capsys, monkeypatch):
    import json

    from dher.cli import main

    assert main(["generate", "--env", "point", "--format", "minari", "--out-dir", str(tmp_path / "ds")]) == 0
    folder = tmp_path / "ds" / "point" / "point-mixed"
    assert json.loads(capsys.readouterr().out)["mixed"] == str(folder)
    before = (folder / "data" / "main_data.hdf5").read_bytes()
    for fmt in ("minari", "d4rl"):  # an existing point dataset is replaced only with --overwrite
        if fmt == "d4rl":
            assert main(["generate", "--env", "point", "--out-dir", str(tmp_path / "ds")]) == 0
            capsys.readouterr()
        assert main(["generate", "--env", "point", "--format", fmt, "--seed", "3", "--out-dir",
                     str(tmp_path / "ds")]) == 2
        assert "exists: pass --overwrite to replace it" in capsys.readouterr().err
    assert (folder / "data" / "main_data.hdf5").read_bytes() == before
    assert main(["generate", "--env", "point", "--format", "minari", "--seed", "3", "--overwrite",
                 "--out-dir", str(tmp_path / "ds")]) == 0
    capsys.readouterr()
    assert (folder / "data" / "main_data.hdf5").read_bytes() != before
    assert (folder / "data" / "main_data.hdf5").exists() and (folder / "data" / "metadata.json").exists()
    meta = json.loads((folder / "data" / "metadata.json").read_text())
    assert json.loads(meta["observation_space"])["type"] == "Dict"  # what dher/PointGoal-v0 really returns
    minari = pytest.importorskip("minari")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "ds" / "point"))
    ds = minari.load_dataset("point-mixed")
    assert ds.total_episodes == 200
    assert main(["offline", "--dataset", str(folder), "--algo", "bc", "--steps", "2", "--eval-every", "2",
                 "--eval-episodes", "1", "--final-episodes", "1", "--progress", "false", "--tensorboard", "false",
                 "--run-dir", str(tmp_path / "run")]) == 0


def test_progress_false_is_silent_in_python_and_a_line_per_epoch_on_the_cli(tmp_path, capsys):
    from dher.cli import main

    t = Trainer(TrainConfig(**{**TINY, "env_id": "dher/PointGoal-v0", "epochs": 2}), tmp_path / "a")
    t.train()
    t.close()
    assert capsys.readouterr().out == ""
    argv = ["train", "--env-id", "dher/PointGoal-v0", "--epochs", "2", "--run-dir", str(tmp_path / "b"),
            *[x for k, v in TINY.items() for x in ("--" + k.replace("_", "-"), str(v))]]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "epoch 1/2 test_success=" in out and "epoch 2/2 test_success=" in out


def test_plots_read_offline_runs(tmp_path):
    from dher.plots import curves, table

    a = _offline_run(tmp_path, run_dir=str(tmp_path / "a"), seed=0)
    b = _offline_run(tmp_path, run_dir=str(tmp_path / "b"), seed=1)
    text = table([a, b], tmp_path / "t.md")
    assert "| BC | 2 | 4 | " in text and "score_local_ref" in text  # the point dataset's own local references
    curves([a, b], tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 1000


@pytest.fixture(scope="module")
def point_goals(tmp_path_factory):
    from dher.offline.generate import point_goal_dataset

    return point_goal_dataset(tmp_path_factory.mktemp("pg") / "point-goals", episodes=200, seed=0)


def test_a_goal_dataset_keeps_its_goals_and_relabels_with_its_achieved_goals(point_goals):
    import json

    from dher.envs.goal import make_env
    from dher.offline.datasets import load
    from dher.offline.replay import DatasetGoalReplay

    meta = json.loads((point_goals / "data" / "metadata.json").read_text())
    assert json.loads(meta["observation_space"])["type"] == "Dict"  # the space the env really returns
    ds = load(point_goals)
    t = ds.trajectories[0]
    assert t.goal_dim == 2 and t.achieved_goals.shape == (len(t) + 1, 2)
    _, spec = make_env("dher/PointGoal-v0")
    rp = DatasetGoalReplay(ds.trajectories, spec.reward_fn, relabel_p=0.5, window=5)
    b = rp.sample(512, np.random.default_rng(0))
    assert rp.obs_dim == 4 and rp.goal_dim == 2 and b.x.shape == (512, 6)
    raw = b.g * rp.g_std + rp.g_mean  # back to raw goals
    idx = np.flatnonzero(~b.relabelled)
    # an original row's goal is its episode's desired goal; a hindsight row's, an achieved goal of a later step
    row = rp.obs_index[np.argmax(np.all(np.isclose(rp.all_obs[rp.obs_index], b.obs[idx[0]]), 1))]
    assert np.allclose(raw[idx[0]], rp.raw_dg[row], atol=1e-4)
    assert b.relabelled.any() and np.all(b.seg_mask[b.relabelled].sum(1) >= 1)
    # the reward is the env's compute_reward of the next achieved goal against the goal used
    next_ag = b.next_obs[:, :2] * rp.std[:2] + rp.mean[:2]  # the point's position is its achieved goal
    want = spec.reward_fn(next_ag, raw)
    assert np.array_equal(b.reward, want) and set(np.unique(b.reward)) <= {-1.0, 0.0}


def test_goal_conditioned_bc_on_the_datasets_goals_learns_to_reach_them(point_goals, tmp_path):
    """The behaviour reaches its goal in about a quarter of the episodes; hindsight relabelling
    over its achieved goals lets goal-conditioned BC reach most goals (0.86 on 50 episodes here,
    BRAC 1.0 and BRAC + DH 0.94 at 2000 steps)."""
    import json

    from dher.offline.train import OfflineConfig, OfflineTrainer

    behaviour = json.loads((point_goals / "data" / "metadata.json").read_text())["behaviour_success"]
    cfg = OfflineConfig(dataset=str(point_goals), algo="bc", goal_conditioned=True, steps=2000, eval_every=1000,
                        eval_episodes=10, final_episodes=50, progress=False, tensorboard=False, torch_threads=1,
                        run_dir=str(tmp_path / "bc"))
    tr = OfflineTrainer(cfg)
    assert tr.dataset_goals
    tr.train(log=lambda *_: None)
    success = tr.evaluate(50)["success"]
    tr.close()
    assert behaviour < 0.4 and success >= 0.7, (behaviour, success)


def test_offline_dh_and_brac_run_end_to_end_on_a_goal_dataset(point_goals, tmp_path):
    from dher.offline.train import OfflineConfig, OfflineTrainer

    for corr in ("her", "decayed"):
        cfg = OfflineConfig(dataset=str(point_goals), algo="brac", goal_conditioned=True, correction=corr, steps=40,
                            bc_steps=20, warm_start=10, eval_every=20, eval_episodes=2, final_episodes=2,
                            progress=False, tensorboard=False, torch_threads=1, run_dir=str(tmp_path / corr))
        tr = OfflineTrainer(cfg)
        tr.train(log=lambda *_: None)
        row = tr.history[-1]
        tr.close()
        assert 0.0 <= row["success"] <= 1.0
        if corr == "decayed":
            assert 0.0 <= row["dh_m_mean"] <= 0.99


def test_goals_dataset_needs_achieved_goals(tmp_path):
    from dher.offline.generate import point_dataset
    from dher.offline.train import OfflineConfig, OfflineTrainer

    data = point_dataset(tmp_path / "flat.hdf5", episodes=5)
    with pytest.raises(ValueError, match="holds no achieved goals"):
        OfflineTrainer(OfflineConfig(dataset=str(data), algo="bc", goal_conditioned=True, goals="dataset",
                                     run_dir=str(tmp_path / "r")))


def test_the_offline_curve_plots_the_datasets_own_references_before_d4rls(tmp_path, monkeypatch):
    from pathlib import Path as P

    from dher.core import runio
    from dher.offline.generate import rebuild
    from dher.offline.train import OfflineConfig, OfflineTrainer

    src = P(__file__).resolve().parents[1] / "results" / "datasets" / "hopper"
    paths = rebuild("hopper", src, tmp_path / "ds", dataset_steps=1500, log=lambda *_: None)
    seen = []
    monkeypatch.setattr(runio, "plot_curve", lambda path, rows, title, **kw: seen.append(kw["panels"][0][0]))
    cfg = OfflineConfig(dataset=str(paths["medium"]), algo="bc", steps=2, eval_every=2, eval_episodes=1,
                        final_episodes=1, pi_hidden=8, progress=False, tensorboard=False, torch_threads=1,
                        run_dir=str(tmp_path / "run"))
    tr = OfflineTrainer(cfg)
    tr.train(log=lambda *_: None)
    tr.close()
    assert tr.references()["local"] is not None  # 1500 samples hold a complete expert episode (300 did not)
    assert "score_d4rl_ref" in tr.history[-1] and seen[-1] == "score_local_ref"  # this data's own references


def test_a_quiet_offline_run_logs_its_progress_and_an_interrupt_names_what_was_kept(tmp_path, capsys, monkeypatch):
    """With the progress bar off, dher offline prints a line per checkpoint (behaviour cloning, then
    each evaluation), so a background run's log shows where it stands; its warnings are one line;
    a Ctrl-C during the cloning names the cloning step its checkpoint holds (the log, evaluations
    only, would say step 0)."""
    from dher.cli import main
    from dher.offline.generate import point_dataset
    from dher.offline.train import OfflineTrainer

    data = point_dataset(tmp_path / "p.hdf5", episodes=20, seed=0)
    base = ["offline", "--dataset", str(data), "--algo", "brac", "--steps", "4", "--bc-steps", "6", "--warm-start", "2",
            "--eval-every", "2", "--eval-episodes", "1", "--final-episodes", "1", "--batch-size", "16",
            "--progress", "false", "--tensorboard", "false"]
    assert main(base + ["--run-dir", str(tmp_path / "a")]) == 0
    got = capsys.readouterr()
    out = got.out.splitlines()
    # the cloning outlasts the steps: one line naming the flag, not Python's warning with its source line
    # in the command line's words: its flag, not learn_offline's keyword
    assert "dher: warning: 6 steps of behaviour cloning" in got.err and "learn_offline" not in got.err
    assert "pass --bc-steps N for a shorter run" in got.err and "UserWarning" not in got.err
    assert [ln for ln in out if ln.startswith("behaviour cloning")] == [
        f"behaviour cloning {k}/6 (checkpointed)" for k in (2, 4, 6)]
    steps = [ln for ln in out if ln.startswith("step ")]
    assert [ln.split()[1] for ln in steps] == ["2/4", "4/4"] and all("return_mean=" in ln for ln in steps)
    real, calls = OfflineTrainer.update, {"n": 0}

    def update(self):
        calls["n"] += 1
        if calls["n"] == 5:  # during the cloning, after its checkpoint at step 4
            raise KeyboardInterrupt
        return real(self)

    monkeypatch.setattr(OfflineTrainer, "update", update)
    assert main(base + ["--run-dir", str(tmp_path / "b")]) == 130
    err = capsys.readouterr().err
    assert "interrupted (the last checkpoint is at behaviour-cloning step 4); resume with: dher offline --resume" in err


def test_boolean_flags_show_that_they_take_true_or_false(capsys):
    from dher.cli import main

    with pytest.raises(SystemExit):
        main(["offline", "--help"])
    text = capsys.readouterr().out
    assert "--goal-conditioned {true,false}" in text and "--progress {true,false}" in text
    assert "--steps STEPS" in text  # other fields keep their name as the metavar


def test_the_result_of_learn_is_a_run_as_its_folder_is(tmp_path):
    """An SB3 user hands the object back: dher.evaluate / load / resume take what dher.learn gave, as
    its folder; a loaded policy (which keeps no folder) or another object is one clear TypeError."""
    import dher

    result = dher.learn("dher/PointGoal-v0", run_dir=tmp_path / "r", epochs=1, n_cycles=1, n_batches=2, batch_size=16,
                        hidden=16, n_workers=1, n_test_rollouts=1, torch_threads=1, progress=False)
    assert dher.evaluate(result, episodes=2)["episodes"] == 2
    policy = dher.load(result)
    assert len(dher.resume(result, epochs=2).history) == 2
    with pytest.raises(TypeError, match="dher.evaluate takes a run folder .* not Policy: a loaded policy keeps no run"):
        dher.evaluate(policy)
    with pytest.raises(TypeError, match="dher.load takes a run folder .* not int"):
        dher.load(3)


def _point_without_limit():
    from dher.envs import PointGoalEnv

    return PointGoalEnv()


def test_an_env_given_to_learn_is_named_as_it_was_given(tmp_path):
    """An error about a factory given to dher.learn names the factory, not the id dher registered it
    under (dher-api/env0-58b4ff05-v0 meant nothing to the user)."""
    import dher
    from dher.envs.goal import GoalEnvError

    with pytest.raises(GoalEnvError) as exc:
        dher.learn(_point_without_limit, epochs=1, n_cycles=1, n_workers=1, progress=False, run_dir=tmp_path / "r")
    assert str(exc.value).startswith(f"the env factory {__name__}._point_without_limit given to dher.learn has no "
                                     "time limit"), str(exc.value)
    assert "dher-api/" not in str(exc.value)


def test_the_progress_bar_says_when_an_epoch_tests_and_measures_its_value_bias(tmp_path, capsys):
    """After an epoch's last cycle the bar stood at its end, silent, through the test episodes and the
    value-bias diagnostic (28 s an epoch on parking-v0): it names each stage."""
    import dher

    dher.learn("dher/PointGoal-v0", run_dir=tmp_path / "r", epochs=1, n_cycles=1, n_batches=2, batch_size=16,
               hidden=16, n_workers=1, n_test_rollouts=1, torch_threads=1, diagnostic_pairs=2, progress=True)
    err = capsys.readouterr().err
    assert "1 test episodes" in err and "value-bias diagnostic, 2 pairs" in err, err


class _Uncopyable(gym.Wrapper):
    def __deepcopy__(self, memo):
        raise TypeError("holds a live handle")


class _Other(PointGoalEnv):  # a goal env of the same sizes and another class
    pass


def test_an_instance_made_without_gymnasium_make_trains_from_copies_taken_when_it_was_given(tmp_path):
    """``dher.learn(MyGoalEnv())``, as a Stable-Baselines3 user writes it, was refused ("pass an env made
    by gymnasium.make"): it trains now on deep copies of the instance as given.  dher never steps the
    instance itself, a change made to it afterwards reaches no copy, the run records the class, and
    the env given again must be of that class."""
    import json

    import dher

    env = gym.wrappers.TimeLimit(PointGoalEnv(step_size=0.05), max_episode_steps=9)
    tiny = dict(epochs=1, n_cycles=1, n_batches=2, batch_size=16, hidden=16, layers=1, n_test_rollouts=1,
                n_workers=1, torch_threads=1, progress=False)
    r = dher.learn(env, run_dir=tmp_path / "r", **tiny)
    env.unwrapped.step_size = 0.9  # after learn took its copies: reaches none of them
    meta = json.loads((r.run_dir / "run.json").read_text())
    assert meta["horizon"] == 9 and meta["env_made_from"]["instance"] == "dher.envs.goal.PointGoalEnv"
    assert env.unwrapped._pos.tolist() == [0.0, 0.0]  # the instance itself was never reset nor stepped
    copy = gym.make(json.loads((r.run_dir / "config.json").read_text())["env_id"])
    assert copy.unwrapped.step_size == 0.05 and copy.unwrapped is not env.unwrapped
    assert copy.spec.max_episode_steps == 9
    copy.close()
    other = f"the env given is a {__name__}._Other env; .* was trained on a dher.envs.goal.PointGoalEnv env: pass that env"
    with pytest.raises(ValueError, match=other):
        dher.evaluate(r.run_dir, episodes=1, env=gym.wrappers.TimeLimit(_Other(), max_episode_steps=9))
    with pytest.raises(ValueError, match=other):  # given as a factory, its env's class is compared too (it was not)
        dher.evaluate(r.run_dir, episodes=1, env=lambda: gym.wrappers.TimeLimit(_Other(), max_episode_steps=9))
    assert meta["env_made_from"]["class"] == "dher.envs.goal.PointGoalEnv"
    # a class defined in the training script (__main__) and imported from its module later is the same class
    from dher.api import _check_made_from

    _check_made_from("run", {"class": "myenvs.MyEnv"}, {"env_made_from": {"class": "__main__.MyEnv"}})
    _check_made_from("run", {"class": "__main__.MyEnv"}, {"env_made_from": {"instance": "myenvs.MyEnv"}})
    with pytest.raises(ValueError, match="the env given is a myenvs.Other env; run was trained on a __main__.MyEnv env"):
        _check_made_from("run", {"class": "myenvs.Other"}, {"env_made_from": {"class": "__main__.MyEnv"}})
    assert dher.evaluate(r.run_dir, episodes=2, env=gym.wrappers.TimeLimit(PointGoalEnv(), 9))["episodes"] == 2
    with pytest.raises(ValueError, match="cannot copy this PointGoalEnv instance .*TypeError: holds a live handle.*"
                                         "pass a factory instead"):
        dher.learn(_Uncopyable(gym.wrappers.TimeLimit(PointGoalEnv(), 9)), run_dir=tmp_path / "u", **tiny)

def test_learn_given_env_steps_says_that_dher_counts_epochs_and_how_many_come_closest():
    """``dher.learn(env, 100_000)`` (Stable-Baselines3's total_timesteps) said only "takes 1 positional
    argument": the budget is epochs, and the message works out the epochs for the steps asked."""
    import dher

    for call in (lambda: dher.learn("dher/PointGoal-v0", 100_000),
                 lambda: dher.learn("dher/PointGoal-v0", total_timesteps=100_000)):
        with pytest.raises(TypeError, match=r"counts a run in epochs, not env steps \(100,000 env steps was given\); "
                                            r"an epoch is .* = 50 x 5 x 2 = 500 episodes .*: 100,000 steps at T = 20 "
                                            r"is epochs=10; pass epochs=N"):
            call()
    with pytest.raises(TypeError, match=r"= 10 x 1 x 2 = 20 episodes .* at T = 7 is epochs=36;"):
        dher.learn("dher/PointGoal-v0", 5000, n_cycles=10, n_workers=1, max_episode_steps=7)
    # a preset's epoch is the one counted (demo: 10 x 1 x 2 = 20 episodes; it was counted as 500)
    with pytest.raises(TypeError, match=r"= 10 x 1 x 2 = 20 episodes .* at T = 20 is epochs=250;"):
        dher.learn("dher/PointGoal-v0", 100_000, preset="demo")
    for endless in (float("inf"), float("nan")):  # an OverflowError and a ValueError from round() before
        with pytest.raises(TypeError, match=r"^dher.learn counts a run in epochs, not env steps \((inf|nan) was given\)"):
            dher.learn("dher/PointGoal-v0", endless)


_TINY_API = dict(epochs=1, n_cycles=1, n_batches=2, batch_size=16, hidden=16, layers=1, n_test_rollouts=1,
                 n_workers=1, torch_threads=1, progress=False)


def test_resume_refuses_a_value_of_the_wrong_type_before_config_json_is_written(tmp_path):
    """``dher.resume(run, epochs=4.0)`` trained and wrote ``epochs: 4.0`` into config.json, which
    every later load, evaluation and resume refused: the run could never be read again.  A value of
    the wrong type is refused now, before anything is written; a NumPy integer counts as its number
    (it had made the checkpoint unloadable); a missing folder with env= says it is missing."""
    import json

    import dher

    run = dher.learn("dher/PointGoal-v0", run_dir=tmp_path / "r", **_TINY_API).run_dir
    before = (run / "config.json").read_text()
    for bad, shown in ((dict(epochs=4.0), "epochs is 4.0, not an int"), (dict(epochs=True), "epochs is True, not an int"),
                       (dict(progress="no"), "progress is 'no', not a bool"), (dict(env_procs=2.0), "env_procs is 2.0")):
        with pytest.raises(TypeError, match=f"^{shown}.*a config field of dher train"):
            dher.resume(run, **bad)
        assert (run / "config.json").read_text() == before
    with pytest.raises(ValueError, match="cannot change on resume"):  # the lower layer says it too
        from dher.online.train import Trainer

        Trainer.resume(run, epochs=2.0, seed=1)
    with pytest.raises(ValueError, match="^epochs is 2.0, not an int$"):
        Trainer.resume(run, epochs=2.0)
    assert len(dher.resume(run, epochs=np.int64(2)).history) == 2
    assert json.loads((run / "config.json").read_text())["epochs"] == 2 and dher.load(run) is not None
    for call in (dher.load, dher.evaluate, dher.resume):
        with pytest.raises(FileNotFoundError, match="nope does not exist"):  # was: "trained on '' ... leave env out"
            call(tmp_path / "nope", env=PointGoalEnv)


def test_callbacks_an_sb3_user_writes_stop_are_checked_and_a_ctrl_c_names_the_resume(tmp_path):
    """``on_epoch`` returning False stops the run after that epoch (as a Stable-Baselines3 callback
    does; it was ignored); a callback that is no function is refused before training (it failed
    after the first epoch); a Ctrl-C in Python carries a note with the call that continues the run."""
    import dher

    seen = []
    r = dher.learn("dher/PointGoal-v0", run_dir=tmp_path / "r", **{**_TINY_API, "epochs": 3},
                   on_epoch=lambda row: seen.append(row["epoch"]) or row["epoch"] < 2)
    assert seen == [1, 2] and len(r.history) == 2
    assert len(dher.resume(r).history) == 3  # checkpointed where it stopped
    # a NumPy False stops too (``lambda r: np.isfinite(r["q_mean"])`` went on: ``np.False_ is False`` is false)
    r = dher.learn("dher/PointGoal-v0", run_dir=tmp_path / "np", **{**_TINY_API, "epochs": 3},
                   on_epoch=lambda row: np.bool_(row["epoch"] < 1))
    assert len(r.history) == 1
    with pytest.raises(TypeError, match="^on_epoch must be a function .*got int$"):
        dher.learn("dher/PointGoal-v0", run_dir=tmp_path / "n", on_epoch=5, **_TINY_API)
    assert not (tmp_path / "n").exists()

    def ctrl_c(row):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as exc:
        dher.learn("dher/PointGoal-v0", run_dir=tmp_path / "k", on_epoch=ctrl_c, **{**_TINY_API, "epochs": 2})
    assert exc.value.__notes__ == [f"dher: interrupted; the run is kept in {tmp_path / 'k'} up to its last "
                                   f"checkpoint: dher.resume({str(tmp_path / 'k')!r}) continues it"]
    assert len(dher.resume(tmp_path / "k").history) == 2
    with pytest.raises(KeyboardInterrupt) as exc:
        dher.learn(lambda: gym.wrappers.TimeLimit(PointGoalEnv(), 20), run_dir=tmp_path / "f", on_epoch=ctrl_c,
                   **_TINY_API)
    assert exc.value.__notes__[0].endswith(f"dher.resume({str(tmp_path / 'f')!r}, env=<the same env>) continues it")
    # Python 3.10 has no add_note (the note was an AttributeError raised over the Ctrl-C): notes set by hand
    from types import SimpleNamespace

    from dher.api import _interrupted

    class OldInterrupt:  # an exception as 3.10 makes one: no add_note
        pass

    old = OldInterrupt()
    _interrupted(old, SimpleNamespace(run_dir=tmp_path / "o", cfg=SimpleNamespace(env_id="FetchPush-v4")), "resume")
    assert old.__notes__ == [f"dher: interrupted; the run is kept in {tmp_path / 'o'} up to its last "
                             f"checkpoint: dher.resume({str(tmp_path / 'o')!r}) continues it"]


def test_sb3_habits_get_dher_s_way(tmp_path):
    """Stable-Baselines3's keywords say what does their work in dher; ``result.save(path)`` copies
    the run folder, which load, evaluate and resume take; evaluate checks its arguments' types; a
    second positional argument that is no step count is named as such."""
    import dher

    with pytest.raises(TypeError, match=r"unknown config fields \['callback', 'learning_rate'\] .*Stable-Baselines3's "
                                        r"keywords in dher: callback: on_epoch= .*; learning_rate: lr_actor= and lr_critic="):
        dher.learn("dher/PointGoal-v0", callback=print, learning_rate=1e-3)
    # offline, the answers name the offline fields (lr_actor= and on_epoch= were named, which it refuses)
    with pytest.raises(TypeError, match=r"unknown config fields \['callback', 'learning_rate', 'total_timesteps'\] "
                                        r".*Stable-Baselines3 and d3rlpy's keywords in dher: callback: log= .*; "
                                        r"learning_rate: lr_q= .*lr_pi= .*lr_bc= .*; total_timesteps: steps= "):
        dher.learn_offline("no-such.hdf5", callback=print, learning_rate=1e-3, total_timesteps=10)
    import re
    from dataclasses import fields

    from dher.api import OFFLINE_KEYWORDS
    from dher.offline.train import OfflineConfig

    names = {f.name for f in fields(OfflineConfig)} | {"log", "progress", "run_dir"}
    for answer in OFFLINE_KEYWORDS.values():  # every field an answer names is one learn_offline takes
        assert all(k in names for k in re.findall(r"(\w+)=", answer)), answer
    with pytest.raises(TypeError, match=r"takes the env alone as its positional argument \(an env came second\)"):
        dher.learn("MultiInputPolicy", PointGoalEnv())
    with pytest.raises(TypeError, match=r"\(str 'runs/x' came second\)"):
        dher.learn("dher/PointGoal-v0", "runs/x")
    with pytest.raises(TypeError, match=r"\(100,000 env steps was given\).*at T = 25 is epochs=20;"):  # 1e5 / (50 x 2 x 2 x 25)
        dher.learn(gym.wrappers.TimeLimit(PointGoalEnv(), 25), 1e5, n_workers=2)
    r = dher.learn("dher/PointGoal-v0", run_dir=tmp_path / "r", **_TINY_API)
    with pytest.raises(FileExistsError, match=r"already holds a run .*; continue it with dher\.resume\('.*r'\), pass "
                                              r"overwrite=True to replace it, or another run_dir$"):
        dher.learn("dher/PointGoal-v0", run_dir=tmp_path / "r", **_TINY_API)  # Python's words, not --overwrite
    copy = r.save(tmp_path / "saved")
    assert (r.run_dir / "run.lock").exists() and not (copy / "run.lock").exists()  # the lock is the folder's own
    obs = {"observation": np.full(4, 0.1), "desired_goal": np.full(2, -0.3)}
    assert np.array_equal(dher.load(copy).predict(obs)[0], r.predict(obs)[0])
    assert dher.evaluate(copy, episodes=2)["episodes"] == 2
    with pytest.raises(FileExistsError, match="saved exists: give a new path"):
        r.save(tmp_path / "saved")
    with pytest.raises(TypeError, match="^episodes must be an integer, got 2.5$"):
        dher.evaluate(copy, episodes=2.5)
    assert dher.evaluate(copy, episodes=np.int64(1))["episodes"] == 1


class _Square(PointGoalEnv):  # a (2, 2) observation: the buffer and networks take flat vectors
    def __init__(self):
        super().__init__()
        spaces = dict(self.observation_space.spaces)
        spaces["observation"] = gym.spaces.Box(-2.0, 2.0, (2, 2), np.float64)
        self.observation_space = gym.spaces.Dict(spaces)


def test_a_goal_observation_that_is_not_flat_is_refused_with_its_shape(tmp_path):
    """A (2, 2) observation passed the size check and failed in the first rollout with NumPy's
    "could not broadcast input array from shape (2,2) into shape (4,)", 14 frames deep."""
    import dher

    with pytest.raises(GoalEnvError, match=r"dher takes flat goal observations \(each a 1-D Box\); its 'observation' "
                                           r"is Box\(-2.0, 2.0, \(2, 2\), float64\): flatten it"):
        dher.learn(_Square, max_episode_steps=10, run_dir=tmp_path / "r", **_TINY_API)


def test_a_parameter_of_a_part_the_run_does_not_use_is_said_to_do_nothing(tmp_path):
    """``learn(..., correction="her", dh_sigma=0.5)`` ran without a word, as if dh_sigma mattered: a
    field that only another correction, selector or learner reads is named now, with the part that
    reads it, in Python (the keyword) and on the command line (the flag).  A field the run reads is
    not named; ``dh_precision`` is read by BHER too."""
    import dher

    cfg = TrainConfig(correction="her")
    assert cfg.idle_fields(["dh_sigma", "epochs", "lr_actor"]) == [
        "dh_sigma does nothing in this run: it is read by correction decayed only (this run: correction her)"]
    assert TrainConfig(correction="bher", selector="cher", algo="td3").idle_fields(
        ["dh_precision", "bher_r_bias", "cher_keep", "policy_delay", "mep_temperature", "archer_lambda_real"]) == [
        "mep_temperature does nothing in this run: it is read by selector mep only (this run: selector cher)",
        "archer_lambda_real does nothing in this run: it is read by correction archer only (this run: correction bher)"]
    assert TrainConfig().idle_fields(["policy_noise"]) == [
        "policy_noise does nothing in this run: it is read by algo td3 only (this run: algo ddpg)"]
    with pytest.warns(UserWarning, match=r"^learn: dh_sigma does nothing in this run: it is read by correction "
                                         r"decayed only \(this run: correction her\)$"):
        dher.learn("dher/PointGoal-v0", run_dir=tmp_path / "r", dh_sigma=0.5, **_TINY_API)
    # a preset's own fields are not the caller's: dh-text under correction her warned of its seven dh_ fields
    # in Python (the CLI, rightly, of none)
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*does nothing in this run")
        dher.learn("dher/PointGoal-v0", run_dir=tmp_path / "p", preset="dh-text", correction="her", **_TINY_API)
    out = subprocess.run([sys.executable, "-m", "dher", "train", "--env-id", "dher/PointGoal-v0", "--epochs", "1",
                          "--n-cycles", "1", "--n-workers", "1", "--n-batches", "1", "--hidden", "8", "--layers", "1",
                          "--policy-delay", "3", "--progress", "false", "--tensorboard", "false",
                          "--run-dir", str(tmp_path / "c")], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert ("dher: warning: --policy-delay does nothing in this run: it is read by algo td3 only (this run: "
            "--algo ddpg)") in out.stderr


class _OwnGenerator(PointGoalEnv):  # draws its goal from a generator of its own, which reset's seed never reaches
    def __init__(self):
        super().__init__()
        self.own = np.random.default_rng()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._goal = self.own.uniform(-1.0, 1.0, size=2)
        return self._obs(), {self._success_key: 0.0}


def test_an_env_whose_reset_ignores_its_seed_is_said_to_make_runs_unrepeatable(tmp_path):
    """Two runs of such an env with one seed differ (q_mean -0.0607 and -0.0423 in the audit) without
    a word, and a resumed run is not the run it continues: dher's probe resets it twice with one
    seed and says so; an env that draws from ``np_random`` says nothing."""
    import warnings

    import dher

    with pytest.warns(UserWarning, match=rf"^the env factory {__name__}._OwnGenerator given to dher.learn: two resets "
                                         r"with the same seed gave different observations"):
        dher.learn(_OwnGenerator, max_episode_steps=10, run_dir=tmp_path / "own", **_TINY_API)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        make_env("dher/PointGoal-v0", seed=0)


def test_python_callers_get_presets_pairs_and_their_own_words(tmp_path):
    """``preset=`` was unknown in Python (the paper-text reading, ``dh-text``, had no Python way in);
    ``reward_range=(-1, 0)`` was refused as "not a str"; a None was called JSON's "null"; a run's
    own check (a buffer below one episode) named CLI flags; the point env's render_mode failed
    with "unexpected keyword"."""
    import json

    import gymnasium as gym

    import dher

    r = dher.learn("dher/PointGoal-v0", preset="dh-text", run_dir=tmp_path / "t", reward_range=(-1, 0),
                   **{**_TINY_API, "dh_c": 0.9})
    cfg = json.loads((r.run_dir / "config.json").read_text())
    assert (cfg["correction"], cfg["dh_timing"], cfg["dh_frame"], cfg["dh_c"]) == ("decayed", "store", "literal", 0.9)
    assert cfg["reward_range"] == "-1.0,0.0" and cfg["env_id"] == "dher/PointGoal-v0"
    with pytest.raises(ValueError, match="^preset must be one of demo, dh-text, paper, point, got 'papper'$"):
        dher.learn("dher/PointGoal-v0", preset="papper")
    with pytest.raises(TypeError, match=r"^seed is None, not an int \(a config field of dher train\)$"):
        dher.learn("dher/PointGoal-v0", seed=None)
    with pytest.raises(ValueError, match=r"^buffer_size 10 holds 0 episodes"):
        dher.learn("dher/PointGoal-v0", buffer_size=10, run_dir=tmp_path / "b", **_TINY_API)
    with pytest.raises(ValueError, match="PointGoalEnv draws nothing: render_mode must be None, got 'rgb_array'"):
        gym.make("dher/PointGoal-v0", render_mode="rgb_array")


def test_predict_with_deterministic_false_gives_the_action_as_sb3_ddpg_does(tmp_path):
    """SB3's ``predict`` defaults to ``deterministic=False`` and its DDPG / TD3 return the actor's action
    either way, so evaluation loops written for them crashed on dher's refusal; the same action now."""
    import dher

    r = dher.learn("dher/PointGoal-v0", run_dir=tmp_path / "r", **_TINY_API)
    obs = {"observation": np.full(4, 0.1), "desired_goal": np.full(2, -0.3)}
    assert np.array_equal(r.predict(obs, deterministic=False)[0], r.predict(obs)[0])


def test_a_goal_datasets_rewards_are_compared_with_compute_reward(point_goals):
    """With the dataset's own goals dher learns from compute_reward alone: a dataset whose reward
    column agrees with it (the point dataset's) is not warned; one whose rewards are shifted (+1 on
    every step, hand-made) is warned with the counts and a pair of values."""
    import dataclasses
    import warnings

    from dher.envs.goal import make_env
    from dher.offline.datasets import load
    from dher.offline.replay import DatasetGoalReplay

    ds = load(point_goals)
    _, spec = make_env("dher/PointGoal-v0")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rp = DatasetGoalReplay(ds.trajectories, spec.reward_fn, relabel_p=0.5, window=5)
    n = sum(len(t) for t in ds.trajectories)
    assert rp.reward_mismatch == (0, n)
    shifted = [dataclasses.replace(t, rewards=t.rewards + 1.0) for t in ds.trajectories]
    with pytest.warns(UserWarning, match=rf"differ from the env's compute_reward.* on {n} of {n} transitions "
                                         r"\(e\.g\. (0|1) against (-1|0)\)"):
        rp = DatasetGoalReplay(shifted, spec.reward_fn, relabel_p=0.5, window=5)
    assert rp.reward_mismatch == (n, n)
