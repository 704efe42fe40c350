"""The command line: clear errors, a short run, evaluate."""

import json
import subprocess
import sys


def dher(*args, **kw):
    return subprocess.run([sys.executable, "-m", "dher", *args], capture_output=True, text=True, timeout=300, **kw)


def test_unknown_env_is_a_clear_error(tmp_path):
    out = dher("train", "--env-id", "FetchPushh-v4", "--run-dir", str(tmp_path / "r"))
    assert out.returncode == 2
    assert "unknown env id 'FetchPushh-v4'" in out.stderr and "FetchPush-v4" in out.stderr
    assert "Traceback" not in out.stderr


def test_impossible_config_is_a_clear_error(tmp_path):
    out = dher("train", "--preset", "point", "--gamma", "1.5", "--run-dir", str(tmp_path / "r"))
    assert out.returncode == 2 and "--gamma must be in [0, 1)" in out.stderr
    out = dher("train", "--preset", "point", "--epochs", "abc")
    assert out.returncode == 2 and "invalid int value" in out.stderr


def test_train_then_evaluate(tmp_path):
    run = tmp_path / "r"
    out = dher("train", "--preset", "point", "--epochs", "1", "--n-cycles", "2", "--hidden", "16",
               "--run-dir", str(run), "--progress", "false", "--torch-threads", "1")
    assert out.returncode == 0, out.stderr
    assert {"config.json", "run.json", "progress.csv", "curve.png", "checkpoint.pt", "tb"} <= {p.name for p in run.iterdir()}
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["epochs"] == 1 and cfg["env_id"] == "dher/PointGoal-v0"
    ev = dher("evaluate", str(run), "--episodes", "5")
    assert ev.returncode == 0, ev.stderr
    res = json.loads(ev.stdout.strip().splitlines()[-1])
    assert res["episodes"] == 5 and 0.0 <= res["success_rate"] <= 1.0 and res["epoch"] == 1
    assert res["finished"] is True and res["planned_epochs"] == 1  # an unfinished run's JSON says so
    again = dher("train", "--resume", str(run))  # a finished run: said so, not "resuming ... at epoch 1/1"
    assert again.returncode == 0 and f"{run} is already finished (1/1 epochs): pass --epochs N" in again.stdout


def test_a_mistyped_or_abbreviated_flag_is_named_against_its_subcommand(tmp_path, capsys):
    from dher.cli import main

    for argv, want in [
        (["train", "--preset", "point", "--n-cylces", "2"], "unrecognized arguments: --n-cylces 2; did you mean "
                                                              "--n-cycles? (see 'dher train --help')"),
        (["train", "--preset", "point", "--epoch", "1"], "did you mean --epochs? (see 'dher train --help')"),  # no guess
        (["evaluate", str(tmp_path), "--episode", "3"], "did you mean --episodes? (see 'dher evaluate --help')"),
        (["offline", "--steps", "3", "--zzz", "1"], "unrecognized arguments: --zzz 1 (see 'dher offline --help')"),
    ]:
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
        err = capsys.readouterr().err
        assert code == 2 and err.startswith("dher: error: ") and want in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "run").exists() and list(tmp_path.iterdir()) == []


def test_a_value_that_starts_with_a_minus_is_the_flags_value():
    """``--reward-range -1,0``, as the help's own example writes the range, is the flag's value (argparse
    read it as an unknown option and asked for the argument); a flag after a value-taking flag stays a flag."""
    import pytest

    from dher.cli import _values_joined, build_parser

    parser = build_parser()
    argv = ["train", "--reward-range", "-1,0", "--epochs", "2"]
    assert _values_joined(parser, argv) == ["train", "--reward-range=-1,0", "--epochs", "2"]
    assert parser.parse_args(_values_joined(parser, argv)).reward_range == "-1,0"
    assert _values_joined(parser, ["train", "--reward-range", "--epochs", "2"]) == ["train", "--reward-range",
                                                                                    "--epochs", "2"]
    assert _values_joined(parser, ["train", "--set", "-x"]) == ["train", "--set", "-x"]  # not a train flag: as given
    assert _values_joined(parser, ["train", "--gamma", "-0.5"]) == ["train", "--gamma=-0.5"]
    assert _values_joined(parser, ["train", "--reward-range", "-inf,0"]) == ["train", "--reward-range=-inf,0"]
    # a mistyped flag after a value-taking one is no value: argparse still refuses it, not a run folder "--overwite"
    typo = ["train", "--run-dir", "--overwite", "--epochs", "1"]
    assert _values_joined(parser, typo) == typo
    with pytest.raises(SystemExit):
        parser.parse_args(_values_joined(parser, typo))
    assert _values_joined(parser, ["train", "--run-dir", "-x"]) == ["train", "--run-dir", "-x"]


def test_version_and_help_read_as_text(capsys):
    """``dher --version`` prints the version (it asked for a command); the comparisons' --help show
    their docstrings without reStructuredText's double backticks."""
    import pytest

    import dher
    from dher.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"dher {dher.__version__}"
    for command in ("compare", "offline-compare"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = capsys.readouterr().out
        assert "--jobs" in text and "``" not in text


def test_output_to_a_file_gets_a_line_per_epoch_not_the_bar(tmp_path):
    """``dher train ... > log 2>&1`` wrote one line of carriage-return redraws and no epoch's result
    (the bar is for a terminal): output that is no terminal gets a line per epoch; ``--progress
    true`` keeps the bar."""
    base = ("train", "--preset", "point", "--epochs", "2", "--n-cycles", "1", "--hidden", "16", "--torch-threads", "1")
    out = dher(*base, "--run-dir", str(tmp_path / "a"))
    assert out.returncode == 0, out.stderr
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("epoch ")]
    assert [ln.split()[1] for ln in lines] == ["1/2", "2/2"] and "cycle/s" not in out.stderr
    out = dher(*base, "--run-dir", str(tmp_path / "b"), "--progress", "true")
    assert out.returncode == 0 and not [ln for ln in out.stdout.splitlines() if ln.startswith("epoch ")]
    assert "2/2 [" in out.stderr and "cycle/s" in out.stderr  # the bar, as asked


def test_a_stable_baselines3_flag_gets_dher_s_way_as_in_python():
    """``dher train --device cuda`` was answered "did you mean --dh-reduce?"; the command line answers
    Stable-Baselines3's (and, offline, d3rlpy's) keywords as the Python API does, in flags."""
    out = dher("train", "--device", "cuda")
    assert out.returncode == 2 and "did you mean" not in out.stderr
    assert ("Stable-Baselines3's keywords in dher: --device: nothing: dher trains on the CPU (--precision bf16 on a CPU "
            "with native bfloat16)") in out.stderr
    out = dher("train", "--learning-rate", "1e-3", "--epochz", "3")
    assert "did you mean --epochs?; Stable-Baselines3's keywords in dher: --learning-rate: --lr-actor and --lr-critic" \
        in out.stderr
    out = dher("offline", "--learning-rate", "1")
    assert "--learning-rate: --lr-q (critics, BCQ's VAE), --lr-pi (the policy) and --lr-bc" in out.stderr
