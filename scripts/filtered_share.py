"""What Filtered-HER's readings do to the batches drawn from one replay buffer, measured.

Loads the replay buffer of an online run's checkpoint (any correction's: only its stored episodes
are read), draws batches from it as the run's HER sampler would (``future`` with the run's k, 4 by default:
80 % of rows relabelled), and applies Filtered-HER's rule under each reading of what a rejected row redraws;
per reading it prints, over ``--batches`` batches of ``--batch-size`` rows:

- ``rejected``: the share of relabelled rows the rule rejects in the first round (what a run logs
  as ``filtered_rejected``);
- ``original goals``: the share of the final batch's rows that carry their episode's own goal
  (relabelled rows rejected in every round fall back to it; HER's share is 1 / (1 + k), 0.2 at
  k = 4, in expectation);
- ``reached``: the share of rows whose reward is the env's reward for a reached goal;
- ``moving``: the share of rows whose achieved goal moves in their transition.

Readings: ``row`` (a whole new HER row; the PickAndPlace study's), ``goal`` (a new future goal for the
same transition), ``random`` (goals from any stored transition: the paper's Table 1 strategy), and
plain HER (no rule) beside them.  Nothing is trained: the numbers describe one buffer, not a run.

    python scripts/filtered_share.py RUN_DIR [--batches 50] [--batch-size 256] [--out FILE.md]

A checkpoint being trained on is read as it is on disk (it is replaced atomically).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dher.core import runio  # noqa: E402
from dher.corrections.base import Context  # noqa: E402
from dher.corrections.config import CorrectionConfig  # noqa: E402
from dher.corrections.filtered import Filtered  # noqa: E402
from dher.envs.goal import make_env, parse_reward_range  # noqa: E402
from dher.replay.buffer import EpisodeBuffer  # noqa: E402
from dher.replay.her import HindsightSampler  # noqa: E402

#: (name, the sampler's strategy, what a rejected row redraws; None: plain HER, no rule)
READINGS = (("HER (no rule)", "future", None), ("row", "future", "row"), ("goal", "future", "goal"),
            ("random", "random", "row"))


def load_buffer(run_dir: Path) -> tuple[EpisodeBuffer, dict, object]:
    """The run's stored episodes, its config and its env spec (for the reward function)."""
    state = runio.load_checkpoint(run_dir)
    cfg = json.loads((run_dir / "config.json").read_text())
    env, spec = make_env(cfg["env_id"], seed=0, max_episode_steps=cfg.get("max_episode_steps"),
                         env_module=cfg.get("env_module") or "", lean=bool(cfg.get("lean_env")))
    env.close()
    given = parse_reward_range(cfg.get("reward_range", "auto"))  # the run's own range, as its trainer reads it
    if given is not None:
        spec = dataclasses.replace(spec, reward_range=given)
    shares = state["buffer"]
    if not isinstance(shares, dict) or "size" not in shares:
        raise ValueError(f"{run_dir}: the checkpoint holds no replay buffer this script reads")
    n = int(shares["size"])
    obs_dim = shares["obs"].shape[-1]
    goal_dim, act_dim = shares["g"].shape[-1], shares["actions"].shape[-1]
    state_dim = shares["states"].shape[-1] if "states" in shares else 0
    out = EpisodeBuffer(n * spec.horizon, spec.horizon, obs_dim, goal_dim, act_dim, state_dim=state_dim)
    out.load_state_dict(shares)
    return out, {**cfg, "epoch": state.get("epoch")}, spec


def measure(buffer: EpisodeBuffer, spec, strategy: str, resample: str | None, batches: int, batch_size: int,
            replay_k: float = 4.0, seed: int = 0) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    sampler = HindsightSampler(spec.reward_fn, strategy, replay_k)
    hit = float(spec.reward_range[1])
    ctx = Context(agent=None, buffer=buffer, max_u=spec.max_u, random_eps=0.0, reward_fn=spec.reward_fn,
                  reward_hit=hit, resample=lambda k: sampler.sample(buffer, k, rng), rng=rng,
                  regoal=lambda batch, rows: sampler.regoal(buffer, batch, rows, rng))
    rule = None if resample is None else Filtered(CorrectionConfig(correction="filtered", filtered_resample=resample))
    got: dict[str, list[float]] = {"rejected": [], "original goals": [], "reached": [], "moving": []}
    for _ in range(batches):
        batch = sampler.sample(buffer, batch_size, rng)
        got["rejected"].append(rule.resample(batch, ctx)["filtered_rejected"] if rule else float("nan"))
        got["original goals"].append(float(np.mean(~batch.relabelled)))
        got["reached"].append(float(np.mean(batch.reward == hit)))
        got["moving"].append(float(np.mean(np.linalg.norm(batch.next_ag - batch.ag, axis=-1) > 1e-6)))
    return {k: float(np.mean(v)) for k, v in got.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", type=Path)
    p.add_argument("--batches", type=int, default=50)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--out", type=Path, help="also write the table here (markdown)")
    a = p.parse_args(argv)
    if a.batches < 1 or a.batch_size < 1:
        p.error("--batches and --batch-size are integers >= 1")
    try:
        buffer, cfg, spec = load_buffer(a.run_dir)
    except (OSError, ValueError, KeyError) as exc:
        print(f"filtered_share: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    lines = [f"Filtered-HER's readings on the buffer of {a.run_dir.name} (epoch {cfg['epoch']}, {buffer.size} "
             f"episodes of {spec.horizon} steps, correction {cfg.get('correction')}): {a.batches} batches of "
             f"{a.batch_size} rows each, HER sampler k = {cfg.get('replay_k', 4.0):g} (`scripts/filtered_share.py`).", "",
             "| reading | rejected (first round) | original goals | reached | moving |", "|---|---|---|---|---|"]
    for name, strategy, resample in READINGS:
        m = measure(buffer, spec, strategy, resample, a.batches, a.batch_size, float(cfg.get("replay_k", 4.0)))
        rej = "-" if m["rejected"] != m["rejected"] else f"{m['rejected']:.3f}"
        lines.append(f"| {name} | {rej} | {m['original goals']:.3f} | {m['reached']:.3f} | {m['moving']:.3f} |")
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if a.out:
        a.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
