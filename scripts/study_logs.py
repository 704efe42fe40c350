"""Tables from a study's per-epoch logs, finished runs' and unfinished ones': logs, not results (a
run's result is its 100-episode evaluation at its end).

    python3 scripts/study_logs.py midrun OUT [--baseline her] [--last 5] [--out OUT/midrun.md]
    python3 scripts/study_logs.py gap-by-success OUT [--edges 0.2,0.5,0.8] [--skip 5] [--out OUT/gap_by_success.md]
    python3 scripts/study_logs.py critic-note OUT   # the note under tables of finished runs' Q, or nothing

OUT is a study's results folder: the finished runs' logs are ``OUT/runs/NAME.csv`` and the
unfinished ones' ``OUT/runs/partial/NAME.csv`` (kept by the study while a run trains; a log set
aside as ``NAME.lost-UTC.csv`` is skipped), NAME being ``ENV-VARIANT-sSEED``.

``midrun``: each unfinished run against the baseline's log of the same seed (its finished log, or
its partial one) over the first n epochs both have (n the shorter log): the mean ``test_success``,
the mean over the last ``last`` of those n epochs, the mean ``diag_gap`` (Q minus the return, the
value-bias diagnostic) over those last epochs where both log it, and the run's own
``dh_m_below_1e-3`` (the share of relabelled rows whose decay factor m is below 1e-3) on its last
row where it logs it. A run without a baseline log of its seed gets a row that says so.

``gap-by-success``: the value-bias diagnostic within bands of test success, so that runs are set
side by side at one success and not at one epoch. A policy that fails its original goals is
overestimated on them by every variant (its returns there are those of never reaching the goal),
so a run that succeeds less shows a larger Q - return over the same epochs whatever its correction
does. Each run's epochs are grouped by their ``test_success`` into [0, e1], (e1, e2], ..., (ek, 1]
for the edges given, the first ``skip`` epochs (the critic's warm-up) left out. Per run and band:
the epochs in it and their mean ``diag_gap``, ``diag_gap_original`` (the replayed pairs that kept
their own goal), ``diag_gap_hindsight`` (the relabelled ones), ``diag_q`` and ``diag_return``.

A log of an ARCHER run (variant ``archer...``) written before dher logged ``diag_q_critic`` has its
Q on the critic's scale (ARCHER multiplies the real rows' rewards by its factor), so its ``diag_q``,
``diag_gap`` and ``diag_gap_original`` do not compare with the env's returns: those cells are
marked "(c)" and a note says so; its ``diag_gap_hindsight`` (relabelled rows, factor 1) is in the
env's units (``docs/decisions.md``, "Value-bias diagnostic").  ``critic-note`` prints the note for
tables of the finished runs' Q and gaps made elsewhere (``scripts/table4_report.sh``), naming those
runs, or nothing when there are none.

Each prints a markdown table, also written to ``--out`` when given.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import sys
from pathlib import Path

NAME = re.compile(r"^(?P<env>.+)-(?P<variant>[^-]+)-s(?P<seed>\d+)$")
DIAG = ("diag_gap", "diag_gap_original", "diag_gap_hindsight", "diag_q", "diag_return")
SCALED = ("diag_gap", "diag_gap_original", "diag_q")  # on an old ARCHER log's critic scale
CRITIC_NOTE = ("(c): on the critic's scale, not the env's: an ARCHER log written before dher logged "
               "`diag_q_critic` compares Q of rewards multiplied by its factor with the env's returns; its "
               "relabelled-goal gap is in the env's units (`docs/decisions.md`, \"Value-bias diagnostic\").")


def read_log(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def num(row: dict, key: str) -> float:
    v = row.get(key)
    return float("nan") if v in (None, "") else float(v)


def mean(rows: list[dict], key: str) -> float:
    vals = [v for v in (num(r, key) for r in rows) if not math.isnan(v)]
    return sum(vals) / len(vals) if vals else float("nan")


def fmt(x: float, spec: str = "+.1f") -> str:
    return "-" if math.isnan(x) else format(x, spec)


def logs(out_dir: Path) -> list[tuple[str, Path, bool]]:
    """(run name, log, finished) of every run with a log: the finished ones first, each by name."""
    runs = out_dir / "runs"
    done = [(p.stem, p, True) for p in sorted(runs.glob("*.csv"))]
    part = [(p.stem, p, False) for p in sorted((runs / "partial").glob("*.csv")) if ".lost-" not in p.name]
    return done + part


def critic_scaled(name: str, log: list[dict]) -> bool:
    """An ARCHER run's log whose Q is on the critic's scale (written before ``diag_q_critic``)."""
    m = NAME.match(name)
    return bool(m and log and m["variant"].startswith("archer") and "diag_gap" in log[0]
                and "diag_q_critic" not in log[0])


def markdown(caption: str, header: list[str], rows: list[list[str]], empty: str, note: str = "") -> str:
    rows = rows or [[empty] + [""] * (len(header) - 1)]
    lines = [caption + "\n", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n" + (f"\n{note}\n" if note else "")


# --- midrun ---------------------------------------------------------------------------------------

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
        "m_below": num(run[-1], "dh_m_below_1e-3") if run else float("nan"),
    }


def midrun(out_dir: Path, baseline: str = "her", last: int = 5) -> str:
    entries = logs(out_dir)
    found: dict[str, Path] = {}
    for name, path, _ in entries:  # finished logs come first: one wins over a stale partial one
        found.setdefault(name, path)
    rows, scaled = [], False
    for name, path, finished in entries:
        m = NAME.match(name)
        if finished or not m or m["variant"] == baseline:
            continue
        run = read_log(path)
        mark = " (c)" if critic_scaled(name, run) else ""
        scaled |= bool(mark)
        base_path = found.get(f"{m['env']}-{baseline}-s{m['seed']}")
        if base_path is None:
            rows.append([name, str(len(run)), f"no {baseline} log of seed {m['seed']}"] + [""] * 6)
            continue
        c = compare(run, read_log(base_path), last)
        rows.append([name, str(c["epochs"]), fmt(c["success"], ".3f"), fmt(c["base_success"], ".3f"),
                     fmt(c["tail"], ".2f"), fmt(c["base_tail"], ".2f"), fmt(c["gap"]) + mark, fmt(c["base_gap"]),
                     fmt(c["m_below"], ".3f")])
    return markdown(f"Unfinished runs against {baseline} of the same seed over the epochs both have logged "
                    "(logs, not results; `scripts/study_logs.py midrun`).",
                    ["run", "epochs", "mean test success", baseline, f"last {last}", baseline,
                     f"Q - return, last {last}", baseline, "m < 1e-3 (last epoch)"], rows, "no unfinished run",
                    CRITIC_NOTE if scaled else "")


# --- gap-by-success -------------------------------------------------------------------------------

def bands_of(edges: list[float]) -> list[tuple[float, float]]:
    cuts = [0.0, *edges, 1.0]
    return list(zip(cuts[:-1], cuts[1:]))


def in_band(success: float, band: tuple[float, float]) -> bool:
    lo, hi = band
    return lo < success <= hi or (lo == 0.0 and success == 0.0)


def by_band(rows: list[dict], edges: list[float], skip: int) -> list[dict]:
    """Per band: ``{"band", "epochs", KEY: mean, ...}`` over the rows past the first ``skip`` epochs."""
    kept = [r for r in rows if int(r["epoch"]) > skip and r.get("test_success") not in (None, "")]
    out = []
    for band in bands_of(edges):
        sel = [r for r in kept if in_band(float(r["test_success"]), band)]
        out.append({"band": band, "epochs": len(sel), **{k: mean(sel, k) for k in DIAG}})
    return out


def gap_by_success(out_dir: Path, edges: list[float], skip: int) -> str:
    rows, scaled = [], False
    for name, path, finished in logs(out_dir):
        log = read_log(path)
        if not log or "diag_gap" not in log[0]:
            continue
        label = name if finished else f"{name} (unfinished, {len(log)} epochs)"
        old = critic_scaled(name, log)
        scaled |= old
        for b in by_band(log, edges, skip):
            if b["epochs"]:
                lo, hi = b["band"]
                band = f"{'[' if lo == 0.0 else '('}{lo:g}, {hi:g}]"
                rows.append([label, band, str(b["epochs"])]
                            + [fmt(b[k]) + (" (c)" if old and k in SCALED else "") for k in DIAG])
    return markdown(f"The value-bias diagnostic within bands of test success, epochs after the first {skip} "
                    "(`scripts/study_logs.py gap-by-success`; Q - return over the replayed pairs, the pairs with "
                    "their own goal, the relabelled pairs).",
                    ["run", "test success", "epochs", "Q - return", "original goals", "relabelled goals", "Q",
                     "return"], rows, "no run logs the diagnostic", CRITIC_NOTE if scaled else "")


def critic_note(out_dir: Path) -> str:
    """The note naming the finished runs whose logs are on ARCHER's critic scale, or ''."""
    names = [name for name, path, finished in logs(out_dir) if finished and critic_scaled(name, read_log(path))]
    return f"Note, for {', '.join(names)}: {CRITIC_NOTE[len('(c): '):]}\n" if names else ""


def edges_of(text: str) -> list[float]:
    try:
        edges = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"numbers separated by commas, not {text!r}") from None
    if any(not 0.0 < e < 1.0 for e in edges) or edges != sorted(set(edges)):
        raise argparse.ArgumentTypeError(f"increasing numbers strictly between 0 and 1, not {text!r}")
    return edges


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="table", required=True)
    mid = sub.add_parser("midrun", help="unfinished runs against the baseline's log of the same seed")
    mid.add_argument("--baseline", default="her", help="the variant each run is set against (default her)")
    mid.add_argument("--last", type=int, default=5, help="the last epochs of the tail means (default 5)")
    gap = sub.add_parser("gap-by-success", help="the value-bias diagnostic within bands of test success")
    gap.add_argument("--edges", type=edges_of, default=[0.2, 0.5, 0.8],
                     help="inner band edges of test success (default 0.2,0.5,0.8)")
    gap.add_argument("--skip", type=int, default=5, help="leave out the first epochs (default 5)")
    note = sub.add_parser("critic-note", help="the note naming finished runs whose Q is on ARCHER's critic scale")
    for p in (mid, gap, note):
        p.add_argument("out_dir", type=Path, help="the study's results folder (its runs/ and runs/partial/)")
        p.add_argument("--out", type=Path, help="also write the table here")
    args = ap.parse_args(argv)
    if not (args.out_dir / "runs").is_dir():
        ap.error(f"{args.out_dir}: no runs/ folder (not a study's results folder)")
    if args.table == "midrun":
        if args.last < 1:
            ap.error("--last must be >= 1")
        text = midrun(args.out_dir, args.baseline, args.last)
    elif args.table == "critic-note":
        text = critic_note(args.out_dir)
    else:
        if args.skip < 0:
            ap.error("--skip must be >= 0")
        text = gap_by_success(args.out_dir, args.edges, args.skip)
    sys.stdout.write(text)
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
