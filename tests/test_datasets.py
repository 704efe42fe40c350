"""Dataset files: round trips of both layouts, every malformed-file error, the episode split."""

import json
import warnings

import h5py
import numpy as np
import pytest

from dher.offline import (DatasetError, Trajectory, d4rl_to_trajectories, load, read_d4rl, read_minari,
                          trajectories_to_d4rl, write_d4rl, write_minari)


def trajs(lengths=(3, 2, 4), od=2, ad=1, last_truncated=True):
    rng = np.random.default_rng(0)
    out = []
    for i, n in enumerate(lengths):
        term = np.zeros(n, bool)
        trunc = np.zeros(n, bool)
        if i % 2 == 0:
            term[-1] = True
        else:
            trunc[-1] = True
        out.append(Trajectory(rng.normal(size=(n + 1, od)).astype(np.float32),
                              rng.uniform(-1, 1, (n, ad)).astype(np.float32),
                              rng.normal(size=n).astype(np.float32), term, trunc))
    return out


def assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        for k in ("observations", "actions", "rewards", "terminations", "truncations"):
            np.testing.assert_array_equal(getattr(x, k), getattr(y, k))


def test_d4rl_round_trip(tmp_path):
    t = trajs()
    write_d4rl(tmp_path / "d.hdf5", trajectories_to_d4rl(t), {"policy": "sac", "steps": 9})
    data = read_d4rl(tmp_path / "d.hdf5")
    assert data["metadata"]["policy"] == "sac" and data["metadata"]["steps"] == 9
    meta = data.pop("metadata")
    assert meta
    assert_same(d4rl_to_trajectories(data), t)
    ds = load(tmp_path / "d.hdf5")
    assert ds.n_steps == 9 and len(ds.trajectories) == 3


def test_d4rl_metadata_stored_as_datasets_is_read_like_d4rls_own_files(tmp_path):
    path = tmp_path / "d4rl_like.hdf5"
    write_d4rl(path, trajectories_to_d4rl(trajs()), {"policy": "sac"})
    with h5py.File(path, "a") as f:  # D4RL's files keep their metadata as datasets, not attributes
        f["metadata/env_id"] = "dher/PointGoal-v0"
        f["metadata/algorithm"] = np.bytes_(b"SAC")
        f["metadata/iteration"] = np.int64(1000)
        f["metadata/policy/nonlinearity"] = b"relu"
        f["metadata/policy/fc0/weight"] = np.zeros((4, 3), np.float32)  # an array: left out
        f["metadata/policy_name"] = "not this"
        f["metadata"].attrs["policy_name"] = "the attribute"
    meta = read_d4rl(path)["metadata"]
    assert meta["env_id"] == "dher/PointGoal-v0" and meta["algorithm"] == "SAC" and meta["iteration"] == 1000
    assert type(meta["iteration"]) is int and meta["policy/nonlinearity"] == "relu" and meta["policy"] == "sac"
    assert "policy/fc0/weight" not in meta and meta["policy_name"] == "the attribute"
    assert load(path).metadata["env_id"] == "dher/PointGoal-v0"


def test_d4rl_write_failure_keeps_old_file_and_leaves_no_tmp(tmp_path):
    path = tmp_path / "d.hdf5"
    t = trajs()
    write_d4rl(path, trajectories_to_d4rl(t), {"policy": "sac"})
    before = path.read_bytes()
    bad = dict(trajectories_to_d4rl(t))
    bad["broken"] = np.array([object()], dtype=object)  # h5py cannot store an object array
    with pytest.raises(TypeError):
        write_d4rl(path, bad, {"policy": "other"})
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.hdf5"]
    assert read_d4rl(path)["metadata"]["policy"] == "sac"


def test_minari_round_trip(tmp_path):
    t = trajs()
    write_minari(tmp_path / "m", t, {"dataset_id": "test/point-v0"})
    ds = read_minari(tmp_path / "m")
    assert ds.metadata["dataset_id"] == "test/point-v0" and ds.metadata["total_steps"] == 9
    assert_same(ds.trajectories, t)
    assert_same(load(tmp_path / "m").trajectories, t)


def test_split_on_terminals_or_timeouts_without_next_observations(tmp_path):
    # 7 rows: episode A = rows 0-1 (terminal at 1), B = rows 2-4 (timeout at 4), C = rows 5-6 (no end flag)
    obs = np.arange(7, dtype=np.float32)[:, None]
    data = {"observations": obs, "actions": np.zeros((7, 1), np.float32), "rewards": np.arange(7, dtype=np.float32),
            "terminals": np.array([0, 1, 0, 0, 0, 0, 0], bool), "timeouts": np.array([0, 0, 0, 0, 1, 0, 0], bool)}
    with pytest.warns(UserWarning, match=r"no 'next_observations': the last step of 2 episode\(s\) ended by a time "
                                         r"limit or the data's end was dropped .* and 1 terminal step\(s\) kept"):
        a, b, c = d4rl_to_trajectories(data)
    # The next row after an episode's end is another episode's first state, and was taken as this one's
    # next state (B bootstrapped from C's first state, 5). A terminal's next state is never bootstrapped
    # from: A keeps its last step, its own observation standing in; B, cut by its time limit, drops its
    # last step (its next state is unknown), as D4RL's qlearning_dataset skips it.
    np.testing.assert_array_equal(a.observations[:, 0], [0, 1, 1])
    assert a.terminations.tolist() == [False, True] and not a.truncations.any()
    np.testing.assert_array_equal(b.observations[:, 0], [2, 3, 4])
    assert b.truncations.tolist() == [False, True] and not b.terminations.any()
    # C: its last row has no successor, so that transition is dropped and the episode is truncated
    np.testing.assert_array_equal(c.observations[:, 0], [5, 6])
    assert len(c) == 1 and c.truncations.tolist() == [True]
    assert a.ret == 1.0 and b.ret == 2 + 3 + 4  # the dropped step's reward stays in its episode's return
    assert b.dropped_reward == 4 and a.last_known is False and b.last_known and c.last_known  # A's stands in
    # the reading before 2026-12-24 (legacy: the next row at every end) is kept only to recognise a run's file
    a0, b0, c0 = d4rl_to_trajectories(data, legacy=True)
    np.testing.assert_array_equal(a0.observations[:, 0], [0, 1, 2])
    np.testing.assert_array_equal(b0.observations[:, 0], [2, 3, 4, 5])
    assert b0.ret == 2 + 3 + 4 and a0.last_known
    from dher.offline.datasets import Dataset, fingerprint, legacy_fingerprint

    write_raw(tmp_path / "nn.hdf5", **data)
    assert legacy_fingerprint(tmp_path / "nn.hdf5") == fingerprint(Dataset([a0, b0, c0]))
    write_raw(tmp_path / "wn.hdf5", **data, next_observations=obs + 0.5)
    assert legacy_fingerprint(tmp_path / "wn.hdf5") is None  # with next_observations: read as before
    # with next_observations every step stays, and no warning is given
    nxt = dict(data, next_observations=obs + 0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a, b, c = d4rl_to_trajectories(nxt)
    np.testing.assert_array_equal(b.observations[:, 0], [2, 3, 4, 4.5])
    assert len(c) == 2


def test_a_d4rl_file_with_no_rows_no_timeouts_or_an_empty_minari_episode_says_so(tmp_path):
    """An empty file and a Minari episode of 0 steps raised an IndexError and a memoryview error; a
    file without 'timeouts' said only "missing key": it says what the key is for."""
    base = {"observations": np.zeros((0, 2), np.float32), "actions": np.zeros((0, 1), np.float32),
            "rewards": np.zeros(0, np.float32), "terminals": np.zeros(0, bool), "timeouts": np.zeros(0, bool)}
    write_raw(tmp_path / "empty.hdf5", **base)
    with pytest.raises(DatasetError, match=r"empty.hdf5: holds no rows \('observations' is empty\)$"):
        load(tmp_path / "empty.hdf5")
    write_raw(tmp_path / "nt.hdf5", **{k: np.zeros((3,) + v.shape[1:], v.dtype) for k, v in base.items()
                                       if k != "timeouts"})
    with pytest.raises(DatasetError, match=r"nt.hdf5: missing key 'timeouts': without it an episode cut by its time "
                                           r"limit runs on into the next one"):
        load(tmp_path / "nt.hdf5")
    with h5py.File(tmp_path / "ok.hdf5", "w"):
        pass
    with pytest.raises(DatasetError, match="missing key 'observations'"):  # another key missing: said as before
        load(tmp_path / "ok.hdf5")


def write_raw(path, **arrays):
    with h5py.File(path, "w") as f:
        for k, v in arrays.items():
            f.create_dataset(k, data=v)


def good_arrays(n=5):
    return dict(observations=np.zeros((n, 2), np.float32), actions=np.zeros((n, 1), np.float32),
                rewards=np.zeros(n, np.float32), terminals=np.zeros(n, bool), timeouts=np.zeros(n, bool))


def test_malformed_d4rl_files(tmp_path):
    p = tmp_path / "x.hdf5"
    with pytest.raises(DatasetError, match="no such file"):
        read_d4rl(tmp_path / "absent.hdf5")
    arrays = good_arrays()
    del arrays["timeouts"]
    write_raw(p, **arrays)
    with pytest.raises(DatasetError, match=r"x\.hdf5: missing key 'timeouts'"):
        read_d4rl(p)
    arrays = good_arrays()
    arrays["rewards"] = np.zeros(4, np.float32)
    write_raw(p, **arrays)
    with pytest.raises(DatasetError, match="'rewards' has 4 rows, 'observations' has 5"):
        read_d4rl(p)
    arrays = good_arrays()
    arrays["rewards"] = np.array([b"x"] * 5)  # bytes, not numbers: named with its key, not numpy's float() error
    write_raw(p, **arrays)
    with pytest.raises(DatasetError, match=r"x\.hdf5: 'rewards' holds \|S1 values, not numbers"):
        read_d4rl(p)
    arrays = good_arrays()
    arrays["terminals"][:] = False
    arrays["timeouts"][:] = False
    write_raw(p, **arrays)
    with pytest.warns(UserWarning, match="no row ends an episode .* its 5 steps are read as one episode"):
        read_d4rl(p)
    arrays = good_arrays()
    arrays["observations"][3, 1] = np.nan
    write_raw(p, **arrays)
    with pytest.raises(DatasetError, match="'observations' holds NaN or inf \\(first at row 3\\)"):
        read_d4rl(p)
    write_raw(p, **good_arrays(2000))
    raw = p.read_bytes()
    p.write_bytes(raw[: len(raw) // 3])  # a download cut short
    with pytest.raises(DatasetError, match="truncated"):
        read_d4rl(p)
    p.write_text("not hdf5 at all")
    with pytest.raises(DatasetError, match="not a readable HDF5 file"):
        read_d4rl(p)
    write_raw(p, **good_arrays(0))  # no row (with next_observations too, which raised an IndexError)
    with pytest.raises(DatasetError, match=r"x\.hdf5: holds no rows"):
        load(p)
    write_raw(p, **good_arrays(0), next_observations=np.zeros((0, 2), np.float32))
    with pytest.raises(DatasetError, match=r"x\.hdf5: holds no rows"):
        load(p)
    write_raw(p, **good_arrays(1))  # one row whose next observation is unknown: not one transition
    with pytest.raises(DatasetError, match=r"x\.hdf5: no complete transition \(1 rows"):
        load(p)
    write_raw(p, **good_arrays(2))  # two rows: one transition
    assert [len(t) for t in load(p).trajectories] == [1]


def test_per_step_columns_of_shape_n_by_1_are_read_and_bad_flags_or_widths_refused(tmp_path):
    """Rewards and flags stored (N, 1), as some converters write them, read as (N,); other
    shapes, a flag other than 0 / 1 and next_observations of another width are one line each."""
    p = tmp_path / "x.hdf5"
    arrays = good_arrays(6)
    arrays["rewards"] = np.arange(6, dtype=np.float32)[:, None]
    arrays["terminals"] = np.array([0, 0, 1, 0, 0, 0], np.float32)[:, None]
    arrays["timeouts"] = np.zeros((6, 1), np.int64)
    write_raw(p, **arrays)
    got = read_d4rl(p)
    assert got["rewards"].tolist() == [0, 1, 2, 3, 4, 5] and got["terminals"].tolist() == [0, 0, 1, 0, 0, 0]
    # one episode of 3 steps ending at the terminal, then 2 steps whose last next observation is unknown
    assert [t.rewards.tolist() for t in load(p).trajectories] == [[0, 1, 2], [3, 4]]
    for key, value, message in [("rewards", np.zeros((6, 2), np.float32), r"'rewards' has shape \(6, 2\); one value "
                                 r"a step, shape \(N,\) or \(N, 1\)"),
                                ("terminals", np.array([0, 0.5, 0, 0, 0, 1], np.float32),
                                 r"'terminals' holds 0\.5 at row 1; a flag is 0 or 1"),
                                ("timeouts", np.array([0, 2, 0, 0, 0, 0]), "'timeouts' holds 2 at row 1"),
                                ("next_observations", np.zeros((6, 3), np.float32),
                                 r"'next_observations' has shape \(6, 3\), 'observations' \(6, 2\); they must match")]:
        write_raw(p, **{**good_arrays(6), key: value})
        with pytest.raises(DatasetError, match=message):
            read_d4rl(p)
    write_minari(tmp_path / "m", trajs())
    with h5py.File(tmp_path / "m" / "data" / "main_data.hdf5", "a") as f:
        t = f["episode_1/terminations"][()]
        del f["episode_1/terminations"], f["episode_0/rewards"]
        f["episode_1"].create_dataset("terminations", data=t.astype(np.float32)[:, None])
        f["episode_0"].create_dataset("rewards", data=trajs()[0].rewards[:, None])
    got = read_minari(tmp_path / "m").trajectories
    assert_same(got[:2], trajs()[:2])
    with h5py.File(tmp_path / "m" / "data" / "main_data.hdf5", "a") as f:
        del f["episode_2/truncations"]
        f["episode_2"].create_dataset("truncations", data=np.full(4, 0.5, np.float32))
    with pytest.raises(DatasetError, match=r"episode_2: 'truncations' holds 0\.5 at row 0"):
        read_minari(tmp_path / "m")


def test_malformed_minari_folders(tmp_path):
    with pytest.raises(DatasetError, match="not a Minari dataset folder"):
        read_minari(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()  # an empty folder is said to be one, not sent to look for metadata.json in it
    with pytest.raises(DatasetError, match="empty is an empty folder, not a dataset .a Minari folder holds "
                                           "data/metadata.json"):
        read_minari(tmp_path / "empty")
    write_minari(tmp_path / "m", trajs())
    (tmp_path / "m" / "data" / "metadata.json").unlink()
    with pytest.raises(DatasetError, match="metadata.json: missing"):
        read_minari(tmp_path / "m")
    write_minari(tmp_path / "m", trajs())
    with h5py.File(tmp_path / "m" / "data" / "main_data.hdf5", "a") as f:
        del f["episode_1/observations"]
        f["episode_1"].create_dataset("observations", data=np.zeros((2, 2), np.float32))  # T = 2 needs 3
    with pytest.raises(DatasetError, match="episode_1: 2 observations for 2 actions"):
        read_minari(tmp_path / "m")
    write_minari(tmp_path / "m", trajs())
    with h5py.File(tmp_path / "m" / "data" / "main_data.hdf5", "a") as f:
        del f["episode_2/rewards"]
    with pytest.raises(DatasetError, match="episode_2: missing key 'rewards'"):
        read_minari(tmp_path / "m")
    write_minari(tmp_path / "m", trajs())
    with h5py.File(tmp_path / "m" / "data" / "main_data.hdf5", "a") as f:  # an episode of 0 steps
        for k, rows in (("observations", 1), ("actions", 0), ("rewards", 0), ("terminations", 0), ("truncations", 0)):
            arr = f[f"episode_1/{k}"][()][:rows]
            del f[f"episode_1/{k}"]
            f["episode_1"].create_dataset(k, data=arr)
    with pytest.raises(DatasetError, match=r"episode_1: an episode of 0 steps \(1 observation, no action\); remove it"):
        read_minari(tmp_path / "m")
    write_minari(tmp_path / "m", trajs())
    meta = json.loads((tmp_path / "m" / "data" / "metadata.json").read_text())
    meta["total_episodes"] = 5
    (tmp_path / "m" / "data" / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="says 5 episodes"):
        read_minari(tmp_path / "m")
    write_minari(tmp_path / "m", trajs())
    with h5py.File(tmp_path / "m" / "data" / "main_data.hdf5", "a") as f:
        f.move("episode_2", "episode_a")
    with pytest.raises(DatasetError, match=r"main_data\.hdf5: groups \['episode_a'\] are not named episode_<number>"):
        read_minari(tmp_path / "m")
    write_minari(tmp_path / "m", trajs())
    with h5py.File(tmp_path / "m" / "data" / "main_data.hdf5", "a") as f:
        del f["episode_1/observations"]
        f["episode_1"].create_dataset("observations", data=np.zeros((3, 3), np.float32))  # 3 dims, episode_0 has 2
    with pytest.raises(DatasetError, match="episode_1: 'observations' have 3 dims, episode_0's have 2"):
        read_minari(tmp_path / "m")
    write_minari(tmp_path / "m", trajs())
    with h5py.File(tmp_path / "m" / "data" / "main_data.hdf5", "a") as f:
        del f["episode_0/observations"]
        f["episode_0"].create_dataset("observations", data=np.zeros((4, 2, 2), np.float32))  # an image
    with pytest.raises(DatasetError, match=r"episode_0: 'observations' has shape \(4, 2, 2\); only flat"):
        read_minari(tmp_path / "m")
    one_dim = [Trajectory(t.observations[:, 0], t.actions[:, 0], t.rewards, t.terminations, t.truncations)
               for t in trajs()]
    write_minari(tmp_path / "m1", [Trajectory(t.observations[:, None], t.actions[:, None], t.rewards,
                                              t.terminations, t.truncations) for t in one_dim])
    with h5py.File(tmp_path / "m1" / "data" / "main_data.hdf5", "a") as f:  # stored 1-D, as a 1-dim Box is
        for i, t in enumerate(one_dim):
            del f[f"episode_{i}/observations"]
            f[f"episode_{i}"].create_dataset("observations", data=t.observations)
    got = read_minari(tmp_path / "m1").trajectories
    assert [t.observations.shape for t in got] == [(4, 1), (3, 1), (5, 1)]
    assert np.array_equal(got[2].observations[:, 0], one_dim[2].observations)
