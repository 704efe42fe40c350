"""Divergence guards: a run whose numbers stop being finite stops, says where, and is marked.

A diverged run must never enter a table as a score.  Every learner update, every collected
episode and every evaluation passes its numbers through :func:`check_finite`; the first
non-finite value (or a critic estimate beyond ``q_limit``, a finite explosion such as a learning
rate of 1e6 produces) raises :class:`DivergedError` naming what and where.  The trainers catch
it once, write ``diverged.json`` into the run directory (the last good checkpoint is never
overwritten: checkpoints are only written after a finished epoch or evaluation) and re-raise;
the CLI prints one line and exits with :data:`EXIT_DIVERGED`.  Reports read the marker with
:func:`diverged` and print "diverged" instead of a number.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

MARKER = "diverged.json"
EXIT_DIVERGED = 3


class DivergedError(RuntimeError):
    """The run produced a non-finite (or exploding) number; the message says what and where."""

    def __init__(self, what: str, where: str, detail: str = ""):
        self.what, self.where, self.detail = what, where, detail
        super().__init__(f"diverged at {where}: {what}" + (f" ({detail})" if detail else ""))


def _bad(value: Any) -> bool:
    arr = np.asarray(value)
    if arr.dtype.kind not in "fc":
        return False
    return not bool(np.isfinite(arr).all())


def check_finite(where: str, **values: Any) -> None:
    """Raise :class:`DivergedError` if any of ``values`` (scalars or arrays) is not finite."""
    for name, value in values.items():
        if value is not None and _bad(value):
            arr = np.asarray(value, dtype=np.float64)
            n_bad = int((~np.isfinite(arr)).sum())
            desc = f"{name} is {float(arr.flat[np.flatnonzero(~np.isfinite(arr))[0]])}"
            if arr.size > 1:
                desc = f"{name} has {n_bad} non-finite of {arr.size} values"
            raise DivergedError(desc, where)


def check_metrics(where: str, metrics: Mapping[str, float], q_limit: float | None = None) -> None:
    """Every metric finite, and ``|q_mean|`` and ``|target_mean|`` within ``q_limit``."""
    for k, v in metrics.items():
        if isinstance(v, float) and not math.isfinite(v):
            others = ", ".join(f"{kk}={vv:.4g}" for kk, vv in metrics.items() if kk != k and isinstance(vv, float))
            raise DivergedError(f"{k} is {v}", where, others)
    if q_limit is not None:
        for k in ("q_mean", "target_mean"):
            v = metrics.get(k)
            if v is not None and abs(v) > q_limit:
                raise DivergedError(f"|{k}| = {abs(v):.4g} exceeds q_limit {q_limit:.4g}", where,
                                    f"critic_loss={metrics.get('critic_loss', float('nan')):.4g}")


def modules_finite(owner: Any) -> bool:
    """Whether every parameter of every ``torch.nn.Module`` attribute of ``owner`` is finite."""
    import torch

    mods = [m for m in vars(owner).values() if isinstance(m, torch.nn.Module)]
    return all(bool(torch.isfinite(p).all()) for m in mods for p in m.parameters())


def diverged_on_error(where: str, owner: Any, exc: BaseException) -> None:
    """Raise :class:`DivergedError` from a torch error that non-finite weights caused (e.g.
    ``normal expects all elements of std >= 0.0``); return if the weights are finite (a real bug)."""
    if not modules_finite(owner):
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DivergedError("network weights are not finite", where, f"torch: {first}") from exc


def mark(run_dir: Path, err: DivergedError, **extra: Any) -> None:
    """Write ``diverged.json`` (what, where, and e.g. the last good epoch) into ``run_dir``."""
    from .runio import write_json

    write_json(Path(run_dir) / MARKER, {"diverged": True, "what": err.what, "where": err.where,
                                        "detail": err.detail, **extra})


def stopped(err: DivergedError, run_dir: Path, unit: str, good: int, kept: str | None = None) -> DivergedError:
    """Mark ``run_dir`` as diverged (``diverged.json`` with ``last_good_<unit>``) and return the
    error to raise: its place names the run and it says which checkpoint was kept (``kept``, when
    the caller knows better: e.g. a checkpoint of pretraining before any counted step)."""
    mark(run_dir, err, **{f"last_good_{unit}": good})
    kept = kept or (f"the last good checkpoint ({unit} {good}) is kept" if good
                    else f"no {unit} had been checkpointed, so there is no checkpoint")
    return DivergedError(err.what, f"{err.where} of {run_dir}", f"{err.detail + '; ' if err.detail else ''}{kept}")


def clear(run_dir: Path) -> None:
    (Path(run_dir) / MARKER).unlink(missing_ok=True)


def diverged(run_dir: Path) -> dict | None:
    """The divergence record of a run directory, or None for a run that did not diverge."""
    p = Path(run_dir) / MARKER
    if not p.exists():
        return None
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return {"diverged": True, "what": "unreadable diverged.json", "where": "?"}
