"""Checkpoint and resume: a run killed with SIGKILL continues from its last saved epoch."""

import dataclasses
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from dher.core import runio
from dher.online.config import TrainConfig
from dher.online.train import Trainer

SMALL = dict(env_id="dher/PointGoal-v0", n_workers=1, n_cycles=3, n_batches=5, batch_size=32, hidden=32,
             layers=2, n_test_rollouts=2, progress=False, tensorboard=False, torch_threads=1)
def test_resume_reproduces_uninterrupted_run(tmp_path, same_rows):
    full = Trainer(TrainConfig(**SMALL, epochs=3), tmp_path / "full")
    full.train()
    part = Trainer(TrainConfig(**SMALL, epochs=2), tmp_path / "part")
    part.train()
    resumed = Trainer.resume(tmp_path / "part", epochs=3)
    assert resumed.epoch == 2
    resumed.train()
    assert len(resumed.history) == 3
    for a, b in zip(full.history, resumed.history):
        assert same_rows(a, b)
    for k, v in full.buffer.state_dict().items():
        np.testing.assert_array_equal(v, resumed.buffer.state_dict()[k])
    for p, q in zip(full.agent.actor.parameters(), resumed.agent.actor.parameters()):
        assert torch.equal(p, q)
    rows = runio.read_csv(tmp_path / "part" / "progress.csv")
    assert [r["epoch"] for r in rows] == [1, 2, 3]
    assert (tmp_path / "part" / "curve.png").stat().st_size > 0


def test_sigkill_then_resume(tmp_path):
    run = tmp_path / "run"
    args = [sys.executable, "-m", "dher", "train", "--run-dir", str(run), "--epochs", "1000"]
    for k, v in SMALL.items():
        args += ["--" + k.replace("_", "-"), str(v)]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            csv = run / "progress.csv"
            if csv.exists() and len(csv.read_text().splitlines()) >= 3:  # header + 2 epochs
                break
            time.sleep(0.05)
        else:
            pytest.fail("the run did not finish two epochs in time")
        time.sleep(0.3)  # land somewhere inside a later epoch, maybe inside a save
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
    saved = runio.load_checkpoint(run)  # readable: the write is atomic
    epoch = saved["epoch"]
    assert epoch >= 2
    trainer = Trainer.resume(run, epochs=epoch + 1)
    assert trainer.epoch == epoch
    assert trainer.buffer.size == epoch * SMALL["n_cycles"] * 2
    for k, v in saved["buffer"].items():
        np.testing.assert_array_equal(trainer.buffer.state_dict()[k], v)
    trainer.train()
    rows = runio.read_csv(run / "progress.csv")
    assert [r["epoch"] for r in rows] == list(range(1, epoch + 2))
    assert not list(run.glob("*.tmp"))


def test_resume_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a dher run directory"):
        Trainer.resume(tmp_path)
    run = tmp_path / "r"
    t = Trainer(TrainConfig(**SMALL, epochs=1), run)
    t.train()
    (run / runio.CHECKPOINT).write_bytes(b"truncated")
    with pytest.raises(runio.RunDirError, match="cannot be read"):
        Trainer.resume(run)


@pytest.mark.parametrize("bad,message", [
    (dict(epochs=0), r"--epochs must be an integer >= 1, got 0"),
    (dict(gamma=1.0), r"--gamma must be in \[0, 1\) or auto"),
    (dict(replay_strategy="nearest"), r"--replay-strategy must be one of .*, got 'nearest'"),
    (dict(random_eps=2.0), r"--random-eps must be in \[0, 1\], got 2.0"),
    (dict(batch_size=0), r"--batch-size must be an integer >= 1, got 0"),
    (dict(replay_k=-1.0), r"--replay-k must be >= 0, got -1.0"),
])
def test_impossible_configs(bad, message):
    with pytest.raises(ValueError, match=f"^{message}"):
        dataclasses.replace(TrainConfig(), **bad).validate()


def test_csv_rows_with_different_columns(tmp_path):
    from dher.core.runio import read_csv, write_csv

    write_csv(tmp_path / "p.csv", [{"step": 1, "a": 0.5}, {"step": 2, "a": 1.5, "b": 3.0}])
    rows = read_csv(tmp_path / "p.csv")
    assert rows[1] == {"step": 2.0, "a": 1.5, "b": 3.0}
    assert rows[0]["a"] == 0.5 and math.isnan(rows[0]["b"])


def test_run_json_keeps_every_start_and_resume_with_its_code(tmp_path, monkeypatch):
    import json

    run = tmp_path / "r"
    t = Trainer(TrainConfig(**SMALL, epochs=1), run)
    t.train()
    t.close()
    meta = json.loads((run / "run.json").read_text())
    assert meta["code"] == runio.code_fingerprint() and len(meta["code"]) == 16
    assert [s["code"] for s in meta["sessions"]] == [meta["code"]] and meta["sessions"][0]["versions"]["dher"]
    # a resume on other code (here: another fingerprint) is added, the start is kept
    monkeypatch.setattr(runio, "_CODE", ["0123456789abcdef"])
    t = Trainer.resume(run, epochs=2)
    t.train()
    t.close()
    meta = json.loads((run / "run.json").read_text())
    first = meta["sessions"][0]["code"]
    assert [s["code"] for s in meta["sessions"]] == [first, "0123456789abcdef"] and first != "0123456789abcdef"
    assert meta["code"] == "0123456789abcdef"
    # a run.json written before sessions were kept: its versions become the first session
    (run / "run.json").write_text(json.dumps({**{k: v for k, v in meta.items() if k not in ("sessions", "code")}}))
    t = Trainer.resume(run, epochs=3)
    t.train()
    t.close()
    sessions = json.loads((run / "run.json").read_text())["sessions"]
    assert sessions[0]["utc"] is None and sessions[0]["code"] is None and len(sessions) == 2
    # a fingerprint covers every source file of the package, by path and content
    monkeypatch.setattr(runio, "_CODE", [])
    assert runio.code_fingerprint() == first


def test_a_resume_removes_the_temporary_files_a_kill_left(tmp_path):
    run = tmp_path / "r"
    t = Trainer(TrainConfig(**SMALL, epochs=1), run)
    t.train()
    t.close()
    left = [run / "checkpoint.pt.tmp", run / "progress.csv.tmp", run / "curve.png.tmp.png"]
    for p in left:  # what a kill in the middle of the writes leaves
        p.write_bytes(b"part")
    (run / "mine.tmp").write_text("a user's file")
    t = Trainer.resume(run, epochs=2)
    t.train()
    t.close()
    assert not any(p.exists() for p in left) and (run / "mine.tmp").exists()


@pytest.mark.parametrize("per_worker,episodes", [(True, 3 * 600 // 20), (False, 600 // 20)])
def test_the_buffer_holds_buffer_size_per_virtual_worker(tmp_path, per_worker, episodes):
    """The reference's workers each keep a buffer of |R|: 3 virtual workers with buffer_size 600
    on the point env (T = 20) hold 90 episodes; shared by all, 30."""
    t = Trainer(TrainConfig(env_id="dher/PointGoal-v0", n_workers=3, buffer_size=600, buffer_per_worker=per_worker,
                            progress=False, tensorboard=False, torch_threads=1), tmp_path / "r")
    assert t.buffer.max_episodes == episodes
    t.close()


def test_a_config_from_before_buffer_per_worker_reads_as_what_ran():
    """Runs from before the field kept one buffer of buffer_size for all workers: false with
    several workers; with one worker the two are the same capacity, read as today's default."""
    from dher.online.train import config_from_dict

    base = {k: v for k, v in dataclasses.asdict(TrainConfig()).items() if k != "buffer_per_worker"}
    assert config_from_dict({**base, "n_workers": 5}, "c.json").buffer_per_worker is False
    assert config_from_dict({**base, "n_workers": 1}, "c.json").buffer_per_worker is True
    assert config_from_dict({**base, "n_workers": 5, "buffer_per_worker": True}, "c.json").buffer_per_worker is True
