"""Mid-run numbers of a study's unfinished runs against a baseline's log of the same seed over the
same epochs: logs only, not results (a run's result is its 100-episode evaluation at its end).

    python3 scripts/midrun.py OUT [--baseline her] [--last 5] [--out OUT/midrun.md]

It reads the partial logs ``OUT/runs/partial/ENV-VARIANT-sSEED.csv`` (kept by the study while a run
trains; a log set aside as ``NAME.lost-UTC.csv`` is skipped) and the baseline's log of the same
seed, ``OUT/runs/ENV-BASELINE-sSEED.csv`` (a finished run's) or its partial log. Over the first n
epochs both have (n the shorter log), per run: the mean ``test_success``, the mean over the last
``last`` of those n epochs, the mean ``diag_gap`` (Q minus the return, the value-bias diagnostic)
over those last epochs where both log it, and the unfinished run's ``dh_m_below_1e-3`` (the share
of relabelled rows whose decay factor m is below 1e-3) on its last row where it logs it.
A run without a baseline log of its seed gets a row that says so. Prints the markdown table, and
writes it to ``--out`` when given.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import sys
from pathlib import Path

NAME = re.compile(r"^(?P<env>.+)-(?P<variant>[^-]+)-s(?P<seed>\d+)$")


def read_log(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def mean(rows: list[dict], key: str) -> float:
    vals = [float(r[key]) for r in rows if r.get(key) not in (None, "")]
    return sum(vals) / len(vals) if vals else float("nan")


def fmt(x: float, spec: str) -> str:
    return "-" if math.isnan(x) else format(x, spec)


def compare(run: list[dict], base: list[dict], last: int) -> dict:
    """The numbers of one unfinished run against its baseline over their common first epochs."""
    n = min(len(run), len(base))
    r, b = run[:n], base[:n]
    has_gap = bool(n) and "diag_gap" in r[-1] and "diag_gap" in b[-1]
    return {
        "epochs": n,
        "success": mean(r, "test_success"), "base_success": mean(b, "test_success"),
        "tail": mean(r[-last:], "test_success"), "base_tail": mean(b[-last:], "test_success"),
        "gap": mean(r[-last:], "diag_gap") if has_gap else float("nan"),
        "base_gap": mean(b[-last:], "diag_gap") if has_gap else float("nan"),
        "m_below": float(run[-1]["dh_m_below_1e-3"]) if run and run[-1].get("dh_m_below_1e-3") not in (None, "")
        else float("nan"),
    }


def table(out_dir: Path, baseline: str = "her", last: int = 5) -> str:
    runs = out_dir / "runs"
    partial = sorted(p for p in (runs / "partial").glob("*.csv") if ".lost-" not in p.name)
    lines = [f"Unfinished runs against {baseline} of the same seed over the epochs both have logged "
             f"(logs, not results; `scripts/midrun.py`).\n",
             f"| run | epochs | mean test success | {baseline} | last {last} | {baseline} | "
             f"Q - return, last {last} | {baseline} | m < 1e-3 (last epoch) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for path in partial:
        name = path.stem
        m = NAME.match(name)
        if not m or m["variant"] == baseline:
            continue
        base_name = f"{m['env']}-{baseline}-s{m['seed']}.csv"
        base_path = next((p for p in (runs / base_name, runs / "partial" / base_name) if p.exists()), None)
        run = read_log(path)
        if base_path is None:
            lines.append(f"| {name} | {len(run)} | no {baseline} log of seed {m['seed']} | | | | | | |")
            continue
        c = compare(run, read_log(base_path), last)
        lines.append(f"| {name} | {c['epochs']} | {fmt(c['success'], '.3f')} | {fmt(c['base_success'], '.3f')} | "
                     f"{fmt(c['tail'], '.2f')} | {fmt(c['base_tail'], '.2f')} | {fmt(c['gap'], '+.1f')} | "
                     f"{fmt(c['base_gap'], '+.1f')} | {fmt(c['m_below'], '.3f')} |")
    if len(lines) == 3:
        lines.append("| no unfinished run | | | | | | | | |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out_dir", type=Path, help="the study's results folder (its runs/ and runs/partial/)")
    ap.add_argument("--baseline", default="her", help="the variant each run is set against (default her)")
    ap.add_argument("--last", type=int, default=5, help="the last epochs of the tail means (default 5)")
    ap.add_argument("--out", type=Path, help="also write the table here")
    args = ap.parse_args(argv)
    if args.last < 1:
        ap.error("--last must be >= 1")
    if not (args.out_dir / "runs").is_dir():
        ap.error(f"{args.out_dir}: no runs/ folder (not a study's results folder)")
    text = table(args.out_dir, args.baseline, args.last)
    sys.stdout.write(text)
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
