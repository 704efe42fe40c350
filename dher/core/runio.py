"""Run directory I/O: atomic checkpoints, the CSV / TensorBoard log and the learning curve.

A checkpoint is written to a temporary file in the same directory, flushed to disk, then
renamed over the old one (``os.replace`` is atomic on POSIX), so a run killed at any moment
leaves either the previous or the new checkpoint, never a partial one.  The CSV is rewritten
from the history stored in the checkpoint, so it never holds an epoch the checkpoint lacks.
"""

from __future__ import annotations

import contextlib
import csv
import importlib.metadata as md
import json
import math
import os
import platform
import sys
import time
import warnings
from pathlib import Path
from typing import IO, Any, Callable

import torch

CHECKPOINT = "checkpoint.pt"


class RunDirError(ValueError):
    """A run directory or one of its files cannot be used; the message names the file."""


def _clear_tmp(tmp: Path) -> None:
    """Remove whatever lies at a temporary file's name before it is written: a stale file of a
    killed write, or a symbolic link planted in a folder one was sent (writing through it would
    overwrite the file it points to; unlinking removes the link alone)."""
    with contextlib.suppress(FileNotFoundError):
        if tmp.is_symlink() or tmp.is_file():
            tmp.unlink()
        elif tmp.exists():
            raise RunDirError(f"{tmp} is in the way of a file dher writes (not a plain file): remove it")


@contextlib.contextmanager
def atomic_replace(path: Path):
    """Yield a temporary path beside ``path`` to write; when the block ends, the file there is
    synced to disk and renamed over ``path``, then the folder is synced: a kill, a full disk or a
    power loss leaves the old file or the new one, never part of one.  On any error the
    temporary file is removed and ``path`` is left as it was."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    _clear_tmp(tmp)
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)  # the rename itself, on disk
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def atomic_write(path: Path, write: Callable[[IO], None], mode: str = "w") -> None:
    """``write(fh)`` into a file that replaces ``path`` atomically (:func:`atomic_replace`)."""
    with atomic_replace(path) as tmp:
        with open(tmp, mode, **({} if "b" in mode else {"newline": ""})) as fh:
            write(fh)


def write_text(path: Path, text: str) -> None:
    """A report's text, replacing ``path`` atomically: a kill while it is written leaves the old
    report or the new one, never an empty or half one."""
    atomic_write(Path(path), lambda fh: fh.write(text))


#: What every table and figure dher writes carries (a markdown comment at a table's end, the
#: creator in a figure's metadata): a report's ``--out`` that exists without it is a file of the
#: user's own, which a report writes over only with ``--overwrite`` (:func:`check_report_out`).
REPORT_MARK = "written by dher: a report that dher writes over"  # no parenthesis, which a PDF escapes


def _report_line(body: str) -> str:
    """The last line of a markdown report: :data:`REPORT_MARK` and a fingerprint of the text above
    it, so that a table pasted into a file of the user's own (mark and all) does not make that
    file a report."""
    import hashlib

    return f"<!-- {REPORT_MARK}; sha256 {hashlib.sha256(body.encode()).hexdigest()[:16]} -->\n"


def write_report(path: Path, text: str) -> None:
    """A markdown report (:func:`write_text`) ending in :func:`_report_line`, a comment a markdown
    viewer does not show."""
    body = text + ("" if text.endswith("\n") else "\n") + "\n"
    write_text(path, body + _report_line(body))


def is_report(path: Path) -> bool:
    """Whether the file at ``path`` is a table or figure dher wrote: a markdown report whose last
    line is the mark with the fingerprint of everything above it (the file as dher wrote it), or
    a figure whose metadata carries :data:`REPORT_MARK`."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(64 << 20)
    except OSError:
        return False
    if Path(path).suffix.lower() != ".md":
        return REPORT_MARK.encode() in data
    text = data.decode("utf-8", "replace")
    body, sep, last = text.rstrip("\n").rpartition("\n")
    return bool(sep) and last + "\n" == _report_line(body + "\n")


def save_figure(fig, path: Path, dpi: int = 110) -> None:
    """``fig`` saved to ``path`` (its format from the suffix) through a temporary file renamed over
    it, with :data:`REPORT_MARK` as its creator (a PNG's Software, a PDF's or an SVG's Creator)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp" + path.suffix)
    _clear_tmp(tmp)
    key = "Software" if path.suffix.lower() == ".png" else "Creator"
    try:
        fig.savefig(tmp, dpi=dpi, metadata={key: REPORT_MARK})
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def atomic_torch_save(obj: Any, path: Path) -> None:
    """Write ``obj`` to ``path`` atomically (:func:`atomic_write`).  On any failure (a full disk, a
    read-only folder) the temporary file is removed, the previous file is left as it was, and
    :class:`RunDirError` says which file could not be written and why."""
    path = Path(path)
    try:
        atomic_write(path, lambda fh: torch.save(obj, fh), "wb")
    except OSError as exc:
        kept = "; the previous checkpoint is kept" if path.exists() else ""
        raise RunDirError(f"cannot write {path}: {exc.strerror or exc}{kept}") from exc


def _numpy_globals() -> list:
    """The numpy names a pickled array refers to: its rebuild function, the array and dtype
    classes.  Allowing them lets an array's bytes load; an object-dtype array's elements still go
    through the same restricted unpickler, so no other class or function can be reached."""
    import numpy as np

    rebuild = getattr(getattr(np, "_core", np.core), "multiarray")._reconstruct
    dtypes = [getattr(np.dtypes, n) for n in dir(np.dtypes) if n.endswith("DType")]
    return [rebuild, np.ndarray, np.dtype, *dtypes]


def safe_load(path: Path, what: str = "checkpoint") -> Any:
    """``torch.load`` of a file dher wrote (a checkpoint, a generation's ``policies.pt``) with
    ``weights_only=True``: tensors, numpy arrays and plain Python values load; a file that names
    any other class or function (a crafted pickle that would run code) is refused with
    :class:`RunDirError` before anything in it runs."""
    import pickle

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no {what} at {path}")
    if path.stat().st_size == 0:
        raise RunDirError(f"{what} {path} is empty (0 bytes): it cannot be loaded")
    try:
        with torch.serialization.safe_globals(_numpy_globals()):
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        text = str(exc)
        if "Unsupported global" in text or "GLOBAL " in text:
            name = text.split("GLOBAL ", 1)[1].split(" ", 1)[0] if "GLOBAL " in text else "a class or function"
            raise RunDirError(f"{what} {path} refers to {name}, which dher never writes: refused (it is not loaded, "
                              "so nothing in it ran; dher loads only tensors, arrays and plain values)") from None
        text = text.split("WeightsUnpickler error:", 1)[-1]
        first = text.strip().splitlines()[0] if text.strip() else type(exc).__name__
        raise RunDirError(f"{what} {path} cannot be read (truncated or not a {what}: {first})") from exc
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a damaged file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RunDirError(f"{what} {path} cannot be read (truncated or not a {what}: {first})") from exc


def load_checkpoint(run_dir: Path) -> dict:
    path = Path(run_dir) / CHECKPOINT
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint in {run_dir} (expected {path})")
    state = safe_load(path)
    if not isinstance(state, dict):
        raise RunDirError(f"checkpoint {path} does not hold a dher checkpoint")
    return state


def is_offline_config(cfg) -> bool:
    """Whether a stored config (``config.json``, a checkpoint's) is an offline run's: only an offline
    config names a dataset."""
    return isinstance(cfg, dict) and "dataset" in cfg


def refuse_config_mismatch(trained: dict, now: dict, resumable: tuple[str, ...], ckpt: Path, cfg_path: Path) -> None:
    """A checkpoint resumes or evaluates only under the config it was trained with: any field of
    ``now`` (``config.json``) that differs from ``trained`` (the checkpoint's own record), other
    than the ``resumable`` ones and ``run_dir`` (a moved folder), is an error naming the fields."""
    skip = set(resumable) | {"run_dir"}
    diff = sorted(k for k in set(trained) | set(now) if k not in skip and trained.get(k) != now.get(k))
    if diff:
        shown = ", ".join(f"{k}: {trained.get(k)!r} in the checkpoint, {now.get(k)!r} in config.json" for k in diff[:4])
        more = f" and {len(diff) - 4} more" if len(diff) > 4 else ""
        raise RunDirError(f"{ckpt} was not trained with {cfg_path} ({shown}{more}): a checkpoint continues or is "
                          "evaluated only with its own config; restore config.json or start a new run")


def repair_log(run_dir: Path, history: list[dict], plot) -> bool:
    """Make ``progress.csv`` and ``curve.png`` say what the checkpoint's ``history`` says, when a
    kill between the checkpoint's replacement and the log's rewrite left them behind (or gone).
    Returns whether anything was rewritten."""
    path = Path(run_dir) / "progress.csv"
    try:
        logged = len(read_csv(path)) if path.exists() else 0
    except (OSError, ValueError, csv.Error):
        logged = -1  # unreadable: rewrite it from the checkpoint
    if not history or (logged == len(history) and (Path(run_dir) / "curve.png").exists()):
        return False
    if logged > len(history):  # say so: rows are dropped (e.g. an older checkpoint copied back)
        import sys

        print(f"dher: {path} logs {logged} rows but {Path(run_dir) / CHECKPOINT} holds {len(history)}: the log is "
              f"cut to the checkpoint's {len(history)}", file=sys.stderr, flush=True)
    write_csv(path, history)
    plot(history)
    return True


def available_memory() -> int:
    """Bytes of memory this machine can still give (``MemAvailable``; physical memory where that
    is unknown; 0 if neither is)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 0


def mlp_params(sizes: list[int]) -> int:
    """Weights and biases of a fully connected net with these layer sizes."""
    return sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:]))


def training_bytes(params: int, batch: int, widest: int, depth: int) -> int:
    """A rough upper estimate of what learning nets of ``params`` numbers takes: weights,
    gradients, two Adam moments and a target copy (5 numbers of 4 bytes each), plus the
    activations of a batch through ``depth`` layers of at most ``widest`` units, kept for the
    backward passes of a few nets (8 copies)."""
    return 20 * params + 8 * 4 * batch * widest * depth


def size_text(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PiB"


def refuse_if_too_big(need: int, what: str) -> None:
    """Refuse with one line what would not fit in the memory this machine has available (the
    kernel would otherwise kill the process without a word)."""
    have = available_memory()
    if have and need > have:
        raise ValueError(f"{what} needs about {size_text(need)} of memory; this machine has {size_text(have)} "
                         "available")


#: Environment variable with the number of dher runs a comparison runs at once on this machine
#: (set by ``dher compare`` and ``dher offline-compare`` for their worker processes).
JOBS_ENV = "DHER_PARALLEL_JOBS"
#: Environment variable with the cores other processes kept busy when that comparison started
#: (its 1-minute load average, rounded), so that its runs leave them alone.
BUSY_ENV = "DHER_BUSY_CORES"


def usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def auto_threads() -> tuple[int, str]:
    """Torch threads that do not oversubscribe the cores: the cores that other processes leave
    idle (by the 1-minute load average), divided by the runs that share them (a comparison's
    ``DHER_PARALLEL_JOBS``, with the load measured when it started, ``DHER_BUSY_CORES``: its own
    runs are in the load average later), at least 1.  Returns (threads, reason)."""
    cores = usable_cores()
    jobs = int(os.environ.get(JOBS_ENV, "0") or 0)
    if jobs >= 1:
        busy = min(cores - 1, int(os.environ.get(BUSY_ENV, "0") or 0))
        n = max(1, (cores - busy) // jobs)
        return n, f"auto: {cores} usable cores, {busy} busy elsewhere when the comparison started / {jobs} parallel runs"
    load = load_average()
    n = max(1, cores - busy_cores(cores, load))
    return n, f"auto: {cores} usable cores, load average {load:.2f} from other processes"


def load_average() -> float:
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return 0.0


def busy_cores(cores: int | None = None, load: float | None = None) -> int:
    """Cores other processes keep busy, by the 1-minute load average (rounded; at most all)."""
    cores = usable_cores() if cores is None else cores
    load = load_average() if load is None else load
    return min(cores, int(load + 0.5))


def resolve_threads(requested: int | None) -> tuple[int, str]:
    """``requested`` threads, or with None (auto) :func:`auto_threads`."""
    if requested:
        return requested, "set by torch_threads"
    return auto_threads()


def seed_run(seed: int, torch_threads: int = 0):
    """Set torch's thread count (exactly ``torch_threads``; 0 is resolved by the caller, see
    :func:`resolve_threads`, and leaves torch as it is here) and seed; returns the numpy RNG."""
    import numpy as np

    if torch_threads:
        torch.set_num_threads(torch_threads)
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


def versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for pkg in ("dher", "torch", "numpy", "gymnasium", "gymnasium-robotics", "mujoco", "highway-env"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def strict(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by None, so that it is strict JSON (``null``)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict(v) for v in obj]
    if hasattr(obj, "item") and getattr(obj, "ndim", None) == 0:  # numpy scalars
        return strict(obj.item())
    return obj


def dumps(obj: Any, **kw: Any) -> str:
    """Strict JSON: NaN and infinities are written as ``null``, never as ``NaN``."""
    return json.dumps(strict(obj), allow_nan=False, default=str, **kw)


def claim_run_dir(run_dir: Path, overwrite: bool, files: tuple[str, ...], resume_hint: str) -> list[str]:
    """The run files ``run_dir`` already holds, which a new run will replace: refused unless
    ``overwrite``.  Nothing is removed here (:func:`remove_run_files` does it once the new run has
    been built and starts), so that a new run that cannot be built (a typo in its env id, a
    dataset that does not load) leaves the old one whole.  The caller holds the directory's
    :class:`RunLock`."""
    run_dir = Path(run_dir)  # a path that cannot be a folder was refused by the run's RunLock
    held = [f for f in files if (run_dir / f).exists()]
    from .fields import CLI_CALLER

    cli = CLI_CALLER.get()  # each caller's own words (a Python caller was sent to --overwrite first)
    if held and not overwrite and not {"config.json", CHECKPOINT} & set(held):  # nothing a resume could continue
        how = "pass --overwrite to replace them, or pick another --run-dir" if cli else \
            "pass overwrite=True to replace them, or another run_dir"
        raise FileExistsError(f"{run_dir} holds files a run writes ({', '.join(held)}) but no run to continue (no "
                              f"config.json or {CHECKPOINT}): {how}")
    if held and not overwrite:
        call = "dher.resume_offline" if "offline" in resume_hint else "dher.resume"
        how = (f"continue it with '{resume_hint} {run_dir}', pass --overwrite to replace it, or pick another "
               "--run-dir") if cli else (f"continue it with {call}({str(run_dir)!r}), pass overwrite=True to "
                                         "replace it, or another run_dir")
        raise FileExistsError(f"{run_dir} already holds a run ({', '.join(held)}); {how}")
    return held


def remove_run_files(run_dir: Path, held: tuple[str, ...] | list[str]) -> None:
    """Remove a replaced run's files (:func:`claim_run_dir`) and nothing else."""
    if "tb" in held:
        refuse_linked_tb(Path(run_dir))
    for f in held:
        p = Path(run_dir) / f
        if p.is_dir():  # tb/: only the event files a run writes, never a user's own files beside them
            for q in sorted(p.rglob(TB_EVENTS), reverse=True):
                if q.is_file():
                    q.unlink()
            for d in sorted((d for d in p.rglob("*") if d.is_dir()), key=lambda d: len(d.parts), reverse=True) + [p]:
                with contextlib.suppress(OSError):
                    d.rmdir()  # only if empty
        elif p.exists():
            p.unlink()


def refuse_linked_tb(run_dir: Path) -> None:
    """Refuse a run folder whose ``tb`` is a link (a received folder's link could point at any
    folder): dher would write TensorBoard's events there, and ``--overwrite`` would remove the
    event files it finds there."""
    tb = Path(run_dir) / "tb"
    if tb.is_symlink():
        raise RunDirError(f"{tb} is a link ({os.readlink(tb)}); dher writes and removes TensorBoard's events there, "
                          "so it refuses to: remove the link")


#: The files TensorBoard writes in a run's ``tb/`` folder (``--overwrite`` removes these alone).
TB_EVENTS = "events.out.tfevents.*"
#: The lock file a live run holds in its directory.
LOCK = "run.lock"


#: Run directories whose lock this process holds: realpath -> [open lock file, holders].
_HELD: dict[str, list] = {}


class RunLock:
    """An exclusive lock on a run directory, held for the life of a run (start, resume,
    ``--overwrite``, evaluation), so that a second process on the same directory is refused
    instead of writing over the first.  The lock is ``flock`` on ``run.lock``: the kernel frees it
    when the holding process exits, however it exits (a kill -9 included), so no stale lock
    survives it.  Within one process, trainers of the same directory share the lock (a notebook
    that resumes a run it has not closed is one user, not two)."""

    def __init__(self, run_dir: Path):
        self.run_dir = run_dir = Path(run_dir)
        self.released = False
        if run_dir.exists() and not run_dir.is_dir():
            raise RunDirError(f"run directory {run_dir} is a file")
        for parent in run_dir.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise RunDirError(f"run directory {run_dir}: {parent} is a file, not a folder")
                break
        # the folders this lock makes (the run's and any missing parents), removed again if left empty
        self.created = [p for p in (run_dir, *run_dir.parents) if not p.exists()]
        self.before: set[str] | None = None
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunDirError(f"cannot create run directory {run_dir}: {exc.strerror or exc}") from exc
        self.key = os.path.realpath(run_dir)
        if self.key in _HELD:
            _HELD[self.key][1] += 1
            import atexit

            atexit.register(self.release)
            return
        lock = run_dir / LOCK
        # an existing folder without a lock: what it held, so that a start refused there leaves it as it was
        self.before = None if self.created or os.path.lexists(lock) else set(os.listdir(run_dir))
        if lock.is_symlink() or (lock.exists() and not lock.is_file()):  # never written through: a received
            raise RunDirError(f"{lock} is not a plain file (a link, or a folder); dher writes its pid there, so "
                              "it refuses to: remove it")  # folder's link could point at any file
        for _ in range(5):  # a lock file its last holder removed as this process opened it: taken again, anew
            fh = self._take(lock, run_dir)
            try:
                same = os.stat(lock).st_ino == os.fstat(fh.fileno()).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            fh.close()
        else:
            raise RunDirError(f"{lock} kept being replaced while dher took it; try again")
        fh.seek(0)
        fh.truncate()
        fh.write(f"{os.getpid()}\n")
        fh.flush()
        _HELD[self.key] = [fh, 1]
        import atexit

        atexit.register(self.release)  # a trainer never closed: its lock (and an empty folder) go at exit

    @staticmethod
    def _take(lock: Path, run_dir: Path):
        """``lock`` opened (never through a link, never a file with other names) and locked
        exclusively, or :class:`RunDirError` naming the process that holds it."""
        import fcntl

        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
        except OSError as exc:
            raise RunDirError(f"cannot write {lock}: {exc.strerror or exc}") from exc
        if os.fstat(fd).st_nlink > 1:  # a hard link: the same file under another name, which the pid would overwrite
            os.close(fd)
            raise RunDirError(f"{lock} is a hard link to another file (it has other names); dher writes its pid "
                              "there, so it refuses to: remove it")
        fh = os.fdopen(fd, "r+")
        for attempt in range(6):  # a moment's grace: held_elsewhere's probe holds a shared lock for microseconds
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError:
                if attempt < 5:
                    time.sleep(0.05)
        else:
            fh.seek(0)
            holder = fh.read().strip() or "?"
            fh.close()
            raise RunDirError(f"{run_dir} is in use by another dher process (pid {holder}, which holds "
                              f"{run_dir / LOCK}); wait for it to end or pick another --run-dir") from None
        return fh

    def release(self) -> None:
        """Free this holder's share of the lock; the last one frees the file lock, and removes a
        directory this lock created that nothing else filled."""
        if self.released:
            return
        self.released = True
        held = _HELD.get(self.key)
        if held is None:
            return
        held[1] -= 1
        if held[1] > 0:
            return
        del _HELD[self.key]
        with contextlib.suppress(OSError):  # a folder removed meanwhile (a temporary one) has nothing to clean
            if self.created and [p.name for p in self.run_dir.iterdir()] == [LOCK]:
                (self.run_dir / LOCK).unlink()
                for folder in self.created:  # deepest first; stops at the first that is not empty
                    folder.rmdir()
            elif self.before is not None and set(os.listdir(self.run_dir)) - {LOCK} == self.before:
                (self.run_dir / LOCK).unlink()  # nothing started here (a refused start): the folder as it was
        held[0].close()


def timestamped_dir(stem: str | Path) -> Path:
    """A new run's default folder: ``stem`` with the local time appended, and ``-2``, ``-3``, ...
    after it when that folder exists already: runs started one after the other in the same second get
    two folders.  Two processes that pick a name at the very same moment may pick the same one; the
    folder's lock then refuses the second, and nothing of the first is touched."""
    base = f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    path, n = Path(base), 1
    while path.exists():
        n += 1
        path = Path(f"{base}-{n}")
    return path


def held_elsewhere(run_dir: Path) -> bool:
    """Whether another process holds ``run_dir``'s :class:`RunLock` (a run training there); asked
    without waiting and without creating anything (this process's own lock counts as free)."""
    import fcntl

    run_dir = Path(run_dir)
    if os.path.realpath(run_dir) in _HELD or not (run_dir / LOCK).is_file():
        return False
    try:
        fh = open(run_dir / LOCK)
    except OSError:
        return False
    try:
        fcntl.flock(fh, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        fh.close()  # closing frees the probe's own shared lock at once
    return False


@contextlib.contextmanager
def live_view(run_dir: Path):
    """``run_dir`` itself, or, while another process trains there, a scratch copy of the files an
    evaluation reads (its checkpoint is replaced atomically, so the copy is one whole checkpoint),
    removed afterwards: evaluating or loading a running run never waits for it or touches it."""
    import tempfile

    if not held_elsewhere(run_dir):
        yield Path(run_dir), False
        return
    sweep_live_copies(Path(tempfile.gettempdir()))
    with tempfile.TemporaryDirectory(prefix=f"dher-live-{os.getpid()}-") as tmp:
        yield scratch_copy(run_dir, Path(tmp)), True


def sweep_live_copies(root: Path) -> list[Path]:
    """Remove the scratch copies (``dher-live-PID-*`` under ``root``) of evaluations whose process
    is gone: one killed half-way leaves a whole checkpoint behind (about 1 GB for a full Fetch
    buffer).  A copy whose process lives, or whose name names none, is kept.  Returns the removed."""
    import shutil

    gone = []
    for p in root.glob("dher-live-*-*"):
        pid = p.name.split("-")[2]
        if not pid.isdigit() or not p.is_dir():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(p, ignore_errors=True)
            gone.append(p)
        except OSError:  # another user's live process
            pass
    return gone


def scratch_copy(run_dir: Path, into: Path) -> Path:
    """Copy the files a resume reads (config, run.json, log, checkpoint) of ``run_dir`` into a new
    folder under ``into``: analyses and benchmarks open the copy, so the run's own files stay as
    they are."""
    run_dir = Path(run_dir)
    dst = Path(into) / run_dir.name
    dst.mkdir()
    import shutil

    for name in ("config.json", "run.json", "progress.csv", CHECKPOINT):
        if (run_dir / name).exists():
            shutil.copy2(run_dir / name, dst / name)
    return dst


@contextlib.contextmanager
def locked_if_there(run_dir: str | Path):
    """Hold ``run_dir``'s :class:`RunLock` for the block when the folder holds a run (a resume reads
    its checkpoint under it; the trainer it builds takes its own share); a folder that is missing
    or holds no run is left to the block's own error, and gets no lock file."""
    run_dir = Path(run_dir)
    there = run_dir.is_dir() and any((run_dir / f).exists() for f in ("config.json", CHECKPOINT))
    lock = RunLock(run_dir) if there else None
    try:
        yield
    finally:
        if lock is not None:
            lock.release()


def open_locked(owner: Any, run_dir: Path, build) -> None:
    """The start every trainer shares: take ``run_dir``'s :class:`RunLock` (held until
    ``owner.close()``), then ``build()`` the run; on any error ``owner.close()`` frees the lock and
    whatever ``build`` had made before the error is raised."""
    owner._lock = RunLock(run_dir)
    try:
        build()
    except BaseException:
        owner.close()
        raise


def drop_inherited_locks() -> None:
    """In a process forked from a run (an env worker): close its copies of the run's lock files, so
    that the lock lives exactly as long as the run's own process (a worker outliving a killed run
    for a moment must not keep its folder locked)."""
    for fh, _ in list(_HELD.values()):
        with contextlib.suppress(OSError):
            fh.close()
    _HELD.clear()


def run_threads(run_dir: Path, requested: int | None, resuming: bool) -> tuple[int, str]:
    """Torch threads of a run: a resumed run keeps the number it started with (so that it
    continues bit for bit), a new one resolves ``torch_threads`` (None: auto)."""
    meta = Path(run_dir) / "run.json"
    if resuming and meta.exists():
        try:
            old = json.loads(meta.read_text())
            if old.get("torch_threads"):
                return int(old["torch_threads"]), "kept from the run's start (resume)"
        except (OSError, ValueError):
            pass
    return resolve_threads(requested)


def write_json(path: Path, obj: Any) -> None:
    text = dumps(obj, indent=2)
    atomic_write(path, lambda fh: fh.write(text))


def write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        return
    fields = list(dict.fromkeys(k for row in rows for k in row))  # rows may differ (e.g. a resumed older run)

    def write(fh):
        w = csv.DictWriter(fh, fieldnames=fields, restval="", lineterminator="\n")  # Unix lines, not the csv default CRLF
        w.writeheader()
        w.writerows(rows)

    atomic_write(path, write)


#: Metric names of earlier offline logs and the names both trainers use today (one vocabulary:
#: ``critic_loss``, ``actor_loss``, ``dh_m_*`` mean the same thing online and offline).
RENAMED_METRICS = {"q_loss": "critic_loss", "pi_loss": "actor_loss", "m_mean": "dh_m_mean",
                   "m_at_clip": "dh_m_at_clip", "m_below_1e-3": "dh_m_below_1e-3"}


def current_names(row: dict) -> dict:
    """A logged row with the metric names of :data:`RENAMED_METRICS` brought to today's."""
    return {RENAMED_METRICS.get(k, k): v for k, v in row.items()}


def read_csv(path: Path) -> list[dict]:
    """Rows of floats; an empty cell (a column a row did not have) reads as NaN; metrics logged
    under an earlier name read under today's (:data:`RENAMED_METRICS`)."""
    with open(path, newline="") as fh:
        return [current_names({k: float(v) if v != "" else float("nan") for k, v in row.items()})
                for row in csv.DictReader(fh)]


#: The files a report that draws a figure can write (a table's is ``.md``).
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


def check_report_out(out: str | Path, kind: str, figure: bool, overwrite: bool = False) -> None:
    """Refuse a report's ``--out`` whose suffix does not fit what ``kind`` writes (a figure,
    :data:`FIGURE_SUFFIXES`, or a markdown table, ``.md``), that is no plain file, or that exists
    and is not a report dher wrote (:func:`is_report`: a README of the user's own) unless
    ``overwrite``."""
    if Path(out).suffix.lower() not in (FIGURE_SUFFIXES if figure else (".md",)):
        raise ValueError(f"--out {out}: {kind} draws a figure, so --out ends in {', '.join(FIGURE_SUFFIXES)}" if figure
                         else f"--out {out}: {kind} writes a markdown table, so --out ends in .md")
    path = Path(out)
    if path.is_symlink() or (path.exists() and not path.is_file()):
        raise ValueError(f"--out {out} is {'a symbolic link' if path.is_symlink() else 'not a plain file'}: "
                         "give the path of the file to write")
    if path.exists() and not overwrite and not is_report(path):
        raise ValueError(f"--out {out} exists and is not a report dher wrote as it stands (no dher mark, or changed "
                         "since, or written by a dher before reports carried one): pass --overwrite to write over it, "
                         "or give another file")


def run_folders_in(folder: Path) -> list[str]:
    """The names of the run folders (with a ``config.json``) directly inside ``folder``, sorted: a
    folder of runs given where one run was meant."""
    return sorted(d.name for d in Path(folder).iterdir() if (d / "config.json").is_file())


def listed(names: list[str]) -> str:
    """The first three names, and ', ...' when there are more."""
    return ", ".join(names[:3]) + (", ..." if len(names) > 3 else "")


def log_digest(run_dir: Path) -> str | None:
    """A fingerprint of a run's logged rows: each cell's number under its column's name as written
    (no renaming of :data:`RENAMED_METRICS`, so a later rename keeps it), so a rewrite of the same
    rows, in any float format or line end, keeps it.  An evaluation records it, and a table that
    finds the run's log changed since (the folder trained again, with another setting or seed, over
    the same epochs) knows the evaluation scored another policy.  A log whose cells are not all
    numbers under its header (edited by hand, damaged) is fingerprinted by its bytes; None when
    there is no log."""
    import hashlib

    path = Path(run_dir) / "progress.csv"
    if not path.is_file():
        return None
    with open(path, newline="") as fh:
        try:
            rows = [{k: repr(float(v)) if v != "" else "nan" for k, v in sorted(row.items())}
                    for row in csv.DictReader(fh)]
        except (ValueError, TypeError, csv.Error):  # a cell that is no number, a row longer or shorter than the header
            return hashlib.sha256(b"bytes\0" + path.read_bytes()).hexdigest()
    return hashlib.sha256(json.dumps(rows).encode()).hexdigest()


#: The online curve: test and exploring success, and the mean Q, per epoch.
ONLINE_PANELS = (("success rate", (("test_success", "test"), ("train_success", "train (exploring)")), (-0.02, 1.02)),
                 ("mean Q on replay batches", (("q_mean", None),), None))


def plot_curve(path: Path, rows: list[dict], title: str, x: str = "epoch", panels=ONLINE_PANELS,
               xlabel: str | None = None) -> None:
    """One panel per ``(ylabel, ((key, label), ...), ylim)`` of ``rows`` against ``x``, as a PNG
    written atomically (both trainers' ``curve.png``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    xs = [r[x] for r in rows]
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 3.6), squeeze=False)
    for i, (ax, (ylabel, lines, ylim)) in enumerate(zip(axes[0], panels)):
        for j, (key, label) in enumerate(lines):
            ax.plot(xs, [r[key] for r in rows], marker="o" if j == 0 else None, alpha=1.0 if j == 0 else 0.6,
                    label=label, color=None if len(lines) > 1 or i == 0 else "C2")
        ax.set(xlabel=xlabel or x, ylabel=ylabel, title=title if i == 0 else None)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # whole epochs (steps), never 1.5
        if ylim:
            ax.set_ylim(*ylim)
        if any(label for _, label in lines):
            ax.legend()
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, Path(path))
    plt.close(fig)


_CODE: list[str] = []


def code_fingerprint() -> str:
    """SHA-256 (first 16 hex digits) over the dher package's own source files, by relative path
    and content: two runs with the same fingerprint ran the same code, whether it came from a git
    checkout, a study's code snapshot or an installed wheel (the version number alone says little:
    it changes at releases, not at commits).  Computed once a process."""
    if not _CODE:
        import hashlib

        root = Path(__file__).resolve().parents[1]
        h = hashlib.sha256()
        for f in sorted(root.rglob("*.py")):
            h.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes() + b"\0")
        _CODE.append(h.hexdigest()[:16])
    return _CODE[0]


def start_run_dir(run_dir: Path, config: dict, meta: dict) -> None:
    """Create a run directory and write its ``config.json`` and ``run.json`` (both trainers, at
    every start and resume, so that both say what the run is now).  ``run.json``'s ``sessions``
    keeps every start and resume with its code fingerprint and versions, so a run that trained
    part-way on other code says so (a resume no longer erases what it started on)."""
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunDirError(f"cannot create run directory {run_dir}: {exc.strerror or exc}") from exc
    now = {"utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "code": code_fingerprint(),
           "versions": versions()}
    sessions: list = []
    with contextlib.suppress(OSError, ValueError, AttributeError, TypeError):
        old = json.loads((run_dir / "run.json").read_text())
        sessions = list(old.get("sessions") or [{"utc": None, "code": old.get("code"), "versions": old["versions"]}])
    write_json(run_dir / "config.json", config)
    write_json(run_dir / "run.json", {"versions": now["versions"], "code": now["code"], **meta,
                                      "sessions": [*sessions, now]})


def _events_second(name: str) -> int | None:
    """The whole second in an event file's name (``events.out.tfevents.<second>.<host>.<pid>.<n>``)."""
    parts = name.split(".")
    return int(parts[3]) if len(parts) > 3 and parts[3].isdigit() else None


def wait_past_newest_events(tb_dir: Path, max_wait: float = 3.0) -> None:
    """Wait until the clock's second is past the newest event file's, so the file a resumed run
    writes sorts after the earlier ones.  TensorBoard reads a folder's files in name order and
    applies a resume's ``purge_step`` to what it read before; the name is the second, the host,
    the pid and a per-process counter that is not zero-padded, so two files of one second could
    sort counter 10 before 9 and the resumed segment be read first (its purge then removes
    nothing and the steps come out of order).  A newest file more than ``max_wait`` seconds ahead
    of this clock (another machine's) is warned about, not waited for."""
    seconds = [s for q in Path(tb_dir).glob(TB_EVENTS) if (s := _events_second(q.name)) is not None]
    if not seconds:
        return
    ahead = max(seconds) + 1 - time.time()
    if ahead > max_wait:
        warnings.warn(f"{tb_dir} holds TensorBoard events stamped {ahead:.0f} s ahead of this machine's clock; "
                      "TensorBoard may read this run's new events before them (set this machine's clock right, or "
                      "move the earlier event files aside)", stacklevel=3)
    elif ahead > 0:
        time.sleep(ahead)


class TensorBoard:
    """Thin wrapper that, on resume, purges the events logged after the checkpoint; a no-op when
    disabled.  ``start`` is the last step already logged and checkpointed: events with a step above
    it (written by the killed process after its last checkpoint) are purged, ``start`` itself is kept
    (TensorBoard's ``purge_step`` removes every event whose step is >= purge_step)."""

    def __init__(self, run_dir: Path, enabled: bool, start: int):
        self.writer = None
        if enabled:
            from torch.utils.tensorboard import SummaryWriter

            refuse_linked_tb(run_dir)
            wait_past_newest_events(run_dir / "tb")
            # always a purge step, 1 for a run at epoch 0: one stopped inside its first checkpoint has
            # logged epoch 1 (TensorBoard is logged before the checkpoint) and would log it twice
            self.writer = SummaryWriter(str(run_dir / "tb"), purge_step=start + 1)

    def log(self, row: dict, step: int) -> None:
        if self.writer is None:
            return
        for k, v in row.items():
            if k != "epoch":
                group = "losses" if "loss" in k else "perf" if k.endswith("_per_s") else "charts"
                self.writer.add_scalar(f"{group}/{k}", v, step)
        self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
