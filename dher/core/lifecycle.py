"""What both trainers (online and offline) do over a run's life, written once.

A run folder is opened under its lock (:func:`dher.core.runio.open_locked`), started
(``config.json``, ``run.json``), logged row by row (:class:`RunLog`: history, checkpoint, divergence
marker, ``progress.csv``, ``curve.png``, TensorBoard), checkpointed atomically
(:meth:`RunLifecycle.save`), stopped on divergence with the last good checkpoint named
(:meth:`RunLifecycle.run`), resumed under the config it was trained with
(:meth:`RunLifecycle.refuse_changes`, :meth:`RunLifecycle.continued`) and closed, freeing the lock.
Each trainer says what differs: its unit (``epoch`` or ``step``), its budget field, the fields a
resume may change, its parts to close."""

from __future__ import annotations

import contextlib

from pathlib import Path

from . import guards, runio


#: Config fields that hold a path: one file or folder however it is spelt (relative, absolute).
PATH_FIELDS = ("dataset", "run_dir")


def same_value(given, saved, key: str = "") -> bool:
    """Whether a value given for a config field on resume is the value the run has (``saved``, as
    its config.json stores it): a number of the same value (4 and 4.0: a float field stores an int
    it was given as it came; a bool is never a number here), a list and a tuple by their items, a
    NumPy scalar as its number, a path field (:data:`PATH_FIELDS`) naming the same file or folder;
    anything else equal and of one type."""
    import os

    import numpy as np

    if isinstance(given, np.generic):
        given = given.item()
    if isinstance(given, bool) or isinstance(saved, bool):
        return type(given) is type(saved) and given == saved
    if isinstance(given, (int, float)) and isinstance(saved, (int, float)):
        return given == saved
    if isinstance(given, (list, tuple)) and isinstance(saved, (list, tuple)):
        return list(given) == list(saved)
    if key in PATH_FIELDS and isinstance(given, str) and isinstance(saved, str):
        return given == saved or os.path.realpath(given) == os.path.realpath(saved)
    return type(given) is type(saved) and given == saved


class RunLog:
    """What both trainers do with each evaluation row, in this order: append it to the history,
    log it to TensorBoard, checkpoint (``save``), rewrite ``progress.csv`` and redraw ``curve.png``.
    TensorBoard comes before the checkpoint: a run stopped between the two has the row's events and
    not its checkpoint, and the resume purges events after the checkpoint's step ``start``; logged
    after it (and after the slow plot, where a Ctrl-C mostly lands), a stopped run's last
    checkpointed row was never logged and no resume logged it again.  A context manager:
    TensorBoard is closed however the loop ends."""

    def __init__(self, run_dir: Path, tensorboard: bool, start: int, step_key: str, plot):
        self.run_dir, self.step_key, self.plot = run_dir, step_key, plot
        self.tb = runio.TensorBoard(run_dir, tensorboard, start)

    def record(self, history: list[dict], row: dict, save) -> None:
        history.append(row)
        self.tb.log(row, row[self.step_key])
        save()
        runio.write_csv(self.run_dir / "progress.csv", history)
        self.plot(history)

    def close(self) -> None:
        self.tb.close()

    def __enter__(self) -> "RunLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


#: Files a run directory holds, online or offline; ``overwrite`` replaces exactly these (a folder
#: that held the other kind of run keeps none of its files either).
RUN_FILES = ("config.json", "run.json", "progress.csv", "curve.png", runio.CHECKPOINT, "final.json", guards.MARKER,
             "tb")


class RunLifecycle:
    """The parts of a trainer's life both trainers share.  A subclass sets :attr:`UNIT` (the log's
    clock: ``epoch`` or ``step``), :attr:`BUDGET` (the config field of its length), :attr:`RESUMABLE`
    (the config fields a resume may change), and has
    ``state_dict`` / ``load_state_dict``, ``history``, ``run_dir``, ``cfg`` and ``_plot``."""

    UNIT = "epoch"
    BUDGET = "epochs"
    RESUMABLE: tuple[str, ...] = ()
    _replaces: tuple[str, ...] = ()  # the files of the run a new one replaces (claim), removed by run

    @classmethod
    def refuse_changes(cls, overrides: dict, config_cls: type | None = None, saved: dict | None = None) -> None:
        """A resumed run keeps its config: only :attr:`RESUMABLE` fields may change, each with a value
        of its field's type in ``config_cls`` (a NumPy scalar is taken as its number, in place).  A
        value of another type (``epochs=4.0``) would be written into ``config.json``, which every
        later load, evaluation and resume then refuses: the run could no longer be read.  A field
        given the value the run has (``saved``, its config) changes nothing and is dropped, in place:
        the command that started a run, with ``--resume`` added, resumes it."""
        import numpy as np

        from .fields import check_types, flag

        if saved is not None:
            for k in [k for k in overrides if k not in cls.RESUMABLE and k in saved and
                      same_value(overrides[k], saved[k], k)]:
                del overrides[k]
        bad = sorted(set(overrides) - set(cls.RESUMABLE))
        if bad:
            raise ValueError(f"a resumed run keeps its config; {', '.join(map(flag, bad))} cannot change on resume "
                             f"(allowed: {', '.join(map(flag, cls.RESUMABLE))})")
        if config_cls is not None:
            for k, v in overrides.items():
                if isinstance(v, np.generic):
                    overrides[k] = v.item()
            check_types(overrides, config_cls, "")

    @classmethod
    def refuse_short_budget(cls, cfg, done: int, run_dir: Path) -> None:
        budget = getattr(cfg, cls.BUDGET)
        if budget < done:
            raise ValueError(f"--{cls.BUDGET} {budget} is below the {done} {cls.UNIT}s {run_dir} has done")

    def continued(self, state: dict, what: str, repair: bool = True):
        """Load a checkpoint's ``state`` into this freshly built trainer (closing it and naming
        ``what`` the checkpoint was checked against, if they do not fit), then, unless ``repair``
        is False (an evaluation or a load: they read a run and never write to it), let the log catch
        up with a kill between the checkpoint's replacement and the log's rewrite."""
        try:
            self.load_state_dict(state)
        except (RuntimeError, KeyError, ValueError, TypeError) as exc:
            self.close()
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise runio.RunDirError(f"{self.run_dir / runio.CHECKPOINT} does not match {what}: {first}") from exc
        if repair:
            runio.repair_log(self.run_dir, self.history, self._plot)
        return self

    def save(self) -> None:
        """Checkpoint atomically, and remember where the checkpoint on disk stands."""
        runio.atomic_torch_save(self.state_dict(), self.run_dir / runio.CHECKPOINT)
        self.saved()

    def saved(self) -> None:
        """Where the checkpoint on disk stands, for the divergence message (the trainer's counters)."""

    def claim(self, overwrite: bool, resume_hint: str) -> None:
        """A new run's folder: refuse one that holds a run unless ``overwrite``, and remember what
        it holds, which :meth:`run` removes when the new run starts (never before it is built)."""
        self._replaces = tuple(runio.claim_run_dir(self.run_dir, overwrite, RUN_FILES, resume_hint))
        self._fresh = True  # a new run: one that fails before its first checkpoint leaves nothing behind

    def run(self, meta: dict, train):
        """Start the run folder (``config.json``, ``run.json`` with ``meta``; the files of a run it
        replaces are removed first) and ``train()``; a divergence stops the run with
        ``diverged.json`` and names the checkpoint that is kept."""
        import dataclasses

        runio.remove_run_files(self.run_dir, self._replaces)
        self._replaces = ()
        # a kill mid-write leaves a run file's temporary copy (a checkpoint's is the size of the
        # replay buffer); under the run's lock no write is under way, so any left is stale
        for name in (*(f + ".tmp" for f in RUN_FILES), "curve.png.tmp.png"):
            with contextlib.suppress(OSError):
                (self.run_dir / name).unlink()
        runio.start_run_dir(self.run_dir, dataclasses.asdict(self.cfg), meta)
        try:
            return train()
        except guards.DivergedError as err:
            raise guards.stopped(err, self.run_dir, self.UNIT, self.last_saved(), self.kept_note()) from None
        except Exception:
            self._forget_unstarted()
            raise

    def _forget_unstarted(self) -> None:
        """A new run that failed (an error, not an interrupt) before it checkpointed or logged
        anything: remove what its start wrote (config, run.json, TensorBoard's first events), so that
        the same command, once the cause is fixed, starts afresh instead of finding "a run" there.
        A resumed run, or one with a checkpoint or a logged row, is left as it is."""
        if not getattr(self, "_fresh", False):
            return
        if any((self.run_dir / f).exists() for f in (runio.CHECKPOINT, "progress.csv", "final.json", guards.MARKER)):
            return
        runio.remove_run_files(self.run_dir, [f for f in RUN_FILES if (self.run_dir / f).exists()])

    def last_saved(self) -> int:
        return 0

    def kept_note(self) -> str | None:
        """What the divergence message says is kept, where it is not the last checkpoint's unit."""
        return None

    def close_parts(self) -> None:
        """Close what the trainer holds besides its lock (envs, worker processes)."""

    def close(self) -> None:
        """Close the trainer's parts and free the run directory's lock (idempotent)."""
        self.close_parts()
        if getattr(self, "_lock", None) is not None:
            self._lock.release()
