"""Tables and figures from run directories (``dher plots KIND RUN... --out FILE``, or
``python -m dher.plots``); a RUN is a run folder or a ``dher compare`` output folder (its runs).

- ``curves``: a logged column (``--key``; default test success, offline runs their score) per
  epoch, median and quartiles over the seeds of each label (Figure 4's layout);
- ``table``: the final value, mean and standard deviation over seeds, and the last-5 mean;
- ``table4``: the paper's Table 4 over several tasks, each variant's final mean success and its
  ratio to the best on that task (``--evals``: score each seed by its 100-episode evaluation);
- ``seeds``: per seed, final success, last 5 epochs, first epochs at 0.5 and 0.9, Q and the gap;
- ``paired`` / ``paired-first``: each label against ``--baseline`` seed by seed, with 95 % t
  intervals (the last-5 mean; the first epoch at 0.5 and 0.9, over a ``--window`` moving mean);
- ``verdicts``: each claim (higher final success, fewer epochs to 0.5 and 0.9) against
  ``--baseline`` (and ``--also-baseline``) judged supported / not supported / open by a fixed
  rule, pending until a variant has its ``--planned`` pairs;
- ``figure2`` / ``figure2-table``: the paper's Figure 2, value estimate against Monte-Carlo
  return per epoch, and its final values and gaps.

An unfinished or diverged run is never a final score: each table leaves it out and says so.
Offline runs: ``curves`` and ``table`` here; Table 7 and Figure 6 are ``python -m
dher.offline.report``."""

from __future__ import annotations

import argparse
import csv
import json
import os
from collections import defaultdict
from pathlib import Path

import numpy as np

from .core.guards import diverged
from .core.runio import is_offline_config as is_offline  # an offline run's config names its dataset
from .core.runio import check_report_out, listed, log_digest, read_csv, run_folders_in, save_figure, write_report


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def x_key(rows: list[dict]) -> str:
    """The log's clock: ``epoch`` online, ``step`` (gradient steps) offline."""
    return "epoch" if rows and "epoch" in rows[0] else "step"


def _config(run: Path) -> dict:
    """A run's ``config.json`` as written (:func:`_as_ran` reads it as a resume would)."""
    return json.loads((run / "config.json").read_text())


#: The column an offline run's report shows by default: its best-founded score first.
OFFLINE_KEYS = ("score_dataset_ref", "score_local_ref", "score_d4rl_ref", "return_mean")


def default_key(runs: list[Path]) -> str:
    """``test_success`` for online runs; for offline runs the first of :data:`OFFLINE_KEYS` they log."""
    cfgs = [_config(r) for r in runs if r.suffix != ".json"]
    if not cfgs or not all(is_offline(c) for c in cfgs):
        return "test_success"
    logged = set().union(*(set(rows[0]) for rows in (_rows(r) for r in runs if r.suffix != ".json") if rows))
    return next((k for k in OFFLINE_KEYS if k in logged), "return_mean")


def label_of(run: Path) -> str:
    cfg = _config(run)
    if is_offline(cfg):
        from .offline.methods import LABELS
        from .offline.report import _method_of

        method = _method_of(cfg) or str(cfg.get("algo", "?"))
        return LABELS.get(method, method)
    from .corrections import REGISTRY
    from .replay.selectors import REGISTRY as SELECTORS

    parts = [cfg.get("algo", "ddpg").upper()]
    selector = cfg.get("selector", "uniform")
    if SELECTORS.get(selector, selector) is not None:  # the plain sampler goes unnamed
        parts.append(selector.upper())
    corr = cfg.get("correction", "her")
    parts.append(REGISTRY[corr].label(cfg) if corr in REGISTRY else str(corr).upper())
    strategy = cfg.get("replay_strategy", "future")
    if strategy != "future":  # the reference HER's strategy goes unnamed
        parts[-1] += " (no relabelling)" if strategy == "none" else f" ({strategy} goals)"
    return " + ".join(parts)


#: Config fields runs of one label may differ in: the seed, where and how a run was kept and shown,
#: and the options proven bit-identical (env procs, lean step); the budget (a shorter run is cut).
SAME_LABEL_MAY_DIFFER = ("seed", "run_dir", "progress", "tensorboard", "torch_threads", "env_procs", "lean_env",
                         "epochs")


def labels_of(runs: list[Path]) -> dict[Path, str]:
    """Each run's label: :func:`label_of`, prefixed by its env when the runs span several envs, so
    that runs of different envs never share a line.  Runs sharing a label must share their settings
    (other than :data:`SAME_LABEL_MAY_DIFFER`, and notes: keys starting with ``_``, such as a
    reconstructed run's ``_note``): seeds of one setting are averaged, different settings are
    refused, naming the field, never averaged silently."""
    from .offline.datasets import dataset_name

    cfgs = {r: _config(r) for r in runs if r.suffix != ".json"}

    def task(c: dict) -> str:  # offline: the dataset (an env has several)
        return dataset_name(c["dataset"]) if is_offline(c) else str(c.get("env_id"))

    envs = {task(c) for c in cfgs.values()}
    out, first = {}, {}
    for run, cfg in cfgs.items():
        label = label_of(run)
        if len(envs) > 1:
            label = f"{task(cfg)}: {label}"
        out[run] = label
        if label in first:
            other_run, other = first[label]
            ran, ran_other = _as_ran(cfg, run), _as_ran(other, other_run)
            if (ran is cfg) != (ran_other is other):  # one reads, one does not: compare both as written
                ran, ran_other = cfg, other
            diff = sorted(k for k in set(ran) | set(ran_other)
                          if k not in SAME_LABEL_MAY_DIFFER and not k.startswith("_") and ran.get(k) != ran_other.get(k))
            if diff:
                k = diff[0]
                raise ValueError(f"{other_run} and {run} share the label {label!r} but differ in {k} "
                                 f"({ran_other.get(k)!r} and {ran.get(k)!r}): report them separately")
        else:
            first[label] = (run, cfg)
    return out


def _as_ran(raw: dict, run: Path) -> dict:
    """A stored config as the run ran it: read as a resume reads it (fields added since filled with
    what an earlier version did, the rest with their defaults), so that a seed written before a
    field existed and one written after compare on what they did, not on the field's absence.  A
    config that does not read (a hand-made one) is compared as written."""
    kept = {k: v for k, v in raw.items() if not k.startswith("_")}
    import dataclasses

    try:
        if is_offline(kept):
            from .offline.train import OfflineConfig, stored_config

            return dataclasses.asdict(OfflineConfig(**stored_config(dict(kept))))
        from .online.train import RETIRED, config_from_dict

        ran = dataclasses.asdict(config_from_dict(dict(kept), run / "config.json"))
        return {**ran, **{k: kept[k] for k in RETIRED if k in kept}}  # a retired field still tells runs apart
    except (TypeError, ValueError):
        return raw


def _diag_groups(runs: list[Path]) -> tuple[dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]], dict[str, int]]:
    """Per label: epochs, and Q and Monte-Carlo return as (seeds, epochs) arrays, cut to the
    shortest run of the label; and per label the diverged runs left out (their last epochs are no
    estimates)."""
    left_out: dict[str, int] = defaultdict(int)
    raw: dict[str, list[list[dict]]] = defaultdict(list)
    labels = labels_of(runs)
    for run in runs:
        if diverged(run):
            left_out[labels[run]] += 1
            continue
        rows = _rows(run)
        if rows:
            raw[labels[run]].append(rows)
    groups = {}
    for label, seeds in raw.items():
        n = min(len(rows) for rows in seeds)
        groups[label] = (np.array([r["epoch"] for r in seeds[0][:n]]),
                         np.array([[r["diag_q"] for r in rows[:n]] for rows in seeds], float),
                         np.array([[r["diag_return"] for r in rows[:n]] for rows in seeds], float))
    return groups, left_out


def figure2(runs: list[Path], out: Path) -> None:
    """Paper Figure 2: one panel per label, the critic's value of the replayed pairs and their
    Monte-Carlo return per epoch; with several seeds, the mean over seeds and its min-max band."""
    plt = _plt()
    groups, left_out = _diag_groups(runs)
    fig, axes = plt.subplots(1, len(groups), figsize=(5 * len(groups), 3.6), sharey=True, squeeze=False)
    for ax, (label, (ep, q, ret)) in zip(axes[0], groups.items()):
        for arr, name in ((q, "value estimate Q(s, g, a)"), (ret, "Monte-Carlo return")):
            line, = ax.plot(ep, arr.mean(0), label=name, marker="o" if len(ep) == 1 else None)  # one epoch: a dot
            if len(arr) > 1:
                ax.fill_between(ep, arr.min(0), arr.max(0), color=line.get_color(), alpha=0.2)
        seeds = f" ({len(q)} seeds)" if len(q) > 1 else ""
        if left_out[label]:
            seeds += f" ({left_out[label]} diverged, left out)"
        ax.set(title=label + seeds, xlabel="epoch")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("discounted value")
    axes[0][0].legend()
    fig.tight_layout()
    save_figure(fig, out)
    plt.close(fig)


def figure2_table(runs: list[Path], out: Path) -> str:
    """Markdown: per label, the last epoch's Q, return and overestimation gap Q - return (mean
    +- std over seeds), and the gap averaged over all epochs."""
    lines = ["| run | seeds | epochs | final Q | final return | final gap Q - return | gap over all epochs |",
             "|---|---|---|---|---|---|---|"]

    def ms(x):
        return f"{np.mean(x):.2f} +- {np.std(x):.2f}"

    groups, left_out = _diag_groups(runs)
    for label, (ep, q, ret) in groups.items():
        gap = q - ret
        div = f" ({left_out[label]} diverged, left out)" if left_out[label] else ""
        lines.append(f"| {label} | {len(q)}{div} | {int(ep[-1])} | {ms(q[:, -1])} | {ms(ret[:, -1])} | {ms(gap[:, -1])} | "
                     f"{ms(gap.mean(1))} |")
    text = "\n".join(lines) + "\n"
    write_report(out, text)
    return text


def tail_mean(rows: list[dict], key: str, last: int) -> float:
    """Mean of ``key`` over the last ``last`` epochs that have it: an empty cell (NaN; e.g. the
    diagnostic's gap on original-goal pairs in an epoch that drew none) is skipped, so one such
    epoch does not blank the run; NaN if none of them has it.  Infinities are kept."""
    vals = [float(r[key]) for r in rows[-last:] if key in r and not np.isnan(float(r[key]))]
    return float(np.mean(vals)) if vals else float("nan")


def _rows(run: Path) -> list[dict]:
    p = run / "progress.csv"
    return read_csv(p) if p.exists() else []


def shortest_budgets(runs: list[Path], labels: dict[Path, str]) -> dict[str, int]:
    """Per label, the last epoch (step, offline) of its shortest finished run: runs of one label
    may differ in budget (:data:`SAME_LABEL_MAY_DIFFER`), and a table compares them at the same
    epoch, so the longer ones are cut there (:func:`cut_to`), never averaged at their own ends."""
    out: dict[str, int] = {}
    for run in runs:
        if run.suffix == ".json" or diverged(run):
            continue
        rows = _rows(run)
        if not rows or unfinished(run, rows) or not _has_clock(rows):
            continue
        end = int(rows[-1][x_key(rows)])
        out[labels[run]] = min(out.get(labels[run], end), end)
    return out


def cut_to(rows: list[dict], end: int | None) -> list[dict]:
    """The rows up to epoch (step) ``end`` (all of them for None)."""
    if end is None or not rows or not _has_clock(rows):
        return rows
    clock = x_key(rows)
    return [r for r in rows if int(r[clock]) <= end]


def _has_clock(rows: list[dict]) -> bool:
    """Whether every row logs a finite epoch (step, offline): a log without one cannot be cut."""
    clock = x_key(rows)
    return all(clock in r and np.isfinite(float(r[clock])) for r in rows)


def unfinished(run: Path, rows: list[dict]) -> str | None:
    """``"epoch k of N"`` (``"step k of N"`` offline) for a run whose log ends before its budget
    (``epochs`` / ``steps`` of its config): still training, or cut off.  Its last row is no final
    score, and a level it has not reached yet is not "never": the tables leave such a run out and
    say so.  None for a finished run (or one with no log, or a config without a budget)."""
    if not rows or run.suffix == ".json":
        return None
    clock = x_key(rows)
    cfg = _config(run)
    budget = cfg.get("epochs" if clock == "epoch" else "steps")
    done = rows[-1].get(clock)
    if budget is None or done is None or int(done) >= int(budget):
        return None
    return f"{clock} {int(done)} of {int(budget)}"


def curves(runs: list[Path], out: Path, key: str | None = None) -> None:
    """Median and quartiles over the seeds of each label.  Diverged runs are left out of the
    curves (their last epochs are not scores) and counted in the legend."""
    plt = _plt()
    key = key or default_key(runs)
    groups: dict[str, list[list[float]]] = defaultdict(list)
    clocks: dict[str, list[float]] = {}
    n_div: dict[str, int] = defaultdict(int)
    labels = labels_of(runs)
    xk = "epoch"
    for run in runs:
        if diverged(run):
            n_div[labels[run]] += 1
            groups.setdefault(labels[run], [])
            continue
        rows = _rows(run)
        if rows and key in rows[0]:
            xk = x_key(rows)
            groups[labels[run]].append([r[key] for r in rows])
            clocks.setdefault(labels[run], [r[xk] for r in rows])
    if not any(groups.values()) and not n_div:  # an empty figure, said to be written, helped no one
        empty = [str(r) for r in runs if not _rows(r)]
        raise ValueError(f"nothing to draw: no run has logged {key} yet" + (
            f" ({listed(empty)} {'has' if len(empty) == 1 else 'have'} no logged epoch)" if empty else ""))
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, series in groups.items():
        note = f", {n_div[label]} diverged" if n_div[label] else ""
        if not series:
            ax.plot([], [], label=f"{label} (all {n_div[label]} diverged)")
            continue
        n = min(len(s) for s in series)
        arr = np.array([s[:n] for s in series])
        x = np.array(clocks[label][:n])
        ax.plot(x, np.median(arr, 0), label=f"{label} ({_seeds(len(series))}{note})",
                marker="o" if len(x) == 1 else None)  # one epoch: a dot, not an invisible line
        ax.fill_between(x, np.percentile(arr, 25, 0), np.percentile(arr, 75, 0), alpha=0.2)
    ax.set(xlabel="epoch" if xk == "epoch" else "gradient step", ylabel=key.replace("_", " "),
           ylim=(-0.02, 1.02) if "success" in key else None)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, out)
    plt.close(fig)


def table(runs: list[Path], out: Path, key: str | None = None, last: int = 5) -> str:
    """Markdown table per label: the final ``key`` (mean +- std over seeds, and per seed) and the
    mean over seeds of each run's mean over its last ``last`` epochs (less noisy than one epoch's
    10 test episodes).  A diverged run is listed as ``diverged@<where>`` among the seeds and left
    out of the means, which say over how many seeds they are."""
    key = key or default_key(runs)
    clock = "epochs" if key in ("test_success",) or not all(
        is_offline(_config(r)) for r in runs) else "steps"
    finals: dict[str, list[float]] = defaultdict(list)
    tails: dict[str, list[float]] = defaultdict(list)
    epochs: dict[str, list[int]] = defaultdict(list)
    cells: dict[str, list[str]] = defaultdict(list)
    labels = labels_of(runs)
    ends = shortest_budgets(runs, labels)
    cut: dict[str, bool] = defaultdict(bool)
    scored: dict[str, list[bool]] = defaultdict(list)  # offline: whether each seed's final is its final.json's
    counts: dict[str, list[int]] = defaultdict(list)  # each seed's rows (epochs or evaluations) read
    for run in runs:
        label = labels[run]
        div = diverged(run)
        if div:
            cells[label].append(f"diverged ({div.get('where', '?').split(' of ')[0]})")
            continue
        rows = _rows(run)
        if not rows:
            cells[label].append("no epoch")
            continue
        if key not in rows[-1]:  # a column this run does not log (e.g. DH's m for HER)
            cells[label].append("-")
            continue
        short = unfinished(run, rows)
        if short:
            cells[label].append(f"unfinished ({short})")
            continue
        kept = cut_to(rows, ends.get(label))
        cut[label] |= len(kept) < len(rows)
        final = _final_score(run, kept, key) if len(kept) == len(rows) else None
        if is_offline(_config(run)):
            scored[label].append(final is not None)
        rows = kept
        finals[label].append(float(rows[-1][key]) if final is None else final)
        tails[label].append(tail_mean(rows, key, last))
        counts[label].append(len(rows))
        epochs[label].append(int(rows[-1][x_key(rows)]))
        cells[label].append(f"{finals[label][-1]:.2f}")
    lines = [f"| variant | seeds | {clock} | final {key} (mean +- std) | per seed | last {last} {'epochs' if clock == 'epochs' else 'evaluations'} (mean +- std) |",
             "|---|---|---|---|---|---|"]
    for label, per_seed in cells.items():
        vals, t = finals[label], tails[label]
        if all(c == "-" for c in per_seed):
            continue  # the label does not log this column
        n_bad = len(per_seed) - len(vals)
        seeds = f"{len(per_seed)}" + (f" ({n_bad} diverged, empty or unfinished)" if n_bad else "")
        if vals:
            mean = f"{np.mean(vals):.3f} +- {np.std(vals):.3f}" + (f" over {len(vals)}" if n_bad else "")
            tail = f"{np.mean(t):.3f} +- {np.std(t):.3f}"
            ep = str(min(epochs[label])) + (" (longer runs cut here)" if cut[label] else "")
            if min(counts[label]) < last:  # fewer rows than the window: the mean is over all of them
                tail += f" (all {min(counts[label])})"
        else:
            mean = tail = "no finished run"
            ep = "-"
        lines.append(f"| {label} | {seeds} | {ep} | {mean} | " + ", ".join(per_seed) + f" | {tail} |")
    if any(scored.values()):
        n_final, n_all = sum(map(sum, scored.values())), sum(map(len, scored.values()))
        lines += ["", f"Offline runs: 'final' is a run's final evaluation (`final.json`, its `final_episodes` episodes; "
                      f"{n_final} of {n_all} seeds have one), as Table 7 reads it; the last {last} evaluations are those "
                      "during training (`eval_episodes` each)" + ("; a seed without a final evaluation of its last step "
                                                                  "gives its last one during training" if n_final < n_all
                                                                  else "") + "."]
    text = "\n".join(lines) + "\n"
    write_report(out, text)
    return text


def _final_score(run: Path, rows: list[dict], key: str) -> float | None:
    """An offline run's final evaluation of ``key`` (``final.json``) when it scores the step the
    log ends at; None otherwise (an online run, none written yet, one of an earlier step)."""
    path = run / "final.json"
    if not rows or "step" not in rows[-1] or not path.exists():
        return None
    try:
        final = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(final, dict) or key not in final or final.get("step") != int(rows[-1]["step"]):
        return None
    value = final[key]  # null: a score that was not finite (runio.dumps writes NaN as null)
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else float("nan")


#: Two-sided 95 % quantiles of Student's t for 1..30 degrees of freedom (beyond: 2.0, a bit wide).
T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def paired_interval(diff) -> tuple[float, float, float]:
    """Mean of per-seed differences and its two-sided 95 % t interval (nan without 2 seeds)."""
    d = np.asarray(diff, float)
    if len(d) < 2:
        return (float(d.mean()) if len(d) else float("nan")), float("nan"), float("nan")
    half = (T975[len(d) - 2] if len(d) - 1 <= len(T975) else 2.0) * d.std(ddof=1) / np.sqrt(len(d))
    return float(d.mean()), float(d.mean() - half), float(d.mean() + half)


def summary_tails(path: Path, key: str, last: int) -> list[tuple[str, int, float]]:
    """(label, seed, value) of the entries of a run-summary file that give ``key`` over the last
    ``last`` epochs.  Such a file stands in for runs whose per-epoch logs are gone but whose
    per-seed tail means were kept: ``{"summaries": [{"label": ..., "seed": ..., "last": ...,
    "values": {key: value, ...}, "source": ...}, ...]}``; an entry over another number of epochs
    is refused, not mixed in."""
    try:
        entries = json.loads(path.read_text())["summaries"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a run-summary file ({exc})") from exc
    out = []
    for e in entries:
        if key not in e.get("values", {}):
            continue
        if int(e["last"]) != last:
            raise ValueError(f"{path}: {e['label']} seed {e['seed']} gives the last {e['last']} epochs, not {last}")
        out.append((str(e["label"]), int(e["seed"]), float(e["values"][key])))
    return out


def _seed(run: Path) -> int:
    return int(_config(run)["seed"])


#: The fields that set how much a run learns from (its budget): runs compared seed by seed across
#: variants must share them, or a difference measures the budget as much as the variant.
BUDGET_FIELDS = ("epochs", "n_cycles", "n_batches", "batch_size", "n_workers", "rollouts_per_worker", "buffer_size",
                 "buffer_per_worker", "n_test_rollouts")


def budget_differences(runs: list[Path]) -> dict[str, list[str]]:
    """Of :data:`BUDGET_FIELDS`, those in which ``runs`` differ, with the values seen."""
    seen: dict[str, set[str]] = defaultdict(set)
    for run in runs:
        if run.suffix == ".json":
            continue
        ran = _as_ran(_config(run), run)
        for k in BUDGET_FIELDS:
            seen[k].add(str(ran.get(k)))
    return {k: sorted(v, key=lambda x: (len(x), x)) for k, v in seen.items() if len(v) > 1}


def refuse_other_budgets(runs: list[Path], labels: dict[Path, str], ends: dict[str, int] | None = None) -> None:
    """Seed-paired measures compare variants at one budget: variants whose runs differ in a budget
    field (:data:`BUDGET_FIELDS`) are refused, naming the field.  Epochs are compared where each
    variant is read, its shortest finished seed's end (its longer seeds are cut there,
    :func:`shortest_budgets`, or ``ends`` where the caller has them); the other fields are one per
    variant already (:func:`labels_of`)."""
    by_label: dict[str, list[Path]] = defaultdict(list)
    for run in runs:
        if run.suffix != ".json":
            by_label[labels[run]].append(run)
    if len(by_label) < 2:
        return
    firsts = {label: group[0] for label, group in by_label.items()}
    diff = {k: v for k, v in budget_differences(list(firsts.values())).items() if k != "epochs"}
    if diff:
        k = next(iter(diff))
        which = {label: _as_ran(_config(r), r).get(k) for label, r in firsts.items()}
    else:
        k, which = "epochs", ends if ends is not None else shortest_budgets(runs, labels)  # each variant's epoch
        if len(set(which.values())) < 2:
            return
    shown = ", ".join(f"{label}: {v}" for label, v in which.items())
    raise ValueError(f"the variants differ in {k} ({shown}): a seed-paired difference would measure the budget "
                     "as much as the variant; compare runs of one budget")


def per_seed(runs: list[Path], measure, labels: dict[Path, str] | None = None) -> tuple[dict, dict[str, int]]:
    """``{label: {seed: measure(run, rows)}}`` over the finished runs, and per label how many runs
    were left out: diverged, empty or unfinished ones (an unfinished run's "never" is not yet
    known), and those whose ``measure`` is None (it cannot be measured on them)."""
    labels = labels or labels_of(runs)
    ends = shortest_budgets(runs, labels)  # seeds of one label are measured at one budget
    refuse_other_budgets(runs, labels, ends)
    got: dict[str, dict[int, object]] = defaultdict(dict)
    left_out: dict[str, int] = defaultdict(int)
    for run in runs:
        rows = _rows(run)
        value = (None if diverged(run) or not rows or unfinished(run, rows)
                 else measure(run, cut_to(rows, ends.get(labels[run]))))
        if value is None:
            left_out[labels[run]] += 1
        else:
            got[labels[run]][_seed(run)] = value
    return got, left_out


def seed_tails(runs: list[Path], key: str, last: int) -> tuple[dict[str, dict[int, float]], dict[str, int]]:
    """Per label and seed, the mean ``key`` over the last ``last`` epochs (:func:`per_seed`; a
    ``.json`` path among ``runs`` is a run-summary file, :func:`summary_tails`, whose seeds count
    as they are)."""
    folders = [r for r in runs if r.suffix != ".json"]
    tails, left_out = per_seed(folders, lambda run, rows: tail_mean(rows, key, last) if key in rows[-1] else None,
                               labels_of(runs))
    for path in [r for r in runs if r.suffix == ".json"]:
        for label, seed, value in summary_tails(path, key, last):
            tails[label][seed] = value
    return tails, left_out


def seed_firsts(runs: list[Path], key: str, levels: tuple[float, ...], window: int) -> tuple[dict, dict[str, int]]:
    """Per label and seed, ``{level: first epoch at it or None}`` (:func:`first_epoch_at`); a run
    that never measured ``key`` (an env reporting no success logs NaN) is left out, never counted
    as "never reached"."""
    def firsts(run, rows):
        vals = [float(r[key]) for r in rows if key in r]
        if not vals or all(np.isnan(v) for v in vals):
            return None
        return {lv: first_epoch_at(rows, key, lv, window) for lv in levels}

    return per_seed(runs, firsts)


def sign_count(pairs: list[tuple[int | None, int | None]]) -> tuple[int, int, int, int]:
    """Of (variant, baseline) first epochs (None: never reached): how many seeds the variant was
    earlier (fewer epochs, or it alone reached the level), the same, later (more epochs, or only
    the baseline reached it), and never (neither did)."""
    earlier = sum(1 for v, b in pairs if v is not None and (b is None or v < b))
    later = sum(1 for v, b in pairs if b is not None and (v is None or v > b))
    same = sum(1 for v, b in pairs if v is not None and v == b)
    never = sum(1 for v, b in pairs if v is None and b is None)
    return earlier, same, later, never



def labelled(name: str, labels, finished: str = "") -> str:
    """The label ``name`` means among ``labels``: itself, or the one whose variant it names
    (``her`` for ``DDPG + HER``, as ``dher compare --variants`` names it; ``--baseline her`` was
    refused among labels it plainly meant)."""
    if name in labels:
        return name
    tail = [lab for lab in labels if lab.lower().split(" + ", 1)[-1] == name.lower().replace("_", " ")]
    if len(tail) == 1:
        return tail[0]
    raise ValueError(f"no {finished}run labelled {name!r} among {sorted(labels) or 'none'}")

def paired(runs: list[Path], out: Path, key: str, baseline: str = "DDPG + HER", last: int = 5) -> str:
    """Markdown table of each label against ``baseline``, seed by seed: the difference (label minus
    baseline) of each seed's mean ``key`` over its last ``last`` epochs, its mean over the seeds
    both have, the 95 % t interval of that mean, and on how many seeds the label is below.  Runs of
    one seed share the env's random stream, so pairing by seed removes the seed's own difficulty
    (on RiskyLine one seed's gaps are twice the others' for every variant).  Diverged or empty
    runs, and unfinished ones (:func:`unfinished`), are left out and counted.  A ``.json`` path among ``runs`` is a run-summary file
    (:func:`summary_tails`): its seeds' tail means are used as they are."""
    tails, left_out = seed_tails(runs, key, last)
    baseline = labelled(baseline, tails)
    base = tails[baseline]
    lines = [f"Each seed's mean {key} over its last {last} epochs, minus {baseline}'s of the same seed.\n",
             f"| variant | seeds | {baseline} | variant | difference (mean, 95 % t interval) | seeds below | per seed |",
             "|---|---|---|---|---|---|---|"]
    for label, vals in tails.items():
        if label == baseline:
            continue
        seeds = sorted(set(vals) & set(base))
        d = [vals[s] - base[s] for s in seeds]
        note = f" ({left_out[label]} left out)" if left_out[label] else ""
        if not seeds:
            lines.append(f"| {label} | 0{note} | - | - | no seed in common | - | - |")
            continue
        mean, lo, hi = paired_interval(d)
        lines.append(f"| {label} | {len(seeds)}{note} | {np.mean([base[s] for s in seeds]):.3f} | "
                     f"{np.mean([vals[s] for s in seeds]):.3f} | {mean:+.3f} "
                     f"{f'[{lo:+.3f}, {hi:+.3f}]' if len(d) > 1 else '(one pair: no interval)'} | "
                     f"{sum(x < 0 for x in d)} of {len(d)} | " + ", ".join(f"{x:+.2f}" for x in d) + " |")
    text = "\n".join(lines) + "\n"
    write_report(out, text)
    return text


def _percent(ratio: float) -> str:
    """A ratio to the best as a percentage; '-' where it is undefined (the best scored 0)."""
    return "-" if ratio != ratio else f"{100 * ratio:.1f}%"


def _seeds(n: int) -> str:
    return f"{n} seed" if n == 1 else f"{n} seeds"


#: The paper's Table 4 (final mean success rate over 6 seeds), keyed by task family.
PAPER_TABLE4 = {
    "FetchPush": {"HER": 0.996, "ARCHER": 0.994, "FILTERED": 0.997, "BHER": 0.995, "DH": 0.996},
    "FetchSlide": {"HER": 0.549, "ARCHER": 0.632, "FILTERED": 0.554, "BHER": 0.613, "DH": 0.628},
    "FetchPickAndPlace": {"HER": 0.811, "ARCHER": 0.932, "FILTERED": 0.897, "BHER": 0.864, "DH": 0.918},
    "HandManipulateBlock": {"HER": 0.454, "ARCHER": 0.189, "FILTERED": 0.444, "BHER": 0.51, "DH": 0.56},
    "HandManipulateEgg": {"HER": 0.136, "ARCHER": 0.011, "FILTERED": 0.119, "BHER": 0.113, "DH": 0.174},
    "HandManipulatePen": {"HER": 0.173, "ARCHER": 0.146, "FILTERED": 0.171, "BHER": 0.186, "DH": 0.232},
}


def expand_runs(paths: list[Path]) -> list[Path]:
    """Run directories from run directories or ``dher compare`` folders (their ``runs.json``), each
    folder once: a shell glob over a comparison's runs root names its runs and its report folder,
    which lists them again, and a run counted twice was two seeds in every mean."""
    import os

    out, seen = [], set()
    for p in paths:
        if (p / "runs.json").exists() and not (p / "progress.csv").exists():
            more = [Path(r) for r in json.loads((p / "runs.json").read_text())["runs"]]
        else:
            more = [p]
        for r in more:
            key = os.path.realpath(r)
            if key not in seen:
                seen.add(key)
                out.append(r)
    return out


def refuse_repeated_seeds(runs: list[Path]) -> None:
    """Refuse two run folders of one label and seed (a copy of a run, a run trained again under
    another name): every table would count them as two seeds."""
    labels = labels_of([r for r in runs if r.suffix != ".json"])
    first: dict[tuple, Path] = {}
    for run, label in labels.items():
        key = (label, _config(run).get("seed"))
        if key[1] is None:  # a config without its seed: nothing to tell seeds apart by
            continue
        if key in first:
            raise ValueError(f"{first[key]} and {run} are both {label} seed {key[1]}: a seed counts once (give one "
                             "of them; a copy of a run is the same seed)")
        first[key] = run


def evaluation_of(evals: Path | None, run: Path, rows: list[dict]) -> dict | None:
    """``evals/<run name>.eval.json`` (what ``dher evaluate`` printed) when there, checked against
    the run: the folder it names and the epoch it scored (where it says) must be the run's name and
    the epoch its log ends at, and the fingerprint of the log it saw (``log_sha256``, where it has
    one) the run's log's now, or it scored another policy (the run trained on after it, another run
    of that name, or the folder trained again over the same epochs), which is refused."""
    ev = evals / f"{run.name}.eval.json" if evals else None
    if ev is None or not ev.exists():
        return None
    got = json.loads(ev.read_text())
    epoch, last = got.get("epoch"), (int(rows[-1]["epoch"]) if rows and "epoch" in rows[-1] else None)
    if Path(str(got.get("run_dir", run.name))).name != run.name or (None not in (epoch, last) and epoch != last):
        raise ValueError(f"{ev} scored {got.get('run_dir')!r} at epoch {epoch}, but {run} logs {last} epochs: it "
                         f"evaluated another policy; evaluate the run again (dher evaluate {run} > {ev})")
    seen, now = got.get("log_sha256"), log_digest(run)
    if None not in (seen, now) and seen != now:
        raise ValueError(f"{ev} scored {got.get('run_dir')!r} when its log read otherwise than {run / 'progress.csv'} "
                         f"does now (the folder trained again since): it evaluated another policy; evaluate the run "
                         f"again (dher evaluate {run} > {ev})")
    return got


def table4(runs: list[Path], out: Path, key: str = "test_success", evals: Path | None = None) -> str:
    """Paper Table 4: per task (env id) and variant, the final ``key`` averaged over seeds and its
    ratio to the best variant's on that task; then each variant's average success rate and average
    ratio over the tasks it has, and the paper's numbers for the same tasks.  Seeds of one variant
    with different budgets are read at the shortest one's last epoch (the cell says how many were
    cut; a cut seed is scored by its log there, not by its evaluation of the later policy)."""
    finals: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    variants: list[str] = []
    n_div: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    n_empty: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))  # no epoch yet: not diverged
    n_eval: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))  # seeds scored by their evaluation
    n_short: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))  # unfinished: no final score yet
    n_cut: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))  # cut to a shorter seed's budget
    by_env: dict[str, list[Path]] = defaultdict(list)
    for run in runs:
        by_env[_config(run)["env_id"]].append(run)
    ends: dict[str, dict[str, int]] = {}
    for env, group in by_env.items():  # the seeds of a variant on a task share their settings, or nothing is
        ends[env] = shortest_budgets(group, labels_of(group))  # averaged; and are read at one budget
    for run in runs:
        env = _config(run)["env_id"]
        label = label_of(run)
        if label not in variants:
            variants.append(label)
        div = diverged(run)
        rows = [] if div else _rows(run)
        if not rows or unfinished(run, rows):
            (n_div if div else n_empty if not rows else n_short)[env][label] += 1
            finals[env].setdefault(label, [])
            continue
        kept = cut_to(rows, ends[env].get(label))
        ev = evaluation_of(evals, run, rows) if len(kept) == len(rows) else None  # a cut run's scored a later policy
        n_cut[env][label] += len(kept) < len(rows)
        if ev is not None:  # the final policy on the larger evaluation
            n_eval[env][label] += 1
            finals[env][label].append(float(ev["success_rate"]))
        else:
            finals[env][label].append(float(kept[-1][key]))
    means = {env: {v: float(np.mean(vals)) for v, vals in by.items() if vals} for env, by in finals.items()}
    lines = ["| task | " + " | ".join(variants) + " |", "|---|" + "---|" * len(variants)]
    ratios: dict[str, list[float]] = defaultdict(list)
    for env, by in means.items():
        best = max(by.values()) if by else float("nan")
        cells = []
        for v in variants:
            bad, empty, short = n_div[env][v], n_empty[env][v], n_short[env][v]
            cut = f"{n_cut[env][v]} cut at epoch {ends[env][v]}, the shortest seed's end" if n_cut[env][v] else ""
            missing = ", ".join(x for x in (f"{bad} diverged" if bad else "", f"{empty} with no epoch" if empty else "",
                                            f"{short} unfinished" if short else "", cut) if x)
            if v not in by:
                cells.append(f"no score ({missing})" if missing else "-")
                continue
            ratio = by[v] / best if best > 0 else float("nan")
            ratios[v].append(ratio)
            on_eval = n_eval[env][v]
            how = "" if not evals else (", evaluation" if on_eval == len(finals[env][v]) else
                                        f", {on_eval} by evaluation, the rest by the last epoch")
            cells.append(f"{by[v]:.3f} / {_percent(ratio)} ({_seeds(len(finals[env][v]))}{how}"
                         + (f", {missing}" if missing else "") + ")")
        lines.append(f"| {env} | " + " | ".join(cells) + " |")
    n_tasks = len(means)

    def note(n: int) -> str:
        return "" if n == n_tasks else f" ({n} of {n_tasks} tasks)"

    succ = {v: [means[e][v] for e in means if v in means[e]] for v in variants}
    lines.append("| average success rate | " + " | ".join(f"{np.mean(succ[v]):.3f}{note(len(succ[v]))}"
                                                      for v in variants) + " |")
    lines.append("| average relative ratio | " + " | ".join(
        f"{_percent(np.mean(ratios[v]) if ratios[v] else float('nan'))}{note(len(ratios[v]))}" for v in variants) + " |")
    cfgs = [_config(r) for r in runs]
    budget = {f: sorted({str(c.get(f, "?")) for c in cfgs}) for f in ("epochs", "n_workers")}
    lines += ["", f"These runs: {', '.join(budget['epochs'])} epochs, {', '.join(budget['n_workers'])} workers."]
    for env, group in by_env.items():  # ratios are within a task: each task's variants at one budget?
        diff = {k: v for k, v in budget_differences(group).items() if k != "epochs"}
        read_at = sorted(set(ends[env].values()))  # the epoch each variant is read at (its seeds cut there)
        if len(read_at) > 1:
            diff = {"epochs (each variant's shortest seed)": [str(e) for e in read_at], **diff}
        if diff:
            what = "; ".join(f"{k} {', '.join(v)}" for k, v in diff.items())
            lines += ["", f"**Not one budget** on {env}: its variants differ in {what}; their ratios compare "
                      "budgets as well as variants."]
    paper = [(env, fam) for env in means for fam in PAPER_TABLE4 if env.startswith(fam)]
    if paper:
        names = ["HER", "ARCHER", "FILTERED", "BHER", "DH"]
        lines += ["", "The paper's Table 4 for the same tasks (DDPG, 6 seeds, 50 epochs, 5 workers):", "",
                  "| task | HER | ARCHER_1 | Filtered-HER | BHER | Decayed-HER |", "|---|---|---|---|---|---|"]
        lines += [f"| {env} | " + " | ".join(f"{PAPER_TABLE4[fam][n]:.3f}" for n in names) + " |"
                  for env, fam in paper]
    text = "\n".join(lines) + "\n"
    write_report(out, text)
    return text


def first_epoch_at(rows: list[dict], key: str, level: float, window: int = 1) -> int | None:
    """The first epoch whose ``key`` reaches ``level`` (None if none does); with ``window`` k > 1,
    the first epoch at which the mean of ``key`` over the k epochs ending there does (so from the
    k-th logged epoch on): one lucky epoch of a noisy test no longer counts as reaching it."""
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    logged = [r for r in rows if key in r]
    for i in range(window - 1, len(logged)):
        # the sum against level x window, with a rounding margin: 15 successes of 30 reach 0.5 in any order
        if sum(r[key] for r in logged[i - window + 1:i + 1]) >= level * window - 1e-9:
            return int(logged[i]["epoch"])
    return None


def paired_first(runs: list[Path], out: Path, levels: tuple[float, ...] = (0.5, 0.9), key: str = "test_success",
                 baseline: str = "DDPG + HER", window: int = 1) -> str:
    """Markdown table of the sample-efficiency claim, seed by seed against ``baseline``: for each
    level, the first epoch at which each run's ``key`` reaches it (:func:`first_epoch_at`, over a
    moving mean of ``window`` epochs), the difference (label minus baseline) on the seeds where
    both reached it, with its mean and 95 % t interval, and a sign count over all common seeds:
    earlier (the label reached it in fewer epochs, or only the label did), later (more epochs,
    or only the baseline did), neither reached it, or the same epoch.  Diverged, empty or
    unfinished runs are left out, and counted."""
    firsts, left_out = seed_firsts(runs, key, levels, window)
    baseline = labelled(baseline, firsts)
    base = firsts[baseline]
    what = key if window == 1 else f"mean {key} over {window} epochs (the epoch ending them)"
    lines = [f"The first epoch each run's {what} reached a level, minus {baseline}'s on the same seed "
             "(negative: fewer epochs). 'earlier' counts the seeds where the variant reached the level first or "
             f"alone, 'later' those where {baseline} did; 'never' neither.\n",
             "| level | variant | seeds | both reached | difference (mean, 95 % t interval) | earlier / same / later / "
             "never | per seed (variant vs baseline) |", "|---|---|---|---|---|---|---|"]

    def show(e):
        return "never" if e is None else str(e)

    for lv in levels:
        for label, by_seed in firsts.items():
            if label == baseline:
                continue
            seeds = sorted(set(by_seed) & set(base))
            if not seeds:
                lines.append(f"| {lv:g} | {label} | 0 | - | no seed in common | - | - |")
                continue
            pairs = [(by_seed[s][lv], base[s][lv]) for s in seeds]
            d = [v - b for v, b in pairs if v is not None and b is not None]
            earlier, same, later, never = sign_count(pairs)
            if not d:
                diff = "-"
            else:
                mean, lo, hi = paired_interval(d)
                diff = f"{mean:+.1f} " + (f"[{lo:+.1f}, {hi:+.1f}]" if len(d) > 1 else "(one pair: no interval)")
            per = ", ".join(f"s{s}: {show(v)} vs {show(b)}" for s, (v, b) in zip(seeds, pairs))
            out_of = sum(left_out[x] for x in (label, baseline))
            note = f" ({out_of} diverged, empty or unfinished left out)" if out_of else ""
            lines.append(f"| {lv:g} | {label} | {len(seeds)}{note} | {len(d)} | {diff} | {earlier} / {same} / {later} / "
                         f"{never} | {per} |")
    text = "\n".join(lines) + "\n"
    write_report(out, text)
    return text


def _final_verdict(d: list[float], evals: list[float]) -> tuple[str, str]:
    """(verdict, why) of "the variant's final success is above the baseline's" from the paired
    last-epochs differences ``d`` and the paired evaluation differences ``evals``."""
    if len(d) < 2:
        return "open", "fewer than 2 pairs: no interval"
    mean, lo, hi = paired_interval(d)
    if hi < 0:
        return "not supported", "the interval lies below 0"
    if lo <= 0:
        return "open", "the interval holds 0"
    if not evals:
        return "open", "the interval lies above 0, but no pair has both evaluations"
    if np.mean(evals) <= 0:
        return "open", f"the interval lies above 0, but the evaluations differ by {np.mean(evals):+.3f}"
    return "supported", "the interval lies above 0 and the evaluations agree"


def _speed_verdict(pairs: list[tuple[int | None, int | None]], min_both: int = 3) -> tuple[str, str]:
    """(verdict, why) of "the variant reaches the level in fewer epochs": the t interval of the
    differences when at least ``min_both`` pairs both reach it, else the sign count, where every
    seed on one side decides and anything else is open."""
    d = [v - b for v, b in pairs if v is not None and b is not None]
    if len(d) >= min_both:
        mean, lo, hi = paired_interval(d)
        if hi < 0:
            return "supported", "the interval of the differences lies below 0"
        if lo > 0:
            return "not supported", "the interval of the differences lies above 0"
        return "open", "the interval of the differences holds 0"
    earlier, _same, later, _never = sign_count(pairs)
    why = f"fewer than {min_both} pairs reach it: sign count"
    if earlier == len(pairs):
        return "supported", f"{why}, earlier on every seed"
    if later == len(pairs):
        return "not supported", f"{why}, later on every seed"
    return "open", f"{why}, {earlier} earlier and {later} later of {len(pairs)}"


def verdicts(runs: list[Path], out: Path, baselines: tuple[str, ...] = ("DDPG + HER",), evals: Path | None = None,
             planned: dict[str, int] | None = None, default_planned: int = 3, last: int = 5,
             levels: tuple[float, ...] = (0.5, 0.9), window: int = 3, key: str = "test_success") -> str:
    """Markdown: each variant's claims against each baseline, judged by a rule fixed before the
    runs are in.  Final success (the variant above the baseline): the 95 % t interval of the
    seed-paired differences of the last-``last``-epoch means, wholly above 0 with the paired
    100-episode evaluations (``evals``, :func:`evaluation_of`) agreeing in sign, is *supported*;
    wholly below 0 is *not supported*; otherwise *open*.  Sample efficiency (fewer epochs to each
    level of a ``window``-epoch moving mean): the interval of the differences where at least 3
    pairs both reach the level, else the sign count, every seed on one side or open.  A variant
    with fewer pairs than it is planned to have (``planned[label]``, else ``default_planned``) is
    *pending*, with what its pairs say so far; unfinished and diverged runs are left out.  Every
    variant but the first baseline is judged against each baseline (so ``("DDPG + HER", "DDPG +
    DH")`` asks whether ARCHER beats both)."""
    planned = planned or {}
    tails, left_out = seed_tails(runs, key, last)
    firsts, _ = seed_firsts(runs, key, levels, window)
    def evaluated(run, rows):  # the 100-episode evaluation's success, where there is one
        if len(rows) < len(_rows(run)):  # cut to a shorter seed's budget: its evaluation scored a later policy
            return None
        ev = evaluation_of(evals, run, rows)
        return None if ev is None else float(ev["success_rate"])

    scored = per_seed(runs, evaluated)[0] if evals is not None else defaultdict(dict)
    lines = [f"Claims judged by the rule fixed before the runs (`dher.plots.verdicts`): final success from the 95 % t "
             f"interval of the seed-paired differences of the last-{last}-epoch means, with the paired evaluations "
             f"agreeing in sign; fewer epochs to a level of the {window}-epoch moving mean of {key} from the "
             "interval of the differences where 3 pairs reach it, else the sign count (every seed on one side). "
             "A variant with fewer pairs than planned is pending.\n",
             "| variant | against | claim | pairs | difference (mean, 95 % t interval) | verdict | why |",
             "|---|---|---|---|---|---|---|"]
    baselines = tuple(labelled(b, tails, "finished ") for b in baselines)
    for base in baselines:
        for label in tails:
            if label in (base, baselines[0]):  # the first baseline is judged against no other
                continue
            seeds = sorted(set(tails[label]) & set(tails[base]))
            need = planned.get(label, default_planned)
            note = f" ({left_out[label]} left out)" if left_out[label] else ""

            def row(claim, n, diff, verdict, why):
                if n < need:
                    verdict, why = f"pending ({n} of {need} pairs)", f"so far {verdict}: {why}"
                lines.append(f"| {label} | {base} | {claim} | {n}{note} | {diff} | {verdict} | {why} |")

            d = [tails[label][s] - tails[base][s] for s in seeds]
            ev = [scored[label][s] - scored[base][s] for s in seeds if s in scored[label] and s in scored[base]]
            mean, lo, hi = paired_interval(d) if d else (float("nan"),) * 3
            diff = "-" if not d else f"{mean:+.3f}" + (f" [{lo:+.3f}, {hi:+.3f}]" if len(d) > 1 else "")
            if ev:
                diff += f"; evaluations {np.mean(ev):+.3f} ({len(ev)} pair{'s' if len(ev) > 1 else ''})"
            row("higher final success", len(seeds), diff, *_final_verdict(d, ev))
            fseeds = sorted(set(firsts.get(label, {})) & set(firsts.get(base, {})))
            for lv in levels:
                pairs = [(firsts[label][s][lv], firsts[base][s][lv]) for s in fseeds]
                both = [v - b for v, b in pairs if v is not None and b is not None]
                m, lo2, hi2 = paired_interval(both) if both else (float("nan"),) * 3
                fd = "-" if not both else f"{m:+.1f}" + (f" [{lo2:+.1f}, {hi2:+.1f}]" if len(both) > 1 else "")
                e, sm, la, nv = sign_count(pairs)
                row(f"fewer epochs to {lv:g}", len(pairs), f"{fd} ({len(both)} both reached; earlier / same / later / "
                    f"never {e} / {sm} / {la} / {nv})", *_speed_verdict(pairs))
    text = "\n".join(lines) + "\n"
    write_report(out, text)
    return text


def seeds_table(runs: list[Path], out: Path, evals: Path | None = None, last: int = 5) -> str:
    """Markdown, one row per run, grouped by label (the per-seed page of a Table 4 row): the
    success rate of the final policy on a larger evaluation (``<evals>/<run name>.eval.json``, as
    ``dher evaluate`` writes it; '-' without one), the last ``last`` epochs' mean test success (10
    episodes each), the first epochs at which test success reached 0.5 and 0.9, the last epoch's
    mean Q, and the value-bias diagnostic's gap Q - return over the last ``last`` epochs.  Then,
    per label, the means over its seeds.  Seeds of one label with different budgets are read at the
    shortest one's last epoch (:func:`shortest_budgets`): the longer ones are cut there, said in
    their row, and their evaluation, which scored the later policy, is left out."""
    labels = labels_of(runs)
    ends = shortest_budgets(runs, labels)  # the seeds of one label are read at one budget
    head = [f"| variant | seed | epochs | final success (evaluation) | last {last} epochs | first epoch >= 0.5 | "
            f"first epoch >= 0.9 | final mean Q | gap Q - return (last {last}) |", "|---|---|---|---|---|---|---|---|---|"]
    lines, summary = list(head), defaultdict(lambda: defaultdict(list))
    for run in sorted(runs, key=lambda r: (labels[r], _config(r).get("seed", 0))):
        label, rows = labels[run], _rows(run)
        seed = _config(run).get("seed", "?")
        div = diverged(run)
        if div or not rows:
            lines.append(f"| {label} | {seed} | - | {'diverged' if div else 'no epoch'} | - | - | - | - | - |")
            continue
        short = unfinished(run, rows)
        if short:
            lines.append(f"| {label} | {seed} | {int(rows[-1]['epoch'])} | unfinished ({short}) | - | - | - | - | - |")
            continue
        kept = cut_to(rows, ends.get(label))
        cut = f" (cut from {int(rows[-1]['epoch'])})" if len(kept) < len(rows) else ""
        final = evaluation_of(evals, run, rows) if not cut else None  # a cut run's scored its later policy
        rows = kept
        cells = {"final": final["success_rate"] if final else float("nan"),
                 "episodes": final["episodes"] if final else 0,
                 "tail": tail_mean(rows, "test_success", last),
                 "at05": first_epoch_at(rows, "test_success", 0.5), "at09": first_epoch_at(rows, "test_success", 0.9),
                 "q": float(rows[-1].get("q_mean", float("nan"))), "gap": tail_mean(rows, "diag_gap", last)}
        for k, v in cells.items():
            summary[label][k].append(v)

        def num(v, fmt="{:.3f}"):
            return "-" if v is None or v != v else fmt.format(v)

        few = f" (all {len(rows)})" if len(rows) < last else ""  # a run shorter than the window: its every epoch

        lines.append(f"| {label} | {seed} | {int(rows[-1]['epoch'])}{cut} | "
                     + (f"{cells['final']:.3f} ({cells['episodes']} episodes)" if final else "-")
                     + f" | {num(cells['tail'])}{few} | {num(cells['at05'], '{}')} | {num(cells['at09'], '{}')} | "
                     f"{num(cells['q'], '{:.2f}')} | {num(cells['gap'], '{:+.2f}')} |")
    lines += ["", "Means over each variant's seeds (a first epoch is averaged over the seeds that reached the level; "
              "'k of n' says how many did):", "",
              f"| variant | seeds | final success (evaluation) | last {last} epochs | first epoch >= 0.5 | first epoch >= 0.9 | "
              f"final mean Q | gap Q - return (last {last}) |", "|---|---|---|---|---|---|---|---|"]
    for label, c in summary.items():
        def mean(k, fmt="{:.3f}"):
            vals = [v for v in c[k] if v is not None and v == v]
            return fmt.format(float(np.mean(vals))) if vals else "-"

        def reached(k):
            got = [v for v in c[k] if v is not None]
            return f"{np.mean(got):.1f} ({len(got)} of {len(c[k])})" if got else f"- (0 of {len(c[k])})"

        lines.append(f"| {label} | {len(c['tail'])} | {mean('final')} | {mean('tail')} | {reached('at05')} | "
                     f"{reached('at09')} | {mean('q', '{:.2f}')} | {mean('gap', '{:+.2f}')} |")
    text = "\n".join(lines) + "\n"
    write_report(out, text)
    return text


def check_runs(runs: list[Path], keys: tuple[str, ...] = ()) -> None:
    """Refuse, with one line, what no report can read: a path that is not a run folder, an offline
    run (its reports are ``python -m dher.offline.report``), a damaged ``config.json`` or
    ``progress.csv``, and a column no run logs."""
    if not runs:
        raise ValueError("no run folder given")
    logged: set[str] = set()
    kinds: set[str] = set()
    for run in runs:
        if run.suffix == ".json" and run.is_file():
            continue  # a run-summary file (paired)
        if not run.is_dir():
            raise ValueError(f"{run}: {'not a folder' if run.exists() else 'no such folder'}")
        try:
            cfg = _config(run)
        except FileNotFoundError:
            inside = run_folders_in(run)
            hint = (f"; it holds run folders ({listed(inside)}): pass them ({run}/*) or a dher compare report "
                    "folder") if inside else ""
            raise ValueError(f"{run} is not a dher run folder (no config.json){hint}") from None
        except ValueError as exc:
            raise ValueError(f"{run / 'config.json'} is not valid JSON ({exc})") from None
        if not isinstance(cfg, dict):
            raise ValueError(f"{run / 'config.json'} does not hold a config object")
        kinds.add("offline" if is_offline(cfg) else "online")
        if len(kinds) > 1:
            raise ValueError(f"{run}: online and offline runs in one report (their logs count epochs and gradient "
                             "steps): report them apart")
        if (run / "progress.csv").exists():
            try:
                rows = read_csv(run / "progress.csv")
            except (ValueError, csv.Error) as exc:
                raise ValueError(f"{run / 'progress.csv'} cannot be read ({exc})") from None
            for r in rows:
                logged.update(r)
    for key in keys:
        if logged and key not in logged:
            why = ("; the value-bias diagnostic logs it: train with --diagnostic-pairs N (e.g. 20)"
                   if key.startswith("diag_") else "")
            raise ValueError(f"no run logs the column {key!r} (logged: {', '.join(sorted(logged))}){why}")


def parse_planned(items: list[str]) -> tuple[int, dict[str, int]]:
    """``--planned`` items: a bare N sets every variant's planned pairs, ``LABEL=N`` one variant's."""
    default, per_label = 3, {}
    for item in items:
        label, sep, n = item.rpartition("=")
        if not n.strip().isdigit() or int(n) < 1 or (sep and not label.strip()):
            raise ValueError(f"--planned {item!r}: give N or LABEL=N, N an integer >= 1")
        if sep:
            per_label[label.strip()] = int(n)
        else:
            default = int(n)
    return default, per_label


#: The kinds that draw a figure (the rest write markdown tables).
FIGURES = ("figure2", "curves")


def main(argv: list[str] | None = None) -> None:
    import sys

    p = argparse.ArgumentParser(prog="dher plots", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("kind", choices=["figure2", "figure2-table", "curves", "table", "table4", "paired", "paired-first",
                                    "seeds", "verdicts"])
    p.add_argument("runs", nargs="+", type=Path, help="run folders or dher compare output folders")
    p.add_argument("--out", type=Path, required=True, help="the file to write: a .md table, or for figure2 and "
                   "curves a .png, .pdf or .svg figure")
    p.add_argument("--overwrite", action="store_true", help="write over an --out that exists and is not a report dher "
                   "wrote (without it such a file is refused; dher's own reports are written over)")
    p.add_argument("--key", help="progress.csv column of curves / table (e.g. q_mean; default test_success, offline "
                   "runs: their score)")
    p.add_argument("--baseline", default="DDPG + HER", help="paired, paired-first, verdicts: the label every other is set "
                   "against")
    p.add_argument("--also-baseline", action="append", default=[], metavar="LABEL",
                   help="verdicts: another label to judge every other against (repeat for more)")
    p.add_argument("--planned", action="append", default=[], metavar="N or LABEL=N",
                   help="verdicts: the pairs a variant's verdict needs (N: every variant's, default 3; LABEL=N: "
                   "one variant's); with fewer it is pending")
    p.add_argument("--window", type=int, default=1, help="paired-first, verdicts: the first epoch at which the mean over this "
                   "many epochs ending there reaches the level (default 1: the epoch itself)")
    p.add_argument("--evals", type=Path, help="seeds, table4, verdicts: the folder of <run name>.eval.json files (dher evaluate's "
                   "output); table4 then scores each seed by its evaluation where there is one")
    p.error = lambda message: p.exit(2, f"dher: error: {message}\n")  # type: ignore[method-assign]
    a = p.parse_args(argv)
    try:
        check_report_out(a.out, a.kind, a.kind in FIGURES, a.overwrite)
        # the nearest folder there is: a missing one below it is made (as train and compare make theirs) once
        # the runs have been read
        there = next(p for p in (a.out.parent, *a.out.parent.parents) if p.exists() or p == Path(p.anchor or "."))
        if not there.is_dir():
            raise ValueError(f"--out {a.out}: {there} is a file, not a folder")
        if not os.access(there, os.W_OK):
            raise ValueError(f"--out {a.out}: the folder {there} cannot be written")
        a.runs = expand_runs(a.runs)
        if a.evals is not None:  # a mistyped folder left every evaluation out without a word
            if a.kind not in ("seeds", "table4", "verdicts"):
                raise ValueError(f"--evals is read by seeds, table4 and verdicts, not {a.kind}")
            if not a.evals.is_dir():
                raise ValueError(f"--evals {a.evals}: no such folder (the folder of <run name>.eval.json files)")
            if a.runs and not any((a.evals / f"{Path(r).name}.eval.json").exists() for r in a.runs):
                print(f"dher plots: warning: --evals {a.evals} holds no <run name>.eval.json of these runs (e.g. "
                      f"{Path(a.runs[0]).name}.eval.json): the table reads their logs alone", file=sys.stderr)
        check_runs(a.runs, ("diag_q", "diag_return") if a.kind.startswith("figure2") else
                   () if a.kind == "seeds" or a.key is None else (a.key,))
        refuse_repeated_seeds(a.runs)
        offline = any(is_offline(_config(r)) for r in a.runs if r.suffix != ".json")
        if offline and a.kind not in ("curves", "table"):
            raise ValueError(f"{a.kind} reads online runs; offline runs: dher plots curves / table, or "
                             "python -m dher.offline.report table7 / figure6")
        a.key = a.key or default_key(a.runs)
        a.out.parent.mkdir(parents=True, exist_ok=True)
        if a.kind == "paired":
            print(paired(a.runs, a.out, key=a.key, baseline=a.baseline), end="")
        elif a.kind == "table":
            print(table(a.runs, a.out, key=a.key), end="")
        elif a.kind == "table4":
            print(table4(a.runs, a.out, key=a.key, evals=a.evals), end="")
        elif a.kind == "seeds":
            print(seeds_table(a.runs, a.out, a.evals), end="")
        elif a.kind == "paired-first":
            print(paired_first(a.runs, a.out, key=a.key, baseline=a.baseline, window=a.window), end="")
        elif a.kind == "verdicts":
            default, per_label = parse_planned(a.planned)
            print(verdicts(a.runs, a.out, baselines=(a.baseline, *a.also_baseline), evals=a.evals, planned=per_label,
                           default_planned=default, window=a.window, key=a.key), end="")
        elif a.kind == "figure2":
            figure2(a.runs, a.out)
        elif a.kind == "figure2-table":
            print(figure2_table(a.runs, a.out), end="")
        else:
            curves(a.runs, a.out, key=a.key)
    except (ValueError, KeyError, OSError) as exc:
        where = f"{exc.filename}: " if isinstance(exc, OSError) and getattr(exc, "filename", None) else ""
        text = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        p.exit(2, f"dher: error: {where}{' '.join(text.split()) or type(exc).__name__}\n")
    print(f"wrote {a.out}")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
