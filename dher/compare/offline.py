"""One command for the paper's offline evidence: methods x datasets x seeds, then Table 7
(final normalised scores, mean +- std over seeds) and Figure 6 (goal-conditioned learning with
and without DH, score per evaluation).

    dher offline-compare --datasets-dir datasets --envs hopper halfcheetah walker2d \\
        --methods bcq,bear,brac,dh --seeds 0 1 2 --set steps=500000       # Table 7
    dher offline-compare --datasets-dir datasets --envs hopper --methods gc,dh --seeds 0 1 2  # Figure 6

Runs go through the same local pool or Ray tasks (``--ray``) as ``dher compare``; every run is
an ordinary ``dher offline`` run directory, so running the command again resumes an
interrupted comparison (finished runs are kept).
"""

from __future__ import annotations

import argparse
import json
import dataclasses
from pathlib import Path


from ..offline.methods import GOAL_METHODS, LABELS, METHODS, SUBSETS  # noqa: F401  (LABELS: part of this module's API)


def run_one(cfg_dict: dict) -> str:
    """Train (or resume) one offline run, through the online side's :func:`run_or_resume`."""
    from .pool import run_or_resume
    from ..offline.train import OfflineConfig, OfflineTrainer

    return run_or_resume(cfg_dict, OfflineTrainer, OfflineConfig, "steps",
                         lambda t: t.step >= t.cfg.steps and t.final_is_current(), _steps_done)


def plan(datasets_dir: Path, envs: list[str], subsets: list[str], methods: list[str], seeds: list[int],
         overrides: dict, runs_root: Path, need_data: bool = True) -> list[dict]:
    """The runs of a comparison, seed within method within subset within env; a missing dataset is
    an error unless ``need_data`` is False (a manifest of what is planned needs no data)."""
    from ..offline.train import OfflineConfig

    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"unknown methods {unknown}; choose from {sorted(METHODS)}")
    cfgs = []
    for env in envs:
        for sub in subsets:
            path = datasets_dir / env / f"{env}-{sub}.hdf5"
            if not path.exists() and path.with_suffix("").is_dir():  # written with dher generate --format minari
                path = path.with_suffix("")
            if not path.exists() and need_data:
                there = sorted(p.name[len(env) + 1:].removesuffix(".hdf5") for p in (datasets_dir / env).glob(f"{env}-*")
                               if p.suffix == ".hdf5" or p.is_dir()) if (datasets_dir / env).is_dir() else []
                from ..offline.generate import ENV_IDS

                known = (*ENV_IDS, "point")
                if there:
                    hint = f"; {datasets_dir / env} holds the subsets {', '.join(there)}: pass --subsets {','.join(there)}"
                elif env in known:
                    hint = (f": generate it with dher generate --env {env} --out-dir {datasets_dir}"
                            + ("" if env == "point" else " (scripts/generate_datasets.sh generates every env's)"))
                else:  # no folder of that name, and none dher generates: a typo, or data of the user's own
                    import difflib

                    near = difflib.get_close_matches(env, [*known, *(p.name for p in datasets_dir.glob("*")
                                                                    if p.is_dir() and p.name != env)], n=1)
                    hint = (f"; --envs {env} is no env dher generates ({', '.join(known)})"
                            + (f", and {datasets_dir / env} holds no {env}-<subset> dataset"
                               if (datasets_dir / env).is_dir() else "")
                            + (f": did you mean {near[0]}?" if near else
                               "" if (datasets_dir / env).is_dir() else f", nor a folder under {datasets_dir}"))
                raise FileNotFoundError(f"{path} is missing (nor a Minari folder {path.with_suffix('')}){hint}")
            for m in methods:
                for seed in seeds:
                    cfg = OfflineConfig(**{**overrides, **METHODS[m], "dataset": str(path), "seed": seed,
                                           "progress": False, "run_dir": str(runs_root / f"{env}-{sub}-{m}-s{seed}")})
                    cfg.validate()
                    cfgs.append(dataclasses.asdict(cfg))
    return cfgs


def _steps_done(c: dict, budget: str) -> tuple[int, bool]:
    """An offline run's progress: the step of its last evaluation, and whether its final score is
    of its last step (a run resumed to more steps has not finished until it writes a new one)."""
    from ..core.runio import read_csv

    run = Path(c["run_dir"])
    rows = read_csv(run / "progress.csv") if (run / "progress.csv").exists() else []
    try:
        final = json.loads((run / "final.json").read_text()).get("step")
    except (OSError, ValueError, AttributeError):
        final = None
    step = int(rows[-1].get("step", 0)) if rows else 0
    return max(step, final or 0), final is not None and final >= c[budget]


def status(cfgs: list[dict]) -> str:
    """A markdown manifest of planned offline runs (:func:`~dher.compare.pool.status`): done, at
    step k of n (its last evaluation), diverged, or not started."""
    from ..offline.train import RESUMABLE
    from .pool import planned_mismatch, status as manifest

    text = manifest(cfgs, "steps", _steps_done,
                    mismatch=lambda c: planned_mismatch(c, lambda p: json.loads(p.read_text()), RESUMABLE))
    missing = sorted({c["dataset"] for c in cfgs if c.get("dataset") and not Path(c["dataset"]).exists()})
    if missing:
        text += (f"\nDatasets missing, so these runs cannot start: {', '.join(missing)} (`dher generate --env ENV "
                 "--out-dir DIR` writes an env's datasets; scripts/generate_datasets.sh all of them)\n")
    return text


def add_args(p: argparse.ArgumentParser) -> None:
    from .pool import presets_text

    p.description = __doc__.replace("``", "")  # the docstring's markup, not shown in --help
    p.epilog = "methods (the config fields each sets):\n" + presets_text(METHODS, LABELS)
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("--datasets-dir", type=Path, default=Path("datasets"),
                   help="folder of <env>/<env>-<subset>.hdf5 files or Minari folders (dher generate writes them; "
                        "default datasets)")
    p.add_argument("--envs", nargs="+", default=["hopper", "halfcheetah", "walker2d"],
                   help="env folders under --datasets-dir (default hopper halfcheetah walker2d)")
    p.add_argument("--subsets", default=",".join(SUBSETS),
                   help=f"comma-separated dataset subsets (default {','.join(SUBSETS)})")
    p.add_argument("--methods", default="bcq,bear,brac,dh",
                   help="comma-separated, from the list below (default bcq,bear,brac,dh)")
    p.add_argument("--status", action="store_true",
                   help="print the planned runs and how far each is (a manifest), train nothing")
    from .pool import add_pool_args

    add_pool_args(p, "runs/offline-compare", "table7.md and figure6_<env>.png", "<runs-root>/report")


#: What a report writes in --out (glob patterns): another comparison's are never replaced.
REPORT_FILES = ("table7.md", "figure6_*.png")


def main(args: argparse.Namespace) -> int:
    from .pool import execute, interrupted, parse_set
    from ..core.runio import dumps
    from ..offline.report import figure6, final_of_another_step, table7
    from ..offline.train import OfflineConfig

    from .pool import announce_done, check_jobs, check_lists, check_planned, check_presets, check_report_dir
    from ..core.runio import write_report, write_text
    from ..offline.train import RESUMABLE

    reserved = {"dataset": "--datasets-dir, --envs and --subsets", "seed": "--seeds", "run_dir": "--runs-root"}
    overrides = {"tensorboard": False, **parse_set(args.set, OfflineConfig, reserved)}
    methods = args.methods.split(",")
    subsets = args.subsets.split(",")
    check_lists(methods=methods, seeds=args.seeds, envs=args.envs, subsets=subsets)
    check_jobs(args.jobs)
    for name in args.envs + subsets:  # a name is one path part under --datasets-dir and --runs-root
        if not name or "/" in name or "\\" in name or name in (".", "..") or name.startswith("."):
            raise ValueError(f"{name!r} is not an env or subset name (a plain name, no path parts)")
    check_presets(overrides, METHODS, methods, "method")
    cfgs = plan(args.datasets_dir, args.envs, subsets, methods, args.seeds, overrides, args.runs_root,
                need_data=not args.status)
    if args.status:
        print(status(cfgs), end="")
        return 0
    check_planned(cfgs, lambda p: json.loads(p.read_text()), RESUMABLE)
    args.out = args.out or args.runs_root / "report"
    check_report_dir(args.out, cfgs, REPORT_FILES)
    announce_done(cfgs, "steps", _steps_done)
    runs = [Path(r) for r in execute(cfgs, run_one, args.jobs, args.ray)]
    missing, note = interrupted(cfgs, runs)  # a partial report says so in its own files too
    # a run kept past this comparison's budget (resumed further by hand and stopped before its end) has no
    # final score of its own budget yet: left out of the table, said, rather than the whole report refused
    unscored = [r for r in runs if final_of_another_step(r) is not None]
    scored = [r for r in runs if r not in unscored]
    if unscored:
        note += (f"Left out: {len(unscored)} run{'s' * (len(unscored) != 1)} resumed beyond this comparison's budget "
                 f"and stopped before their end ({', '.join(r.name for r in unscored)}): their final.json scores an "
                 "earlier step than they are configured for; resume them (dher offline --resume RUN) to score "
                 "them.\n\n")
    if note:
        print(note.strip())
    check_report_dir(args.out, cfgs, REPORT_FILES, trained=True)  # a comparison beside this one may have written there
    args.out.mkdir(parents=True, exist_ok=True)  # runs.json first: it says whose report the folder holds
    write_text(args.out / "runs.json", dumps({"command": {k: v for k, v in vars(args).items() if not callable(v)},
                                              "runs": [str(r) for r in runs], "interrupted": missing}, indent=2))
    text = table7(scored)
    write_report(args.out / "table7.md", note + text)
    print(text, end="")
    if "gc" in methods and any(m in methods for m in GOAL_METHODS if m != "gc"):
        for env in args.envs:
            if not figure6(scored, env, args.out / f"figure6_{env}.png"):
                print(f"no Figure 6 for {env}: it plots the medium, medium-replay and medium-expert subsets, "
                      "and none of them ran")
    print(f"wrote {args.out}")
    return 0
