"""One command per comparison of the paper: variants x seeds on an env, then a table and curves.

    dher compare --env-id FetchPush-v4 --variants her,archer,filtered,bher,dh --seeds 0 1 2 \\
        --epochs 50 --out results/table4/FetchPush-v4                 # a row of Table 4, Figure 4a
    dher compare --env-id FetchSlide-v4 --variants cher,cher_dh,mep,mep_dh --seeds 0 1 2 ...  # Figure 5b

Runs go through a local process pool (``--jobs``, default 2; the idle cores are shared among them) or,
with ``--ray ADDRESS`` (``auto`` for a running cluster, ``local`` for one on this machine),
through Ray tasks, one per run, so that the same command scales out to a cluster.  Ray is an
optional dependency (``pip install 'dher[cluster]'``, which pins the Ray version tested here).
Every run is an ordinary run directory: an interrupted comparison is resumed by running the same
command again (finished runs are kept, unfinished ones continue from their last checkpoint).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from ..envs.goal import folder_name
from ..online.config import TrainConfig
from .pool import add_pool_args, execute, interrupted, parse_set, run_or_resume, status

__all__ = ["VARIANTS", "add_args", "add_pool_args", "execute", "main", "parse_set", "plan", "run_one", "status"]

#: The paper's variants (Table 1, Figure 5) as config overrides.
VARIANTS: dict[str, dict] = {
    "her": {"correction": "her"},
    "archer": {"correction": "archer"},  # lambda_real 2, lambda_hindsight 1 (the public runs' factors)
    # a second, more aggressive factor: the paper reports ARCHER with the best of several (Table 4's
    # ARCHER_1) and their average (Figure 4's ARCHER_2)
    "archer_3": {"correction": "archer", "archer_lambda_real": 3.0},
    "filtered": {"correction": "filtered"},  # a rejected row redraws a whole HER row (filtered_resample row)
    "filtered_goal": {"correction": "filtered", "filtered_resample": "goal"},  # ... a goal for its own transition
    # the paper's Table 1 gives Filtered-HER the goal strategy "random" (docs/decisions.md, Filtered-HER)
    "filtered_random": {"correction": "filtered", "replay_strategy": "random"},
    "bher": {"correction": "bher"},
    "bher_multiply": {"correction": "bher", "bher_mode": "multiply"},
    "dh": {"correction": "decayed"},  # dher's default reading (the literal frame since the readings study)
    # readings of DH the paper allows (docs/decisions.md), one dimension at a time from the shifted
    # frame, which was the default when the committed readings tables were run: pinned, so that their
    # commands still run what they ran
    "dh_shifted": {"correction": "decayed", "dh_frame": "shifted"},
    "dh_literal": {"correction": "decayed", "dh_frame": "literal"},
    "dh_episode": {"correction": "decayed", "dh_frame": "shifted", "dh_segment": "episode"},
    "dh_step": {"correction": "decayed", "dh_frame": "shifted", "dh_segment": "step"},
    "dh_mixture": {"correction": "decayed", "dh_frame": "shifted", "dh_density": "mixture"},
    "dh_scaled": {"correction": "decayed", "dh_frame": "shifted", "dh_density": "scaled"},
    "dh_once": {"correction": "decayed", "dh_frame": "shifted", "dh_bootstrap": "once"},
    "dh_store": {"correction": "decayed", "dh_frame": "shifted", "dh_timing": "store"},
    "dh_text": {"correction": "decayed", "dh_timing": "store", "dh_frame": "literal"},  # = --preset dh-text
    # one dimension at a time from the literal frame (the default)
    "dh_literal_once": {"correction": "decayed", "dh_frame": "literal", "dh_bootstrap": "once"},
    "dh_literal_scaled": {"correction": "decayed", "dh_frame": "literal", "dh_density": "scaled"},
    "dh_literal_mixture": {"correction": "decayed", "dh_frame": "literal", "dh_density": "mixture"},
    "dh_literal_episode": {"correction": "decayed", "dh_frame": "literal", "dh_segment": "episode"},
    "dh_literal_step": {"correction": "decayed", "dh_frame": "literal", "dh_segment": "step"},
    "cher": {"selector": "cher"},
    "cher_dh": {"selector": "cher", "correction": "decayed"},
    "mep": {"selector": "mep"},
    "mep_dh": {"selector": "mep", "correction": "decayed"},
    "plain": {"replay_strategy": "none"},
}


def run_one(cfg_dict: dict) -> str:
    """Train (or resume) one online run; returns its directory."""
    from ..online.train import Trainer

    return run_or_resume(cfg_dict, Trainer, TrainConfig, "epochs", lambda t: t.epoch >= t.cfg.epochs)


def plan(env_id: str, variants: list[str], seeds: list[int], epochs: int, overrides: dict, runs_root: Path):
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        # a --correction or --selector value (decayed) names the variant that sets it alone (dh)
        alone = {vals.get("correction", vals.get("selector")): name for name, vals in VARIANTS.items()
                 if len(vals) == 1 and set(vals) <= {"correction", "selector"}}
        meant = [f"the variant of {u} alone is {alone[u]}" for u in unknown if u in alone and alone[u] != u]
        hint = f" ({'; '.join(meant)})" if meant else ""
        raise ValueError(f"unknown variants {unknown}{hint}; choose from {sorted(VARIANTS)}")
    cfgs = []
    for seed in seeds:  # seed-major: an interrupted comparison has every variant's first seeds
        for v in variants:
            run_dir = runs_root / f"{folder_name(env_id)}-{v}-s{seed}"
            cfg = TrainConfig(**{**overrides, **VARIANTS[v], "env_id": env_id, "seed": seed, "epochs": epochs,
                                 "run_dir": str(run_dir), "progress": False})
            cfg.validate()
            cfgs.append(dataclasses.asdict(cfg))
    return cfgs


def add_args(p: argparse.ArgumentParser) -> None:
    from .pool import presets_text

    p.description, p.epilog = __doc__.replace("``", ""), "variants (the config fields each sets):\n" + presets_text(VARIANTS)
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("--env-id", required=True, help="a registered goal env id, or MODULE:ID (imports MODULE)")
    p.add_argument("--variants", default="her,dh", help="comma-separated, from the list below (default her,dh)")
    p.add_argument("--epochs", type=int, default=50, help="epochs of every run (default 50)")
    p.add_argument("--status", action="store_true",
                   help="print the planned runs and how far each is (a manifest), train nothing")
    add_pool_args(p, "runs/compare", "table.md and curves.png", "<runs-root>/<env>-report")


#: What a report writes in --out (glob patterns): another comparison's are never replaced.
REPORT_FILES = ("table.md", "curves.png")


def main(args: argparse.Namespace) -> int:
    from ..plots import curves, table
    from ..core.runio import dumps

    from .pool import announce_done, check_jobs, check_lists, check_planned, check_presets, check_report_dir
    from ..core.runio import write_report, write_text
    from ..online.train import RESUMABLE, config_from_json

    reserved = {"epochs": "--epochs", "seed": "--seeds", "run_dir": "--runs-root", "env_id": "--env-id"}
    overrides = {"tensorboard": False, **parse_set(args.set, TrainConfig, reserved)}
    variants = args.variants.split(",")
    check_lists(variants=variants, seeds=args.seeds)
    check_jobs(args.jobs)
    check_presets(overrides, VARIANTS, variants, "variant")
    cfgs = plan(args.env_id, variants, args.seeds, args.epochs, overrides, args.runs_root)
    from ..envs.goal import make_env

    env, _ = make_env(args.env_id, env_module=overrides.get("env_module"))  # a bad env id: one line, no folder,
    env.close()  # and no plan of runs that could never start
    if args.status:
        from .pool import planned_mismatch

        print(status(cfgs, mismatch=lambda c: planned_mismatch(c, lambda p: dataclasses.asdict(config_from_json(p)),
                                                               RESUMABLE)), end="")
        return 0
    check_planned(cfgs, lambda p: dataclasses.asdict(config_from_json(p)), RESUMABLE)
    out = args.out or args.runs_root / f"{folder_name(args.env_id)}-report"
    check_report_dir(out, cfgs, REPORT_FILES)
    announce_done(cfgs, "epochs")
    runs = [Path(r) for r in execute(cfgs, run_one, args.jobs, args.ray)]
    missing, note = interrupted(cfgs, runs)  # a partial report says so in its own files too
    if note:
        print(note.strip())
    check_report_dir(out, cfgs, REPORT_FILES, trained=True)  # a comparison beside this one may have written there
    out.mkdir(parents=True, exist_ok=True)  # runs.json first: it says whose report the folder holds
    write_text(out / "runs.json", dumps({"command": {k: v for k, v in vars(args).items() if not callable(v)},
                                         "runs": [str(r) for r in runs], "interrupted": missing}, indent=2))
    text = table(runs, out / "table.md")
    if note:
        write_report(out / "table.md", note + text)
    print(text, end="")
    curves(runs, out / "curves.png")
    print(f"wrote {out}/table.md, curves.png, runs.json")
    return 0
