"""The stochastic testbed dher/RiskyLine-v0: its rules, its exact optimal values (by hand and by
value iteration), the optimal policy's success, and the diagnostic's exact-value gap."""

import numpy as np
import pytest

from dher.envs.stochastic import KINDS, PIT, RiskyLineEnv, optimal_success, q_table

GAMMA = 0.95


def test_action_kinds_and_outcomes():
    env = RiskyLineEnv()
    assert [KINDS[env.kind(a)] for a in ([-0.9, 0.0], [0.0, 0.0], [0.9, 0.0], [-0.1, 0.9], [0.0, 0.9])] == list(KINDS)
    assert env.outcomes(5, 2) == [(6, 1.0)] and env.outcomes(10, 2) == [(10, 1.0)] and env.outcomes(0, 0) == [(0, 1.0)]
    assert env.outcomes(5, 4) == [(8, 0.25), (PIT, 0.75)] and env.outcomes(1, 3) == [(0, 0.25), (PIT, 0.75)]
    assert env.outcomes(PIT, 2) == [(PIT, 1.0)]  # nothing leaves the pit


def test_jump_frequencies_and_state_round_trip():
    env = RiskyLineEnv()
    env.reset(seed=0)
    landed = 0
    for _ in range(4000):
        env.set_state(np.array([5.0, 9.0]))
        obs, r, term, trunc, info = env.step(np.array([1.0, 1.0]))
        landed += obs["achieved_goal"][0] == 8.0
        assert info["jumped"] == 1.0 and not term and not trunc
    assert landed / 4000 == pytest.approx(0.25, abs=0.025)
    env.set_state(np.array([3.0, 7.0]))
    np.testing.assert_array_equal(env.get_state(), [3.0, 7.0])
    r = env.compute_reward(np.array([[7.0], [6.0], [np.nan]]), np.array([[7.0], [7.0], [7.0]]))
    np.testing.assert_array_equal(r, [0.0, -1.0, -1.0])


def test_exact_values_by_hand():
    q = q_table(RiskyLineEnv(), goal=7, gamma=GAMMA)
    assert q[4].max() == pytest.approx(-1 - GAMMA)  # walk 5, 6, 7: -1, -1, then 0 forever
    assert q[4, 2] == pytest.approx(-1 - GAMMA)
    assert q[PIT].max() == pytest.approx(-1 / (1 - GAMMA))  # -20 for ever
    # jump right from 4 toward 7: 0.25 * (0 + gamma * 0) + 0.75 * (-1 + gamma * -20) = -15
    assert q[4, 4] == pytest.approx(0.75 * (-1 + GAMMA * -20.0))
    assert q[7, 1] == pytest.approx(0.0)  # staying on the goal


def test_the_optimal_policy_never_jumps_and_always_arrives():
    env = RiskyLineEnv()
    for goal in range(env.n + 1):
        q = q_table(env, goal, GAMMA)[: env.n + 1]
        assert (q[:, :3].max(1) - q[:, 3:].max(1)).min() > 9.0  # a jump costs at least 9 more
    assert optimal_success(env, 0, 10, 20, GAMMA) == pytest.approx(1.0)
    assert optimal_success(env, 0, 10, 9, GAMMA) == 0.0  # 10 cells need 10 steps
    assert optimal_success(env, 4, 7, 3, GAMMA) == pytest.approx(1.0)


def test_exact_q_of_replayed_pairs_and_policy_stats():
    env = RiskyLineEnv()
    assert env.exact_q(np.array([4.0, 1.0]), np.array([0.5, 0.9]), np.array([7.0]), GAMMA) == pytest.approx(-15.0)
    assert np.isnan(env.exact_q(np.array([4.0, 1.0]), np.array([0.5, 0.0]), np.array([-1.0]), GAMMA))

    def act(s, g):  # walk toward the goal: optimal
        return np.stack([np.sign(g[:, 0] - s[:, 0]), np.zeros(len(s))], 1)

    stats = env.policy_stats(act, lambda s, g, a: np.zeros(len(s)), GAMMA)
    assert stats["diag_jump_share"] == 0.0 and stats["diag_policy_q_exact"] == pytest.approx(stats["diag_v_star"])


def test_diagnostic_logs_the_exact_gap(tmp_path):
    from dher.online.config import TrainConfig
    from dher.online.train import Trainer

    cfg = TrainConfig(env_id="dher/RiskyLine-v0", epochs=1, n_cycles=2, n_workers=1, n_batches=3, batch_size=32,
                      hidden=16, n_test_rollouts=2, diagnostic_pairs=8, progress=False, tensorboard=False,
                      torch_threads=1)
    t = Trainer(cfg, tmp_path / "r")
    row = t.train()[-1]
    t.close()
    for k in ("diag_gap", "diag_gap_exact", "diag_jump_share", "diag_v_star"):
        assert np.isfinite(row[k])
    assert 0.0 <= row["diag_jump_share"] <= 1.0
