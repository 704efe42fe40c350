"""Decayed-HER's shared core (dher/core/decay.py) on hand-made numbers, numpy and torch alike, and the
online and offline paths calling it."""

import math

import numpy as np
import pytest
import torch

from dher.core import decay
from dher.corrections import DecayedTarget
from dher.offline.agents import offline_dh_target


def test_segment_sum_by_hand_in_both_libraries():
    out = decay.segment_sum(np.array([1.0, 2.0, 3.0, 4.0], np.float32), np.array([0, 0, 2, 2]), 3)
    assert out.dtype == np.float64 and out.tolist() == [3.0, 0.0, 7.0]
    t = decay.segment_sum(torch.tensor([1.0, 2.0, 3.0, 4.0]), torch.tensor([0, 0, 2, 2]), 3)
    assert t.dtype == torch.float32 and t.tolist() == [3.0, 0.0, 7.0]


@pytest.mark.parametrize("lib", ["numpy", "torch"])
def test_m_is_clipped_above_at_c_and_below_at_the_floor(lib):
    lr = [0.0, -1.0, -800.0, 5.0]
    lr = np.array(lr) if lib == "numpy" else torch.tensor(lr)
    rel = np.array([True, True, True, False])
    m = decay.decay_from_log_ratio(lr, rel, 0.99)
    assert m.dtype == np.float32
    np.testing.assert_allclose(m, [0.99, math.exp(-1), 0.0, 1.0], rtol=1e-6)  # the last row is real: m = 1
    np.testing.assert_allclose(decay.decay_from_log_ratio(lr, rel, 0.99, floor=1e-3), [0.99, math.exp(-1), 1e-3, 1.0],
                               rtol=1e-6)


def test_the_decayed_target_online_and_offline():
    y = torch.full((2,), -3.7)
    m = np.array([0.5, 1.0], np.float32)
    # online, shifted frame: 0.5 * -3.7 + 0.5 * -10 = -6.85; literal: 0.5 * -3.7 = -1.85; m = 1 keeps y
    np.testing.assert_allclose(DecayedTarget(m, -10.0, never_above=True)(y), [-6.85, -3.7], rtol=1e-6)
    np.testing.assert_allclose(DecayedTarget(m, 0.0, never_above=False)(y), [-1.85, -3.7], rtol=1e-6)
    # offline (section 3.5): m (r + gamma eta) - (1 - m) alpha with r = -1, gamma 0.9, eta -3, alpha 0.1
    got = offline_dh_target(torch.tensor([-1.0, -1.0]), torch.ones(2), torch.tensor([-3.0, -3.0]),
                            torch.as_tensor(m), 0.9, 0.1)
    np.testing.assert_allclose(got, [0.5 * -3.7 - 0.5 * 0.1, -3.7], rtol=1e-6)
    assert torch.equal(got, decay.decayed_target(torch.full((2,), -1.0) + 0.9 * torch.ones(2) * -3.0,
                                                 torch.as_tensor(m), -0.1))


def test_decay_stats_by_hand():
    m = np.array([0.99, 1e-4, 0.5, 1.0], np.float32)
    s = decay.decay_stats(m, np.array([True, True, True, False]), 0.99)
    assert s["dh_m_mean"] == pytest.approx((0.99 + 1e-4 + 0.5) / 3, rel=1e-6)
    assert s["dh_m_below_1e-3"] == pytest.approx(1 / 3) and s["dh_m_at_clip"] == pytest.approx(1 / 3)
    assert set(s) == set(decay.STAT_KEYS) and decay.decay_stats(m, np.zeros(4, bool), 0.99) == {}
