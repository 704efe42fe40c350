"""Pick the better of a study's candidate runs (e.g. two ARCHER factors on seed 0) from their committed
100-episode evaluations, and record the choice.

    python scripts/pick_best.py OUT/runs ENV_ID-archer-s0 ENV_ID-archer_3-s0 --record OUT/archer_best.md

Prints the winner's variant name (the run name between ENV_ID- and -s<seed>), or nothing while any
candidate lacks its evaluation (`NAME.eval.json`). The higher evaluation success wins; a tie goes
to the higher mean test success over the last 5 logged epochs (`NAME.csv`), and a tie there to the
first candidate named. A diverged run never wins. The record says which won and on what numbers.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
from pathlib import Path


def last5(path: Path) -> float:
    if not path.exists():
        return float("nan")
    with open(path) as f:
        rows = list(csv.DictReader(f))
    vals = [float(r["test_success"]) for r in rows[-5:] if r.get("test_success") not in (None, "")]
    return sum(vals) / len(vals) if vals else float("nan")


def variant_of(name: str) -> str:
    m = re.match(r"^.*?-([^-]+)-s\d+$", name)
    if not m:
        raise SystemExit(f"{name}: not a run name of the form ENV-variant-s<seed>")
    return m.group(1)


def pick(runs: Path, names: list[str]) -> tuple[str, list[dict]] | None:
    scored = []
    for name in names:
        ev_path = runs / f"{name}.eval.json"
        if not ev_path.exists():
            return None
        ev = json.loads(ev_path.read_text())
        ok = not ev.get("diverged") and ev.get("nonfinite_episodes", 0) == 0
        scored.append({"name": name, "variant": variant_of(name), "success": float(ev["success_rate"]),
                       "episodes": int(ev["episodes"]), "last5": last5(runs / f"{name}.csv"), "ok": ok})
    live = [s for s in scored if s["ok"]]
    if not live:
        return None

    def key(s):
        l5 = s["last5"]
        return (s["success"], -math.inf if math.isnan(l5) else l5)

    best = max(live, key=key)  # max keeps the first of equal keys
    return best["variant"], scored


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=Path, help="folder of committed run logs and evaluations")
    ap.add_argument("names", nargs="+", help="candidate run names, in order of preference on a tie")
    ap.add_argument("--record", type=Path, help="write the choice and its numbers here (markdown)")
    args = ap.parse_args(argv)
    got = pick(args.runs, args.names)
    if got is None:
        return 0
    variant, scored = got
    if args.record:
        lines = [f"# The better of {', '.join(s['variant'] for s in scored)}: `{variant}`", "",
                 "Chosen by `scripts/pick_best.py` from each run's evaluation (the higher success wins; a tie "
                 "goes to the higher last-5-epoch test success, then to the first named).", "",
                 "| run | evaluation success | episodes | last 5 epochs | diverged or non-finite |",
                 "|---|---|---|---|---|"]
        for s in scored:
            lines.append(f"| {s['name']} | {s['success']:.3f} | {s['episodes']} | {s['last5']:.3f} | "
                         f"{'no' if s['ok'] else 'yes'} |")
        args.record.write_text("\n".join(lines) + "\n")
    print(variant)
    return 0


if __name__ == "__main__":
    sys.exit(main())
