"""Command line: ``dher train``, ``evaluate``, ``compare``, ``generate``, ``offline``.  Flags are
generated from the config dataclasses."""

from __future__ import annotations

import argparse
import json
import sys

from .config import PRESETS, TrainConfig, add_config_args, config_from_args
from .envs import GoalEnvError


def cmd_train(args: argparse.Namespace) -> int:
    from .train import Trainer

    if args.resume:
        overrides = {k: getattr(args, k) for k in ("epochs", "progress", "tensorboard") if getattr(args, k) is not None}
        trainer = Trainer.resume(args.resume, **overrides)
        print(f"resuming {trainer.run_dir} at epoch {trainer.epoch}/{trainer.cfg.epochs}", flush=True)
    else:
        trainer = Trainer(config_from_args(args))
        print(f"run directory: {trainer.run_dir}", flush=True)
    try:
        history = trainer.train()
    except KeyboardInterrupt:
        print(f"\ninterrupted; resume with: dher train --resume {trainer.run_dir}", file=sys.stderr)
        return 130
    finally:
        trainer.close()
    if history:
        last = history[-1]
        print(f"final test success rate {last['test_success']:.3f} after {last['epoch']} epochs "
              f"({last['env_steps']} env steps, {last['wall_s'] / 60:.1f} min); results in {trainer.run_dir}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from .train import Trainer

    trainer = Trainer.resume(args.run_dir, progress=False, tensorboard=False)
    if trainer.epoch == 0:
        print(f"{args.run_dir} has no finished epoch to evaluate", file=sys.stderr)
        return 1
    trainer.rng = __import__("numpy").random.default_rng(args.seed)
    succ, ret = trainer.evaluate(args.episodes)
    trainer.close()
    print(json.dumps({"run_dir": str(args.run_dir), "epoch": trainer.epoch, "episodes": args.episodes,
                      "success_rate": succ, "mean_return": ret}))
    return 0


def cmd_generate(args: argparse.Namespace) -> int:
    from .offline.generate import GenerateConfig, generate, point_dataset, rebuild

    cfg = config_from_args(args, GenerateConfig)
    if cfg.env == "point":
        path = point_dataset(f"{cfg.out_dir}/point/point-mixed.hdf5", seed=cfg.seed)
        print(json.dumps({"mixed": str(path)}))
        return 0
    if args.rebuild_from:
        paths = rebuild(cfg.env, args.rebuild_from, cfg.out_dir, cfg.dataset_steps, cfg.seed)
    else:
        paths = generate(cfg)
    print(json.dumps({k: str(v) for k, v in paths.items()}))
    return 0


def cmd_offline(args: argparse.Namespace) -> int:
    from .offline.train import OfflineConfig, OfflineTrainer

    if args.resume:
        overrides = {k: getattr(args, k) for k in ("steps", "progress") if getattr(args, k) is not None}
        trainer = OfflineTrainer.resume(args.resume, **overrides)
        print(f"resuming {trainer.run_dir} at step {trainer.step}/{trainer.cfg.steps}", flush=True)
    else:
        trainer = OfflineTrainer(config_from_args(args, OfflineConfig))
        print(f"run directory: {trainer.run_dir}", flush=True)
    try:
        trainer.train()
    except KeyboardInterrupt:
        print(f"\ninterrupted (the last checkpoint is at step {trainer.history[-1]['step'] if trainer.history else 0}); "
              f"resume with: dher offline --resume {trainer.run_dir}", file=sys.stderr)
        return 130
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="dher", description="Goal-conditioned RL with hindsight-bias corrections.")
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train an agent (flags override the preset and the paper defaults)")
    t.add_argument("--preset", choices=sorted(PRESETS), help="named settings: paper (default values), demo, point")
    t.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its last checkpoint")
    add_config_args(t, TrainConfig)
    t.set_defaults(func=cmd_train)
    e = sub.add_parser("evaluate", help="success rate of a trained run's last checkpoint")
    e.add_argument("run_dir")
    e.add_argument("--episodes", type=int, default=100)
    e.add_argument("--seed", type=int, default=12345, help="seed of the evaluation episodes")
    e.set_defaults(func=cmd_evaluate)
    from . import experiments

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
    add_config_args(off, OfflineConfig)
    off.set_defaults(func=cmd_offline)
    from .offline import experiments as off_exp

    oc = sub.add_parser("offline-compare", help="offline methods x datasets x seeds, then Table 7 and Figure 6")
    off_exp.add_args(oc)
    oc.set_defaults(func=off_exp.main)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (GoalEnvError, ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"dher: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
