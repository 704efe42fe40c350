"""Dataset generation by the D4RL recipe, on a tiny budget: every file, valid, with metadata;
the shipped form (policies + recorded actions) rebuilds the same files."""

import json

import numpy as np
import pytest

from dher.offline import load, read_d4rl
from dher.offline.generate import GenerateConfig, generate, point_dataset, rebuild


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen")
    cfg = GenerateConfig(env="hopper", total_steps=400, start_steps=200, eval_every=200, eval_episodes=1,
                         medium_return=-1e9, dataset_steps=150, seed=0, out_dir=str(out))
    return out, generate(cfg, log=lambda *_: None)


def test_generate_tiny_hopper(tiny):
    out, paths = tiny
    assert set(paths) == {"medium", "medium-replay", "expert", "medium-expert", "random"}
    sizes = {name: len(read_d4rl(p)["rewards"]) for name, p in paths.items()}
    assert sizes == {"medium": 150, "expert": 150, "medium-expert": 300, "random": 150, "medium-replay": 200}
    med = read_d4rl(paths["medium"])
    meta = med["metadata"]
    assert "NOT the D4RL files" in meta["recipe"] and meta["medium_step"] == 200
    assert json.loads(meta["versions"])["mujoco"] == "3.8.0"
    assert med["observations"].shape == (150, 11) and med["infos/qpos"].shape == (150, 6)
    # the next observation of a non-final step is the following observation
    ends = med["terminals"] | med["timeouts"]
    i = int(np.flatnonzero(~ends)[0])
    np.testing.assert_array_equal(med["next_observations"][i], med["observations"][i + 1])
    assert ends[-1]  # the data ends with an episode end
    ds = load(paths["medium-expert"])
    assert ds.n_steps == 300
    rand = load(paths["random"])
    # the reference return counts finished episodes only: the last one is cut by the data's end
    assert not rand.trajectories[-1].terminations[-1]
    assert meta["local_random_return"] == pytest.approx(np.mean([t.ret for t in rand.trajectories[:-1]]), rel=1e-5)
    gen = json.loads((out / "hopper" / "generation.json").read_text())
    assert gen["medium_step"] == 200 and [s for s, _ in gen["evals"]] == [200, 400]


def test_medium_replay_is_the_sac_run_resimulated(tiny):
    """The first 200 SAC steps are uniform random actions with seed 0: the recorded actions,
    re-simulated, must give the run's own observations."""
    out, paths = tiny
    mr = read_d4rl(paths["medium-replay"])
    actions = np.load(out / "hopper" / "replay_actions.npz")["actions"]
    np.testing.assert_array_equal(mr["actions"], actions)
    ends = mr["terminals"] | mr["timeouts"]
    i = int(np.flatnonzero(~ends[:-1])[0])
    np.testing.assert_array_equal(mr["next_observations"][i], mr["observations"][i + 1])


def test_rebuild_from_shipped_files_gives_the_same_datasets(tiny, tmp_path):
    out, paths = tiny
    again = rebuild("hopper", out / "hopper", tmp_path, dataset_steps=150, seed=0, log=lambda *_: None)
    for name in paths:
        a, b = read_d4rl(paths[name]), read_d4rl(again[name])
        for key in ("observations", "actions", "rewards", "terminals", "timeouts"):
            np.testing.assert_allclose(a[key], b[key], atol=1e-5, err_msg=f"{name}/{key}")


def test_generate_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown env"):
        generate(GenerateConfig(env="ant", out_dir=str(tmp_path)))
    cfg = GenerateConfig(env="hopper", total_steps=200, start_steps=100, eval_every=100, eval_episodes=1,
                         medium_return=1e9, dataset_steps=10, out_dir=str(tmp_path))
    with pytest.raises(RuntimeError, match="never reached the medium return"):
        generate(cfg, log=lambda *_: None)
    with pytest.raises(FileNotFoundError, match="policies.pt"):
        rebuild("hopper", tmp_path / "nowhere", tmp_path, 10)


def test_point_dataset(tmp_path):
    p = point_dataset(tmp_path / "p.hdf5", episodes=20)
    ds = load(p)
    assert len(ds.trajectories) == 20 and all(len(t) == 20 for t in ds.trajectories)
    assert ds.trajectories[0].observations.shape == (21, 6)  # position, velocity, goal
    m = ds.metadata
    assert m["local_random_return"] < m["mean_episode_return"] < m["local_expert_return"]


def test_point_datasets_are_never_written_over_unasked(tmp_path):
    """A point dataset written again over one runs were trained on would leave those runs on data
    they cannot resume or evaluate on: refused unless overwrite=True; no episodes is one clear error."""
    from dher.offline.datasets import load
    from dher.offline.generate import point_dataset, point_goal_dataset

    for make, path in ((point_dataset, tmp_path / "p.hdf5"), (point_goal_dataset, tmp_path / "goals")):
        make(path, episodes=3)
        before = load(path).n_steps
        with pytest.raises(FileExistsError, match="pass overwrite=True to replace it"):
            make(path, episodes=5)
        assert load(path).n_steps == before
        make(path, episodes=5, overwrite=True)
        assert load(path).n_steps > before
        for bad in (0, -1, 2.5):
            with pytest.raises(ValueError, match="episodes must be an integer >= 1"):
                make(tmp_path / f"none{bad}", episodes=bad)
            assert not (tmp_path / f"none{bad}").exists()


def test_rebuild_refuses_datasets_already_there_before_rolling(tiny, tmp_path):
    """A dataset in the target folder (rolled at another size, or put there by hand) is not
    replaced without overwrite; the refusal comes before any rollout (no log line)."""
    out, paths = tiny
    target = tmp_path / "hopper" / "hopper-expert.hdf5"
    target.parent.mkdir()
    target.write_bytes(b"a user's file")
    lines = []
    with pytest.raises(FileExistsError, match="hopper-expert.hdf5.*--overwrite"):
        rebuild("hopper", out / "hopper", tmp_path, dataset_steps=20, seed=0, log=lines.append)
    assert lines == [] and target.read_bytes() == b"a user's file"
    with pytest.raises(FileExistsError, match="already exist"):  # a fresh generation is refused the same way
        generate(GenerateConfig(env="hopper", out_dir=str(tmp_path)), log=lines.append)
    assert lines == [] and target.read_bytes() == b"a user's file"
    again = rebuild("hopper", out / "hopper", tmp_path, dataset_steps=20, seed=0, log=lines.append, overwrite=True)
    assert read_d4rl(again["expert"])["rewards"].shape == (20,)
