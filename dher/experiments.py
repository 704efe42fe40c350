"""One command per comparison of the paper: variants x seeds on an env, then a table and curves.

    dher compare --env-id FetchPush-v4 --variants her,archer,filtered,bher,dh --seeds 0 1 2 \\
        --epochs 50 --out results/table4/FetchPush-v4                 # a row of Table 4, Figure 4a
    dher compare --env-id FetchSlide-v4 --variants cher,cher_dh,mep,mep_dh --seeds 0 1 2 ...  # Figure 5b

Runs go through a local process pool (``--jobs``, default 2 for this machine's 2 cores) or,
with ``--ray ADDRESS`` (``auto`` for a running cluster, ``local`` for one on this machine),
through Ray tasks, one per run, so that the same command scales out to a cluster.  Ray is an
optional dependency (``pip install ray``).  Every run is an ordinary run directory: an
interrupted comparison is resumed by running the same command again (finished runs are kept,
unfinished ones continue from their last checkpoint).
"""

from __future__ import annotations

import argparse
import dataclasses
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from .config import TrainConfig, field_parser

#: The paper's variants (Table 1, Figure 5) as config overrides.
VARIANTS: dict[str, dict] = {
    "her": {"correction": "her"},
    "archer": {"correction": "archer"},
    "filtered": {"correction": "filtered"},
    "bher": {"correction": "bher"},
    "bher_multiply": {"correction": "bher", "bher_mode": "multiply"},
    "dh": {"correction": "decayed"},
    # readings of DH the paper allows (docs/decisions.md), one dimension at a time from dh
    "dh_literal": {"correction": "decayed", "dh_frame": "literal"},
    "dh_episode": {"correction": "decayed", "dh_segment": "episode"},
    "dh_step": {"correction": "decayed", "dh_segment": "step"},
    "dh_mixture": {"correction": "decayed", "dh_density": "mixture"},
    "dh_scaled": {"correction": "decayed", "dh_density": "scaled"},
    "dh_once": {"correction": "decayed", "dh_bootstrap": "once"},
    "dh_store": {"correction": "decayed", "dh_timing": "store"},
    "dh_text": {"correction": "decayed", "dh_timing": "store", "dh_frame": "literal"},  # = --preset dh-text
    "cher": {"selector": "cher"},
    "cher_dh": {"selector": "cher", "correction": "decayed"},
    "mep": {"selector": "mep"},
    "mep_dh": {"selector": "mep", "correction": "decayed"},
    "plain": {"replay_strategy": "none"},
}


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


def run_one(cfg_dict: dict) -> str:
    """Train (or resume) one online run; returns its directory."""
    from .train import Trainer

    return run_or_resume(cfg_dict, Trainer, TrainConfig, "epochs", lambda t: t.epoch >= t.cfg.epochs)


def plan(env_id: str, variants: list[str], seeds: list[int], epochs: int, overrides: dict, runs_root: Path):
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise ValueError(f"unknown variants {unknown}; choose from {sorted(VARIANTS)}")
    cfgs = []
    for seed in seeds:  # seed-major: an interrupted comparison has every variant's first seeds
        for v in variants:
            run_dir = runs_root / f"{env_id.replace('/', '-')}-{v}-s{seed}"
            cfg = TrainConfig(**{**overrides, **VARIANTS[v], "env_id": env_id, "seed": seed, "epochs": epochs,
                                 "run_dir": str(run_dir), "progress": False})
            cfg.validate()
            cfgs.append(dataclasses.asdict(cfg))
    return cfgs


def execute(cfgs: list[dict], jobs: int = 2, ray_address: str | None = None, log=print, fn=None) -> list[str]:
    """Run ``fn(cfg) -> run_dir`` (default :func:`run_one`) on every config, ``jobs`` local
    processes at a time or one Ray task each; returns the run directories."""
    fn = fn or run_one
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

    from .runio import JOBS_ENV

    os.environ[JOBS_ENV] = str(jobs)  # the workers' auto threads: usable cores // jobs
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        done = []
        for run in pool.map(fn, cfgs):
            done.append(run)
            log(f"finished {len(done)}/{len(cfgs)}: {run}")
    return done


def status(cfgs: list[dict], budget: str = "epochs") -> str:
    """A markdown manifest of planned runs: for each, done / at epoch k of n / diverged / not started."""
    import csv

    from . import guards

    lines = ["| run | seed | state |", "|---|---|---|"]
    for c in cfgs:
        run = Path(c["run_dir"])
        progress = run / "progress.csv"
        done = 0
        if progress.exists():
            with progress.open() as f:
                done = sum(1 for _ in csv.DictReader(f))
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


def parse_set(items: list[str], cls: type = TrainConfig) -> dict:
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


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env-id", required=True)
    p.add_argument("--variants", default="her,dh", help=f"comma-separated, from {', '.join(VARIANTS)}")
    p.add_argument("--epochs", type=int, default=50)
    p.add_argument("--status", action="store_true",
                   help="print the planned runs and how far each is (a manifest), train nothing")
    add_pool_args(p, "runs/compare", "table.md and curves.png", "<runs-root>/<env>-report")


def main(args: argparse.Namespace) -> int:
    from .plots import curves, table
    from .runio import dumps

    overrides = {"tensorboard": False, **parse_set(args.set)}
    cfgs = plan(args.env_id, args.variants.split(","), args.seeds, args.epochs, overrides, args.runs_root)
    if args.status:
        print(status(cfgs), end="")
        return 0
    runs = [Path(r) for r in execute(cfgs, args.jobs, args.ray)]
    out = args.out or args.runs_root / f"{args.env_id.replace('/', '-')}-report"
    out.mkdir(parents=True, exist_ok=True)
    print(table(runs, out / "table.md"), end="")
    curves(runs, out / "curves.png")
    (out / "runs.json").write_text(dumps({"command": vars(args), "runs": [str(r) for r in runs]}, indent=2))
    print(f"wrote {out}/table.md, curves.png, runs.json")
    return 0
