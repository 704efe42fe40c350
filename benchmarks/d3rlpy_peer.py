"""Peer check: d3rlpy's BCQ and BEAR on the same generated dataset files, in d3rlpy's own
environment (d3rlpy 2.8.1 pins gymnasium 1.0.0, so it cannot share dher's venv).  This script
imports neither dher nor anything of dher's: it reads the D4RL-layout HDF5 file with h5py.

    python3 -m venv /work/d3venv && /work/d3venv/bin/pip install torch==2.13.0 d3rlpy==2.8.1 h5py mujoco==3.8.0 imageio
    /work/d3venv/bin/python benchmarks/d3rlpy_peer.py datasets/hopper/hopper-medium.hdf5 --algo bcq \\
        --steps 5000 --seed 0 --episodes 20 --out results/offline/d3rlpy

Settings are matched to ``scripts/table7.sh`` where d3rlpy exposes them: batch 256, 10 action
samples, VAE of 256 x 256, BEAR's warm-up 1000 steps; the rest are d3rlpy's defaults.  The
final policy is evaluated on ``--episodes`` episodes seeded ``100000 + k`` (as dher does) and
normalised with the random / expert returns stored in the file's metadata.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import d3rlpy
import gymnasium as gym
import h5py
import numpy as np


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("dataset")
    p.add_argument("--algo", choices=["bcq", "bear"], default="bcq")
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--out", default="results/offline/d3rlpy")
    a = p.parse_args()
    with h5py.File(a.dataset, "r") as f:
        data = {k: f[k][()] for k in ("observations", "actions", "rewards", "terminals", "timeouts")}
        meta = {k: f["metadata"].attrs[k] for k in f["metadata"].attrs} if "metadata" in f else {}
        if not meta and "metadata" in f:
            meta = {k: f["metadata"][k][()] for k in f["metadata"]}
    env_id = meta["env_id"].decode() if isinstance(meta["env_id"], bytes) else str(meta["env_id"])
    d3rlpy.seed(a.seed)
    ds = d3rlpy.dataset.MDPDataset(data["observations"], data["actions"], data["rewards"],
                                   data["terminals"].astype(np.float32), data["timeouts"].astype(np.float32))
    enc = d3rlpy.models.VectorEncoderFactory([256, 256])
    if a.algo == "bcq":
        algo = d3rlpy.algos.BCQConfig(batch_size=256, n_action_samples=10, imitator_encoder_factory=enc,
                                      observation_scaler=d3rlpy.preprocessing.StandardObservationScaler()
                                      ).create(device="cpu:0")
    else:
        algo = d3rlpy.algos.BEARConfig(batch_size=256, n_action_samples=10, warmup_steps=1000,
                                       imitator_encoder_factory=enc,
                                       observation_scaler=d3rlpy.preprocessing.StandardObservationScaler()
                                       ).create(device="cpu:0")
    t0 = time.time()
    algo.fit(ds, n_steps=a.steps, n_steps_per_epoch=a.steps, show_progress=False, save_interval=10**9,
             logger_adapter=d3rlpy.logging.NoopAdapterFactory())
    train_s = time.time() - t0
    env = gym.make(env_id)
    returns = []
    for k in range(a.episodes):
        obs, _ = env.reset(seed=100_000 + k)
        done, ret = False, 0.0
        while not done:
            obs, r, term, trunc, _ = env.step(algo.predict(obs[None].astype(np.float32))[0])
            ret += float(r)
            done = term or trunc
        returns.append(ret)
    lo, hi = float(meta["local_random_return"]), float(meta["local_expert_return"])
    res = {"library": f"d3rlpy {d3rlpy.__version__}", "algo": a.algo, "dataset": Path(a.dataset).stem, "seed": a.seed,
           "steps": a.steps, "episodes": a.episodes, "return_mean": float(np.mean(returns)),
           "score_local_ref": float(100 * (np.mean(returns) - lo) / (hi - lo)), "train_s": train_s}
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{Path(a.dataset).stem}-{a.algo}-s{a.seed}.json").write_text(json.dumps(res, indent=2))
    print(json.dumps(res))


if __name__ == "__main__":
    main()
