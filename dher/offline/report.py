"""Tables and figures of the offline side: the generated datasets (the paper's Table 5),
final normalised scores (Table 7) and goal-conditioned learning with and without DH (Figure 6).

    python -m dher.offline.report datasets datasets --out results/datasets/table5.md
    python -m dher.offline.report table7 runs/offline-compare/* --out results/offline/table7.md
    python -m dher.offline.report figure6 runs/offline-compare/* --env hopper --out results/offline/figure6.png

All scores here are on locally generated data, never D4RL's files: the tables say so.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from .datasets import dataset_name, load
from .methods import GOAL_METHODS, LABELS, METHODS
from .scores import D4RL_REF, normalized_score, summarize

#: The paper's Table 7 (on D4RL's files), shown beside ours for reference only.
PAPER_TABLE7 = {
    "halfcheetah-medium": (47.0, 41.7, 46.3, 48.1), "halfcheetah-medium-replay": (40.4, 38.6, 47.7, 45.2),
    "halfcheetah-medium-expert": (89.1, 53.4, 41.9, 86.7), "walker2d-medium": (72.6, 59.1, 81.1, 82.7),
    "walker2d-medium-replay": (52.1, 19.2, 0.9, 36.4), "walker2d-medium-expert": (109.5, 40.1, 81.6, 108.4),
    "hopper-medium": (56.7, 52.1, 31.1, 71.2), "hopper-medium-replay": (53.3, 33.7, 0.6, 63.5),
    "hopper-medium-expert": (81.8, 96.3, 0.8, 68.2),
}
NOT_D4RL = ("Data: generated locally by the D4RL recipe at this machine's budget (`scripts/generate_datasets.sh`), "
            "NOT the D4RL files; scores on it are not D4RL scores.")


def datasets_table(root: str | Path, out: str | Path | None = None) -> str:
    """Samples, episodes and returns of every ``<env>/<env>-<subset>.hdf5`` under ``root``."""
    rows = []
    for path in sorted(Path(root).glob("*/*.hdf5")):
        ds = load(path)
        m = ds.metadata
        env = path.parent.name
        rets = np.array([t.ret for t in ds.trajectories])
        lo, hi = m.get("local_random_return"), m.get("local_expert_return")
        local = f"{float(normalized_score(rets.mean(), random_return=lo, expert_return=hi)):.1f}" if lo is not None \
            else "-"
        d4rl = f"{float(normalized_score(rets.mean(), env)):.1f}" if env in D4RL_REF else "-"
        rows.append(f"| {path.stem} | {ds.n_steps} | {len(ds.trajectories)} | {rets.mean():.1f} +- {rets.std():.1f} | "
                    f"{local} | {d4rl} | {m.get('policy', '')} |")
    text = (f"{NOT_D4RL}\n\n| dataset | samples | episodes | episode return | score (local refs) | "
            f"score (D4RL refs) | behaviour |\n|---|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n")
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(text)
    return text


def _method_of(cfg: dict) -> str | None:
    """The name of the METHODS entry a run's config matches (the most specific one)."""
    best, n_best = None, -1
    for name, over in METHODS.items():
        if all(cfg.get(k) == v for k, v in over.items()):
            if len(over) > n_best:
                best, n_best = name, len(over)
    return best


def _parse(run: Path) -> tuple[str, str, str, int]:
    """(env, subset, method, seed) of an offline run: from its ``config.json`` (the dataset's
    name and the method whose overrides it matches), else from its directory name
    ``<env>-<subset>-<method>-s<seed>``."""
    cfg_path = run / "config.json"
    if cfg_path.exists():
        try:
            cfg = json.loads(cfg_path.read_text())
        except ValueError as exc:
            raise ValueError(f"{cfg_path} is not valid JSON ({exc})") from None
        if not isinstance(cfg, dict):
            raise ValueError(f"{cfg_path} does not hold a config object")
        if "dataset" not in cfg:
            raise ValueError(f"{run} is an online run: python -m dher.plots reads online runs")
        task = dataset_name(cfg["dataset"]) if cfg.get("dataset") else run.name
        env, _, sub = task.partition("-")
        return env, sub or "-", _method_of(cfg) or str(cfg.get("algo", "?")), int(cfg.get("seed", 0))
    stem, _, seed = run.name.rpartition("-s")
    env, _, rest = stem.partition("-")
    sub, _, method = rest.rpartition("-")
    if not (env and sub and method and seed.isdigit()):
        raise ValueError(f"{run}: no config.json, and its name is not <env>-<subset>-<method>-s<seed>")
    return env, sub, method, int(seed)


def collect_finals(runs) -> dict:
    """``{(env-subset, method): [final.json, ...]}`` of finished runs."""
    out = defaultdict(list)
    for r in map(Path, runs):
        f = r / "final.json"
        if f.exists():
            env, sub, method, _ = _parse(r)
            out[(f"{env}-{sub}", method)].append(json.loads(f.read_text()))
    return out


def collect_diverged(runs) -> dict:
    """``{(env-subset, method): number of diverged runs}``: these have no final score."""
    from ..core.guards import diverged

    out: dict = defaultdict(int)
    for r in map(Path, runs):
        if diverged(r):
            env, sub, method, _ = _parse(r)
            out[(f"{env}-{sub}", method)] += 1
    return out


def decay_stats(runs) -> dict:
    """``{(task, method): (mean m, share below 1e-3, share of targets raised or '-')}`` from the last
    progress row of every finished offline DH run, averaged over seeds."""
    from ..core.runio import read_csv

    rows = defaultdict(list)
    for r in map(Path, runs):
        if (r / "final.json").exists() and (r / "progress.csv").exists():
            last = read_csv(r / "progress.csv")[-1]
            if "dh_m_mean" in last:
                env, sub, method, _ = _parse(r)
                rows[(f"{env}-{sub}", method)].append(last)
    out = {}
    for k, rs in rows.items():
        raised = [x["dh_raised"] for x in rs if "dh_raised" in x and np.isfinite(x["dh_raised"])]
        out[k] = (float(np.mean([x["dh_m_mean"] for x in rs])), float(np.mean([x["dh_m_below_1e-3"] for x in rs])),
                  f"{np.mean(raised):.2f}" if raised else "-")
    return out


def table7(runs, out: str | Path | None = None) -> str:

    finals = collect_finals(runs)
    div = collect_diverged(runs)
    tasks = sorted({t for t, _ in finals} | {t for t, _ in div})
    methods = [m for m in LABELS if any(k[1] == m for k in finals) or any(k[1] == m for k in div)]

    def cell(t, m, key):
        fs = finals.get((t, m), [])
        bad = div.get((t, m), 0)
        if not fs or key not in fs[0]:
            return f"diverged ({bad})" if bad else "-"
        mean, std = summarize([f[key] for f in fs])
        digits = 2 if key == "success" else 1
        return f"{mean:.{digits}f} +- {std:.{digits}f} ({len(fs)}" + (f", {bad} diverged" if bad else "") + ")"

    parts = [NOT_D4RL, "Final (not best) normalised score, mean +- std over seeds (number of seeds); 'dataset' is "
             "the mean episode return of the data itself; "
             f"final evaluation of {finals[next(iter(finals))][0]['episodes'] if finals else '?'} seeded episodes."]
    def data_score(t, ref):
        f = next((fs[0] for (tt, _), fs in finals.items() if tt == t), None)
        if f is None:
            return "-"
        r = f["references"][ref]
        return f"{float(normalized_score(f['behaviour_return_mean'], random_return=r[0], expert_return=r[1])):.1f}" \
            if r else "-"

    for key, ref, title in (("score_local_ref", "local", "normalised with the locally measured random / expert returns"),
                            ("score_d4rl_ref", "d4rl", "normalised with D4RL's reference returns (for scale only)")):
        head = "| task | dataset | " + " | ".join(LABELS[m] for m in methods) + " |\n" + "|---" * (len(methods) + 2) \
            + "|\n"
        body = "\n".join(f"| {t} | {data_score(t, ref)} | " + " | ".join(cell(t, m, key) for m in methods) + " |"
                         for t in tasks)
        parts.append(f"### {title}\n\n{head}{body}")
    gm = [m for m in GOAL_METHODS if m in methods]
    if gm:
        head = "| task | " + " | ".join(LABELS[m] for m in gm) + " |\n" + "|---" * (len(gm) + 1) + "|\n"
        body = "\n".join(f"| {t} | " + " | ".join(cell(t, m, "success") for m in gm) + " |"
                         for t in tasks)
        parts.append("### goal success rate of the goal-conditioned runs (in [0, 1]: some state of the episode came "
                     f"within goal_tol of the episode's goal)\n\n{head}{body}")
    m_rows = decay_stats(runs)
    if m_rows:
        parts.append("### offline DH's m(e) at the last evaluation (mean over seeds of: mean m over hindsight rows, "
                     "share of rows below 1e-3, share of hindsight targets the decay raised)\n\n"
                     "| task | method | mean m | m < 1e-3 | targets raised |\n|---|---|---|---|---|\n"
                     + "\n".join(f"| {t} | {LABELS[m]} | {v[0]:.3f} | {v[1]:.2f} | {v[2]} |"
                                  for (t, m), v in sorted(m_rows.items())))
    paper = "\n".join(f"| {t} | " + " | ".join(f"{v:.1f}" for v in PAPER_TABLE7[t]) + " |" for t in tasks
                      if t in PAPER_TABLE7)
    parts.append("### the paper's Table 7 (D4RL's files, 1e6 steps), for reference\n\n| task | BCQ | BEAR | BRAC | "
                 f"offline Decayed-HER |\n|---|---|---|---|---|\n{paper}")
    text = "\n\n".join(parts) + "\n"
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(text)
    return text


def figure6(runs, env: str, out: str | Path) -> bool:
    """Score per evaluation, goal-conditioned BRAC with (``dh``) and without (``gc``) DH, one panel
    per subset (the paper's: medium, medium-replay, medium-expert), mean and min-max band over
    seeds.  Returns whether a figure was written: False, and nothing written, when no run of those
    subsets is among ``runs``."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    curves = defaultdict(list)
    for r in map(Path, runs):
        e, sub, method, _ = _parse(r)
        if e == env and method in GOAL_METHODS and (r / "progress.csv").exists():
            with open(r / "progress.csv") as fh:
                rows = list(csv.DictReader(fh))
            key = "score_local_ref" if "score_local_ref" in rows[0] else "return_mean"
            curves[(sub, method)].append(([int(float(x["step"])) for x in rows], [float(x[key]) for x in rows]))
    subs = [s for s in ("medium", "medium-replay", "medium-expert") if any(k[0] == s for k in curves)]
    if not subs:
        return False
    fig, axes = plt.subplots(1, len(subs), figsize=(4.2 * len(subs), 3.4), squeeze=False)
    for ax, sub in zip(axes[0], subs):
        for method, label in GOAL_METHODS.items():
            cs = curves.get((sub, method))
            if not cs:
                continue
            n = min(len(c[0]) for c in cs)
            y = np.array([c[1][:n] for c in cs])
            x = cs[0][0][:n]
            ax.plot(x, y.mean(0), marker="o", label=f"{label} ({len(cs)} seeds)")
            ax.fill_between(x, y.min(0), y.max(0), alpha=0.2)
        ax.set(title=f"{env}-{sub}", xlabel="gradient step", ylabel="normalised score (local refs)")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle("goal-conditioned offline BRAC with and without decayed hindsight (local data, not D4RL)", fontsize=9)
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return True


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m dher.offline.report")
    sub = p.add_subparsers(dest="what", required=True)
    d = sub.add_parser("datasets")
    d.add_argument("root")
    d.add_argument("--out")
    t = sub.add_parser("table7")
    t.add_argument("runs", nargs="+")
    t.add_argument("--out")
    f = sub.add_parser("figure6")
    f.add_argument("runs", nargs="+")
    f.add_argument("--env", default="hopper")
    f.add_argument("--out", required=True)
    p.error = lambda message: p.exit(2, f"dher: error: {message}\n")  # type: ignore[method-assign]
    a = p.parse_args(argv)
    try:
        for r in getattr(a, "runs", []):
            if not Path(r).is_dir():
                raise ValueError(f"{r}: {'not a folder' if Path(r).exists() else 'no such folder'}")
            _parse(Path(r))  # refuses an online run or a folder it cannot read, before anything is written
        if a.what == "datasets":
            if not Path(a.root).is_dir():
                raise ValueError(f"{a.root}: no such folder")
            print(datasets_table(a.root, a.out), end="")
        elif a.what == "table7":
            print(table7(a.runs, a.out), end="")
        elif not figure6(a.runs, a.env, a.out):
            raise ValueError(f"no goal-conditioned run of {a.env}'s medium, medium-replay or medium-expert data "
                             "among the runs: no Figure 6")
    except (ValueError, KeyError, OSError) as exc:
        text = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        where = f"{exc.filename}: " if isinstance(exc, OSError) and getattr(exc, "filename", None) else ""
        p.exit(2, f"dher: error: {where}{' '.join(text.split()) or type(exc).__name__}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
