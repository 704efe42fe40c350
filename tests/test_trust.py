"""Trust: no file dher loads can run code, one process per run directory, a kill never leaves the
log behind the checkpoint, ``--overwrite`` removes only what a run wrote, and a checkpoint is never
resumed or evaluated under a config it was not trained with."""

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from dher.core import runio
from dher.cli import main
from dher.online.config import TrainConfig
from dher.offline.generate import point_dataset
from dher.offline.train import OfflineConfig, OfflineTrainer
from dher.online.train import Trainer

TINY = dict(env_id="dher/PointGoal-v0", n_workers=1, n_cycles=2, n_batches=3, batch_size=16, hidden=16, layers=1,
            n_test_rollouts=2, progress=False, tensorboard=False, torch_threads=1)


class Payload:
    """What a crafted pickle carries: loading it would create the file ``marker``."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def tiny_run(run, epochs=1, **kw):
    """A finished online run of the point env at TINY's sizes (``kw`` overrides them), in ``run``."""
    t = Trainer(TrainConfig(**{**TINY, **kw}, epochs=epochs), run)
    t.train()
    t.close()
    return run


def tiny_offline_run(tmp_path, name="off"):
    """A finished 2-step BC run on a small point dataset, in ``tmp_path / name``."""
    data = point_dataset(tmp_path / "point.hdf5", episodes=20, seed=0)
    cfg = OfflineConfig(dataset=str(data), algo="bc", steps=2, eval_every=2, eval_episodes=1, final_episodes=1,
                        pi_hidden=8, run_dir=str(tmp_path / name), progress=False, tensorboard=False,
                        torch_threads=1)
    tr = OfflineTrainer(cfg)
    tr.train(log=lambda *_: None)
    tr.close()
    return tmp_path / name


def acts_in(policy, env_id):
    """The loaded policy acts on a fresh episode of ``env_id``: one action in its box."""
    import gymnasium as gym

    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)
    env.close()
    box = env.action_space
    return action.shape == box.shape and bool(np.all((action >= box.low) & (action <= box.high)))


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
    tiny_run(run, epochs=2)
    return run


def test_a_linked_tb_folder_is_neither_swept_nor_written_through(tmp_path, finished, capsys):
    """A received run folder whose tb/ is a link to a folder of one's own: --overwrite must not
    remove the event files it finds there (and below), and a resume must not write events there."""
    victim = tmp_path / "victim_tb"
    (victim / "sub").mkdir(parents=True)
    mine = [victim / "events.out.tfevents.1.myproject", victim / "sub" / "events.out.tfevents.2.other"]
    for f in mine:
        f.write_text("mine")
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    shutil.rmtree(run / "tb", ignore_errors=True)
    (run / "tb").symlink_to(victim)
    flags = [f"--{k.replace('_', '-')}={str(v).lower() if isinstance(v, bool) else v}" for k, v in TINY.items()
             if k != "tensorboard"]
    err = one_error_line(["train", *flags, "--epochs", "1", "--run-dir", str(run), "--overwrite"], capsys)
    assert "tb is a link" in err and "remove the link" in err
    err = one_error_line(["train", "--resume", str(run), "--epochs", "3", "--tensorboard", "true"], capsys)
    assert "tb is a link" in err
    assert sorted(victim.rglob("*")) == sorted([*mine, victim / "sub"]) and all(f.read_text() == "mine" for f in mine)


def test_links_planted_in_a_received_run_folder_are_never_written_through(tmp_path, finished, capsys):
    """A folder one was sent may hold run.lock or a temporary file as a symbolic link to one's own
    files: evaluating or resuming it must not overwrite them.  A linked lock is refused with one
    line; a linked temporary file is removed (the link, not its target) before the write."""
    import dher

    precious = tmp_path / "notes.txt"
    precious.write_text("precious notes\n")
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    (run / runio.LOCK).unlink(missing_ok=True)
    (run / runio.LOCK).symlink_to(precious)
    err = one_error_line(["evaluate", str(run), "--episodes", "1"], capsys)
    assert "run.lock is not a plain file" in err and precious.read_text() == "precious notes\n"
    (run / runio.LOCK).unlink()
    os.link(precious, run / runio.LOCK)  # a hard link: a plain file, and the same one as the notes
    err = one_error_line(["evaluate", str(run), "--episodes", "1"], capsys)
    assert "run.lock is a hard link" in err and precious.read_text() == "precious notes\n"
    (run / runio.LOCK).unlink()
    for name in ("progress.csv.tmp", "curve.png.tmp.png", "checkpoint.pt.tmp"):
        (run / name).symlink_to(precious)
    # a log one epoch longer than the checkpoint makes the resume repair (rewrite) progress.csv
    rows = runio.read_csv(run / "progress.csv")
    runio.write_csv(run / "progress.csv", rows + [{**rows[-1], "epoch": 3}])
    (run / "progress.csv.tmp").unlink(missing_ok=True)
    (run / "progress.csv.tmp").symlink_to(precious)
    capsys.readouterr()
    dher.resume(run, epochs=3, progress=False, tensorboard=False)
    assert "logs 3 rows but" in capsys.readouterr().err  # the longer log is cut to the checkpoint, and said
    assert precious.read_text() == "precious notes\n"
    assert not (run / "progress.csv").is_symlink() and len(runio.read_csv(run / "progress.csv")) == 3
    assert not any((run / n).is_symlink() for n in ("progress.csv.tmp", "curve.png.tmp.png", "checkpoint.pt.tmp"))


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
    tiny_offline_run(tmp_path)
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
        from dher.core.runio import RunLock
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
    tiny_run(run)  # the kernel freed the killed holder's lock
    assert (run / "progress.csv").exists()


def test_a_resume_takes_the_lock_before_it_reads_the_checkpoint(tmp_path, monkeypatch):
    """A run ending its last epoch elsewhere: the resume is refused before it reads a checkpoint
    (which it could read a step behind, then write that step's log back)."""
    run = tiny_run(tmp_path / "run")
    off = tiny_offline_run(tmp_path)
    read = []
    real = runio.load_checkpoint
    monkeypatch.setattr(runio, "load_checkpoint", lambda *a, **k: read.append(a) or real(*a, **k))
    for folder in (run, off):
        holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
            import time
            from dher.core.runio import RunLock
            RunLock({str(folder)!r}); print("held", flush=True); time.sleep(60)""")], stdout=subprocess.PIPE, text=True)
        try:
            assert holder.stdout.readline().strip() == "held"
            with pytest.raises(runio.RunDirError, match="in use by another dher process"):
                (Trainer if folder == run else OfflineTrainer).resume(folder)
        finally:
            holder.send_signal(signal.SIGKILL)
            holder.wait()
    assert read == []
    Trainer.resume(run, epochs=1).close()  # free again: it resumes, and the lock is the trainer's alone
    assert read and not runio.held_elsewhere(run)


def test_a_kill_right_after_the_last_checkpoint_leaves_a_log_resume_rebuilds(tmp_path):
    """The run is killed (SIGKILL) the moment its last epoch's checkpoint has replaced the old one,
    before progress.csv and curve.png are written; resuming trains nothing and writes both."""
    run = tmp_path / "run"
    script = textwrap.dedent(f"""
        import os, signal
        from dher.core import runio
        from dher.online.config import TrainConfig
        from dher.online.train import Trainer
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
    tiny_run(run, tensorboard=True)
    assert list((run / "tb").glob(runio.TB_EVENTS))
    (run / "tb" / "notes.txt").write_text("mine")
    t = Trainer(TrainConfig(**TINY, epochs=1), run, overwrite=True)
    assert list((run / "tb").glob(runio.TB_EVENTS))  # built, not started: nothing is removed yet
    t.train()
    t.close()
    assert (run / "tb" / "notes.txt").read_text() == "mine" and not list((run / "tb").glob(runio.TB_EVENTS))


def test_an_overwrite_that_cannot_start_leaves_the_old_run_whole(tmp_path, capsys):
    """--overwrite removes the old run's files only once the new run has been built and starts: a
    typo in the env id, a buffer below one episode or a dataset that does not load is refused with
    the old run's files as they were."""
    run = tiny_run(tmp_path / "run")
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file() and p.name != runio.LOCK}
    flags = ["--n-workers", "1", "--n-cycles", "1", "--n-batches", "2", "--batch-size", "16", "--hidden", "16",
             "--layers", "1", "--n-test-rollouts", "1", "--torch-threads", "1", "--progress", "false",
             "--tensorboard", "false", "--epochs", "1", "--run-dir", str(run), "--overwrite"]
    assert "unknown env id 'dher/PointGoal-v9'" in one_error_line(["train", "--env-id", "dher/PointGoal-v9", *flags],
                                                                  capsys)
    assert "--buffer-size 5 holds 0 episodes" in one_error_line(["train", "--env-id", "dher/PointGoal-v0", "--buffer-size", "5",
                                                  *flags], capsys)
    assert "point-mixd.hdf5" in one_error_line(["offline", "--dataset", str(tmp_path / "point-mixd.hdf5"),
                                                "--algo", "bc", "--steps", "2", "--run-dir", str(run), "--overwrite"],
                                               capsys)
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file() and p.name != runio.LOCK} == before
    Trainer.resume(run, progress=False).close()  # still a run that resumes


def test_an_overwrite_by_the_other_kind_of_run_leaves_none_of_its_files(tmp_path):
    """An online run over an offline one's folder: the offline run's final.json goes with the rest."""
    off = tiny_offline_run(tmp_path)
    assert (off / "final.json").exists()
    t = Trainer(TrainConfig(**TINY, epochs=1), off, overwrite=True)
    t.train()
    t.close()
    assert not (off / "final.json").exists() and json.loads((off / "config.json").read_text())["env_id"] == TINY["env_id"]


def test_an_edited_config_or_a_foreign_checkpoint_is_refused(tmp_path, finished, capsys):
    run = tmp_path / "edited"
    shutil.copytree(finished, run)
    cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**cfg, "correction": "decayed"}))
    line = one_error_line(["train", "--resume", str(run)], capsys)
    assert "was not trained with" in line and "correction: 'her' in the checkpoint, 'decayed' in config.json" in line
    assert "was not trained with" in one_error_line(["evaluate", str(run)], capsys)
    other = tmp_path / "other"  # same shapes, another env: the positive-reward point env
    tiny_run(other, env_id="dher/PointGoalPositive-v0")
    shutil.copy(finished / runio.CHECKPOINT, other / runio.CHECKPOINT)
    assert "env_id: 'dher/PointGoal-v0' in the checkpoint" in one_error_line(["evaluate", str(other)], capsys)


def test_an_edited_offline_config_is_refused(tmp_path, capsys):
    tiny_offline_run(tmp_path)
    path = tmp_path / "off" / "config.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), "algo": "brac"}))
    line = one_error_line(["offline", "--resume", str(tmp_path / "off"), "--steps", "4"], capsys)
    assert "algo: 'bc' in the checkpoint, 'brac' in config.json" in line


def test_resume_without_the_checkpoint_of_a_logged_run_is_refused(tmp_path, finished, capsys):
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    (run / runio.CHECKPOINT).unlink()
    assert "logs 2 epochs but its checkpoint.pt is gone" in one_error_line(["train", "--resume", str(run)], capsys)


def test_resume_without_the_checkpoint_of_a_run_with_an_unreadable_log_is_refused(tmp_path, finished, capsys):
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    (run / runio.CHECKPOINT).unlink()
    log = run / "progress.csv"
    log.write_text(log.read_text() + "<<<<<<< HEAD\n\"unclosed\n")
    kept = log.read_text()
    err = one_error_line(["train", "--resume", str(run)], capsys)
    assert "progress.csv cannot be read" in err and "checkpoint.pt" in err and log.read_text() == kept


def test_a_run_folder_imports_no_env_module_the_user_did_not_name(tmp_path, capsys, monkeypatch):
    """A folder one is sent can name any module in its config.json; evaluate, load and resume
    refuse to import one not imported yet unless the caller names it (--env-module), and then say
    so before it runs."""
    import sys

    import dher

    mod = tmp_path / "mods" / "trust_envmod.py"
    mod.parent.mkdir()
    marker = tmp_path / "ran"
    mod.write_text(f"import pathlib\npathlib.Path({str(marker)!r}).touch()\nimport dher.envs.goal\n")
    monkeypatch.syspath_prepend(str(mod.parent))
    run = tmp_path / "run"
    tiny_run(run, env_module="trust_envmod")
    assert marker.exists()  # the run's own training imported it

    def received():  # the folder as another process sees it: the module not imported there
        marker.unlink(missing_ok=True)
        monkeypatch.delitem(sys.modules, "trust_envmod", raising=False)

    received()
    capsys.readouterr()
    err = one_error_line(["evaluate", str(run), "--episodes", "1"], capsys)
    assert "names the env module 'trust_envmod'; importing it runs its code" in err and "--env-module trust_envmod" in err
    assert "Traceback" not in err and not marker.exists()
    assert "names the env module" in one_error_line(["train", "--resume", str(run), "--epochs", "2"], capsys)
    assert not marker.exists()
    assert "names the env module" in one_error_line(["train", "--resume", str(run), "--epochs", "2", "--env-module",
                                                    "json"], capsys)  # another module named: still refused
    with pytest.raises(runio.RunDirError, match="names the env module 'trust_envmod'"):
        dher.load(run)
    assert not marker.exists()
    # named: imported, and announced before it runs
    assert main(["evaluate", str(run), "--episodes", "1", "--env-module", "trust_envmod"]) == 0
    assert "dher: importing 'trust_envmod', the env module" in capsys.readouterr().err and marker.exists()
    dher.load(run)  # imported already in this process: nothing more to name
    received()
    assert acts_in(dher.load(run, env_module="trust_envmod"), TINY["env_id"]) and marker.exists()
    received()
    assert main(["train", "--resume", str(run), "--epochs", "2", "--env-module", "trust_envmod", "--progress",
                 "false"]) == 0
    assert marker.exists() and json.loads((run / "config.json").read_text())["env_module"] == "trust_envmod"
    # the module: of a MODULE:ID env id is code the folder names too
    run2 = tmp_path / "run2"
    tiny_run(run2, env_id="trust_envmod:dher/PointGoal-v0")
    received()
    assert "names the env module 'trust_envmod'" in one_error_line(["evaluate", str(run2), "--episodes", "1"], capsys)
    assert not marker.exists()
    assert dher.evaluate(run2, episodes=1, env_module="trust_envmod")["episodes"] == 1 and marker.exists()


def test_a_run_on_an_env_the_users_module_registers_evaluates_and_resumes_with_that_module(tmp_path, capsys,
                                                                                          monkeypatch):
    """``import mypkg.envs`` then an id it registers: the config records only the id, so in
    another process --env-module / env_module= is how the id is found again, and it is imported
    though the config does not name it."""
    import sys

    import gymnasium as gym

    import dher

    mod = tmp_path / "mods" / "trust_ownenvs.py"
    mod.parent.mkdir()
    mod.write_text("import gymnasium as gym\nif 'trustown/Point-v0' not in gym.registry:\n"
                   "    gym.register('trustown/Point-v0', entry_point='dher.envs.goal:PointGoalEnv', "
                   "max_episode_steps=20)\n")
    monkeypatch.syspath_prepend(str(mod.parent))
    __import__("trust_ownenvs")
    run = tiny_run(tmp_path / "run", env_id="trustown/Point-v0")
    assert json.loads((run / "config.json").read_text()).get("env_module") is None

    def received():  # another process: neither the module nor its registration
        monkeypatch.delitem(sys.modules, "trust_ownenvs", raising=False)
        gym.registry.pop("trustown/Point-v0", None)

    received()
    capsys.readouterr()
    err = one_error_line(["evaluate", str(run), "--episodes", "1"], capsys)
    assert "unknown env id 'trustown/Point-v0'" in err and "--env-module MODULE" in err
    assert main(["evaluate", str(run), "--episodes", "1", "--env-module", "trust_ownenvs"]) == 0
    received()
    assert main(["train", "--resume", str(run), "--epochs", "2", "--env-module", "trust_ownenvs", "--progress",
                 "false"]) == 0
    assert len(runio.read_csv(run / "progress.csv")) == 2
    received()
    assert acts_in(dher.load(run, env_module="trust_ownenvs"), "trustown/Point-v0")
    received()
    assert "cannot import env module 'no_such_mod_q'" in one_error_line(
        ["evaluate", str(run), "--episodes", "1", "--env-module", "no_such_mod_q"], capsys)
    gym.registry.pop("trustown/Point-v0", None)

def test_a_datasets_env_id_never_imports_a_module_the_user_did_not_name(tmp_path, capsys, monkeypatch):
    """A Minari dataset whose env_spec id is MODULE:ID is refused before the module is imported;
    --env-id MODULE:ID names it, and then it is imported; a module that is not there is one line."""
    from dher.offline.generate import point_goal_dataset

    mod = tmp_path / "mods" / "trust_datamod.py"
    mod.parent.mkdir()
    marker = tmp_path / "ran"
    mod.write_text(f"import pathlib\npathlib.Path({str(marker)!r}).touch()\nimport dher.envs.goal\n")
    monkeypatch.syspath_prepend(str(mod.parent))
    folder = point_goal_dataset(tmp_path / "ds", episodes=20, seed=0)
    meta_path = folder / "data" / "metadata.json"
    meta = json.loads(meta_path.read_text())
    spec = json.loads(meta["env_spec"])
    meta["env_spec"] = json.dumps({**spec, "id": "trust_datamod:dher/PointGoal-v0"})
    meta_path.write_text(json.dumps(meta))
    flags = ["--algo", "bc", "--steps", "2", "--eval-every", "2", "--eval-episodes", "1", "--final-episodes", "1",
             "--pi-hidden", "8", "--torch-threads", "1", "--progress", "false", "--tensorboard", "false"]
    line = one_error_line(["offline", "--dataset", str(folder), *flags, "--run-dir", str(tmp_path / "a")], capsys)
    assert "names a module to import ('trust_datamod'); pass --env-id trust_datamod:dher/PointGoal-v0" in line
    assert not marker.exists()
    assert main(["offline", "--dataset", str(folder), *flags, "--env-id", "trust_datamod:dher/PointGoal-v0",
                 "--run-dir", str(tmp_path / "b")]) == 0
    assert marker.exists()
    # the offline run's folder, as another process receives it: its config names the module too,
    # so evaluate, resume and load refuse to import it unless the caller names it
    import sys

    import dher

    def received():
        marker.unlink(missing_ok=True)
        monkeypatch.delitem(sys.modules, "trust_datamod", raising=False)

    received()
    capsys.readouterr()
    err = one_error_line(["evaluate", str(tmp_path / "b"), "--episodes", "1"], capsys)
    assert "names the env module 'trust_datamod'; importing it runs its code" in err and not marker.exists()
    err = one_error_line(["offline", "--resume", str(tmp_path / "b"), "--steps", "4"], capsys)
    assert "names the env module 'trust_datamod'" in err and not marker.exists()
    assert main(["evaluate", str(tmp_path / "b"), "--episodes", "1", "--env-module", "trust_datamod"]) == 0
    assert marker.exists()
    received()
    assert main(["offline", "--resume", str(tmp_path / "b"), "--steps", "4", "--env-module", "trust_datamod"]) == 0
    assert marker.exists()
    received()  # a checkpoint with its config gone: the restart path checks config.json's env id too
    (tmp_path / "b" / runio.CHECKPOINT).unlink()
    for f in ("progress.csv", "final.json"):
        (tmp_path / "b" / f).unlink(missing_ok=True)
    err = one_error_line(["offline", "--resume", str(tmp_path / "b")], capsys)
    assert "names the env module 'trust_datamod'" in err and not marker.exists()
    with pytest.raises(runio.RunDirError, match="names the env module 'trust_datamod'"):
        dher.resume_offline(tmp_path / "b")
    spec_missing = {**spec, "id": "trust_nosuchmod:dher/PointGoal-v0"}
    meta["env_spec"] = json.dumps(spec_missing)
    meta_path.write_text(json.dumps(meta))
    line = one_error_line(["offline", "--dataset", str(folder), *flags, "--env-id", "trust_nosuchmod:dher/PointGoal-v0",
                           "--run-dir", str(tmp_path / "c")], capsys)
    assert "cannot make env 'trust_nosuchmod:dher/PointGoal-v0'" in line and "trust_nosuchmod" in line


class _ImportsItsArgument:
    """A goal env that imports the class its argument names, as highway-env does with its
    ``other_vehicles_type`` (``"package.module.Class"``)."""

    def __new__(cls, vehicle: str = "x", **kw):
        import importlib

        from dher.envs.goal import PointGoalEnv

        module, _, name = vehicle.rpartition(".")
        getattr(importlib.import_module(module), name)
        return PointGoalEnv(**kw)


def test_a_datasets_env_arguments_never_name_code_the_user_did_not(tmp_path, capsys, monkeypatch):
    """A Minari dataset whose env_spec kwargs hold a dotted name or a path (an env may import or open
    what they name) is refused before the env is made, naming the argument; --env-id names the env
    and takes them; plain arguments (numbers, booleans, words) are passed as before."""
    import gymnasium as gym

    from dher.offline.generate import point_goal_dataset
    from dher.offline.train import _unplain

    assert _unplain({"reward_type": "sparse", "maze": [[1, "g"], [0, "r"]], "g": 9.8, "on": True, "x": None}) is None
    assert _unplain({"config": {"other_vehicles_type": "pkg.Mod"}}) == "kwargs['config']['other_vehicles_type'] = 'pkg.Mod'"
    assert _unplain({"xml_file": "/etc/passwd"}) == "kwargs['xml_file'] = '/etc/passwd'"
    assert _unplain({"m": [0, "a:b"]}) == "kwargs['m'][1] = 'a:b'"
    assert _unplain({"f": b"x"}) == "kwargs['f'] = b'x'"
    mod = tmp_path / "mods" / "trust_kwmod.py"
    mod.parent.mkdir()
    marker = tmp_path / "ran"
    mod.write_text(f"import pathlib\npathlib.Path({str(marker)!r}).touch()\nclass Car: pass\n")
    monkeypatch.syspath_prepend(str(mod.parent))
    gym.register("trustkw/Point-v0", entry_point=_ImportsItsArgument, max_episode_steps=20)
    try:
        folder = point_goal_dataset(tmp_path / "ds", episodes=20, seed=0)
        meta_path = folder / "data" / "metadata.json"
        meta = json.loads(meta_path.read_text())
        spec = json.loads(meta["env_spec"])
        meta["env_spec"] = json.dumps({**spec, "id": "trustkw/Point-v0", "kwargs": {"vehicle": "trust_kwmod.Car"}})
        meta_path.write_text(json.dumps(meta))
        flags = ["--algo", "bc", "--steps", "2", "--eval-every", "2", "--eval-episodes", "1", "--final-episodes", "1",
                 "--pi-hidden", "8", "--torch-threads", "1", "--progress", "false", "--tensorboard", "false"]
        line = one_error_line(["offline", "--dataset", str(folder), *flags, "--run-dir", str(tmp_path / "a")], capsys)
        assert ("its env's arguments hold kwargs['vehicle'] = 'trust_kwmod.Car', which could name a module to import "
                "or a file to read; pass --env-id trustkw/Point-v0 to make the env with them") in line
        assert not marker.exists() and not (tmp_path / "a").exists()
        assert main(["offline", "--dataset", str(folder), *flags, "--env-id", "trustkw/Point-v0",
                     "--run-dir", str(tmp_path / "b")]) == 0
        assert marker.exists()
        # the run's folder names the env id, but a folder vouches for nothing: evaluating or resuming it takes the
        # dataset's dotted argument only when the caller names its package
        import dher

        line = one_error_line(["evaluate", str(tmp_path / "b"), "--episodes", "1"], capsys)
        assert ("its env's arguments hold kwargs['vehicle'] = 'trust_kwmod.Car', which could name a module to import "
                f"or a file to read, and {tmp_path / 'b'}'s config does not vouch for them; name its package to import "
                "it: --env-module trust_kwmod (Python: env_module='trust_kwmod')") in line, line
        with pytest.raises(Exception, match="does not vouch"):
            dher.resume_offline(tmp_path / "b", steps=4)
        assert dher.evaluate(tmp_path / "b", episodes=1, env_module="trust_kwmod")["episodes"] == 1
        assert main(["evaluate", str(tmp_path / "b"), "--episodes", "1", "--env-module", "trust_kwmod"]) == 0
        from dher.offline.train import OfflineTrainer

        # a comparison names the id and the dataset: they vouch only when they are the run's own
        with pytest.raises(Exception, match="does not vouch"):
            OfflineTrainer.resume(tmp_path / "b", env_named=("trustkw/Point-v0", str(tmp_path / "other")), progress=False)
        OfflineTrainer.resume(tmp_path / "b", env_named=("trustkw/Point-v0", str(folder)), progress=False).close()
    finally:
        gym.registry.pop("trustkw/Point-v0", None)


def test_a_lock_of_this_process_is_shared_and_a_failed_start_leaves_no_folder(tmp_path):
    a = runio.RunLock(tmp_path / "x")
    b = runio.RunLock(tmp_path / "x")  # the same process: shared
    b.release()
    a.release()
    assert not (tmp_path / "x").exists()  # created by the lock, nothing else in it
    with pytest.raises(Exception):
        Trainer(TrainConfig(**{**TINY, "env_id": "NoSuchEnv-v9"}, epochs=1), tmp_path / "y")
    assert not (tmp_path / "y").exists()
    # a folder of the user's: a refused start leaves it as it was, without a run.lock
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    with pytest.raises(Exception):
        Trainer(TrainConfig(**{**TINY, "env_id": "NoSuchEnv-v9"}, epochs=1), tmp_path / "mine")
    assert [p.name for p in (tmp_path / "mine").iterdir()] == ["notes.txt"]
    # a run in the user's folder keeps its lock file (a run is there)
    tr = Trainer(TrainConfig(**TINY, epochs=1), tmp_path / "mine")
    tr.train()
    tr.close()
    assert (tmp_path / "mine" / runio.LOCK).exists() and (tmp_path / "mine" / "notes.txt").exists()


def test_a_lock_file_removed_while_it_is_taken_is_taken_anew(tmp_path, monkeypatch):
    """A refused start removes the run.lock it made in a user's folder; a process that opened that file
    just before and then locked it would hold the lock of a file no longer there, beside a third one
    locking a new run.lock: the lock is taken again on the file that is there."""
    import os

    real = runio.RunLock._take
    calls = []

    def removed_meanwhile(lock, run_dir):
        fh = real(lock, run_dir)
        calls.append(1)
        if len(calls) == 1:
            os.unlink(lock)  # as the last holder removes it
        return fh

    monkeypatch.setattr(runio.RunLock, "_take", staticmethod(removed_meanwhile))
    (tmp_path / "mine").mkdir()
    lock = runio.RunLock(tmp_path / "mine")
    held = runio._HELD[lock.key][0]
    assert len(calls) == 2 and os.fstat(held.fileno()).st_ino == os.stat(tmp_path / "mine" / runio.LOCK).st_ino
    lock.release()


def test_two_runs_started_in_the_same_second_get_two_default_folders(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    real = time.strftime
    monkeypatch.setattr(time, "strftime", lambda fmt, *t: "20261218-120000" if fmt == "%Y%m%d-%H%M%S" and not t
                        else real(fmt, *t))  # one second for all run folders
    data = point_dataset(tmp_path / "point.hdf5", episodes=20, seed=0)
    cfg = dict(dataset=str(data), algo="bc", steps=2, eval_every=2, eval_episodes=1, final_episodes=1,
               pi_hidden=8, progress=False, tensorboard=False, torch_threads=1)
    dirs = []
    for _ in range(2):
        tr = OfflineTrainer(OfflineConfig(**cfg))
        tr.train(log=lambda *_: None)
        tr.close()
        dirs.append(tr.run_dir)
    assert [str(d) for d in dirs] == ["runs/offline/point-bc-s0-20261218-120000",
                                      "runs/offline/point-bc-s0-20261218-120000-2"]
    assert all((d / "final.json").exists() for d in dirs)
    online = [Trainer(TrainConfig(**TINY, epochs=1)) for _ in range(2)]
    for t in online:
        t.close()
    assert [t.run_dir.name for t in online] == ["dher-PointGoal-v0-s0-20261218-120000",
                                                "dher-PointGoal-v0-s0-20261218-120000-2"]


def _die_on_seed_1(cfg):
    if cfg["seed"] == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.5)
    return cfg["run_dir"]


def test_a_killed_worker_is_reported_and_the_other_runs_finish():
    from dher.compare.pool import execute

    cfgs = [{"seed": s, "run_dir": f"r{s}"} for s in range(4)]
    lines = []
    assert execute(cfgs, _die_on_seed_1, jobs=2, log=lines.append) == ["r0", "r2", "r3"]
    assert any(ln.startswith("interrupted: r1") for ln in lines)


def _interrupted_on_seed_1(cfg):
    """A run that a Ctrl-C to the process group interrupts (seed 1), beside runs that take a while;
    each marks that it started and that it finished."""
    run = Path(cfg["run_dir"])
    (run.parent / f"started-{run.name}").touch()
    if cfg["seed"] == 1:
        raise KeyboardInterrupt
    time.sleep(3.0)
    (run.parent / f"finished-{run.name}").touch()
    return cfg["run_dir"]


def test_a_ctrl_c_stops_the_pool_and_starts_no_further_run(tmp_path):
    """Ctrl-C in a comparison: the interrupt comes out of the pool (the CLI prints one line and exits
    130), the runs still training are stopped rather than left training orphaned, and the runs not
    yet started are never started (the pool went on starting them all before it gave up)."""
    from dher.compare.pool import execute

    cfgs = [{"seed": s, "run_dir": str(tmp_path / f"r{s}")} for s in range(6)]
    with pytest.raises(KeyboardInterrupt):
        execute(cfgs, _interrupted_on_seed_1, jobs=2, log=lambda *_: None)
    time.sleep(4.0)  # longer than a run: one left training would have finished by now
    assert not list(tmp_path.glob("finished-*"))
    assert {p.name for p in tmp_path.glob("started-*")} <= {"started-r0", "started-r1", "started-r2"}


def _slow_run(cfg):
    """A run that takes a while; it marks that it started and that it finished."""
    run = Path(cfg["run_dir"])
    (run.parent / f"started-{run.name}").touch()
    time.sleep(3.0)
    (run.parent / f"finished-{run.name}").touch()
    return cfg["run_dir"]


def test_a_ctrl_c_to_the_comparison_alone_stops_its_runs(tmp_path):
    """Ctrl-C to the comparison's process only (``kill -INT PID``, not its group): its runs' processes
    never see it, yet they are stopped, not left training orphaned, and no further run starts."""
    import os
    import signal
    import threading

    from dher.compare.pool import execute

    cfgs = [{"seed": s, "run_dir": str(tmp_path / f"r{s}")} for s in range(4)]
    stop = threading.Event()

    def ctrl_c_once_both_train():
        deadline = time.monotonic() + 30
        while not stop.is_set() and time.monotonic() < deadline:
            if len(list(tmp_path.glob("started-*"))) == 2:
                os.kill(os.getpid(), signal.SIGINT)
                return
            time.sleep(0.05)

    # Python's own Ctrl-C handler, as in a terminal (a pytest-xdist worker ignores SIGINT)
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    threading.Thread(target=ctrl_c_once_both_train, daemon=True).start()
    try:
        with pytest.raises(KeyboardInterrupt):
            execute(cfgs, _slow_run, jobs=2, log=lambda *_: None)
    finally:
        stop.set()
        signal.signal(signal.SIGINT, before)
    time.sleep(3.5)  # longer than a run: one left training would have finished by now
    assert {p.name for p in tmp_path.glob("started-*")} == {"started-r0", "started-r1"}
    assert not list(tmp_path.glob("finished-*"))


def test_a_ctrl_c_is_one_line_saying_what_is_kept(monkeypatch, capsys):
    import dher.api

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(dher.api, "evaluate", interrupted)
    assert main(["evaluate", "some-run"]) == 130
    assert capsys.readouterr().err.strip() == "dher: interrupted; nothing was recorded"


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


def test_a_dataset_whose_data_lie_in_other_files_is_refused(tmp_path):
    """HDF5 follows external links, external raw storage and virtual datasets silently: a dataset
    received from someone could make dher read any file of this user's into a run's run.json or a
    report (a secret file given as a dataset's 'policy'). Each is refused, naming the key; the same
    dataset with its data inside (as dher writes it) loads, D4RL and Minari alike."""
    import shutil

    import h5py
    import numpy as np

    from dher.offline.datasets import DatasetError, load
    from dher.offline.generate import point_dataset, point_goal_dataset

    secret = tmp_path / "secret.txt"
    secret.write_bytes(b"SECRET-TOKEN-abc123")
    clean = point_dataset(tmp_path / "clean.hdf5", episodes=20, seed=0)
    assert load(clean).metadata["env_id"] == "dher/PointGoal-v0"

    def variant(name, edit):
        path = tmp_path / f"{name}.hdf5"
        shutil.copy(clean, path)
        with h5py.File(path, "a") as f:
            edit(f)
        return path

    def external_raw(f):  # a scalar string whose bytes are the secret file's
        del f["metadata"].attrs["policy"]
        dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
        dcpl.set_external(str(secret).encode(), 0, 19)
        kind = h5py.h5t.C_S1.copy()
        kind.set_size(19)
        h5py.h5d.create(f["metadata"].id, b"policy", kind, h5py.h5s.create(h5py.h5s.SCALAR), dcpl=dcpl)

    def external_link(f):
        other = tmp_path / "other.hdf5"
        with h5py.File(other, "w") as g:
            g["x"] = np.zeros(3)
        f["metadata/extra"] = h5py.ExternalLink(str(other), "/x")

    def virtual(f):
        layout = h5py.VirtualLayout(shape=f["rewards"].shape, dtype=f["rewards"].dtype)
        layout[:] = h5py.VirtualSource(str(clean), "rewards", shape=f["rewards"].shape)
        del f["rewards"]
        f.create_virtual_dataset("rewards", layout)

    for name, edit, said in (("raw", external_raw, "'metadata/policy' is stored in an external file"),
                             ("link", external_link, "'metadata/extra' links to another file"),
                             ("virtual", virtual, "'rewards' is a virtual dataset")):
        with pytest.raises(DatasetError, match=f"{name}.hdf5: {said}"):
            load(variant(name, edit))
    with h5py.File(tmp_path / "raw.hdf5") as f:  # what dher refused to read: h5py reads the secret
        assert f["metadata/policy"][()] == b"SECRET-TOKEN-abc123"
    folder = point_goal_dataset(tmp_path / "ds", episodes=20, seed=0)
    assert len(load(folder).trajectories) == 20
    with h5py.File(folder / "data" / "main_data.hdf5", "a") as f:
        f["episode_0/extra"] = h5py.ExternalLink(str(tmp_path / "other.hdf5"), "/x")
    with pytest.raises(DatasetError, match="'episode_0/extra' links to another file"):
        load(folder)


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
    assert (t.agent.v_miss, t.agent.v_hit) == pytest.approx((-20.0, 0.0))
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
    # the checkpoint holds the epoch that tripped the guard (it is checked after its checkpoint), and says so
    assert f"the checkpoint of epoch {len(rows)}, the epoch that tripped the guard, is kept" in err, err
    # a diverged run stays diverged: resuming it (it could pass the guard and end clean) is refused
    line = one_error_line(["train", "--resume", str(tmp_path / "b"), "--epochs", "9"], capsys)
    assert "diverged (epoch" in line and "never resumed: start it afresh with --overwrite" in line
    import dher

    with pytest.raises(ValueError, match="kept as diverged, never resumed"):
        dher.resume(tmp_path / "b", epochs=9)
    assert (tmp_path / "b" / "diverged.json").exists() and len(runio.read_csv(tmp_path / "b" / "progress.csv")) == len(rows)


def test_brac_diverging_after_its_cloning_says_the_cloning_checkpoint_is_kept(tmp_path):
    from dher.core import guards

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
    import dher

    with pytest.raises(ValueError, match="diverged .* kept as diverged, never resumed"):
        dher.resume_offline(tmp_path / "brac", steps=8)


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


# Every subcommand, with what the reliability table (tests/test_reliability.py) does not hold:
# (arguments, a fragment of the one line); {root}, {data}: the fixture's folder and point dataset.
BAD_MORE = [
    (['offline', '--dataset', '{root}/mini/data/main_data.hdf5', '--run-dir', '{root}/o'],
     'main_data.hdf5 is the data file of a Minari folder: pass the folder'),
    (['offline', '--dataset', '{data}', '--relabel-p', '1.5', '--run-dir', '{root}/o'], '--relabel-p must be in [0, 1], got 1.5'),
    (['offline', '--dataset', '{data}', '--relabel-p', 'nan', '--run-dir', '{root}/o'], '--relabel-p must be a finite number, got nan'),
    (['offline', '--dataset', '{data}', '--window', '0', '--run-dir', '{root}/o'], '--window must be an integer >= 1, got 0'),
    (['offline', '--dataset', '{data}', '--window', 'x', '--run-dir', '{root}/o'], "argument --window: invalid int value: 'x'"),
    (['offline', '--dataset', '{data}', '--goal-top-frac', '0', '--run-dir', '{root}/o'], '--goal-top-frac must be in (0, 1], got 0.0'),
    (['offline', '--dataset', '{data}', '--goal-top-frac', '2', '--run-dir', '{root}/o'], '--goal-top-frac must be in (0, 1], got 2.0'),
    (['offline', '--dataset', '{data}', '--goal-tol', '0', '--run-dir', '{root}/o'], '--goal-tol must be > 0, got 0.0'),
    (['offline', '--dataset', '{data}', '--goal-tol', 'nan', '--run-dir', '{root}/o'], '--goal-tol must be a finite number, got nan'),
    (['offline', '--dataset', '{data}', '--goal-tol', '-1', '--run-dir', '{root}/o'], '--goal-tol must be > 0, got -1.0'),
    (['offline', '--dataset', '{data}', '--goal-reward-weight', 'nan', '--run-dir', '{root}/o'], '--goal-reward-weight must be a finite number, got nan'),
    (['offline', '--dataset', '{data}', '--goal-reward-weight', '-1', '--run-dir', '{root}/o'], '--goal-reward-weight must be >= 0, got -1.0'),
    (['offline', '--dataset', '{data}', '--dh-c', '0', '--run-dir', '{root}/o'], '--dh-c must be in (0, 1], got 0.0'),
    (['offline', '--dataset', '{data}', '--dh-c', '2', '--run-dir', '{root}/o'], '--dh-c must be in (0, 1], got 2.0'),
    (['offline', '--dataset', '{data}', '--dh-min', '-1', '--run-dir', '{root}/o'], '--dh-min must be in [0, --dh-c), got -1.0'),
    (['offline', '--dataset', '{data}', '--dh-min', '2', '--run-dir', '{root}/o'], '--dh-min must be in [0, --dh-c), got 2.0'),
    (['offline', '--dataset', '{data}', '--steps', '0', '--run-dir', '{root}/o'], '--steps must be an integer >= 1, got 0'),
    (['offline', '--dataset', '{data}', '--steps', 'x', '--run-dir', '{root}/o'], "argument --steps: invalid int value: 'x'"),
    (['offline', '--dataset', '{data}', '--batch-size', '0', '--run-dir', '{root}/o'], '--batch-size must be an integer >= 1, got 0'),
    (['offline', '--dataset', '{data}', '--batch-size', '-3', '--run-dir', '{root}/o'], '--batch-size must be an integer >= 1, got -3'),
    (['offline', '--dataset', '{data}', '--eval-every', '0', '--run-dir', '{root}/o'], '--eval-every must be an integer >= 1, got 0'),
    (['offline', '--dataset', '{data}', '--eval-episodes', '0', '--run-dir', '{root}/o'], '--eval-episodes must be an integer >= 1, got 0'),
    (['offline', '--dataset', '{data}', '--final-episodes', '0', '--run-dir', '{root}/o'], '--final-episodes must be an integer >= 1, got 0'),
    (['offline', '--dataset', '{data}', '--eval-seed', '-1', '--run-dir', '{root}/o'], '--eval-seed must be an integer >= 0, got -1'),
    (['offline', '--dataset', '{data}', '--max-episode-steps', '0', '--run-dir', '{root}/o'], '--max-episode-steps must be an integer >= 1 or auto, got 0'),
    (['offline', '--dataset', '{data}', '--seed', '-1', '--run-dir', '{root}/o'], '--seed must be an integer >= 0, got -1'),
    (['offline', '--dataset', '{data}', '--seed', '1.5', '--run-dir', '{root}/o'], "argument --seed: invalid int value: '1.5'"),
    (['offline', '--dataset', '{data}', '--torch-threads', '0', '--run-dir', '{root}/o'], '--torch-threads must be an integer >= 1 or auto, got 0'),
    (['offline', '--dataset', '{data}', '--algo', 'sac', '--run-dir', '{root}/o'], "--algo must be one of bc, brac, bcq, bear, got 'sac'"),
    (['offline', '--dataset', '{data}', '--tau', '2', '--run-dir', '{root}/o'], '--tau must be in (0, 1], got 2.0'),
    (['offline', '--dataset', '{data}', '--tau', 'nan', '--run-dir', '{root}/o'], '--tau must be a finite number, got nan'),
    (['offline', '--dataset', '{data}', '--q-hidden', '0', '--run-dir', '{root}/o'], '--q-hidden must be an integer >= 1, got 0'),
    (['offline', '--dataset', '{data}', '--pi-hidden', '0', '--run-dir', '{root}/o'], '--pi-hidden must be an integer >= 1, got 0'),
    (['offline', '--dataset', '{data}', '--pi-hidden', '1000000', '--run-dir', '{root}/o'], '--pi-hidden 1000000, --q-hidden 300, --vae-hidden 750 and --'),
    (['offline', '--dataset', '{data}', '--lr-q', '0', '--run-dir', '{root}/o'], '--lr-q must be > 0, got 0.0'),
    (['offline', '--dataset', '{data}', '--lr-q', 'nan', '--run-dir', '{root}/o'], '--lr-q must be a finite number, got nan'),
    (['offline', '--dataset', '{data}', '--lr-pi', '0', '--run-dir', '{root}/o'], '--lr-pi must be > 0, got 0.0'),
    (['offline', '--dataset', '{data}', '--lr-bc', '-1', '--run-dir', '{root}/o'], '--lr-bc must be > 0, got -1.0'),
    (['offline', '--dataset', '{data}', '--n-q', '0', '--run-dir', '{root}/o'], '--n-q must be an integer >= 1, got 0'),
    (['offline', '--dataset', '{data}', '--kl-samples', '0', '--run-dir', '{root}/o'], '--kl-samples must be an integer >= 1, got 0'),
    (['offline', '--dataset', '{data}', '--warm-start', '-1', '--run-dir', '{root}/o'], '--warm-start must be an integer >= 0, got -1'),
    (['offline', '--dataset', '{data}', '--bc-steps', '-1', '--run-dir', '{root}/o'], '--bc-steps must be an integer >= 0, got -1'),
    (['offline', '--dataset', '{data}', '--bcq-phi', '-1', '--run-dir', '{root}/o'], '--bcq-phi must be > 0, got -1.0'),
    (['offline', '--dataset', '{data}', '--bcq-phi', 'nan', '--run-dir', '{root}/o'], '--bcq-phi must be a finite number, got nan'),
    (['offline', '--dataset', '{data}', '--lam', '2', '--run-dir', '{root}/o'], '--lam must be in [0, 1], got 2.0'),
    (['offline', '--dataset', '{data}', '--lam', 'nan', '--run-dir', '{root}/o'], '--lam must be a finite number, got nan'),
    (['offline', '--dataset', '{data}', '--n-action-samples', '0', '--run-dir', '{root}/o'], '--n-action-samples must be an integer >= 1, got 0'),
    (['offline', '--dataset', '{data}', '--vae-hidden', '0', '--run-dir', '{root}/o'], '--vae-hidden must be an integer >= 1, got 0'),
    (['offline', '--dataset', '{data}', '--mmd-sigma', '0', '--run-dir', '{root}/o'], '--mmd-sigma must be > 0, got 0.0'),
    (['offline', '--dataset', '{data}', '--mmd-sigma', 'nan', '--run-dir', '{root}/o'], '--mmd-sigma must be a finite number, got nan'),
    (['offline', '--dataset', '{data}', '--mmd-samples', '0', '--run-dir', '{root}/o'], '--mmd-samples must be an integer >= 1, got 0'),
    (['offline', '--dataset', '{data}', '--mmd-epsilon', 'nan', '--run-dir', '{root}/o'], '--mmd-epsilon must be a finite number, got nan'),
    (['offline', '--dataset', '{data}', '--mmd-epsilon', '-1', '--run-dir', '{root}/o'], '--mmd-epsilon must be > 0, got -1.0'),
    (['offline', '--dataset', '{data}', '--correction', 'foo', '--run-dir', '{root}/o'], "--correction must be one of her, decayed, got 'foo'"),
    (['offline', '--dataset', '{data}', '--goal-conditioned', 'maybe', '--run-dir', '{root}/o'], "argument --goal-conditioned: expected true or false, got 'ma"),
    (['offline', '--dataset', '{data}', '--progress', 'maybe', '--run-dir', '{root}/o'], "argument --progress: expected true or false, got 'maybe'"),
    (['offline', '--dataset', '{data}', '--dh-value-penalty', 'maybe', '--run-dir', '{root}/o'], "argument --dh-value-penalty: expected true or false, got 'ma"),
    (['generate', '--env', 'hopper', '--start-steps', '-1', '--out-dir', '{root}/g'], '--start-steps must be an integer >= 0, got -1'),
    (['generate', '--env', 'hopper', '--eval-every', '0', '--out-dir', '{root}/g'], '--eval-every must be an integer >= 1, got 0'),
    (['generate', '--env', 'hopper', '--eval-episodes', '0', '--out-dir', '{root}/g'], '--eval-episodes must be an integer >= 1, got 0'),
    (['generate', '--env', 'point', '--dataset-steps', '100', '--out-dir', '{root}/g'], '--env point makes its one dataset directly (200 episodes, no SAC): --dataset-steps does not apply to it'),
    (['generate', '--env', 'hopper', '--medium-return', 'nan', '--out-dir', '{root}/g'], '--medium-return must be a finite number, got nan'),
    (['generate', '--env', 'hopper', '--dataset-steps', '0', '--out-dir', '{root}/g'], '--dataset-steps must be an integer >= 1, got 0'),
    (['generate', '--env', 'hopper', '--seed', '-1', '--out-dir', '{root}/g'], '--seed must be an integer >= 0, got -1'),
    (['generate', '--env', 'hopper', '--hidden', '0', '--out-dir', '{root}/g'], '--hidden must be an integer >= 1, got 0'),
    (['generate', '--env', 'hopper', '--layers', '0', '--out-dir', '{root}/g'], '--layers must be an integer >= 1, got 0'),
    (['generate', '--env', 'hopper', '--lr', '0', '--out-dir', '{root}/g'], '--lr must be > 0, got 0.0'),
    (['generate', '--env', 'hopper', '--lr', 'nan', '--out-dir', '{root}/g'], '--lr must be a finite number, got nan'),
    (['generate', '--env', 'hopper', '--gamma', '1.5', '--out-dir', '{root}/g'], '--gamma must be in [0, 1), got 1.5'),
    (['generate', '--env', 'hopper', '--tau', '2', '--out-dir', '{root}/g'], '--tau must be in (0, 1], got 2.0'),
    (['generate', '--env', 'hopper', '--batch-size', '0', '--out-dir', '{root}/g'], '--batch-size must be an integer >= 1, got 0'),
    (['generate', '--env', 'hopper', '--init-alpha', '0', '--out-dir', '{root}/g'], '--init-alpha must be > 0, got 0.0'),
    (['generate', '--env', 'hopper', '--init-alpha', 'nan', '--out-dir', '{root}/g'], '--init-alpha must be a finite number, got nan'),
    (['evaluate', '{root}/nope'], '/nope does not exist'),
    (['evaluate', '{root}'], ' is not a dher run directory (no config.json)'),
    (['evaluate', '{data}'], 'point.hdf5 is a file, not a run folder'),
    (['evaluate', '{root}/o', '--seed', '-1'], '--seed must be an integer >= 0, got -1'),
    (['evaluate'], 'the following arguments are required: run_dir'),
    (['evaluate', '{root}/x', '--episodes', 'x'], "argument --episodes: invalid int value: 'x'"),
    (['compare', '--env-id', 'NoEnv-v0', '--runs-root', '{root}/c'], "unknown env id 'NoEnv-v0' (a goal env of your own: --env-mo"),
    (['compare', '--env-id', 'CartPole-v1', '--runs-root', '{root}/c'], 'CartPole-v1 is not a goal env: its observation must be a dic'),
    (['compare', '--env-id', 'dher/PointGoal-v0', '--epochs', '0', '--runs-root', '{root}/c'], '--epochs must be an integer >= 1, got 0'),
    (['compare', '--env-id', 'dher/PointGoal-v0', '--seeds', '-1', '--runs-root', '{root}/c'], '--seed must be an integer >= 0, got -1'),
    (['compare', '--env-id', 'dher/PointGoal-v0', '--set', 'lr_actor=abc', '--runs-root', '{root}/c'], "--set lr_actor=abc: lr_actor takes a number, not 'abc'"),
    (['compare', '--env-id', 'dher/PointGoal-v0', '--set', 'lr_actor=0', '--runs-root', '{root}/c'], '--lr-actor must be > 0, got 0.0'),
    (['compare', '--env-id', 'dher/PointGoal-v0', '--ray', 'auto', '--runs-root', '{root}/c'], "--ray needs Ray, which is not installed: pip install 'ray==2"),
    (['compare'], 'the following arguments are required: --env-id'),
    (['compare', '--env-id', 'dher/PointGoal-v0', '--variants', '', '--runs-root', '{root}/c'], "unknown variants ['']; choose from ['archer', 'archer_3', 'b"),
    (['offline-compare', '--datasets-dir', '{root}/none'], 'generate it with dher generate --env hopper --out-dir '),
    (['offline-compare', '--datasets-dir', '{root}/none', '--envs', 'hoper'],
     '--envs hoper is no env dher generates (hopper, halfcheetah, walker2d, point): did you mean hopper?'),
    (['offline-compare', '--methods', 'foo'], "unknown methods ['foo']; choose from ['bc', 'bcq', 'bear', '"),
    (['offline-compare', '--jobs', '0'], '--jobs must be an integer >= 1, got 0'),
    (['offline-compare', '--set', 'nofield=1'], "--set nofield=1: no config field 'nofield'"),
    (['offline-compare', '--set', 'alpha=x'], "--set alpha=x: alpha takes a number, not 'x'"),
    (['offline-compare', '--subsets', '../x'], "'../x' is not an env or subset name (a plain name, no path p"),
    (['offline-compare', '--seeds', '1', '1'], '--seeds names 1 twice'),
    (['offline-compare', '--envs', 'hopper', 'hopper'], "--envs names 'hopper' twice"),
    (['offline-compare', '--set', 'run_dir=x'], '--set run_dir=x: run_dir is set by --runs-root, not by --set'),
    (['offline', '--dataset', '{data}', '--env-id', 'Hopper-v5', '--run-dir', '{root}/o'], "Hopper-v5 does not match the dataset's env dher/PointGoal-v0"),
    (['offline', '--resume', '{root}/nope'], 'nope: no such run folder'),
    (['offline', '--resume', '{root}'], 'no checkpoint in'),
    (['generate', '--rebuild-from', '{root}/nope', '--env', 'hopper'], "is missing: rebuild needs a generation's policies.pt and rep"),
    (['train', '--resume', '{root}/nope'], '/nope does not exist'),
    (['train', '--env-module', 'no_such_module_x', '--env-id', 'x/Y-v0'], "cannot import env module 'no_such_module_x': No module named"),
    (['train', '--env-id', 'no_such_mod:x/Y-v0'], "cannot import env module 'no_such_mod': No module named 'no_"),
    (['train', '--reward-range', 'abc'], "--reward-range must be auto or LO,HI (e.g. -1,0), got 'abc'"),
    (['train', '--reward-range', '0,-1'], "--reward-range needs finite LO < HI, got '0,-1'"),
    (['train', '--success-key', ''], "FetchPush-v4: --success-key '' is not in the env's info (it"),
    (['train', '--n-workers', '0'], '--n-workers must be an integer >= 1, got 0'),
    (['train', '--n-cycles', '0'], '--n-cycles must be an integer >= 1, got 0'),
    (['train', '--batch-size', '0'], '--batch-size must be an integer >= 1, got 0'),
    (['train', '--buffer-size', '0'], '--buffer-size must be an integer >= 1, got 0'),
    (['train', '--replay-k', '-1'], '--replay-k must be >= 0, got -1.0'),
    (['train', '--hidden', '0'], '--hidden must be an integer >= 1, got 0'),
    (['train', '--layers', '0'], '--layers must be an integer >= 1, got 0'),
    (['train', '--dh-bootstrap', 'x'], "--dh-bootstrap must be one of compound, once, got 'x'"),
    (['train', '--dh-frame', 'x'], "--dh-frame must be one of literal, shifted, got 'x'"),
    (['train', '--dh-segment', 'x'], "--dh-segment must be one of to_goal, step, episode, got 'x'"),
    (['train', '--dh-density', 'x'], "--dh-density must be one of gaussian, mixture, scaled, got '"),
    (['train', '--dh-reduce', 'x'], "--dh-reduce must be one of sum, mean, got 'x'"),
    (['train', '--dh-timing', 'x'], "--dh-timing must be one of sample, store, got 'x'"),
    (['train', '--bher-mode', 'x'], "--bher-mode must be one of projection, multiply, got 'x'"),
    (['train', '--bher-r-bias', 'nan'], '--bher-r-bias must be a finite number, got nan'),
    (['train', '--mep-temperature', 'nan'], '--mep-temperature must be a finite number, got nan'),
    (['train', '--diagnostic-pairs', '-1'], '--diagnostic-pairs must be an integer >= 0, got -1'),
    (['train', '--diagnostic-horizon', '-2'], '--diagnostic-horizon must be -1, 0 or a number of steps, got'),
    (['train', '--max-episode-steps', '0'], '--max-episode-steps must be an integer >= 1 or auto, got 0'),
    (['train', '--rollouts-per-worker', '0'], '--rollouts-per-worker must be an integer >= 1, got 0'),
    (['train', '--q-range-tolerance', '-1'], '--q-range-tolerance must be >= 0, got -1.0'),
    (['train', '--q-range-patience', '-1'], '--q-range-patience must be an integer >= 0, got -1'),
    (['train', '--policy-noise', 'nan'], '--policy-noise must be a finite number, got nan'),
    (['train', '--noise-clip', '-1'], '--noise-clip must be >= 0, got -1.0'),
    (['train', '--filtered-max-rounds', '-1'], '--filtered-max-rounds must be an integer >= 0, got -1'),
    (['train', '--filtered-resample', 'bogus'], "--filtered-resample must be one of row, goal, got 'bogus'"),
    (['offline', '--env-module', 'm'], "--env-module goes with --resume"),
    (['train', '--diagnostic-draw', 'x'], "--diagnostic-draw must be one of own, sampler, got 'x'"),
    (['train', '--cher-candidates', '0'], '--cher-keep must lie in 1..--cher-candidates (0), got 64'),
    (['train', '--dh-temperature', '0'], '--dh-temperature must be > 0, got 0.0'),
    (['train', '--archer-lambda-hindsight', '0'], '--archer-lambda-hindsight must be > 0, got 0.0'),
    (['train', '--bher-clip-high', 'nan'], '--bher-clip-high must be a finite number, got nan'),
    (['train', '--dh-precision', 'x'], "--dh-precision must be one of fp32, bf16, got 'x'"),
    (['train', '--overlap', 'maybe'], "argument --overlap: expected true or false, got 'maybe'"),
    (['train', '--nope'], 'unrecognized arguments: --nope'),
    (['offline', '--dataset', '{root}/nope.hdf5', '--steps', '10'], "nope.hdf5: no such file"),  # before --steps
    (['compare', '--env-id', 'dher/PointGoal-v0', '--variants', 'her', '--seeds', '0', '--set', 'n_cycles',
      '--status', '--runs-root', '{root}/c'], "--set n_cycles: give FIELD=VALUE (e.g. --set n_cycles=10)"),
    (['train', '--resume', '{data}'], "point.hdf5 is a file, not a run folder"),
    (['compare', '--env-id', 'CartPole-v1', '--status', '--runs-root', '{root}/c'], 'CartPole-v1 is not a goal env'),
    (['offline', '--resume', '{good}', '--steps', '5'], "is an online run: dher train --resume "),  # the CLI's form
    (['generate', '--env', 'point', '--out-dir', '/proc/dher-x'], 'dher: error: cannot create /proc/dher-x/point: No such file'),  # not [Errno 2]
    (['generate', '--env', 'point', '--out-dir', '{root}/g3', '--total-steps', '50'],
     "--env point makes its one dataset directly (200 episodes, no SAC): --total-steps does not apply"),
    (['compare', '--env-id', 'dher/PointGoal-v0', '--variants', 'her', '--seeds', '0', '--set', 'n_cycles=one',
      '--status', '--runs-root', '{root}/c'], "--set n_cycles=one: n_cycles takes an integer, not 'one'"),
]

# the report tools: (tool, arguments, fragment); --out {root}/report.md is added where none is given
REPORTS = [
    ("plots", ["table", "{root}/missing"], "no such folder"),
    ("plots", ["table", "{data}"], "not a folder"),
    ("plots", ["table", "{root}"], "is not a dher run folder (no config.json)"),
    ("plots", ["table", "{good}", "--key", "nokey"], "no run logs the column 'nokey'"),
    ("plots", ["curves", "{good}", "--key", "nokey", "--out", "{root}/c.png"], "no run logs the column 'nokey'"),
    ("plots", ["curves", "{good}", "--out", "{root}/c.md"], "curves draws a figure, so --out ends in .png, .pdf"),
    ("plots", ["table", "{good}", "--out", "{root}/t.png"], "table writes a markdown table, so --out ends in .md"),
    ("plots", ["table", "{good}", "--out", "{data}/t.md"], "point.hdf5 is a file, not a folder"),
    ("plots", ["table", "{runs_root}"], "(no config.json); it holds run folders (good): pass them"),
    ("plots", ["curves", "{good}", "--out", "/sys/dher-nodir/x.png"], "/sys/dher-nodir"),
    ("plots", ["table", "{garbage_csv}"], "cannot be read"),
    ("plots", ["table", "{garbage_cfg}"], "is not valid JSON"),
    ("plots", ["table", "{list_cfg}"], "does not hold a config object"),
    ("plots", ["figure2", "{good}", "--out", "{root}/f.png"], "train with --diagnostic-pairs N (e.g. 20)"),
    ("plots", ["figure2-table", "{good}"], "no run logs the column 'diag_q'"),
    ("plots", ["table", "{loop}"], "no such folder"),
    ("plots", ["table", "{good}", "{off}"], "online and offline runs in one report"),
    ("plots", ["table4", "{off}"], "table4 reads online runs"),
    ("plots", ["paired", "{good}", "--baseline", "X"], "no run labelled 'X'"),
    ("plots", ["nokind", "{good}"], "invalid choice"),
    ("report", ["table7", "{good}"], "is an online run"),
    ("report", ["table7", "{root}/missing"], "no such folder"),
    ("report", ["figure6", "{good}", "--out", "{root}/f.png"], "is an online run"),
    ("report", ["figure6", "{off}", "--env", "point", "--out", "{root}/f.png"], "no Figure 6"),
    ("report", ["datasets", "{root}/missing"], "no such folder"),
    ("report", ["table7", "{badname}"], "its name is not <env>-<subset>-<method>-s<seed>"),
    ("report", ["table7", "{garbage_cfg}"], "is not valid JSON"),
    ("report", ["datasets", "{corrupt}"], "corrupt"),
    ("report", ["datasets", "{runs_root}"], "no dataset under it"),
    ("report", ["table7", "{off_root}"], "is not a run folder; it holds run folders (off): pass them"),
    ("report", ["table7", "{off}", "--out", "{root}/t.png"], "table7 writes a markdown table, so --out ends in .md"),
    ("report", ["figure6", "{off}", "--out", "{root}/f.md"], "figure6 draws a figure, so --out ends in .png"),
]


@pytest.fixture(scope="module")
def bad_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")
    good = root / "good"
    tiny_run(good)
    data = point_dataset(root / "point.hdf5", episodes=20, seed=0)
    off = root / "off"
    tr = OfflineTrainer(OfflineConfig(dataset=str(data), algo="bc", steps=2, eval_every=2, eval_episodes=1,
                                      final_episodes=1, pi_hidden=8, run_dir=str(off), progress=False,
                                      tensorboard=False, torch_threads=1))
    tr.train(log=lambda *_: None)
    tr.close()
    paths = {"root": root, "good": good, "data": data, "off": off, "runs_root": root / "runs_root",
             "off_root": root / "off_root"}
    shutil.copytree(off, root / "off_root" / "off")  # a folder of offline run folders, given as one
    (root / "runs_root").mkdir()  # a folder of run folders (dher compare's --runs-root), given as one
    shutil.copytree(good, root / "runs_root" / "good")
    for name, cfg, csv_text in (("garbage_csv", None, "epoch,test_success\n1,abc\n"),
                                ("garbage_cfg", "{not json", None), ("list_cfg", "[1, 2]", None)):
        d = root / name
        shutil.copytree(good, d)
        if cfg is not None:
            (d / "config.json").write_text(cfg)
        if csv_text is not None:
            (d / "progress.csv").write_text(csv_text)
        paths[name] = d
    (root / "loop").symlink_to(root / "loop")
    paths["loop"] = root / "loop"
    (root / "oddname").mkdir()
    paths["badname"] = root / "oddname"
    (root / "corrupt" / "hopper").mkdir(parents=True)
    (root / "corrupt" / "hopper" / "hopper-medium.hdf5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 40)
    paths["corrupt"] = root / "corrupt"
    (root / "mini" / "data").mkdir(parents=True)  # a Minari folder's data file, given instead of the folder
    shutil.copy(data, root / "mini" / "data" / "main_data.hdf5")
    (root / "mini" / "data" / "metadata.json").write_text("{}")
    return paths


def _tree(*dirs):
    return {str(p) for d in dirs for p in Path(d).rglob("*") if not p.is_symlink()}


def _run_tool(tool, argv):
    from dher.offline.report import main as report_main
    from dher.plots import main as plots_main

    if tool == "dher":
        return main(argv)
    try:
        (plots_main if tool == "plots" else report_main)(argv)
        return 0
    except SystemExit as exc:
        return exc.code


CASES = [("dher", a, f) for a, f in BAD_MORE] + [
    (tool, a if "--out" in a else [*a, "--out", "{root}/report.md"], f) for tool, a, f in REPORTS]


@pytest.mark.parametrize("tool,argv,fragment", CASES, ids=[f"{t} " + " ".join(a)[:60] for t, a, _ in CASES])
def test_every_bad_input_is_one_line_and_writes_nothing(bad_root, tool, argv, fragment, capsys, tmp_path,
                                                         monkeypatch):
    monkeypatch.chdir(tmp_path)  # a command that writes under its working folder would show here
    argv = [a.format(**{k: str(v) for k, v in bad_root.items()}) for a in argv]
    before = _tree(bad_root["root"], tmp_path)
    try:
        code = _run_tool(tool, argv)
    except SystemExit as exc:  # argparse errors
        code = exc.code
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith("dher: error: ") and "Traceback" not in err and fragment in lines[0], lines[0]
    assert _tree(bad_root["root"], tmp_path) == before


KILL_SCRIPT = """
import os, signal, sys
from dher.core import runio
which, nth, kind, run, data = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5]
real = getattr(runio, which)
calls = []
def write_then_die(*a, **k):
    real(*a, **k)
    calls.append(1)
    if len(calls) == nth:
        os.kill(os.getpid(), signal.SIGKILL)
setattr(runio, which, write_then_die)
if kind == "online":
    from dher.online.config import TrainConfig
    from dher.online.train import Trainer
    Trainer(TrainConfig(**%r, epochs=3), run).train()
else:
    from dher.offline.train import OfflineConfig, OfflineTrainer
    OfflineTrainer(OfflineConfig(dataset=data, algo="bc", steps=6, eval_every=2, eval_episodes=1, final_episodes=1,
                                 pi_hidden=8, run_dir=run, progress=False, tensorboard=False,
                                 torch_threads=1)).train(log=lambda *_: None)
""" % (TINY,)


@pytest.mark.parametrize("kind", ["online", "offline"])
@pytest.mark.parametrize("which,nth", [("write_json", 1), ("write_json", 2), ("atomic_torch_save", 1),
                                       ("atomic_torch_save", 3), ("write_csv", 2), ("plot_curve", 2),
                                       ("plot_curve", 3)])
def test_a_kill_right_after_any_file_a_run_writes_loses_nothing(tmp_path, kind, which, nth):
    """SIGKILL right after the nth write of one kind of file (config.json / run.json, the checkpoint,
    progress.csv, curve.png), then resume: the run ends with every epoch (offline: evaluation) in
    the log exactly once, the same rows as the checkpoint's history, and its curve."""
    data = point_dataset(tmp_path / "point.hdf5", episodes=20, seed=0)
    run = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-c", KILL_SCRIPT, which, str(nth), kind, str(run), str(data)],
                          capture_output=True, text=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    if kind == "online":
        t = Trainer.resume(run, progress=False) if (run / runio.CHECKPOINT).exists() else \
            Trainer(TrainConfig(**TINY, epochs=3), run, overwrite=True)
        t.train()
        t.close()
        key, n = "epoch", 3
    else:
        if (run / runio.CHECKPOINT).exists():
            t = OfflineTrainer.resume(run, progress=False)
        else:
            t = OfflineTrainer(OfflineConfig(dataset=str(data), algo="bc", steps=6, eval_every=2, eval_episodes=1,
                                             final_episodes=1, pi_hidden=8, run_dir=str(run), progress=False,
                                             tensorboard=False, torch_threads=1), overwrite=True)
        t.train(log=lambda *_: None)
        t.close()
        key, n = "step", 3
    rows = runio.read_csv(run / "progress.csv")
    history = runio.load_checkpoint(run)["history"]
    assert [r[key] for r in rows] == [float(h[key]) for h in history]
    assert len(rows) == n and len({r[key] for r in rows}) == n and (run / "curve.png").exists()


def test_recorded_actions_holding_objects_are_refused(tmp_path, capsys):
    """replay_actions.npz is read without pickle: an array of Python objects (a pickle inside) is
    refused, never loaded."""
    src = tmp_path / "gen"
    shutil.copytree(Path(__file__).resolve().parents[1] / "results" / "datasets" / "hopper", src)
    marker = tmp_path / "ran"
    np.savez(src / "replay_actions.npz", actions=np.array([Payload(marker)], dtype=object), seed=0)
    line = one_error_line(["generate", "--env", "hopper", "--rebuild-from", str(src), "--out-dir",
                           str(tmp_path / "ds")], capsys)
    assert "replay_actions.npz cannot be read" in line and not marker.exists()


def test_env_worker_processes_do_not_hold_the_runs_lock(tmp_path):
    """A run with env worker processes (forked, so they inherit its open files) is killed; its
    folder is free at once, even before the workers notice and exit."""
    run = tmp_path / "run"
    script = textwrap.dedent(f"""
        import os, signal, time
        from dher.online.config import TrainConfig
        from dher.online.train import Trainer
        t = Trainer(TrainConfig(**{{**{TINY!r}, "env_procs": 2, "n_workers": 2}}, epochs=1), {str(run)!r})
        print("built", flush=True)
        time.sleep(60)""")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "built"
        children = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
        assert children, "the run has an env worker process"
        for pid in children:
            os.kill(int(pid), signal.SIGSTOP)  # a worker that cannot exit yet
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        lock = runio.RunLock(run)  # free although the stopped worker still lives
        lock.release()
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in locals().get("children", []):
            with __import__("contextlib").suppress(ProcessLookupError):
                os.kill(int(pid), signal.SIGKILL)


def test_an_offline_checkpoint_in_an_online_run_is_one_line(tmp_path, finished, capsys):
    off = tiny_offline_run(tmp_path)
    run = tmp_path / "mixed"
    shutil.copytree(finished, run)
    shutil.copy(off / runio.CHECKPOINT, run / runio.CHECKPOINT)
    line = one_error_line(["train", "--resume", str(run)], capsys)
    assert "is an offline run's (it names a dataset)" in line


def test_an_offline_resume_on_other_data_is_refused(tmp_path, capsys):
    """A run records its data's fingerprint (run.json, checkpoint); a resume whose dataset file now
    holds other data is refused with both fingerprints named, and the same data resumes."""
    from dher.offline.datasets import fingerprint, load

    run = tiny_offline_run(tmp_path)
    data = tmp_path / "point.hdf5"
    recorded = json.loads((run / "run.json").read_text())["dataset"]
    assert recorded == fingerprint(load(data)) and recorded["episodes"] == 20
    assert recorded["transitions"] == sum(len(t) for t in load(data).trajectories)
    before = (run / "progress.csv").read_bytes()
    point_dataset(data, episodes=30, seed=7, overwrite=True)  # same path, other data
    line = one_error_line(["offline", "--resume", str(run), "--steps", "4"], capsys)
    assert f"{data} is not the data {run} was trained on (20 episodes" in line and "30, " in line
    assert (run / "progress.csv").read_bytes() == before
    assert json.loads((run / "run.json").read_text())["dataset"] == recorded  # the record of the data stays
    point_dataset(data, episodes=20, seed=0, overwrite=True)  # the same data again, written anew
    OfflineTrainer.resume(run, steps=4, progress=False).close()


def test_the_fingerprint_sees_every_array_and_only_the_data():
    from dher.offline.datasets import Dataset, Trajectory, fingerprint

    def ds(obs_last=1.0, ag=None, meta=None):
        t = Trajectory(observations=np.array([[0.0], [obs_last]], np.float32), actions=np.zeros((1, 1), np.float32),
                       rewards=np.zeros(1, np.float32), terminations=np.zeros(1, bool), truncations=np.ones(1, bool),
                       achieved_goals=ag)
        return Dataset([t], meta or {})

    base = fingerprint(ds())
    assert base["episodes"] == 1 and base["transitions"] == 1 and len(base["sha256"]) == 64
    assert fingerprint(ds(meta={"note": "other metadata"})) == base  # the data, not its description
    assert fingerprint(ds(obs_last=2.0))["sha256"] != base["sha256"]
    assert fingerprint(ds(ag=np.zeros((2, 1), np.float32)))["sha256"] != base["sha256"]
    t = ds().trajectories[0]
    t.observations = t.observations.astype(np.float64)  # same values, another dtype
    assert fingerprint(Dataset([t]))["sha256"] != base["sha256"]


def test_a_file_written_atomically_is_whole_or_the_old_one(tmp_path):
    """runio.atomic_write (config.json, run.json, progress.csv, a generation's files): a write that
    fails half-way leaves the old file as it was and no temporary file."""
    path = tmp_path / "f.json"
    runio.write_json(path, {"a": 1})

    def half(fh):
        fh.write('{"a": 2, ')
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space left"):
        runio.atomic_write(path, half)
    assert json.loads(path.read_text()) == {"a": 1} and [p.name for p in tmp_path.iterdir()] == ["f.json"]


def test_a_minari_dataset_rewritten_and_interrupted_half_way_stays_whole(tmp_path, monkeypatch):
    """A regeneration of a Minari folder that stops at its 50th episode (an error here; a kill meets
    the same renames) leaves the previous dataset loading as it was, and no temporary file."""
    import h5py

    from dher.offline.datasets import fingerprint, load
    from dher.offline.generate import point_goal_dataset

    folder = point_goal_dataset(tmp_path / "ds", episodes=80, seed=0)
    before = fingerprint(load(folder))
    real = h5py.Group.create_group
    calls = {"n": 0}

    def create_group(self, name, *a, **kw):
        calls["n"] += 1
        if calls["n"] == 50 * 3:  # three groups an episode: the episode, its observations, its infos
            raise KeyboardInterrupt
        return real(self, name, *a, **kw)

    monkeypatch.setattr(h5py.Group, "create_group", create_group)
    with pytest.raises(KeyboardInterrupt):
        point_goal_dataset(tmp_path / "ds", episodes=120, seed=1, overwrite=True)
    monkeypatch.undo()
    assert fingerprint(load(folder)) == before
    assert sorted(p.name for p in (folder / "data").iterdir()) == ["main_data.hdf5", "metadata.json"]
    point_goal_dataset(tmp_path / "ds", episodes=120, seed=1, overwrite=True)  # uninterrupted, it replaces the old one
    assert fingerprint(load(folder))["episodes"] == 120


def test_a_minari_rewrite_whose_metadata_cannot_be_written_leaves_the_old_dataset(tmp_path):
    """Metadata JSON cannot hold (a key that is not a string) fails before either rename: the old
    data and the old metadata stay together, and no temporary file is left."""
    from dher.offline.datasets import Trajectory, fingerprint, load, write_minari

    def trajs(n):
        return [Trajectory(np.zeros((4, 3), np.float32) + i, np.zeros((3, 2), np.float32), np.zeros(3, np.float32),
                           np.zeros(3, bool), np.r_[False, False, True]) for i in range(n)]

    write_minari(tmp_path / "ds", trajs(2), {"dataset_id": "old"})
    before = fingerprint(load(tmp_path / "ds"))
    meta = (tmp_path / "ds" / "data" / "metadata.json").read_text()
    with pytest.raises(TypeError):
        write_minari(tmp_path / "ds", trajs(5), {"dataset_id": "new", ("not", "a string"): 1})
    assert fingerprint(load(tmp_path / "ds")) == before
    assert (tmp_path / "ds" / "data" / "metadata.json").read_text() == meta
    assert sorted(p.name for p in (tmp_path / "ds" / "data").iterdir()) == ["main_data.hdf5", "metadata.json"]


def test_a_minari_rewrite_killed_between_its_two_renames_is_refused_not_read(tmp_path, monkeypatch):
    """A kill after the new main_data.hdf5 is renamed in but before metadata.json is leaves new data
    beside old metadata (old reference returns, old recipe): reading it is refused, by the write id
    both files carry, instead of scoring with the wrong metadata.  A metadata.json copied in from
    another dataset is refused the same way; a folder written whole reads."""
    from dher.core import runio
    from dher.offline.datasets import DatasetError, Trajectory, load, write_minari

    def trajs(n, v):
        return [Trajectory(np.full((4, 3), v, np.float32), np.zeros((3, 2), np.float32), np.zeros(3, np.float32),
                           np.zeros(3, bool), np.r_[False, False, True]) for _ in range(n)]

    write_minari(tmp_path / "ds", trajs(2, 0.0), {"dataset_id": "old", "local_expert_return": 1.0})
    write_minari(tmp_path / "other", trajs(2, 1.0), {"dataset_id": "other"})
    assert len(load(tmp_path / "ds").trajectories) == 2 and len(load(tmp_path / "other").trajectories) == 2

    def killed(path, write, mode="w"):
        raise KeyboardInterrupt  # between the data's rename and the metadata's

    monkeypatch.setattr(runio, "atomic_write", killed)
    with pytest.raises(KeyboardInterrupt):
        write_minari(tmp_path / "ds", trajs(2, 5.0), {"dataset_id": "new", "local_expert_return": 9.0})
    monkeypatch.undo()
    with pytest.raises(DatasetError, match="come from two different writes"):
        load(tmp_path / "ds")
    meta = tmp_path / "other" / "data" / "metadata.json"
    meta.write_text((tmp_path / "ds" / "data" / "metadata.json").read_text())
    with pytest.raises(DatasetError, match="come from two different writes"):
        load(tmp_path / "other")
    write_minari(tmp_path / "ds", trajs(2, 5.0), {"dataset_id": "new", "local_expert_return": 9.0})
    ds = load(tmp_path / "ds")
    assert ds.metadata["local_expert_return"] == 9.0 and float(ds.trajectories[0].observations[0, 0]) == 5.0
    # a folder written before the id (its metadata has none), rewritten and killed the same way
    meta = tmp_path / "ds" / "data" / "metadata.json"
    old = json.loads(meta.read_text())
    del old["dher_write_id"]
    meta.write_text(json.dumps(old))
    monkeypatch.setattr(runio, "atomic_write", killed)
    with pytest.raises(KeyboardInterrupt):
        write_minari(tmp_path / "ds", trajs(2, 7.0), {"dataset_id": "newer"})
    monkeypatch.undo()
    with pytest.raises(DatasetError, match="come from two different writes"):
        load(tmp_path / "ds")


def test_generate_refuses_to_replace_a_generation_unless_told(tmp_path, capsys):
    """A folder holding a generation's policies.pt (hours of SAC) is refused before any SAC step."""
    out = tmp_path / "gen"
    (out / "hopper").mkdir(parents=True)
    (out / "hopper" / "policies.pt").write_bytes(b"a generation")
    line = one_error_line(["generate", "--env", "hopper", "--out-dir", str(out), "--total-steps", "10",  # tiny,
                           "--start-steps", "5", "--eval-every", "5", "--eval-episodes", "1",  # were it not refused
                           "--dataset-steps", "20"], capsys)
    assert f"{out / 'hopper'} already holds a generation" in line and "--overwrite" in line
    assert (out / "hopper" / "policies.pt").read_bytes() == b"a generation"
    assert sorted(p.name for p in (out / "hopper").iterdir()) == ["policies.pt"]


@contextlib.contextmanager
def _folder_held_elsewhere(folder):
    """``folder``'s flock held by another process (as a running ``dher generate`` holds it)."""
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import fcntl, os, sys, time
        fd = os.open({str(folder)!r}, os.O_RDONLY)
        fcntl.flock(fd, fcntl.LOCK_EX)
        print("held", flush=True)
        time.sleep(60)
        """)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        yield
    finally:
        holder.kill()
        holder.wait()


def test_a_second_generate_into_a_folder_being_generated_is_refused_at_once(tmp_path, capsys):
    """Two ``dher generate`` into one folder both passed its checks, and the later one's datasets
    replaced the earlier one's: the folder is locked for the generation, so the second is refused
    with one line before anything is checked or written, and no lock file is left among the datasets."""
    out = tmp_path / "gen"
    (out / "hopper").mkdir(parents=True)
    with _folder_held_elsewhere(out / "hopper"):
        argv = ["generate", "--env", "hopper", "--out-dir", str(out), "--total-steps", "10", "--start-steps", "5",
                "--eval-every", "5", "--eval-episodes", "1", "--dataset-steps", "20"]
        line = one_error_line(argv, capsys)
        assert f"{out / 'hopper'} is in use by another dher generate" in line and "--out-dir" in line
        assert list((out / "hopper").iterdir()) == []
    (out / "point").mkdir()  # the point env's one dataset too (it had no lock: two seeds into one folder both wrote)
    with _folder_held_elsewhere(out / "point"):
        line = one_error_line(["generate", "--env", "point", "--out-dir", str(out)], capsys)
        assert f"{out / 'point'} is in use by another dher generate" in line
        assert list((out / "point").iterdir()) == []
    from dher.offline.generate import _folder_held

    with _folder_held(tmp_path / "new" / "hopper"):  # the lock's own folders go again when nothing filled them
        assert (tmp_path / "new" / "hopper").is_dir()
    assert not (tmp_path / "new").exists()


def test_a_buffer_below_one_cycle_is_refused_before_the_run_folder_is_written(tmp_path, capsys):
    run = tmp_path / "r"  # the point env's T is 20: 40 transitions hold 2 episodes, a cycle collects 3
    line = one_error_line(["train", "--env-id", "dher/PointGoal-v0", "--n-workers", "1", "--rollouts-per-worker", "3",
                           "--buffer-size", "40", "--epochs", "1", "--torch-threads", "1", "--progress", "false",
                           "--run-dir", str(run)], capsys)
    assert "--buffer-size 40 holds 2 episodes of 20 steps, below the 3 a cycle collects" in line
    assert "at least 60" in line
    # per worker (the default): 2 workers x 40 hold 4 episodes, a cycle collects 2 x 3; each needs 60
    line = one_error_line(["train", "--env-id", "dher/PointGoal-v0", "--n-workers", "2", "--rollouts-per-worker", "3",
                           "--buffer-size", "40", "--epochs", "1", "--torch-threads", "1", "--progress", "false",
                           "--run-dir", str(run)], capsys)
    assert "--buffer-size 40 x --n-workers holds 4 episodes of 20 steps, below the 6 a cycle collects" in line
    assert line.endswith("at least 60")
    assert not run.exists()  # refused while the run was built: no config.json to block the next command
    line = one_error_line(["train", "--env-id", "dher/PointGoal-v0", "--n-workers", "1", "--buffer-size", "5",
                           "--epochs", "1", "--torch-threads", "1", "--progress", "false", "--run-dir", str(run)], capsys)
    assert "--buffer-size 5 holds 0 episodes of 20 steps, below the 2 a cycle collects" in line  # not below one
    assert not run.exists()  # episode without naming the flag
    assert main(["train", "--env-id", "dher/PointGoal-v0", "--n-workers", "1", "--rollouts-per-worker", "3",
                 "--buffer-size", "60", "--epochs", "1", "--n-cycles", "1", "--n-batches", "2", "--batch-size", "16",
                 "--hidden", "16", "--layers", "1", "--n-test-rollouts", "1", "--torch-threads", "1",
                 "--progress", "false", "--tensorboard", "false", "--run-dir", str(run)]) == 0


def test_a_run_training_elsewhere_is_evaluated_and_loaded_from_a_copy_untouched(tmp_path):
    """While another process holds a run's lock (a run training there), dher evaluate and dher.load
    read its last checkpoint from a scratch copy: the same numbers as when it is free, the run's
    files unchanged, no copy left behind."""
    import glob
    import tempfile

    import dher
    from dher.core import runio

    run = tmp_path / "r"
    dher.learn("dher/PointGoal-v0", run_dir=run, epochs=1, n_cycles=1, n_batches=2, batch_size=16, hidden=16,
               layers=1, n_test_rollouts=1, n_workers=1, torch_threads=1, progress=False)
    free = dher.evaluate(run, episodes=3)
    assert free["live"] is False and not runio.held_elsewhere(run)
    obs = {"observation": np.zeros(4), "achieved_goal": np.zeros(2), "desired_goal": np.ones(2)}
    want = dher.load(run).predict(obs)[0]
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file() and p.name != runio.LOCK}
    holder = subprocess.Popen([sys.executable, "-c", "import fcntl, sys, time; f = open(sys.argv[1], 'a'); "
                               "fcntl.flock(f, fcntl.LOCK_EX); print('held', flush=True); time.sleep(60)",
                               str(run / runio.LOCK)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert runio.held_elsewhere(run)
        live = dher.evaluate(run, episodes=3)
        assert live["live"] is True and {k: v for k, v in live.items() if k != "live"} == \
            {k: v for k, v in free.items() if k != "live"}
        np.testing.assert_array_equal(dher.load(run).predict(obs)[0], want)
    finally:
        holder.kill()
        holder.wait()
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file() and p.name != runio.LOCK} == before
    assert not glob.glob(str(Path(tempfile.gettempdir()) / "dher-live-*"))


def test_a_lock_probe_of_a_moment_does_not_refuse_a_starting_run(tmp_path):
    """held_elsewhere probes with a shared lock for microseconds; a run starting in that moment waits
    it out (a lock held for good is still refused)."""
    from dher.core import runio

    run = tmp_path / "r"
    run.mkdir()
    (run / runio.LOCK).write_text("")
    probe = subprocess.Popen([sys.executable, "-c", "import fcntl, sys, time; f = open(sys.argv[1]); "
                              "fcntl.flock(f, fcntl.LOCK_SH); print('held', flush=True); time.sleep(0.1)",
                              str(run / runio.LOCK)], stdout=subprocess.PIPE, text=True)
    try:
        assert probe.stdout.readline().strip() == "held"
        lock = runio.RunLock(run)  # taken once the probe lets go
        lock.release()
    finally:
        probe.wait()


def test_a_sigterm_to_a_comparison_ends_its_runs_processes_too(tmp_path):
    """Orphaned runs would train on, holding their folders' locks, and a rerun would be refused."""
    (tmp_path / "sigmod.py").write_text(textwrap.dedent("""
        import os, sys, time
        from dher.compare.pool import execute

        def fn(cfg):
            open(cfg["pidfile"], "w").write(str(os.getpid()))
            time.sleep(60)
            return cfg["run_dir"]

        if __name__ == "__main__":
            execute([{"run_dir": "a", "pidfile": sys.argv[1]}], fn, jobs=1, log=print)
    """))
    pidfile = tmp_path / "child.pid"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    parent = subprocess.Popen([sys.executable, str(tmp_path / "sigmod.py"), str(pidfile)], env=env, cwd=tmp_path)
    deadline = time.time() + 30
    while not (pidfile.exists() and pidfile.read_text()) and time.time() < deadline:
        time.sleep(0.1)
    child = int(pidfile.read_text())
    parent.send_signal(signal.SIGTERM)
    assert parent.wait(timeout=30) == 128 + signal.SIGTERM
    deadline = time.time() + 10
    while time.time() < deadline:
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.kill(child, signal.SIGKILL)
        raise AssertionError("the run's process outlived the comparison")


def test_scratch_copies_of_killed_evaluations_are_swept(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    left = tmp_path / f"dher-live-{dead.pid}-abc"  # an evaluation killed half-way: its copy stays
    (left / "run").mkdir(parents=True)
    (left / "run" / "checkpoint.pt").write_bytes(b"x" * 1000)
    mine = tmp_path / f"dher-live-{os.getpid()}-def"  # a live process's copy: kept
    mine.mkdir()
    other = tmp_path / "dher-live-notapid"  # not one of dher's names: kept
    other.mkdir()
    assert runio.sweep_live_copies(tmp_path) == [left]
    assert not left.exists() and mine.exists() and other.exists()


def test_an_offline_run_stopped_before_its_first_checkpoint_resumes_from_step_0(tmp_path, capsys):
    """Interrupted (or failed) before its first checkpoint, an offline run holds config.json and
    no checkpoint: --resume, which the interrupt message names, starts it from step 0 under that
    config, as online; a run whose log holds evaluations but whose checkpoint is gone is refused."""
    data = point_dataset(tmp_path / "point.hdf5", episodes=20, seed=0)
    run = tmp_path / "off"
    cfg = OfflineConfig(dataset=str(data), algo="bc", steps=2, eval_every=2, eval_episodes=1, final_episodes=1,
                        pi_hidden=8, run_dir=str(run), progress=False, tensorboard=False, torch_threads=1)
    tr = OfflineTrainer(cfg)

    def interrupt(*_):
        raise KeyboardInterrupt

    tr.agent.update = interrupt  # interrupted in its first step, before any checkpoint
    with pytest.raises(KeyboardInterrupt):
        tr.train(log=lambda *_: None)
    tr.close()
    assert (run / "config.json").exists() and not (run / runio.CHECKPOINT).exists()
    assert "already holds a run" in one_error_line(["offline", "--dataset", str(data), "--run-dir", str(run)], capsys)
    assert main(["offline", "--resume", str(run), "--steps", "4"]) == 0
    assert json.loads((run / "final.json").read_text())["step"] == 4 and (run / runio.CHECKPOINT).exists()
    assert json.loads((run / "config.json").read_text())["steps"] == 4
    (run / runio.CHECKPOINT).unlink()
    assert "logs 2 evaluations but its checkpoint.pt is gone" in one_error_line(["offline", "--resume", str(run)],
                                                                               capsys)


def test_reports_and_figures_are_replaced_whole(tmp_path):
    """Tables and figures go through a temporary file renamed over the old one: a figure whose
    save fails leaves the old one and no temporary file; a planted link at the temporary name is
    removed, never written through."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    precious = tmp_path / "notes.txt"
    precious.write_text("precious notes\n")
    out = tmp_path / "table.md"
    out.write_text("old\n")
    (tmp_path / "table.md.tmp").symlink_to(precious)
    runio.write_text(out, "new\n")
    assert out.read_text() == "new\n" and precious.read_text() == "precious notes\n"
    png = tmp_path / "c.png"
    png.write_bytes(b"old png")
    fig = plt.figure()

    class Broken(Exception):
        pass

    def fail(*a, **k):
        raise Broken

    fig.savefig = fail
    with pytest.raises(Broken):
        runio.save_figure(fig, png)
    assert png.read_bytes() == b"old png" and sorted(p.name for p in tmp_path.iterdir()) == ["c.png", "notes.txt",
                                                                                           "table.md"]
    fig = plt.figure()
    runio.save_figure(fig, tmp_path / "c.svg")
    assert (tmp_path / "c.svg").read_text().lstrip().startswith("<?xml")
    plt.close("all")


def test_evaluating_or_loading_a_run_leaves_its_files_as_they_are(tmp_path, finished, capsys):
    """dher evaluate and dher.load only read a run: a log that differs from its checkpoint (a column
    added by hand, a row more) and a missing curve.png are left as they are, online and offline
    (the log repair was run on them as on a resume, rewriting progress.csv); a resume still repairs."""
    import dher

    run = tmp_path / "run"
    shutil.copytree(finished, run)
    log = run / "progress.csv"
    text = log.read_text()
    lines = text.splitlines()
    edited = "\n".join([lines[0] + ",note", *(ln + ",7" for ln in lines[1:]), lines[-1].replace("2,", "3,", 1)
                        + ",7"]) + "\n"
    log.write_text(edited)
    (run / "curve.png").unlink()
    assert main(["evaluate", str(run), "--episodes", "1"]) == 0
    dher.load(run)
    assert log.read_text() == edited and not (run / "curve.png").exists()
    assert "is cut" not in capsys.readouterr().err
    off = tiny_offline_run(tmp_path)
    olog = off / "progress.csv"
    oedited = olog.read_text().rstrip("\n") + "\n"
    oedited = oedited.replace("\n", ",x\n", 1)  # one more header column than the rows: not the checkpoint's log
    olog.write_text(oedited)
    (off / "curve.png").unlink(missing_ok=True)
    assert main(["evaluate", str(off), "--episodes", "1"]) == 0
    dher.load(off)
    assert olog.read_text() == oedited and not (off / "curve.png").exists()
    # such a log is fingerprinted by its bytes (it raised a TypeError): the same bytes, the same digest
    digest = runio.log_digest(off)
    assert digest == runio.log_digest(off) and len(digest) == 64
    olog.write_text(oedited + "1,2\n")
    assert runio.log_digest(off) != digest
    dher.resume(run, epochs=2, progress=False, tensorboard=False)  # a resume repairs: the checkpoint's rows
    assert log.read_text() != edited and (run / "curve.png").exists()
