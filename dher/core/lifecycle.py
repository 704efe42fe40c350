"""What both trainers (online and offline) do over a run's life, written once: the log of each
evaluation row (:class:`RunLog`).  The run folder's start, lock, checkpoint and resume checks are
:mod:`dher.core.runio`'s functions, which both trainers call in the same order; divergence is
:mod:`dher.core.guards`."""

from __future__ import annotations

from pathlib import Path

from . import guards, runio


class RunLog:
    """What both trainers do with each evaluation row, in this order: append it to the history,
    checkpoint (``save``), clear a stale divergence marker, rewrite ``progress.csv``, redraw
    ``curve.png`` and log it to TensorBoard (purging, on resume, events after the checkpoint at
    step ``start``).  A context manager: TensorBoard is closed however the loop ends."""

    def __init__(self, run_dir: Path, tensorboard: bool, start: int, step_key: str, plot):
        self.run_dir, self.step_key, self.plot = run_dir, step_key, plot
        self.tb = runio.TensorBoard(run_dir, tensorboard, start)

    def record(self, history: list[dict], row: dict, save) -> None:
        history.append(row)
        save()
        guards.clear(self.run_dir)
        runio.write_csv(self.run_dir / "progress.csv", history)
        self.plot(history)
        self.tb.log(row, row[self.step_key])

    def close(self) -> None:
        self.tb.close()

    def __enter__(self) -> "RunLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
