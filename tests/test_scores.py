"""Normalised scores on hand-made returns."""

import numpy as np
import pytest

from dher.offline.scores import D4RL_REF, normalized_score, summarize


def test_d4rl_reference_scores():
    # hopper: random -20.272305, expert 3234.3
    np.testing.assert_allclose(normalized_score([-20.272305, 3234.3], "hopper"), [0.0, 100.0])
    mid = (-20.272305 + 3234.3) / 2
    assert normalized_score(mid, "hopper") == pytest.approx(50.0)
    # halfcheetah: 100 * (6000 + 280.178953) / (12135 + 280.178953) = 50.5846...
    assert normalized_score(6000.0, "halfcheetah") == pytest.approx(100 * 6280.178953 / 12415.178953)


def test_walker2d_reference_is_d4rls():
    # D4RL infos.py: walker2d random 1.629008, expert 4592.3
    assert D4RL_REF["walker2d"] == (1.629008, 4592.3)
    np.testing.assert_allclose(normalized_score([1.629008, 4592.3], "walker2d"), [0.0, 100.0], atol=1e-12)
    # 100 * (2000 - 1.629008) / (4592.3 - 1.629008) = 100 * 1998.370992 / 4590.670992
    assert normalized_score(2000.0, "walker2d") == pytest.approx(43.53113075, rel=1e-9)


def test_one_local_reference_alone_is_refused():
    """Either local reference alone used to fall back silently on D4RL's (with env) or blame a
    missing D4RL reference for None (without)."""
    with pytest.raises(ValueError, match="random_return given without expert_return: local references go in pairs "
                                         r"\(D4RL's for 'hopper' are used only when neither is given\)"):
        normalized_score(1.0, "hopper", random_return=0.0)
    with pytest.raises(ValueError, match="expert_return given without random_return: local references go in pairs$"):
        normalized_score(1.0, expert_return=5.0)


def test_local_references_and_errors():
    assert normalized_score(150.0, random_return=100.0, expert_return=300.0) == pytest.approx(25.0)
    assert normalized_score(50.0, random_return=100.0, expert_return=300.0) == pytest.approx(-25.0)
    with pytest.raises(ValueError, match="no D4RL reference"):
        normalized_score(1.0, "ant")
    with pytest.raises(ValueError, match="undefined"):
        normalized_score(1.0, random_return=2.0, expert_return=2.0)


def test_summarize_final_scores():
    mean, std = summarize([40.0, 50.0, 60.0])
    assert mean == 50.0 and std == pytest.approx(np.sqrt(200 / 3))


def test_env_ids_and_dataset_names_name_their_d4rl_task():
    """``normalized_score(r, "Hopper-v5")`` and ``"hopper-medium-v2"`` were refused ("no D4RL reference
    returns") though they name the hopper task; another task's message says which tasks dher holds."""
    from dher.offline.scores import reference_task

    for name in ("Hopper-v5", "hopper-medium-v2", "hopper-medium-replay-v2", "d4rl/hopper-expert-v2"):
        assert reference_task(name) == "hopper"
        assert normalized_score(3234.3, name) == pytest.approx(100.0)
    assert reference_task("HalfCheetah-v4") == "halfcheetah" and reference_task("Walker2d-v5") == "walker2d"
    assert reference_task("antmaze-umaze-v2") is None and reference_task(None) is None
    assert reference_task("D4RL/hopper/medium-v2") == "hopper" and reference_task("mujoco/walker2d/expert-v0") == "walker2d"
    for other in ("hopper-sparse-v0", "hopperish-v1", "D4RL/hopper/sparse-v2", "hopper/medium/extra"):
        assert reference_task(other) is None, other
    with pytest.raises(ValueError, match=r"no D4RL reference returns for 'antmaze-umaze-v2': dher holds D4RL's v2 "
                                         r"locomotion ones, halfcheetah, hopper, walker2d .*random_return="):
        normalized_score(1.0, "antmaze-umaze-v2")
