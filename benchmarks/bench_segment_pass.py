"""The no-grad actor pass of BHER's and Decayed-HER's segments: the plain ``nn.Sequential`` pass
against :meth:`dher.core.nets.MLP._infer` (blocks of ``INFER_ROWS`` rows, ReLUs in place), side by side.

Rows default to BHER's on FetchPush with 2 workers: 2 goals x 410 relabelled rows x 50 steps.
The two are timed in alternation over ``--rounds`` rounds (the best of each is printed, then
the ratio), and their outputs are compared element by element.

    .venv/bin/python benchmarks/bench_segment_pass.py --rows 41000 --rounds 5 --threads 1
"""

from __future__ import annotations

import argparse
import time

import torch

from dher.agents.ddpg import Actor
from dher.core.nets import INFER_ROWS


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rows", type=int, default=41000)
    p.add_argument("--inp", type=int, default=28, help="observation + goal width (FetchPush: 25 + 3)")
    p.add_argument("--hidden", type=int, default=256)
    p.add_argument("--layers", type=int, default=3)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    if min(a.rows, a.inp, a.hidden, a.layers, a.rounds, a.threads) < 1:
        p.error("every number must be >= 1")
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    actor = Actor(a.inp, 4, a.hidden, a.layers, 1.0)
    x = torch.randn(a.rows, a.inp)
    paths = {"plain": lambda: torch.tanh(actor.mlp.net(x)), "blocks": lambda: torch.tanh(actor.mlp._infer(x))}
    best = {k: float("inf") for k in paths}
    with torch.no_grad():
        out = {k: f() for k, f in paths.items()}  # warm-up, and the outputs to compare
        for _ in range(a.rounds):
            for k, f in paths.items():
                t0 = time.perf_counter()
                f()
                best[k] = min(best[k], time.perf_counter() - t0)
    diff = float((out["plain"] - out["blocks"]).abs().max())
    print(f"{a.rows} rows, {a.layers} x {a.hidden} hidden, {a.threads} thread(s), blocks of {INFER_ROWS} rows")
    for k, t in best.items():
        print(f"  {k:6s} {1000 * t:8.1f} ms")
    print(f"  plain / blocks: {best['plain'] / best['blocks']:.2f}x; largest difference {diff:.3g}"
          f" ({'bit-identical' if diff == 0 else 'not identical'})")


if __name__ == "__main__":
    main()
