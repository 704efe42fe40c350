"""The value-bias diagnostic of a study's runs within bands of test success, so that runs are set
side by side at the same success and not at the same epoch.

    python3 scripts/gap_by_success.py OUT [--edges 0.2,0.5,0.8] [--skip 5] [--out OUT/gap_by_success.md]

A policy that fails its original goals is overestimated on them by every variant (its returns there
are those of never reaching the goal), so a run that succeeds less shows a larger Q - return over
the same epochs whatever its correction does. Here each run's epochs are grouped by their
``test_success``: the bands are [0, e1], (e1, e2], ..., (ek, 1] for the edges given, and the first
``skip`` epochs (the critic's warm-up) are left out. Per run and band: how many epochs fall in it,
and their mean ``diag_gap`` (Q - return over the replayed pairs), ``diag_gap_original`` (the pairs
that kept their own goal), ``diag_gap_hindsight`` (the relabelled ones), ``diag_q`` and
``diag_return``. It reads the finished runs' logs ``OUT/runs/NAME.csv`` and the unfinished ones'
``OUT/runs/partial/NAME.csv`` (a log set aside as ``NAME.lost-UTC.csv`` is skipped), and prints a
markdown table (also written to ``--out``).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

KEYS = ("diag_gap", "diag_gap_original", "diag_gap_hindsight", "diag_q", "diag_return")


def bands_of(edges: list[float]) -> list[tuple[float, float]]:
    cuts = [0.0, *edges, 1.0]
    return list(zip(cuts[:-1], cuts[1:]))


def in_band(success: float, band: tuple[float, float]) -> bool:
    lo, hi = band
    return (lo < success <= hi) or (lo == 0.0 and success == 0.0)


def mean(vals: list[float]) -> float:
    vals = [v for v in vals if not math.isnan(v)]
    return sum(vals) / len(vals) if vals else float("nan")


def num(row: dict, key: str) -> float:
    v = row.get(key)
    return float("nan") if v in (None, "") else float(v)


def by_band(rows: list[dict], edges: list[float], skip: int) -> list[dict]:
    """Per band: ``{"band", "epochs", KEY: mean, ...}`` over the rows past the first ``skip`` epochs."""
    kept = [r for r in rows if int(r["epoch"]) > skip and r.get("test_success") not in (None, "")]
    out = []
    for band in bands_of(edges):
        sel = [r for r in kept if in_band(float(r["test_success"]), band)]
        out.append({"band": band, "epochs": len(sel), **{k: mean([num(r, k) for r in sel]) for k in KEYS}})
    return out


def logs(out_dir: Path) -> list[tuple[str, Path, bool]]:
    """(run name, log, finished) of every run with a log, finished ones first, by name."""
    runs = out_dir / "runs"
    done = [(p.stem, p, True) for p in sorted(runs.glob("*.csv"))]
    part = [(p.stem, p, False) for p in sorted((runs / "partial").glob("*.csv")) if ".lost-" not in p.name]
    return done + part


def fmt(x: float) -> str:
    return "-" if math.isnan(x) else f"{x:+.1f}"


def table(out_dir: Path, edges: list[float], skip: int) -> str:
    lines = [f"The value-bias diagnostic within bands of test success, epochs after the first {skip} "
             "(`scripts/gap_by_success.py`; Q - return over the replayed pairs, the pairs with their own "
             "goal, the relabelled pairs).\n",
             "| run | test success | epochs | Q - return | original goals | relabelled goals | Q | return |",
             "|---|---|---|---|---|---|---|---|"]
    for name, path, finished in logs(out_dir):
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        if not rows or "diag_gap" not in rows[0]:
            continue
        label = name if finished else f"{name} (unfinished, {len(rows)} epochs)"
        for b in by_band(rows, edges, skip):
            if not b["epochs"]:
                continue
            lo, hi = b["band"]
            band = f"{'[' if lo == 0.0 else '('}{lo:g}, {hi:g}]"
            lines.append(f"| {label} | {band} | {b['epochs']} | {fmt(b['diag_gap'])} | {fmt(b['diag_gap_original'])} | "
                         f"{fmt(b['diag_gap_hindsight'])} | {fmt(b['diag_q'])} | {fmt(b['diag_return'])} |")
    if len(lines) == 3:
        lines.append("| no run logs the diagnostic | | | | | | | |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out_dir", type=Path, help="the study's results folder (its runs/ and runs/partial/)")
    ap.add_argument("--edges", default="0.2,0.5,0.8", help="inner band edges of test success (default 0.2,0.5,0.8)")
    ap.add_argument("--skip", type=int, default=5, help="leave out the first epochs (default 5)")
    ap.add_argument("--out", type=Path, help="also write the table here")
    args = ap.parse_args(argv)
    try:
        edges = [float(x) for x in args.edges.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--edges: numbers separated by commas, not {args.edges!r}")
    if any(not 0.0 < e < 1.0 for e in edges) or edges != sorted(set(edges)):
        ap.error(f"--edges: increasing numbers strictly between 0 and 1, not {args.edges!r}")
    if args.skip < 0:
        ap.error("--skip must be >= 0")
    if not (args.out_dir / "runs").is_dir():
        ap.error(f"{args.out_dir}: no runs/ folder (not a study's results folder)")
    text = table(args.out_dir, edges, args.skip)
    sys.stdout.write(text)
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
