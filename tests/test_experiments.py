"""dher compare: planning, a local two-run comparison, resume of a finished comparison, Ray."""

import json

from dher.core import runio

import pytest

from dher.cli import main
from dher.compare.online import plan, run_one

TINY = {"n_workers": 1, "n_cycles": 1, "n_batches": 2, "batch_size": 16, "hidden": 16, "layers": 1,
        "n_test_rollouts": 1, "torch_threads": 1, "tensorboard": False}


def test_plan_variants_and_errors(tmp_path):
    cfgs = plan("dher/PointGoal-v0", ["her", "cher_dh"], [0, 1], 3, TINY, tmp_path)
    assert len(cfgs) == 4
    assert {(c["selector"], c["correction"], c["seed"]) for c in cfgs} == {
        ("uniform", "her", 0), ("uniform", "her", 1), ("cher", "decayed", 0), ("cher", "decayed", 1)}
    assert cfgs[0]["run_dir"].endswith("dher-PointGoal-v0-her-s0")
    # a MODULE:ID env id names no folder with a colon (TensorBoard's --logdir name:path, scp and rsync misread it)
    named = plan("mypkg.envs:mine/Reach-v0", ["her"], [0], 1, TINY, tmp_path)
    assert named[0]["run_dir"].endswith("mypkg.envs-mine-Reach-v0-her-s0") and ":" not in named[0]["run_dir"]
    from dher.online.config import TrainConfig
    from dher.online.train import default_run_dir

    assert ":" not in str(default_run_dir(TrainConfig(env_id="mypkg.envs:mine/Reach-v0")))
    with pytest.raises(ValueError, match="unknown variants"):
        plan("dher/PointGoal-v0", ["dh2"], [0], 1, TINY, tmp_path)
    # --correction's value (decayed) names the variant that sets it alone (dh): a new user's first try
    with pytest.raises(ValueError, match=r"unknown variants \['decayed'\] \(the variant of decayed alone is dh\); "):
        plan("dher/PointGoal-v0", ["her", "decayed"], [0], 1, TINY, tmp_path)


def test_compare_command_writes_table_and_reuses_runs(tmp_path, capsys):
    args = ["compare", "--env-id", "dher/PointGoal-v0", "--variants", "her,dh", "--seeds", "0", "--epochs", "1",
            "--runs-root", str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--set"]
    args += [f"{k}={v}" for k, v in TINY.items()]
    assert main(args) == 0
    text = (tmp_path / "out" / "table.md").read_text()
    assert "| DDPG + HER | 1 | 1 |" in text and "| DDPG + DH | 1 | 1 |" in text
    assert (tmp_path / "out" / "curves.png").exists()
    first = (tmp_path / "runs" / "dher-PointGoal-v0-her-s0" / "progress.csv").read_text()
    assert main(args) == 0  # a second call finds the runs finished and trains nothing more
    assert (tmp_path / "runs" / "dher-PointGoal-v0-her-s0" / "progress.csv").read_text() == first
    record = json.loads((tmp_path / "out" / "runs.json").read_text())
    assert record["runs"] and record["command"]["variants"] == "her,dh"
    assert "func" not in record["command"]  # the command's options, not the handler's repr
    # a log without its checkpoint (restored from a commit) cannot resume: it is kept and tabulated, never retrained
    (tmp_path / "runs" / "dher-PointGoal-v0-her-s0" / "checkpoint.pt").unlink()
    assert main([*args[:8], "2", *args[9:]]) == 0  # --epochs 2: the other run resumes to 2, this one stays
    assert (tmp_path / "runs" / "dher-PointGoal-v0-her-s0" / "progress.csv").read_text() == first
    assert not (tmp_path / "runs" / "dher-PointGoal-v0-her-s0" / "checkpoint.pt").exists()
    assert len(runio.read_csv(tmp_path / "runs" / "dher-PointGoal-v0-dh-s0" / "progress.csv")) == 2
    # the first command again (--epochs 1): the DH run, now past it, counts as done and is kept as it is (its resume
    # to fewer epochs was refused after "nothing to train", and no table was written)
    capsys.readouterr()
    assert main(args) == 0
    assert "2 of 2 runs are done already" in capsys.readouterr().out  # (the kept run is named on the run's stderr)
    assert len(runio.read_csv(tmp_path / "runs" / "dher-PointGoal-v0-dh-s0" / "progress.csv")) == 2
    assert "| DDPG + HER | 1 | 1 |" in (tmp_path / "out" / "table.md").read_text()
    # a comparison of fewer runs into the same --out would replace the report of both: refused before it
    # trains, the report kept; another --out takes it; a folder holding a table no comparison wrote is refused
    report = {f: (tmp_path / "out" / f).read_bytes() for f in ("table.md", "runs.json", "curves.png")}
    fewer = ["compare", "--env-id", "dher/PointGoal-v0", "--variants", "her", "--seeds", "1", "--epochs", "1",
             "--runs-root", str(tmp_path / "runs"), "--set", *[f"{k}={v}" for k, v in TINY.items()]]
    capsys.readouterr()
    assert main([*fewer, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert (f"--out {tmp_path / 'out'} holds the report of another comparison (its runs.json lists 2 runs this one "
            "does not plan: dher-PointGoal-v0-her-s0, dher-PointGoal-v0-dh-s0)") in err, err
    assert not (tmp_path / "runs" / "dher-PointGoal-v0-her-s1").exists()
    assert {f: (tmp_path / "out" / f).read_bytes() for f in report} == report
    assert main([*fewer, "--out", str(tmp_path / "out1")]) == 0
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "table.md").write_text("my own notes\n")
    assert main([*fewer, "--out", str(tmp_path / "mine")]) == 2
    assert "holds table.md but no runs.json" in capsys.readouterr().err
    assert (tmp_path / "mine" / "table.md").read_text() == "my own notes\n"
    (tmp_path / "figure").mkdir()  # a figure of its own (a study's committed curves.png) is not replaced either
    (tmp_path / "figure" / "curves.png").write_bytes(b"my figure")
    assert main([*fewer, "--out", str(tmp_path / "figure")]) == 2
    assert "holds curves.png but no runs.json" in capsys.readouterr().err
    assert (tmp_path / "figure" / "curves.png").read_bytes() == b"my figure"


def test_a_report_written_meanwhile_by_another_comparison_is_not_replaced(tmp_path, capsys, monkeypatch):
    """Two comparisons into one --out, side by side: both pass the check before they train; the one
    that ends second finds the other's runs.json and refuses, its runs kept, the other's report whole."""
    import dher.compare.online as online

    out = tmp_path / "out"
    trained = []

    def beside(cfgs, *a, **k):  # while this comparison trains, another writes its report into --out
        out.mkdir()
        (out / "runs.json").write_text(json.dumps({"runs": [str(tmp_path / "runs" / "other-s0")]}))
        (out / "table.md").write_text("the other comparison's table\n")
        trained.extend(c["run_dir"] for c in cfgs)
        return [c["run_dir"] for c in cfgs]

    monkeypatch.setattr(online, "execute", beside)
    args = ["compare", "--env-id", "dher/PointGoal-v0", "--variants", "her", "--seeds", "0", "--epochs", "1",
            "--runs-root", str(tmp_path / "runs"), "--out", str(out), "--set", *[f"{k}={v}" for k, v in TINY.items()]]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "holds the report of another comparison" in err and "its runs are trained and kept" in err, err
    assert trained and (out / "table.md").read_text() == "the other comparison's table\n"
    assert json.loads((out / "runs.json").read_text())["runs"] == [str(tmp_path / "runs" / "other-s0")]
    from dher.compare.pool import check_report_dir

    (tmp_path / "off").mkdir()
    (tmp_path / "off" / "figure6_hopper.png").write_bytes(b"x")
    with pytest.raises(ValueError, match="holds figure6_hopper.png but no runs.json"):
        check_report_dir(tmp_path / "off", [], ("table7.md", "figure6_*.png"))
    check_report_dir(tmp_path / "none", [], ("table7.md", "figure6_*.png"))  # no folder yet: nothing to keep
    (tmp_path / "copied").mkdir()  # a report whose runs root was copied: the same names at other paths, said so
    (tmp_path / "copied" / "runs.json").write_text(json.dumps({"runs": [str(tmp_path / "old" / "x-s0")]}))
    with pytest.raises(ValueError, match="runs of these names at other paths .* a copied or moved --runs-root"):
        check_report_dir(tmp_path / "copied", [{"run_dir": str(tmp_path / "new" / "x-s0")}], ("table.md",))
    (tmp_path / "afile").write_text("x")  # a file where the report's folder would go: refused before training
    for out in (tmp_path / "afile", tmp_path / "afile" / "sub"):
        with pytest.raises(ValueError, match=f"{tmp_path / 'afile'} is a file, not a folder"):
            check_report_dir(out, [], ("table.md",))
    assert main([*args[:-len(TINY) - 1], "--out", str(tmp_path / "afile" / "sub"), "--set",
                 *[f"{k}={v}" for k, v in TINY.items()]]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


def test_bad_override_is_a_clear_error(tmp_path):
    assert main(["compare", "--env-id", "dher/PointGoal-v0", "--set", "n_wrkers=1"]) == 2


@pytest.mark.slow
def test_ray_local(tmp_path):
    """Runs go to Ray tasks, and each run's epoch lines reach the driver: the command's output has
    one per run (Ray folds lines that differ in numbers alone, the seed of a run's name, unless
    RAY_DEDUP_LOGS is off, which dher sets before it imports Ray)."""
    import importlib.util
    import subprocess
    import sys

    if importlib.util.find_spec("ray") is None:  # not imported here: the command's own import is the one tested
        pytest.skip("ray is not installed")
    env = {k: v for k, v in __import__("os").environ.items() if k != "RAY_DEDUP_LOGS"}
    out = subprocess.run([sys.executable, "-m", "dher", "compare", "--env-id", "dher/PointGoal-v0", "--variants", "her",
                          "--seeds", "0", "1", "--epochs", "1", "--ray", "local", "--runs-root", str(tmp_path / "runs"),
                          "--out", str(tmp_path / "out"), "--set", *[f"{k}={v}" for k, v in TINY.items()]],
                         capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert all((tmp_path / "runs" / f"dher-PointGoal-v0-her-s{s}" / "checkpoint.pt").exists() for s in (0, 1))
    seen = out.stdout + out.stderr
    assert all(f"[dher-PointGoal-v0-her-s{s}] epoch 1/1 test_success=" in seen for s in (0, 1)), seen[-2000:]
    assert "repeated" not in seen and "\x1b[" not in seen  # not a terminal: no colour codes



def test_status_is_a_manifest_of_planned_runs(tmp_path, capsys):
    def compare(seeds, *extra):
        return main(["compare", "--env-id", "dher/PointGoal-v0", "--variants", "her,dh", "--seeds", *seeds,
                     "--epochs", "1", "--runs-root", str(tmp_path / "runs"), "--out", str(tmp_path / "out"),
                     *extra, "--set", *[f"{k}={v}" for k, v in TINY.items()]])

    def states():
        assert compare(["0", "1"], "--status") == 0
        rows = [line.strip("| ").split(" | ") for line in capsys.readouterr().out.splitlines()[2:]]
        return [(run, state) for run, _, state in rows]

    # seed-major: both variants of seed 0 come first; --status trains nothing
    assert states() == [("dher-PointGoal-v0-her-s0", "not started"), ("dher-PointGoal-v0-dh-s0", "not started"),
                        ("dher-PointGoal-v0-her-s1", "not started"), ("dher-PointGoal-v0-dh-s1", "not started")]
    assert not (tmp_path / "runs").exists()
    assert compare(["0"]) == 0
    capsys.readouterr()
    assert [s for _, s in states()] == ["done (1 epochs)", "done (1 epochs)", "not started", "not started"]
    # an impossible pool is refused before the done runs are announced (no "done already" line above the error)
    assert compare(["0"], "--jobs", "0") == 2
    out, err = capsys.readouterr()
    assert out == "" and err.strip() == "dher: error: --jobs must be an integer >= 1, got 0", (out, err)
    # a command with other settings than the runs were started with: the manifest says so (the run refuses it)
    other = {**TINY, "n_cycles": TINY["n_cycles"] + 1, "batch_size": TINY["batch_size"] + 1, "hidden": 7, "gamma": 0.5}
    assert main(["compare", "--env-id", "dher/PointGoal-v0", "--variants", "her", "--seeds", "0", "--epochs", "1",
                 "--runs-root", str(tmp_path / "runs"), "--status", "--set", *[f"{k}={v}" for k, v in other.items()]]) == 0
    state = capsys.readouterr().out.splitlines()[2].split(" | ")[2]
    assert state.startswith("started with other settings: ") and state.endswith(" and 1 more |"), state
    assert f"n_cycles={TINY['n_cycles']} (this command: {TINY['n_cycles'] + 1})" in state


def test_an_offline_run_kept_past_the_budget_without_its_final_is_left_out_of_the_report(tmp_path, capsys):
    """A run resumed by hand to 8 steps and stopped at 6 (its final.json scores step 4) is kept as it
    is by a comparison of 4 steps, and left out of its Table 7 with a note, not the report refused."""
    import dher
    from dher.offline.generate import point_dataset

    data = point_dataset(tmp_path / "datasets" / "point" / "point-medium.hdf5", episodes=20, seed=0)
    run = tmp_path / "runs" / "point-medium-bc-s0"
    dher.learn_offline(data, algo="bc", steps=4, eval_every=2, eval_episodes=1, final_episodes=1, pi_hidden=8,
                       torch_threads=1, progress=False, run_dir=run)
    cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**cfg, "steps": 8}))
    rows = runio.read_csv(run / "progress.csv")
    runio.write_csv(run / "progress.csv", [*rows, {**rows[-1], "step": 6}])
    assert main(["offline-compare", "--datasets-dir", str(tmp_path / "datasets"), "--envs", "point", "--subsets",
                 "medium", "--methods", "bc", "--seeds", "0", "--runs-root", str(tmp_path / "runs"), "--out",
                 str(tmp_path / "out"), "--set", "steps=4", "eval_every=2", "eval_episodes=1", "final_episodes=1",
                 "pi_hidden=8", "torch_threads=1"]) == 0
    table = (tmp_path / "out" / "table7.md").read_text()
    assert table.startswith("Left out: 1 run resumed beyond this comparison's budget and stopped before their end "
                            "(point-medium-bc-s0): their final.json scores an earlier step"), table
    assert json.loads((tmp_path / "out" / "runs.json").read_text())["runs"] == [str(run)]
    assert "Left out: 1 run" in capsys.readouterr().out
    from dher.offline.report import final_of_another_step

    assert final_of_another_step(run) == 4
    (run / "final.json").write_text(json.dumps({"step": None}))  # unreadable: no step to compare, no traceback
    assert final_of_another_step(run) is None
    # a folder of the --envs name without its datasets is said so, not suggested as its own correction
    (tmp_path / "datasets" / "myenv").mkdir()
    assert main(["offline-compare", "--datasets-dir", str(tmp_path / "datasets"), "--envs", "myenv", "--subsets",
                 "medium", "--methods", "bc", "--seeds", "0", "--runs-root", str(tmp_path / "runs2")]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'datasets' / 'myenv'} holds no myenv-<subset> dataset" in err and "did you mean myenv" not in err


def test_offline_status_is_a_manifest_and_help_lists_the_presets(tmp_path, capsys):
    """dher offline-compare --status says, for each planned run, done / at step k of n / not
    started, and trains nothing; both comparisons' --help list every preset with what it sets."""
    import dher
    from dher.compare.offline import METHODS
    from dher.compare.online import VARIANTS
    from dher.offline.generate import point_dataset

    data = point_dataset(tmp_path / "datasets" / "point" / "point-medium.hdf5", episodes=20, seed=0)

    def states(steps):
        assert main(["offline-compare", "--datasets-dir", str(tmp_path / "datasets"), "--envs", "point",
                     "--subsets", "medium", "--methods", "bc", "--seeds", "0", "1", "--runs-root",
                     str(tmp_path / "runs"), "--status", "--set", f"steps={steps}", "eval_every=2", "eval_episodes=1", "final_episodes=1",
                     "pi_hidden=8", "torch_threads=1"]) == 0
        out = capsys.readouterr().out
        states.note = out.split("\n\n", 1)[1] if "\n\n" in out else ""
        rows = [line.strip("| ").split(" | ") for line in out.split("\n\n")[0].splitlines()[2:]]
        return [(run, state) for run, _, state in rows]

    assert states(4) == [("point-medium-bc-s0", "not started"), ("point-medium-bc-s1", "not started")]
    assert not (tmp_path / "runs").exists()
    dher.learn_offline(data, algo="bc", steps=4, eval_every=2, eval_episodes=1, final_episodes=1, pi_hidden=8,
                       torch_threads=1, progress=False, run_dir=tmp_path / "runs" / "point-medium-bc-s0")
    assert states(4) == [("point-medium-bc-s0", "done (4 steps)"), ("point-medium-bc-s1", "not started")]
    assert states(8)[0] == ("point-medium-bc-s0", "at 4 of 8 steps")
    # resumed to 8 and evaluated at 6, its final score still step 4's: it stands at its last evaluation
    rows = runio.read_csv(tmp_path / "runs" / "point-medium-bc-s0" / "progress.csv")
    runio.write_csv(tmp_path / "runs" / "point-medium-bc-s0" / "progress.csv", [*rows, {**rows[-1], "step": 6}])
    assert states(8)[0] == ("point-medium-bc-s0", "at 6 of 8 steps")
    # a manifest needs no data: planned before the datasets are generated
    data.unlink()
    assert states(8) == [("point-medium-bc-s0", "at 6 of 8 steps"), ("point-medium-bc-s1", "not started")]
    assert f"Datasets missing, so these runs cannot start: {data} (`dher generate --env ENV" in states.note
    helps = {}
    for cmd, presets in (("offline-compare", METHODS), ("compare", VARIANTS)):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        helps[cmd] = capsys.readouterr().out
        assert all(f"\n  {name} " in helps[cmd] for name in presets), cmd
    assert "\n  dh_floor  offline DH, m >= 1e-3: algo=brac goal_conditioned=True correction=decayed dh_min=0.001\n" \
        in helps["offline-compare"]
    assert "\n  archer_3            correction=archer archer_lambda_real=3.0\n" in helps["compare"]


def test_an_interrupted_comparison_says_so_in_its_own_report(tmp_path, monkeypatch, capsys):
    import json

    from dher.compare import online

    real = online.execute

    def one_killed(cfgs, fn, jobs=1, ray=None):  # the second run's process was killed
        return real(cfgs[:1], fn, jobs, ray)

    monkeypatch.setattr(online, "execute", one_killed)
    assert main(["compare", "--env-id", "dher/PointGoal-v0", "--variants", "her", "--seeds", "0", "1", "--epochs", "1",
                 "--runs-root", str(tmp_path / "runs"), "--out", str(tmp_path / "out"),
                 "--set", *[f"{k}={v}" for k, v in TINY.items()]]) == 0
    text = (tmp_path / "out" / "table.md").read_text()
    assert text.startswith("Partial: 1 of 2 runs were interrupted (dher-PointGoal-v0-her-s1); this table has the "
                           "finished ones.")
    assert json.loads((tmp_path / "out" / "runs.json").read_text())["interrupted"] == [
        str(tmp_path / "runs" / "dher-PointGoal-v0-her-s1")]
    assert "| DDPG + HER | 1 |" in text


def test_ray_connection_errors_are_one_line_and_an_unanswering_head_is_not_waited_for(monkeypatch):
    """--ray auto without a cluster, an address nothing answers at (Ray itself retries it without
    end), a malformed address and a head Ray cannot join: one line each, naming --ray."""
    import socket
    import sys
    import types

    from dher.compare import pool
    from dher.compare.pool import execute

    asked, probed = [], []
    monkeypatch.setattr(pool, "_probe_head", probed.append)  # its own test is below

    def init(address=None, **_):
        asked.append(address)
        raise ConnectionError("Could not find any running Ray instance. Please specify the one to connect to by "
                              "setting `--address` flag or `RAY_ADDRESS` environment variable.")

    monkeypatch.setitem(sys.modules, "ray", types.SimpleNamespace(init=init))
    with pytest.raises(ValueError, match=r"--ray auto: no running Ray cluster on this machine .*or use --ray local"):
        execute([], None, ray_address="auto")
    with socket.socket() as s:  # a port nothing listens at once it is closed
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ValueError, match=rf"--ray 127\.0\.0\.1:{port}: nothing answers there .*ray start --head"):
        execute([], None, ray_address=f"127.0.0.1:{port}")
    with pytest.raises(ValueError, match="--ray myhead: give 'local', 'auto' or the head's HOST:PORT"):
        execute([], None, ray_address="myhead")
    assert asked == ["auto"]  # neither of the last two reached Ray
    with socket.socket() as srv:  # a head that answers, which Ray then fails to join
        srv.bind(("127.0.0.1", 0))
        srv.listen()
        addr = f"127.0.0.1:{srv.getsockname()[1]}"
        with pytest.raises(ValueError, match=rf"--ray ray://{addr}: Ray could not connect \(Could not find any"):
            execute([], None, ray_address=f"ray://{addr}")
    assert asked == ["auto", f"ray://{addr}"] and probed == [f"ray://{addr}"]


def test_a_head_that_answers_but_lets_no_driver_join_is_not_waited_for():
    """The probe joins the head in a child process: one that does not end in time (a port that
    answers but is no Ray head, which Ray retries without end) or that fails is one line."""
    import time

    from dher.compare.pool import _probe_head

    start = time.monotonic()
    with pytest.raises(ValueError, match=r"^--ray h:8265: something answers there, but no Ray head let a driver "
                                         r"join within 1 s; is it the head's address .*6379 by default"):
        _probe_head("h:8265", timeout=1, code="import time; time.sleep(60)")
    assert time.monotonic() - start < 10
    with pytest.raises(ValueError, match=r"^--ray h:1: Ray could not connect \(ConnectionError: no head at h:1\)$"):
        _probe_head("h:1", timeout=20, code="import sys; raise ConnectionError('no head at ' + sys.argv[1])")
    _probe_head("h:2", timeout=20, code="import sys; assert sys.argv[1] == 'h:2'")  # joined: nothing to say


def test_a_comparison_says_which_runs_are_done_already(capsys):
    from dher.compare.pool import announce_done

    cfgs = [{"run_dir": "a", "epochs": 2}, {"run_dir": "b", "epochs": 2}, {"run_dir": "c", "epochs": 2}]
    logged = {"a": 2, "b": 1, "c": 0}
    announce_done(cfgs, "epochs", lambda c, budget: (logged[c["run_dir"]], logged[c["run_dir"]] >= c[budget]))
    assert capsys.readouterr().out == "1 of 3 runs are done already and kept as they are; training the other 2\n"
    logged.update(b=2, c=3)
    announce_done(cfgs, "epochs", lambda c, budget: (logged[c["run_dir"]], logged[c["run_dir"]] >= c[budget]))
    assert capsys.readouterr().out == "3 of 3 runs are done already and kept as they are; nothing to train\n"
    announce_done(cfgs[1:], "epochs", lambda c, budget: (0, False))
    assert capsys.readouterr().out == ""


def test_each_run_of_a_comparison_says_where_it_is(tmp_path, capsys):
    """A comparison's run prints a line when it starts or resumes and one per epoch, named by its run
    (the command was silent until a whole run had finished: hours at the paper's budget)."""
    cfg = plan("dher/PointGoal-v0", ["her"], [0], 2, TINY, tmp_path)[0]
    run_one(cfg)
    name = "dher-PointGoal-v0-her-s0"
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"[{name}] starting (2 epochs)" and len(lines) == 3
    assert lines[1].startswith(f"[{name}] epoch 1/2 test_success=") and lines[2].startswith(f"[{name}] epoch 2/2 ")
    run_one({**cfg, "epochs": 3})
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"[{name}] resuming at epoch 2/3" and lines[1].startswith(f"[{name}] epoch 3/3 ")
    run_one({**cfg, "epochs": 3})  # done: nothing to say
    assert capsys.readouterr().out == ""


def test_ray_tasks_get_absolute_folders_and_folders_this_machine_lacks_are_an_error(tmp_path, monkeypatch):
    """Each Ray task gets its run folder as an absolute path (a task on another node starts in another
    folder) and the driver returns the planned paths; runs whose folders the driver cannot see (a
    runs root that is not shared) are one error naming --runs-root, not a table of nothing."""
    import sys
    import types

    from dher.compare import pool
    from dher.compare.pool import execute

    sent = []

    class Task:
        def __init__(self, fn):
            self.fn = fn

        def remote(self, cfg):
            sent.append(cfg)
            return len(sent) - 1  # a ref

    fake = types.SimpleNamespace(init=lambda **_: None, remote=lambda **_: Task,
                                 wait=lambda refs, num_returns: (refs[:1], refs[1:]), get=lambda refs: refs)
    monkeypatch.setitem(sys.modules, "ray", fake)
    monkeypatch.setattr(pool, "_ray_init", lambda ray, address: None)
    monkeypatch.chdir(tmp_path)
    cfgs = [{"run_dir": "runs/a"}, {"run_dir": "runs/b"}]
    with pytest.raises(ValueError, match=r"--ray: 2 of 2 runs ended but their folders are not on this machine "
                                         r"\(runs/a, \.\.\.\): put the runs root \(--runs-root\) on a filesystem"):
        execute(cfgs, None, ray_address="local", log=lambda *_: None)
    assert [c["run_dir"] for c in sent] == [str(tmp_path / "runs/a"), str(tmp_path / "runs/b")]
    assert all(c["torch_threads"] == 1 for c in sent)
    for name in ("a", "b"):
        (tmp_path / "runs" / name).mkdir(parents=True)
        (tmp_path / "runs" / name / "config.json").write_text("{}")
    assert execute(cfgs, None, ray_address="local", log=lambda *_: None) == ["runs/a", "runs/b"]
