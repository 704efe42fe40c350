"""Offline dataset files: the D4RL HDF5 layout and Minari's per-episode layout (paper section
4.2; Fu et al. 2020, D4RL; Farama's Minari).  Nothing is ever downloaded: files are read from
and written to local paths only.

D4RL layout (one HDF5 file, flat arrays of N steps, gzip-compressed when written here):
``observations [N, O]``, ``actions [N, A]``, ``rewards [N]``, ``terminals [N]``, ``timeouts [N]``,
optional ``next_observations [N, O]``, ``infos/qpos``, ``infos/qvel`` and ``metadata/*``
attributes or datasets.  Episodes end where ``terminals | timeouts``; a last episode without
either flag is kept and marked truncated.

Minari layout (a folder, as Minari 0.5 stores it): ``<dataset>/data/main_data.hdf5`` with groups
``episode_{i}`` holding T+1 ``observations`` (an array, or for a goal env a group with
``observation``, ``achieved_goal`` and ``desired_goal``, read as [observation, desired_goal]),
T ``actions``, ``rewards``, ``terminations``, ``truncations`` and an ``infos`` group, plus
``<dataset>/data/metadata.json`` (``env_spec`` and ``eval_env_spec`` as Gymnasium EnvSpec JSON,
the spaces, ``ref_min_score`` / ``ref_max_score``, ...).  A folder is read with or without the
``data/`` level, and a dataset id (``namespace/name-v0``) is looked up under
``MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``), as ``minari.load_dataset`` does.
dher reads these files itself (h5py only); the tests check both directions against the
``minari`` package: its ``DataCollector``'s folders load here and dher's open in
``minari.load_dataset``.

Every malformed file (missing key, mismatched lengths, NaN or inf, a file cut short, a
non-HDF5 file) raises :class:`DatasetError` naming the file and the problem.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

D4RL_REQUIRED = ("observations", "actions", "rewards", "terminals", "timeouts")
MINARI_REQUIRED = ("observations", "actions", "rewards", "terminations", "truncations")


class DatasetError(ValueError):
    """A dataset file cannot be used; the message names the file and the problem."""


@dataclass
class Trajectory:
    """One episode: T+1 observations, T actions / rewards / flags.  An episode of a goal env holds
    its observations flattened as ``[observation, desired_goal]`` (the last ``goal_dim`` columns are
    the desired goal) and, when the data has them, its T+1 ``achieved_goals``: then offline
    goal-conditioned learning relabels with the dataset's own goals."""

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    achieved_goals: np.ndarray | None = None
    goal_dim: int = 0
    #: False where the last observation stands in for an unknown next state (a terminal step of a
    #: D4RL file without ``next_observations``): never a hindsight goal nor a goal of the pool.
    last_known: bool = True
    #: Rewards of steps the loader dropped (a time limit's last step, whose next state is unknown):
    #: still the episode's, in its return.
    dropped_reward: float = 0.0

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def ret(self) -> float:
        return float(self.rewards.sum()) + self.dropped_reward


@dataclass
class Dataset:
    trajectories: list[Trajectory]
    metadata: dict = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        return sum(len(t) for t in self.trajectories)


def _open(path: Path, mode: str = "r"):
    """An HDF5 file; one opened to read holds its data in itself (:func:`_refuse_foreign`)."""
    import h5py

    try:
        f = h5py.File(path, mode)
    except FileNotFoundError as exc:
        raise DatasetError(f"{path}: no such file") from exc
    except OSError as exc:
        raise DatasetError(f"{path}: not a readable HDF5 file (truncated or corrupt download?): {exc}") from exc
    if mode == "r":
        try:
            _refuse_foreign(f, path)
        except BaseException:
            f.close()
            raise
    return f


def _refuse_foreign(f, path: Path) -> None:
    """Refuse a file whose data would be read from elsewhere: a link to another HDF5 file, a
    dataset stored in an external raw file, or a virtual dataset mapped onto other files.  HDF5
    follows these silently, so a dataset received from someone could make dher read any file this
    user can (its bytes would land in a run's ``run.json`` or a report)."""
    import h5py

    def link(name, info):  # a non-None return ends the visit (an exception inside it would not pass cleanly)
        if isinstance(info, h5py.ExternalLink):
            return f"{name!r} links to another file ({info.filename})"

    def obj(name, item):
        if isinstance(item, h5py.Dataset):
            if item.is_virtual:
                return f"{name!r} is a virtual dataset (its data lie in other files)"
            if item.id.get_create_plist().get_external_count():
                return f"{name!r} is stored in an external file"

    found = f.visititems_links(link) or f.visititems(obj)
    if found:
        raise DatasetError(f"{path}: {found}; a dataset's data must be in the file itself")


def _read(f, key: str, path: Path) -> np.ndarray:
    try:
        return np.asarray(f[key][()])
    except KeyError as exc:
        raise DatasetError(f"{path}: missing key {key!r}") from exc
    except OSError as exc:
        raise DatasetError(f"{path}: key {key!r} cannot be read (truncated file?): {exc}") from exc


def _check_finite(arr: np.ndarray, key: str, path: Path) -> None:
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr.reshape(len(arr), -1)).all(axis=1))[0])
        raise DatasetError(f"{path}: {key!r} holds NaN or inf (first at row {bad})")


def _per_step(arr: np.ndarray, key: str, where: Path) -> np.ndarray:
    """One value a step: shape (N,), or (N, 1) as some converters write it (flattened)."""
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.ndim != 1:
        raise DatasetError(f"{where}: {key!r} has shape {arr.shape}; one value a step, shape (N,) or (N, 1), is "
                           "expected")
    return arr


def _flags(arr: np.ndarray, key: str, where: Path) -> np.ndarray:
    """A per-step flag as bool; a value other than 0 and 1 (e.g. a float 0.5) is refused, not read as True."""
    arr = _per_step(arr, key, where)
    if arr.dtype != bool:
        bad = np.flatnonzero((arr != 0) & (arr != 1))
        if len(bad):
            raise DatasetError(f"{where}: {key!r} holds {arr[bad[0]].item()!r} at row {int(bad[0])}; a flag is 0 or 1 "
                               "(or true / false)")
    return arr.astype(bool)


# --------------------------------------------------------------------------- D4RL
def write_d4rl(path: str | Path, data: dict[str, np.ndarray], metadata: dict | None = None) -> None:
    """Write flat arrays in the D4RL layout (gzip), metadata as attributes of group ``metadata``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    from ..core.runio import atomic_replace  # lazily: runio brings torch

    with atomic_replace(path) as tmp, _open(tmp, "w") as f:  # a failed write keeps the old file, leaves no .tmp
        for key, arr in data.items():
            f.create_dataset(key, data=np.asarray(arr), compression="gzip")
        meta = f.create_group("metadata")
        for key, value in (metadata or {}).items():
            meta.attrs[key] = value if isinstance(value, (int, float, str)) else json.dumps(value)


def _read_metadata(group) -> dict:
    """``metadata``'s attributes (as dher writes them) and its scalar or string datasets (as D4RL's
    own files store them, e.g. ``metadata/algorithm``; nested ones keyed by their path, e.g.
    ``policy/nonlinearity``).  Array datasets (D4RL keeps the behaviour policy's weights there) are
    left out; an attribute wins over a dataset of the same name."""
    import h5py

    meta = dict(group.attrs)

    def take(name, obj):
        if isinstance(obj, h5py.Dataset) and obj.shape == () and name not in meta:
            value = obj[()]
            value = value.decode() if isinstance(value, bytes) else value
            meta[name] = value.item() if isinstance(value, np.generic) else value

    group.visititems(take)
    return meta


def read_d4rl(path: str | Path) -> dict[str, np.ndarray]:
    """Read and validate a D4RL-layout file; returns its arrays and ``metadata`` (a dict)."""
    path = Path(path)
    with _open(path) as f:
        if "timeouts" not in f and all(k in f for k in D4RL_REQUIRED if k != "timeouts"):
            raise DatasetError(f"{path}: missing key 'timeouts': without it an episode cut by its time limit runs on "
                               "into the next one (its next state would be the next episode's first); add a "
                               "'timeouts' array, 1 at each episode's last step that no terminal ends")
        data = {k: _read(f, k, path) for k in D4RL_REQUIRED}
        for opt in ("next_observations", "infos/qpos", "infos/qvel"):
            if opt in f:
                data[opt] = _read(f, opt, path)
        meta = _read_metadata(f["metadata"]) if "metadata" in f else {}
    n = len(data["observations"])
    if n == 0:
        raise DatasetError(f"{path}: holds no rows ('observations' is empty)")
    for key, arr in data.items():
        if arr.dtype.kind not in "biuf":  # strings, bytes, objects: not numbers (numpy's own error named neither)
            raise DatasetError(f"{path}: {key!r} holds {arr.dtype} values, not numbers")
        if len(arr) != n:
            raise DatasetError(f"{path}: {key!r} has {len(arr)} rows, 'observations' has {n}")
        _check_finite(arr, key, path)
    if data["observations"].ndim != 2 or data["actions"].ndim != 2:
        raise DatasetError(f"{path}: 'observations' and 'actions' must be 2-D arrays")
    nxt = data.get("next_observations")
    if nxt is not None and nxt.shape[1:] != data["observations"].shape[1:]:
        raise DatasetError(f"{path}: 'next_observations' has shape {nxt.shape}, 'observations' "
                           f"{data['observations'].shape}; they must match")
    data["rewards"] = _per_step(data["rewards"], "rewards", path)
    data["terminals"] = _flags(data["terminals"], "terminals", path)
    data["timeouts"] = _flags(data["timeouts"], "timeouts", path)
    if n > 1 and not (data["terminals"].any() or data["timeouts"].any()):
        import warnings

        warnings.warn(f"{path}: no row ends an episode (its terminals and timeouts are all false): its {n} steps are "
                      "read as one episode; mark the episodes' last steps in 'timeouts' if it holds several",
                      stacklevel=2)
    data["metadata"] = meta  # type: ignore[assignment]
    return data


def d4rl_to_trajectories(data: dict[str, np.ndarray], legacy: bool = False) -> list[Trajectory]:
    """Split flat D4RL arrays into episodes at ``terminals | timeouts``.

    The observation after each step is ``next_observations`` when the file has it.  Without it,
    a step's next observation is the next row's within an episode; at an episode's end the next
    row is another episode's first state, so it is not taken (it was, and a time-limit end then
    bootstrapped from a state of another episode, which in goal mode also became a hindsight goal):
    an episode cut by its time limit (or by the end of the data) drops its last step, whose next
    state is unknown, as D4RL's ``qlearning_dataset`` skips it; one ended by a terminal keeps it
    (its reward ends the episode, and nothing bootstraps from it), with its own observation standing
    for the unknown one (``last_known`` false: no hindsight goal nor goal of the pool is taken from
    it).  A dropped step's reward stays in its episode's return.  A warning says how many ends this
    touched.  ``legacy``: the reading before 2026-12-24 (the next row at every end), only to tell a
    run trained on it that its file is unchanged.
    """
    obs, act, rew = data["observations"], data["actions"], data["rewards"]
    term, tout = data["terminals"], data["timeouts"]
    nxt = data.get("next_observations")
    ends = np.flatnonzero(term | tout)
    n = len(obs)
    if len(ends) == 0 or ends[-1] != n - 1:
        ends = np.append(ends, n - 1)
    trajs, start, dropped, kept = [], 0, 0, 0
    for end in ends:
        stop, known, lost = end + 1, True, 0.0
        if nxt is not None:
            o = np.concatenate([obs[start:stop], nxt[end][None]])
        elif legacy and stop < n:
            o = np.concatenate([obs[start:stop], obs[stop][None]])
        elif term[end] and not legacy:  # nothing bootstraps from a terminal's next state: its own stands in
            o = np.concatenate([obs[start:stop], obs[end][None]])
            known = False
            kept += 1
        else:  # a time limit's (or the data's) end: the next state is unknown, the step is dropped
            stop -= 1
            o = obs[start : stop + 1]
            lost = float(rew[end]) if not legacy else 0.0
            dropped += 1
        if stop > start:
            truncs = tout[start:stop].copy()
            if not (term[stop - 1] or tout[stop - 1]):
                truncs[-1] = True  # cut by a time limit or by the end of the data
            trajs.append(Trajectory(o.astype(np.float32), act[start:stop].astype(np.float32),
                                    rew[start:stop].astype(np.float32), term[start:stop].copy(), truncs,
                                    last_known=known, dropped_reward=lost))
        start = end + 1
    if nxt is None and not legacy and (kept or dropped > 1):  # one drop (the data's last row) is the common case
        import warnings

        warnings.warn(f"no 'next_observations': the last step of {dropped} episode(s) ended by a time limit or the "
                      f"data's end was dropped (its next state is unknown), and {kept} terminal step(s) kept with "
                      "their own observation as the next one (never bootstrapped from); a file with "
                      "'next_observations' keeps every step", stacklevel=2)
    return trajs



def trajectories_to_d4rl(trajs: list[Trajectory]) -> dict[str, np.ndarray]:
    """Flatten episodes into the D4RL layout (with ``next_observations``)."""
    cat = np.concatenate
    return {
        "observations": cat([t.observations[:-1] for t in trajs]),
        "next_observations": cat([t.observations[1:] for t in trajs]),
        "actions": cat([t.actions for t in trajs]),
        "rewards": cat([t.rewards for t in trajs]),
        "terminals": cat([t.terminations for t in trajs]),
        "timeouts": cat([t.truncations for t in trajs]),
    }


# --------------------------------------------------------------------------- Minari
MINARI_VERSION = "0.5.4"  # the format written here, checked against this minari release


def minari_root() -> Path:
    """Where Minari keeps datasets: ``MINARI_DATASETS_PATH`` or ``~/.minari/datasets``."""
    import os

    return Path(os.environ.get("MINARI_DATASETS_PATH") or Path.home() / ".minari" / "datasets")


def _space_json(space) -> str:
    """A Gymnasium Box as Minari serialises it (``{"type": "Box", "dtype", "shape", "low", "high"}``)."""
    import gymnasium as gym

    if isinstance(space, gym.spaces.Dict):
        return json.dumps({"type": "Dict", "subspaces": {k: json.loads(_space_json(v)) for k, v in space.spaces.items()}})
    if not isinstance(space, gym.spaces.Box):
        raise DatasetError(f"cannot describe the space {space} for Minari (only Box and Dict are written)")
    return json.dumps({"type": "Box", "dtype": str(space.dtype), "shape": list(space.shape),
                       "low": space.low.tolist(), "high": space.high.tolist()})


#: The key of the id that pairs a Minari folder's ``metadata.json`` with the ``main_data.hdf5`` of
#: the same :func:`write_minari` (a metadata key and a file attribute; Minari's readers ignore both).
WRITE_ID = "dher_write_id"


def write_minari(folder: str | Path, trajs: list[Trajectory], metadata: dict | None = None,
                 env_id: str | None = None) -> None:
    """Write ``folder/data/{main_data.hdf5, metadata.json}`` in Minari's layout.

    With ``env_id`` (or ``metadata['env_id']``) the env's spec and spaces are written as Minari
    does, so that ``minari.load_dataset`` opens the folder and recovers the env.
    """
    import gymnasium as gym

    from ..core.runio import atomic_replace, atomic_write

    folder = Path(folder)
    data_dir = folder / "data"
    data_dir.mkdir(parents=True, exist_ok=True)
    # both files are written beside and renamed over the old ones, one right after the other: an
    # error or a kill before the renames (a bad array, metadata JSON cannot hold, a full disk) leaves
    # the old dataset whole.  A kill between the two renames would pair the new data with the old
    # metadata: both carry one write id, and read_minari refuses a pair whose ids differ
    import uuid

    write_id = uuid.uuid4().hex
    with atomic_replace(data_dir / "main_data.hdf5") as main_tmp:
        with _open(main_tmp, "w") as f:
            f.attrs[WRITE_ID] = write_id
            for i, t in enumerate(trajs):
                g = f.create_group(f"episode_{i}")
                g.attrs["id"] = i
                g.attrs["total_steps"] = len(t)
                for key in MINARI_REQUIRED:
                    if key == "observations" and t.achieved_goals is not None:  # a goal env's dict observations
                        sub = g.create_group("observations")
                        sub.create_dataset("observation", data=t.observations[:, :-t.goal_dim], compression="gzip")
                        sub.create_dataset("desired_goal", data=t.observations[:, -t.goal_dim:], compression="gzip")
                        sub.create_dataset("achieved_goal", data=t.achieved_goals, compression="gzip")
                        continue
                    g.create_dataset(key, data=getattr(t, key), compression="gzip")
                g.create_group("infos")
        meta = {"total_episodes": len(trajs), "total_steps": int(sum(len(t) for t in trajs)), "data_format": "hdf5",
                "minari_version": MINARI_VERSION, "num_episodes_average_score": 100, **(metadata or {})}
        env_id = env_id or meta.get("env_id")
        if env_id and "env_spec" not in meta:
            from ..envs.goal import POINT_ENV_ID  # noqa: F401  registers dher's own envs

            try:
                env = gym.make(env_id)
            except gym.error.Error as exc:
                raise DatasetError(f"{folder}: cannot make {env_id!r} to describe it: {exc}") from exc
            meta["env_spec"] = env.spec.to_json()
            space = env.observation_space
            if isinstance(space, gym.spaces.Dict) and trajs[0].achieved_goals is None:
                # episodes without achieved goals are held flattened, [observation, desired_goal]: declared so
                lo = np.concatenate([space["observation"].low, space["desired_goal"].low]).astype(np.float32)
                hi = np.concatenate([space["observation"].high, space["desired_goal"].high]).astype(np.float32)
                space = gym.spaces.Box(lo, hi, dtype=np.float32)
            meta["observation_space"] = _space_json(space)
            meta["action_space"] = _space_json(env.action_space)
            env.close()
        else:
            od, ad = trajs[0].observations.shape[1], trajs[0].actions.shape[1]
            meta.setdefault("observation_space", _space_json(gym.spaces.Box(-np.inf, np.inf, (od,), np.float32)))
            meta.setdefault("action_space", _space_json(gym.spaces.Box(-1.0, 1.0, (ad,), np.float32)))
        meta[WRITE_ID] = write_id
        # Minari's ids end in a version (``name-v0``): one without it broke ``minari list local`` for every
        # dataset beside it (its parser takes the version as an int)
        meta.setdefault("dataset_id", folder.name if re.search(r"-v\d+$", folder.name) else f"{folder.name}-v0")
        meta.setdefault("algorithm_name", "dher")
        meta["dataset_size"] = round(main_tmp.stat().st_size / 1e6, 1)
        text = json.dumps(meta, indent=2, default=str)
    atomic_write(data_dir / "metadata.json", lambda fh: fh.write(text))


def _minari_data_dir(folder: Path) -> Path:
    """The folder that holds ``metadata.json`` and ``main_data.hdf5``: ``folder/data`` or ``folder``."""
    return folder / "data" if (folder / "data" / "metadata.json").exists() or (folder / "data").is_dir() else folder


def env_spec_of(meta: dict, key: str = "env_spec") -> dict | None:
    """The EnvSpec of a Minari metadata entry as a dict (``id``, ``kwargs``, ``max_episode_steps``)."""
    spec = meta.get(key)
    if spec is None:
        return None
    if isinstance(spec, str):
        try:
            spec = json.loads(spec)
        except json.JSONDecodeError as exc:
            raise DatasetError(f"metadata {key!r} is not EnvSpec JSON: {exc}") from exc
    return spec if isinstance(spec, dict) and spec.get("id") else None


def _read_obs(group, where: Path) -> tuple[np.ndarray, np.ndarray | None, int]:
    """(observations, achieved goals or None, goal dims): a goal env's dict observations flattened
    as dher evaluates them, ``[observation, desired_goal]``, with their achieved goals kept."""
    import h5py

    if "observations" in group and isinstance(group["observations"], h5py.Group):
        sub = group["observations"]
        if "observation" in sub and "desired_goal" in sub:  # a goal env, flattened as dher evaluates it
            obs, dg = _read(sub, "observation", where), _read(sub, "desired_goal", where)
            obs, dg = obs.reshape(len(obs), -1), dg.reshape(len(dg), -1)
            ag = _read(sub, "achieved_goal", where).reshape(len(dg), -1) if "achieved_goal" in sub else None
            if ag is not None and ag.shape != dg.shape:
                raise DatasetError(f"{where}: achieved_goal has shape {ag.shape}, desired_goal {dg.shape}")
            return np.concatenate([obs, dg], axis=1), ag, dg.shape[1]
        raise DatasetError(f"{where}: 'observations' is a group without observation / desired_goal "
                           f"(keys {sorted(sub)}); only Box and goal-dict observations are supported")
    return _read(group, "observations", where), None, 0


def read_minari(folder: str | Path) -> Dataset:
    """Read a Minari dataset folder from a local path and validate every episode."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DatasetError(f"{folder}: not a Minari dataset folder")
    data_dir = _minari_data_dir(folder)
    meta_path, data_path = data_dir / "metadata.json", data_dir / "main_data.hdf5"
    if not meta_path.exists():
        if data_dir == folder and not any(folder.iterdir()):
            raise DatasetError(f"{folder} is an empty folder, not a dataset (a Minari folder holds "
                               "data/metadata.json and data/main_data.hdf5; a D4RL dataset is one .hdf5 file)")
        files = sorted(p.name for p in folder.glob("*.hdf5"))
        if data_dir == folder and files:  # a folder of D4RL files (what dher generate writes for an env)
            raise DatasetError(f"{folder} is a folder of datasets, not one: it holds {', '.join(files[:4])}"
                               f"{', ...' if len(files) > 4 else ''}; pass one of them (e.g. {folder / files[0]})")
        raise DatasetError(f"{meta_path}: missing (a Minari dataset folder holds data/metadata.json and "
                           "data/main_data.hdf5)")
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{meta_path}: not valid JSON: {exc}") from exc
    if not isinstance(meta, dict):
        raise DatasetError(f"{meta_path}: holds a {type(meta).__name__}, not the metadata object Minari writes")
    for key in ("eval_env_spec", "env_spec"):
        spec = env_spec_of(meta, key)
        if spec and "env_id" not in meta:
            meta["env_id"] = spec["id"]
    trajs = []
    with _open(data_path) as f:
        # either side with an id: the other must carry the same (folders the minari package wrote have none)
        if (WRITE_ID in meta or WRITE_ID in f.attrs) and str(f.attrs.get(WRITE_ID, "")) != str(meta.get(WRITE_ID, "")):
            raise DatasetError(f"{data_dir}: metadata.json and main_data.hdf5 come from two different writes (one was "
                               "interrupted between replacing the two files, or one file was copied in from another "
                               "dataset): write the dataset again")
        names = [k for k in f.keys() if k.startswith("episode_")]
        bad = [k for k in names if not k[len("episode_"):].isdigit()]
        if bad:
            raise DatasetError(f"{data_path}: groups {bad[:3]} are not named episode_<number>")
        names.sort(key=lambda k: int(k[len("episode_"):]))
        if not names:
            raise DatasetError(f"{data_path}: no episode_* groups")
        for name in names:
            where = Path(f"{data_path}:{name}")
            flat, ag, gd = _read_obs(f[name], where)
            arrs = {"observations": flat, **({"achieved_goals": ag} if ag is not None else {}),
                    **{k: _read(f[name], k, where) for k in MINARI_REQUIRED if k != "observations"}}
            for k in ("observations", "actions"):  # one value a step: a 1-dim Box
                if arrs[k].ndim == 1:
                    arrs[k] = arrs[k][:, None]
                if arrs[k].ndim != 2:
                    raise DatasetError(f"{where}: {k!r} has shape {arrs[k].shape}; only flat (Box or goal-dict) "
                                       "observations and actions are supported")
                if trajs and arrs[k].shape[1] != getattr(trajs[0], k).shape[1]:
                    raise DatasetError(f"{where}: {k!r} have {arrs[k].shape[1]} dims, {names[0]}'s have "
                                       f"{getattr(trajs[0], k).shape[1]}")
            t_len = len(arrs["actions"])
            if t_len == 0:  # no transition (a zero-step episode broke the fingerprint with a memoryview error)
                raise DatasetError(f"{where}: an episode of 0 steps (1 observation, no action); remove it")
            if len(arrs["observations"]) != t_len + 1:
                raise DatasetError(f"{where}: {len(arrs['observations'])} observations for {t_len} actions "
                                   "(expected T+1)")
            for k in ("rewards", "terminations", "truncations"):
                arrs[k] = _per_step(arrs[k], k, where) if k == "rewards" else _flags(arrs[k], k, where)
                if len(arrs[k]) != t_len:
                    raise DatasetError(f"{where}: {k!r} has {len(arrs[k])} rows, 'actions' has {t_len}")
            for k, v in arrs.items():
                _check_finite(v, k, where)
            trajs.append(Trajectory(arrs["observations"].astype(np.float32), arrs["actions"].astype(np.float32),
                                    arrs["rewards"].astype(np.float32), arrs["terminations"].astype(bool),
                                    arrs["truncations"].astype(bool),
                                    None if ag is None else ag.astype(np.float32), gd))
    if "total_episodes" in meta and meta["total_episodes"] != len(trajs):
        raise DatasetError(f"{meta_path}: says {meta['total_episodes']} episodes, {data_path} holds {len(trajs)}")
    return Dataset(trajs, meta)


def dataset_name(path: str | Path) -> str:
    """A short name for run directories: the Minari ``dataset_id`` (``/`` as ``-``) or the file stem."""
    p = Path(path)
    if p.is_dir():
        try:
            meta = json.loads((_minari_data_dir(p) / "metadata.json").read_text())
            if meta.get("dataset_id"):
                if str(meta["dataset_id"]) == f"{p.name}-v0":  # the version added to a folder named without one
                    return p.name
                return str(meta["dataset_id"]).replace("/", "-")
        except (OSError, ValueError):
            pass
        return p.name
    if not p.exists() and not p.suffix:
        return str(path).strip("/").replace("/", "-")
    return p.stem


def fingerprint(ds: Dataset) -> dict:
    """What a run records of its data, to refuse a resume on other data: episodes, transitions
    and a SHA-256 over every array of every episode (its dtype, shape and bytes, in order)."""
    import hashlib

    h = hashlib.sha256()
    for t in ds.trajectories:
        for arr in (t.observations, t.actions, t.rewards, t.terminations, t.truncations, t.achieved_goals):
            if arr is None:
                h.update(b"none")
                continue
            arr = np.ascontiguousarray(arr)
            h.update(f"{arr.dtype.str}{arr.shape}".encode())
            h.update(memoryview(arr).cast("B"))
    return {"episodes": len(ds.trajectories), "transitions": int(ds.n_steps), "sha256": h.hexdigest()}


def legacy_fingerprint(path: str | Path) -> dict | None:
    """The fingerprint a run trained before 2026-12-24 recorded of a D4RL file without
    ``next_observations`` (then read with the next row as every episode end's next state); None
    for a file that has them or a Minari folder (read as before)."""
    path = Path(path)
    if path.is_dir() or not path.exists():
        return None
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        data = read_d4rl(path)
    if "next_observations" in data:
        return None
    data.pop("metadata", None)
    return fingerprint(Dataset(d4rl_to_trajectories(data, legacy=True)))


def locate(path: str | Path) -> Path:
    """Where a dataset argument points: a Minari folder, a Minari dataset id's folder under
    ``MINARI_DATASETS_PATH``, or a file (read as D4RL HDF5); :class:`DatasetError` when there is
    none, before anything is read (so a missing dataset is said before any other setting)."""
    path = Path(path)
    if path.is_dir():
        return path
    if not path.exists() and not path.suffix and (path.is_absolute() or ".." in path.parts):
        raise DatasetError(f"{path}: no such file or folder (and not a Minari dataset id: an id has no '..' "
                           "and is not an absolute path)")
    if not path.exists() and not path.suffix and (minari_root() / path).is_dir():
        return minari_root() / path
    if not path.exists() and not path.suffix:
        raise DatasetError(f"{path}: no such file or folder, and no Minari dataset {str(path)!r} under "
                           f"{minari_root()} (MINARI_DATASETS_PATH)")
    if not path.exists():
        raise DatasetError(f"{path}: no such file")
    return path


def load(path: str | Path) -> Dataset:
    """A dataset from a D4RL ``.hdf5`` file, a Minari folder, or a Minari dataset id under
    ``MINARI_DATASETS_PATH``."""
    path = locate(path)
    if path.is_dir():
        return read_minari(path)
    if path.name == "main_data.hdf5" and (path.parent / "metadata.json").exists():
        raise DatasetError(f"{path} is the data file of a Minari folder: pass the folder, "
                           f"{path.parent.parent if path.parent.name == 'data' else path.parent}")
    data = read_d4rl(path)
    meta = data.pop("metadata")  # type: ignore[arg-type]
    trajs = d4rl_to_trajectories(data)
    if not trajs:
        raise DatasetError(f"{path}: no complete transition ({len(data['observations'])} rows; the last row's next "
                           "observation is unknown without 'next_observations')")
    return Dataset(trajs, dict(meta))
