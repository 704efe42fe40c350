"""Cost of one gradient step of each offline learner, side by side in one run, on a synthetic
dataset shaped like hopper's (11-dim states, 3-dim actions, 1000-step trajectories).

    python benchmarks/bench_offline.py --steps 100 --threads 1

Prints ms per step (sampling included) and the ratio to BRAC-v; offline DH's extra cost is
the m(e) segment pass (window 10, two goals).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from dher.offline.agents import OfflineAgentConfig, make_agent
from dher.offline.datasets import Trajectory
from dher.offline.replay import OfflineReplay, segment_m


def synthetic(n_traj: int, t: int, od: int, ad: int, rng) -> list[Trajectory]:
    return [Trajectory(rng.standard_normal((t + 1, od)).astype(np.float32),
                       rng.uniform(-1, 1, (t, ad)).astype(np.float32), rng.standard_normal(t).astype(np.float32),
                       np.zeros(t, bool), np.r_[np.zeros(t - 1, bool), True]) for _ in range(n_traj)]


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    rng = np.random.default_rng(0)
    trajs = synthetic(20, 1000, 11, 3, rng)
    cases = [("bc", {}, False, False), ("brac", {}, False, False), ("brac goal-cond.", {}, True, False),
             ("offline DH", {}, True, True), ("bcq (vae 750)", {"vae_hidden": 750}, False, False),
             ("bcq (vae 256)", {"vae_hidden": 256}, False, False), ("bear (vae 750)", {"vae_hidden": 750}, False, False),
             ("bear (vae 256)", {"vae_hidden": 256}, False, False)]
    results = {}
    for name, extra, gc, dh in cases:
        algo = name.split()[0] if name.split()[0] in ("bc", "brac", "bcq", "bear") else "brac"
        rep = OfflineReplay(trajs, goal_conditioned=gc)
        agent = make_agent(algo, 11 + rep.goal_dim, 11, 3, 1.0, OfflineAgentConfig(warm_start=0, **extra))

        def step(i):
            b = rep.sample(256, rng)
            if dh:
                b.decay = segment_m(agent.policy.log_prob, rep, b)
            agent.update(b.tensors(), i)

        for i in range(5):
            step(i)
        t0 = time.perf_counter()
        for i in range(a.steps):
            step(i)
        results[name] = (time.perf_counter() - t0) / a.steps * 1000
    base = results["brac"]
    print(f"{'learner':<18} {'ms/step':>8} {'vs BRAC-v':>10}   ({a.threads} thread(s), batch 256)")
    for name, ms in results.items():
        print(f"{name:<18} {ms:8.2f} {ms / base:9.2f}x")


if __name__ == "__main__":
    main()
