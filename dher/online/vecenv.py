"""A group of envs stepped together, in this process and in worker processes (``--env-procs``).

:class:`EnvGroup` is what :func:`dher.online.rollout.run_episodes` steps: ``reset(idx, seeds)`` and
``step(idx, actions)`` on any subset of its E envs, returning arrays.  With ``procs = 1`` every
env lives in this process and is stepped in order, as a plain list of envs would be.  With
``procs = P > 1`` the first ``ceil(E / P)`` envs stay here (env 0 among them, the one the
value-bias diagnostic restores states into) and the others are split over ``P - 1`` worker
processes, each stepping its share while this process steps its own.  Commands go through a
pipe; actions, observations, rewards, flags and recorded simulator states through one block of
shared memory per worker, so that a step costs one small message each way.

Results are bit-identical to serial stepping: each worker builds its envs with the same
:func:`dher.envs.goal.make_env` calls as the trainer (same seeds, so the same construction history,
which matters for MuJoCo's solver warm start), receives every action in its own dtype, and
returns float64 observations that are cast exactly where serial stepping casts them.
Measured on 2 cores (issue 14): 10 Fetch envs serially 760 steps/s, 2 processes x 5 envs 1,084
steps/s, gymnasium's AsyncVectorEnv with one process per env 907 steps/s.
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import dataclass
from multiprocessing import shared_memory
from typing import Any

import numpy as np


@dataclass
class EnvFactory:
    """How a worker builds env ``i``: the arguments of :func:`dher.envs.goal.make_env`."""

    env_id: str
    seeds: list[int | None]
    max_episode_steps: int | None
    env_module: str | None
    success_key: str
    lean: bool = False


class _Block:
    """Named numpy views on one shared-memory block: per env obs, ag, dg (float64), reward,
    success (float64), terminated, truncated (bool), actions (float64) and states (float64)."""

    def __init__(self, n: int, dims: tuple[int, int, int], state_dim: int, name: str | None = None):
        od, gd, ad = dims
        self.layout = [("obs", (n, od), np.float64), ("ag", (n, gd), np.float64), ("dg", (n, gd), np.float64),
                       ("reward", (n,), np.float64), ("success", (n,), np.float64), ("term", (n,), np.bool_),
                       ("trunc", (n,), np.bool_), ("act", (n, ad), np.float64), ("state", (n, state_dim), np.float64)]
        size = sum(int(np.prod(s)) * np.dtype(t).itemsize for _, s, t in self.layout) + 8 * len(self.layout)
        self.shm = shared_memory.SharedMemory(name=name, create=name is None, size=max(size, 8))
        off = 0
        for key, shape, dtype in self.layout:
            off = -(-off // 8) * 8  # 8-byte alignment
            arr = np.ndarray(shape, dtype, buffer=self.shm.buf, offset=off)
            setattr(self, key, arr)
            off += arr.nbytes

    def close(self, unlink: bool = False) -> None:
        for key, _, _ in self.layout:
            setattr(self, key, None)
        self.shm.close()
        if unlink:
            self.shm.unlink()


def _write(block: _Block, j: int, o: dict, success: float) -> None:
    block.obs[j], block.ag[j], block.dg[j] = o["observation"], o["achieved_goal"], o["desired_goal"]
    block.success[j] = success


def _success(info: dict, key: str | None) -> float:
    return float(info.get(key, np.nan)) if key else np.nan


def _worker(conn, factory: EnvFactory, dims, state_dim: int, shm_name: str, success_key: str | None) -> None:
    from .diagnostic import StateIO
    from ..envs.goal import make_env
    from ..core.runio import drop_inherited_locks

    drop_inherited_locks()  # the run's lock belongs to the run's process alone
    envs = [make_env(factory.env_id, seed=s, max_episode_steps=factory.max_episode_steps,
                     env_module=factory.env_module or "", success_key=factory.success_key, lean=factory.lean)[0]
            for s in factory.seeds]
    ios = [StateIO(e) for e in envs] if state_dim else None
    block = _Block(len(envs), dims, state_dim, shm_name)
    conn.send("ready")
    try:
        while True:
            cmd, idx, arg, record = conn.recv()
            if cmd == "close":
                break
            try:
                for k, j in enumerate(idx):
                    if cmd == "reset":
                        o, _ = envs[j].reset(seed=arg[k])
                        _write(block, j, o, np.nan)
                    else:
                        o, r, term, trunc, info = envs[j].step(block.act[j].astype(arg[k]))
                        _write(block, j, o, _success(info, success_key))
                        block.reward[j], block.term[j], block.trunc[j] = r, term, trunc
                    if record:
                        block.state[j] = ios[j].get()
                conn.send("ok")
            except Exception as exc:  # reported in the main process, which raises it
                conn.send(f"{type(exc).__name__}: {exc}")
    finally:
        for e in envs:
            e.close()
        block.close()
        conn.close()


def _made_here(env_id: str) -> bool:
    """Whether ``env_id`` was registered by dher.learn for a factory or an instance: it exists in
    this process (and in forks of it) only."""
    from ..envs.goal import API_PREFIX

    return str(env_id).startswith(API_PREFIX)


class EnvGroup:
    """``n`` envs (default ``len(local)``), the first ``ceil(n / procs)`` stepped here and the rest
    in ``procs - 1`` worker processes, which build them from ``factory``.

    ``local`` are envs built in this process, at least the first ``ceil(n / procs)`` (more are
    closed).  ``state_ios`` (one :class:`~dher.online.diagnostic.StateIO` per local env, or None) lets
    ``record`` read the simulator state after every reset and step (workers make their own)."""

    @staticmethod
    def local_count(n: int, procs: int) -> int:
        """How many of ``n`` envs stay in this process with ``procs`` processes."""
        return -(-n // max(1, min(procs, n)))

    def __init__(self, local: list, dims: tuple[int, int, int], success_key: str | None, procs: int = 1,
                 factory: EnvFactory | None = None, state_ios: list | None = None, n: int | None = None):
        n = n or len(local)
        procs = max(1, min(procs, n))
        k = self.local_count(n, procs)  # envs kept in this process
        if len(local) < k:
            raise ValueError(f"an EnvGroup of {n} envs over {procs} processes keeps {k} here; {len(local)} given")
        self.n, self.dims, self.success_key = n, dims, success_key
        self.local = local[:k]
        self.state_ios = state_ios[:k] if state_ios else None
        self.state_dim = self.state_ios[0].size if self.state_ios else 0
        od, gd, _ = dims
        self.obs = np.zeros((n, od)), np.zeros((n, gd)), np.zeros((n, gd))
        self.reward, self.success = np.zeros(n), np.zeros(n)
        self.term, self.trunc = np.zeros(n, bool), np.zeros(n, bool)
        self.states = np.zeros((n, self.state_dim))
        self.workers: list[tuple[Any, Any, _Block, int, int]] = []  # (process, conn, block, first, count)
        rest = list(range(k, n))
        if rest and factory is None:
            raise ValueError("an EnvGroup with worker processes needs the env factory")
        for env in local[k:]:
            env.close()
        # fork (Linux): workers start at once and need no `if __name__ == "__main__"` guard in the
        # user's script; they never run torch, so torch's thread pools in this process do not matter
        forks = "fork" in mp.get_all_start_methods()
        if rest and not forks and _made_here(factory.env_id):
            raise ValueError("env_procs > 1: worker processes cannot start without fork on this platform for "
                             f"an env given to dher.learn as a factory or an instance ({factory.env_id} exists only "
                             "in this process, and a spawned worker starts without it); set env_procs=1, or pass "
                             "a registered env id")
        ctx = mp.get_context("fork" if forks else "spawn")
        try:
            self._start(ctx, procs, rest, factory, dims, success_key)
        except BaseException:
            self.close()
            raise

    def _start(self, ctx, procs: int, rest: list[int], factory: EnvFactory, dims, success_key) -> None:
        share = -(-len(rest) // (procs - 1)) if procs > 1 else 0
        for w in range(procs - 1):
            ids = rest[w * share:(w + 1) * share]
            if not ids:
                break
            block = _Block(len(ids), dims, self.state_dim)
            sub = EnvFactory(factory.env_id, [factory.seeds[i] for i in ids], factory.max_episode_steps,
                             factory.env_module, factory.success_key, factory.lean)
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(child, sub, dims, self.state_dim, block.shm.name, success_key),
                               daemon=True)
            proc.start()
            child.close()
            self.workers.append((proc, parent, block, ids[0], len(ids)))
        for proc, conn, *_ in self.workers:
            try:
                msg = conn.recv() if conn.poll(120) else "no answer in 120 s"
            except (EOFError, OSError):
                msg = f"it exited with code {proc.exitcode if not proc.is_alive() else '?'} (see its error above)"
            if msg != "ready":
                raise RuntimeError(f"an env worker did not start: {msg}")

    def __len__(self) -> int:
        return self.n

    @property
    def procs(self) -> int:
        return 1 + len(self.workers)

    def _run(self, cmd: str, idx: np.ndarray, arg: list, record: bool) -> None:
        """Send each worker its share of ``idx``, do the local share, then wait for the workers."""
        idx = np.asarray(idx, np.int64)
        pending = []
        for proc, conn, block, first, count in self.workers:
            sel = np.flatnonzero((idx >= first) & (idx < first + count))
            if len(sel):
                if cmd == "step":
                    block.act[idx[sel] - first] = [arg[s][0] for s in sel]
                conn.send((cmd, (idx[sel] - first).tolist(), [arg[s] if cmd == "reset" else arg[s][1] for s in sel],
                           record))
                pending.append((conn, block, first, sel))
        try:
            self._run_local(cmd, idx, arg, record)
        except BaseException:
            for conn, *_ in pending:  # read the workers' replies before raising: the pipes stay in step
                try:
                    conn.recv()
                except (EOFError, OSError):
                    pass
            raise
        errors = []
        for conn, block, first, sel in pending:  # every reply is read, so no later command meets a stale one
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                msg = "the worker process died"
            if msg != "ok":
                errors.append(msg)
                continue
            j, i = idx[sel] - first, idx[sel]
            for a, b in zip(self.obs, (block.obs, block.ag, block.dg)):
                a[i] = b[j]
            self.success[i], self.reward[i] = block.success[j], block.reward[j]
            self.term[i], self.trunc[i] = block.term[j], block.trunc[j]
            if record:
                self.states[i] = block.state[j]
        if errors:
            raise RuntimeError(f"an env worker failed: {errors[0]}")

    def _run_local(self, cmd: str, idx: np.ndarray, arg: list, record: bool) -> None:
        """Reset or step this process's envs among ``idx``."""
        for s, i in enumerate(idx):
            if i >= len(self.local):
                continue
            env = self.local[i]
            if cmd == "reset":
                o, _ = env.reset(seed=arg[s])
                self._store(i, o, np.nan)
            else:
                o, r, term, trunc, info = env.step(arg[s][0])
                self._store(i, o, _success(info, self.success_key))
                self.reward[i], self.term[i], self.trunc[i] = r, term, trunc
            if record:
                self.states[i] = self.state_ios[i].get()

    def _store(self, i: int, o: dict, success: float) -> None:
        self.obs[0][i], self.obs[1][i], self.obs[2][i] = o["observation"], o["achieved_goal"], o["desired_goal"]
        self.success[i] = success

    def reset(self, idx, seeds: list[int], record: bool = False) -> None:
        """Reset envs ``idx`` with ``seeds``; results in ``obs`` (and, with ``record``, ``states``)."""
        self._run("reset", idx, list(seeds), record and self.state_dim > 0)

    def step(self, idx, actions: list[np.ndarray], record: bool = False) -> None:
        """Step env ``idx[k]`` with ``actions[k]`` (each in its own dtype); results in ``obs``,
        ``reward``, ``term``, ``trunc``, ``success`` (and, with ``record``, ``states``)."""
        self._run("step", idx, [(a, np.asarray(a).dtype.str) for a in actions], record and self.state_dim > 0)

    def close(self) -> None:
        """Close every env and stop the workers; closing twice is harmless."""
        for env in self.local:
            env.close()
        self.local = []
        for proc, conn, block, *_ in self.workers:
            try:
                conn.send(("close", [], [], False))
            except (BrokenPipeError, OSError):
                pass
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
            conn.close()
            block.close(unlink=True)
        self.workers = []
