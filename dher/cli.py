"""Command line: ``dher train``, ``evaluate``, ``compare``, ``generate``, ``offline``.  Flags are
generated from the config dataclasses."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import re
import sys
import time
from pathlib import Path

from .online.config import PRESETS, TrainConfig, add_config_args, config_from_args, flag
from .envs.goal import GoalEnvError, user_origin
from .core.fields import CLI_CALLER
from .core.guards import EXIT_DIVERGED, DivergedError


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error (``dher: error: ...``) instead of usage plus message, and no
    abbreviated flags (``--epoch`` is not ``--epochs``: a typo is an error, never a guess)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"dher: error: {message} (see '{self.prog} --help')\n")


#: A value that starts with '-' and is a number or a list of numbers (``-1``, ``-1,0``, ``-1e-3``, ``-inf,0``), never
#: a word: ``--run-dir --overwite`` stays an error (a mistyped flag), not a folder named ``--overwite``.
NEGATIVE = re.compile(r"-(inf|\d|\.\d)[\d.eE+-]*(,-?(inf|[\d.][\d.eE+-]*))*")


def _values_joined(parser: argparse.ArgumentParser, argv: list[str]) -> list[str]:
    """``--flag -1,0`` as ``--flag=-1,0`` for a flag of the subcommand that takes one value, when the
    value is a negative number or a list of numbers starting with one (:data:`NEGATIVE`): argparse
    reads such a value (a reward range ``MISS,HIT`` with a negative miss) as an unknown option and
    asks for the flag's argument."""
    sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
    own = sub.choices.get(argv[0]) if sub is not None and argv else None
    if own is None:
        return argv
    takes_one = {o for a in own._actions if type(a) is argparse._StoreAction and a.nargs is None
                 for o in a.option_strings}
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        nxt = argv[i + 1] if i + 1 < len(argv) else None
        if tok in takes_one and nxt and NEGATIVE.fullmatch(nxt):
            out.append(f"{tok}={nxt}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


def _parse(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """``parse_args``, with an unknown flag named against its own subcommand's flags: the closest
    one suggested and that subcommand's ``--help`` named."""
    import difflib

    args, extra = parser.parse_known_args(_values_joined(parser, argv))
    if not extra:
        return args
    sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
    own = sub.choices.get(args.command) if sub is not None else None
    own = own or parser
    flags = [o for a in own._actions for o in a.option_strings if o.startswith("--")]
    # a Stable-Baselines3 (or d3rlpy) keyword as a flag gets dher's way, as in Python (--device was
    # answered "did you mean --dh-reduce?")
    from .api import OFFLINE_KEYWORDS, SB3_KEYWORDS

    hints = OFFLINE_KEYWORDS if args.command in ("offline", "offline-compare") else SB3_KEYWORDS
    given = {x.split("=")[0]: x.split("=")[0][2:].replace("-", "_") for x in extra if x.startswith("--")}
    sb3 = [f"{flag(n)}: {_with_flag_words(hints[n])}" for n in dict.fromkeys(given.values()) if n in hints]
    close = [m for f, n in given.items() if n not in hints for m in difflib.get_close_matches(f, flags, n=1)]
    hint = f"; did you mean {', '.join(dict.fromkeys(close))}?" if close else ""
    if sb3:
        hint += f"; Stable-Baselines3's keywords in dher: {'; '.join(sb3)}"
    own.exit(2, f"dher: error: unrecognized arguments: {' '.join(extra)}{hint} (see '{own.prog} --help')\n")


def _with_flag_words(answer: str) -> str:
    """A keyword answer (``lr_actor= and lr_critic=``) in the command line's words (``--lr-actor
    and --lr-critic``)."""
    def said(m):
        return flag(m.group(1)) + (f" {m.group(3)}" if m.group(3) else "")

    return re.sub(r"\b([a-z][a-z0-9_]*)=('?)([\w.]*)\2", said, answer)


def _explicit(args: argparse.Namespace, cls: type) -> list[str]:
    import dataclasses

    return [f.name for f in dataclasses.fields(cls) if getattr(args, f.name, None) is not None]


def _refuse_on_resume(args: argparse.Namespace, cls: type, allowed: tuple[str, ...], what: str) -> dict:
    """Flags given with ``--resume``: the allowed ones as overrides; one with the value the run has
    (its config.json) changes nothing and is dropped, so the command that started a run resumes it
    with ``--resume`` added; any other is an error (a resumed run keeps its config, so such a flag
    would be silently ignored)."""
    from .core.lifecycle import same_value

    given = explicit = _explicit(args, cls)
    try:
        saved = json.loads((Path(args.resume) / "config.json").read_text())
    except (OSError, ValueError, TypeError):
        saved = None  # no readable config: the resume itself says what is wrong
    if isinstance(saved, dict):
        given = [k for k in given if k in allowed or not (k in saved and same_value(getattr(args, k), saved[k], k))]
    bad = [k for k in given if k not in allowed]
    preset = getattr(args, "preset", None)
    if preset:  # the run's own preset: every field the preset makes (its own over the defaults) not given as a
        # flag is the run's value, the run folder aside
        made = {f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}
        made.update(PRESETS.get(preset, {}))
        if not (isinstance(saved, dict) and all(k in allowed or k in explicit or k == "run_dir" or
                                                (k in saved and same_value(v, saved[k], k)) for k, v in made.items())):
            bad.insert(0, "preset")
    if bad:
        raise ValueError(f"--resume continues {what} with its own config; {', '.join(map(flag, bad))} cannot be "
                         f"changed (allowed with --resume: {', '.join(map(flag, allowed))})")
    return {k: getattr(args, k) for k in given}


class _Console:
    """What ``dher train`` and ``dher offline`` print around the API: the run directory first (or
    where a resumed run stands), the plan of an offline run, and a line per epoch when the
    progress bar is off (logs of background runs)."""

    def __init__(self, unit: str, run_dir=None):
        self.unit, self.run_dir, self.cfg = unit, run_dir, None

    def on_start(self, run_dir, cfg, at) -> None:
        self.run_dir, self.cfg = run_dir, cfg
        total = cfg.epochs if self.unit == "epoch" else cfg.steps
        if at and at >= total:  # nothing to do: said so, not "resuming"
            more = "--epochs N" if self.unit == "epoch" else "--steps N"
            print(f"{run_dir} is already finished ({at}/{total} {self.unit}s): pass {more} (above {total}) to train "
                  "it on", flush=True)
        elif at:
            print(f"resuming {run_dir} at {self.unit} {at}/{total}", flush=True)
        else:
            print(f"run directory: {run_dir}", flush=True)
        if self.unit == "step":
            print(f"plan: {cfg.plan()}", flush=True)  # what --steps means for this learner, before it starts

    def on_epoch(self, row: dict) -> None:
        if not self.cfg.progress:
            print(f"epoch {row['epoch']}/{self.cfg.epochs} test_success={row['test_success']:.3f} "
                  f"q_mean={row['q_mean']:.2f} epoch_s={row['epoch_s']:.1f}", flush=True)

    def interrupted(self, command: str) -> int:
        if self.run_dir:
            at = ""
            if self.unit == "step":  # the checkpoint says how far it got, behaviour cloning included
                at = f" ({_offline_checkpoint_note(Path(self.run_dir))})"
            print(f"\ninterrupted{at}; resume with: dher {command} --resume {self.run_dir}", file=sys.stderr)
        return 130


def _offline_checkpoint_note(run_dir: Path) -> str:
    """Where an interrupted offline run's checkpoint stands: its step, or the behaviour-cloning
    step when only the cloning was checkpointed (its log, which holds evaluations only, says 0 then)."""
    from .core.runio import CHECKPOINT, RunDirError, safe_load

    try:
        state = safe_load(run_dir / CHECKPOINT)
    except (FileNotFoundError, RunDirError):
        return "no checkpoint was written yet"
    step, bc = int(state.get("step", 0)), int(state.get("bc_step", 0))
    if not step and bc:
        return f"the last checkpoint is at behaviour-cloning step {bc}"
    return f"the last checkpoint is at step {step}"


def _lines_for_logs(args: argparse.Namespace) -> None:
    """Output to a file (``dher train ... > log 2>&1``, a cluster's job log): a line per epoch on
    stdout instead of the progress bar, whose redraws wrote one 6 kB line of carriage returns and
    no epoch's result.  ``--progress true`` keeps the bar."""
    if getattr(args, "progress", None) is None and not (sys.stderr.isatty() and sys.stdout.isatty()):
        args.progress = False


def _resume_changes(args: argparse.Namespace, cls: type, resumable: tuple[str, ...]) -> dict:
    if args.overwrite:
        raise ValueError("--resume and --overwrite exclude each other")
    return _refuse_on_resume(args, cls, resumable, "the run")


def cmd_train(args: argparse.Namespace) -> int:
    """``dher train``: :func:`dher.learn` (or :func:`dher.resume`) with the flags as its config."""
    from . import api
    from .online.train import RESUMABLE

    _lines_for_logs(args)
    console = _Console("epoch", args.resume)
    try:
        if args.resume:
            # with --resume, --env-module names the module the run's config names (dher imports no
            # module a folder names unless you name it too) or one that registers its env id; it
            # changes nothing in the config
            named, args.env_module = args.env_module, None
            result = api.resume(args.resume, on_epoch=console.on_epoch, on_start=console.on_start,
                                env_module=named or (), **_resume_changes(args, TrainConfig, RESUMABLE))
        else:
            cfg = config_from_args(args, TrainConfig)
            import warnings

            for line in cfg.idle_fields(_explicit(args, TrainConfig)):
                warnings.warn(_with_flags(line), UserWarning)
            config = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("env_id", "run_dir", "progress")}
            result = api.learn(cfg.env_id, run_dir=cfg.run_dir, overwrite=args.overwrite, progress=cfg.progress,
                               on_epoch=console.on_epoch, on_start=console.on_start, **config)
    except KeyboardInterrupt:
        return console.interrupted("train")
    if result.history:
        last = result.history[-1]
        succ = last["test_success"]
        succ = f"{succ:.3f}" if succ == succ else "missing (the env reports no success; see --success-key)"
        print(f"final test success rate {succ} after {last['epoch']} epoch{'s' * (last['epoch'] != 1)} "
              f"({last['env_steps']} env steps, {last['wall_s'] / 60:.1f} min); results in {result.run_dir}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from .api import evaluate
    from .core.runio import dumps

    print(dumps(evaluate(args.run_dir, args.episodes, args.seed, env_module=args.env_module or ())))
    return 0


def cmd_generate(args: argparse.Namespace) -> int:
    from .offline.generate import GenerateConfig, generate, point_dataset, rebuild

    if getattr(args, "env", None) == "point":  # what does not apply to it, before the flags' own checks
        if args.rebuild_from:
            raise ValueError("--rebuild-from rebuilds a MuJoCo env's datasets from its policies; the point dataset "
                             "is generated directly (leave --rebuild-from out)")
        unused = [k for k in _explicit(args, GenerateConfig) if k not in ("env", "out_dir", "seed", "format")]
        if unused:
            raise ValueError(f"--env point makes its one dataset directly (200 episodes, no SAC): "
                             f"{', '.join(map(flag, unused))} do{'es' if len(unused) == 1 else ''} not apply to it")
    cfg = config_from_args(args, GenerateConfig)
    if cfg.env == "point":  # a Minari folder keeps the env's goal dicts whole (a D4RL file holds them flat)
        from .offline.generate import point_goal_dataset

        from .offline.generate import _folder_held

        target = Path(f"{cfg.out_dir}/point/point-mixed" + ("" if cfg.format == "minari" else ".hdf5"))
        with _folder_held(target.parent):  # a second generation into it is refused, as for the MuJoCo envs
            if target.exists() and not args.overwrite:
                raise ValueError(f"{target} exists: pass --overwrite to replace it, or another --out-dir")
            path = (point_goal_dataset(target, seed=cfg.seed, overwrite=True) if cfg.format == "minari"
                    else point_dataset(target, seed=cfg.seed, overwrite=True))
        print(json.dumps({"mixed": str(path)}))
        return 0
    if args.rebuild_from:
        try:
            paths = rebuild(cfg.env, args.rebuild_from, cfg.out_dir, cfg.dataset_steps, cfg.seed, fmt=cfg.format,
                            overwrite=args.overwrite)
        except KeyboardInterrupt:  # the datasets rolled so far stay, and the same command refuses them
            print(f"\ndher: interrupted; {_rebuild_kept(cfg.env, cfg.out_dir, cfg.format)}", file=sys.stderr)
            return 130
    else:
        started = time.time()
        try:
            paths = generate(cfg, overwrite=args.overwrite)
        except KeyboardInterrupt:
            kept = _generation_kept(Path(cfg.out_dir) / cfg.env, args.overwrite, started)
            print(f"\ndher: interrupted; {kept}", file=sys.stderr)
            return 130
    print(json.dumps({k: str(v) for k, v in paths.items()}))
    return 0


def _with_flags(line: str) -> str:
    """An idle-field sentence (``dh_sigma does nothing ... (this run: correction her)``) said with
    the command line's flags (``--dh-sigma ... (this run: --correction her)``)."""
    name, rest = line.split(" ", 1)
    return f"{flag(name)} " + re.sub(r"\(this run: (\w+) ", lambda m: f"(this run: {flag(m.group(1))} ", rest)


def _rebuild_kept(env: str, out_dir: str, fmt: str) -> str:
    """What an interrupted ``dher generate --rebuild-from`` left: the datasets it had written whole."""
    from .offline.generate import dataset_targets

    there = [p for p in dataset_targets(env, out_dir, fmt) if p.exists()]
    if not there:
        return "no dataset was written: the same command again rolls them"
    return (f"{len(there)} of the 5 datasets are in {there[0].parent} ({', '.join(p.name for p in there)}): the same "
            "command with --overwrite rolls all five again (without it, datasets already there are refused)")


def _generation_kept(out: Path, overwrite: bool = False, started: float | None = None) -> str:
    """What an interrupted ``dher generate`` (begun at ``started``) left in ``out`` and how to go on
    from it.  The checkpoint is read first: a generation started with ``--overwrite`` has the earlier
    generation's ``policies.pt`` beside it until its own SAC run ends."""
    from .offline.generate import CHECKPOINT

    if (out / CHECKPOINT).exists():
        same = "the same command without --overwrite" if overwrite else "the same command again"
        return (f"{same} resumes the SAC run from its last checkpoint ({out / CHECKPOINT}); "
                "--overwrite starts afresh")
    policies = out / "policies.pt"
    if policies.exists() and (not overwrite or started is None or policies.stat().st_mtime >= started):
        return (f"the SAC run is done ({out / 'policies.pt'}): roll its datasets with --rebuild-from {out} "
                "--out-dir ANOTHER (or --overwrite to generate afresh)")
    return "no checkpoint was written yet (one every --checkpoint-every steps): the same command again starts afresh"


def cmd_offline(args: argparse.Namespace) -> int:
    """``dher offline``: :func:`dher.learn_offline` (or :func:`dher.resume_offline`) with the flags."""
    from . import api
    from .offline.train import RESUMABLE, OfflineConfig

    if args.resume_env_module and not args.resume:
        raise ValueError("--env-module goes with --resume; a new offline run names its env's module in "
                         "--env-id MODULE:ID")
    _lines_for_logs(args)
    console = _Console("step", args.resume)
    try:
        if args.resume:
            api.resume_offline(args.resume, log=print, on_start=console.on_start,
                               env_module=args.resume_env_module or (),
                               **_resume_changes(args, OfflineConfig, RESUMABLE))
        else:
            if getattr(args, "dataset", None):  # a missing dataset is said before the other settings
                from .offline.datasets import locate

                locate(args.dataset)
            cfg = config_from_args(args, OfflineConfig)
            import warnings

            for line in cfg.idle_fields(_explicit(args, OfflineConfig)):
                warnings.warn(_with_flags(line), UserWarning)
            config = {k: v for k, v in dataclasses.asdict(cfg).items()
                      if k not in ("dataset", "algo", "run_dir", "progress")}
            api.learn_offline(cfg.dataset, cfg.algo, run_dir=cfg.run_dir, overwrite=args.overwrite,
                              progress=cfg.progress, log=print, on_start=console.on_start, **config)
    except KeyboardInterrupt:
        return console.interrupted("offline")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="dher", description="Goal-conditioned RL with hindsight-bias corrections.")
    from . import __version__

    p.add_argument("--version", "-V", action="version", version=f"dher {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train an agent (flags override the preset and the paper defaults)")
    t.add_argument("--preset", choices=sorted(PRESETS),
                   help="named settings: " + ", ".join(sorted(PRESETS)) + " (paper: the default values)")
    t.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its last checkpoint")
    t.add_argument("--overwrite", action="store_true", help="replace the run already in --run-dir (default: refuse)")
    add_config_args(t, TrainConfig)
    t.set_defaults(func=cmd_train)
    e = sub.add_parser("evaluate", help="success rate of a trained run's last checkpoint (of a run training "
                       "elsewhere: from a copy of it)")
    e.add_argument("run_dir", help="a run folder (online or offline)")
    e.add_argument("--episodes", type=int, default=100, help="evaluation episodes (default 100)")
    e.add_argument("--seed", type=int, default=12345, help="seed of the evaluation episodes (default 12345)")
    e.add_argument("--env-module", action="append", metavar="MODULE",
                   help="import this env module: the one the run's config names (a folder's config can name code: "
                        "dher imports none you do not name), or the one that registers the run's env id; repeat "
                        "for two")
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
    gen.add_argument("--overwrite", action="store_true",
                     help="replace a generation or datasets already in OUT_DIR/<env>/ (default: refuse)")
    gen.set_defaults(func=cmd_generate)
    from .offline.train import OfflineConfig

    off = sub.add_parser("offline", help="train an offline learner (bc, brac, bcq, bear; offline DH) on a dataset")
    off.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its last checkpoint")
    off.add_argument("--overwrite", action="store_true", help="replace the run already in --run-dir (default: refuse)")
    off.add_argument("--env-module", action="append", metavar="MODULE", dest="resume_env_module",
                     help="with --resume: import this env module, the one of the MODULE:ID env id the run's config "
                          "names (a folder's config can name code: dher imports none you do not name)")
    add_config_args(off, OfflineConfig)
    off.set_defaults(func=cmd_offline)
    from .compare import offline as off_exp

    oc = sub.add_parser("offline-compare", help="offline methods x datasets x seeds, then Table 7 and Figure 6")
    off_exp.add_args(oc)
    oc.set_defaults(func=off_exp.main)
    pl = sub.add_parser("plots", help="tables and figures of runs (dher plots --help)",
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


#: What an interrupted command leaves, said after "interrupted".
INTERRUPTED = {
    "compare": "; the same command again resumes the unfinished runs from their last checkpoints",
    "offline-compare": "; the same command again resumes the unfinished runs from their last checkpoints",
    "generate": "; nothing was kept: the same command again starts afresh",  # a SAC run says its own (cmd_generate)
    "evaluate": "; nothing was recorded",
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["plots"]:  # its own parser, flags and --help (argparse cannot forward "--help")
        return cmd_plots(argparse.Namespace(plots_args=argv[1:]))
    args = _parse(build_parser(), argv)
    caller = CLI_CALLER.set(True)  # the API's config errors name flags here
    try:
        with _one_line_warnings():
            return args.func(args)
    except DivergedError as exc:
        print(f"dher: {exc}", file=sys.stderr)
        return EXIT_DIVERGED
    except KeyboardInterrupt:  # Ctrl-C: one line saying what is kept, not a traceback (train and offline say theirs)
        print(f"\ndher: interrupted{INTERRUPTED.get(args.command, '')}", file=sys.stderr)
        return 130
    except (GoalEnvError, ValueError, FileNotFoundError, FileExistsError) as exc:  # with where, when a user's
        print(f"dher: error: {_one_line(exc)}{user_origin(exc)}", file=sys.stderr)  # own code raised it
        return 2
    except OSError as exc:  # a read-only folder, a full disk, a path through a file
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"dher: error: {where}{exc.strerror or _one_line(exc)}", file=sys.stderr)
        return 2
    finally:
        CLI_CALLER.reset(caller)


@contextlib.contextmanager
def _one_line_warnings():
    """dher's own warnings as one ``dher: warning: ...`` line on stderr (Python's format adds the
    source line and the file, which mean nothing to a command-line user); other packages' as usual."""
    import warnings

    package = str(Path(__file__).resolve().parent)
    shown = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if str(Path(filename).resolve()).startswith(package):
            print(f"dher: warning: {_one_line(message) if isinstance(message, BaseException) else message}",
                  file=sys.stderr, flush=True)
        else:
            shown(message, category, filename, lineno, file, line)

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = shown


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror and exc.filename:
        return f"{exc.filename}: {exc.strerror}"  # the system's words, not Python's "[Errno 2] ..."
    return " ".join(str(exc).split()) or type(exc).__name__


if __name__ == "__main__":
    sys.exit(main())
