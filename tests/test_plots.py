"""Figures and tables from run directories, on hand-made CSVs."""

import json

import math
from pathlib import Path

import pytest

from dher.plots import curves, expand_runs, figure2, figure2_table, label_of, paired, paired_interval, table, table4
from dher.core import runio
from dher.core.runio import write_csv


def fake_run(path, correction, successes, diag=False):
    path.mkdir(parents=True)
    cfg = {"algo": "ddpg", "correction": correction, "selector": "uniform"}
    if correction == "decayed":
        cfg["dh_frame"] = "literal"
    (path / "config.json").write_text(json.dumps(cfg))
    rows = []
    for i, s in enumerate(successes):
        row = {"epoch": i + 1, "test_success": s}
        if diag:
            row.update(diag_q=-1.0 * i, diag_return=-2.0 * i)
        rows.append(row)
    write_csv(path / "progress.csv", rows)
    return path


def test_table_mean_and_std(tmp_path):
    runs = [fake_run(tmp_path / "a", "her", [0.1, 0.5]), fake_run(tmp_path / "b", "her", [0.2, 0.7]),
            fake_run(tmp_path / "c", "decayed", [0.3, 0.9])]
    text = table(runs, tmp_path / "t.md", last=2)
    # HER finals 0.5 and 0.7: mean 0.6, population std 0.1; two-epoch means 0.3 and 0.45
    assert "| DDPG + HER | 2 | 2 | 0.600 +- 0.100 | 0.50, 0.70 | 0.375 +- 0.075 |" in text
    assert "| DDPG + DH | 1 | 2 | 0.900 +- 0.000 | 0.90 | 0.600 +- 0.000 |" in text


def test_an_offline_runs_final_is_its_final_evaluation(tmp_path):
    """An offline run's 'final' is its final evaluation (final.json, as Table 7 reads it), not its
    last evaluation during training (another number, of fewer episodes: the two tables disagreed);
    a final.json of an earlier step is passed over, and the note says how many seeds had one."""
    def offline_run(name, seed, final_step, final_score):
        run = tmp_path / name
        run.mkdir()
        (run / "config.json").write_text(json.dumps({"dataset": "/d/hopper-medium.hdf5", "algo": "bc", "seed": seed,
                                                     "steps": 10}))
        write_csv(run / "progress.csv", [{"step": 5, "score_local_ref": 10.0}, {"step": 10, "score_local_ref": 20.0}])
        (run / "final.json").write_text(json.dumps({"step": final_step, "score_local_ref": final_score}))
        return run

    a = offline_run("a", 0, 10, 30.0)
    text = table([a], tmp_path / "t.md", key="score_local_ref", last=2)
    assert "| BC | 1 | 10 | 30.000 +- 0.000 | 30.00 | 15.000 +- 0.000 |" in text
    assert "1 of 1 seeds have one" in text and "gives its last one during training" not in text
    b = offline_run("b", 1, 5, 99.0)  # scores step 5, not the step 10 its log ends at
    text = table([a, b], tmp_path / "t.md", key="score_local_ref", last=2)
    assert "| BC | 2 | 10 | 25.000 +- 5.000 | 30.00, 20.00 | 15.000 +- 0.000 |" in text
    assert "1 of 2 seeds have one" in text and "gives its last one during training" in text
    online = table([fake_run(tmp_path / "c", "her", [0.1, 0.5])], tmp_path / "u.md")
    assert "Offline runs" not in online
    # a score that was not finite is written as null: no finite final, not a traceback
    text = table([offline_run("n", 2, 10, None)], tmp_path / "n.md", key="score_local_ref", last=2)
    assert "| BC | 1 | 10 | nan +- nan | nan |" in text


def test_seeds_of_different_budgets_are_compared_at_the_shortest(tmp_path):
    """Seed 0 ran 2 epochs (0.1, 0.2), seed 1 ran 4 (0.3, 0.4, 0.8, 0.9): both are read at epoch 2,
    finals 0.2 and 0.4 (mean 0.3, std 0.1), and the table says the longer run was cut; paired
    measures see the cut rows too."""
    a, b = seeded_run(tmp_path / "a", "her", 0, [0.1, 0.2]), seeded_run(tmp_path / "b", "her", 1, [0.3, 0.4, 0.8, 0.9])
    for run, n in ((a, 2), (b, 4)):
        cfg = json.loads((run / "config.json").read_text())
        (run / "config.json").write_text(json.dumps({**cfg, "epochs": n, "env_id": "FetchPush-v4"}))
    text = table([a, b], tmp_path / "t.md", last=2)
    assert "| DDPG + HER | 2 | 2 (longer runs cut here) | 0.300 +- 0.100 | 0.20, 0.40 | 0.250 +- 0.100 |" in text
    from dher.plots import cut_to, per_seed
    got, _ = per_seed([a, b], lambda run, rows: len(rows))
    assert got == {"DDPG + HER": {0: 2, 1: 2}}
    assert cut_to([{"test_success": 0.1}, {"test_success": 0.2}], 1) == [{"test_success": 0.1}, {"test_success": 0.2}]
    # a cut run's evaluation scored its later policy: verdicts leaves it out instead of refusing the page
    from dher.plots import verdicts
    ev = tmp_path / "ev"
    ev.mkdir()
    (ev / "b.eval.json").write_text(json.dumps({"run_dir": str(b), "epoch": 4, "success_rate": 0.9}))
    verdicts([a, b], tmp_path / "v.md", evals=ev)
    # table4 and the per-seed page read them at epoch 2 too: finals 0.2 and 0.4 (mean 0.3), not 0.2 and
    # b's evaluation of its epoch-4 policy (0.9); b's row says it was cut, and shows no evaluation
    t4 = table4([a, b], tmp_path / "t4.md", evals=ev)
    assert ("| 0.300 / 100.0% (2 seeds, 0 by evaluation, the rest by the last epoch, 1 cut at epoch 2, the shortest "
            "seed's end) |") in t4
    from dher.plots import seeds_table

    s = seeds_table([a, b], tmp_path / "s.md", evals=ev)
    # b at epoch 2: last-2 mean (0.3 + 0.4) / 2 = 0.35 (the table's window is 5: both epochs), first 0.5: never
    assert "| DDPG + HER | 1 | 2 (cut from 4) | - | 0.350 (all 2) | - | - |" in s
    assert "| DDPG + HER | 0 | 2 | - | 0.150 (all 2) | - | - |" in s


def test_a_run_that_never_measured_success_is_left_out_of_first_epochs(tmp_path):
    from dher.plots import seed_firsts

    measured = seeded_run(tmp_path / "a", "her", 0, [0.2, 0.6])
    unmeasured = seeded_run(tmp_path / "b", "her", 1, [float("nan"), float("nan")])
    got, left_out = seed_firsts([measured, unmeasured], "test_success", (0.5, 0.9), 1)
    assert got == {"DDPG + HER": {0: {0.5: 2, 0.9: None}}} and left_out == {"DDPG + HER": 1}


def test_figures_are_written(tmp_path):
    a = fake_run(tmp_path / "a", "her", [0.1, 0.5, 0.6], diag=True)
    b = fake_run(tmp_path / "b", "decayed", [0.2, 0.4, 0.8], diag=True)
    figure2([a, b], tmp_path / "f2.png")
    curves([a, b], tmp_path / "c.png")
    assert (tmp_path / "f2.png").stat().st_size > 1000 and (tmp_path / "c.png").stat().st_size > 1000


def test_table4_ratios_and_averages(tmp_path):
    def run(name, env, corr, succ):
        p = fake_run(tmp_path / name, corr, [0.0, succ])
        cfg = json.loads((p / "config.json").read_text())
        (p / "config.json").write_text(json.dumps({**cfg, "env_id": env}))
        return p

    runs = [run("a", "FetchPush-v4", "her", 0.4), run("b", "FetchPush-v4", "her", 0.6),
            run("c", "FetchPush-v4", "decayed", 0.8), run("d", "HandManipulateEggRotate-v1", "her", 0.2),
            run("e", "HandManipulateEggRotate-v1", "decayed", 0.1)]
    (tmp_path / "cmp").mkdir()
    (tmp_path / "cmp" / "runs.json").write_text(json.dumps({"runs": [str(r) for r in runs[2:]]}))
    text = table4(expand_runs(runs[:2] + [tmp_path / "cmp"]), tmp_path / "t4.md")
    # Push: HER mean 0.5, DH 0.8 (best) -> 62.5 %, 100 %; Egg: HER 0.2 (best), DH 0.1 -> 100 %, 50 %
    assert "| FetchPush-v4 | 0.500 / 62.5% (2 seeds) | 0.800 / 100.0% (1 seed) |" in text
    assert "| HandManipulateEggRotate-v1 | 0.200 / 100.0% (1 seed) | 0.100 / 50.0% (1 seed) |" in text
    assert "| average success rate | 0.350 | 0.450 |" in text
    assert "| average relative ratio | 81.2% | 75.0% |" in text
    assert "| HandManipulateEggRotate-v1 | 0.136 | 0.011 | 0.119 | 0.113 | 0.174 |" in text
    # a task where every variant scores 0 has no ratio to its best: '-', not nan%
    zero = table4([run("z1", "FetchSlide-v4", "her", 0.0), run("z2", "FetchSlide-v4", "decayed", 0.0)],
                  tmp_path / "t0.md")
    assert "| FetchSlide-v4 | 0.000 / - (1 seed) | 0.000 / - (1 seed) |" in zero
    assert "| average relative ratio | - | - |" in zero and "nan" not in zero


def test_table4_marks_incomplete_variants(tmp_path):
    a = fake_run(tmp_path / "a", "her", [0.5])
    b = fake_run(tmp_path / "b", "her", [0.5])
    c = fake_run(tmp_path / "c", "decayed", [0.25])
    for p, env in ((a, "FetchPush-v4"), (b, "FetchSlide-v4"), (c, "FetchSlide-v4")):
        (p / "config.json").write_text(json.dumps({**json.loads((p / "config.json").read_text()), "env_id": env}))
    text = table4([a, b, c], tmp_path / "t4.md")
    assert "| FetchPush-v4 | 0.500 / 100.0% (1 seed) | - |" in text
    assert "0.250 (1 of 2 tasks)" in text and "50.0% (1 of 2 tasks)" in text


def test_cli_draws_curves_of_any_column(tmp_path):
    from dher.plots import main

    a = fake_run(tmp_path / "a", "her", [0.1, 0.5, 0.6], diag=True)
    main(["curves", str(a), "--key", "diag_q", "--out", str(tmp_path / "q.png")])
    main(["table", str(a), "--key", "diag_return", "--out", str(tmp_path / "t.md")])
    assert (tmp_path / "q.png").stat().st_size > 1000
    # diag_return of the last epoch: -2.0 * 2; the last (at most 5) epochs' mean: -2.0
    assert "| DDPG + HER | 1 | 3 | -4.000 +- 0.000 | -4.00 | -2.000 +- 0.000 (all 3) |" in (tmp_path / "t.md").read_text()


def test_figure2_groups_seeds_and_tabulates_the_gap(tmp_path):
    def run(name, corr, q, ret):
        p = fake_run(tmp_path / name, corr, [0.0] * len(q))
        write_csv(p / "progress.csv", [{"epoch": i + 1, "test_success": 0.0, "diag_q": a, "diag_return": b}
                                       for i, (a, b) in enumerate(zip(q, ret))])
        return p

    runs = [run("h0", "her", [-1.0, -2.0], [-3.0, -6.0]), run("h1", "her", [-1.0, -4.0], [-3.0, -6.0]),
            run("d0", "decayed", [-5.0, -5.0], [-4.0, -4.0])]
    figure2(runs, tmp_path / "f2.png")
    assert (tmp_path / "f2.png").stat().st_size > 1000
    text = figure2_table(runs, tmp_path / "f2.md")
    # HER: final Q -2, -4 (mean -3, std 1); return -6; gaps 4, 2 (mean 3, std 1); per-seed gap means
    # (2 + 4) / 2 = 3 and (2 + 2) / 2 = 2 -> 2.5 +- 0.5.  DH: gap -1 at both epochs.
    assert "| DDPG + HER | 2 | 2 | -3.00 +- 1.00 | -6.00 +- 0.00 | 3.00 +- 1.00 | 2.50 +- 0.50 |" in text
    assert "| DDPG + DH | 1 | 2 | -5.00 +- 0.00 | -4.00 +- 0.00 | -1.00 +- 0.00 | -1.00 +- 0.00 |" in text


def test_a_decayed_config_without_a_frame_is_labelled_shifted(tmp_path):
    run = fake_run(tmp_path / "a", "decayed", [0.1])
    assert label_of(run) == "DDPG + DH"  # the literal frame, the default
    cfg = json.loads((run / "config.json").read_text())
    del cfg["dh_frame"]
    (run / "config.json").write_text(json.dumps(cfg))
    assert label_of(run) == "DDPG + DH (shifted)"  # written when shifted was the only reading


def test_archer_factors_other_than_the_default_are_in_the_label(tmp_path):
    run = fake_run(tmp_path / "a", "archer", [0.1])
    assert label_of(run) == "DDPG + ARCHER"
    cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**cfg, "archer_lambda_real": 3.0}))
    assert label_of(run) == "DDPG + ARCHER (lambda 3 / 1)"  # two factors never share a label


def test_filtered_readings_and_relabelling_strategies_are_in_the_label(tmp_path):
    run = fake_run(tmp_path / "a", "filtered", [0.1])
    cfg = json.loads((run / "config.json").read_text())
    assert label_of(run) == "DDPG + FILTERED"
    for extra, label in (({"filtered_resample": "goal"}, "DDPG + FILTERED (goal resample)"),
                         ({"replay_strategy": "random"}, "DDPG + FILTERED (random goals)"),
                         ({"correction": "her", "replay_strategy": "none"}, "DDPG + HER (no relabelling)"),
                         ({"correction": "her", "replay_strategy": "final"}, "DDPG + HER (final goals)")):
        (run / "config.json").write_text(json.dumps({**cfg, **extra}))
        assert label_of(run) == label


def seeded_run(path, correction, seed, successes):
    r = fake_run(path, correction, successes)
    cfg = json.loads((r / "config.json").read_text())
    (r / "config.json").write_text(json.dumps({**cfg, "seed": seed}))
    return r


def test_paired_differences_by_seed(tmp_path):
    def run(name, corr, seed, values):
        return seeded_run(tmp_path / name, corr, seed, values)

    runs = [run("h0", "her", 0, [9.0, 1.0, 3.0]), run("h1", "her", 1, [0.0, 5.0, 7.0]),
            run("h2", "her", 2, [0.0, 2.0, 2.0]),
            run("d0", "decayed", 0, [0.0, 0.0, 1.0]), run("d1", "decayed", 1, [0.0, 6.0, 4.0]),
            run("d2", "decayed", 2, [0.0, 1.0, 0.0]), run("a9", "archer", 9, [1.0, 1.0, 1.0])]
    text = paired(runs, tmp_path / "p.md", key="test_success", last=2)
    # last-2 means: HER 2, 6, 2; DH 0.5, 5, 0.5: differences -1.5, -1, -1.5, mean -4/3, sample std
    # 0.2887, t(2) = 4.303: half width 4.303 * 0.2887 / sqrt(3) = 0.717 (rounded: -2.050)
    assert "| DDPG + DH | 3 | 3.333 | 2.000 | -1.333 [-2.050, -0.616] | 3 of 3 | -1.50, -1.00, -1.50 |" in text
    # ARCHER shares no seed with HER: no pair, no interval
    assert "| DDPG + ARCHER | 0 | - | - | no seed in common |" in text
    mean, lo, hi = paired_interval([1.0])
    assert mean == 1.0 and math.isnan(lo) and math.isnan(hi)
    one = paired([runs[0], runs[3]], tmp_path / "one.md", key="test_success", last=2)
    assert "| DDPG + DH | 1 | 2.000 | 0.500 | -1.500 (one pair: no interval) | 1 of 1 | -1.50 |" in one
    with pytest.raises(ValueError, match=r"no run labelled 'DDPG \+ TD3'"):
        paired(runs, tmp_path / "q.md", key="test_success", baseline="DDPG + TD3")


def test_paired_first_epochs_by_seed(tmp_path):
    from dher.plots import paired_first

    def run(name, corr, seed, values):
        return seeded_run(tmp_path / name, corr, seed, values)

    runs = [run("h0", "her", 0, [0.1, 0.5, 0.9]), run("h1", "her", 1, [0.6, 0.7, 0.8]),
            run("h2", "her", 2, [0.0, 0.0, 0.2]), run("h3", "her", 3, [0.0, 0.5, 0.5]),
            run("d0", "decayed", 0, [0.5, 0.9, 0.9]), run("d1", "decayed", 1, [0.0, 0.0, 0.5]),
            run("d2", "decayed", 2, [0.0, 0.0, 0.0]), run("d3", "decayed", 3, [0.0, 0.6, 0.9])]
    text = paired_first(runs, tmp_path / "f.md")
    # level 0.5: HER 2, 1, never, 2; DH 1, 3, never, 2. Both reached on seeds 0, 1, 3: -1, +2, 0;
    # mean 1/3, sample std sqrt(((-4/3)^2 + (5/3)^2 + (1/3)^2) / 2) = sqrt(7/3) = 1.5275,
    # t(2) = 4.303: half width 4.303 * 1.5275 / sqrt(3) = 3.795 -> [-3.5, +4.1]; earlier 1, same 1, later 1
    assert ("| 0.5 | DDPG + DH | 4 | 3 | +0.3 [-3.5, +4.1] | 1 / 1 / 1 / 1 | "
            "s0: 1 vs 2, s1: 3 vs 1, s2: never vs never, s3: 2 vs 2 |") in text
    # level 0.9: HER 3, never, never, never; DH 2, never, never, 3: one pair (-1); seed 3 only DH: earlier
    assert "| 0.9 | DDPG + DH | 4 | 1 | -1.0 (one pair: no interval) | 2 / 0 / 0 / 2 |" in text
    with pytest.raises(ValueError, match="no run labelled 'DDPG \\+ TD3'"):
        paired_first(runs, tmp_path / "g.md", baseline="DDPG + TD3")
    # over a 2-epoch moving mean, level 0.5: HER means (0.3, 0.7), (0.65, 0.75), (0, 0.1), (0.25, 0.5) -> 3, 2,
    # never, 3; DH (0.7, 0.9), (0, 0.25), (0, 0), (0.3, 0.75) -> 2, never, never, 3: pairs on seeds 0 and 3: -1, 0
    two = paired_first(runs, tmp_path / "w.md", window=2)
    assert "mean test_success over 2 epochs" in two
    assert ("| 0.5 | DDPG + DH | 4 | 2 | -0.5 [-6.9, +5.9] | 1 / 1 / 1 / 1 | "
            "s0: 2 vs 3, s1: never vs 2, s2: never vs never, s3: 3 vs 3 |") in two


def test_first_epoch_over_a_moving_mean():
    from dher.plots import first_epoch_at

    rows = [{"epoch": e, "s": v} for e, v in enumerate([0.0, 1.0, 0.0, 0.6, 0.6, 0.9], start=1)]
    assert first_epoch_at(rows, "s", 0.5) == 2  # one lucky epoch
    assert first_epoch_at(rows, "s", 0.5, window=3) == 4  # means from epoch 3: 1/3, 1.6/3 = 0.533
    assert first_epoch_at(rows, "s", 0.7, window=3) == 6  # 0.4, then 2.1/3 = 0.7
    assert first_epoch_at(rows, "s", 0.8, window=3) is None
    assert first_epoch_at(rows, "s", 0.0, window=7) is None  # fewer epochs than the window
    # a level reached exactly, whose float mean rounds below it (0.6 + 0.7 + 0.2 = 1.4999999999999998)
    exact = [{"epoch": e, "s": v} for e, v in enumerate([0.6, 0.7, 0.2], start=1)]
    assert first_epoch_at(exact, "s", 0.5, window=3) == 3
    with pytest.raises(ValueError, match="window must be >= 1"):
        first_epoch_at(rows, "s", 0.5, window=0)


def test_paired_takes_seeds_from_a_run_summary(tmp_path):
    def run(name, corr, seed, values):
        return seeded_run(tmp_path / name, corr, seed, values)

    runs = [run("h1", "her", 1, [0.0, 5.0, 7.0]), run("d1", "decayed", 1, [0.0, 6.0, 4.0])]
    summary = tmp_path / "seed0.json"
    summary.write_text(json.dumps({"summaries": [
        {"label": "DDPG + HER", "seed": 0, "last": 2, "values": {"test_success": 2.0}},
        {"label": "DDPG + DH", "seed": 0, "last": 2, "values": {"test_success": 0.5, "q_mean": 9.0}}]}))
    text = paired(runs + [summary], tmp_path / "p.md", key="test_success", last=2)
    # seed 0 from the summary: 0.5 - 2 = -1.5; seed 1 from the logs: 5 - 6 = -1; mean -1.25,
    # sample std 0.3536, t(1) = 12.706: half width 12.706 * 0.3536 / sqrt(2) = 12.706 / 4 = 3.1765
    assert "| DDPG + DH | 2 | 4.000 | 2.750 | -1.250 [-4.426, +1.926] | 2 of 2 | -1.50, -1.00 |" in text
    # a summary over another number of epochs is refused, and a file that is not one is named
    with pytest.raises(ValueError, match="gives the last 2 epochs, not 5"):
        paired(runs + [summary], tmp_path / "q.md", key="test_success", last=5)
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    with pytest.raises(ValueError, match="not a run-summary file"):
        paired(runs + [bad], tmp_path / "r.md", key="test_success", last=2)


def test_tail_mean_skips_empty_epochs_only():
    from dher.plots import tail_mean

    rows = [{"k": 9.0}, {"k": 1.0}, {"k": float("nan")}, {"k": 3.0}]
    assert tail_mean(rows, "k", 3) == 2.0  # (1 + 3) / 2: the empty epoch is skipped
    assert tail_mean(rows, "k", 4) == 13.0 / 3
    assert math.isnan(tail_mean([{"k": float("nan")}], "k", 5))
    assert tail_mean([{"k": 1.0}, {"k": float("inf")}], "k", 2) == float("inf")


def test_seeds_table_by_hand(tmp_path):
    from dher.plots import seeds_table

    def run(name, corr, seed, succ, q, gap):
        r = seeded_run(tmp_path / name, corr, seed, succ)
        rows = runio.read_csv(r / "progress.csv")
        runio.write_csv(r / "progress.csv", [{**row, "q_mean": q, "diag_gap": gap} for row in rows])
        return r

    evals = tmp_path / "evals"
    evals.mkdir()
    a = run("h0", "her", 0, [0.2, 0.6, 0.4, 0.9, 1.0], -3.0, 2.0)
    b = run("h1", "her", 1, [0.0, 0.1, 0.2, 0.3, 0.4], -5.0, 4.0)
    (evals / "h0.eval.json").write_text(json.dumps({"success_rate": 0.97, "episodes": 100}))
    text = seeds_table([a, b], tmp_path / "s.md", evals)
    # h0: last-5 mean (0.2 + 0.6 + 0.4 + 0.9 + 1.0) / 5 = 0.62; 0.5 first at epoch 2, 0.9 at epoch 4
    assert "| DDPG + HER | 0 | 5 | 0.970 (100 episodes) | 0.620 | 2 | 4 | -3.00 | +2.00 |" in text
    assert "| DDPG + HER | 1 | 5 | - | 0.200 | - | - | -5.00 | +4.00 |" in text
    # means: final over the one evaluated seed; first epochs over the seeds that reached them
    assert "| DDPG + HER | 2 | 0.970 | 0.410 | 2.0 (1 of 2) | 4.0 (1 of 2) | -4.00 | +3.00 |" in text
    # a window longer than the runs: its mean is over every epoch, and the cell says so
    text = seeds_table([a, b], tmp_path / "s7.md", evals, last=7)
    assert "last 7 epochs" in text and "gap Q - return (last 7)" in text and "last 5" not in text
    assert "| DDPG + HER | 0 | 5 | 0.970 (100 episodes) | 0.620 (all 5) | 2 | 4 | -3.00 | +2.00 |" in text


def test_unfinished_runs_and_stale_evaluations_are_never_final_scores(tmp_path):
    """A run whose log ends before its budget (still training, or cut off) has no final score and
    no "never reached" yet: every table leaves it out and says so; an evaluation that scored
    another epoch than the log's last is refused; table4 refuses seeds of one variant with other
    settings."""
    from dher.plots import paired_first, seeds_table

    def run(name, corr, seed, succ, epochs=5, **extra):
        r = seeded_run(tmp_path / name, corr, seed, succ)
        cfg = json.loads((r / "config.json").read_text())
        (r / "config.json").write_text(json.dumps({**cfg, "env_id": "FetchPush-v4", "epochs": epochs, **extra}))
        return r

    h0 = run("h0", "her", 0, [0.2, 0.6, 0.4, 0.9, 1.0])
    h1 = run("h1", "her", 1, [0.0, 0.1, 0.2, 0.3, 0.4])
    d0 = run("d0", "decayed", 0, [0.0, 0.0, 0.0])  # epoch 3 of 5: still training
    d1 = run("d1", "decayed", 1, [0.1, 0.3, 0.5, 0.5, 0.6])
    runs = [h0, h1, d0, d1]
    t = table(runs, tmp_path / "t.md")
    assert "unfinished (epoch 3 of 5)" in t
    # DH's mean is d1's alone: final 0.6, last-5 mean (0.1 + 0.3 + 0.5 + 0.5 + 0.6) / 5 = 0.4
    assert "| DDPG + DH | 2 (1 diverged, empty or unfinished) | 5 | 0.600 +- 0.000 over 1 |" in t
    p = paired(runs, tmp_path / "p.md", "test_success")
    # seed 1 only: 0.4 - (0.0 + 0.1 + 0.2 + 0.3 + 0.4) / 5 = +0.2
    assert "| DDPG + DH | 1 (1 left out) | 0.200 | 0.400 | +0.200 (one pair: no interval) |" in p
    f = paired_first(runs, tmp_path / "f.md")
    # d0 has not reached 0.5 *yet*: not counted as never; on seed 1 DH reached 0.5 at epoch 3, HER never
    assert "| 0.5 | DDPG + DH | 1 (1 diverged, empty or unfinished left out) | 0 | - | 1 / 0 / 0 / 0 | s1: 3 vs never |" in f
    t4 = table4(runs, tmp_path / "t4.md")
    # DH's task mean is d1's last epoch alone (0.6), HER's (1.0 + 0.4) / 2 = 0.7: DH's ratio 0.6 / 0.7
    assert "0.600 / 85.7% (1 seed, 1 unfinished)" in t4 and "These runs: 5 epochs" in t4
    s = seeds_table(runs, tmp_path / "s.md")
    assert "| DDPG + DH | 0 | 3 | unfinished (epoch 3 of 5) |" in s
    # an evaluation of another epoch (the run trained on after it) is refused; the log's last epoch is taken
    evals = tmp_path / "evals"
    evals.mkdir()
    (evals / "h0.eval.json").write_text(json.dumps({"run_dir": "runs/h0", "epoch": 3, "success_rate": 0.5,
                                                    "episodes": 100}))
    with pytest.raises(ValueError, match="scored 'runs/h0' at epoch 3, but .*h0 logs 5 epochs"):
        table4(runs, tmp_path / "t4.md", evals=evals)
    with pytest.raises(ValueError, match="evaluated another policy"):
        seeds_table(runs, tmp_path / "s.md", evals)
    (evals / "h0.eval.json").write_text(json.dumps({"run_dir": "elsewhere/h1", "epoch": 5, "success_rate": 0.5}))
    with pytest.raises(ValueError, match="scored 'elsewhere/h1'"):
        table4(runs, tmp_path / "t4.md", evals=evals)
    (evals / "h0.eval.json").write_text(json.dumps({"run_dir": "runs/h0", "epoch": 5, "success_rate": 0.98,
                                                    "episodes": 100}))
    assert "0.980 (100 episodes)" in seeds_table(runs, tmp_path / "s.md", evals)
    # an evaluation that saw this very log is taken; one that saw another log of the same length (the
    # folder trained again, over the same epochs, with another setting) scored another policy
    h0 = next(r for r in runs if r.name == "h0")
    seen = runio.log_digest(h0)
    (evals / "h0.eval.json").write_text(json.dumps({"run_dir": "runs/h0", "epoch": 5, "success_rate": 0.98,
                                                    "episodes": 100, "log_sha256": seen}))
    assert "0.980 (100 episodes)" in seeds_table(runs, tmp_path / "s.md", evals)
    rows = runio.read_csv(h0 / "progress.csv")
    runio.write_csv(h0 / "progress.csv", rows)  # the same rows written again: the same log
    assert runio.log_digest(h0) == seen
    text = (h0 / "progress.csv").read_text()  # in CRLF line ends, with other float spellings: the same rows
    (h0 / "progress.csv").write_bytes(text.replace("\n", "\r\n").replace(",1.0,", ",1.00,").encode())
    assert runio.log_digest(h0) == seen
    runio.write_csv(h0 / "progress.csv", [{**r, "test_success": 1.0 - r["test_success"]} for r in rows])
    with pytest.raises(ValueError, match="when its log read otherwise .* trained again since"):
        seeds_table(runs, tmp_path / "s.md", evals)
    runio.write_csv(h0 / "progress.csv", rows)
    # seeds of one variant with other settings are not averaged into one cell
    odd = run("h2", "her", 2, [0.5] * 5, lr_actor=0.01)
    with pytest.raises(ValueError, match="differ in lr_actor"):
        table4([*runs, odd], tmp_path / "t4.md")


def test_seeds_written_before_a_field_existed_compare_on_what_they_ran(tmp_path):
    """A seed whose config predates a field (no ``cher_graph``) and one written after share a label:
    they are compared as a resume reads them.  A HER seed then matches (the field means nothing
    there); an old CHER seed ran the symmetric graph, so it differs from a new (directed) one."""
    from dher.plots import labels_of

    def run(name, seed, drop=(), **cfg):
        r = seeded_run(tmp_path / name, "her", seed, [0.1, 0.2])
        raw = {**json.loads((r / "config.json").read_text()), **cfg}
        (r / "config.json").write_text(json.dumps({k: v for k, v in raw.items() if k not in drop}))
        return r

    new_fields = ("cher_graph", "mep_score_stored", "filtered_resample", "diagnostic_draw", "norm_prior_count")
    old, new = run("old", 0, drop=new_fields), run("new", 1, cher_graph="directed")
    assert "cher_graph" not in json.loads((old / "config.json").read_text())
    labels = labels_of([old, new])
    assert labels[old] == labels[new]
    c_old = run("c_old", 0, drop=new_fields, selector="cher")
    c_new = run("c_new", 1, selector="cher", cher_graph="directed")
    with pytest.raises(ValueError, match="differ in cher_graph \\('symmetric' and 'directed'\\)"):
        labels_of([c_old, c_new])


def test_verdict_rules_by_hand():
    from dher.plots import _final_verdict, _speed_verdict

    # last-5 differences +0.2, +0.3, +0.4: mean 0.3, sample std 0.1, t(2) = 4.303, half width 0.248: [0.052, 0.548]
    assert _final_verdict([0.2, 0.3, 0.4], [0.2, 0.2, 0.5])[0] == "supported"
    verdict, why = _final_verdict([0.2, 0.3, 0.4], [-0.1])  # the evaluations disagree in sign
    assert verdict == "open" and "evaluations differ by -0.100" in why
    assert _final_verdict([0.2, 0.3, 0.4], []) == ("open", "the interval lies above 0, but no pair has both evaluations")
    # +0.1, -0.1, +0.3: mean 0.1, std 0.2, half width 0.497
    assert _final_verdict([0.1, -0.1, 0.3], [0.5]) == ("open", "the interval holds 0")
    assert _final_verdict([-0.2, -0.3, -0.4], [0.5]) == ("not supported", "the interval lies below 0")
    assert _final_verdict([0.5], [0.5]) == ("open", "fewer than 2 pairs: no interval")
    # 3 pairs reach the level: differences -10, -8, -6: mean -8, std 2, half width 4.97 -> [-12.97, -3.03]
    assert _speed_verdict([(10, 20), (12, 20), (15, 21)])[0] == "supported"
    assert _speed_verdict([(10, 20), (30, 20), (15, 21)])[0] == "open"  # -10, +10, -6
    # +5, +10, +6: mean 7, std 2.646, half width 6.57 -> [0.43, 13.57]
    assert _speed_verdict([(25, 20), (30, 20), (27, 21)])[0] == "not supported"
    # fewer than 3 pairs reach it: the sign count, every seed on one side or open
    assert _speed_verdict([(None, 20), (None, 30), (40, 30)]) == (
        "not supported", "fewer than 3 pairs reach it: sign count, later on every seed")
    assert _speed_verdict([(5, None), (None, None)]) == (
        "open", "fewer than 3 pairs reach it: sign count, 1 earlier and 0 later of 2")
    assert _speed_verdict([(5, None), (9, 10)])[0] == "supported"


def test_verdicts_table_by_hand(tmp_path):
    from dher.plots import main, verdicts

    evals = tmp_path / "evals"
    evals.mkdir()

    def run(name, corr, seed, values, score=None):
        r = seeded_run(tmp_path / name, corr, seed, values)
        if score is not None:
            (evals / f"{name}.eval.json").write_text(json.dumps(
                {"run_dir": str(r), "epoch": len(values), "episodes": 100, "success_rate": score}))
        return r

    # last-2 means HER 0.3, 0.4, 0.2 (never 0.5); DH 0.5, 0.7, 0.6 (first at 0.5: epochs 2, 2, 1): +0.2, +0.3, +0.4
    # -> +0.300 [+0.052, +0.548]; evaluations +0.2, +0.2, +0.5 -> +0.300. ARCHER 0.1, 0.2, 0.05 (never 0.5):
    # -0.2, -0.2, -0.15 -> mean -0.183, std 0.0289, half width 0.0717 -> [-0.255, -0.112]
    runs = [run("h0", "her", 0, [0.0, 0.2, 0.4], 0.3), run("h1", "her", 1, [0.0, 0.4, 0.4], 0.4),
            run("h2", "her", 2, [0.0, 0.2, 0.2], 0.2),
            run("d0", "decayed", 0, [0.1, 0.5, 0.5], 0.5), run("d1", "decayed", 1, [0.0, 0.6, 0.8], 0.6),
            run("d2", "decayed", 2, [0.5, 0.6, 0.6], 0.7),
            run("a0", "archer", 0, [0.0, 0.1, 0.1]), run("a1", "archer", 1, [0.0, 0.2, 0.2]),
            run("a2", "archer", 2, [0.0, 0.0, 0.1])]
    text = verdicts(runs, tmp_path / "v.md", baselines=("DDPG + HER", "DDPG + DH"), evals=evals, last=2,
                    levels=(0.5,), window=1)
    assert ("| DDPG + DH | DDPG + HER | higher final success | 3 | +0.300 [+0.052, +0.548]; evaluations +0.300 "
            "(3 pairs) | supported | the interval lies above 0 and the evaluations agree |") in text
    assert ("| DDPG + DH | DDPG + HER | fewer epochs to 0.5 | 3 | - (0 both reached; earlier / same / later / never "
            "3 / 0 / 0 / 0) | supported | fewer than 3 pairs reach it: sign count, earlier on every seed |") in text
    assert ("| DDPG + ARCHER | DDPG + HER | higher final success | 3 | -0.183 [-0.255, -0.112] | not supported | "
            "the interval lies below 0 |") in text
    assert "| DDPG + ARCHER | DDPG + HER | fewer epochs to 0.5 | 3 | - (0 both reached; earlier / same / later / " \
           "never 0 / 0 / 0 / 3) | open | fewer than 3 pairs reach it: sign count, 0 earlier and 0 later of 3 |" in text
    # against the second baseline: ARCHER - DH -0.4, -0.5, -0.55; HER is judged against none
    assert "| DDPG + ARCHER | DDPG + DH | higher final success | 3 | -0.483 [" in text
    assert "| DDPG + HER | DDPG + DH |" not in text
    # planned 5 pairs for DH: pending, with what the 3 pairs say so far
    text = verdicts(runs, tmp_path / "v.md", evals=evals, planned={"DDPG + DH": 5}, last=2, levels=(0.5,), window=1)
    assert ("| DDPG + DH | DDPG + HER | higher final success | 3 | +0.300 [+0.052, +0.548]; evaluations +0.300 "
            "(3 pairs) | pending (3 of 5 pairs) | so far supported: the interval lies above 0 and the evaluations "
            "agree |") in text
    assert "| DDPG + ARCHER | DDPG + HER | higher final success | 3 | -0.183 [-0.255, -0.112] | not supported |" in text
    # an unfinished DH run is left out: 2 pairs, pending
    cfg = json.loads((runs[5] / "config.json").read_text())
    (runs[5] / "config.json").write_text(json.dumps({**cfg, "epochs": 10}))
    text = verdicts(runs, tmp_path / "v.md", evals=evals, last=2, levels=(0.5,), window=1)
    assert "| DDPG + DH | DDPG + HER | higher final success | 2 (1 left out) |" in text
    assert "pending (2 of 3 pairs)" in text
    with pytest.raises(ValueError, match="no finished run labelled 'DDPG \\+ TD3'"):
        verdicts(runs, tmp_path / "v.md", baselines=("DDPG + TD3",))
    # a variant's name (as dher compare --variants names it) for its label: --baseline her was refused
    assert verdicts(runs, tmp_path / "h.md", baselines=("her",)) == verdicts(runs, tmp_path / "g.md")
    with pytest.raises(ValueError, match="no finished run labelled 'td3'"):
        verdicts(runs, tmp_path / "v.md", baselines=("td3",))
    with pytest.raises(SystemExit):
        main(["verdicts", *map(str, runs), "--planned", "DDPG + DH=0", "--out", str(tmp_path / "w.md")])
    for bad in (["verdicts", "--evals", str(tmp_path / "evalz")], ["table", "--evals", str(evals)]):
        with pytest.raises(SystemExit):  # a mistyped folder left the evaluations out without a word
            main([bad[0], *map(str, runs), *bad[1:], "--out", str(tmp_path / "x.md")])
    assert not (tmp_path / "x.md").exists()
    main(["verdicts", *map(str, runs), "--planned", "4", "--planned", "DDPG + DH=2", "--evals", str(evals),
          "--out", str(tmp_path / "w.md")])
    got = (tmp_path / "w.md").read_text()
    # every epoch's mean (last 5 of 3): ARCHER - HER -2/15, -2/15, -1/10, all below 0; DH planned 2: no longer pending
    assert "| DDPG + ARCHER | DDPG + HER | higher final success | 3 | -0.122 [" in got
    assert "pending (3 of 4 pairs) | so far not supported: the interval lies below 0 |" in got
    assert "| DDPG + DH | DDPG + HER | higher final success | 2 (1 left out) | +0.183 [-0.028, +0.395]; evaluations " \
           "+0.200 (2 pairs) | open | the interval holds 0 |" in got


def test_a_one_epoch_run_is_drawn_as_dots(tmp_path, monkeypatch):
    """One epoch is one point: without a marker matplotlib draws nothing (the figure came out blank)."""
    import matplotlib.figure

    markers = []
    save = matplotlib.figure.Figure.savefig

    def record(fig, *args, **kwargs):
        markers.extend(line.get_marker() for ax in fig.axes for line in ax.get_lines() if line.get_xdata().size)
        return save(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", record)
    one = fake_run(tmp_path / "one", "her", [0.5], diag=True)
    figure2([one], tmp_path / "f2.png")
    curves([one], tmp_path / "c.png")
    assert markers == ["o", "o", "o"]  # Q and the return, then the curve
    markers.clear()
    curves([fake_run(tmp_path / "two", "her", [0.5, 0.6])], tmp_path / "c2.png")
    assert markers == ["None"]


def test_variants_of_other_budgets_are_never_paired_and_table4_says_so(tmp_path):
    """HER at 1 cycle an epoch and DH at 5: a seed-paired difference would measure the budget as much
    as the variant, so paired, paired-first and verdicts refuse it naming the field; table4 shows
    the row and says, under it, that the runs are not of one budget."""
    from dher.plots import paired_first, verdicts

    def run(name, corr, **cfg):
        r = seeded_run(tmp_path / name, corr, 0, [0.1, 0.4])
        raw = json.loads((r / "config.json").read_text())
        (r / "config.json").write_text(json.dumps({**raw, "env_id": "FetchPush-v4", **cfg}))
        return r

    her, dh = run("h", "her", n_cycles=1), run("d", "decayed", n_cycles=5)
    for measure in (lambda: paired([her, dh], tmp_path / "p.md", key="test_success"),
                    lambda: paired_first([her, dh], tmp_path / "f.md"),
                    lambda: verdicts([her, dh], tmp_path / "v.md")):
        with pytest.raises(ValueError, match="the variants differ in n_cycles \\(DDPG \\+ HER: 1, DDPG \\+ DH: 5\\)"):
            measure()
    t4 = table4([her, dh], tmp_path / "t4.md")
    assert "**Not one budget** on FetchPush-v4: its variants differ in n_cycles 1, 5;" in t4
    same = run("d5", "decayed", n_cycles=1)
    assert "| DDPG + DH | 1 |" in paired([her, same], tmp_path / "p.md", key="test_success")
    assert "Not one budget" not in table4([her, same], tmp_path / "t4.md")


def test_variant_budgets_are_judged_where_each_variant_is_read_in_any_order(tmp_path):
    """Seeds of a variant may differ in epochs (cut to the shortest): HER at 6 and 4 epochs against DH
    at 4 and 4 are both read at epoch 4, so they pair, in any order; HER at 4 and 4 against DH at 4 and
    2 (DH read at 2) is refused, in any order.  table4's note is per task: two tasks, each of one
    budget, are not flagged."""
    from itertools import permutations

    def run(name, corr, seed, epochs, env="FetchPush-v4"):
        r = seeded_run(tmp_path / name, corr, seed, [0.1 * (k + 1) for k in range(epochs)])
        raw = json.loads((r / "config.json").read_text())
        (r / "config.json").write_text(json.dumps({**raw, "env_id": env, "epochs": epochs}))
        return r

    ok = [run("h0", "her", 0, 6), run("h1", "her", 1, 4), run("d0", "decayed", 0, 4), run("d1", "decayed", 1, 4)]
    bad = [run("H0", "her", 0, 4), run("H1", "her", 1, 4), run("D0", "decayed", 0, 4), run("D1", "decayed", 1, 2)]
    for order in permutations(range(4)):
        assert "| DDPG + DH | 2 |" in paired([ok[i] for i in order], tmp_path / "p.md", key="test_success")
        with pytest.raises(ValueError, match="differ in epochs \\(DDPG \\+ HER: 4, DDPG \\+ DH: 2\\)|"
                                             "differ in epochs \\(DDPG \\+ DH: 2, DDPG \\+ HER: 4\\)"):
            paired([bad[i] for i in order], tmp_path / "p.md", key="test_success")
    two_tasks = [run("a", "her", 0, 4), run("b", "decayed", 0, 4), run("c", "her", 0, 2, env="FetchSlide-v4"),
                 run("e", "decayed", 0, 2, env="FetchSlide-v4")]
    assert "Not one budget" not in table4(two_tasks, tmp_path / "t4.md")
    assert "**Not one budget** on FetchPush-v4: its variants differ in epochs (each variant's shortest seed) 2, 4" in \
        table4(bad, tmp_path / "t4.md")


def test_a_retired_field_still_tells_seeds_apart():
    """An old BHER seed that ran the retired rule (``bher_clip``) and a new one share a label but not
    what they ran: refused, though a resume reads both without the field."""
    import tempfile

    from dher.plots import labels_of

    with tempfile.TemporaryDirectory() as d:
        old = seeded_run(Path(d) / "old", "bher", 0, [0.1])
        new = seeded_run(Path(d) / "new", "bher", 1, [0.1])
        raw = json.loads((old / "config.json").read_text())
        (old / "config.json").write_text(json.dumps({**raw, "bher_clip": 10.0}))
        with pytest.raises(ValueError, match="differ in bher_clip"):
            labels_of([old, new])


def test_a_reports_out_that_is_a_file_of_the_users_own_is_refused_unless_overwrite(tmp_path, capsys):
    """``dher plots table RUN --out README.md`` wrote the table over the user's README. A table or
    figure dher writes now carries dher's mark (a comment at a table's end, the creator in a figure's
    metadata); an --out that exists without it is refused, left as it was, unless --overwrite. dher's
    own reports are written over as before, and a link or a folder is refused."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dher.offline.report import main as report_main
    from dher.plots import main

    a = fake_run(tmp_path / "a", "her", [0.1, 0.5, 0.6])
    readme = tmp_path / "README.md"
    readme.write_text("# my notes\n")
    with pytest.raises(SystemExit) as exc:
        main(["table", str(a), "--out", str(readme)])
    assert exc.value.code == 2 and readme.read_text() == "# my notes\n"
    assert "is not a report dher wrote as it stands (no dher mark, or changed since, or written by a dher before " \
           "reports carried one): pass --overwrite" in capsys.readouterr().err
    main(["table", str(a), "--out", str(readme), "--overwrite"])
    text = readme.read_text()
    assert text.startswith("| variant |") and "my notes" not in text
    assert text.splitlines()[-1].startswith(f"<!-- {runio.REPORT_MARK}; sha256 ")
    main(["table", str(a), "--out", str(readme)])  # dher's own table now: written over without a word
    assert readme.read_text() == text and capsys.readouterr().err == ""
    readme.write_text("# my notes\n\n" + text)  # a dher table pasted whole, its mark too, into a file of one's own
    with pytest.raises(SystemExit):
        main(["table", str(a), "--out", str(readme)])
    assert readme.read_text().startswith("# my notes") and "pass --overwrite" in capsys.readouterr().err
    readme.write_text(text.replace("| DDPG + HER |", "| HER, by hand |"))  # a report edited since: the user's now
    assert not runio.is_report(readme)
    readme.write_text(text)
    for suffix in (".png", ".pdf", ".svg"):  # a figure dher drew carries the mark; one drawn elsewhere does not
        ours, theirs = tmp_path / f"ours{suffix}", tmp_path / f"theirs{suffix}"
        main(["curves", str(a), "--out", str(ours)])
        fig = plt.figure()
        fig.savefig(theirs)
        plt.close(fig)
        assert runio.is_report(ours) and not runio.is_report(theirs), suffix
        main(["curves", str(a), "--out", str(ours)])
        before = theirs.read_bytes()
        capsys.readouterr()
        with pytest.raises(SystemExit):
            main(["curves", str(a), "--out", str(theirs)])
        assert "is not a report dher wrote" in capsys.readouterr().err and theirs.read_bytes() == before
    capsys.readouterr()
    link = tmp_path / "link.md"
    link.symlink_to(readme)
    with pytest.raises(SystemExit):
        main(["table", str(a), "--out", str(link), "--overwrite"])
    assert "is a symbolic link" in capsys.readouterr().err and readme.read_text() == text
    (tmp_path / "dir.md").mkdir()
    with pytest.raises(SystemExit):
        main(["table", str(a), "--out", str(tmp_path / "dir.md"), "--overwrite"])
    assert "is not a plain file" in capsys.readouterr().err
    notes = tmp_path / "notes.md"  # the offline reports take the same rule
    notes.write_text("mine\n")
    with pytest.raises(SystemExit):
        report_main(["datasets", str(tmp_path), "--out", str(notes)])
    assert notes.read_text() == "mine\n" and "pass --overwrite" in capsys.readouterr().err


def test_curves_of_runs_without_a_logged_epoch_are_refused_not_drawn_empty(tmp_path, capsys):
    """``dher plots curves`` on a run that has logged no epoch yet wrote an empty figure and said
    "wrote"; it says there is nothing to draw now, and writes nothing."""
    from dher.plots import main

    run = tmp_path / "r"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"algo": "ddpg", "correction": "her", "epochs": 5}))
    (run / "progress.csv").write_text("epoch,test_success\n")
    with pytest.raises(SystemExit) as exc:
        main(["curves", str(run), "--out", str(tmp_path / "c.png")])
    assert exc.value.code == 2 and not (tmp_path / "c.png").exists()
    assert f"nothing to draw: no run has logged test_success yet ({run} has no logged epoch)" in capsys.readouterr().err
    done = fake_run(tmp_path / "a", "her", [0.1, 0.2])  # beside a run with epochs, the empty one is no error
    main(["curves", str(run), str(done), "--out", str(tmp_path / "c.png")])
    assert runio.is_report(tmp_path / "c.png")


def test_a_run_given_twice_counts_once_and_a_copy_of_a_run_is_refused(tmp_path, capsys):
    """A shell glob over a comparison's runs root names the runs and the report folder that lists
    them again: each run counts once.  Two folders of one label and seed (a copy) are refused: the
    table counted them as two seeds."""
    import shutil

    from dher.cli import main

    a = seeded_run(tmp_path / "runs" / "h0", "her", 0, [0.2, 0.4])
    b = seeded_run(tmp_path / "runs" / "h1", "her", 1, [0.6, 0.8])
    report = tmp_path / "runs" / "report"
    report.mkdir()
    (report / "runs.json").write_text(json.dumps({"runs": [str(a), str(b)]}))
    assert expand_runs([a, b, report, Path(str(a) + "/")]) == [a, b]
    assert main(["plots", "table", str(a), str(b), str(report), "--out", str(tmp_path / "t.md")]) == 0
    # 2 seeds: final 0.4 and 0.8, mean 0.6 (std 0.2); counted twice it read "4 | ... 0.40, 0.80, 0.40, 0.80"
    assert "| DDPG + HER | 2 | 2 | 0.600 +- 0.200 | 0.40, 0.80 |" in capsys.readouterr().out
    shutil.copytree(a, tmp_path / "copy-of-h0")
    assert main(["plots", "table", str(a), str(b), str(tmp_path / "copy-of-h0"), "--out", str(tmp_path / "u.md")]) == 2
    assert "are both DDPG + HER seed 0: a seed counts once" in capsys.readouterr().err
