"""Minari datasets as the minari package writes and reads them: folders of its DataCollector load
with their env (Box and goal-dict observations, with or without the data/ level, by id under
MINARI_DATASETS_PATH, with the dataset's reference scores), and dher's folders open in
minari.load_dataset with the same episodes."""

import json

import gymnasium as gym
import numpy as np
import pytest

minari = pytest.importorskip("minari")

from dher.offline.datasets import DatasetError, dataset_name, load, read_minari, write_minari  # noqa: E402
from dher.offline.generate import point_dataset  # noqa: E402
from dher.offline.train import OfflineConfig, OfflineTrainer  # noqa: E402


def collect(env_id: str, dataset_id: str, episodes: int = 4, steps: int = 15, **kw):
    import dher.envs.goal  # noqa: F401  registers dher/PointGoal-v0

    env = minari.DataCollector(gym.make(env_id, max_episode_steps=steps))
    rng = np.random.default_rng(0)
    for ep in range(episodes):
        env.reset(seed=ep)
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
            if term or trunc:
                break
    with pytest.warns(UserWarning):  # minari asks for an author, a description, ...
        ds = env.create_dataset(dataset_id=dataset_id, algorithm_name="random", **kw)
    env.close()
    return ds


@pytest.fixture
def minari_root(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    return tmp_path / "minari"


def test_data_collector_folder_loads_with_its_env(minari_root, tmp_path):
    ds = collect("Pendulum-v1", "test/pendulum-v0", ref_min_score=-1600.0, ref_max_score=0.0)
    ours = load("test/pendulum-v0")  # by id under MINARI_DATASETS_PATH
    theirs = list(ds.iterate_episodes())
    assert len(ours.trajectories) == len(theirs) == 4
    for a, b in zip(ours.trajectories, theirs):
        np.testing.assert_array_equal(a.observations, b.observations)
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.rewards, b.rewards.astype(np.float32))
        np.testing.assert_array_equal(a.truncations, b.truncations)
    folder = minari_root / "test" / "pendulum-v0"
    assert len(read_minari(folder).trajectories) == 4 and len(read_minari(folder / "data").trajectories) == 4
    assert ours.metadata["env_id"] == "Pendulum-v1"
    cfg = OfflineConfig(dataset="test/pendulum-v0", algo="bc", steps=2, eval_every=2, eval_episodes=1,
                        final_episodes=2, torch_threads=1, progress=False, tensorboard=False,
                        run_dir=str(tmp_path / "run"))
    t = OfflineTrainer(cfg)
    assert t.env_id == "Pendulum-v1" and t.env.spec.max_episode_steps == 15  # from the env_spec
    assert t.references()["dataset"] == [-1600.0, 0.0]
    t.train(log=lambda *_: None)
    final = json.loads((tmp_path / "run" / "final.json").read_text())
    ret = final["return_mean"]
    assert final["score_dataset_ref"] == pytest.approx(100 * (ret + 1600.0) / 1600.0)
    with pytest.raises(ValueError, match="--env-id Pendulum-v0 does not match the dataset's env Pendulum-v1"):
        OfflineTrainer(OfflineConfig(**{**cfg.__dict__, "env_id": "Pendulum-v0", "run_dir": str(tmp_path / "r2")}))


def test_goal_dict_observations_are_flattened_like_the_eval_env(minari_root, tmp_path):
    collect("dher/PointGoal-v0", "test/point-dict-v0")
    ds = load("test/point-dict-v0")
    assert ds.trajectories[0].observations.shape[1] == 6  # observation (4) + desired goal (2)
    t = OfflineTrainer(OfflineConfig(dataset="test/point-dict-v0", algo="bc", steps=1, torch_threads=1,
                                     progress=False, tensorboard=False, run_dir=str(tmp_path / "run")))
    assert t.env.observation_space.shape == (6,)


def test_dher_folder_opens_in_minari(minari_root, tmp_path):
    src = point_dataset(tmp_path / "p.hdf5", episodes=6, seed=0)
    trajs = load(src).trajectories
    write_minari(minari_root / "dher" / "point-v0", trajs, {"dataset_id": "dher/point-v0", "ref_min_score": -20.0,
                                                            "ref_max_score": 0.0}, env_id="dher/PointGoal-v0")
    ds = minari.load_dataset("dher/point-v0")
    assert ds.total_episodes == 6 and ds.spec.env_spec.id == "dher/PointGoal-v0"
    for a, b in zip(trajs, ds.iterate_episodes()):
        np.testing.assert_array_equal(a.observations, b.observations)
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.rewards, b.rewards)
        np.testing.assert_array_equal(a.terminations, b.terminations)
    again = load("dher/point-v0")
    assert again.metadata["ref_max_score"] == 0.0 and len(again.trajectories) == 6
    assert dataset_name(minari_root / "dher" / "point-v0") == "dher-point-v0"


def test_a_folder_named_without_a_version_gets_a_minari_id_with_one(minari_root, tmp_path):
    """dher generate --format minari wrote ``dataset_id: point-mixed`` (the folder's name): Minari's
    id parser takes the version as an int, and a dataset's ``spec`` raised a TypeError.  The id gets
    ``-v0``; the short name of runs and tables stays the folder's.  (``minari list local`` reads the
    folders' names, which dher does not rename: a folder copied into Minari's root is listed under a
    name with a version.)"""
    from minari.dataset.minari_dataset import parse_dataset_id

    trajs = load(point_dataset(tmp_path / "p.hdf5", episodes=3, seed=0)).trajectories
    write_minari(minari_root / "point-mixed", trajs, env_id="dher/PointGoal-v0")
    meta = load(minari_root / "point-mixed").metadata
    assert meta["dataset_id"] == "point-mixed-v0" and parse_dataset_id(meta["dataset_id"]) == (None, "point-mixed", 0)
    assert dataset_name(minari_root / "point-mixed") == "point-mixed"
    spec = minari.MinariDataset(minari_root / "point-mixed" / "data").spec  # it raised a TypeError
    assert spec.dataset_id == "point-mixed-v0" and spec.total_episodes == 3
    write_minari(minari_root / "named-v3", trajs, env_id="dher/PointGoal-v0")  # a version of its own is kept
    assert load(minari_root / "named-v3").metadata["dataset_id"] == "named-v3"


def test_unknown_dataset_id_is_a_clear_error(minari_root):
    with pytest.raises(DatasetError, match="no Minari dataset 'nobody/nothing-v0' under"):
        load("nobody/nothing-v0")


def test_default_run_dirs_are_named_after_the_dataset(minari_root, tmp_path, monkeypatch):
    collect("Pendulum-v1", "test/pa-v0", episodes=2)
    collect("Pendulum-v1", "test/pb-v0", episodes=2)
    monkeypatch.chdir(tmp_path)
    a = OfflineTrainer(OfflineConfig(dataset="test/pa-v0", algo="bc", steps=1, progress=False, tensorboard=False))
    b = OfflineTrainer(OfflineConfig(dataset=str(minari_root / "test" / "pb-v0"), algo="bc", steps=1,
                                     progress=False, tensorboard=False))
    # the dataset's name, then the time (so that the same command twice makes two runs)
    assert a.run_dir.name.startswith("test-pa-v0-bc-s0-") and b.run_dir.name.startswith("test-pb-v0-bc-s0-")
    a.close()
    b.close()
