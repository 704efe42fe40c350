"""Steps per second of the Fetch envs on one core: gymnasium-robotics, dher's lean envs, and the physics.

    python benchmarks/bench_envs.py --steps 3000 --ids FetchPush-v4 FetchReach-v4

For each id, side by side in one run: the env made by ``gymnasium.make`` (gymnasium-robotics, with
its wrappers), the lean env of :mod:`dher.envs.lean_fetch`, and the floor: the time spent in the
``mj_step`` calls alone (20 substeps per env step), measured inside the lean env's own steps, so
on the same states and actions.  All three run the same uniform random actions in [-1, 1], reset
with the same seeds every 50 steps (resets are inside the timed loop for the two envs, outside the
floor).  The three are measured in turn, ``--rounds`` times, and the median rate of the rounds is
printed, with the load average of the machine before and after.

Time is the process's CPU time by default (``--clock cpu``): on a shared machine (load above the
number of cores) wall-clock rates mostly measure how often the process was scheduled, CPU time
what one core does while it runs it (still somewhat noisy under load: caches and hyperthreads are
shared).  ``--clock wall`` measures wall-clock time.  BLAS and OpenMP are limited to one thread.

``--kinematics`` adds a column: the lean env with ``full_forward=False`` (only kinematics and
centre-of-mass quantities recomputed after the finger reset of Reach, Push and Slide).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import contextlib
import io
import time

import gymnasium as gym
import mujoco
import numpy as np

from dher.envs import lean_fetch

EPISODE = 50


CLOCKS = {"cpu": time.process_time, "wall": time.perf_counter}
clock = time.process_time


class _TimedMujoco:
    """Stands in for the ``mujoco`` module inside :mod:`dher.envs.lean_fetch`: adds up the time of mj_step."""

    def __init__(self):
        self.seconds = 0.0

    def __getattr__(self, name):
        return getattr(mujoco, name)

    def mj_step(self, *args, **kwargs):
        t0 = clock()
        mujoco.mj_step(*args, **kwargs)
        self.seconds += clock() - t0


def run(env, actions: np.ndarray, seeds: list[int]) -> float:
    """Seconds for ``len(actions)`` steps with a reset every EPISODE steps."""
    t0 = clock()
    for i, a in enumerate(actions):
        if i % EPISODE == 0:
            env.reset(seed=seeds[i // EPISODE])
        env.step(a)
    return clock() - t0


def floor(env, actions: np.ndarray, seeds: list[int]) -> float:
    """Seconds spent in mj_step during the same run of the lean env."""
    timed = _TimedMujoco()
    lean_fetch.mujoco = timed
    try:
        run(env, actions, seeds)
    finally:
        lean_fetch.mujoco = mujoco
    return timed.seconds


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=3000, help="env steps per measurement (default 3000)")
    p.add_argument("--ids", nargs="+", default=list(lean_fetch.LEAN_IDS), help="env ids (default: all four)")
    p.add_argument("--rounds", type=int, default=3, help="measurements of each env, interleaved (default 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--clock", choices=sorted(CLOCKS), default="cpu", help="cpu (process CPU time, default) or wall")
    p.add_argument("--kinematics", action="store_true", help="also the lean env with full_forward=False")
    p.add_argument("--cpu", type=int, default=None, help="pin the process to this CPU (default: no pinning)")
    a = p.parse_args()
    global clock
    clock = CLOCKS[a.clock]
    if a.cpu is not None:
        os.sched_setaffinity(0, {a.cpu})
    with contextlib.redirect_stderr(io.StringIO()):  # gymnasium-robotics prints a notice on import
        import gymnasium_robotics
    gym.register_envs(gymnasium_robotics)

    load0 = os.getloadavg()
    print(f"load average before: {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} ({os.cpu_count()} CPUs); "
          f"{a.steps} steps x {a.rounds} rounds per env, resets every {EPISODE} steps, {a.clock} time, "
          "median round shown")
    kin = a.kinematics
    print(f"{'env':<22} {'gym-robotics':>12} {'lean':>9} {'physics':>9} {'lean/ref':>9} {'phys/ref':>9}"
          f" {'lean/phys':>9} {'lean extra':>11}" + (f" {'lean-kin':>9} {'kin/ref':>8}" if kin else ""))
    print(f"{'':<22} {'steps/s':>12} {'steps/s':>9} {'steps/s':>9} {'':>9} {'':>9} {'':>9} {'us/step':>11}"
          + (f" {'steps/s':>9} {'':>8}" if kin else ""))
    rng = np.random.default_rng(a.seed)
    for env_id in a.ids:
        ref, lean = gym.make(env_id), lean_fetch.make_lean(env_id)
        lean_kin = lean_fetch.make_lean(env_id, full_forward=False)
        actions = rng.uniform(-1.0, 1.0, size=(a.steps, 4)).astype(np.float32)
        seeds = [int(s) for s in rng.integers(2**31 - 1, size=a.steps // EPISODE + 1)]
        run(ref, actions[:100], seeds)  # warm-up (the first step of gym.make's env runs its checker)
        run(lean, actions[:100], seeds)
        run(lean_kin, actions[:100], seeds)
        rates = {"ref": [], "lean": [], "floor": [], "kin": []}
        for _ in range(a.rounds):
            rates["ref"].append(a.steps / run(ref, actions, seeds))
            rates["lean"].append(a.steps / run(lean, actions, seeds))
            rates["floor"].append(a.steps / floor(lean, actions, seeds))
            if kin:
                rates["kin"].append(a.steps / run(lean_kin, actions, seeds))
        r, lw, f = (float(np.median(rates[k])) for k in ("ref", "lean", "floor"))
        extra = (1.0 / lw - 1.0 / f) * 1e6
        line = (f"{env_id:<22} {r:>12.0f} {lw:>9.0f} {f:>9.0f} {lw / r:>8.2f}x {f / r:>8.2f}x {lw / f:>8.2f}x"
                f" {extra:>11.0f}")
        if kin:
            k = float(np.median(rates["kin"]))
            line += f" {k:>9.0f} {k / r:>7.2f}x"
        print(line)
        ref.close()
        lean.close()
    load1 = os.getloadavg()
    print(f"load average after: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    print("lean extra: time per step of the lean env beyond its mj_step calls (mj_forward of the "
          "finger reset, Jacobians, observation, reward, resets)")


if __name__ == "__main__":
    main()
