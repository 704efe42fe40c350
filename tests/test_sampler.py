"""Properties of the hindsight sampler, on buffers whose achieved goals encode (episode, step)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dher.replay.buffer import EpisodeBuffer, Episodes
from dher.replay.her import HindsightSampler


def tagged_episodes(n_eps: int, horizon: int, lengths=None, first_id: int = 0) -> Episodes:
    """ag[e, i] = (episode id, step i); desired goal (-1, -1); obs[e, i] = (id, i)."""
    lengths = np.full(n_eps, horizon) if lengths is None else np.asarray(lengths)
    ids = np.arange(first_id, first_id + n_eps, dtype=np.float32)
    steps = np.arange(horizon + 1, dtype=np.float32)
    ag = np.stack(np.broadcast_arrays(ids[:, None], steps[None, :]), axis=-1)
    return Episodes(
        obs=ag.copy(),
        ag=ag,
        g=np.full((n_eps, horizon, 2), -1.0, np.float32),
        actions=np.zeros((n_eps, horizon, 1), np.float32),
        terminated=np.zeros((n_eps, horizon), bool),
        truncated=np.zeros((n_eps, horizon), bool),
        lengths=lengths,
    )


def exact_reward(ag, g, info=None):
    return -(np.abs(np.asarray(ag) - np.asarray(g)).sum(-1) > 1e-6).astype(np.float32)


def make_buffer(n_eps=6, horizon=5, lengths=None):
    buf = EpisodeBuffer(capacity=n_eps * horizon, horizon=horizon, obs_dim=2, goal_dim=2, act_dim=1)
    buf.add(tagged_episodes(n_eps, horizon, lengths))
    return buf


@settings(max_examples=40, deadline=None)
@given(
    horizon=st.integers(1, 12),
    n_eps=st.integers(1, 6),
    seed=st.integers(0, 10_000),
    data=st.data(),
)
def test_future_goal_index_in_range_and_same_episode(horizon, n_eps, seed, data):
    lengths = data.draw(st.lists(st.integers(1, horizon), min_size=n_eps, max_size=n_eps))
    buf = make_buffer(n_eps, horizon, lengths)
    b = HindsightSampler(exact_reward, "future", k=4).sample(buf, 300, np.random.default_rng(seed))
    rel = b.relabelled
    # the goal is an achieved goal of the same episode, from a step in [t+1, L]
    assert np.all(b.g[rel, 0] == b.episode[rel])
    assert np.all(b.g[rel, 1] >= b.t[rel] + 1)
    assert np.all(b.g[rel, 1] <= buf.lengths[b.episode[rel]])
    assert np.array_equal(b.goal_index[rel], b.g[rel, 1].astype(int))
    # transitions never come from padded rows
    assert np.all(b.t < buf.lengths[b.episode])
    assert np.all(b.obs[:, 0] == b.episode) and np.all(b.obs[:, 1] == b.t)
    assert np.all(b.next_obs[:, 1] == b.t + 1)


def test_future_covers_whole_range():
    buf = make_buffer(1, 4)
    b = HindsightSampler(exact_reward, "future", k=1e9).sample(buf, 4000, np.random.default_rng(0))
    for t in range(4):
        got = set(b.g[b.t == t, 1].astype(int).tolist())
        assert got == set(range(t + 1, 5)), (t, got)


def test_future_and_episode_goals_are_uniform():
    """Reference HER's draws, as frequencies: t uniform over the episode's 4 steps; a future goal
    uniform over the steps t + 1 .. 4 that follow t (P = 1 / (4 - t)); an episode goal uniform over
    the steps 1 .. 4 (P = 1/4) whatever t. 20,000 draws: each frequency within 0.03 (its standard
    deviation is at most 0.008)."""
    buf = make_buffer(1, 4)
    n = 20_000
    b = HindsightSampler(exact_reward, "future", k=1e9).sample(buf, n, np.random.default_rng(5))
    np.testing.assert_allclose(np.bincount(b.t, minlength=4) / n, [0.25] * 4, atol=0.03)
    for t in range(4):
        j = b.g[b.t == t, 1].astype(int)
        freq = np.bincount(j, minlength=5)[1:] / len(j)
        expected = [0.0] * t + [1 / (4 - t)] * (4 - t)  # j = 1 .. 4
        np.testing.assert_allclose(freq, expected, atol=0.03, err_msg=f"t = {t}")
    b = HindsightSampler(exact_reward, "episode", k=1e9).sample(buf, n, np.random.default_rng(6))
    for t in (0, 3):
        j = b.g[b.t == t, 1].astype(int)
        np.testing.assert_allclose(np.bincount(j, minlength=5)[1:] / len(j), [0.25] * 4, atol=0.03)


def test_final_is_last_achieved_goal():
    buf = make_buffer(4, 6, lengths=[6, 3, 1, 5])
    b = HindsightSampler(exact_reward, "final", k=1e9).sample(buf, 500, np.random.default_rng(1))
    assert b.relabelled.all()
    assert np.array_equal(b.g[:, 1], buf.lengths[b.episode].astype(np.float32))
    assert np.all(b.g[:, 0] == b.episode)


def test_episode_strategy_stays_in_episode():
    buf = make_buffer(3, 6, lengths=[6, 2, 4])
    b = HindsightSampler(exact_reward, "episode", k=1e9).sample(buf, 2000, np.random.default_rng(2))
    assert np.all(b.g[:, 0] == b.episode)
    assert np.all((b.g[:, 1] >= 1) & (b.g[:, 1] <= buf.lengths[b.episode]))
    # goals may come from before t, unlike future
    assert np.any(b.g[:, 1] <= b.t)


def test_random_strategy_uses_valid_steps_of_any_episode():
    buf = make_buffer(5, 4, lengths=[4, 1, 2, 4, 3])
    b = HindsightSampler(exact_reward, "random", k=1e9).sample(buf, 3000, np.random.default_rng(3))
    src = b.g[:, 0].astype(int)
    assert np.all(b.g[:, 1] >= 1) and np.all(b.g[:, 1] <= buf.lengths[src])
    assert len(set(src.tolist())) == 5
    assert np.any(src != b.episode)


def test_ratio_zero_changes_nothing():
    buf = make_buffer(4, 5)
    b = HindsightSampler(exact_reward, "future", k=0).sample(buf, 500, np.random.default_rng(4))
    assert not b.relabelled.any()
    assert np.all(b.g == -1.0) and np.array_equal(b.g, b.g_orig)
    assert np.all(b.goal_index == -1)


def test_relabel_share_follows_k():
    buf = make_buffer(4, 5)
    b = HindsightSampler(exact_reward, "future", k=4).sample(buf, 20000, np.random.default_rng(5))
    assert abs(b.relabelled.mean() - 0.8) < 0.015


def test_reward_recomputed_for_relabelled_rows_only_where_goal_changes():
    buf = make_buffer(3, 5)
    b = HindsightSampler(exact_reward, "future", k=4).sample(buf, 2000, np.random.default_rng(6))
    # original goals (-1, -1) are never achieved; the next achieved goal equals the hindsight
    # goal exactly when the goal index is t + 1
    expected = np.where(b.relabelled & (b.goal_index == b.t + 1), 0.0, -1.0)
    assert np.array_equal(b.reward, expected)


def test_goals_never_cross_episodes_after_wraparound():
    buf = EpisodeBuffer(capacity=3 * 4, horizon=4, obs_dim=2, goal_dim=2, act_dim=1)
    buf.add(tagged_episodes(2, 4, first_id=0))
    buf.add(tagged_episodes(2, 4, first_id=10))  # overwrites slot 0
    assert buf.size == 3 and buf.ptr == 1
    b = HindsightSampler(exact_reward, "future", k=4).sample(buf, 1000, np.random.default_rng(7))
    assert np.all(b.g[b.relabelled, 0] == b.obs[b.relabelled, 0])
    assert set(b.obs[:, 0].astype(int).tolist()) == {1, 10, 11}


def test_variable_lengths_sampled_in_proportion():
    buf = make_buffer(2, 8, lengths=[8, 2])
    b = HindsightSampler(exact_reward, "future", k=4).sample(buf, 20000, np.random.default_rng(8))
    assert abs((b.episode == 0).mean() - 0.8) < 0.015


def test_fixed_episode_choice():
    buf = make_buffer(4, 5)
    eps = np.array([2, 2, 3] * 50)
    b = HindsightSampler(exact_reward, "future", k=4).sample(buf, 150, np.random.default_rng(9), episodes=eps)
    assert np.array_equal(b.episode, eps)


def test_bad_arguments():
    with pytest.raises(ValueError, match="strategy"):
        HindsightSampler(exact_reward, "nearest")
    with pytest.raises(ValueError, match="k must be"):
        HindsightSampler(exact_reward, "future", k=-1)
    buf = EpisodeBuffer(capacity=10, horizon=5, obs_dim=2, goal_dim=2, act_dim=1)
    with pytest.raises(ValueError, match="empty"):
        HindsightSampler(exact_reward).sample(buf, 4, np.random.default_rng(0))
    with pytest.raises(ValueError, match="below one episode"):
        EpisodeBuffer(capacity=3, horizon=5, obs_dim=2, goal_dim=2, act_dim=1)
    with pytest.raises(ValueError, match="steps"):
        buf.add(tagged_episodes(1, 4))


def test_buffer_keeps_all_transitions_and_flags():
    buf = EpisodeBuffer(capacity=100, horizon=5, obs_dim=2, goal_dim=2, act_dim=1)
    eps = tagged_episodes(2, 5, lengths=[5, 3])
    eps.terminated[1, 2] = True
    eps.truncated[0, 4] = True
    buf.add(eps)
    assert buf.n_transitions == 8
    assert buf.obs.shape[1] == 6 and buf.actions.shape[1] == 5
    assert buf.terminated[1, 2] and not buf.truncated[1, 2]
    assert buf.truncated[0, 4] and not buf.terminated[0, 4]
    b = HindsightSampler(exact_reward, k=0).sample(buf, 2000, np.random.default_rng(0))
    term_rows = (b.episode == 1) & (b.t == 2)
    assert term_rows.any() and np.all(b.mask[term_rows] == 0) and np.all(b.mask[~term_rows] == 1)
