"""Figures from run directories: ``python -m dher.plots figure2 RUN_TD3 RUN_TD3_DH --out FILE``
(paper Figure 2: value estimate against Monte-Carlo return per epoch) and
``python -m dher.plots curves RUN... --out FILE`` (test success rate, median and quartiles over
runs with the same label) and ``python -m dher.plots table RUN... --out FILE`` (final success rate,
mean and standard deviation over seeds, as markdown)."""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from .runio import read_csv


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def label_of(run: Path) -> str:
    cfg = json.loads((run / "config.json").read_text())
    parts = [cfg.get("algo", "ddpg").upper()]
    if cfg.get("selector", "uniform") != "uniform":
        parts.append(cfg["selector"].upper())
    corr = cfg.get("correction", "her")
    name = {"her": "HER", "decayed": "DH"}.get(corr, corr.upper())
    if corr == "decayed" and cfg.get("dh_sigma", 0.2) != 0.2:
        name += f" (sigma {cfg['dh_sigma']:g})"
    parts.append(name)
    return " + ".join(parts)


def figure2(runs: list[Path], out: Path) -> None:
    plt = _plt()
    fig, axes = plt.subplots(1, len(runs), figsize=(5 * len(runs), 3.6), sharey=True, squeeze=False)
    for ax, run in zip(axes[0], runs):
        rows = read_csv(run / "progress.csv")
        ep = [r["epoch"] for r in rows]
        ax.plot(ep, [r["diag_q"] for r in rows], label="value estimate Q(s, g, a)")
        ax.plot(ep, [r["diag_return"] for r in rows], label="Monte-Carlo return")
        ax.set(title=label_of(run), xlabel="epoch")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("discounted value")
    axes[0][0].legend()
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def curves(runs: list[Path], out: Path, key: str = "test_success") -> None:
    plt = _plt()
    groups: dict[str, list[list[float]]] = defaultdict(list)
    for run in runs:
        groups[label_of(run)].append([r[key] for r in read_csv(run / "progress.csv")])
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, series in groups.items():
        n = min(len(s) for s in series)
        arr = np.array([s[:n] for s in series])
        x = np.arange(1, n + 1)
        ax.plot(x, np.median(arr, 0), label=f"{label} ({len(series)} seeds)")
        ax.fill_between(x, np.percentile(arr, 25, 0), np.percentile(arr, 75, 0), alpha=0.2)
    ax.set(xlabel="epoch", ylabel=key.replace("_", " "), ylim=(-0.02, 1.02) if "success" in key else None)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def table(runs: list[Path], out: Path, key: str = "test_success", last: int = 1) -> str:
    """Markdown table of the final ``key`` (mean of the last ``last`` epochs) per label."""
    groups: dict[str, list[float]] = defaultdict(list)
    epochs: dict[str, list[int]] = defaultdict(list)
    for run in runs:
        rows = read_csv(run / "progress.csv")
        groups[label_of(run)].append(float(np.mean([r[key] for r in rows[-last:]])))
        epochs[label_of(run)].append(int(rows[-1]["epoch"]))
    lines = [f"| variant | seeds | epochs | final {key} (mean +- std) | per seed |", "|---|---|---|---|---|"]
    for label, vals in groups.items():
        lines.append(f"| {label} | {len(vals)} | {min(epochs[label])} | {np.mean(vals):.3f} +- {np.std(vals):.3f} | "
                     + ", ".join(f"{v:.2f}" for v in vals) + " |")
    text = "\n".join(lines) + "\n"
    out.write_text(text)
    return text


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m dher.plots", description=__doc__)
    p.add_argument("kind", choices=["figure2", "curves", "table"])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args(argv)
    if a.kind == "table":
        print(table(a.runs, a.out), end="")
    else:
        (figure2 if a.kind == "figure2" else curves)(a.runs, a.out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
