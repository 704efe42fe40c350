"""Readings of Decayed-HER the paper allows, against value iteration on a deterministic chain with
a constant m, through the library's own target functions (``ddpg_target``, ``decayed_target``).

The chain: the goal is k steps away and every step moves one closer; a step taken away from the
goal costs -1, a step at the goal 0 (the goal is absorbing); gamma 0.98, m = c = 0.99.  Fixed points for
k = 5, computed by hand in the issue that asked for the readings and here by iteration:

- HER: -(1 - gamma^5) / (1 - gamma) = -4.80;
- literal frame, compounding bootstrap (``m (r + gamma eta)`` on the env's rewards): -4.66;
- shifted frame, compounding (the default before the readings study chose the literal frame): -21.4,
  the decay erases hindsight values;
- shifted frame, bootstrapping once from an undecayed HER critic (the proof's E_f[Q(e')]): -5.26.

The ``once`` fixed point is computed here from the same functions; the learner that runs it
(``--dh-bootstrap once``, :mod:`dher.agents.once`) is tested below.
"""


import numpy as np
import pytest
import torch

from dher import corrections as C
from dher.agents import DDPG
from dher.agents.ddpg import ddpg_target

GAMMA, M, K = 0.98, 0.99, 5
V_MIN = -1.0 / (1.0 - GAMMA)
CLIP = (V_MIN, 0.0)


def chain_values(step, sweeps: int = 3000) -> np.ndarray:
    """Value iteration ``Q[k] = step(r_k, Q[k-1])`` with ``Q[-1] = Q[0]`` (the goal is absorbing)."""
    q = np.zeros(K + 1)
    r = np.array([0.0] + [-1.0] * K)  # the reward of the step taken at distance k
    for _ in range(sweeps):
        nxt = np.r_[q[0], q[:-1]]
        q = step(torch.as_tensor(r), torch.as_tensor(nxt)).numpy()
    return q


def her(r, q_next):
    return ddpg_target(r, torch.ones_like(r), q_next, GAMMA, CLIP)


def literal(r, q_next):
    return C.decayed_target(her(r, q_next), torch.full_like(r, M), 0.0)


def shifted(r, q_next):
    return C.decayed_target(her(r, q_next), torch.full_like(r, M), V_MIN)


def test_her_fixed_point():
    q = chain_values(her)
    assert q[K] == pytest.approx(-(1 - GAMMA**K) / (1 - GAMMA), abs=1e-9)
    assert q[K] == pytest.approx(-4.80, abs=5e-3)


def test_literal_compound_fixed_point():
    assert chain_values(literal)[K] == pytest.approx(-4.66, abs=5e-3)


def test_shifted_compound_fixed_point():
    q = chain_values(shifted)
    assert q[K] == pytest.approx(-21.4, abs=5e-2)
    # at the goal itself the shifted decay already costs: m / (1 - m gamma) - 1 / (1 - gamma)
    assert q[0] == pytest.approx(M / (1 - M * GAMMA) - 1 / (1 - GAMMA), abs=1e-6)


def test_shifted_once_fixed_point():
    q_her = chain_values(her)
    r = torch.as_tensor(np.array([0.0] + [-1.0] * K))
    nxt = torch.as_tensor(np.r_[q_her[0], q_her[:-1]])
    once = shifted(r, nxt).numpy()  # one decayed step on top of HER's undecayed values
    assert once[K] == pytest.approx(-5.26, abs=5e-3)


def half_decayed_batch(agent, toy_batch):
    """The target critic says -3 everywhere (gamma 0.9: y_HER = -1 + 0.9 * -3 = -3.7); a batch of
    reward -1 with m = 0.5 on every row."""
    with torch.no_grad():
        agent.critic_target.mlp.net[-1].weight.zero_()
        agent.critic_target.mlp.net[-1].bias.fill_(-3.0)
    b = toy_batch(reward=-1.0)
    b.target = C.DecayedTarget(np.full(len(b), 0.5, np.float32), agent.v_miss, never_above=True)  # shifted
    return b


def test_literal_frame_raises_and_shifted_lowers_in_the_agent(toy_batch):
    agent = DDPG(3, 2, 2, max_u=1.0, gamma=0.9)
    b = half_decayed_batch(agent, toy_batch)
    b.target = C.DecayedTarget(np.full(len(b), 0.5, np.float32), 0.0, never_above=False)  # literal: 0.5 * -3.7 = -1.85, above HER's target
    assert agent.update(b)["target_mean"] == pytest.approx(-1.85, rel=1e-5)
    b.target = C.DecayedTarget(np.full(len(b), 0.5, np.float32), agent.v_miss, never_above=True)  # shifted: 0.5 * -3.7 + 0.5 * -10 = -6.85
    assert agent.update(b)["target_mean"] == pytest.approx(-6.85, rel=1e-5)


def test_readings_are_validated():
    with pytest.raises(ValueError, match="--dh-frame must be one of literal, shifted"):
        C.CorrectionConfig(correction="decayed", dh_frame="proof").validate()
    with pytest.raises(ValueError, match="--dh-density must be one of gaussian, mixture, scaled"):
        C.CorrectionConfig(correction="decayed", dh_density="laplace").validate()
    with pytest.raises(ValueError, match="--dh-temperature must be > 0"):
        C.CorrectionConfig(correction="decayed", dh_temperature=0.0).validate()
    with pytest.raises(ValueError, match="--dh-segment must be one of to_goal, step, episode"):
        C.CorrectionConfig(correction="decayed", dh_segment="window").validate()


@pytest.mark.parametrize("reading", [dict(dh_frame="literal"), dict(dh_density="scaled", dh_segment="episode"),
                                     dict(dh_frame="literal", dh_density="scaled", dh_temperature=0.5)])
def test_each_reading_trains(tmp_path, reading):
    from dher.online.config import TrainConfig
    from dher.online.train import Trainer

    cfg = TrainConfig(env_id="dher/PointGoal-v0", correction="decayed", epochs=1, n_cycles=2, n_workers=1,
                      n_batches=4, batch_size=32, hidden=16, n_test_rollouts=2, progress=False, tensorboard=False,
                      torch_threads=1, **reading)
    t = Trainer(cfg, tmp_path / "r")
    hist = t.train()
    t.close()
    assert np.isfinite(hist[-1]["critic_loss"]) and 0.0 < hist[-1]["dh_m_mean"] <= 0.99
    if reading.get("dh_frame") == "literal":  # targets can rise above HER's, never above 0
        assert hist[-1]["target_mean"] <= 0.0


def test_once_bootstrap_learner(toy_batch):
    """The HER critic learns HER's target, the decayed head m y + (1 - m) v_miss of the same y,
    and the actor climbs the head."""
    from dher.agents.once import DDPGOnce

    agent = DDPGOnce(3, 2, 2, max_u=1.0, gamma=0.9)
    b = half_decayed_batch(agent, toy_batch)
    m = agent.update(b)
    assert m["target_her_mean"] == pytest.approx(-3.7, rel=1e-6)
    assert m["target_mean"] == pytest.approx(0.5 * -3.7 + 0.5 * -10.0, rel=1e-6)
    assert b.target is not None  # the batch is left as it was
    x = agent.preprocess(b.obs, b.g)
    before = agent.critic_dh(x, agent.actor(x)).mean().item()
    for _ in range(20):
        agent.update(b)
    assert agent.critic_dh(x, agent.actor(x)).mean().item() != before
    # the actor climbs the head, not the HER critic: its gradient is that of the loss
    # -Q_dh(x, mu) + action_l2 * mean((mu / max_u)^2), and not that of the same loss under the HER critic
    def grads(net):
        pi = agent.actor(x)
        loss = -net(x, pi).mean() + agent.cfg.action_l2 * pi.pow(2).mean()
        return torch.autograd.grad(loss, list(agent.actor.parameters()))

    head, her = grads(agent.critic_dh), grads(agent.critic)
    agent.actor_backward(x)
    for p, h, q in zip(agent.actor.parameters(), head, her):
        torch.testing.assert_close(p.grad, h)
        assert not torch.allclose(p.grad, q)
    state = agent.state_dict()
    other = DDPGOnce(3, 2, 2, max_u=1.0, gamma=0.9)
    other.load_state_dict(state)
    assert torch.equal(next(other.critic_dh.parameters()), next(agent.critic_dh.parameters()))


def test_once_bootstrap_trains_and_is_refused_where_it_cannot_apply(tmp_path):
    from dher.online.config import TrainConfig
    from dher.online.train import Trainer

    base = dict(env_id="dher/PointGoal-v0", epochs=1, n_cycles=2, n_workers=1, n_batches=4, batch_size=32, hidden=16,
                n_test_rollouts=2, progress=False, tensorboard=False, torch_threads=1)
    for frame in ("shifted", "literal"):
        t = Trainer(TrainConfig(**base, correction="decayed", dh_bootstrap="once", dh_frame=frame), tmp_path / frame)
        row = t.train()[-1]
        t.close()
        assert np.isfinite(row["q_her_mean"])
        if frame == "shifted":  # the head's targets decay toward the never-reaching value: below HER's
            assert row["target_mean"] <= row["target_her_mean"] + 1e-6
        else:  # toward 0: above HER's, never above 0
            assert row["target_her_mean"] - 1e-6 <= row["target_mean"] <= 1e-6
    with pytest.raises(ValueError, match="needs a learner with a decayed head: --algo ddpg, not td3"):
        TrainConfig(**base, correction="decayed", dh_bootstrap="once", algo="td3").validate()
    with pytest.raises(ValueError, match="applies to --correction decayed only"):
        TrainConfig(**base, correction="her", dh_bootstrap="once").validate()
    with pytest.raises(ValueError, match="--dh-bootstrap must be one of compound, once"):
        TrainConfig(**base, correction="decayed", dh_bootstrap="twice").validate()


def test_stored_reward_by_hand():
    from dher.corrections.decayed import stored_reward

    r, m, eta = np.array([-1.0, 0.0]), np.array([0.5, 0.99]), np.array([-3.0, -2.0])
    # literal: m r - gamma (1 - m) eta = 0.5 * -1 - 0.9 * 0.5 * -3 = 0.85; 0 - 0.9 * 0.01 * -2 = 0.018
    np.testing.assert_allclose(stored_reward(r, m, eta, 0.9, "literal", -10.0), [0.85, 0.018])
    # shifted: r~ + gamma eta equals the sample-time target m (r + gamma eta) + (1 - m) v_miss
    got = stored_reward(r, m, eta, 0.9, "shifted", -10.0) + 0.9 * eta
    np.testing.assert_allclose(got, m * (r + 0.9 * eta) + (1 - m) * -10.0)
    np.testing.assert_allclose(stored_reward(r, m, eta, 0.9, "literal", -10.0) + 0.9 * eta, m * (r + 0.9 * eta))
    # shifted, by hand: r_miss = -10 * 0.1 = -1; 0.5 * 0 - 0.9 * 0.5 * 7 - 1 = -4.15; 0.99 * 1 - 0.9 * 0.01 * 8 - 1 = -0.082
    np.testing.assert_allclose(stored_reward(r, m, eta, 0.9, "shifted", -10.0), [-4.15, -0.082], rtol=1e-12)


def test_store_timing_trains_resumes_exactly_and_the_text_preset(tmp_path):
    from dher.online.config import PRESETS, TrainConfig
    from dher.online.train import Trainer

    base = dict(env_id="dher/PointGoal-v0", n_cycles=2, n_workers=1, n_batches=4, batch_size=32, hidden=16,
                n_test_rollouts=2, progress=False, tensorboard=False, torch_threads=1)
    cfg = TrainConfig(**{**base, **PRESETS["dh-text"]}, epochs=2)
    assert cfg.dh_timing == "store" and cfg.dh_frame == "literal"
    full = Trainer(cfg, tmp_path / "full")
    hist = full.train()
    full.close()
    assert np.isfinite(hist[-1]["critic_loss"]) and 0.0 < hist[-1]["dh_m_mean"] <= 0.99
    assert full.correction.reward.shape == (full.buffer.max_episodes, 20, 4)
    part = Trainer(TrainConfig(**{**base, **PRESETS["dh-text"]}, epochs=1), tmp_path / "part")
    part.train()
    part.close()
    resumed = Trainer.resume(tmp_path / "part", epochs=2)
    resumed.train()
    resumed.close()
    for p, q in zip(full.agent.actor.parameters(), resumed.agent.actor.parameters()):
        assert torch.equal(p, q)
    with pytest.raises(ValueError, match="has no --dh-bootstrap once"):
        TrainConfig(**base, correction="decayed", dh_timing="store", dh_bootstrap="once").validate()
