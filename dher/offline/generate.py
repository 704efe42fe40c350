"""Generate D4RL-style locomotion datasets locally, by the D4RL recipe (Fu et al. 2020, section 4
and appendix), since the real files cannot be downloaded here.  These files are NOT D4RL's:
scores on them must never be reported as D4RL scores.

Recipe, on Gymnasium's MuJoCo v5 envs:

1. train a behaviour policy online with SAC (:mod:`dher.offline.sac`), uniform random actions
   for the first ``start_steps``; every ``eval_every`` steps measure the deterministic return
   and keep a snapshot of the actor;
2. ``expert`` is the snapshot with the best evaluation (D4RL took the final policy of a 1e6-step
   run; at this machine's budgets the last evaluation can fall in a dip, so the best is taken);
3. ``medium`` is the first snapshot whose evaluation reaches ``medium_return`` (default a third
   of the expert's evaluation, D4RL's "about a third of the expert"); ``medium-replay`` is
   the replay buffer up to that step;
4. write ``medium`` and ``expert`` (``dataset_steps`` samples each, actions *sampled* from the
   policy, not its mean), ``medium-expert`` (their concatenation), ``medium-replay`` and
   ``random`` (uniform actions), each with metadata (policy, steps, returns, seeds, versions,
   the locally measured random and expert returns for normalised scores).

What a fresh clone needs to rebuild every file in minutes is small and is written beside the
datasets: ``policies.pt`` (the medium and expert actors) and ``replay_actions.npz`` (the SAC
run's actions up to the medium step and its seed: MuJoCo is deterministic for the pinned
build, so re-simulating the actions gives ``medium-replay`` back; :func:`generate` checks this
on the run itself).  :func:`rebuild` (``dher generate --rebuild-from DIR``) rolls the datasets
from them.

Sizes are parameters; D4RL used 1e6 samples per dataset and 1e6 SAC steps.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from dataclasses import asdict, dataclass
from typing import Optional
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from ..core.fields import check_finite_fields, choice, doc, pick, require, sections_of
from ..core.runio import RunDirError, atomic_torch_save, atomic_write, safe_load, versions
from .datasets import read_d4rl, write_d4rl
from .sac import SAC, SACConfig

ENV_IDS = {"hopper": "Hopper-v5", "halfcheetah": "HalfCheetah-v5", "walker2d": "Walker2d-v5"}
#: The file formats ``dher generate`` writes.
FORMATS = ("d4rl", "minari")


def write_dataset(path: Path, data: dict, meta: dict, fmt: str = "d4rl") -> Path:
    """One dataset as a D4RL HDF5 file at ``path``, or as a Minari folder beside it (``path``
    without its ``.hdf5``); returns where it went."""
    if fmt == "minari":
        from .datasets import d4rl_to_trajectories, write_minari

        folder = Path(path).with_suffix("")
        write_minari(folder, d4rl_to_trajectories(data), meta, env_id=meta.get("env_id"))
        return folder
    write_d4rl(path, data, meta)
    return Path(path)


@dataclass
class GenerateRunConfig:
    """What ``dher generate`` builds: the env, SAC's budget, the datasets' sizes."""

    env: str = doc("hopper, halfcheetah or walker2d (Gymnasium MuJoCo v5); point: the built-in env's small set",
                   "hopper")
    total_steps: int = doc("SAC steps to the expert policy (D4RL: 1e6)", 1_000_000)
    start_steps: int = doc("uniform random actions before SAC acts and learns", 10_000)
    eval_every: int = doc("steps between deterministic evaluations", 5_000)
    checkpoint_every: int = doc("SAC steps between checkpoints of an unfinished generation (OUT_DIR/<env>/"
                                "generation.ckpt, taken at the first episode end after each multiple): the "
                                "same command again resumes from the last, as if never stopped", 25_000)
    eval_episodes: int = doc("episodes per evaluation", 5)
    medium_return: Optional[float] = doc("return that makes the medium policy; auto: a third of the expert's", None)
    dataset_steps: int = doc("samples in each of medium, expert and random (D4RL: 1e6); medium-expert is medium "
                             "and expert concatenated (twice as many), medium-replay the SAC run's replay up to the "
                             "medium policy (its own size)", 1_000_000)
    seed: int = doc("seed of SAC, the envs and the rollouts", 0)
    out_dir: str = doc("datasets are written to OUT_DIR/<env>/", "datasets")
    format: str = doc("d4rl: one HDF5 file per dataset (OUT_DIR/<env>/<env>-<subset>.hdf5); minari: one Minari "
                      "folder per dataset (OUT_DIR/<env>/<env>-<subset>/, as minari.load_dataset reads it)", "d4rl")

    def validate(self) -> None:
        check_finite_fields(self, GenerateRunConfig)
        choice(self, "format", FORMATS)
        if self.env not in (*ENV_IDS, "point"):
            raise ValueError(f"--env must be one of {', '.join((*ENV_IDS, 'point'))}, got {self.env!r}")
        for name in ("total_steps", "eval_every", "eval_episodes", "dataset_steps", "checkpoint_every"):
            require(self, name, getattr(self, name) >= 1, "an integer >= 1")
        for name in ("start_steps", "seed"):
            require(self, name, getattr(self, name) >= 0, "an integer >= 0")
        require(self, "start_steps", self.start_steps <= self.total_steps, f"at most --total-steps ({self.total_steps})")
        require(self, "medium_return", self.medium_return is None or self.medium_return >= 0,
                ">= 0 or auto (a third of the expert's return)")


@dataclass
class GenerateConfig(SACConfig, GenerateRunConfig):
    """``dher generate``'s configuration: the run section and SAC's (:class:`~dher.offline.sac.SACConfig`)."""

    def validate(self) -> None:
        for section in sections_of(GenerateConfig):
            section.validate(self)


def _flat(steps: int, obs_dim: int, act_dim: int, nq: int, nv: int) -> dict[str, np.ndarray]:
    return {"observations": np.zeros((steps, obs_dim), np.float32), "next_observations": np.zeros((steps, obs_dim),
            np.float32), "actions": np.zeros((steps, act_dim), np.float32), "rewards": np.zeros(steps, np.float32),
            "terminals": np.zeros(steps, bool), "timeouts": np.zeros(steps, bool),
            "infos/qpos": np.zeros((steps, nq), np.float32), "infos/qvel": np.zeros((steps, nv), np.float32)}


def collect(env, policy, steps: int, seed: int | None, data: dict | None = None, start: int = 0, on_step=None):
    """Run ``policy(obs) -> action`` for ``steps`` env steps into flat D4RL arrays."""
    u = env.unwrapped
    data = data if data is not None else _flat(steps, env.observation_space.shape[0], env.action_space.shape[0],
                                               u.model.nq, u.model.nv)
    obs, _ = env.reset(seed=seed)  # seed None: the env's own generator goes on (a resumed generation's)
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


def budget_cuts(data: dict, returns: list) -> list[int]:
    """The rows of :func:`collect`'s data where its step budget cut an episode (marked as a
    timeout there): its last row, when the episodes the env ended are one fewer than the ends."""
    ends = int(np.count_nonzero(np.asarray(data["terminals"]) | np.asarray(data["timeouts"])))
    return [len(data["rewards"]) - 1] if ends == len(returns) + 1 else []


def replay_actions(env, actions: np.ndarray, seed: int) -> dict:
    """Re-simulate a recorded run from its actions: ``reset(seed)`` once, then the actions, with
    an unseeded ``reset()`` at every episode end, exactly as :func:`collect` ran it.  MuJoCo is
    deterministic for a fixed build (mujoco is pinned), so this rebuilds ``medium-replay`` from
    its actions alone, the compact form that is shipped."""
    it = iter(np.asarray(actions, np.float32))
    data, rets = collect(env, lambda o: next(it), len(actions), seed)
    return data, rets


def _policy_fn(actor_state: dict, od: int, ad: int, max_u: float, seed: int, sac_cfg: SACConfig):
    sac = SAC(od, ad, max_u, sac_cfg)
    sac.actor.load_state_dict(actor_state)
    gen = torch.Generator().manual_seed(seed)

    @torch.no_grad()
    def act(obs):  # a sampled (not the mean) action, from a seeded generator
        mu, log_std = sac.actor.net(torch.as_tensor(obs[None], dtype=torch.float32)).chunk(2, -1)
        std = log_std.clamp(-20.0, 2.0).exp()
        u = mu + std * torch.randn(mu.shape, generator=gen)
        return (max_u * torch.tanh(u))[0].numpy()

    return act


def write_datasets(env_name: str, policies: dict, replay_act: np.ndarray, replay_seed: int, dataset_steps: int,
                   seed: int, out: Path, base_meta: dict, log=print, fmt: str = "d4rl") -> dict[str, Path]:
    """Roll the five datasets from the behaviour policies (``policies.pt`` content) and the
    recorded actions of the SAC run up to the medium policy.  Shared by :func:`generate` and
    :func:`rebuild`, so shipped policies give the same files as a fresh generation."""
    env = gym.make(ENV_IDS[env_name])
    od, ad, max_u = policies["obs_dim"], policies["act_dim"], policies["max_u"]
    # the actors' sizes (files written before they were recorded used the defaults)
    sac_cfg = SACConfig(hidden=policies.get("hidden", SACConfig.hidden), layers=policies.get("layers", SACConfig.layers))
    rng = np.random.default_rng(seed + 2)
    rolled = {}
    for k, (name, fn) in enumerate((
            ("medium", _policy_fn(policies["medium"], od, ad, max_u, seed + 1, sac_cfg)),
            ("expert", _policy_fn(policies["expert"], od, ad, max_u, seed + 1, sac_cfg)),
            ("random", lambda o: rng.uniform(-max_u, max_u, ad).astype(np.float32)))):
        rolled[name] = collect(env, fn, dataset_steps, seed + 1 + k)
    rolled["medium-replay"] = replay_actions(env, replay_act, replay_seed)
    rolled["medium-expert"] = ({k: np.concatenate([rolled["medium"][0][k], rolled["expert"][0][k]])
                                for k in rolled["medium"][0]}, rolled["medium"][1] + rolled["expert"][1])
    local = {"local_random_return": float(np.mean(rolled["random"][1])),
             "local_expert_return": float(np.mean(rolled["expert"][1]))}
    policy_text = {"medium": f"SAC medium policy (step {policies['medium_step']}), sampled actions",
                   "expert": f"SAC expert policy (step {policies['expert_step']}), sampled actions",
                   "random": "uniform random actions",
                   "medium-replay": f"SAC replay buffer up to the medium policy (step {policies['medium_step']})",
                   "medium-expert": "medium then expert datasets, concatenated"}
    cuts = {name: budget_cuts(*rolled[name]) for name in ("medium", "expert", "random", "medium-replay")}
    n_medium = len(rolled["medium"][0]["rewards"])
    cuts["medium-expert"] = cuts["medium"] + [n_medium + r for r in cuts["expert"]]
    paths: dict[str, Path] = {}
    for name in DATASETS:
        data, rets = rolled[name]
        # the rows where the sample budget cut an episode, marked as timeouts (the concatenation needs
        # the mark): the datasets table counts their episodes as cut off, as the returns here do
        meta = {**base_meta, **local, "dataset": f"{env_name}-{name}", "policy": policy_text[name],
                "budget_cut_rows": cuts[name],
                "samples": int(len(data["rewards"])), "episodes": len(rets),
                "mean_episode_return": float(np.mean(rets)) if rets else float("nan"),
                "medium_step": policies["medium_step"], "expert_step": policies["expert_step"]}
        paths[name] = write_dataset(out / f"{env_name}-{name}.hdf5", data, meta, fmt)
        log(f"wrote {paths[name]} ({meta['samples']} samples, {meta['episodes']} episodes, "
            f"mean return {meta['mean_episode_return']:.1f})")
    return paths


@contextlib.contextmanager
def _folder_held(out: Path):
    """``out`` locked for one generation or rebuild: a second ``dher generate`` into the same
    folder is refused at once, before its checks, instead of both passing them and the later one's
    datasets replacing the earlier one's hours of work.  The lock is ``flock`` on the folder itself
    (no lock file among the datasets), freed by the kernel when the process ends, however it ends;
    a folder it made and nothing filled is removed again."""
    import fcntl

    made = [p for p in (out, *out.parents) if not p.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(out, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError as exc:
        raise RunDirError(f"cannot create {out}: {exc.strerror or exc}") from exc
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise RunDirError(f"{out} is in use by another dher generate (it holds the folder's lock); wait for "
                              "it to end or pick another --out-dir") from None
        yield
    finally:
        with contextlib.suppress(OSError):  # removed while still locked: no other generation can take it
            for folder in made:  # deepest first; stops at the first that is not empty
                folder.rmdir()
        os.close(fd)


def generate(cfg: GenerateConfig, log=print, overwrite: bool = False) -> dict[str, Path]:
    """SAC to an expert, then the five datasets by the D4RL recipe, in ``OUT_DIR/<env>/``.  A folder
    that holds a generation (``policies.pt``, hours of SAC) is refused unless ``overwrite``; one
    another generation is writing is refused."""
    if cfg.env not in ENV_IDS:
        raise ValueError(f"unknown env {cfg.env!r}; choose from {sorted(ENV_IDS)}")
    with _folder_held(Path(cfg.out_dir) / cfg.env):
        return _generate(cfg, log, overwrite)


#: An unfinished generation's checkpoint, in its folder; removed when the generation ends.
CHECKPOINT = "generation.ckpt"
#: Fields a resumed generation may change: the out folder and the cadence change nothing it
#: computes; the datasets' sizes, format and medium return are used only once SAC has ended.
RESUME_FREE = ("out_dir", "checkpoint_every", "dataset_steps", "format", "medium_return")
#: What a generation checkpoint holds (:func:`_generate`'s ``checkpoint``), and its ``overwrite``: the
#: generation was started with ``--overwrite`` and replaces the folder's earlier one when it ends.
CHECKPOINT_KEYS = ("config", "next", "sac", "rng", "torch_rng", "env_rng", "replay", "snapshots", "elapsed")


def _plain_config(cfg: GenerateConfig) -> dict:
    """``cfg``'s fields as plain Python values (a NumPy scalar given from Python as its number): a
    checkpoint holds nothing ``safe_load`` refuses."""
    return {k: v.item() if isinstance(v, np.generic) else v for k, v in asdict(cfg).items()}


def _saved_generation(path: Path, cfg: GenerateConfig) -> dict:
    """An unfinished generation's checkpoint, refused unless it was made with ``cfg``'s settings
    (but :data:`RESUME_FREE`): resuming it under others would give datasets of no one setting."""
    saved = safe_load(path, "generation checkpoint")
    missing = [k for k in CHECKPOINT_KEYS if k not in saved] if isinstance(saved, dict) else list(CHECKPOINT_KEYS)
    if missing or not isinstance(saved.get("config"), dict):
        raise RunDirError(f"{path} is not a whole generation checkpoint (no {', '.join(missing) or 'config'}): remove "
                          "it, or pass --overwrite to start the generation afresh")
    here = _plain_config(cfg)
    differ = [f"{k} ({saved['config'].get(k)!r} there, {here[k]!r} here)" for k in here
              if k not in RESUME_FREE and saved["config"].get(k) != here[k]]
    if differ:
        raise ValueError(f"{path.parent} holds an unfinished generation (at SAC step {saved['next']}) with other "
                         f"settings: {', '.join(differ)}; the same command as it was resumes it, --overwrite starts "
                         "afresh with these, or pick another --out-dir")
    return saved


def _generate(cfg: GenerateConfig, log, overwrite: bool) -> dict[str, Path]:
    cfg = GenerateConfig(**_plain_config(cfg))  # a NumPy seed from Python: gymnasium takes only an int
    out = Path(cfg.out_dir) / cfg.env
    ckpt = out / CHECKPOINT
    if overwrite and (ckpt.exists() or ckpt.is_symlink()):
        ckpt.unlink()
    saved = _saved_generation(ckpt, cfg) if ckpt.exists() else None
    # A generation started with --overwrite replaces the folder's earlier one when it ends; resumed
    # (the same command without --overwrite: with it, it starts afresh) it still does.
    replacing = overwrite or bool(saved is not None and saved.get("overwrite"))
    if (out / "policies.pt").exists() and not replacing:
        raise FileExistsError(f"{out} already holds a generation ({out / 'policies.pt'}); rebuild its datasets with "
                              f"--rebuild-from {out} --out-dir ANOTHER, pass --overwrite to replace it, or pick "
                              "another --out-dir")
    if not replacing:
        refuse_existing_datasets(cfg.env, cfg.out_dir, cfg.format)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    env, eval_env = gym.make(ENV_IDS[cfg.env]), gym.make(ENV_IDS[cfg.env])
    env.action_space.seed(cfg.seed)
    od, ad = env.observation_space.shape[0], env.action_space.shape[0]
    max_u = float(env.action_space.high[0])
    sac = SAC(od, ad, max_u, pick(cfg, SACConfig))
    replay = _flat(cfg.total_steps, od, ad, env.unwrapped.model.nq, env.unwrapped.model.nv)
    state = {"step": 0, "snapshots": [], "next_checkpoint": cfg.checkpoint_every}
    t0 = time.time()
    if saved is not None:  # every state the run goes on from, as it was after the step before ``next``
        start = int(saved["next"])
        for k, v in saved["replay"].items():
            replay[k][:start] = np.asarray(v)
        sac.load_state_dict(saved["sac"])
        rng.bit_generator.state = saved["rng"]
        torch.set_rng_state(saved["torch_rng"])
        env_rng = np.random.Generator(np.random.PCG64())
        env_rng.bit_generator.state = saved["env_rng"]
        env.unwrapped.np_random = env_rng  # the next reset (an episode's end) draws as it would have
        state.update(step=start, snapshots=[tuple(x) for x in saved["snapshots"]],
                     next_checkpoint=(start // cfg.checkpoint_every + 1) * cfg.checkpoint_every)
        t0 -= float(saved["elapsed"])
        log(f"{cfg.env}: resuming the SAC run at step {start}/{cfg.total_steps} from {ckpt}")
    else:
        start = 0

    def checkpoint(i):
        """The run after step ``i``, which ended an episode (its reset is still to come)."""
        saved = {"config": _plain_config(cfg), "overwrite": replacing, "next": i + 1, "sac": sac.state_dict(),
                 "rng": rng.bit_generator.state,
                 "torch_rng": torch.get_rng_state(), "env_rng": env.unwrapped.np_random.bit_generator.state,
                 "replay": {k: v[:i + 1] for k, v in replay.items()}, "snapshots": state["snapshots"],
                 "elapsed": time.time() - t0}
        atomic_torch_save(saved, ckpt)
        state["next_checkpoint"] = ((i + 1) // cfg.checkpoint_every + 1) * cfg.checkpoint_every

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
            state["snapshots"].append((i + 1, ret, {k: v.clone() for k, v in sac.actor.state_dict().items()}))
            log(f"{cfg.env}: step {i + 1}/{cfg.total_steps} eval return {ret:.1f} ({time.time() - t0:.0f} s)")
        if i + 1 >= state["next_checkpoint"] and i + 1 < cfg.total_steps and (replay["terminals"][i] or
                                                                                replay["timeouts"][i]):
            checkpoint(i)

    collect(env, policy, cfg.total_steps - start, None if saved is not None else cfg.seed, data=replay, start=start,
            on_step=on_step)
    if not state["snapshots"]:
        raise ValueError(f"eval_every {cfg.eval_every} > total_steps {cfg.total_steps}: no policy was evaluated")
    evals = [(s, r) for s, r, _ in state["snapshots"]]
    e_idx = max(range(len(evals)), key=lambda k: evals[k][1])
    expert_step, expert_eval = evals[e_idx]
    threshold = cfg.medium_return if cfg.medium_return is not None else expert_eval / 3.0
    m_idx = next((k for k, (_, r) in enumerate(evals) if r >= threshold), None)
    if m_idx is None:
        raise RuntimeError(f"{cfg.env}: the policy never reached the medium return {threshold:.0f} in "
                           f"{cfg.total_steps} steps (best eval {expert_eval:.0f}); train longer or lower medium_return")
    medium_step, medium_eval = evals[m_idx]
    policies = {"medium": state["snapshots"][m_idx][2], "expert": state["snapshots"][e_idx][2], "obs_dim": od,
                "act_dim": ad, "max_u": max_u, "medium_step": medium_step, "expert_step": expert_step,
                "medium_eval_return": medium_eval, "expert_eval_return": expert_eval, "hidden": cfg.hidden,
                "layers": cfg.layers}
    # written beside and renamed over: an interrupted generation never leaves half a file
    atomic_torch_save(policies, out / "policies.pt")
    atomic_write(out / "replay_actions.npz", lambda fh: np.savez_compressed(
        fh, actions=replay["actions"][:medium_step], seed=cfg.seed), mode="wb")
    with contextlib.suppress(FileNotFoundError):
        ckpt.unlink()  # the policies and the recorded actions stand for the SAC run now (--rebuild-from rolls them)
    base_meta = {"recipe": "D4RL (Fu et al. 2020) regenerated locally; NOT the D4RL files", "env_id": ENV_IDS[cfg.env],
                 "seed": cfg.seed, "versions": versions(), "config": asdict(cfg), "medium_return_threshold": threshold}
    paths = write_datasets(cfg.env, policies, replay["actions"][:medium_step], cfg.seed, cfg.dataset_steps, cfg.seed,
                           out, base_meta, log, cfg.format)
    if paths["medium-replay"].suffix == ".hdf5":
        rebuilt = read_d4rl(paths["medium-replay"])
    else:
        from .datasets import load, trajectories_to_d4rl

        rebuilt = trajectories_to_d4rl(load(paths["medium-replay"]).trajectories)
    if not np.allclose(rebuilt["observations"], replay["observations"][:medium_step], atol=1e-4):
        log("warning: re-simulating the recorded actions does not reproduce the SAC run's observations; "
            "medium-replay was written from the re-simulation")
    text = json.dumps({**base_meta, "evals": evals, "medium_step": medium_step, "medium_eval_return": medium_eval,
                       "expert_step": expert_step, "expert_eval_return": expert_eval,
                       "train_minutes": (time.time() - t0) / 60}, indent=2, default=str)
    atomic_write(out / "generation.json", lambda fh: fh.write(text))
    return paths


DATASETS = ("medium", "medium-replay", "medium-expert", "expert", "random")


def dataset_targets(env_name: str, out_dir: str | Path, fmt: str = "d4rl") -> list[Path]:
    """Where the five datasets of ``env_name`` go in ``out_dir``: HDF5 files, or Minari folders."""
    out = Path(out_dir) / env_name
    return [out / (f"{env_name}-{name}" + ("" if fmt == "minari" else ".hdf5")) for name in DATASETS]


def refuse_existing_datasets(env_name: str, out_dir: str | Path, fmt: str = "d4rl") -> None:
    """A dataset already in ``out_dir`` is not replaced unless asked (it may have been rolled at
    another size, or be a file the user put there)."""
    there = [p for p in dataset_targets(env_name, out_dir, fmt) if p.exists()]
    if there:
        raise FileExistsError(f"{len(there)} of the datasets already exist (first: {there[0]}): pass --overwrite "
                              "(overwrite=True) to replace them, or pick another --out-dir")


def rebuild(env_name: str, source: str | Path, out_dir: str | Path, dataset_steps: int, seed: int = 0,
            log=print, fmt: str = "d4rl", overwrite: bool = False) -> dict[str, Path]:
    """The five datasets from shipped ``policies.pt`` and ``replay_actions.npz`` (minutes, no SAC).
    Datasets already in ``out_dir`` are refused, before any rollout, unless ``overwrite``; so is a
    folder another generation is writing."""
    if env_name not in ENV_IDS:
        raise ValueError(f"unknown env {env_name!r}; choose from {sorted(ENV_IDS)}")
    with _folder_held(Path(out_dir) / env_name):
        return _rebuild(env_name, source, out_dir, dataset_steps, seed, log, fmt, overwrite)


def _rebuild(env_name: str, source: str | Path, out_dir: str | Path, dataset_steps: int, seed: int, log, fmt: str,
             overwrite: bool) -> dict[str, Path]:
    if not overwrite:
        refuse_existing_datasets(env_name, out_dir, fmt)
    source = Path(source)
    for f in ("policies.pt", "replay_actions.npz"):
        if not (source / f).exists():
            raise FileNotFoundError(f"{source / f} is missing: rebuild needs a generation's policies.pt and "
                                    "replay_actions.npz")
    policies = safe_load(source / "policies.pt", "behaviour policies")
    try:
        with np.load(source / "replay_actions.npz") as npz:  # allow_pickle stays False: arrays only
            rec = {"actions": npz["actions"], "seed": npz["seed"]}
    except (OSError, ValueError, KeyError, EOFError, __import__("zipfile").BadZipFile) as exc:
        raise ValueError(f"{source / 'replay_actions.npz'} cannot be read (truncated or not a generation's "
                         f"recorded actions: {' '.join(str(exc).split()) or type(exc).__name__})") from None
    env = gym.make(ENV_IDS[env_name])
    want = (int(env.observation_space.shape[0]), int(env.action_space.shape[0]))
    env.close()
    have = (policies.get("obs_dim"), policies.get("act_dim")) if isinstance(policies, dict) else (None, None)
    if have != want:
        raise ValueError(f"{source / 'policies.pt'} holds policies for {have[0]} observation and {have[1]} action "
                         f"dims; {ENV_IDS[env_name]} has {want[0]} and {want[1]} (a folder of another env?)")
    if len(rec["actions"]) and np.asarray(rec["actions"]).shape[-1] != want[1]:
        raise ValueError(f"{source / 'replay_actions.npz'} records {np.asarray(rec['actions']).shape[-1]}-dim actions; "
                         f"{ENV_IDS[env_name]} takes {want[1]}")
    out = Path(out_dir) / env_name
    out.mkdir(parents=True, exist_ok=True)
    gen = json.loads((source / "generation.json").read_text()) if (source / "generation.json").exists() else {}
    base_meta = {"recipe": "D4RL (Fu et al. 2020) regenerated locally from shipped behaviour policies; "
                           "NOT the D4RL files", "env_id": ENV_IDS[env_name], "seed": seed, "versions": versions(),
                 "source": str(source), "generation": gen.get("config", {})}
    return write_datasets(env_name, policies, rec["actions"], int(rec["seed"]), dataset_steps, seed, out,
                          base_meta, log, fmt)


# --------------------------------------------------------------------------- the built-in env
def rollout_trajectories(env, policy, episodes: int, seed: int) -> list:
    """``episodes`` episodes of ``policy(obs, rng) -> action`` on a Box-observation env."""
    from .datasets import Trajectory

    rng = np.random.default_rng(seed)
    trajs = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        o, a, r, te, tr = [obs], [], [], [], []
        done = False
        while not done:
            act = np.asarray(policy(obs, rng), np.float32)
            obs, rew, term, trunc, _ = env.step(act)
            o.append(obs), a.append(act), r.append(rew), te.append(term), tr.append(trunc)
            done = term or trunc
        trajs.append(Trajectory(np.asarray(o, np.float32), np.asarray(a, np.float32), np.asarray(r, np.float32),
                                np.asarray(te, bool), np.asarray(tr, bool)))
    return trajs


def point_references(seed: int, env=None) -> dict[str, float]:
    """The point env's locally measured reference returns, for normalised scores: the mean return
    of 100 episodes of uniform random actions and of 100 of the goal-directed policy (seeds from
    ``seed``), at the env's own 20 steps."""
    from .train import make_offline_env

    env = env or make_offline_env("dher/PointGoal-v0")
    rand = rollout_trajectories(env, lambda o, rng: rng.uniform(-1.0, 1.0, 2), 100, seed + 10_000)
    best = rollout_trajectories(env, lambda o, rng: np.clip(5.0 * (o[4:6] - o[0:2]), -1.0, 1.0), 100, seed + 20_000)
    return {"local_random_return": float(np.mean([t.ret for t in rand])),
            "local_expert_return": float(np.mean([t.ret for t in best]))}


def _point_policy(expert_share: float, noise: float) -> str:
    """The behaviour of the point datasets, in words (the datasets table's behaviour column)."""
    return (f"uniform random; in {expert_share:.0%} of episodes goal-directed "
            f"(5 x the goal offset) + N(0, {noise:g}^2) noise")


def _new_dataset(path: Path, episodes: int, overwrite: bool) -> None:
    """Refuse what a point dataset cannot be written as: no episodes, or over an existing dataset
    (runs trained on it would no longer resume or evaluate: their data is fingerprinted) unless
    ``overwrite``."""
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists (runs trained on it resume and evaluate only on the same data): pass "
                              "overwrite=True to replace it, or another path")


def point_dataset(path: str | Path, episodes: int = 200, expert_share: float = 0.3, noise: float = 0.6,
                  seed: int = 0, overwrite: bool = False) -> Path:
    """A small D4RL-layout dataset of ``dher/PointGoal-v0`` (observation and goal flattened):
    uniform random actions, and in ``expert_share`` of the episodes a goal-directed policy with
    Gaussian noise ``noise``.  Metadata carry the locally measured random and expert returns.  An
    existing ``path`` is refused unless ``overwrite``."""
    from .datasets import trajectories_to_d4rl
    from .train import make_offline_env

    _new_dataset(Path(path), episodes, overwrite)

    env = make_offline_env("dher/PointGoal-v0")

    def expert(obs, rng, sd=0.0):
        return np.clip(5.0 * (obs[4:6] - obs[0:2]) + sd * rng.standard_normal(2), -1.0, 1.0)

    def behaviour(obs, rng):
        if rng.random() < expert_share:
            return expert(obs, rng, noise)
        return rng.uniform(-1.0, 1.0, 2)

    trajs = rollout_trajectories(env, behaviour, episodes, seed)
    meta = {"recipe": "built-in point env: random and noisy goal-directed actions", "env_id": "dher/PointGoal-v0",
            "policy": _point_policy(expert_share, noise), "episodes": episodes, "expert_share": expert_share, "noise": noise, "seed": seed,
            "mean_episode_return": float(np.mean([t.ret for t in trajs])), **point_references(seed, env),
            "versions": versions()}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_d4rl(path, trajectories_to_d4rl(trajs), meta)
    return path


def point_goal_dataset(folder: str | Path, episodes: int = 200, expert_share: float = 0.3, noise: float = 0.6,
                       seed: int = 0, overwrite: bool = False) -> Path:
    """A small Minari folder of ``dher/PointGoal-v0`` with its goal-dict observations kept whole
    (observation, achieved_goal, desired_goal): the same behaviour as :func:`point_dataset`
    (uniform random actions, and in ``expert_share`` of the episodes a noisy goal-directed policy),
    for goal-conditioned learning with the dataset's own goals.  An existing ``folder`` is refused
    unless ``overwrite``."""
    from .datasets import Trajectory, write_minari
    from ..envs import goal as _envs  # noqa: F401  registers dher's own envs

    _new_dataset(Path(folder), episodes, overwrite)

    env = gym.make("dher/PointGoal-v0")
    rng = np.random.default_rng(seed)
    trajs, successes = [], []
    for ep in range(episodes):
        o, _ = env.reset(seed=seed + ep)
        directed = rng.random() < expert_share
        obs, ag, dg, acts, rews, terms, truncs = [o["observation"]], [o["achieved_goal"]], [o["desired_goal"]], [], [], [], []
        done, info = False, {}
        while not done:
            if directed:
                a = np.clip(5.0 * (o["desired_goal"] - o["achieved_goal"]) + noise * rng.standard_normal(2), -1.0, 1.0)
            else:
                a = rng.uniform(-1.0, 1.0, 2)
            o, r, term, trunc, info = env.step(a.astype(np.float32))
            obs.append(o["observation"]), ag.append(o["achieved_goal"]), dg.append(o["desired_goal"])
            acts.append(a), rews.append(r), terms.append(term), truncs.append(trunc)
            done = term or trunc
        successes.append(float(info.get("is_success", 0.0)))
        trajs.append(Trajectory(np.concatenate([np.array(obs), np.array(dg)], 1).astype(np.float32),
                                np.array(acts, np.float32), np.array(rews, np.float32), np.array(terms, bool),
                                np.array(truncs, bool), np.array(ag, np.float32), 2))
    env.close()
    meta = {"recipe": "built-in point env with its goals: random and noisy goal-directed actions",
            "env_id": "dher/PointGoal-v0", "policy": _point_policy(expert_share, noise), "episodes": episodes,
            "expert_share": expert_share, "noise": noise, "seed": seed, "behaviour_success": float(np.mean(successes)),
            "mean_episode_return": float(np.mean([t.ret for t in trajs])), **point_references(seed),
            "versions": versions()}
    write_minari(Path(folder), trajs, meta, env_id="dher/PointGoal-v0")
    return Path(folder)
