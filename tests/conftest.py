"""Helpers shared by the test files, as fixtures: a hand-made replay batch and the comparison of
progress rows that ignores timings."""

import numpy as np
import pytest

from dher.replay.her import Batch

TIMING = {"env_steps_per_s", "updates_per_s", "epoch_s", "wall_s"}


def _toy_batch(b=8, od=3, gd=2, ad=2, reward=-1.0):
    """B random transitions (seed 0) with a constant reward, none relabelled."""
    rng = np.random.default_rng(0)
    f = lambda *s: rng.normal(size=s).astype(np.float32)  # noqa: E731
    z = np.zeros(b, np.int64)
    return Batch(obs=f(b, od), ag=f(b, gd), g=f(b, gd), g_orig=f(b, gd), actions=f(b, ad).clip(-1, 1),
                 next_obs=f(b, od), next_ag=f(b, gd), reward=np.full(b, reward, np.float32),
                 mask=np.ones(b, np.float32), episode=z, t=z, goal_index=z - 1, goal_episode=z,
                 relabelled=np.zeros(b, bool))


def _same_rows(a, b):
    """Two progress rows are equal but for their timings."""
    return {k: v for k, v in a.items() if k not in TIMING} == {k: v for k, v in b.items() if k not in TIMING}


@pytest.fixture
def toy_batch():
    return _toy_batch


@pytest.fixture
def same_rows():
    return _same_rows
