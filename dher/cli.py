"""Command line: ``dher train``, ``evaluate``, ``compare``, ``generate``, ``offline``.  Flags are
generated from the config dataclasses."""

from __future__ import annotations

import argparse
import json
import sys

from .online.config import PRESETS, TrainConfig, add_config_args, config_from_args, flag
from .envs.goal import GoalEnvError
from .core.guards import EXIT_DIVERGED, DivergedError


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error (``dher: error: ...``) instead of usage plus message."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"dher: error: {message} (see '{self.prog} --help')\n")


def _explicit(args: argparse.Namespace, cls: type) -> list[str]:
    import dataclasses

    return [f.name for f in dataclasses.fields(cls) if getattr(args, f.name, None) is not None]


def _refuse_on_resume(args: argparse.Namespace, cls: type, allowed: tuple[str, ...], what: str) -> dict:
    """Flags given with ``--resume``: the allowed ones as overrides; any other is an error (a
    resumed run keeps its config, so such a flag would be silently ignored)."""
    given = _explicit(args, cls)
    bad = [k for k in given if k not in allowed]
    if getattr(args, "preset", None):
        bad.insert(0, "preset")
    if bad:
        raise ValueError(f"--resume continues {what} with its own config; {', '.join(map(flag, bad))} cannot be "
                         f"changed (allowed with --resume: {', '.join(map(flag, allowed))})")
    return {k: getattr(args, k) for k in given}


def _start(args: argparse.Namespace, trainer_cls, cfg_cls, resumable: tuple[str, ...]):
    """A trainer for ``args``: resumed from ``--resume`` (with only the resumable flags) or new."""
    if args.resume:
        if args.overwrite:
            raise ValueError("--resume and --overwrite exclude each other")
        trainer = trainer_cls.resume(args.resume, **_refuse_on_resume(args, cfg_cls, resumable, "the run"))
        at = (f"epoch {trainer.epoch}/{trainer.cfg.epochs}" if hasattr(trainer, "epoch")
              else f"step {trainer.step}/{trainer.cfg.steps}")
        print(f"resuming {trainer.run_dir} at {at}", flush=True)
    else:
        trainer = trainer_cls(config_from_args(args, cfg_cls), overwrite=args.overwrite)
        print(f"run directory: {trainer.run_dir}", flush=True)
    return trainer


def _epoch_line(epochs: int):
    """The line per epoch ``dher train --progress false`` prints (logs of background runs)."""
    def line(row: dict) -> None:
        print(f"epoch {row['epoch']}/{epochs} test_success={row['test_success']:.3f} q_mean={row['q_mean']:.2f} "
              f"epoch_s={row['epoch_s']:.1f}", flush=True)
    return line


def cmd_train(args: argparse.Namespace) -> int:
    from .online.train import RESUMABLE, Trainer

    trainer = _start(args, Trainer, TrainConfig, RESUMABLE)
    try:
        history = trainer.train(on_epoch=None if trainer.cfg.progress else _epoch_line(trainer.cfg.epochs))
    except KeyboardInterrupt:
        print(f"\ninterrupted; resume with: dher train --resume {trainer.run_dir}", file=sys.stderr)
        return 130
    finally:
        trainer.close()
    if history:
        last = history[-1]
        succ = last["test_success"]
        succ = f"{succ:.3f}" if succ == succ else "missing (the env reports no success; see --success-key)"
        print(f"final test success rate {succ} after {last['epoch']} epochs "
              f"({last['env_steps']} env steps, {last['wall_s'] / 60:.1f} min); results in {trainer.run_dir}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from .api import evaluate
    from .core.runio import dumps

    print(dumps(evaluate(args.run_dir, args.episodes, args.seed)))
    return 0


def cmd_generate(args: argparse.Namespace) -> int:
    from .offline.generate import GenerateConfig, generate, point_dataset, rebuild

    cfg = config_from_args(args, GenerateConfig)
    if cfg.env == "point" and args.rebuild_from:
        raise ValueError("--rebuild-from rebuilds a MuJoCo env's datasets from its policies; the point dataset "
                         "is generated directly (leave --rebuild-from out)")
    if cfg.env == "point":  # a Minari folder keeps the env's goal dicts whole (a D4RL file holds them flat)
        from .offline.generate import point_goal_dataset

        path = (point_goal_dataset(f"{cfg.out_dir}/point/point-mixed", seed=cfg.seed) if cfg.format == "minari"
                else point_dataset(f"{cfg.out_dir}/point/point-mixed.hdf5", seed=cfg.seed))
        print(json.dumps({"mixed": str(path)}))
        return 0
    if args.rebuild_from:
        paths = rebuild(cfg.env, args.rebuild_from, cfg.out_dir, cfg.dataset_steps, cfg.seed, fmt=cfg.format)
    else:
        paths = generate(cfg)
    print(json.dumps({k: str(v) for k, v in paths.items()}))
    return 0


def cmd_offline(args: argparse.Namespace) -> int:
    from .offline.train import RESUMABLE, OfflineConfig, OfflineTrainer

    trainer = _start(args, OfflineTrainer, OfflineConfig, RESUMABLE)
    print(f"plan: {trainer.cfg.plan()}", flush=True)  # what --steps means for this learner, before it starts
    try:
        trainer.train()
    except KeyboardInterrupt:
        print(f"\ninterrupted (the last checkpoint is at step {trainer.history[-1]['step'] if trainer.history else 0}); "
              f"resume with: dher offline --resume {trainer.run_dir}", file=sys.stderr)
        return 130
    finally:
        trainer.close()
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="dher", description="Goal-conditioned RL with hindsight-bias corrections.")
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train an agent (flags override the preset and the paper defaults)")
    t.add_argument("--preset", choices=sorted(PRESETS), help="named settings: paper (default values), demo, point")
    t.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its last checkpoint")
    t.add_argument("--overwrite", action="store_true", help="replace the run already in --run-dir (default: refuse)")
    add_config_args(t, TrainConfig)
    t.set_defaults(func=cmd_train)
    e = sub.add_parser("evaluate", help="success rate of a trained run's last checkpoint")
    e.add_argument("run_dir")
    e.add_argument("--episodes", type=int, default=100)
    e.add_argument("--seed", type=int, default=12345, help="seed of the evaluation episodes")
    e.set_defaults(func=cmd_evaluate)
    from .compare import online as experiments

    cmp_ = sub.add_parser("compare", help="variants x seeds on one env (local pool or Ray), then table and curves")
    experiments.add_args(cmp_)
    cmp_.set_defaults(func=experiments.main)
    from .offline.generate import GenerateConfig

    gen = sub.add_parser("generate", help="generate D4RL-style datasets by the D4RL recipe (not D4RL's files)")
    add_config_args(gen, GenerateConfig)
    gen.add_argument("--rebuild-from", metavar="DIR",
                     help="roll the datasets from a generation's policies.pt and replay_actions.npz (no SAC)")
    gen.set_defaults(func=cmd_generate)
    from .offline.train import OfflineConfig

    off = sub.add_parser("offline", help="train an offline learner (bc, brac, bcq, bear; offline DH) on a dataset")
    off.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its last checkpoint")
    off.add_argument("--overwrite", action="store_true", help="replace the run already in --run-dir (default: refuse)")
    add_config_args(off, OfflineConfig)
    off.set_defaults(func=cmd_offline)
    from .compare import offline as off_exp

    oc = sub.add_parser("offline-compare", help="offline methods x datasets x seeds, then Table 7 and Figure 6")
    off_exp.add_args(oc)
    oc.set_defaults(func=off_exp.main)
    pl = sub.add_parser("plots", help="tables and figures of online runs (python -m dher.plots: its --help)",
                        add_help=False)
    pl.add_argument("plots_args", nargs=argparse.REMAINDER)
    pl.set_defaults(func=cmd_plots)
    return p


def cmd_plots(args: argparse.Namespace) -> int:
    from .plots import main as plots_main

    try:
        plots_main(args.plots_args)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["plots"]:  # its own parser, flags and --help (argparse cannot forward "--help")
        return cmd_plots(argparse.Namespace(plots_args=argv[1:]))
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except DivergedError as exc:
        print(f"dher: {exc}", file=sys.stderr)
        return EXIT_DIVERGED
    except (GoalEnvError, ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"dher: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:  # a read-only folder, a full disk, a path through a file
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"dher: error: {where}{exc.strerror or _one_line(exc)}", file=sys.stderr)
        return 2


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


if __name__ == "__main__":
    sys.exit(main())
