"""Figures and tables from run directories, on hand-made CSVs."""

import json

from dher.plots import curves, figure2, table
from dher.runio import write_csv


def fake_run(path, correction, successes, diag=False):
    path.mkdir(parents=True)
    (path / "config.json").write_text(json.dumps({"algo": "ddpg", "correction": correction, "selector": "uniform"}))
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
    text = table(runs, tmp_path / "t.md")
    # HER finals 0.5 and 0.7: mean 0.6, population std 0.1
    assert "| DDPG + HER | 2 | 2 | 0.600 +- 0.100 | 0.50, 0.70 |" in text
    assert "| DDPG + DH | 1 | 2 | 0.900 +- 0.000 | 0.90 |" in text


def test_figures_are_written(tmp_path):
    a = fake_run(tmp_path / "a", "her", [0.1, 0.5, 0.6], diag=True)
    b = fake_run(tmp_path / "b", "decayed", [0.2, 0.4, 0.8], diag=True)
    figure2([a, b], tmp_path / "f2.png")
    curves([a, b], tmp_path / "c.png")
    assert (tmp_path / "f2.png").stat().st_size > 1000 and (tmp_path / "c.png").stat().st_size > 1000
