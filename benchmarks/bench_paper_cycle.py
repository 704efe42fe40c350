"""The cost of one training cycle at the paper's setting and at W = 1, path by path, side by side.

A cycle is what the trainer does M = 50 times per epoch: collect W * 2 episodes of 50 steps,
store them, then N = 40 updates of batch W * 256 (paper Table 3 and section 4.1.1: W = 5
workers).  Paths, each adding one thing to the one before:

    fp32         today's default: fp32 networks, envs stepped serially in this process
    bf16         --precision bf16 (and --dh-precision bf16 for DH)
    +procs       --env-procs 2: a share of the envs steps in a worker process
    +lean        --lean-env: dher's lean Fetch step instead of gymnasium-robotics' (same physics)
    +overlap     --overlap: the next cycle's episodes are collected during the updates

Every path gets ``--warmup`` cycles, then all are timed in a round-robin over ``--rounds`` rounds
of ``--cycles`` cycles, so that machine noise hits all alike; printed are the medians.  With
``--sb3`` (needs ``bash scripts/install.sh --bench``) Stable-Baselines3's DDPG + HerReplayBuffer
runs the W = 1 cycle too, in the same round-robin (same sizes; see ``bench_sb3.py`` for what
differs by design).  On a CPU without native bfloat16 the bf16 path is left out and the rest of
the fast path is timed in fp32.  Then
DH (dher's default reading) against HER at W = 5 in fp32 and bf16.  The targets of issue 14 are
checked at the end; where one is missed, the floor that rules it out is printed (the updates
alone, the physics alone).

    .venv/bin/python benchmarks/bench_paper_cycle.py --cycles 3 --rounds 3 --sb3

Machine noise: run it on an idle machine (``uptime`` is printed); the ratios are what counts.
"""

from __future__ import annotations

import argparse
import atexit
import copy
import os
import shutil
import tempfile
import time

import numpy as np
import torch

from dher.online.config import TrainConfig
from dher.online.train import Trainer

#: Scratch run directories (removed at the end of each block).
RUNS = tempfile.mkdtemp(prefix="dher-bench-cycle-")
atexit.register(shutil.rmtree, RUNS, True)
from dher.core.nets import bf16_native

#: bf16 where this CPU computes it natively; elsewhere the fast path's other parts are timed in fp32
#: (emulated bf16 is slower than fp32, and dher refuses it there) and the bf16 path is left out.
FAST = "bf16" if bf16_native() else "fp32"
PATHS = {
    "fp32": {},
    "bf16": {"precision": "bf16"},
    "+procs": {"precision": FAST, "env_procs": 2},
    "+lean": {"precision": FAST, "env_procs": 2, "lean_env": True},
    "+overlap": {"precision": FAST, "env_procs": 2, "lean_env": True, "overlap": True},
}
if FAST == "fp32":
    del PATHS["bf16"]


def trainer(env_id: str, workers: int, threads: int, **over) -> Trainer:
    fields = {f for f in TrainConfig.__dataclass_fields__}
    over = {k: v for k, v in over.items() if k in fields}
    if over.get("correction") == "decayed" and over.get("precision") == "bf16":
        over["dh_precision"] = "bf16"
    cfg = TrainConfig(env_id=env_id, n_workers=workers, seed=0, progress=False, tensorboard=False,
                      torch_threads=threads, **over)
    return Trainer(cfg, os.path.join(RUNS, f"bench-cycle-{os.getpid()}"), overwrite=True)


def cycles(t: Trainer, n: int) -> tuple[float, float, float]:
    """Run ``n`` cycles as the trainer's loop runs them; returns (s per cycle, s collecting and
    storing per cycle, s updating per cycle)."""
    pending, t_col, t_upd = None, 0.0, 0.0
    start = time.perf_counter()
    for i in range(n):
        a = time.perf_counter()
        if pending is None:
            t.collect()
        else:
            t.store(*pending.result())
        pending = t.collect_async() if t.cfg.overlap and i + 1 < n else None
        b = time.perf_counter()
        t.train_cycle()
        t_col += b - a
        t_upd += time.perf_counter() - b
    return (time.perf_counter() - start) / n, t_col / n, t_upd / n


def physics_floor(env_id: str, steps: int = 1000) -> float:
    """Seconds per env step spent in MuJoCo's mj_step alone (the lean env's own steps, random
    actions, a reset every 50 steps): what no Python around the simulator can go below."""
    import sys

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_envs import floor

    from dher.envs.lean_fetch import make_lean

    env = make_lean(env_id)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, env.action_space.shape[0])).astype(np.float32)
    sec = floor(env, acts, [int(s) for s in rng.integers(2**31 - 1, size=steps // 50 + 1)])
    env.close()
    return sec / steps


class SB3Cycle:
    """Stable-Baselines3's DDPG + HerReplayBuffer at W = 1 with dher's sizes (bench_sb3.py says what
    differs by design), run cycle by cycle: one cycle is ``learn`` of 100 steps, i.e. 2 episodes of
    50 steps and then its 40 gradient steps of batch 256 (``train_freq=(2, "episode")``)."""

    def __init__(self, env_id: str, seed: int = 0):
        import gymnasium as gym
        import gymnasium_robotics
        from stable_baselines3 import DDPG, HerReplayBuffer
        from stable_baselines3.common.noise import NormalActionNoise

        gym.register_envs(gymnasium_robotics)
        self.env = gym.make(env_id)
        act_dim = self.env.action_space.shape[0]
        self.model = DDPG(
            "MultiInputPolicy", self.env, learning_rate=1e-3, buffer_size=1_000_000, batch_size=256,
            learning_starts=100, gamma=0.98, train_freq=(2, "episode"), gradient_steps=40,
            action_noise=NormalActionNoise(np.zeros(act_dim), 0.2 * np.ones(act_dim)),
            replay_buffer_class=HerReplayBuffer,
            replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
            policy_kwargs=dict(net_arch=[256, 256, 256]), seed=seed, verbose=0, device="cpu")
        self.started = False

    def cycles(self, n: int) -> tuple[float, float, float]:
        a = time.perf_counter()
        self.model.learn(total_timesteps=100 * n, reset_num_timesteps=not self.started)
        self.started = True
        return (time.perf_counter() - a) / n, float("nan"), float("nan")

    def close(self) -> None:
        self.env.close()


def run_cycles(job, n: int) -> tuple[float, float, float]:
    return job.cycles(n) if isinstance(job, SB3Cycle) else cycles(job, n)


def timed(jobs: dict, args) -> dict[str, dict]:
    """Every job warmed up, then timed in a round-robin (each round runs every job once), so that
    machine noise hits all alike; medians, and the spread (min, max) over the rounds."""
    for t in jobs.values():
        run_cycles(t, args.warmup)
    out = {k: [] for k in jobs}
    for _ in range(args.rounds):
        for k, t in jobs.items():
            out[k].append(run_cycles(t, args.cycles))
    for t in jobs.values():
        t.close()
    return {k: {"cycle": float(np.median([r[0] for r in v])), "collect": float(np.median([r[1] for r in v])),
                "update": float(np.median([r[2] for r in v])), "min": float(min(r[0] for r in v)),
                "max": float(max(r[0] for r in v))} for k, v in out.items()}


def block(name: str, args, paths: list[str]) -> dict:
    """One block of measurements, in a process of its own (so that no block's trainers, buffers
    and worker processes weigh on the next)."""
    torch.set_num_threads(args.threads)
    if name in ("w5", "w1"):
        w = 5 if name == "w5" else 1
        jobs = {k: trainer(args.env_id, w, args.threads, **PATHS[k]) for k in paths}
        if w == 1 and args.sb3:  # in the same round-robin as dher's paths, not timed apart
            jobs["sb3"] = SB3Cycle(args.env_id)
        return timed(jobs, args)
    if name == "floor":
        return {"physics": physics_floor(args.env_id)}
    precs = ("fp32", "bf16") if FAST == "bf16" else ("fp32",)
    jobs = {f"{prec}-{corr}": trainer(args.env_id, 5, args.threads, precision=prec, correction=corr)
            for prec in precs for corr in ("her", "decayed")}
    floors = {prec: segment_pass(jobs[f"{prec}-decayed"]) for prec in precs}  # on warm buffers
    out = timed(jobs, args)
    return {**out, "pass": floors}


def segment_pass(t: Trainer) -> float:
    """Seconds of the actor pass alone that DH's m(e) needs on one batch of the run's size: the
    actor on every segment step under both goals, in the run's --dh-precision."""
    from dher import corrections as C

    cycles(t, 2)  # episodes in the buffer
    batch = t.sampler.sample(t.buffer, t.cfg.batch_size * t.cfg.n_workers, t.rng)
    rows = 2 * len(C.segments(batch, t.ccfg.dh_segment)[0])
    actor, x = t.agent.actor, torch.randn(rows, t.agent.actor.mlp.net[0].in_features)
    with torch.no_grad():
        if t.ccfg.dh_precision == "bf16":  # the same bf16 arithmetic as the correction's pass
            actor = copy.deepcopy(actor)
            actor.mlp.bf16 = True
        for _ in range(3):
            actor(x)
        a = time.perf_counter()
        for _ in range(10):
            actor(x)
    return (time.perf_counter() - a) / 10


def main() -> None:
    import json
    import subprocess
    import sys

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env-id", default="FetchPush-v4")
    p.add_argument("--cycles", type=int, default=3)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--threads", type=int, default=2, help="torch threads of the learner")
    p.add_argument("--paths", default=",".join(PATHS))
    p.add_argument("--sb3", action="store_true", help="also time Stable-Baselines3 at W = 1")
    p.add_argument("--skip-dh", action="store_true")
    p.add_argument("--widths", default="5,1", help="the worker counts W to time (5: the paper's setting)")
    p.add_argument("--block", help=argparse.SUPPRESS)
    args = p.parse_args()
    fields = set(TrainConfig.__dataclass_fields__)
    unknown = [k for k in args.paths.split(",") if k not in PATHS]
    if unknown or "fp32" not in args.paths.split(","):
        p.error(f"--paths: choose from {', '.join(PATHS)}, fp32 (the baseline) included; got {args.paths!r}")
    paths = [k for k in args.paths.split(",") if set(PATHS[k]) <= fields]
    if args.block:
        print(json.dumps(block(args.block, args, paths)))
        return
    skipped = [k for k in args.paths.split(",") if k not in paths]
    print(f"{args.env_id}; medians of {args.rounds} rounds x {args.cycles} cycles after {args.warmup} warm-up; "
          f"torch threads {args.threads}; load average {os.getloadavg()[0]:.2f} (2 cores); each block in a "
          "process of its own")
    if skipped:
        print(f"paths not available in this version: {', '.join(skipped)}")
    if FAST == "fp32":
        print("this CPU has no native bfloat16 (avx512_bf16 / amx_bf16): the bf16 path is left out, and "
              "+procs, +lean and +overlap are timed in fp32")

    def run(name: str) -> dict:
        out = subprocess.run([sys.executable, os.path.abspath(__file__), *sys.argv[1:], "--block", name],
                             capture_output=True, text=True, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])

    res = {}
    widths = [int(w) for w in args.widths.split(",")]
    for w in widths:
        res[w] = run(f"w{w}")
        base = res[w]["fp32"]["cycle"]
        print(f"\nW = {w}: {2 * w} episodes (x 50 steps) + 40 updates of batch {256 * w} per cycle")
        print(f"{'path':10s} {'ms/cycle':>9s} {'min-max':>11s} {'collect':>8s} {'update':>8s} {'speed-up':>9s}")
        for k in [*paths, *(["sb3"] if "sb3" in res[w] else [])]:
            r = res[w][k]
            col = "-" if r["collect"] != r["collect"] else f"{1e3 * r['collect']:.0f}"
            upd = "-" if r["update"] != r["update"] else f"{1e3 * r['update']:.0f}"
            print(f"{k:10s} {1e3 * r['cycle']:9.0f} {1e3 * r['min']:5.0f}-{1e3 * r['max']:<5.0f} {col:>8s} {upd:>8s} "
                  f"{base / r['cycle']:8.2f}x")
    sp5 = None
    if 5 in res:
        best5 = min(paths, key=lambda k: res[5][k]["cycle"])
        floor = run("floor")["physics"]
        sp5 = res[5]["fp32"]["cycle"] / res[5][best5]["cycle"]
        print(f"\ntarget: the paper-setting cycle >= 2.5x cheaper than fp32 serial: {sp5:.2f}x with {best5} "
              f"({'met' if sp5 >= 2.5 else 'missed'})")
    if sp5 is not None and sp5 < 2.5:
        upd = min(res[5][k]["update"] for k in paths)
        low = max(upd, floor * 500 / 2)
        print(f"  floor: the fastest updates alone take {1e3 * upd:.0f} ms per cycle and the physics alone "
              f"{1e3 * floor * 500:.0f} ms (500 steps at {1e6 * floor:.0f} us, {1e3 * floor * 250:.0f} ms on each "
              f"of 2 cores); even with perfect overlap the cycle cannot go below {1e3 * low:.0f} ms, i.e. "
              f"{res[5]['fp32']['cycle'] / low:.2f}x")
        cores = os.cpu_count() or 2
        per_core = (upd * args.threads + floor * 500) / cores
        print(f"  floor from the work per core: the updates keep {args.threads} threads busy for {1e3 * upd:.0f} ms "
              f"and the physics one core for {1e3 * floor * 500:.0f} ms; on {cores} cores that work alone takes "
              f"{1e3 * per_core:.0f} ms per cycle, i.e. at most {res[5]['fp32']['cycle'] / max(per_core, low):.2f}x "
              "(the collection is not free: it takes the cores the updates would use)")
    if args.sb3 and 1 in res:
        sb = res[1]["sb3"]
        best1 = min(paths, key=lambda k: res[1][k]["cycle"])
        ratio = sb["cycle"] / res[1][best1]["cycle"]
        print(f"\nW = 1 against SB3, in the same round-robin: SB3's cycle {1e3 * sb['cycle']:.0f} ms "
              f"({1e3 * sb['min']:.0f}-{1e3 * sb['max']:.0f} over the rounds), dher's {1e3 * res[1][best1]['cycle']:.0f} ms "
              f"with {best1} ({1e3 * res[1][best1]['min']:.0f}-{1e3 * res[1][best1]['max']:.0f}): dher {ratio:.2f}x SB3; "
              f"target 2.5x: {'met' if ratio >= 2.5 else 'missed'}")
        if ratio < 2.5:
            upd1 = min(res[1][k]["update"] for k in paths)
            print(f"  floor: dher's 40 updates of batch 256 alone take {1e3 * upd1:.0f} ms, so its cycle is at "
                  f"least that: at most {sb['cycle'] / upd1:.2f}x SB3's cycle")
    if not args.skip_dh:
        r = run("dh")
        print("\nDH (its default reading) against HER at W = 5")
        for prec in [p for p in ("fp32", "bf16") if f"{p}-her" in r]:
            her, dh = r[f"{prec}-her"], r[f"{prec}-decayed"]
            ratio = dh["cycle"] / her["cycle"]
            floor = (her["cycle"] + 40 * r["pass"][prec]) / her["cycle"]
            print(f"  {prec}: HER {1e3 * her['cycle']:.0f} ms, DH {1e3 * dh['cycle']:.0f} ms per cycle "
                  f"(updates {1e3 * her['update']:.0f} and {1e3 * dh['update']:.0f} ms): {ratio:.2f}x"
                  + (f" (target <= 1.6x: {'met' if ratio <= 1.6 else 'missed'})" if prec == "bf16" else "")
                  + f"; floor: the actor pass over m(e)'s segment steps alone takes {1e3 * r['pass'][prec]:.1f} ms "
                    f"per update, so DH costs at least {floor:.2f}x HER")


if __name__ == "__main__":
    main()
