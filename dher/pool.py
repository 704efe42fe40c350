"""Many runs at once, online or offline: each run trained or resumed in its own process, through
a local process pool (``--jobs``) or Ray tasks (``--ray``), and the flags every comparison shares.
Both ``dher compare`` and ``dher offline-compare`` stand on this module; it knows neither."""

from __future__ import annotations

import argparse
import dataclasses
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from .fields import field_parser


def run_or_resume(cfg_dict: dict, trainer_cls, cfg_cls, budget: str, finished) -> str:
    """Train (or resume) one run of a comparison, online or offline; returns its directory.

    A run with a checkpoint is resumed with its budget field (``epochs`` / ``steps``) from
    ``cfg_dict``; one without (new, or killed before its first checkpoint: nothing learnt to keep)
    starts afresh; a diverged run is left as it is (resuming would diverge at the same place
    again) and its ``diverged.json`` makes the tables print it as diverged."""
    import contextlib
    import io

    from . import guards
    from .runio import CHECKPOINT

    run_dir = Path(cfg_dict["run_dir"])
    if guards.diverged(run_dir):
        return str(run_dir)
    if (run_dir / CHECKPOINT).exists():
        trainer = trainer_cls.resume(run_dir, **{budget: cfg_dict[budget]}, progress=False)
    else:
        trainer = trainer_cls(cfg_cls(**cfg_dict), run_dir, overwrite=True)
    try:
        if not finished(trainer):
            with contextlib.redirect_stdout(io.StringIO()):
                trainer.train()
    except guards.DivergedError:
        pass
    finally:
        trainer.close()
    return str(run_dir)


def execute(cfgs: list[dict], fn, jobs: int = 2, ray_address: str | None = None, log=print) -> list[str]:
    """Run ``fn(cfg) -> run_dir`` (a module-level function: it goes to other processes, e.g.
    :func:`dher.experiments.run_one`) on every config, ``jobs`` local processes at a time or one
    Ray task each; returns the run directories."""
    if jobs < 1:
        raise ValueError(f"--jobs must be an integer >= 1, got {jobs}")
    if ray_address:
        try:
            import ray
        except ImportError as exc:
            raise ValueError("--ray needs Ray, which is not installed: pip install 'ray==2.61.0' "
                             "(or pip install 'dher[cluster]')") from exc

        ray.init(address=None if ray_address == "local" else ray_address, ignore_reinit_error=True,
                 log_to_driver=False)
        task = ray.remote(num_cpus=1)(fn)
        # one CPU per task: a run that left its threads to dher gets one
        refs = [task.remote({**c, "torch_threads": c.get("torch_threads") or 1}) for c in cfgs]
        done = []
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            done += ray.get(ready)
            log(f"finished {len(done)}/{len(cfgs)}: {done[-1]}")
        return sorted(done)
    import os

    from .runio import BUSY_ENV, JOBS_ENV, busy_cores

    # the workers' auto threads: (usable cores - busy ones) // jobs, with the busy cores measured
    # before this pool's runs load them (a value the user set is kept)
    saved = {k: os.environ.get(k) for k in (JOBS_ENV, BUSY_ENV)}
    os.environ[JOBS_ENV] = str(jobs)
    os.environ[BUSY_ENV] = saved[BUSY_ENV] or str(busy_cores())
    try:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            done = []
            for run in pool.map(fn, cfgs):
                done.append(run)
                log(f"finished {len(done)}/{len(cfgs)}: {run}")
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return done


def status(cfgs: list[dict], budget: str = "epochs") -> str:
    """A markdown manifest of planned runs: for each, done / at epoch k of n / diverged / not started."""
    from . import guards
    from .runio import read_csv

    lines = ["| run | seed | state |", "|---|---|---|"]
    for c in cfgs:
        run = Path(c["run_dir"])
        progress = run / "progress.csv"
        done = len(read_csv(progress)) if progress.exists() else 0
        div = guards.diverged(run)
        if div:
            state = f"diverged ({div.get('where', '?')})"
        elif done >= c[budget]:
            state = f"done ({done} {budget})"
        elif done or run.exists():
            state = f"at {done} of {c[budget]} {budget}"
        else:
            state = "not started"
        lines.append(f"| {run.name} | {c['seed']} | {state} |")
    return "\n".join(lines) + "\n"


def parse_set(items: list[str], cls: type) -> dict:
    """``FIELD=VALUE`` overrides of the dataclass ``cls``, each parsed by its field's type."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    out = {}
    for item in items:
        key, _, value = item.partition("=")
        key = key.replace("-", "_")
        if key not in fields:
            raise ValueError(f"--set {item}: no config field {key!r}")
        try:
            out[key] = field_parser(fields[key])(value)
        except (ValueError, argparse.ArgumentTypeError) as exc:
            raise ValueError(f"--set {item}: {exc}") from exc
    return out


def add_pool_args(p: argparse.ArgumentParser, runs_root: str, outputs: str, default_out: str) -> None:
    """The flags every comparison shares: seeds, overrides, the pool or Ray, where runs and tables go."""
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="config overrides for every run")
    p.add_argument("--jobs", type=int, default=2, help="local runs at a time")
    p.add_argument("--ray", metavar="ADDRESS", help="run through Ray: 'local', 'auto' or a cluster address")
    p.add_argument("--runs-root", type=Path, default=Path(runs_root))
    p.add_argument("--out", type=Path, help=f"folder for {outputs} (default {default_out}; committed results are "
                   "only written where --out says)")


