"""The shell helpers the study scripts stand on."""

import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def script(name: str):
    """``scripts/NAME.py`` loaded as a module (the scripts are not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def restore(dir_, runs, glob=""):
    cmd = f'source "{ROOT}/scripts/restore_runs.sh"; restore_runs "{dir_}" "{runs}" {glob}'
    subprocess.run(["bash", "-c", cmd], check=True)


def test_restore_runs_makes_missing_run_folders_and_keeps_present_ones(tmp_path):
    logs, runs = tmp_path / "logs", tmp_path / "runs"
    logs.mkdir()
    (logs / "a.csv").write_text("epoch\n1\n")
    (logs / "a.json").write_text('{"seed": 0}')
    (logs / "a.run.json").write_text('{"horizon": 50}')
    (logs / "b.csv").write_text("epoch\n1\n2\n")  # no config kept
    (logs / "other.txt").write_text("x")
    (runs / "c").mkdir(parents=True)
    (runs / "c" / "progress.csv").write_text("epoch\n1\n2\n3\n")
    (logs / "c.csv").write_text("epoch\n1\n")  # older than the local run: the local one stays
    restore(logs, runs)
    assert (runs / "a" / "progress.csv").read_text() == "epoch\n1\n"
    assert (runs / "a" / "config.json").read_text() == '{"seed": 0}'
    assert (runs / "a" / "run.json").read_text() == '{"horizon": 50}'
    assert not (runs / "b" / "run.json").exists()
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


def keep(dir_, runs, name):
    cmd = f'source "{ROOT}/scripts/restore_runs.sh"; keep_partial "{dir_}" "{runs}" {name}'
    subprocess.run(["bash", "-c", cmd], check=True)


def test_keep_partial_follows_a_run_and_sets_aside_the_log_of_a_lost_one(tmp_path):
    out, runs = tmp_path / "out", tmp_path / "runs"
    log = runs / "r" / "progress.csv"
    log.parent.mkdir(parents=True)
    kept = out / "partial" / "r.csv"
    keep(out, runs, "none")  # no run folder: nothing kept
    assert not (out / "partial").exists()
    log.write_text("epoch,s\n1,0.1\n")
    keep(out, runs, "r")
    assert kept.read_text() == "epoch,s\n1,0.1\n"
    log.write_text("epoch,s\n1,0.1\n2,0.3\n3,0.2\n")  # the run grows: the copy follows
    keep(out, runs, "r")
    assert kept.read_text() == "epoch,s\n1,0.1\n2,0.3\n3,0.2\n"
    log.write_text("epoch,s\n1,0.1\n2,0.3\n")  # a resume rewrote the log from an earlier checkpoint: same run
    keep(out, runs, "r")
    assert kept.read_text() == "epoch,s\n1,0.1\n2,0.3\n" and len(list((out / "partial").iterdir())) == 1
    log.write_text("epoch,s\n")  # the folder was lost and the run restarted: the old log is set aside
    keep(out, runs, "r")
    lost = sorted((out / "partial").glob("r.lost-*.csv"))
    assert len(lost) == 1 and lost[0].read_text() == "epoch,s\n1,0.1\n2,0.3\n"
    assert kept.read_text() == "epoch,s\n"
    log.write_text("epoch,s\n1,0.4\n")  # the new run grows from its own start
    keep(out, runs, "r")
    assert kept.read_text() == "epoch,s\n1,0.4\n" and len(list((out / "partial").glob("r.lost-*.csv"))) == 1
    log.write_text("epoch,s\n1,0.5\n2,0.1\n")  # another run again (one epoch in, other numbers)
    keep(out, runs, "r")
    assert len(list((out / "partial").glob("r.lost-*.csv"))) == 2 and kept.read_text() == log.read_text()
    kept.write_bytes(b"epoch,s\r\n1,0.5\r\n")  # kept with CRLF line ends (dher before 2026-12-21): the same
    log.write_bytes(b"epoch,s\n1,0.5\n2,0.1\n3,0.6\n")  # rows with LF ends are the same run, which grows
    keep(out, runs, "r")
    assert len(list((out / "partial").glob("r.lost-*.csv"))) == 2 and kept.read_bytes() == log.read_bytes()


def test_a_study_runs_from_its_snapshot_records_its_machine_and_writes_its_page(tmp_path):
    """scripts/study.sh end to end on the point env (2 variants, 1 seed, 1 short epoch), then
    scripts/table4_report.sh: manifest, machines, per-run logs and evaluations, the results page;
    a second call finds everything done and trains nothing."""
    import json
    import os

    env = {**os.environ, "ENV_ID": "dher/PointGoal-v0", "NAME": "test_study.sh", "RUNS": str(tmp_path / "runs"),
           "OUT": str(tmp_path / "out"), "PARTS": "her,dh|0", "EPOCHS": "1", "EVAL_EPISODES": "5",
           "GRID_SET": "n_workers=1 n_cycles=1 n_batches=2 batch_size=16 hidden=16 layers=1 n_test_rollouts=2 "
                       "torch_threads=1 diagnostic_pairs=2"}
    # the ticker that keeps unfinished logs (PARTIAL_EVERY, 600 s) must not hold the output open after the end
    subprocess.run(["bash", str(ROOT / "scripts" / "study.sh")], env=env, check=True, capture_output=True, timeout=300)
    out = tmp_path / "out"
    manifest = (out / "MANIFEST.md").read_text()
    assert manifest.count("| done (1 epochs) |") == 2 and "(code at commit " in manifest
    assert not list(out.rglob("*.tmp*"))  # the manifest and the copies are written beside, then renamed
    assert (tmp_path / "runs" / "code" / "dher" / "__init__.py").exists()  # the snapshot it ran from
    rows = (out / "machines.csv").read_text().splitlines()
    assert rows[0].startswith("utc,run,from_epoch,cpu") and len(rows) == 3 and ",fp32,1,2" in rows[1]
    # a finished run's whole log is committed, and no partial copy of it stays
    assert not [p.name for p in (out / "runs").glob("partial/*.csv") if ".lost-" not in p.name]
    ev = json.loads((out / "runs" / "dher-PointGoal-v0-dh-s0.eval.json").read_text())
    assert ev["episodes"] == 5 and 0.0 <= ev["success_rate"] <= 1.0
    import shutil

    log = (out / "runs" / "dher-PointGoal-v0-her-s0.csv").read_text()
    shutil.rmtree(tmp_path / "runs" / "dher-PointGoal-v0-her-s0")  # a lost folder: its committed log is restored
    stale = out / "runs" / "dher-PointGoal-v0-dh-s0.eval.json"  # an evaluation of another epoch: evaluated again
    stale.write_text(json.dumps({**ev, "epoch": 9, "success_rate": 7.0}))
    unfinished = tmp_path / "runs" / "dher-PointGoal-v0-other-s7" / "progress.csv"  # a run not done: its log is kept
    unfinished.parent.mkdir()
    unfinished.write_text("epoch,test_success\n1,0.5\n")
    again = subprocess.run(["bash", str(ROOT / "scripts" / "study.sh")], env=env, check=True, capture_output=True,
                           text=True)
    assert "finished" not in again.stdout and len((out / "machines.csv").read_text().splitlines()) == 3
    assert (tmp_path / "runs" / "dher-PointGoal-v0-her-s0" / "progress.csv").read_text() == log  # not trained again
    assert not (tmp_path / "runs" / "dher-PointGoal-v0-her-s0" / "checkpoint.pt").exists()
    assert (out / "runs" / "partial" / "dher-PointGoal-v0-other-s7.csv").read_text() == unfinished.read_text()
    again_ev = json.loads(stale.read_text())
    assert again_ev["epoch"] == 1 and again_ev["success_rate"] <= 1.0
    subprocess.run(["bash", str(ROOT / "scripts" / "table4_report.sh"), str(out), str(tmp_path / "runs")],
                   check=True, capture_output=True, env={**os.environ, "PLANNED": "4\nDDPG + DH=1"})
    verdicts = (out / "verdicts.md").read_text()  # PLANNED's lines: every variant 4 pairs, DH 1 (so not pending)
    assert "| DDPG + DH | DDPG + HER | higher final success | 1 |" in verdicts and "pending (" not in verdicts
    assert "| open | fewer than 2 pairs: no interval |" in verdicts
    seeds = (out / "seeds.md").read_text()
    assert "| DDPG + HER | 0 | 1 | " in seeds and "(5 episodes)" in seeds
    assert "dher/PointGoal-v0" in (out / "table4.md").read_text() and (out / "curves.png").stat().st_size > 1000
    assert "DDPG + DH" in (out / "paired_test_success.md").read_text()
    assert "| 0.5 | DDPG + DH | 1 |" in (out / "paired_first_epoch.md").read_text()
    assert "over 3 epochs" in (out / "paired_first_epoch_w3.md").read_text()
    assert (out / "dh_m_below.png").stat().st_size > 1000 and (out / "dh_m_mean.png").stat().st_size > 1000


def test_fingerprints_script_compares_to_the_last_bit(tmp_path, capsys):
    import json as _json

    fp = script("fingerprints")
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(_json.dumps({"cpu": "AVX2", "cases": {"x": [1.0, 2.0], "y": [3.0]}}))
    b.write_text(_json.dumps({"cpu": "AVX2", "cases": {"x": [1.0, 2.0000000000000004], "y": [3.0]}}))
    assert fp.compare(a, a) == 0 and fp.compare(a, b) == 1
    out = capsys.readouterr().out
    assert "2 of 2 cases identical" in out and "x: [1.0, 2.0] -> [1.0, 2.0000000000000004]" in out
    fp.show(a)
    assert "RECORDED_CPU = 'AVX2'" in capsys.readouterr().out


def test_pick_best_takes_the_higher_evaluation_then_the_last_epochs_and_records_it(tmp_path, capsys):
    import json as _json

    pb = script("pick_best")
    runs = tmp_path / "runs"
    runs.mkdir()
    a, b = "Env-v4-archer-s0", "Env-v4-archer_3-s0"

    def write(name, success, last, diverged=False):
        (runs / f"{name}.eval.json").write_text(_json.dumps(
            {"episodes": 100, "success_rate": success, "nonfinite_episodes": 0, "diverged": diverged}))
        rows = "".join(f"{e},{s}\n" for e, s in enumerate([0.0] * 3 + last, 1))
        (runs / f"{name}.csv").write_text("epoch,test_success\n" + rows)

    write(a, 0.80, [0.5] * 5)
    assert pb.pick(runs, [a, b]) is None  # b not evaluated yet: no choice
    write(b, 0.85, [0.1] * 5)
    assert pb.pick(runs, [a, b])[0] == "archer_3"  # the evaluation decides first
    write(b, 0.80, [0.4, 0.6, 0.6, 0.6, 0.8])  # tie on 0.80; last 5 epochs 0.60 against 0.50
    rec = tmp_path / "best.md"
    assert pb.main([str(runs), a, b, "--record", str(rec)]) == 0
    assert capsys.readouterr().out == "archer_3\n"
    text = rec.read_text()
    assert "`archer_3`" in text and "| Env-v4-archer-s0 | 0.800 | 100 | 0.500 | no |" in text
    assert "| Env-v4-archer_3-s0 | 0.800 | 100 | 0.600 | no |" in text
    write(b, 0.80, [0.5] * 5)  # a tie on both: the first named
    assert pb.pick(runs, [a, b])[0] == "archer" and pb.pick(runs, [b, a])[0] == "archer_3"
    write(b, 0.99, [0.9] * 5, diverged=True)  # a diverged run never wins
    assert pb.pick(runs, [a, b])[0] == "archer"


def test_the_pickplace_study_refuses_an_unknown_archer_choice(tmp_path):
    import os

    env = {**os.environ, "ARCHER_BEST": "archer_9", "STATUS": "1", "RUNS": str(tmp_path / "r"), "OUT": str(tmp_path / "o")}
    got = subprocess.run(["bash", str(ROOT / "scripts" / "pickplace_study.sh")], env=env, capture_output=True, text=True)
    assert got.returncode == 2 and "ARCHER_BEST is archer or archer_3, not 'archer_9'" in got.stderr
    assert not (tmp_path / "r").exists()  # refused before anything was written


def test_dh_m_anatomy_reads_a_run_without_touching_it(tmp_path):
    """scripts/dh_m_anatomy.py on a short DH run of the point env: every reading's m is a share in
    [0, 1], BHER's scale keeps m at its cap on this env, and the run's files are left byte for byte."""
    import dher

    run = tmp_path / "dh"
    dher.learn("dher/PointGoal-v0", correction="decayed", run_dir=run, epochs=1, n_cycles=2, n_batches=3,
               batch_size=16, hidden=16, layers=1, n_test_rollouts=1, n_workers=1, torch_threads=1, progress=False)
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    mod = script("dh_m_anatomy")
    res = mod.anatomy(run, batches=3, seed=0)
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before
    assert res["rows"] == 3 * 16 and 0.5 < res["relabelled"] < 1.0  # future_p 0.8 of 48 rows
    assert res["checked_batches"] == 3  # its m is the run's own DecayedHER's on every batch
    for name, s in res["readings"].items():
        assert 0.0 < s["mean"] <= 0.99 + 1e-6 and 0.0 <= s["below_1e-3"] <= 1.0 and 0.0 <= s["at_c"] <= 1.0, name
    assert res["readings"]["scaled (BHER's 0.002)"]["at_c"] > 0.9
    text = mod.report([res], 3, 0)
    assert text.count("| dh | 48 (") == 4 and "gaussian, mean reduction" in text


def test_table4_refuses_to_write_over_a_studys_folder(tmp_path):
    study = tmp_path / "out" / "FetchPickAndPlace-v4"
    study.mkdir(parents=True)
    (study / "MANIFEST.md").write_text("# Manifest\n\nUpdated x. Command: `bash scripts/pickplace_study.sh`. Every run\n")
    (study / "curves.png").write_bytes(b"kept")
    import os

    env = {**os.environ, "ENVS": "FetchPickAndPlace-v4", "OUT": str(tmp_path / "out"), "RUNS": str(tmp_path / "runs")}
    out = subprocess.run(["bash", str(ROOT / "scripts" / "table4.sh")], env=env, capture_output=True, text=True)
    assert out.returncode == 2 and "holds a study's results (bash scripts/pickplace_study.sh)" in out.stderr
    assert (study / "curves.png").read_bytes() == b"kept" and not (tmp_path / "runs").exists()


def test_generate_datasets_keeps_the_committed_table_when_datasets_are_missing(tmp_path):
    """The datasets table replaces the committed one only when it lists every dataset that one
    does: generating one env into a fresh folder does not drop the other envs' rows."""
    import os

    from dher.offline.generate import point_dataset

    (tmp_path / "data" / "point").mkdir(parents=True)
    point_dataset(tmp_path / "data" / "point" / "point-medium.hdf5", episodes=10, seed=0)
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    committed = "| dataset | samples |\n|---|---|\n| hopper-medium | 50000 | 50 |\n| point-medium | 1 | 1 |\n"
    (shipped / "table5.md").write_text(committed)
    env = {**os.environ, "ENVS": " ", "OUT": str(tmp_path / "data"), "SHIPPED": str(shipped)}  # no env generated
    out = subprocess.run(["bash", str(ROOT / "scripts" / "generate_datasets.sh")], env=env, capture_output=True,
                         text=True)
    assert out.returncode == 0, out.stderr
    assert "lacks datasets" in out.stderr and "hopper-medium" in out.stderr
    assert (shipped / "table5.md").read_text() == committed and "| point-medium | " in (tmp_path / "data" / "table5.md").read_text()
    (shipped / "table5.md").write_text("| dataset | samples |\n|---|---|\n| point-medium | 1 | 1 |\n")
    out = subprocess.run(["bash", str(ROOT / "scripts" / "generate_datasets.sh")], env=env, capture_output=True,
                         text=True)
    assert out.returncode == 0 and "lacks" not in out.stderr
    assert (shipped / "table5.md").read_text() == (tmp_path / "data" / "table5.md").read_text()
    # a budget of one's own (a small trial) never replaces the committed table (nor, from scratch, the policies)
    small = "| dataset | samples |\n|---|---|\n| point-medium | 7 | 7 |\n"
    (shipped / "table5.md").write_text(small)
    for extra in ({"DATASET_STEPS": "300"}, {"SHIP": "0"}):
        out = subprocess.run(["bash", str(ROOT / "scripts" / "generate_datasets.sh")], env={**env, **extra},
                             capture_output=True, text=True)
        assert out.returncode == 0 and f"{shipped} is left as it is" in out.stdout
        assert (shipped / "table5.md").read_text() == small


def test_a_code_snapshot_must_carry_the_patch_its_study_names(tmp_path):
    code, out = tmp_path / "code", tmp_path / "out"
    (code / "dher").mkdir(parents=True)
    out.mkdir()

    def snapshot():
        cmd = f'source "{ROOT}/scripts/restore_runs.sh"; snapshot_code "{code}" "{out}"'
        return subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, cwd=ROOT)

    assert snapshot().returncode == 0  # made before patches were recorded, and no patch: as it was
    (out / "snapshot.patch").write_text("--- a/dher/x.py\n+++ b/dher/x.py\n")
    got = snapshot()  # a patch named after the snapshot was made: the snapshot does not carry it
    assert got.returncode == 1 and "was made with patch none, but" in got.stderr and "remove" in got.stderr


def test_figure2_counts_a_run_only_under_its_own_settings_and_extends_it_from_its_checkpoint(tmp_path):
    """scripts/figure2.sh at a tiny budget: a longer budget goes on from the checkpoint (the first
    epoch's row unchanged); a run made with other settings (committed or in RUNS) is refused, not
    counted as done; a restored run with fewer epochs and no checkpoint is refused with what to do."""
    import os

    env = {**os.environ, "OUT": str(tmp_path / "out"), "RUNS": str(tmp_path / "runs"), "CORRECTIONS": "her",
           "PAIRS": "2", "PLOT": "0"}
    tiny = ["--n-cycles", "1", "--n-batches", "2", "--batch-size", "16", "--hidden", "16", "--layers", "1",
            "--n-test-rollouts", "1", "--torch-threads", "1"]

    def figure2(epochs, *extra):
        return subprocess.run(["bash", str(ROOT / "scripts" / "figure2.sh"), str(epochs), *tiny, *extra], env=env,
                              capture_output=True, text=True, timeout=600)

    assert figure2(1).returncode == 0
    log = tmp_path / "out" / "td3-her.csv"
    first = log.read_text().splitlines()[1]
    done = figure2(1)
    assert done.returncode == 0 and "td3-her: done" in done.stdout
    assert figure2(2).returncode == 0  # resumed to 2 epochs: the first row is the one it had
    # (a column the second epoch logs first widens the table: the first row gains an empty cell)
    assert log.read_text().splitlines()[1].rstrip(",") == first.rstrip(",") and len(log.read_text().splitlines()) == 3
    other = figure2(2, "--dh-frame", "shifted")
    assert other.returncode == 2 and "was made with other settings than this command's: dh_frame='literal' " \
        "(this command: 'shifted')" in other.stderr
    (tmp_path / "runs" / "td3-her" / "checkpoint.pt").unlink()
    stuck = figure2(3)
    assert stuck.returncode == 2 and "logs 2 epochs and has no checkpoint to go on from" in stuck.stderr


def test_same_settings_reads_committed_configs_with_notes(tmp_path):
    import json

    cfg = tmp_path / "td3-decayed.json"
    cfg.write_text(json.dumps({"env_id": "parking-v0", "algo": "td3", "correction": "decayed", "dh_frame": "shifted",
                               "n_workers": 1, "_note": "reconstructed", "torch_threads": None}))
    flags = ["--env-id", "parking-v0", "--algo", "td3", "--correction", "decayed", "--torch-threads", "1",
             "--n-workers", "1"]
    run = [".venv/bin/python", str(ROOT / "scripts" / "same_settings.py"), str(cfg), "--"]
    same = subprocess.run([*run, *flags, "--dh-frame", "shifted"], capture_output=True, text=True, cwd=ROOT)
    assert same.returncode == 0 and same.stdout == ""  # the note and the threads are not settings
    other = subprocess.run([*run, *flags], capture_output=True, text=True, cwd=ROOT)
    assert other.returncode == 1 and other.stdout.strip() == "dh_frame='shifted' (this command: 'literal')"
    # a config from before buffer_per_worker with several workers kept one buffer for all: not today's default
    cfg.write_text(json.dumps({"env_id": "parking-v0", "algo": "td3", "correction": "decayed", "dh_frame": "shifted",
                               "n_workers": 2}))
    two = [*flags[:-1], "2", "--dh-frame", "shifted"]
    shared = subprocess.run([*run, *two], capture_output=True, text=True, cwd=ROOT)
    assert shared.returncode == 1 and shared.stdout.strip() == "buffer_per_worker=False (this command: True)"
    assert subprocess.run([*run, *two, "--buffer-per-worker", "false"], capture_output=True, cwd=ROOT).returncode == 0


def test_midrun_sets_an_unfinished_run_against_its_baseline_over_the_epochs_both_have(tmp_path, capsys):
    """scripts/study_logs.py midrun on hand-made logs: a DH run at epoch 3 against a HER run of 4 epochs is
    compared over epochs 1-3 only (means by hand: 0.2 against 0.4; last 2: 0.25 against 0.6; gap
    2.5 against 0.75; HER's finished log, not a stale partial copy), a run with no baseline log says
    so, and a set-aside log is skipped."""
    mod = script("study_logs")
    part = tmp_path / "runs" / "partial"
    part.mkdir(parents=True)
    head = "epoch,test_success,diag_gap,dh_m_below_1e-3\n"
    (part / "Env-v4-dh-s1.csv").write_text(head + "1,0.1,1,0.5\n2,0.2,2,0.4\n3,0.3,3,0.05\n")
    (tmp_path / "runs" / "Env-v4-her-s1.csv").write_text("epoch,test_success,diag_gap\n1,0.0,0.5\n2,0.4,0.5\n3,0.8,1.0\n4,1.0,9\n")
    (part / "Env-v4-dh-s2.csv").write_text(head + "1,0.1,1,0.5\n")
    (part / "Env-v4-dh-s3.lost-20261220T1200Z.csv").write_text(head + "1,0.9,1,0.5\n")
    (part / "Env-v4-her-s1.csv").write_text("epoch,test_success,diag_gap\n1,0.9,9\n2,0.9,9\n3,0.9,9\n")  # stale
    out = tmp_path / "midrun.md"
    assert mod.main(["midrun", str(tmp_path), "--last", "2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert out.read_text() == text
    assert "| Env-v4-dh-s1 | 3 | 0.200 | 0.400 | 0.25 | 0.60 | +2.5 | +0.8 | 0.050 |" in text
    assert "| Env-v4-dh-s2 | 1 | no her log of seed 2 |" in text
    assert "s3" not in text
    assert mod.compare([], [], 5)["epochs"] == 0
    with pytest.raises(SystemExit):
        mod.main(["midrun", str(tmp_path / "nowhere")])


def test_gap_by_success_groups_epochs_by_their_success_not_their_number(tmp_path, capsys):
    """scripts/study_logs.py gap-by-success on a hand-made log: past the first 2 epochs, the epochs at success
    0.0 and 0.2 fall in [0, 0.5] (mean gaps by hand: (4 + 6) / 2 = 5, original (20 + 30) / 2 = 25)
    and the one at 0.9 in (0.5, 1]; an unfinished run is named so, and bad edges are refused."""
    mod = script("study_logs")
    runs = tmp_path / "runs"
    (runs / "partial").mkdir(parents=True)
    head = "epoch,test_success,diag_gap,diag_gap_original,diag_gap_hindsight,diag_q,diag_return\n"
    (runs / "E-v4-her-s0.csv").write_text(head + "1,0.9,99,99,99,99,99\n2,0.0,99,99,99,99,99\n"
                                          "3,0.0,4,20,1,-3,-7\n4,0.2,6,30,2,-4,-10\n5,0.9,1,,0.5,-3,-4\n")
    (runs / "partial" / "E-v4-dh-s0.csv").write_text(head + "1,0.1,1,1,1,1,1\n2,0.1,1,1,1,1,1\n3,0.6,2,3,1,-2,-4\n")
    (runs / "E-v4-bc-s0.csv").write_text("epoch,test_success\n1,0.5\n")  # no diagnostic: no rows
    out = tmp_path / "g.md"
    assert mod.main(["gap-by-success", str(tmp_path), "--edges", "0.5", "--skip", "2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert out.read_text() == text
    assert "| E-v4-her-s0 | [0, 0.5] | 2 | +5.0 | +25.0 | +1.5 | -3.5 | -8.5 |" in text
    assert "| E-v4-her-s0 | (0.5, 1] | 1 | +1.0 | - | +0.5 | -3.0 | -4.0 |" in text
    assert "| E-v4-dh-s0 (unfinished, 3 epochs) | (0.5, 1] | 1 | +2.0 |" in text
    assert "E-v4-dh-s0 (unfinished, 3 epochs) | [0" not in text and "bc" not in text
    for bad in ("0.5,0.2", "1.2", "x"):
        with pytest.raises(SystemExit):
            mod.main(["gap-by-success", str(tmp_path), "--edges", bad])
    assert "(c)" not in text


def test_an_old_archer_logs_critic_scale_cells_are_marked(tmp_path, capsys):
    """An ARCHER log written before dher logged diag_q_critic has Q on its critic's scale: gap-by-success marks its
    Q, gap and original-goal gap (not the relabelled-goal gap or the return), midrun its gap, each with a note;
    an ARCHER log with diag_q_critic (the env's units) is not marked."""
    mod = script("study_logs")
    runs = tmp_path / "runs"
    (runs / "partial").mkdir(parents=True)
    head = "epoch,test_success,diag_gap,diag_gap_original,diag_gap_hindsight,diag_q,diag_return"
    (runs / "E-v4-her-s0.csv").write_text(head + "\n1,0.1,2,3,1,-5,-7\n")
    (runs / "partial" / "E-v4-archer_3-s0.csv").write_text(head + "\n1,0.1,2,3,1,-5,-7\n")
    (runs / "partial" / "E-v4-archer-s1.csv").write_text(head + ",diag_q_critic\n1,0.1,2,3,1,-5,-7,-9\n")
    (runs / "E-v4-her-s1.csv").write_text(head + "\n1,0.1,2,3,1,-5,-7\n")
    mod.main(["gap-by-success", str(tmp_path), "--skip", "0"])
    text = capsys.readouterr().out
    assert "| E-v4-archer_3-s0 (unfinished, 1 epochs) | [0, 0.2] | 1 | +2.0 (c) | +3.0 (c) | +1.0 | -5.0 (c) | -7.0 |" in text
    assert "| E-v4-archer-s1 (unfinished, 1 epochs) | [0, 0.2] | 1 | +2.0 | +3.0 | +1.0 | -5.0 | -7.0 |" in text
    assert "| E-v4-her-s0 | [0, 0.2] | 1 | +2.0 | +3.0 |" in text and "(c): on the critic's scale" in text
    mod.main(["midrun", str(tmp_path)])
    text = capsys.readouterr().out
    assert "| E-v4-archer_3-s0 | 1 | 0.100 | 0.100 | 0.10 | 0.10 | +2.0 (c) | +2.0 | - |" in text
    assert "| E-v4-archer-s1 | 1 | 0.100 | 0.100 | 0.10 | 0.10 | +2.0 | +2.0 | - |" in text
    assert "(c): on the critic's scale" in text
    (runs / "E-v4-archer-s2.csv").write_text(head + "\n1,0.1,2,3,1,-5,-7\n")  # finished, old: named in the note
    (runs / "E-v4-archer-s3.csv").write_text(head + ",diag_q_critic\n1,0.1,2,3,1,-5,-7,-9\n")  # finished, new
    mod.main(["critic-note", str(tmp_path)])
    assert capsys.readouterr().out.startswith("Note, for E-v4-archer-s2: on the critic's scale")
    (runs / "E-v4-archer-s2.csv").unlink()
    mod.main(["critic-note", str(tmp_path)])
    assert capsys.readouterr().out == ""


def test_filtered_share_measures_each_reading_on_a_runs_buffer(tmp_path):
    """scripts/filtered_share.py on a point-env run's buffer: plain HER keeps about 20 % of its rows on
    their own goals (k = 4), Filtered-HER's rule under the row and goal readings keeps more (its
    fallbacks), and the random reading rejects fewer goals than the future readings (a goal from
    another episode is rarely where the object already is)."""
    import sys

    from dher.online.config import TrainConfig
    from dher.online.train import Trainer

    run = tmp_path / "run"
    t = Trainer(TrainConfig(env_id="dher/PointGoal-v0", epochs=2, n_cycles=2, n_batches=2, batch_size=16, hidden=16,
                            layers=1, n_workers=1, n_test_rollouts=1, torch_threads=1, progress=False,
                            tensorboard=False), run)
    t.train()
    t.close()
    out = tmp_path / "share.md"
    got = subprocess.run([sys.executable, str(ROOT / "scripts" / "filtered_share.py"), str(run), "--batches", "20",
                          "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert got.returncode == 0, got.stderr
    rows = {ln.split("|")[1].strip(): [c.strip() for c in ln.split("|")[2:6]] for ln in out.read_text().splitlines()
            if ln.startswith("| ") and not ln.startswith("| reading")}
    assert set(rows) == {"HER (no rule)", "row", "goal", "random"} and rows["HER (no rule)"][0] == "-"
    her_original = float(rows["HER (no rule)"][1])
    assert abs(her_original - 0.2) < 0.05  # 20 batches of 256 rows: the binomial sd is 0.006
    assert float(rows["row"][1]) > her_original and float(rows["goal"][1]) > her_original
    assert float(rows["random"][0]) < float(rows["row"][0])
    bad = subprocess.run([sys.executable, str(ROOT / "scripts" / "filtered_share.py"), str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and bad.stderr.startswith("filtered_share: error: ")


def test_every_script_is_read_whole_before_it_runs():
    """bash reads a script as it runs it: an edit to a study script during its hours of runs (a commit, a
    checkout) would change what the running one does next, or break it mid-line.  Each runnable script
    is one function, called with its exit on the last line, so bash has read all of it before the first
    command."""
    import re

    for script in sorted(ROOT.glob("scripts/*.sh")):
        top = [line for line in script.read_text().splitlines() if line and not line.startswith(("#", " ", "\t"))]
        if script.name == "restore_runs.sh":  # sourced by the others: function definitions only
            assert all(re.match(r"^\w+\(\) \{", line) or line == "}" for line in top), script
            continue
        assert top[0] == "set -euo pipefail" and top[1].startswith("main() {"), script
        # the call and the exit on one line: bash reads a line whole before it runs it, so nothing after main's
        # call is read from the file once main has begun
        assert top[-2:] == ["}", 'main "$@"; exit  # on one line: bash has read it before main runs'], script
