"""Record, compare and print the regression fingerprints of tests/test_regression.py.

    python scripts/fingerprints.py record before.json          # every case, on this machine
    python scripts/fingerprints.py record after.json --cases ddpg-dh,off-brac
    python scripts/fingerprints.py compare before.json after.json   # to the last bit
    python scripts/fingerprints.py show after.json             # a RECORDED block for the test

A refactor that must not change what is learnt records before and after on the same machine and
compares: exact equality there is the claim (the test itself allows 1e-5 on a CPU kind other
than the one a fingerprint was recorded on).  ``record`` runs from the working tree it is started
in; to record the code of another commit, run it from a checkout of that commit.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def record(out: Path, names: list[str] | None) -> None:
    sys.path.insert(0, str(ROOT))
    from tests.test_regression import CASES

    names = names or list(CASES)
    unknown = sorted(set(names) - set(CASES))
    if unknown:
        sys.exit(f"unknown cases {unknown}; known: {', '.join(CASES)}")
    got = {}
    for i, name in enumerate(names, 1):
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            got[name] = CASES[name]()
        print(f"[{i}/{len(names)}] {name}: {got[name]}", flush=True)
    from tests.test_regression import cpu_kind

    out.write_text(json.dumps({"cpu": cpu_kind(), "cases": got}, indent=1))
    print(f"wrote {out} ({len(got)} cases, CPU {cpu_kind()})")


def compare(a: Path, b: Path) -> int:
    x, y = json.loads(a.read_text()), json.loads(b.read_text())
    if x["cpu"] != y["cpu"]:
        print(f"note: recorded on {x['cpu']} and {y['cpu']}; last-bit equality needs one CPU kind")
    common = [k for k in x["cases"] if k in y["cases"]]
    differ = [k for k in common if x["cases"][k] != y["cases"][k]]
    for k in differ:
        print(f"{k}: {x['cases'][k]} -> {y['cases'][k]}")
    only = sorted(set(x["cases"]) ^ set(y["cases"]))
    print(f"{len(common) - len(differ)} of {len(common)} cases identical to the last bit" +
          (f"; in one file only: {only}" if only else ""))
    return 1 if differ else 0


def show(path: Path) -> None:
    data = json.loads(path.read_text())
    print(f"RECORDED_CPU = {data['cpu']!r}")
    print("RECORDED = {")
    for k, v in data["cases"].items():
        print(f"    {k!r}: {v!r},")
    print("}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("out", type=Path)
    r.add_argument("--cases", default="", help="comma-separated case names (default: all)")
    c = sub.add_parser("compare")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    s = sub.add_parser("show")
    s.add_argument("path", type=Path)
    args = p.parse_args(argv)
    if args.cmd == "record":
        record(args.out, [n for n in args.cases.split(",") if n] or None)
        return 0
    if args.cmd == "compare":
        return compare(args.a, args.b)
    show(args.path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
