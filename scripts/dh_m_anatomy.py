"""What Decayed-HER's weight m is made of, on a finished run's own replay buffer and actor.

    python scripts/dh_m_anatomy.py RUN_DIR [RUN_DIR ...] --batches 20 --out anatomy.md

For each run (its last checkpoint, copied to a temporary folder first, so the run's own files are
never touched) it samples batches as the run samples them (its batch size times its workers) and
computes, for the same rows:

- m under the density readings (`gaussian`, the run's std; `mixture`, the exploration policy with
  its uniform part; BHER's `scaled`; and `gaussian` with the `mean` reduction): the mean over the
  relabelled rows, the share at the cap c and the share below 1e-3;
- for the run's reading (`gaussian`, `sum`): how the log-ratio of the rows with m below 1e-3 is
  made: the share of those rows with one step whose own term is below log 1e-3, and the median
  share of a row's negative total that its most negative step holds; the share of all segment
  steps whose term exceeds |log 1e-3| (either sign);
- the literal frame's effect on the TD target (`m y` against HER's `y`, the critic's own target):
  its mean lift over the relabelled rows and over the rows with m below 1e-3.

A HER run works as well: its actor and buffer give the m that Decayed-HER would compute there.
It trains nothing and writes only ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

LOG_1E3 = float(np.log(1e-3))


def readings(ccfg) -> dict[str, object]:
    return {"gaussian (the run's)": ccfg,
            "mixture": dataclasses.replace(ccfg, dh_density="mixture"),
            "scaled (BHER's 0.002)": dataclasses.replace(ccfg, dh_density="scaled"),
            "gaussian, mean reduction": dataclasses.replace(ccfg, dh_reduce="mean")}


def anatomy(run: Path, batches: int, seed: int) -> dict:
    from dher.core import runio
    from dher.core.decay import decay_from_log_ratio
    from dher.corrections.decayed import dh_log_ratio
    from dher.corrections.segments import segment_distances, segments
    from dher.online.train import Trainer

    with tempfile.TemporaryDirectory() as tmp:
        size = (run / "checkpoint.pt").stat().st_size / 1e6 if (run / "checkpoint.pt").exists() else 0.0
        print(f"{run}: copying and loading its checkpoint ({size:.0f} MB), then {batches} batches", file=sys.stderr,
              flush=True)
        tr = Trainer.resume(runio.scratch_copy(run, Path(tmp)), progress=False, tensorboard=False, env_procs=1)
        try:
            tr.rng = np.random.default_rng(seed)
            ctx, agent, cfg = tr.context, tr.agent, tr.cfg
            if tr.ccfg.dh_timing == "store":
                raise SystemExit(f"{run}: a store-timing run replays stored r~ as its rewards; m at sample time "
                                 "and HER's target cannot be read from its batches")
            base = dataclasses.replace(tr.ccfg, dh_density="gaussian", dh_reduce="sum")
            sigma = base.dh_sigma * ctx.max_u
            acc: dict[str, list] = {k: [] for k in readings(base)}
            rel_all, single, held, big_steps, lift_all, lift_low, y_low, checked = [], [], [], [], [], [], [], []
            for _ in range(batches):
                batch, _ = tr.sample_batch(cfg.batch_size * cfg.n_workers)
                rel = batch.relabelled.copy()
                rel_all.append(rel)
                ms = {}
                for name, c in readings(base).items():
                    lr = dh_log_ratio(agent.actor, ctx.buffer, batch, c, agent.preprocess, sigma, ctx.random_eps,
                                      ctx.max_u)
                    ms[name] = decay_from_log_ratio(lr, batch.relabelled, c.dh_c)
                    acc[name].append(ms[name][rel])
                m = ms["gaussian (the run's)"]
                own = tr.correction.apply(batch, ctx)  # a DH run's own m on this batch: the same numbers
                if "dh_m_mean" in own and (tr.ccfg.dh_density, tr.ccfg.dh_reduce) == ("gaussian", "sum"):
                    checked.append(abs(own["dh_m_mean"] - float(m[rel].mean())) < 1e-6)
                batch.target = None  # HER's target below, not the hook apply set
                seg_row, seg_ep, seg_step = segments(batch, base.dh_segment, ctx.buffer.lengths[batch.episode])
                d_o, d_h = segment_distances(agent.actor, ctx.buffer, batch, seg_row, seg_ep, seg_step,
                                             agent.preprocess, base.dh_precision)
                term = (d_o.astype(np.float64) - d_h) / (2.0 * sigma**2)
                big_steps.append(np.abs(term) > -LOG_1E3)
                for r in np.flatnonzero(rel & (m < 1e-3)):
                    t = term[seg_row == r]
                    neg = t[t < 0]
                    single.append(bool((t < LOG_1E3).any()))
                    held.append(float(neg.min() / neg.sum()) if len(neg) else 0.0)
                with torch.no_grad():
                    _, _, y = agent.inputs_and_target(batch, corrected=False)
                y = y.numpy().reshape(-1).astype(np.float64)
                lift = m * y - y  # the literal frame: m y + (1 - m) 0
                lift_all.append(lift[rel])
                low = rel & (m < 1e-3)
                lift_low.append(lift[low])
                y_low.append(y[low])
        finally:
            tr.close()
    c = base.dh_c
    out = {"run": str(run), "rows": int(np.concatenate(rel_all).size), "relabelled": float(np.concatenate(rel_all).mean()),
           "readings": {}}
    for name, parts in acc.items():
        x = np.concatenate(parts)
        out["readings"][name] = {"mean": float(x.mean()), "at_c": float((x >= c * (1 - 1e-6)).mean()),
                                 "below_1e-3": float((x < 1e-3).mean())}
    out["low_rows"] = len(single)
    out["low_single_step"] = float(np.mean(single)) if single else float("nan")
    out["low_top_step_share"] = float(np.median(held)) if held else float("nan")
    out["steps_beyond"] = float(np.concatenate(big_steps).mean())
    out["lift_relabelled"] = float(np.concatenate(lift_all).mean())
    out["lift_low"] = float(np.concatenate(lift_low).mean()) if out["low_rows"] else float("nan")
    out["y_low"] = float(np.concatenate(y_low).mean()) if out["low_rows"] else float("nan")
    if checked and not all(checked):
        raise SystemExit(f"{run}: m computed here differs from the run's own correction on the same batch")
    out["checked_batches"] = len(checked)  # batches whose m matched the run's own DecayedHER.apply
    return out


def report(results: list[dict], batches: int, seed: int) -> str:
    lines = [f"m on each run's own replay and actor (last checkpoint; {batches} batches, sampler seed {seed}; "
             "`python scripts/dh_m_anatomy.py`).\n",
             "| run | rows | reading | mean m | share at c | share below 1e-3 |", "|---|---|---|---|---|---|"]
    for r in results:
        for name, s in r["readings"].items():
            lines.append(f"| {Path(r['run']).name} | {r['rows']} ({r['relabelled']:.0%} relabelled) | {name} | "
                         f"{s['mean']:.3f} | {s['at_c']:.3f} | {s['below_1e-3']:.3f} |")
    lines += ["", "The run's reading (gaussian, sum), its rows with m below 1e-3, and the literal frame's target:", "",
              "| run | rows below 1e-3 | of them: one step alone below log 1e-3 | median share of the negative total "
              "in the most negative step | segment steps beyond +-log 1e-3 | mean target lift, relabelled rows | "
              "mean target lift, rows below 1e-3 (their HER target) |", "|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {Path(r['run']).name} | {r['low_rows']} | {r['low_single_step']:.3f} | "
                     f"{r['low_top_step_share']:.3f} | {r['steps_beyond']:.3f} | {r['lift_relabelled']:+.3f} | "
                     f"{r['lift_low']:+.3f} ({r['y_low']:+.3f}) |")
    checked = [f"{Path(r['run']).name} ({r['checked_batches']} batches)" for r in results if r["checked_batches"]]
    if checked:
        lines += ["", "The gaussian m computed here equals the run's own Decayed-HER correction's on every batch of "
                  + ", ".join(checked) + "."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--batches", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    text = report([anatomy(r, args.batches, args.seed) for r in args.runs], args.batches, args.seed)
    print(text, end="")
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
