"""Reliability: every bad input is one clear line, divergence stops a run and is never a score,
no run is overwritten, checkpoints survive a full disk, TensorBoard keeps every epoch on resume."""

import dataclasses
import json
import math
import os
import shutil

import numpy as np
import pytest
import torch

from dher import agents
from dher.core import guards, runio
from dher.cli import main
from dher.online.config import TrainConfig
from dher.offline.datasets import Trajectory, trajectories_to_d4rl, write_d4rl
from dher.offline.generate import point_dataset
from dher.offline.train import OfflineConfig, OfflineTrainer
from dher.online.train import Trainer

TINY = dict(env_id="dher/PointGoal-v0", n_workers=1, n_cycles=2, n_batches=3, batch_size=16, hidden=16, layers=1,
            n_test_rollouts=2, progress=False, tensorboard=False, torch_threads=1)
TINY_FLAGS = [x for k, v in TINY.items() for x in ("--" + k.replace("_", "-"), str(v))]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A finished 2-epoch run, damaged copies of it, a dataset and an offline run."""
    root = tmp_path_factory.mktemp("rel")
    good = root / "good"
    t = Trainer(TrainConfig(**TINY, epochs=2), good)
    t.train()
    t.close()
    out = {"root": root, "good": good}
    for name, damage in (("trunc", lambda p: p.write_bytes(p.read_bytes()[:100])),
                         ("zero", lambda p: p.write_bytes(b""))):
        d = root / name
        shutil.copytree(good, d)
        damage(d / runio.CHECKPOINT)
        out[name] = d
    d = root / "unknown_key"
    shutil.copytree(good, d)
    cfg = json.loads((d / "config.json").read_text())
    (d / "config.json").write_text(json.dumps({**cfg, "bogus_key": 1}))
    out["unknown_key"] = d
    d = root / "shape"
    shutil.copytree(good, d)
    (d / "config.json").write_text(json.dumps({**cfg, "hidden": 32}))
    out["shape"] = d
    d = root / "badjson"
    shutil.copytree(good, d)
    (d / "config.json").write_text("{not json")
    out["badjson"] = d
    (root / "afile").write_text("x")
    (root / "logonly").mkdir()  # a user's own log, no run to continue
    (root / "logonly" / "progress.csv").write_text("epoch\n1\n")
    data = point_dataset(root / "point.hdf5", episodes=20, seed=0)
    out["data"] = data
    trajs = [Trajectory(np.zeros((6, 6), np.float32), np.zeros((5, 3), np.float32), np.zeros(5, np.float32),
                        np.zeros(5, bool), np.r_[np.zeros(4, bool), True]) for _ in range(3)]
    write_d4rl(root / "wrong_act.hdf5", trajectories_to_d4rl(trajs), {"env_id": "dher/PointGoal-v0"})
    (root / "not.hdf5").write_text("plain text")
    off = root / "off"
    assert main(["offline", "--dataset", str(data), "--algo", "bc", "--steps", "4", "--eval-every", "2",
                 "--eval-episodes", "1", "--final-episodes", "1", "--progress", "false", "--tensorboard", "false",
                 "--run-dir", str(off)]) == 0
    out["off"] = off
    d = root / "off_trunc"
    shutil.copytree(off, d)
    (d / runio.CHECKPOINT).write_bytes(b"\x80\x02garbage")
    out["off_trunc"] = d
    return out


# (arguments, a fragment the one-line message must contain); {name} is a path from the fixture
BAD = [
    (["train", "--epochs", "0"], "--epochs must be an integer >= 1"),
    (["train", "--epochs", "abc"], "invalid int value"),
    (["train", "--gamma", "1.5"], "--gamma must be in [0, 1)"),
    (["train", "--gamma", "nan"], "--gamma must be a finite number"),
    (["train", "--noise-eps", "nan"], "--noise-eps must be a finite number"),
    (["train", "--noise-eps", "-1"], "--noise-eps must be >= 0"),
    (["train", "--clip-obs", "nan"], "--clip-obs must be a finite number"),
    (["train", "--norm-clip", "nan"], "--norm-clip must be a finite number"),
    (["train", "--norm-clip", "0"], "--norm-clip must be > 0"),
    (["train", "--action-l2", "inf"], "--action-l2 must be a finite number"),
    (["train", "--dh-sigma", "nan"], "--dh-sigma must be a finite number"),
    (["train", "--dh-sigma", "0"], "--dh-sigma must be > 0"),
    (["train", "--dh-c", "0"], "--dh-c must be in (0, 1]"),
    (["train", "--archer-lambda-real", "nan"], "--archer-lambda-real must be a finite number"),
    (["train", "--lr-actor", "0"], "--lr-actor must be > 0"),
    (["train", "--lr-critic=-1e-3"], "--lr-critic must be > 0"),
    (["train", "--seed", "-1"], "--seed must be an integer >= 0"),
    (["train", "--torch-threads", "-3"], "--torch-threads must be an integer >= 1 or auto"),
    (["train", "--torch-threads", "0"], "--torch-threads must be an integer >= 1 or auto"),
    (["train", "--gamma", "many"], "--gamma: invalid float value"),
    (["train", "--policy-delay", "0"], "--policy-delay must be an integer >= 1"),
    (["train", "--preset", "point", "--lean-env", "true", "--run-dir", "{root}/lean"], "--lean-env has a lean step for"),
    (["train", "--env-procs", "0"], "--env-procs must be an integer >= 1"),
    (["train", "--norm-eps", "0"], "--norm-eps must be > 0"),
    (["train", "--n-test-rollouts", "0"], "--n-test-rollouts must be an integer >= 1"),
    (["train", "--random-eps", "2"], "--random-eps must be in [0, 1]"),
    (["train", "--polyak", "1.5"], "--polyak must be in [0, 1]"),
    (["train", "--replay-strategy", "nearest"], "--replay-strategy must be one of"),
    (["train", "--correction", "foo"], "--correction must be one of"),
    (["train", "--selector", "foo"], "--selector must be one of"),
    (["train", "--algo", "sac"], "--algo must be one of"),
    (["train", "--precision", "fp16"], "--precision must be one of"),
    (["train", "--cher-keep", "500"], "--cher-keep must lie in"),
    (["train", "--clip-return", "maybe"], "expected true or false"),
    (["train", "--q-limit", "0"], "--q-limit must be > 0"),
    (["train", "--env-id", "FetchPushh-v4"], "unknown env id 'FetchPushh-v4'"),
    (["train", "--env-id", "CartPole-v1"], "is not a goal env"),
    (["train", "--preset", "point", "--buffer-size", "1000000000000", "--run-dir", "{root}/huge"], "needs"),
    (["train", "--preset", "point", "--run-dir", "{good}"], "already holds a run"),
    (["train", "--preset", "point", "--run-dir", "{root}/logonly"], "holds files a run writes (progress.csv) but no "
     "run to continue (no config.json or checkpoint.pt): pass --overwrite to replace them"),
    (["train", "--preset", "point", "--run-dir", "{root}/afile/sub"], "is a file"),
    (["train", "--preset", "point", "--run-dir", "{root}/afile"], "is a file"),
    (["train", "--preset", "point", "--run-dir", "/sys/dher-test-run"], "cannot create run directory"),
    (["offline", "--dataset", "{data}", "--algo", "bc", "--run-dir", "/sys/dher-test-off"], "cannot create run"),
    (["generate", "--env", "point", "--out-dir", "/sys/dher-test-gen"], "/sys/dher-test-gen"),
    (["train", "--resume", "{good}", "--batch-size", "999", "--lr-actor", "0.5"], "--batch-size, --lr-actor cannot"),
    (["train", "--resume", "{good}", "--epochs", "1"], "--epochs 1 is below the 2 epochs"),
    (["train", "--resume", "{good}", "--overwrite"], "exclude each other"),
    (["train", "--resume", "{good}", "--preset", "point"], "--preset"),
    (["train", "--resume", "{trunc}"], "cannot be read"),
    (["train", "--resume", "{zero}"], "is empty (0 bytes)"),
    (["train", "--resume", "{unknown_key}"], "unknown keys ['bogus_key']"),
    (["train", "--resume", "{badjson}"], "is not valid JSON"),
    (["train", "--resume", "{shape}"], "was not trained with"),
    (["train", "--resume", "{root}"], "not a dher run directory"),
    (["evaluate", "{good}", "--episodes", "0"], "--episodes must be an integer in [1, 100000]"),
    (["evaluate", "{good}", "--episodes", "-5"], "--episodes must be an integer in [1, 100000]"),
    (["evaluate", "{trunc}"], "cannot be read"),
    (["evaluate", "{zero}"], "is empty"),
    (["compare", "--env-id", "dher/PointGoal-v0", "--jobs", "0", "--runs-root", "{root}/c"], "--jobs must be"),
    (["compare", "--env-id", "dher/PointGoal-v0", "--variants", "foo", "--runs-root", "{root}/c"], "unknown variants"),
    (["compare", "--env-id", "dher/PointGoal-v0", "--set", "nofield=1", "--runs-root", "{root}/c"], "no config field"),
    (["offline", "--dataset", "{data}", "--gamma", "1.5"], "--gamma must be in [0, 1)"),
    (["offline", "--dataset", "{data}", "--gamma", "nan"], "--gamma must be a finite number"),
    (["offline", "--dataset", "{data}", "--alpha", "nan"], "--alpha must be a finite number"),
    (["offline", "--dataset", "{data}", "--alpha", "1e30"], "--alpha must be in [0, 1000]"),
    (["offline", "--dataset", "{data}", "--brac-variant", "q"], "--brac-variant must be one of v, p"),
    (["offline"], "--dataset is required"),
    (["offline", "--dataset", "{root}/missing.hdf5", "--run-dir", "{root}/o1"], "missing.hdf5"),
    (["offline", "--dataset", "{root}/not.hdf5", "--run-dir", "{root}/o2"], "not.hdf5"),
    (["offline", "--dataset", "{root}/wrong_act.hdf5", "--run-dir", "{root}/o3"], "actions have 3 dims"),
    (["offline", "--dataset", "{data}", "--algo", "bc", "--run-dir", "{off}"], "already holds a run"),
    (["offline", "--resume", "{off_trunc}"], "cannot be read"),
    (["offline", "--resume", "{off}", "--alpha", "0.5"], "--alpha cannot be changed"),
    (["offline", "--resume", "{off}", "--steps", "1"], "--steps 1 is below the 4 steps"),
    (["generate", "--total-steps", "-5"], "--total-steps must be an integer >= 1"),
    (["generate", "--env", "cartpole"], "--env must be one of"),
]


@pytest.mark.parametrize("argv,fragment", BAD, ids=[" ".join(a)[:60] for a, _ in BAD])
def test_bad_input_is_one_clear_line(runs, argv, fragment, capsys):
    argv = [a.format(**{k: str(v) for k, v in runs.items()}) for a in argv]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse errors
        code = exc.code
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith("dher: error: ") and "Traceback" not in err
    assert fragment in lines[0], lines[0]


def test_a_python_resume_names_keywords_where_the_cli_names_flags(runs):
    import dher

    with pytest.raises(ValueError, match="^epochs 1 is below the 2 epochs"):
        dher.resume(runs["good"], epochs=1)
    with pytest.raises(ValueError, match=r"keeps its config; batch_size, lr_actor cannot change on resume "
                                         r"\(allowed: epochs, progress, tensorboard, env_procs, lean_env\)"):
        dher.resume(runs["good"], batch_size=999, lr_actor=0.5)
    with pytest.raises(ValueError, match="^steps 1 is below the 4 steps"):
        dher.resume_offline(runs["off"], steps=1)


def test_a_resume_given_the_runs_own_values_resumes(runs, tmp_path):
    """The command that started a run, with --resume added, resumes it: a field given the value the
    run has changes nothing (it was refused as a change); another value, or one of another type
    (2.0 for an int), is still refused."""
    import dher
    from dher.cli import main

    run = tmp_path / "good"
    shutil.copytree(runs["good"], run)
    cfg = json.loads((run / "config.json").read_text())
    assert main(["train", "--resume", str(run), "--epochs", "3", "--n-batches", str(cfg["n_batches"]),
                 "--batch-size", str(cfg["batch_size"]), "--progress", "false"]) == 0
    assert len(runio.read_csv(run / "progress.csv")) == 3
    with pytest.raises(ValueError, match="n_batches cannot change on resume"):
        dher.resume(run, epochs=3, n_batches=cfg["n_batches"] + 1)
    with pytest.raises(TypeError, match=r"n_batches is \d\.0, not an int"):
        dher.resume(run, epochs=3, n_batches=float(cfg["n_batches"]))
    # a preset: accepted when every field it makes is the run's (the command that started it), so
    # the paper's defaults are refused on this small run; the folder may be spelt absolute
    assert main(["train", "--preset", "paper", "--resume", str(run), "--epochs", "3", "--progress", "false"]) == 2
    small = ["--n-cycles", "1", "--n-batches", "2", "--batch-size", "16", "--hidden", "16", "--layers", "1",
             "--n-test-rollouts", "1", "--progress", "false"]
    pt = tmp_path / "pt"
    assert main(["train", "--preset", "point", "--epochs", "1", "--run-dir", str(pt), *small]) == 0
    assert main(["train", "--preset", "point", "--epochs", "2", "--run-dir", str(pt.resolve()), "--resume", str(pt),
                 *small]) == 0
    assert main(["train", "--preset", "demo", "--epochs", "3", "--resume", str(pt), "--progress", "false"]) == 2
    off = tmp_path / "off"
    shutil.copytree(runs["off"], off)
    ocfg = json.loads((off / "config.json").read_text())
    rel = os.path.relpath(ocfg["dataset"])  # the run stores its dataset absolute; the user's command spelt it relative
    dher.resume_offline(off, steps=ocfg["steps"], batch_size=ocfg["batch_size"], dataset=rel)


def test_same_value_by_hand():
    """What a resume takes for the run's own value: numbers by value (a float field keeps an int it
    was given), never a bool for a number, lists and tuples by items, NumPy scalars as numbers,
    path fields by the file they name; else equal and of one type."""
    from dher.core.lifecycle import same_value

    assert same_value(4, 4.0) and same_value(4.0, 4) and same_value(np.int64(2), 2) and same_value(np.float64(0.5), 0.5)
    assert not same_value(True, 1) and not same_value(1, True) and not same_value(np.bool_(False), 0)
    assert same_value(np.bool_(True), True) and not same_value(0.1 + 0.2, 0.3)
    assert same_value((1, 2), [1, 2]) and not same_value((1, 2), [2, 1])
    assert same_value("auto", "auto") and not same_value("auto", None) and same_value(None, None)
    here = os.getcwd()
    assert same_value("x/y", os.path.join(here, "x/y"), "dataset") and same_value("r", os.path.join(here, "r"), "run_dir")
    assert not same_value("x/y", os.path.join(here, "x/y"), "env_id") and not same_value("x/y", "x/z", "dataset")


def test_ray_missing_is_a_clear_error(runs, capsys):
    pytest.importorskip("numpy")
    try:
        import ray  # noqa: F401
        pytest.skip("ray is installed here")
    except ImportError:
        pass
    code = main(["compare", "--env-id", "dher/PointGoal-v0", "--ray", "local", "--seeds", "0", "--epochs", "1",
                 "--runs-root", str(runs["root"] / "ray")])
    err = capsys.readouterr().err
    assert code == 2 and "needs Ray" in err and len(err.strip().splitlines()) == 1


def test_failed_commands_leave_runs_untouched(runs):
    good = runs["good"]
    before = {p.name: p.read_bytes() for p in good.iterdir() if p.is_file()}
    assert main(["train", "--preset", "point", "--run-dir", str(good)]) == 2  # holds a run
    assert main(["train", "--resume", str(good), "--epochs", "1"]) == 2  # below its 2 epochs
    assert {p.name: p.read_bytes() for p in good.iterdir() if p.is_file()} == before


def test_overwrite_replaces_a_run(tmp_path):
    run = tmp_path / "r"
    assert main(["train", *TINY_FLAGS, "--epochs", "1", "--run-dir", str(run)]) == 0
    (run / "mine.txt").write_text("keep")
    assert main(["train", *TINY_FLAGS, "--epochs", "1", "--seed", "3", "--run-dir", str(run)]) == 2
    assert main(["train", *TINY_FLAGS, "--epochs", "1", "--seed", "3", "--run-dir", str(run), "--overwrite"]) == 0
    assert json.loads((run / "config.json").read_text())["seed"] == 3
    assert (run / "mine.txt").read_text() == "keep"  # only the run's own files are replaced


# --------------------------------------------------------------------------- divergence
def _poison(net: torch.nn.Module) -> None:
    with torch.no_grad():
        next(net.parameters()).fill_(float("nan"))


@pytest.mark.parametrize("algo", list(agents.REGISTRY))
def test_online_divergence_stops_marks_and_keeps_the_checkpoint(tmp_path, algo):
    run = tmp_path / algo
    t = Trainer(TrainConfig(**TINY, epochs=1, algo=algo), run)
    t.train()
    ckpt = (run / runio.CHECKPOINT).read_bytes()
    t.cfg = dataclasses.replace(t.cfg, epochs=3)
    _poison(t.agent.critic)
    with pytest.raises(guards.DivergedError, match="epoch 2, cycle 1, update 1") as info:
        t.train()
    assert "critic_loss is nan" in str(info.value) and "last good checkpoint (epoch 1)" in str(info.value)
    t.close()
    assert (run / runio.CHECKPOINT).read_bytes() == ckpt
    mark = guards.diverged(run)
    assert mark["last_good_epoch"] == 1 and "epoch 2" in mark["where"]
    assert [r["epoch"] for r in runio.read_csv(run / "progress.csv")] == [1]


def test_exploding_learning_rate_exits_as_diverged(tmp_path, capsys):
    run = tmp_path / "lr"
    code = main(["train", *TINY_FLAGS, "--epochs", "2", "--lr-actor", "1e30", "--lr-critic", "1e30",
                 "--run-dir", str(run)])
    captured = capsys.readouterr()
    assert code == guards.EXIT_DIVERGED
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dher: diverged at epoch 1")
    assert "final test success" not in captured.out
    assert guards.diverged(run) and not (run / runio.CHECKPOINT).exists()


def test_a_run_without_updates_is_not_diverged(tmp_path):
    """n_batches = 0 logs no losses (NaN means): that is not a divergence."""
    t = Trainer(TrainConfig(**{**TINY, "n_batches": 0}, epochs=1), tmp_path / "r")
    hist = t.train()
    t.close()
    assert len(hist) == 1 and not guards.diverged(tmp_path / "r")


def test_q_limit_catches_a_finite_explosion():
    with pytest.raises(guards.DivergedError, match=r"\|q_mean\| = 2e\+06 exceeds q_limit 1e\+06"):
        guards.check_metrics("here", {"critic_loss": 1.0, "q_mean": -2e6, "target_mean": -1.0}, 1e6)
    guards.check_metrics("here", {"critic_loss": 1.0, "q_mean": -49.0, "target_mean": -50.0}, 1e6)
    with pytest.raises(guards.DivergedError, match="x has 2 non-finite of 3 values"):
        guards.check_finite("here", x=np.array([1.0, np.nan, np.inf]))
    guards.check_finite("here", x=np.arange(3), y=np.ones(2))  # ints and finite floats pass


def test_nan_position_is_never_a_success():
    from dher.envs.goal import PointGoalEnv

    env = PointGoalEnv()
    r = env.compute_reward(np.array([[np.nan, 0.0], [0.0, 0.0], [0.5, 0.5]]), np.zeros((3, 2)))
    np.testing.assert_array_equal(r, [-1.0, 0.0, -1.0])


def test_non_finite_episode_counts_as_failure():
    from dher.envs.goal import make_env
    from dher.online.rollout import run_episodes

    env, spec = make_env("dher/PointGoal-v0", seed=0)
    rng = np.random.default_rng(0)
    calls = []

    def policy(o, g):  # finite for 3 steps, then NaN
        calls.append(1)
        return np.full((len(o), spec.act_dim), np.nan if len(calls) > 3 else 0.0)

    eps, stats = run_episodes([env], spec.horizon, policy, rng, (spec.obs_dim, spec.goal_dim, spec.act_dim))
    assert stats.nonfinite.tolist() == [True] and stats.success.tolist() == [0.0]
    assert eps.lengths.tolist() == [4] and np.isfinite(eps.obs).all() and np.isfinite(eps.actions).all()


def test_evaluate_gives_no_score_to_non_finite_weights(runs, tmp_path, capsys):
    """(It once scored them: success 0, exit 0.)  Now it says they diverged and exits 3."""
    run = tmp_path / "ev"
    shutil.copytree(runs["good"], run)
    state = runio.load_checkpoint(run)
    for k in state["agent"]["actor"]:
        state["agent"]["actor"][k].fill_(float("nan"))
    runio.atomic_torch_save(state, run / runio.CHECKPOINT)
    assert main(["evaluate", str(run), "--episodes", "3"]) == guards.EXIT_DIVERGED
    captured = capsys.readouterr()
    assert "weights are not finite" in captured.err and not captured.out.strip()


@pytest.mark.parametrize("algo", ["bc", "brac", "bcq", "bear"])
def test_offline_divergence_stops_without_a_final_score(runs, tmp_path, algo):
    cfg = OfflineConfig(dataset=str(runs["data"]), algo=algo, steps=6, bc_steps=2, warm_start=1, eval_every=3,
                        eval_episodes=1, final_episodes=1, vae_hidden=16, torch_threads=1, progress=False,
                        tensorboard=False, run_dir=str(tmp_path / algo))
    t = OfflineTrainer(cfg)
    for m in vars(t.agent).values():
        if isinstance(m, torch.nn.Module):
            _poison(m)
    with pytest.raises(guards.DivergedError, match="is nan|weights are not finite"):
        t.train(log=lambda *_: None)
    assert guards.diverged(tmp_path / algo) and not (tmp_path / algo / "final.json").exists()


def test_reports_mark_diverged_runs(tmp_path):
    from dher.offline.report import table7
    from dher.plots import table, table4

    runs = []
    for seed, div in ((0, False), (1, True)):
        r = tmp_path / f"PointGoal-her-s{seed}"
        r.mkdir()
        (r / "config.json").write_text(json.dumps({"env_id": "dher/PointGoal-v0"}))
        runio.write_csv(r / "progress.csv", [{"epoch": 1, "test_success": 1.0}])
        if div:
            guards.mark(r, guards.DivergedError("critic_loss is nan", "epoch 2, cycle 1"))
        runs.append(r)
    text = table(runs, tmp_path / "t.md")
    assert "diverged (epoch 2, cycle 1)" in text and "1.000 +- 0.000 over 1" in text
    text4 = table4(runs, tmp_path / "t4.md")
    assert "1 seed, 1 diverged" in text4
    off = tmp_path / "hopper-medium-brac-s0"
    off.mkdir()
    guards.mark(off, guards.DivergedError("q_loss is nan", "step 5"))
    t7 = table7([off])
    assert "diverged (1)" in t7 and "the paper's Table 7 (D4RL's files, 1e6 steps), for reference" in t7
    assert "| hopper-medium | " in t7.split("for reference")[1]


# --------------------------------------------------------------------------- files
def test_full_disk_keeps_the_last_checkpoint_and_no_tmp(tmp_path, monkeypatch):
    path = tmp_path / runio.CHECKPOINT
    runio.atomic_torch_save({"epoch": 1}, path)
    before = path.read_bytes()

    def full(obj, fh):
        fh.write(b"partial")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(runio.torch, "save", full)
    with pytest.raises(runio.RunDirError, match="No space left on device; the previous checkpoint is kept"):
        runio.atomic_torch_save({"epoch": 2}, path)
    assert path.read_bytes() == before and not list(tmp_path.glob("*.tmp"))


def test_strict_json_has_no_nan(tmp_path):
    runio.write_json(tmp_path / "x.json", {"a": float("nan"), "b": [1.0, float("inf")], "c": np.float64(2.0)})
    assert json.loads((tmp_path / "x.json").read_text()) == {"a": None, "b": [1.0, None], "c": 2.0}
    assert "NaN" not in (tmp_path / "x.json").read_text()


def test_tensorboard_keeps_every_epoch_on_resume(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "tb"
    cfg = TrainConfig(**{**TINY, "tensorboard": True}, epochs=2)
    t = Trainer(cfg, run)
    t.train()
    t.close()
    # The resume's file must sort after the first one, however close in time: stamp the first one two
    # seconds ahead of now (as when both land in one second and the name's counter sorts 10 before 9;
    # one second ahead, a slow resume reached that second and sorted after it by its pid and counter)
    import time

    (first,) = (run / "tb").glob("events.out.tfevents.*")
    parts = first.name.split(".")
    parts[3] = str(int(time.time()) + 2)
    first.rename(first.with_name(".".join(parts)))
    t = Trainer.resume(run, epochs=4)
    t.train()
    t.close()
    assert len(list((run / "tb").glob("events.out.tfevents.*"))) == 2
    acc = EventAccumulator(str(run / "tb"))
    acc.Reload()
    assert [e.step for e in acc.Scalars("charts/test_success")] == [1, 2, 3, 4]


def test_an_epoch_stopped_after_its_checkpoint_is_in_tensorboard(tmp_path):
    """A Ctrl-C mostly lands in the slow redraw of curve.png, after the epoch's checkpoint: that
    epoch must be in TensorBoard already (the resume goes on after it and never logs it again)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "tb"
    t = Trainer(TrainConfig(**{**TINY, "tensorboard": True}, epochs=4), run)
    drawn = t._plot

    def plot(rows):
        if len(rows) == 2:
            raise KeyboardInterrupt  # the user's Ctrl-C, inside epoch 2's plot
        drawn(rows)

    t._plot = plot
    with pytest.raises(KeyboardInterrupt):
        t.train()
    t.close()
    t = Trainer.resume(run, epochs=4)
    assert t.epoch == 2  # epoch 2 was checkpointed before its plot
    t.train()
    t.close()
    acc = EventAccumulator(str(run / "tb"))
    acc.Reload()
    assert [e.step for e in acc.Scalars("charts/test_success")] == [1, 2, 3, 4]


def test_a_first_epoch_stopped_inside_its_checkpoint_is_logged_once(tmp_path):
    """TensorBoard is logged before the checkpoint: a run stopped inside its first checkpoint has
    epoch 1's events and resumes at epoch 0, whose purge must drop them (none was set at 0)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "tb"
    t = Trainer(TrainConfig(**{**TINY, "tensorboard": True}, epochs=3), run)

    def stopped():
        raise KeyboardInterrupt  # the user's Ctrl-C inside the first checkpoint's write

    t.save = stopped
    with pytest.raises(KeyboardInterrupt):
        t.train()
    t.close()
    t = Trainer.resume(run, epochs=3)
    assert t.epoch == 0
    t.train()
    t.close()
    acc = EventAccumulator(str(run / "tb"))
    acc.Reload()
    assert [e.step for e in acc.Scalars("charts/test_success")] == [1, 2, 3]


def test_events_far_ahead_of_the_clock_are_warned_not_waited_for(tmp_path):
    import time

    from dher.core.runio import wait_past_newest_events

    (tmp_path / f"events.out.tfevents.{int(time.time()) + 3600}.host.1.0").write_bytes(b"")
    t0 = time.monotonic()
    with pytest.warns(UserWarning, match="ahead of this machine's clock"):
        wait_past_newest_events(tmp_path)
    assert time.monotonic() - t0 < 1
    wait_past_newest_events(tmp_path / "none")  # no folder, no files: nothing to wait for


def test_buffer_memory_estimate():
    from dher.replay.buffer import EpisodeBuffer

    # T = 2, O = 1, G = 1, A = 1: 4 * (3 * 2 + 2 * 2) + 2 * 2 + 8 = 52 bytes per episode, 5 episodes
    assert EpisodeBuffer.estimate_bytes(10, 2, 1, 1, 1) == 5 * 52
    b = EpisodeBuffer(10, 2, 1, 1, 1)
    assert sum(getattr(b, k).nbytes for k in ("obs", "ag", "g", "actions", "terminated", "truncated", "lengths")) \
        == EpisodeBuffer.estimate_bytes(10, 2, 1, 1, 1)


# --------------------------------------------------------------------------- kill -9 loop
@pytest.mark.slow
def test_ten_random_kills_resume_exactly(tmp_path, same_rows):
    """Ten kill -9 at random moments (inside epochs and inside checkpoint writes), each followed
    by a resume, end in a run equal to the uninterrupted one."""
    import signal
    import subprocess
    import sys
    import time

    epochs = 40  # about 0.5 s each with its checkpoint and curve: ten kills land before the end
    small = dict(TINY, n_cycles=4, n_batches=6)
    full = Trainer(TrainConfig(**small, epochs=epochs), tmp_path / "full")
    full.train()
    full.close()
    run = tmp_path / "killed"
    flags = [x for k, v in small.items() for x in ("--" + k.replace("_", "-"), str(v))]
    rng = np.random.default_rng(0)
    kills = 0
    cmd = [sys.executable, "-m", "dher", "train", "--run-dir", str(run), "--epochs", str(epochs), *flags]
    while kills < 10:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(float(rng.uniform(2.5, 4.0)))  # imports take about 2.3 s
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            kills += 1
        proc.wait()
        if (run / runio.CHECKPOINT).exists():
            cmd = [sys.executable, "-m", "dher", "train", "--resume", str(run)]
        elif run.exists():
            shutil.rmtree(run)  # killed before the first checkpoint: start again
        done = runio.load_checkpoint(run)["epoch"] if (run / runio.CHECKPOINT).exists() else 0
        if done >= epochs:
            break
    subprocess.run([sys.executable, "-m", "dher", "train", "--resume", str(run)], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    resumed = runio.load_checkpoint(run)
    assert resumed["epoch"] == epochs
    for a, b in zip(full.history, resumed["history"]):
        assert same_rows(a, b)
    for k, v in full.agent.state_dict()["actor"].items():
        assert torch.equal(v, resumed["agent"]["actor"][k])
    assert not list(run.glob("*.tmp")) and math.isfinite(resumed["history"][-1]["q_mean"])
