"""Throughput of dher against Stable-Baselines3 DDPG + HerReplayBuffer, side by side in one run.

Same configuration for both: FetchPush-v4, 1 worker, 2 episodes (100 env steps) per cycle,
40 updates of batch 256 per cycle, 3 x 256 networks, future strategy with k = 4, Adam 1e-3.
Each library first runs ``--warmup`` cycles (buffer filling, first updates), then is timed
over ``--cycles`` cycles.  Printed: env steps/s and updates/s over the whole timed wall
clock (collection and updates together, as a user experiences them), and the ratio.

    bash scripts/install.sh --bench
    .venv/bin/python benchmarks/bench_sb3.py --cycles 20

Differences that remain, by design of each library: SB3's DDPG updates its target nets every
gradient step (tau 0.005) and has no input normalisers; dher follows the reference HER
(normalisers, Polyak 0.95 once per cycle, uniform random actions with prob. 0.3).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch


def bench_dher(env_id: str, cycles: int, warmup: int, seed: int, precision: str = "fp32") -> dict:
    from dher.online.config import TrainConfig
    from dher.online.train import Trainer

    cfg = TrainConfig(env_id=env_id, n_workers=1, rollouts_per_worker=2, n_batches=40, batch_size=256,
                      seed=seed, progress=False, tensorboard=False, torch_threads=torch.get_num_threads(),
                      run_dir="/tmp/dher-bench", precision=precision)
    tr = Trainer(cfg)
    for _ in range(warmup):
        tr.collect()
        tr.train_cycle()
    t_roll = t_upd = 0.0
    for _ in range(cycles):
        a = time.perf_counter()
        tr.collect()
        b = time.perf_counter()
        tr.train_cycle()
        t_roll += b - a
        t_upd += time.perf_counter() - b
    total = t_roll + t_upd
    tr.close()
    steps, updates = cycles * 100, cycles * 40
    return {"wall_s": total, "env_steps_per_s": steps / total, "updates_per_s": updates / total,
            "collect_ms_per_cycle": 1e3 * t_roll / cycles, "ms_per_update": 1e3 * t_upd / updates}


def bench_sb3(env_id: str, cycles: int, warmup: int, seed: int) -> dict:
    import gymnasium as gym
    import gymnasium_robotics
    from stable_baselines3 import DDPG, HerReplayBuffer
    from stable_baselines3.common.noise import NormalActionNoise

    gym.register_envs(gymnasium_robotics)
    env = gym.make(env_id)
    act_dim = env.action_space.shape[0]
    model = DDPG(
        "MultiInputPolicy", env, learning_rate=1e-3, buffer_size=1_000_000, batch_size=256,
        learning_starts=100, gamma=0.98, train_freq=(2, "episode"), gradient_steps=40,
        action_noise=NormalActionNoise(np.zeros(act_dim), 0.2 * np.ones(act_dim)),
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
        policy_kwargs=dict(net_arch=[256, 256, 256]), seed=seed, verbose=0, device="cpu",
    )
    model.learn(total_timesteps=warmup * 100)
    n0 = model._n_updates
    a = time.perf_counter()
    model.learn(total_timesteps=cycles * 100, reset_num_timesteps=False)
    total = time.perf_counter() - a
    updates = model._n_updates - n0
    env.close()
    return {"wall_s": total, "env_steps_per_s": cycles * 100 / total, "updates_per_s": updates / total,
            "updates_done": updates}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env-id", default="FetchPush-v4")
    p.add_argument("--cycles", type=int, default=20)
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2, help="torch threads for both libraries")
    p.add_argument("--bf16", action="store_true", help="also time dher with --precision bf16")
    p.add_argument("--json", help="also write the numbers to this file")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    res = {"dher": bench_dher(args.env_id, args.cycles, args.warmup, args.seed),
           "sb3": bench_sb3(args.env_id, args.cycles, args.warmup, args.seed)}
    if args.bf16:
        res["dher-bf16"] = bench_dher(args.env_id, args.cycles, args.warmup, args.seed, "bf16")
    s = res["sb3"]
    print(f"{args.env_id}: {args.cycles} timed cycles (2 episodes + 40 updates of batch 256 each), "
          f"torch threads {args.threads}")
    print(f"{'':10s} {'env steps/s':>12s} {'updates/s':>10s} {'wall s':>8s} {'vs sb3':>7s}")
    for name, r in res.items():
        r["ratio_vs_sb3"] = r["env_steps_per_s"] / s["env_steps_per_s"]
        print(f"{name:10s} {r['env_steps_per_s']:12.1f} {r['updates_per_s']:10.1f} {r['wall_s']:8.2f} "
              f"{r['ratio_vs_sb3']:6.2f}x")
    for name in [k for k in res if k.startswith("dher")]:
        r = res[name]
        print(f"{name} phases: collect {r['collect_ms_per_cycle']:.0f} ms/cycle, {r['ms_per_update']:.2f} ms/update")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({**res, "args": vars(args)}, fh, indent=2)


if __name__ == "__main__":
    main()
