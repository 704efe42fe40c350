"""The shell helpers the study scripts stand on."""

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def restore(dir_, runs, glob=""):
    cmd = f'source "{ROOT}/scripts/restore_runs.sh"; restore_runs "{dir_}" "{runs}" {glob}'
    subprocess.run(["bash", "-c", cmd], check=True)


def test_restore_runs_makes_missing_run_folders_and_keeps_present_ones(tmp_path):
    logs, runs = tmp_path / "logs", tmp_path / "runs"
    logs.mkdir()
    (logs / "a.csv").write_text("epoch\n1\n")
    (logs / "a.json").write_text('{"seed": 0}')
    (logs / "b.csv").write_text("epoch\n1\n2\n")  # no config kept
    (logs / "other.txt").write_text("x")
    (runs / "c").mkdir(parents=True)
    (runs / "c" / "progress.csv").write_text("epoch\n1\n2\n3\n")
    (logs / "c.csv").write_text("epoch\n1\n")  # older than the local run: the local one stays
    restore(logs, runs)
    assert (runs / "a" / "progress.csv").read_text() == "epoch\n1\n"
    assert (runs / "a" / "config.json").read_text() == '{"seed": 0}'
    assert (runs / "b" / "progress.csv").exists() and not (runs / "b" / "config.json").exists()
    assert (runs / "c" / "progress.csv").read_text() == "epoch\n1\n2\n3\n"
    assert sorted(p.name for p in runs.iterdir()) == ["a", "b", "c"]
    # a glob restores only the logs it matches
    restore(logs, tmp_path / "only", '"a*.csv"')
    assert [p.name for p in (tmp_path / "only").iterdir()] == ["a"]
    # an empty folder restores nothing
    (tmp_path / "empty").mkdir()
    restore(tmp_path / "empty", tmp_path / "none")
    assert not (tmp_path / "none").exists()
