"""Generate D4RL-style locomotion datasets locally, by the D4RL recipe (Fu et al. 2020, section 4
and appendix), since the real files cannot be downloaded here.  These files are NOT D4RL's:
scores on them must never be reported as D4RL scores.

Recipe, on Gymnasium's MuJoCo v5 envs:

1. train a behaviour policy online with SAC (:mod:`dher.offline.sac`), uniform random actions
   for the first ``start_steps``;
2. every ``eval_every`` steps measure the deterministic return; the first time it reaches
   ``medium_return`` (default a third of D4RL's expert reference return, ALGORITHMS.md section 4)
   snapshot the policy as ``medium`` and keep the replay buffer up to that step as
   ``medium-replay``;
3. train on to ``total_steps``: the final policy is ``expert``;
4. write ``medium`` and ``expert`` (``dataset_steps`` samples each, actions *sampled* from the
   policy, not its mean), ``medium-expert`` (their concatenation), ``medium-replay`` and
   ``random`` (uniform actions), each with metadata (policy, steps, returns, seeds, versions),
   plus the two policies' weights so that datasets can be re-rolled without retraining.

Sizes are parameters; D4RL used 1e6 samples per dataset and 1e6 SAC steps.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from ..config import doc
from ..runio import versions
from .datasets import write_d4rl
from .sac import SAC
from .scores import D4RL_REF

ENV_IDS = {"hopper": "Hopper-v5", "halfcheetah": "HalfCheetah-v5", "walker2d": "Walker2d-v5"}


@dataclass
class GenerateConfig:
    env: str = doc("hopper, halfcheetah or walker2d (Gymnasium MuJoCo v5)", "hopper")
    total_steps: int = doc("SAC steps to the expert policy (D4RL: 1e6)", 1_000_000)
    start_steps: int = doc("uniform random actions before SAC acts and learns", 10_000)
    eval_every: int = doc("steps between deterministic evaluations", 5_000)
    eval_episodes: int = doc("episodes per evaluation", 5)
    medium_return: float = doc("return that makes the medium policy; 0 means D4RL's expert reference / 3", 0.0)
    dataset_steps: int = doc("samples in each of medium, expert and random (D4RL: 1e6)", 1_000_000)
    seed: int = doc("seed of SAC, the envs and the rollouts", 0)
    out_dir: str = doc("datasets are written to OUT_DIR/<env>/", "datasets")


def _flat(steps: int, obs_dim: int, act_dim: int, nq: int, nv: int) -> dict[str, np.ndarray]:
    return {"observations": np.zeros((steps, obs_dim), np.float32), "next_observations": np.zeros((steps, obs_dim),
            np.float32), "actions": np.zeros((steps, act_dim), np.float32), "rewards": np.zeros(steps, np.float32),
            "terminals": np.zeros(steps, bool), "timeouts": np.zeros(steps, bool),
            "infos/qpos": np.zeros((steps, nq), np.float32), "infos/qvel": np.zeros((steps, nv), np.float32)}


def collect(env, policy, steps: int, seed: int, data: dict | None = None, start: int = 0, on_step=None):
    """Run ``policy(obs) -> action`` for ``steps`` env steps into flat D4RL arrays."""
    u = env.unwrapped
    data = data if data is not None else _flat(steps, env.observation_space.shape[0], env.action_space.shape[0],
                                               u.model.nq, u.model.nv)
    obs, _ = env.reset(seed=seed)
    returns, ep_ret = [], 0.0
    for i in range(start, start + steps):
        data["infos/qpos"][i], data["infos/qvel"][i] = u.data.qpos, u.data.qvel
        act = policy(obs)
        nxt, r, term, trunc, _ = env.step(act)
        data["observations"][i], data["actions"][i], data["rewards"][i] = obs, act, r
        data["next_observations"][i], data["terminals"][i], data["timeouts"][i] = nxt, term, trunc
        ep_ret += r
        if on_step is not None:
            on_step(i)
        if term or trunc:
            returns.append(ep_ret)
            ep_ret = 0.0
            obs, _ = env.reset()
        else:
            obs = nxt
    if not (data["terminals"][start + steps - 1] or data["timeouts"][start + steps - 1]):
        data["timeouts"][start + steps - 1] = True  # the data ends here: a time-limit cut
    return data, returns


def evaluate(env, sac: SAC, episodes: int, seed: int) -> float:
    rets = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        done, ret = False, 0.0
        while not done:
            obs, r, term, trunc, _ = env.step(sac.act(obs[None], deterministic=True)[0])
            ret += r
            done = term or trunc
        rets.append(ret)
    return float(np.mean(rets))


def _slice(data: dict, n: int) -> dict:
    return {k: v[:n] for k, v in data.items()}


def generate(cfg: GenerateConfig, log=print) -> dict[str, Path]:
    if cfg.env not in ENV_IDS:
        raise ValueError(f"unknown env {cfg.env!r}; choose from {sorted(ENV_IDS)}")
    out = Path(cfg.out_dir) / cfg.env
    out.mkdir(parents=True, exist_ok=True)
    medium_return = cfg.medium_return or D4RL_REF[cfg.env][1] / 3
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    env, eval_env = gym.make(ENV_IDS[cfg.env]), gym.make(ENV_IDS[cfg.env])
    env.action_space.seed(cfg.seed)
    od, ad = env.observation_space.shape[0], env.action_space.shape[0]
    max_u = float(env.action_space.high[0])
    sac = SAC(od, ad, max_u)
    replay = _flat(cfg.total_steps, od, ad, env.unwrapped.model.nq, env.unwrapped.model.nv)
    state = {"medium_step": None, "medium_eval": None, "medium_policy": None, "evals": []}
    t0 = time.time()

    def policy(obs):
        if state["step"] < cfg.start_steps:
            return rng.uniform(-max_u, max_u, ad).astype(np.float32)
        return sac.act(obs[None])[0]

    def on_step(i):
        state["step"] = i + 1
        if i + 1 >= cfg.start_steps:
            idx = rng.integers(i + 1, size=sac.cfg.batch_size)
            sac.update(replay["observations"][idx], replay["actions"][idx], replay["rewards"][idx],
                       replay["next_observations"][idx], replay["terminals"][idx])
        if (i + 1) % cfg.eval_every == 0:
            ret = evaluate(eval_env, sac, cfg.eval_episodes, cfg.seed + 10_000)
            state["evals"].append((i + 1, ret))
            log(f"{cfg.env}: step {i + 1}/{cfg.total_steps} eval return {ret:.1f} ({time.time() - t0:.0f} s)")
            if state["medium_step"] is None and ret >= medium_return:
                state.update(medium_step=i + 1, medium_eval=ret,
                             medium_policy={k: v.clone() for k, v in sac.actor.state_dict().items()})

    state["step"] = 0
    _, train_returns = collect(env, policy, cfg.total_steps, cfg.seed, data=replay, on_step=on_step)
    if state["medium_step"] is None:
        raise RuntimeError(f"{cfg.env}: the policy never reached the medium return {medium_return:.0f} in "
                           f"{cfg.total_steps} steps (best eval {max(r for _, r in state['evals']):.0f}); "
                           "train longer or lower medium_return")
    expert_policy = {k: v.clone() for k, v in sac.actor.state_dict().items()}
    torch.save({"medium": state["medium_policy"], "expert": expert_policy, "obs_dim": od, "act_dim": ad,
                "max_u": max_u}, out / "policies.pt")

    base_meta = {"recipe": "D4RL (Fu et al. 2020) regenerated locally; NOT the D4RL files", "env_id": ENV_IDS[cfg.env],
                 "seed": cfg.seed, "versions": versions(), "config": asdict(cfg), "medium_return_threshold": medium_return}
    paths: dict[str, Path] = {}

    def write(name: str, data: dict, extra: dict, returns: list[float]) -> None:
        meta = {**base_meta, **extra, "samples": int(len(data["rewards"])), "episodes": len(returns),
                "mean_episode_return": float(np.mean(returns)) if returns else float("nan")}
        paths[name] = out / f"{cfg.env}-{name}.hdf5"
        write_d4rl(paths[name], data, meta)
        log(f"wrote {paths[name]} ({meta['samples']} samples, mean return {meta['mean_episode_return']:.1f})")

    mr = _slice(replay, state["medium_step"])
    mr_rets = train_returns[: int((mr["terminals"] | mr["timeouts"]).sum())]
    write("medium-replay", mr, {"policy": "SAC replay buffer up to the medium policy",
                                "sac_steps": state["medium_step"]}, mr_rets)
    rolled = {}
    for name, weights, steps_trained in (("medium", state["medium_policy"], state["medium_step"]),
                                         ("expert", expert_policy, cfg.total_steps)):
        sac.actor.load_state_dict(weights)
        data, rets = collect(env, lambda o: sac.act(o[None])[0], cfg.dataset_steps, cfg.seed + 1)
        rolled[name] = (data, rets)
        write(name, data, {"policy": f"SAC {name} policy, sampled actions", "sac_steps": steps_trained}, rets)
    me = {k: np.concatenate([rolled["medium"][0][k], rolled["expert"][0][k]]) for k in rolled["medium"][0]}
    write("medium-expert", me, {"policy": "medium then expert datasets, concatenated"},
          rolled["medium"][1] + rolled["expert"][1])
    data, rets = collect(env, lambda o: rng.uniform(-max_u, max_u, ad).astype(np.float32), cfg.dataset_steps,
                         cfg.seed + 2)
    write("random", data, {"policy": "uniform random actions"}, rets)
    (out / "generation.json").write_text(json.dumps({**base_meta, "evals": state["evals"],
                                                     "medium_step": state["medium_step"],
                                                     "medium_eval_return": state["medium_eval"]}, indent=2,
                                                    default=str))
    return paths
