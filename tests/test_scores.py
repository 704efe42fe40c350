"""Normalised scores on hand-made returns."""

import numpy as np
import pytest

from dher.offline.scores import normalized_score, summarize


def test_d4rl_reference_scores():
    # hopper: random -20.272305, expert 3234.3
    np.testing.assert_allclose(normalized_score([-20.272305, 3234.3], "hopper"), [0.0, 100.0])
    mid = (-20.272305 + 3234.3) / 2
    assert normalized_score(mid, "hopper") == pytest.approx(50.0)
    # halfcheetah: 100 * (6000 + 280.178953) / (12135 + 280.178953) = 50.5846...
    assert normalized_score(6000.0, "halfcheetah") == pytest.approx(100 * 6280.178953 / 12415.178953)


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
