"""Many runs at once, online or offline: each run trained or resumed in its own process, through
a local process pool (``--jobs``) or Ray tasks (``--ray``), and the flags every comparison shares.
Both ``dher compare`` and ``dher offline-compare`` stand on this module; it knows neither."""

from __future__ import annotations

import argparse
import dataclasses
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Callable

from ..core.fields import field_parser


def run_or_resume(cfg_dict: dict, trainer_cls, cfg_cls, budget: str, finished, progress: Callable | None = None) -> str:
    """Train (or resume) one run of a comparison, online or offline; returns its directory.

    A run with a checkpoint is resumed with its budget field (``epochs`` / ``steps``) from
    ``cfg_dict``; one without (new, or killed before its first checkpoint: nothing learnt to keep)
    starts afresh, unless it holds a log (restored without its checkpoint), which is kept as it is and
    tabulated from; a diverged run is left as it is (resuming would diverge at the same place
    again) and its ``diverged.json`` makes the tables print it as diverged; a run that has gone past
    the budget (resumed further by hand) is kept as it is, as the comparison's "done" count says
    (``progress``: the run's logged budget, as :func:`announce_done` reads it)."""
    import contextlib
    import io
    import sys

    from ..core import guards
    from ..core.runio import CHECKPOINT

    run_dir = Path(cfg_dict["run_dir"])
    if guards.diverged(run_dir):
        return str(run_dir)
    if not (run_dir / CHECKPOINT).exists() and (run_dir / "progress.csv").exists():
        # a log without its checkpoint (a log restored from a commit; a run writes its checkpoint
        # before each row): it cannot resume, and training afresh would replace the log it keeps
        print(f"dher: kept {run_dir} as it is: its log has no checkpoint to resume from (remove the folder to train "
              "it afresh)", file=sys.stderr, flush=True)
        return str(run_dir)
    done = (progress or _rows_done)(cfg_dict, budget)[0]
    if (run_dir / CHECKPOINT).exists() and done > cfg_dict[budget]:  # resuming to fewer would be refused
        print(f"dher: kept {run_dir} as it is: it has done {done} {budget}, more than this comparison's "
              f"{cfg_dict[budget]}", file=sys.stderr, flush=True)
        return str(run_dir)
    if (run_dir / CHECKPOINT).exists():
        # an online run's env modules are the comparison's own (its command names them): trusted
        from ..envs.goal import env_modules

        # an offline config has no env_module field: the module of its MODULE:ID env id is named the same way
        named = {"env_modules": env_modules(cfg_dict.get("env_module"), cfg_dict.get("env_id") or "")}
        if "dataset" in cfg_dict and cfg_dict.get("env_id"):  # offline: the env id and dataset the comparison's
            named["env_named"] = (cfg_dict["env_id"], cfg_dict["dataset"])  # command set, as a new run's --env-id
        trainer = trainer_cls.resume(run_dir, **{budget: cfg_dict[budget]}, progress=False, **named)
    else:
        trainer = trainer_cls(cfg_cls(**cfg_dict), run_dir, overwrite=True)
    shown = sys.stdout  # the comparison's own output, not the trainer's (redirected below)

    def say(msg: str) -> None:  # a line per epoch (evaluation), named by its run: two runs at once interleave
        for line in str(msg).splitlines():
            print(f"[{run_dir.name}] {line}", file=shown, flush=True)

    try:
        if not finished(trainer):
            at = getattr(trainer, "epoch", None) if budget == "epochs" else getattr(trainer, "step", None)
            say(f"resuming at {budget[:-1]} {at}/{cfg_dict[budget]}" if at else f"starting ({cfg_dict[budget]} {budget})")
            with contextlib.redirect_stdout(io.StringIO()):  # the trainer's own prints; its progress comes by say
                if budget == "epochs":
                    trainer.train(on_epoch=lambda row: say(
                        f"epoch {row['epoch']}/{cfg_dict[budget]} test_success={row['test_success']:.3f} "
                        f"q_mean={row['q_mean']:.2f} epoch_s={row['epoch_s']:.1f}"))
                else:
                    trainer.train(log=say)
    except guards.DivergedError:
        pass
    finally:
        trainer.close()
    return str(run_dir)


# a driver's first connection to a head, in a process of its own: Ray retries a port that answers
# but is no Ray head (the dashboard's 8265, say) without end, so it is tried where it can be stopped
RAY_PROBE = ("import sys, ray\n"
             "ray.init(address=sys.argv[1], log_to_driver=False, logging_level='ERROR')\n"
             "ray.shutdown()\n")
RAY_CONNECT_TIMEOUT = 60.0  # seconds the probe may take: a head that answers joins within a few


def _probe_head(address: str, timeout: float = RAY_CONNECT_TIMEOUT, code: str = RAY_PROBE) -> None:
    """Join the head at ``address`` once in a child process (``code``, given the address) and
    leave; one ValueError naming ``--ray`` if that fails or does not end within ``timeout`` s."""
    import subprocess
    import sys

    try:
        done = subprocess.run([sys.executable, "-c", code, address], capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        raise ValueError(f"--ray {address}: something answers there, but no Ray head let a driver join within "
                         f"{timeout:g} s; is it the head's address (`ray start --head` prints it; the GCS port "
                         "is 6379 by default, Ray Client's ray://HOST:10001)?") from None
    if done.returncode:
        lines = [ln.strip() for ln in done.stderr.splitlines() if ln.strip()]
        raise ValueError(f"--ray {address}: Ray could not connect ({lines[-1] if lines else done.returncode})")


def _ray_init(ray, address: str, timeout: float = 10.0, probe: Callable[[str], None] | None = None) -> None:
    """Start (``local``) or join (``auto``: the cluster on this machine; ``HOST:PORT`` or
    ``ray://HOST:PORT``: its head) a Ray cluster, or one ValueError saying what to do: a head
    that does not answer within ``timeout`` seconds is refused before Ray, which would retry
    it without end, and so is one that answers but lets no driver join (``probe``)."""
    import socket

    if address not in ("local", "auto"):
        host, _, port = address.removeprefix("ray://").rpartition(":")
        if not host or not port.isdigit():
            raise ValueError(f"--ray {address}: give 'local', 'auto' or the head's HOST:PORT (ray://HOST:PORT for "
                             "Ray Client)")
        try:
            socket.create_connection((host, int(port)), timeout=timeout).close()
        except OSError as exc:
            raise ValueError(f"--ray {address}: nothing answers there ({exc.strerror or exc}); is the cluster's head "
                             "running (`ray start --head` prints its address)?") from None
        (probe or _probe_head)(address)
    try:
        # the runs' lines (``[run] epoch k/n ...``, :func:`run_or_resume`) are forwarded to this driver,
        # prefixed by Ray with the task and its pid, from a thread of Ray's (a run's last line can come
        # after its ``finished`` line)
        ray.init(address=None if address == "local" else address, ignore_reinit_error=True, log_to_driver=True)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if address == "auto":
            raise ValueError("--ray auto: no running Ray cluster on this machine (start one with `ray start --head`, "
                             "or use --ray local for one of this command's own)") from None
        raise ValueError(f"--ray {address}: Ray could not connect ({first})") from None


def announce_done(cfgs: list[dict], budget: str, progress: Callable | None = None, log=print) -> None:
    """Say how many planned runs are done already (they are kept as they are, and only tabulated)."""
    done = sum(1 for c in cfgs if (progress or _rows_done)(c, budget)[1])
    if done:
        log(f"{done} of {len(cfgs)} runs are done already and kept as they are; "
            f"{'nothing to train' if done == len(cfgs) else f'training the other {len(cfgs) - done}'}")


def execute(cfgs: list[dict], fn, jobs: int = 2, ray_address: str | None = None, log=print) -> list[str]:
    """Run ``fn(cfg) -> run_dir`` (a module-level function: it goes to other processes, e.g.
    :func:`dher.compare.online.run_one`) on every config, ``jobs`` local processes at a time or one
    Ray task each; returns the run directories."""
    check_jobs(jobs)
    if ray_address:
        import os

        # Ray folds lines that differ in their numbers alone into "[repeated Nx]": each run's epoch line
        # would be dropped for the first run's (a user's own setting is kept)
        os.environ.setdefault("RAY_DEDUP_LOGS", "0")
        import sys

        if not sys.stdout.isatty():  # a log file: the forwarded lines' prefix without colour codes
            os.environ.setdefault("RAY_COLOR_PREFIX", "0")
        try:
            import ray
        except ImportError as exc:
            raise ValueError("--ray needs Ray, which is not installed: pip install 'ray==2.61.0' "
                             "(or pip install 'dher[cluster]')") from exc

        _ray_init(ray, ray_address)
        task = ray.remote(num_cpus=1)(fn)
        # one CPU per task: a run that left its threads to dher gets one; its folder as an absolute path
        # (a task on another node starts in another folder; the runs root must be at one path on all)
        refs = {task.remote({**c, "run_dir": str(Path(c["run_dir"]).absolute()),
                             "torch_threads": c.get("torch_threads") or 1}): c["run_dir"] for c in cfgs}
        done, missing = [], []
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            ray.get(ready)  # a task's error is raised here
            done.append(refs[ready[0]])
            log(f"finished {len(done)}/{len(cfgs)}: {done[-1]}")
            if not (Path(done[-1]) / "config.json").exists():  # every run writes it first
                missing.append(done[-1])
        if missing:  # trained on a node whose runs root this machine does not see: no table could read them
            raise ValueError(f"--ray: {len(missing)} of {len(cfgs)} runs ended but their folders are not on this "
                             f"machine ({missing[0]}{', ...' if len(missing) > 1 else ''}): put the runs root "
                             "(--runs-root) on a filesystem every node shares, at the same path")
        return sorted(done)
    import os

    from ..core.runio import BUSY_ENV, JOBS_ENV, busy_cores

    # the workers' auto threads: (usable cores - busy ones) // jobs, with the busy cores measured
    # before this pool's runs load them (a value the user set is kept)
    saved = {k: os.environ.get(k) for k in (JOBS_ENV, BUSY_ENV)}
    os.environ[JOBS_ENV] = str(jobs)
    os.environ[BUSY_ENV] = saved[BUSY_ENV] or str(busy_cores())
    before = _end_runs_on_sigterm()
    try:
        done: dict[int, str] = {}
        # each run in a process of its own, jobs at a time: a run whose process is killed is reported
        # interrupted and the others go on (one shared process pool would break and stop them all)
        with ThreadPoolExecutor(max_workers=jobs) as slots:
            futures = {slots.submit(_in_own_process, fn, c): i for i, c in enumerate(cfgs)}
            try:
                for fut in as_completed(futures):
                    i = futures[fut]
                    try:
                        done[i] = fut.result()
                    except BrokenProcessPool:
                        log(f"interrupted: {cfgs[i]['run_dir']} (its process was killed); run the same command "
                            "again to resume it")
                        continue
                    log(f"finished {len(done)}/{len(cfgs)}: {done[i]}")
            except KeyboardInterrupt:  # Ctrl-C (to this process alone, or to its group): no run trains on
                slots.shutdown(wait=False, cancel_futures=True)  # orphaned, and none starts after it
                import time

                deadline = time.monotonic() + 30
                try:
                    while not all(f.done() for f in futures) and time.monotonic() < deadline:
                        _end_children()  # again: a slot may have started its next run as the first ones ended
                        time.sleep(0.05)
                except KeyboardInterrupt:  # a second Ctrl-C while they stop: stopped once more, then out
                    _end_children()
                raise
    finally:
        if before is not None:
            import signal

            signal.signal(signal.SIGTERM, before)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return [done[i] for i in sorted(done)]


def interrupted(cfgs: list[dict], runs: list[Path]) -> tuple[list[str], str]:
    """The planned runs that did not finish (their processes were killed), and the note a report
    then opens with (empty when all finished), so that a table read later never passes for whole."""
    missing = [c["run_dir"] for c in cfgs if Path(c["run_dir"]) not in runs]
    if not missing:
        return missing, ""
    return missing, (f"Partial: {len(missing)} of {len(cfgs)} runs were interrupted "
                     f"({', '.join(Path(m).name for m in missing)}); this table has the finished ones. "
                     "Run the same command again to finish them.\n\n")


def _end_runs_on_sigterm():
    """While the pool runs: a SIGTERM to this process (a scheduler's, a ``kill``) ends its runs'
    processes too, which would otherwise train on, orphaned, holding their run folders' locks (a
    kill at any moment loses nothing of a run: it resumes from its last checkpoint).  Returns the
    handler it replaced (None off the main thread, where no handler can be set)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def end(signum, frame):
        _end_children()
        raise SystemExit(128 + signum)

    return signal.signal(signal.SIGTERM, end)


def _end_children() -> None:
    """Stop this process's runs (each in a process of its own); they resume from their last checkpoints."""
    import multiprocessing

    for child in multiprocessing.active_children():
        child.terminate()


def _in_own_process(fn, cfg: dict) -> str:
    with ProcessPoolExecutor(max_workers=1) as one:
        return one.submit(fn, cfg).result()


def check_planned(cfgs: list[dict], load_config, keep: tuple[str, ...]) -> None:
    """Refuse a comparison whose planned run would resume a run folder that was started with other
    settings (a changed ``--set``): it would go on with the old ones.  ``load_config(path)`` reads
    a run's ``config.json`` as a dict; fields in ``keep`` may differ (the budget, progress, ...)."""
    for c in cfgs:
        shown = planned_mismatch(c, load_config, keep)
        if shown:
            raise ValueError(f"{c['run_dir']} was started with {shown}: resuming it would go on with those; rerun "
                             "with the settings it was started with, or give another --runs-root")


def planned_mismatch(c: dict, load_config, keep: tuple[str, ...]) -> str | None:
    """How the run folder of planned run ``c`` was started otherwise (``n_cycles=2 (this command:
    50), ... and 3 more``), or None when it was not started or matches (see :func:`check_planned`)."""
    path = Path(c["run_dir"]) / "config.json"
    return config_mismatch(c, load_config(path), keep) if path.exists() else None


def _same(key: str, a, b) -> bool:
    """Two stored values of a config field are one setting: equal, or for ``dataset`` two spellings
    (relative, absolute) of one file or folder."""
    if a == b:
        return True
    if key == "dataset" and isinstance(a, str) and isinstance(b, str) and Path(a).exists() and Path(b).exists():
        import os

        return os.path.samefile(a, b)
    return False


def config_mismatch(c: dict, old: dict, keep: tuple[str, ...]) -> str | None:
    """How the config ``old`` differs from the planned ``c`` (fields in ``keep`` and the run folder
    aside), as :func:`planned_mismatch` shows it, or None."""
    diff = [k for k in c if k not in keep and k != "run_dir" and not _same(k, old.get(k, c[k]), c[k])]
    if not diff:
        return None
    more = f" and {len(diff) - 3} more" if len(diff) > 3 else ""
    return ", ".join(f"{k}={old[k]!r} (this command: {c[k]!r})" for k in diff[:3]) + more


def check_presets(overrides: dict, presets: dict[str, dict], chosen: list[str], kind: str) -> None:
    """Refuse a ``--set`` field that a chosen variant (``kind``: variant / method) sets to another
    value: the preset would override it without a word."""
    for name in chosen:
        clash = [k for k, val in presets.get(name, {}).items() if k in overrides and overrides[k] != val]
        if clash:
            raise ValueError(f"--set {clash[0]}={overrides[clash[0]]}: {kind} {name} sets {clash[0]}="
                             f"{presets[name][clash[0]]}")


def check_report_dir(out: Path, cfgs: list[dict], files: tuple[str, ...], trained: bool = False) -> None:
    """Refuse an ``--out`` that holds another comparison's report, before anything trains and again
    after (``trained``: a comparison beside this one may have written there meanwhile): its
    ``runs.json`` lists runs this comparison does not plan (the same command again, or one with
    more runs, may replace its own report), or it holds a file this report writes (``files``, glob
    patterns: its tables and figures) that no comparison wrote (no ``runs.json`` beside it).
    Writing there would replace that report silently."""
    import json
    import os

    kept = (" (its runs are trained and kept in their folders: the same command with another --out writes "
            "their report without training)") if trained else ""
    blocked = next((p for p in (out, *out.parents) if p.exists() and not p.is_dir()), None)
    if blocked is not None:  # found before hours of training, not when the report is written
        raise ValueError(f"--out {out}: {blocked} is a file, not a folder; pick another --out{kept}")
    listing = out / "runs.json"
    if not listing.exists():
        held = sorted(p.name for pattern in files for p in out.glob(pattern)) if out.is_dir() else []
        if held:
            raise ValueError(f"--out {out} holds {held[0]} but no runs.json (not a report dher compare wrote): this "
                             f"report would replace it; pick another --out{kept}")
        return
    try:
        old = json.loads(listing.read_text())["runs"]
        old = [str(r) for r in old]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"--out {out}: its runs.json cannot be read ({exc}); remove it to write this report there, "
                         "or pick another --out") from None
    planned = {os.path.realpath(c["run_dir"]) for c in cfgs}
    other = [r for r in old if os.path.realpath(r) not in planned]
    moved = {Path(p).name: p for p in planned}
    if other and all(Path(r).name in moved for r in other):  # the same runs, at other paths: a copied or moved root
        raise ValueError(f"--out {out} holds a report of runs of these names at other paths ({other[0]}, not "
                         f"{moved[Path(other[0]).name]}): a copied or moved --runs-root? Remove {listing} to write "
                         f"this report there, or pick another --out{kept}")
    if other:
        names = ", ".join(Path(r).name for r in other[:3]) + (f" and {len(other) - 3} more" if len(other) > 3 else "")
        raise ValueError(f"--out {out} holds the report of another comparison (its runs.json lists {len(other)} run"
                         f"{'s' * (len(other) != 1)} this one does not plan: {names}); this report would replace it: "
                         f"pick another --out, or remove {listing} to replace it{kept}")


def check_jobs(jobs: int) -> None:
    """Refuse a pool of no processes (before anything is planned or announced)."""
    if jobs < 1:
        raise ValueError(f"--jobs must be an integer >= 1, got {jobs}")


def check_lists(**lists: list) -> None:
    """Refuse a repeated variant, method, seed or env (it would count one run twice)."""
    for name, items in lists.items():
        seen = [x for i, x in enumerate(items) if x in items[:i]]
        if seen:
            raise ValueError(f"--{name} names {seen[0]!r} twice")


def _rows_done(c: dict, budget: str) -> tuple[int, bool]:
    """An online run's progress: its logged epochs, and whether they reach its budget."""
    from ..core.runio import read_csv

    progress = Path(c["run_dir"]) / "progress.csv"
    done = len(read_csv(progress)) if progress.exists() else 0
    return done, done >= c[budget]


def status(cfgs: list[dict], budget: str = "epochs", progress: Callable | None = None,
           mismatch: Callable[[dict], str | None] | None = None) -> str:
    """A markdown manifest of planned runs: for each, done / at k of n / diverged / not started, or
    started with other settings than this command's (``mismatch(cfg)``: how, or None), which the
    command itself would refuse.  ``progress(cfg, budget) -> (units done, finished)``; by default
    the rows of ``progress.csv``."""
    from ..core import guards

    lines = ["| run | seed | state |", "|---|---|---|"]
    for c in cfgs:
        run = Path(c["run_dir"])
        done, finished = (progress or _rows_done)(c, budget)
        div = guards.diverged(run)
        other = mismatch(c) if mismatch is not None else None
        if other:
            state = f"started with other settings: {other}"
        elif div:
            state = f"diverged ({div.get('where', '?')})"
        elif finished:
            state = f"done ({done} {budget})"
        elif done or run.exists():
            state = f"at {done} of {c[budget]} {budget}"
        else:
            state = "not started"
        lines.append(f"| {run.name} | {c['seed']} | {state} |")
    return "\n".join(lines) + "\n"


def parse_set(items: list[str], cls: type, reserved: dict[str, str] | None = None) -> dict:
    """``FIELD=VALUE`` overrides of the dataclass ``cls``, each parsed by its field's type.  A field
    the comparison sets itself (``reserved``: field -> the flag that sets it) is refused: the
    comparison would overwrite it without a word."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    out = {}
    for item in items:
        key, eq, value = item.partition("=")
        key = key.replace("-", "_")
        if not eq:
            raise ValueError(f"--set {item}: give FIELD=VALUE (e.g. --set {key or 'n_cycles'}=10)")
        if key not in fields:
            raise ValueError(f"--set {item}: no config field {key!r}")
        if reserved and key in reserved:
            raise ValueError(f"--set {item}: {key} is set by {reserved[key]}, not by --set")
        parse = field_parser(fields[key])
        try:
            out[key] = parse(value)
        except (ValueError, argparse.ArgumentTypeError) as exc:
            kind = {"int": "an integer", "float": "a number"}.get(parse.__name__)
            why = f"{key} takes {kind}, not {value!r}" if kind else str(exc)
            raise ValueError(f"--set {item}: {why}") from exc
    return out


def presets_text(presets: dict[str, dict], labels: dict[str, str] | None = None) -> str:
    """One line per preset of a comparison: its name (and label) and the config fields it sets."""
    def fields(v: dict) -> str:
        return " ".join(f"{k}={x}" for k, x in v.items()) or "(the defaults)"

    width = max(map(len, presets))
    return "\n".join(f"  {name:<{width}}  " + (f"{labels[name]}: " if labels and name in labels else "") + fields(v)
                     for name, v in presets.items())


def add_pool_args(p: argparse.ArgumentParser, runs_root: str, outputs: str, default_out: str) -> None:
    """The flags every comparison shares: seeds, overrides, the pool or Ray, where runs and tables go."""
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2],
                   help="the seeds each variant (method) runs with (default 0 1 2)")
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                   help="config overrides for every run (a field a preset sets is refused)")
    p.add_argument("--jobs", type=int, default=2,
                   help="local runs at a time (default 2; the idle cores are shared among them)")
    p.add_argument("--ray", metavar="ADDRESS", help="run through Ray: 'local', 'auto' or a cluster address")
    p.add_argument("--runs-root", type=Path, default=Path(runs_root),
                   help=f"folder of the run folders, one per preset and seed (default {runs_root}); "
                        "the same command again resumes them")
    p.add_argument("--out", type=Path, help=f"folder for {outputs} (default {default_out}; committed results are "
                   "only written where --out says)")


