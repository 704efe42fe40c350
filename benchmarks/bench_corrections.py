"""Cost of each correction relative to plain HER, side by side in one run.

For every correction, a trainer on FetchPush-v4 (1 worker: 2 episodes and 40 updates of batch
256 per cycle) first runs ``--warmup`` cycles, then is timed over ``--cycles`` cycles, in a
round-robin order repeated ``--rounds`` times so that machine noise hits all alike.  Printed:
ms per cycle (collection + updates) and the ratio to HER's.  It also times Decayed-HER's
m(e) per batch, batched over valid segment rows (the library's way) against the naive
row-by-row computation, and checks that both give the same numbers.  Last, it times the
actor alone on m(e)'s rows in fp32 and prints the cycle ratio that pass alone sets as a floor
for exact Decayed-HER.

    .venv/bin/python benchmarks/bench_corrections.py --cycles 10 --rounds 3
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from dher import corrections as C
from dher.online.config import TrainConfig
from dher.online.train import Trainer


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env-id", default="FetchPush-v4")
    p.add_argument("--cycles", type=int, default=10)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--precision", default="fp32")
    p.add_argument("--corrections", default=",".join(C.CORRECTIONS) + ",decayed-bf16,decayed-step",
                   help="comma-separated; decayed-step is Decayed-HER with --dh-segment step, decayed-bf16 with "
                        "--dh-precision bf16")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    names = args.corrections.split(",")
    trainers = {}
    for name in names:
        correction, _, option = name.partition("-")
        cfg = TrainConfig(env_id=args.env_id, correction=correction, dh_segment="step" if option == "step" else "to_goal",
                          dh_precision="bf16" if option == "bf16" else "fp32",
                          n_workers=1, seed=0, progress=False, tensorboard=False, torch_threads=args.threads,
                          precision=args.precision)
        trainers[name] = t = Trainer(cfg, "/tmp/dher-bench-corr")
        for _ in range(args.warmup):
            t.collect()
            t.train_cycle()
    times = {n: [] for n in names}
    for _ in range(args.rounds):
        for name, t in trainers.items():
            a = time.perf_counter()
            for _ in range(args.cycles):
                t.collect()
                t.train_cycle()
            times[name].append((time.perf_counter() - a) / args.cycles)
    base = float(np.median(times["her"])) if "her" in times else None
    print(f"{args.env_id}, 1 worker, 2 episodes + 40 updates of batch 256 per cycle, precision {args.precision}, "
          f"torch threads {args.threads}; median of {args.rounds} rounds x {args.cycles} cycles")
    print(f"{'correction':12s} {'ms/cycle':>9s} {'vs her':>7s}")
    for name in names:
        med = float(np.median(times[name]))
        ratio = f"{med / base:6.2f}x" if base else "   -"
        print(f"{name:12s} {1e3 * med:9.1f} {ratio}")

    # m(e) per batch: library (batched, valid rows only) against naive row by row
    t = trainers.get("decayed") or next(iter(trainers.values()))
    rng = np.random.default_rng(0)
    batch = t.sampler.sample(t.buffer, 256, rng)
    n_rows = len(C.segments(batch, "to_goal")[0])
    a = time.perf_counter()
    for _ in range(10):
        fast = C.segment_distance_gap(t.agent.actor, t.buffer, batch, "to_goal", t.agent.preprocess)
    fast_ms = (time.perf_counter() - a) / 10 * 1e3
    a = time.perf_counter()
    for _ in range(10):
        C.segment_distance_gap(t.agent.actor, t.buffer, batch, "to_goal", t.agent.preprocess, "bf16")
    half_ms = (time.perf_counter() - a) / 10 * 1e3
    a = time.perf_counter()
    naive = C.segment_distance_gap_naive(t.agent.actor, t.buffer, batch, "to_goal", t.agent.preprocess)
    naive_ms = (time.perf_counter() - a) * 1e3
    a = time.perf_counter()
    for _ in range(10):
        t.agent.update(batch)
    upd_ms = (time.perf_counter() - a) / 10 * 1e3
    print(f"m(e) on one batch of 256 ({batch.relabelled.sum()} relabelled rows, {n_rows} segment steps): "
          f"batched {fast_ms:.2f} ms, naive {naive_ms:.1f} ms, one DDPG update {upd_ms:.2f} ms; "
          f"max |difference| {np.max(np.abs(fast - naive)):.2e}")
    # how far bf16 moves m: the timed batch and 9 more
    sigma = t.ccfg.dh_sigma * t.spec.max_u
    m32, m16 = [], []
    for b in [batch] + [t.sampler.sample(t.buffer, 256, rng) for _ in range(9)]:
        for out, prec in ((m32, "fp32"), (m16, "bf16")):
            sq = C.segment_distance_gap(t.agent.actor, t.buffer, b, "to_goal", t.agent.preprocess, prec)
            out.append(C.decay_factor(sq, b.relabelled, sigma, t.ccfg.dh_c)[b.relabelled])
    m32, m16 = np.concatenate(m32), np.concatenate(m16)
    diff = np.abs(m16 - m32)
    print(f"m(e) with --dh-precision bf16: {half_ms:.2f} ms ({fast_ms / half_ms:.1f}x faster); over 10 batches "
          f"({len(m32)} relabelled rows) |m_bf16 - m_fp32| mean {diff.mean():.2e}, max {diff.max():.2e}, "
          f"above 0.1 on {np.mean(diff > 0.1):.2%} of rows")

    # the floor of exact (fp32) Decayed-HER: whatever else is saved, m(e) needs the actor on
    # 2 x (segment steps) rows; time that pass alone on the same shape, and compare it with the
    # HER cycle measured above (40 such passes per cycle)
    if base is not None:
        actor = t.agent.actor
        x = torch.randn(2 * n_rows, actor.mlp.net[0].in_features)
        with torch.no_grad():
            for _ in range(3):
                actor(x)
            a = time.perf_counter()
            for _ in range(20):
                actor(x)
            pass_s = (time.perf_counter() - a) / 20
        flops = 2 * 2 * n_rows * sum(m.in_features * m.out_features for m in actor.mlp.net
                                     if isinstance(m, torch.nn.Linear))
        n_b = t.cfg.n_batches
        print(f"fp32 floor: the actor alone on {2 * n_rows} rows takes {1e3 * pass_s:.2f} ms "
              f"({flops / pass_s / 1e9:.0f} GFLOP/s), so exact DH costs at least "
              f"{(base + n_b * pass_s) / base:.2f}x HER here, and {(base + n_b * pass_s / 2) / base:.2f}x "
              f"even if the g_o half were free")


if __name__ == "__main__":
    main()
