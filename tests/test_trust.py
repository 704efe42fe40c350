"""Trust: no file dher loads can run code, one process per run directory, a kill never leaves the
log behind the checkpoint, ``--overwrite`` removes only what a run wrote, and a checkpoint is never
resumed or evaluated under a config it was not trained with."""

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import torch

from dher import runio
from dher.cli import main
from dher.config import TrainConfig
from dher.offline.generate import point_dataset
from dher.offline.train import OfflineConfig, OfflineTrainer
from dher.train import Trainer

TINY = dict(env_id="dher/PointGoal-v0", n_workers=1, n_cycles=2, n_batches=3, batch_size=16, hidden=16, layers=1,
            n_test_rollouts=2, progress=False, tensorboard=False, torch_threads=1)


class Payload:
    """What a crafted pickle carries: loading it would create the file ``marker``."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def one_error_line(argv, capsys):
    code = main(argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("dher: importing")]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("dher: error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    root = tmp_path_factory.mktemp("trust")
    run = root / "good"
    t = Trainer(TrainConfig(**TINY, epochs=2), run)
    t.train()
    t.close()
    return run


def test_safe_load_reads_what_dher_writes_and_refuses_a_crafted_pickle(tmp_path, finished):
    state = runio.load_checkpoint(finished)
    assert state["epoch"] == 2 and isinstance(state["buffer"], dict)
    marker = tmp_path / "ran"
    torch.save({"format": 1, "x": Payload(marker)}, tmp_path / "evil.pt")
    with pytest.raises(runio.RunDirError, match="which dher never writes: refused"):
        runio.safe_load(tmp_path / "evil.pt")
    assert not marker.exists()


@pytest.mark.parametrize("command", ["evaluate", "train --resume"])
def test_a_crafted_online_checkpoint_runs_nothing(tmp_path, finished, capsys, command):
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    marker = tmp_path / "ran"
    state = runio.load_checkpoint(run)
    state["history"] = Payload(marker)
    torch.save(state, run / runio.CHECKPOINT)
    line = one_error_line([*command.split(), str(run)], capsys)
    assert "refused" in line and not marker.exists()


def test_a_crafted_offline_checkpoint_and_policies_file_run_nothing(tmp_path, capsys):
    data = point_dataset(tmp_path / "point.hdf5", episodes=20, seed=0)
    cfg = OfflineConfig(dataset=str(data), algo="bc", steps=2, eval_every=2, eval_episodes=1, final_episodes=1,
                        pi_hidden=8, run_dir=str(tmp_path / "off"), progress=False, tensorboard=False,
                        torch_threads=1)
    tr = OfflineTrainer(cfg)
    tr.train(log=lambda *_: None)
    tr.close()
    marker = tmp_path / "ran"
    state = runio.load_checkpoint(tmp_path / "off")
    state["history"] = Payload(marker)
    torch.save(state, tmp_path / "off" / runio.CHECKPOINT)
    assert "refused" in one_error_line(["offline", "--resume", str(tmp_path / "off"), "--steps", "4"], capsys)
    src = tmp_path / "gen"
    src.mkdir()
    torch.save({"medium": Payload(marker)}, src / "policies.pt")
    np.savez(src / "replay_actions.npz", actions=np.zeros((2, 3), np.float32), seed=0)
    line = one_error_line(["generate", "--env", "hopper", "--rebuild-from", str(src), "--out-dir",
                           str(tmp_path / "ds")], capsys)
    assert "refused" in line and not marker.exists()


def test_a_second_process_on_a_run_dir_is_refused_until_the_first_dies(tmp_path):
    run = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys, time
        from dher.runio import RunLock
        RunLock({str(run)!r}); print("held", flush=True); time.sleep(60)""")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(runio.RunDirError, match=f"in use by another dher process \\(pid {holder.pid}"):
            Trainer(TrainConfig(**TINY, epochs=1), run)
        with pytest.raises(runio.RunDirError, match="in use"):
            Trainer(TrainConfig(**TINY, epochs=1), run, overwrite=True)  # nothing of the first is removed
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    t = Trainer(TrainConfig(**TINY, epochs=1), run)  # the kernel freed the killed holder's lock
    t.train()
    t.close()
    assert (run / "progress.csv").exists()


def test_a_kill_right_after_the_last_checkpoint_leaves_a_log_resume_rebuilds(tmp_path):
    """The run is killed (SIGKILL) the moment its last epoch's checkpoint has replaced the old one,
    before progress.csv and curve.png are written; resuming trains nothing and writes both."""
    run = tmp_path / "run"
    script = textwrap.dedent(f"""
        import os, signal
        from dher import runio
        from dher.config import TrainConfig
        from dher.train import Trainer
        save = runio.atomic_torch_save
        def save_then_die(obj, path):
            save(obj, path)
            if obj["epoch"] == 2:
                os.kill(os.getpid(), signal.SIGKILL)
        runio.atomic_torch_save = save_then_die
        Trainer(TrainConfig(**{TINY!r}, epochs=2), {str(run)!r}).train()""")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert runio.load_checkpoint(run)["epoch"] == 2
    assert len(runio.read_csv(run / "progress.csv")) == 1  # the log is one epoch behind the checkpoint
    t = Trainer.resume(run, progress=False)
    t.close()
    rows = runio.read_csv(run / "progress.csv")
    assert [r["epoch"] for r in rows] == [1.0, 2.0] and (run / "curve.png").exists()
    (run / "progress.csv").unlink()  # and with the log gone altogether
    Trainer.resume(run, progress=False).close()
    assert len(runio.read_csv(run / "progress.csv")) == 2


def test_overwrite_removes_the_runs_event_files_but_not_a_users_files_in_tb(tmp_path):
    run = tmp_path / "run"
    t = Trainer(TrainConfig(**{**TINY, "tensorboard": True}, epochs=1), run)
    t.train()
    t.close()
    assert list((run / "tb").glob(runio.TB_EVENTS))
    (run / "tb" / "notes.txt").write_text("mine")
    t = Trainer(TrainConfig(**TINY, epochs=1), run, overwrite=True)
    t.close()
    assert (run / "tb" / "notes.txt").read_text() == "mine" and not list((run / "tb").glob(runio.TB_EVENTS))


def test_an_edited_config_or_a_foreign_checkpoint_is_refused(tmp_path, finished, capsys):
    run = tmp_path / "edited"
    shutil.copytree(finished, run)
    cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**cfg, "correction": "decayed"}))
    line = one_error_line(["train", "--resume", str(run)], capsys)
    assert "was not trained with" in line and "correction: 'her' in the checkpoint, 'decayed' in config.json" in line
    assert "was not trained with" in one_error_line(["evaluate", str(run)], capsys)
    other = tmp_path / "other"  # same shapes, another env: the positive-reward point env
    t = Trainer(TrainConfig(**{**TINY, "env_id": "dher/PointGoalPositive-v0"}, epochs=1), other)
    t.train()
    t.close()
    shutil.copy(finished / runio.CHECKPOINT, other / runio.CHECKPOINT)
    assert "env_id: 'dher/PointGoal-v0' in the checkpoint" in one_error_line(["evaluate", str(other)], capsys)


def test_an_edited_offline_config_is_refused(tmp_path, capsys):
    data = point_dataset(tmp_path / "point.hdf5", episodes=20, seed=0)
    cfg = OfflineConfig(dataset=str(data), algo="bc", steps=2, eval_every=2, eval_episodes=1, final_episodes=1,
                        pi_hidden=8, run_dir=str(tmp_path / "off"), progress=False, tensorboard=False,
                        torch_threads=1)
    tr = OfflineTrainer(cfg)
    tr.train(log=lambda *_: None)
    tr.close()
    path = tmp_path / "off" / "config.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), "algo": "brac"}))
    line = one_error_line(["offline", "--resume", str(tmp_path / "off"), "--steps", "4"], capsys)
    assert "algo: 'bc' in the checkpoint, 'brac' in config.json" in line


def test_resume_without_the_checkpoint_of_a_logged_run_is_refused(tmp_path, finished, capsys):
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    (run / runio.CHECKPOINT).unlink()
    assert "logs 2 epochs but its checkpoint.pt is gone" in one_error_line(["train", "--resume", str(run)], capsys)


def test_the_env_module_of_a_run_is_named_before_it_is_imported(tmp_path, capsys, monkeypatch):
    mod = tmp_path / "mods" / "trust_envmod.py"
    mod.parent.mkdir()
    mod.write_text("import dher.envs  # registers nothing new; importing it is what is announced\n")
    monkeypatch.syspath_prepend(str(mod.parent))
    run = tmp_path / "run"
    t = Trainer(TrainConfig(**{**TINY, "env_module": "trust_envmod"}, epochs=1), run)
    t.train()
    t.close()
    capsys.readouterr()
    assert main(["evaluate", str(run), "--episodes", "1"]) == 0
    assert "dher: importing 'trust_envmod', the env module" in capsys.readouterr().err


def test_a_lock_of_this_process_is_shared_and_a_failed_start_leaves_no_folder(tmp_path):
    a = runio.RunLock(tmp_path / "x")
    b = runio.RunLock(tmp_path / "x")  # the same process: shared
    b.release()
    a.release()
    assert not (tmp_path / "x").exists()  # created by the lock, nothing else in it
    with pytest.raises(Exception):
        Trainer(TrainConfig(**{**TINY, "env_id": "NoSuchEnv-v9"}, epochs=1), tmp_path / "y")
    assert not (tmp_path / "y").exists()


def _die_on_seed_1(cfg):
    if cfg["seed"] == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.5)
    return cfg["run_dir"]


def test_a_killed_worker_is_reported_and_the_other_runs_finish():
    from dher.pool import execute

    cfgs = [{"seed": s, "run_dir": f"r{s}"} for s in range(4)]
    lines = []
    assert execute(cfgs, _die_on_seed_1, jobs=2, log=lines.append) == ["r0", "r2", "r3"]
    assert any(ln.startswith("interrupted: r1") for ln in lines)


@pytest.mark.parametrize("argv, fragment", [
    (["compare", "--env-id", "dher/PointGoal-v0", "--set", "epochs=3"], "epochs is set by --epochs"),
    (["compare", "--env-id", "dher/PointGoal-v0", "--set", "seed=3"], "seed is set by --seeds"),
    (["compare", "--env-id", "dher/PointGoal-v0", "--set", "run_dir=x"], "run_dir is set by --runs-root"),
    (["compare", "--env-id", "dher/PointGoal-v0", "--set", "env_id=x"], "env_id is set by --env-id"),
    (["compare", "--env-id", "dher/PointGoal-v0", "--variants", "her,her"], "--variants names 'her' twice"),
    (["compare", "--env-id", "dher/PointGoal-v0", "--seeds", "0", "0"], "--seeds names 0 twice"),
    (["compare", "--env-id", "dher/PointGoal-v0", "--variants", "dh", "--set", "correction=her"],
     "variant dh sets correction=decayed"),
    (["offline-compare", "--envs", "../hopper"], "not an env or subset name"),
    (["offline-compare", "--set", "seed=1"], "seed is set by --seeds"),
    (["offline-compare", "--methods", "bc,bc"], "--methods names 'bc' twice"),
    (["offline", "--dataset", "../outside/ds-v0"], "not a Minari dataset id"),
    (["generate", "--env", "point", "--rebuild-from", "x"], "--rebuild-from rebuilds"),
])
def test_comparison_settings_are_honoured_or_refused(argv, fragment, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert fragment in one_error_line(argv, capsys)


def test_rerunning_a_comparison_with_another_set_value_is_refused(tmp_path, capsys):
    base = ["compare", "--env-id", "dher/PointGoal-v0", "--variants", "her", "--seeds", "0", "--epochs", "1",
            "--jobs", "1", "--runs-root", str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--set",
            *[f"{k}={v}" for k, v in TINY.items() if k not in ("progress", "tensorboard", "env_id")]]
    assert main(base) == 0
    capsys.readouterr()
    line = one_error_line(base + ["lr_actor=0.01"], capsys)
    assert "was started with lr_actor=0.001 (this command: 0.01)" in line


def test_a_dataset_smaller_than_a_batch_is_warned_about(tmp_path, capsys):
    from dher.offline.datasets import Trajectory, load, trajectories_to_d4rl, write_d4rl

    ds = load(point_dataset(tmp_path / "point.hdf5", episodes=2, seed=0))
    t = ds.trajectories[0]
    one = Trajectory(t.observations[:2], t.actions[:1], t.rewards[:1], np.zeros(1, bool), np.ones(1, bool))
    write_d4rl(tmp_path / "one.hdf5", trajectories_to_d4rl([one]), {"env_id": ds.metadata["env_id"]})
    cfg = OfflineConfig(dataset=str(tmp_path / "one.hdf5"), algo="bc", steps=1, run_dir=str(tmp_path / "off"),
                        progress=False, tensorboard=False, torch_threads=1)
    OfflineTrainer(cfg).close()
    assert "holds 1 transition, fewer than one batch (256)" in capsys.readouterr().err


def test_q_range_excess_by_hand_and_a_runaway_critic_stops_the_run(tmp_path, capsys):
    t = Trainer(TrainConfig(**TINY, epochs=1), tmp_path / "a")  # T = 20, gamma 0.95: Q in [-20, 0]
    assert (t.agent.v_min, t.agent.v_max) == pytest.approx((-20.0, 0.0))
    assert [t.q_range_excess(q) for q in (-10.0, -30.0, 45.0, 0.0)] == pytest.approx([0.0, 0.5, 2.25, 0.0])
    t.history = [{"q_range_excess": x, "q_mean": 45.0} for x in (0.9, 0.8, 0.7)]
    with pytest.raises(Exception, match="outside the values the rewards allow"):
        t.check_q_range()  # three epochs in a row beyond 0.5 of the width
    t.history[-2]["q_range_excess"] = 0.2
    t.check_q_range()  # not in a row: goes on
    t.close()
    argv = ["train", "--run-dir", str(tmp_path / "b"), "--lr-actor", "10", "--lr-critic", "10", "--epochs", "8",
            "--q-range-patience", "2", *[x for k, v in TINY.items() for x in ("--" + k.replace("_", "-"), str(v))]]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 3 and "outside the values the rewards allow" in err, err
    rows = runio.read_csv(tmp_path / "b" / "progress.csv")
    assert rows[-1]["q_range_excess"] > 0.5 and json.loads((tmp_path / "b" / "diverged.json").read_text())["diverged"]


def test_brac_diverging_after_its_cloning_says_the_cloning_checkpoint_is_kept(tmp_path):
    from dher import guards

    data = point_dataset(tmp_path / "point.hdf5", episodes=20, seed=0)
    cfg = OfflineConfig(dataset=str(data), algo="brac", steps=6, bc_steps=2, warm_start=1, eval_every=3,
                        eval_episodes=1, final_episodes=1, torch_threads=1, progress=False, tensorboard=False,
                        run_dir=str(tmp_path / "brac"))
    t = OfflineTrainer(cfg)
    with torch.no_grad():
        next(t.agent.q.parameters()).fill_(float("nan"))  # the critics only: the cloning goes through
    with pytest.raises(guards.DivergedError, match="the checkpoint of behaviour-cloning step 2 is kept"):
        t.train(log=lambda *_: None)
    t.close()
    assert runio.load_checkpoint(tmp_path / "brac")["bc_step"] == 2


def test_evaluation_needs_no_replay_buffer_and_scores_the_same(finished):
    full = Trainer.resume(finished, progress=False)
    full.rng = np.random.default_rng(7)
    want = full.evaluate(4)
    full.close()
    lean = Trainer.for_evaluation(finished)
    lean.rng = np.random.default_rng(7)
    assert lean.evaluate(4) == want
    assert lean.buffer.max_episodes == 1 and full.buffer.max_episodes == 10**6 // 20
    with pytest.raises(RuntimeError, match="built for evaluation"):
        lean.train()
    lean.close()
