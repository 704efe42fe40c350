"""Dataset generation by the D4RL recipe, on a tiny budget: every file, valid, with metadata;
the shipped form (policies + recorded actions) rebuilds the same files."""

import json
import time

import numpy as np
import pytest

from dher.offline import load, read_d4rl
from dher.offline.generate import GenerateConfig, generate, point_dataset, rebuild


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen")
    cfg = GenerateConfig(env="hopper", total_steps=400, start_steps=100, eval_every=200, eval_episodes=1,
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


def test_the_datasets_table_counts_the_episodes_generate_counted(tiny):
    """generate marks the episode its sample budget cuts as a timeout (medium-expert, two datasets
    end to end, needs the mark), and the datasets table counted it as complete; the cut rows are
    recorded now, and each dataset's complete episodes in the table are those generate counted."""
    from dher.offline.report import datasets_table

    out, paths = tiny
    table = datasets_table(out)
    for name, path in paths.items():
        meta = read_d4rl(path)["metadata"]
        row = next(ln for ln in table.splitlines() if ln.startswith(f"| hopper-{name} |"))
        shown = row.split("|")[3].strip()
        assert int(shown.split()[0]) == meta["episodes"] or shown == f"{len(json.loads(meta['budget_cut_rows']))} (all cut off)", (name, row)
    rows = {name: json.loads(read_d4rl(p)["metadata"]["budget_cut_rows"]) for name, p in paths.items()}
    assert rows["medium-expert"] == rows["medium"] + [150 + r for r in rows["expert"]]
    assert rows["random"] == [149]  # random hopper episodes are short: the budget cuts the last one


def test_medium_replay_is_the_sac_run_resimulated(tiny):
    """The SAC run's first 200 steps (uniform random actions with seed 0 for 100, then SAC's): the
    recorded actions, re-simulated, must give the run's own observations."""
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


def test_an_interrupted_generation_resumes_to_the_same_datasets(tiny, tmp_path):
    """A generation stopped mid-way (Ctrl-C, a lost machine) lost its SAC run: the same command
    started it afresh.  It checkpoints now at episode ends (every ``checkpoint_every`` steps) and
    the same call again goes on from the last one, to the datasets and policies an unstopped
    generation writes.  Stopped at the second evaluation (step 400), it resumes from between the two,
    with SAC updated since step 100 and one evaluation's snapshot taken: SAC's weights and optimiser,
    the torch generator its actions draw from, the replay and the snapshots must all come back whole
    for the expert policy, the evaluations and every dataset to match.  (Stopped before SAC's first
    update, as this test once was, a resume that restored no SAC state would pass.)  Other settings
    are refused, with the field (the datasets' size is
    free: SAC never sees it); ``overwrite`` starts afresh; the checkpoint goes once policies.pt is
    written."""
    import torch

    from dher.core.runio import safe_load
    from dher.offline.generate import CHECKPOINT

    out, paths = tiny
    cfg = GenerateConfig(env="hopper", total_steps=400, start_steps=100, eval_every=200, eval_episodes=1,
                         medium_return=-1e9, dataset_steps=150, seed=np.int64(0), out_dir=str(tmp_path),
                         checkpoint_every=60)  # a NumPy seed, as Python callers give one: stored as its number

    def stop_at_the_second_eval(line):
        if "step 400/400" in line:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        generate(cfg, log=stop_at_the_second_eval)
    ckpt = tmp_path / "hopper" / CHECKPOINT
    saved = safe_load(ckpt)  # plain values and arrays only (a NumPy scalar would be refused)
    assert 240 <= saved["next"] < 400 and [s[0] for s in saved["snapshots"]] == [200]
    assert saved["sac"] and not (tmp_path / "hopper" / "policies.pt").exists()
    assert saved["replay"]["terminals"][saved["next"] - 1] or saved["replay"]["timeouts"][saved["next"] - 1]
    assert len(saved["replay"]["actions"]) == saved["next"]
    other = GenerateConfig(**{**cfg.__dict__, "total_steps": 600})
    with pytest.raises(ValueError, match=r"holds an unfinished generation \(at SAC step \d+\) with other settings: "
                                         r"total_steps \(400 there, 600 here\)"):
        generate(other, log=lambda *_: None)
    lines = []
    again = generate(cfg, log=lines.append)
    assert lines[0].startswith(f"hopper: resuming the SAC run at step {saved['next']}/400")
    assert not ckpt.exists()
    for name, path in paths.items():
        a, b = read_d4rl(path), read_d4rl(again[name])
        for key in ("observations", "actions", "rewards", "terminals", "timeouts", "infos/qpos"):
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{name} {key}")
    ours, theirs = torch.load(out / "hopper" / "policies.pt"), torch.load(tmp_path / "hopper" / "policies.pt")
    for who in ("medium", "expert"):
        assert all(torch.equal(ours[who][k], theirs[who][k]) for k in ours[who])
    assert json.loads((tmp_path / "hopper" / "generation.json").read_text())["evals"] == json.loads(
        (out / "hopper" / "generation.json").read_text())["evals"]  # the first from the checkpoint, the second after it
    # --overwrite over an unfinished one starts afresh (its checkpoint is not taken); a resume may change
    # the datasets' size; a small budget
    small = GenerateConfig(env="hopper", total_steps=80, start_steps=40, eval_every=40, eval_episodes=1,
                           medium_return=-1e9, dataset_steps=20, seed=0, out_dir=str(tmp_path / "b"), checkpoint_every=20)

    def stop_at_80(line):
        if "step 80/80" in line:
            raise KeyboardInterrupt

    for resume_with, overwrite in ((dict(dataset_steps=30), False), ({}, True)):
        with pytest.raises(KeyboardInterrupt):
            generate(small, log=stop_at_80, overwrite=True)
        assert (tmp_path / "b" / "hopper" / CHECKPOINT).exists()
        lines.clear()
        made = generate(GenerateConfig(**{**small.__dict__, **resume_with}), log=lines.append, overwrite=overwrite)
        assert any("resuming" in line for line in lines) != overwrite
        assert not (tmp_path / "b" / "hopper" / CHECKPOINT).exists()
        assert len(read_d4rl(made["medium"])["rewards"]) == (30 if resume_with else 20)
    # An --overwrite generation over a finished one, stopped, was left for good: the same command
    # without --overwrite was refused (the earlier policies.pt), with it the checkpoint was dropped.
    # The checkpoint says now that its generation replaces the earlier one, and a resume does so.
    other_seed = GenerateConfig(**{**small.__dict__, "seed": 1})
    with pytest.raises(KeyboardInterrupt):
        generate(other_seed, log=stop_at_80, overwrite=True)
    assert safe_load(tmp_path / "b" / "hopper" / CHECKPOINT)["overwrite"] is True
    assert json.loads((tmp_path / "b" / "hopper" / "generation.json").read_text())["seed"] == 0  # kept until the end
    lines.clear()
    generate(other_seed, log=lines.append)
    assert any("resuming" in line for line in lines)
    assert json.loads((tmp_path / "b" / "hopper" / "generation.json").read_text())["seed"] == 1
    with pytest.raises(FileExistsError, match="already holds a generation"):  # a plain one still is refused
        generate(other_seed, log=lambda *_: None)


def test_an_interrupted_generation_says_what_it_kept(tmp_path):
    """The Ctrl-C line of ``dher generate`` said "a generation does not resume" for every kind of
    stop; it says now what the folder holds: nothing yet, a checkpoint to resume from, or a done SAC
    run whose datasets --rebuild-from rolls."""
    from dher.cli import _generation_kept
    from dher.offline.generate import CHECKPOINT

    out = tmp_path / "hopper"
    out.mkdir()
    assert _generation_kept(out).startswith("no checkpoint was written yet (one every --checkpoint-every steps)")
    (out / CHECKPOINT).write_bytes(b"x")
    assert _generation_kept(out).startswith("the same command again resumes the SAC run from its last checkpoint")
    (out / "policies.pt").write_bytes(b"x")
    assert _generation_kept(out).startswith("the same command again resumes the SAC run")  # the checkpoint first
    assert _generation_kept(out, overwrite=True).startswith("the same command without --overwrite resumes the SAC run")
    (out / CHECKPOINT).unlink()
    assert _generation_kept(out).startswith(f"the SAC run is done ({out / 'policies.pt'}): roll its datasets with "
                                            f"--rebuild-from {out}")
    # under --overwrite, an earlier generation's policies.pt is not this one's; one written since it began is
    assert _generation_kept(out, True, time.time() + 60).startswith("no checkpoint was written yet")
    assert _generation_kept(out, True, time.time() - 60).startswith("the SAC run is done")
    # an interrupted --rebuild-from said "nothing was kept: the same command again starts afresh", which then
    # refused the datasets it had kept
    from dher.cli import _rebuild_kept

    assert _rebuild_kept("hopper", str(tmp_path), "d4rl") == "no dataset was written: the same command again rolls them"
    (out / "hopper-medium.hdf5").write_bytes(b"x")
    assert _rebuild_kept("hopper", str(tmp_path), "d4rl") == (
        f"1 of the 5 datasets are in {out} (hopper-medium.hdf5): the same command with --overwrite rolls all five "
        "again (without it, datasets already there are refused)")
