"""Dataset generation by the D4RL recipe, on a tiny budget: every file, valid, with metadata."""

import json

import numpy as np
import pytest

from dher.offline import load, read_d4rl
from dher.offline.generate import GenerateConfig, generate


def test_generate_tiny_hopper(tmp_path):
    cfg = GenerateConfig(env="hopper", total_steps=400, start_steps=200, eval_every=200, eval_episodes=1,
                         medium_return=-1e9, dataset_steps=150, seed=0, out_dir=str(tmp_path))
    paths = generate(cfg, log=lambda *_: None)
    assert set(paths) == {"medium", "medium-replay", "expert", "medium-expert", "random"}
    sizes = {name: len(read_d4rl(p)["rewards"]) for name, p in paths.items()}
    assert sizes == {"medium": 150, "expert": 150, "medium-expert": 300, "random": 150, "medium-replay": 200}
    med = read_d4rl(paths["medium"])
    meta = med["metadata"]
    assert "NOT the D4RL files" in meta["recipe"] and meta["sac_steps"] == 200
    assert json.loads(meta["versions"])["mujoco"] == "3.8.0"
    assert med["observations"].shape == (150, 11) and med["infos/qpos"].shape == (150, 6)
    # the next observation of a non-final step is the following observation
    ends = med["terminals"] | med["timeouts"]
    i = int(np.flatnonzero(~ends)[0])
    np.testing.assert_array_equal(med["next_observations"][i], med["observations"][i + 1])
    assert ends[-1]  # the data ends with an episode end
    ds = load(paths["medium-expert"])
    assert ds.n_steps == 300
    assert (tmp_path / "hopper" / "policies.pt").exists()
    assert json.loads((tmp_path / "hopper" / "generation.json").read_text())["medium_step"] == 200


def test_generate_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown env"):
        generate(GenerateConfig(env="ant", out_dir=str(tmp_path)))
    cfg = GenerateConfig(env="hopper", total_steps=200, start_steps=100, eval_every=100, eval_episodes=1,
                         medium_return=1e9, dataset_steps=10, out_dir=str(tmp_path))
    with pytest.raises(RuntimeError, match="never reached the medium return"):
        generate(cfg, log=lambda *_: None)
