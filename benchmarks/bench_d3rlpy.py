"""Update cost of dher's BCQ and BEAR against d3rlpy's, side by side in one run, on the same
dataset file, with matched sizes (2 x 256 critics and actor, VAE 256 x 256, batch 256, 10 action
samples, 1 torch thread each).  d3rlpy runs in its own venv (it pins gymnasium 1.0.0), in a
subprocess that reports its own timing; rounds alternate dher / d3rlpy so that machine noise
hits both alike.

    python benchmarks/bench_d3rlpy.py datasets/hopper/hopper-medium.hdf5 --d3rlpy-python /work/d3venv/bin/python
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import numpy as np
import torch

D3_SNIPPET = r"""
import json, sys, time, h5py, numpy as np, torch, d3rlpy
torch.set_num_threads(1)
path, algo, steps = sys.argv[1], sys.argv[2], int(sys.argv[3])
with h5py.File(path, "r") as f:
    d = {k: f[k][()] for k in ("observations", "actions", "rewards", "terminals", "timeouts")}
ds = d3rlpy.dataset.MDPDataset(d["observations"], d["actions"], d["rewards"], d["terminals"].astype(np.float32),
                               d["timeouts"].astype(np.float32))
enc = d3rlpy.models.VectorEncoderFactory([256, 256])
kw = dict(batch_size=256, n_action_samples=10, imitator_encoder_factory=enc, actor_encoder_factory=enc,
          critic_encoder_factory=enc)
cfg = d3rlpy.algos.BCQConfig(**kw) if algo == "bcq" else d3rlpy.algos.BEARConfig(warmup_steps=0, **kw)
a = cfg.create(device="cpu:0")
a.build_with_dataset(ds)
a.fit(ds, n_steps=10, n_steps_per_epoch=10, show_progress=False, save_interval=10**9,
      logger_adapter=d3rlpy.logging.NoopAdapterFactory())
t0 = time.perf_counter()
a.fit(ds, n_steps=steps, n_steps_per_epoch=steps, show_progress=False, save_interval=10**9,
      logger_adapter=d3rlpy.logging.NoopAdapterFactory())
print(json.dumps({"ms": (time.perf_counter() - t0) / steps * 1000}))
"""


def dher_ms(path: str, algo: str, steps: int) -> float:
    from dher.offline.agents import OfflineAgentConfig, make_agent
    from dher.offline.datasets import load
    from dher.offline.replay import OfflineReplay

    ds = load(path)
    rep = OfflineReplay(ds.trajectories)
    od, ad = rep.obs_dim, rep.act.shape[1]
    cfg = OfflineAgentConfig(q_hidden=256, pi_hidden=256, vae_hidden=256, warm_start=0)
    agent = make_agent(algo, od, od, ad, 1.0, cfg)
    rng = np.random.default_rng(0)
    def step(i):
        agent.update(rep.sample(256, rng).tensors(), i)

    for i in range(10):
        step(i)
    t0 = time.perf_counter()
    for i in range(steps):
        step(i)
    return (time.perf_counter() - t0) / steps * 1000


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("dataset")
    p.add_argument("--d3rlpy-python", default="/work/d3venv/bin/python")
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--rounds", type=int, default=2)
    a = p.parse_args()
    torch.set_num_threads(1)
    print(f"{'algo':<6} {'round':>5} {'dher ms':>9} {'d3rlpy ms':>10} {'speed-up':>9}")
    for algo in ("bcq", "bear"):
        for r in range(a.rounds):
            ours = dher_ms(a.dataset, algo, a.steps)
            out = subprocess.run([a.d3rlpy_python, "-W", "ignore", "-c", D3_SNIPPET, a.dataset, algo, str(a.steps)],
                                 capture_output=True, text=True, check=True)
            theirs = json.loads(out.stdout.strip().splitlines()[-1])["ms"]
            print(f"{algo:<6} {r:>5} {ours:9.1f} {theirs:10.1f} {theirs / ours:8.2f}x", flush=True)


if __name__ == "__main__":
    sys.exit(main())
