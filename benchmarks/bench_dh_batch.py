"""Where a Decayed-HER batch's time goes, on a finished run's own checkpoint (buffer, actor, critic).

    .venv/bin/python benchmarks/bench_dh_batch.py runs/table4-pickplace/FetchPickAndPlace-v4-dh-s0 --batches 10

For ``--batches`` batches of the run's size (batch size x workers) it times, one after the other on
one torch thread: the sampling, the segment listing, the gather of the segment steps from the
buffer, their normalisation, the actor pass under both goals, Decayed-HER's whole ``apply`` (m and
the target hook) and HER's sample-and-update of a fresh batch, and prints the segment rows per
batch and the pass's GFLOP/s.  The run's folder is copied to a temporary one first and left as it
is; nothing is trained into the run.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=Path)
    p.add_argument("--batches", type=int, default=10)
    a = p.parse_args()
    torch.set_num_threads(1)
    from dher.core import runio
    from dher.corrections.segments import segments
    from dher.online.train import Trainer

    with tempfile.TemporaryDirectory() as tmp:
        tr = Trainer.resume(runio.scratch_copy(a.run, Path(tmp)), progress=False, tensorboard=False, env_procs=1)
        try:
            ag, buf, c = tr.agent, tr.buffer, tr.ccfg
            bs = tr.cfg.batch_size * tr.cfg.n_workers
            t = dict.fromkeys(["sample", "segments", "gather", "normalise", "actor pass", "DH apply (m, hook)",
                               "HER sample + update"], 0.0)
            rows = 0

            def timed(key, fn):
                t0 = time.perf_counter()
                out = fn()
                t[key] += time.perf_counter() - t0
                return out

            for _ in range(a.batches):
                batch, _ = timed("sample", lambda: tr.sample_batch(bs))
                sr, se, ss = timed("segments", lambda: segments(batch, c.dh_segment, buf.lengths[batch.episode]))
                rows += len(sr)
                obs, gh, go = timed("gather", lambda: (buf.obs[se, ss], batch.g[sr], buf.g[se, ss]))
                x = timed("normalise", lambda: torch.cat([ag.preprocess(obs, gh), ag.preprocess(obs, go)]))
                with torch.no_grad():
                    timed("actor pass", lambda: ag.actor(x))
                timed("DH apply (m, hook)", lambda: tr.correction.apply(batch, tr.context))
                timed("HER sample + update", lambda: ag.update(tr.sample_batch(bs)[0]))
            widths = [m.in_features * m.out_features for m in ag.actor.modules() if isinstance(m, torch.nn.Linear)]
        finally:
            tr.close()
    per = rows / a.batches
    print(f"{a.run.name}: batch {bs} rows, {per:.0f} segment steps a batch ({2 * per:.0f} actor rows, both goals)")
    for key, v in t.items():
        print(f"  {key:22s} {1000 * v / a.batches:8.1f} ms a batch")
    gflop = 2 * (2 * per) * sum(widths) / 1e9
    print(f"  actor pass: {gflop:.2f} GFLOP a batch, {gflop / (t['actor pass'] / a.batches):.0f} GFLOP/s")


if __name__ == "__main__":
    main()
