"""Offline learners: hand-computed formulas (offline DH's target and m(e), BRAC's two targets,
MMD, soft clipped double Q, the tanh-Gaussian density), the goal-conditioned sampler's
invariants, errors, resume, and a learning test on the built-in env's small dataset."""

import json
from pathlib import Path
import math

import numpy as np
import pytest
import torch

from dher.offline.agents import (BCQ, BEAR, BRAC, BehaviourClone, OfflineAgentConfig, mmd_laplacian,
                                 offline_dh_target, soft_clipped_q)
from dher.offline.datasets import Trajectory, trajectories_to_d4rl, write_d4rl
from dher.offline.generate import point_dataset
from dher.offline.nets import TanhGaussianPolicy
from dher.offline.replay import OfflineBatch, OfflineReplay, goal_distance, segment_log_ratio, segment_m
from dher.offline.train import OfflineConfig, OfflineTrainer
from dher.core.runio import read_csv


def test_offline_dh_target_by_hand():
    # r = 1, eta = 10, gamma = 0.9, alpha = 0.1, m = 0.5:
    # paper's r~ = m r - (1 - m)(gamma eta + alpha) = 0.5 - 0.5 * 9.1 = -4.05; y = r~ + gamma eta = 4.95
    t = lambda *v: torch.tensor(v)  # noqa: E731
    # the second argument is the bootstrap mask 1 - terminal: the third row ends in a terminal
    y = offline_dh_target(t(1.0, 1.0, 1.0), t(1.0, 1.0, 0.0), t(10.0, 10.0, 10.0), t(0.5, 1.0, 0.5), 0.9, 0.1)
    np.testing.assert_allclose(y.numpy(), [4.95, 10.0, 0.5 - 0.05], rtol=1e-6)
    # m = 1 is the plain target; m -> 0 leaves only the penalty -alpha
    assert float(offline_dh_target(t(1.0), t(1.0), t(10.0), t(0.0), 0.9, 0.1)) == pytest.approx(-0.1)


def test_segment_log_ratio_by_hand():
    # log pi(a | s, g) = -(a - g)^2; rows: (g_h, g_o) = (1, 0) and (0, 1); actions 0.5, 1.0 (third masked)
    def log_prob(x, a):
        return -((a[:, 0] - x[:, 1]) ** 2)

    seg_obs = torch.zeros(2, 3, 1)
    seg_act = torch.tensor([[0.5, 1.0, 7.0], [0.5, 1.0, 7.0]]).unsqueeze(-1)
    mask = torch.tensor([[True, True, False], [True, True, False]])
    lr = segment_log_ratio(log_prob, seg_obs, seg_act, mask, torch.tensor([[1.0], [0.0]]), torch.tensor([[0.0], [1.0]]))
    # row 0: (-(0.25) + 0.25) + (-(0) + 1) = 1; row 1: the negative
    np.testing.assert_allclose(lr.numpy(), [1.0, -1.0], atol=1e-6)


def _line_trajs(n=3, t=5):
    trajs = []
    for i in range(n):
        obs = np.stack([np.arange(t + 1, dtype=np.float32) + 10 * i, np.zeros(t + 1, np.float32)], 1)
        trajs.append(Trajectory(obs, np.full((t, 1), 0.1 * i, np.float32), np.full(t, float(i), np.float32),
                                np.zeros(t, bool), np.r_[np.zeros(t - 1, bool), True]))
    return trajs


def test_goal_sampler_invariants():
    rep = OfflineReplay(_line_trajs(), goal_conditioned=True, relabel_p=0.5, window=3, goal_top_frac=0.33,
                        goal_tol=1e-3, goal_reward_weight=2.0)
    b = rep.sample(4000, np.random.default_rng(0))
    h = b.relabelled
    assert 0.45 < h.mean() < 0.55
    # original goals come from the best trajectory (return 2 * 5): its states, normalised
    pool = rep.normalize(_line_trajs()[2].observations)
    assert all(np.isclose(pool, g).all(1).any() for g in b.g_orig[:50])
    np.testing.assert_array_equal(b.g[~h], b.g_orig[~h])
    np.testing.assert_array_equal(b.g[h], b.g_hind[h])
    # a hindsight goal is the state L = 1..window steps later in the same trajectory, L = mask length
    seg_len = b.seg_mask.sum(1)
    assert seg_len[h].min() == 1 and seg_len[h].max() == 3 and (seg_len[~h] == 0).all()
    s_t = b.obs[h]
    np.testing.assert_allclose((b.g_hind[h] - s_t)[:, 0] * rep.std[0], seg_len[h], rtol=1e-4)
    # segments never leave their trajectory and index consecutive steps from t
    idx = b.seg_idx[h]
    assert (rep.traj_id[idx] == rep.traj_id[idx[:, :1]]).all()
    # reward = external (the trajectory index) + 2 * goal signal; reached exactly when L = 1
    ext = rep.rew[idx[:, 0]]
    np.testing.assert_allclose(b.reward[h], ext + 2.0 * np.where(seg_len[h] == 1, 0.0, -1.0))


def test_segment_m_uses_the_policy_and_clips():
    rep = OfflineReplay(_line_trajs(), goal_conditioned=True, relabel_p=1.0, window=2)
    b = rep.sample(64, np.random.default_rng(1))
    m = segment_m(lambda x, a: torch.zeros(len(x)), rep, b, clip=0.99)  # equal densities: ratio 1, clipped
    np.testing.assert_allclose(m, 0.99)
    m = segment_m(lambda x, a: -10.0 * x[:, -2], rep, b, clip=0.99)  # depends on the goal's first dim
    expect = np.minimum(np.exp(-10.0 * (b.g_hind[:, 0] - b.g_orig[:, 0]) * b.seg_mask.sum(1)), 0.99)
    np.testing.assert_allclose(m, expect, rtol=1e-4)
    # a strongly goal-dependent density: the log-ratio is about -1e4 per unit of goal gap, so m
    # underflows to exactly 0 unless floored
    steep = lambda x, a: -1e4 * x[:, -2]  # noqa: E731
    lr = -1e4 * (b.g_hind[:, 0] - b.g_orig[:, 0]).astype(np.float64) * b.seg_mask.sum(1)
    assert (lr < -200).any() and segment_m(steep, rep, b, clip=0.99).min() == 0.0
    m = segment_m(steep, rep, b, clip=0.99, floor=1e-3)
    np.testing.assert_allclose(m, np.clip(np.exp(lr), 1e-3, 0.99), rtol=1e-4)


def test_brac_targets_v_p_and_dh_rows():
    torch.manual_seed(0)
    cfg = OfflineAgentConfig(gamma=0.9, alpha=0.5, q_hidden=16, pi_hidden=16)
    beh = BehaviourClone(2, 1, 1.0, cfg)
    agent = BRAC(3, 2, 1, 1.0, cfg, beh)
    n = 5
    batch = OfflineBatch(x=torch.randn(n, 3), obs=torch.randn(n, 2), actions=torch.rand(n, 1) - 0.5,
                         reward=torch.ones(n), next_x=torch.randn(n, 3), next_obs=torch.randn(n, 2),
                         mask=1 - torch.tensor([0, 0, 1, 0, 0.0]))
    torch.manual_seed(1)
    y_p, _ = BRAC.target(_with(agent, "p"), batch)
    torch.manual_seed(1)
    with torch.no_grad():
        kl, a2 = agent.divergence(batch.next_x, batch.next_obs)
        eta = agent.q_t(batch.next_x, a2[0]).min(0).values
    torch.manual_seed(1)
    y_v, _ = agent.target(batch)
    np.testing.assert_allclose(y_p.numpy(), (1 + 0.9 * batch.mask * eta).numpy(), rtol=1e-5)
    np.testing.assert_allclose((y_p - y_v).numpy(), (0.9 * 0.5 * batch.mask * kl).numpy(), rtol=1e-4,
                               atol=1e-5)
    # hindsight rows take the decayed target, the others keep BRAC-v's
    m = torch.tensor([0.3, 1.0, 0.5, 0.0, 0.2])
    hind = torch.tensor([True, True, True, False, False])
    torch.manual_seed(1)
    y_dh, info = agent.target(batch.replace(decay=m, relabelled=hind))
    expect = torch.where(hind, offline_dh_target(batch.reward, batch.mask, eta, m, 0.9, 0.5), y_v)
    np.testing.assert_allclose(y_dh.numpy(), expect.numpy(), rtol=1e-5, atol=1e-5)
    # the decay raises a hindsight target exactly where m < 1 and the undecayed target is below -alpha
    y_her = batch.reward + 0.9 * batch.mask * eta
    h = hind
    assert info["dh_raised"] == pytest.approx(float(((y_her < -0.5) & (m < 1))[h].float().mean()))
    low = batch.replace(reward=torch.full((n,), -30.0), decay=m, relabelled=hind)
    torch.manual_seed(1)
    assert agent.target(low)[1]["dh_raised"] == pytest.approx(2 / 3)  # rows 0 and 2 (m < 1), not row 1 (m = 1)
    # dh_value_penalty: the decay acts on BRAC-v's value eta - alpha KL, so m = 1 rows equal BRAC-v's target
    torch.manual_seed(1)
    y_pen, _ = _with(agent, "v", dh_value_penalty=True).target(batch.replace(decay=m, relabelled=hind))
    expect = torch.where(hind, offline_dh_target(batch.reward, batch.mask, eta - 0.5 * kl, m, 0.9, 0.5), y_v)
    np.testing.assert_allclose(y_pen.numpy(), expect.numpy(), rtol=1e-5, atol=1e-5)
    assert float(y_pen[1]) == pytest.approx(float(y_v[1]), rel=1e-5)


def test_brac_update_leaves_the_cloned_behaviour_alone():
    torch.manual_seed(0)
    cfg = OfflineAgentConfig(q_hidden=16, pi_hidden=16, warm_start=0)
    beh = BehaviourClone(2, 1, 1.0, cfg)
    agent = BRAC(2, 2, 1, 1.0, cfg, beh)
    before = [p.detach().clone() for p in beh.policy.parameters()]
    n = 8
    batch = OfflineBatch(x=torch.randn(n, 2), obs=torch.randn(n, 2), actions=torch.rand(n, 1) - 0.5,
                         reward=torch.ones(n), next_x=torch.randn(n, 2), next_obs=torch.randn(n, 2), mask=torch.ones(n))
    for step in range(3):
        agent.update(batch, step)
    assert all(p.grad is None for p in beh.policy.parameters())
    assert all(torch.equal(a, b) for a, b in zip(before, beh.policy.parameters()))
    assert all(p.requires_grad for p in beh.policy.parameters())  # cloning can still train it


def _with(agent, variant, **changes):
    import copy

    clone = copy.copy(agent)
    clone.cfg = OfflineAgentConfig(**{**agent.cfg.__dict__, "brac_variant": variant, **changes})
    return clone


def test_mmd_and_soft_clipped_q_by_hand():
    a, b = torch.zeros(1, 1, 1), torch.ones(1, 1, 1)
    # k(a,a) = k(b,b) = 1, k(a,b) = exp(-1 / (2 * 0.5)) = e^-1
    assert float(mmd_laplacian(a, b, 0.5)) == pytest.approx(math.sqrt(2 - 2 * math.exp(-1) + 1e-6), rel=1e-5)
    assert float(mmd_laplacian(a, a, 0.5)) == pytest.approx(1e-3, rel=1e-3)
    q = torch.tensor([[1.0, 4.0], [3.0, 2.0]])
    np.testing.assert_allclose(soft_clipped_q(q, 0.75).numpy(), [1.5, 2.5])


def test_mmd_laplacian_by_hand_in_two_dims():
    """Two actions a side in 2-D, kernel exp(-||x - y||_1 / (2 sigma)) (BEAR's mmd_loss_laplacian);
    with sigma = 0.5 the kernel is exp(-L1).  Row 0: a = (0,0), (1,1); b = (0,1), (2,0).
    L1 within a: 0, 2; within b: 0, 3 (|2| + |-1|; the squared distance would be 5); across:
    (0,0)-(0,1) 1, (0,0)-(2,0) 2, (1,1)-(0,1) 1, (1,1)-(2,0) 2.  So E k(a,a') = (1 + e^-2) / 2,
    E k(b,b') = (1 + e^-3) / 2, E k(a,b) = (e^-1 + e^-2) / 2.  Row 1: b = a, MMD^2 = 0."""
    a = torch.tensor([[[0.0, 0.0], [1.0, 1.0]], [[0.0, 0.0], [1.0, 1.0]]])
    b = torch.tensor([[[0.0, 1.0], [2.0, 0.0]], [[0.0, 0.0], [1.0, 1.0]]])
    e = math.exp
    mmd2 = (1 + e(-2)) / 2 + (1 + e(-3)) / 2 - (e(-1) + e(-2))
    np.testing.assert_allclose(mmd_laplacian(a, b, 0.5).numpy(), [math.sqrt(mmd2 + 1e-6), 1e-3], rtol=1e-5)
    # kernels a reader might expect instead give other numbers: exp(-L1 / sigma) = exp(-2 L1) here, and
    # the squared distances' exp(-||x - y||^2 / (2 sigma)) (within b 5, across 1, 4, 1, 2)
    no_half = (1 + e(-4)) / 2 + (1 + e(-6)) / 2 - (e(-2) + e(-4))
    squared = (1 + e(-2)) / 2 + (1 + e(-5)) / 2 - (2 * e(-1) + e(-4) + e(-2)) / 2
    assert min(abs(mmd2 - no_half), abs(mmd2 - squared)) > 0.02
    assert float(mmd_laplacian(a, b, 0.25)[0]) == pytest.approx(math.sqrt(no_half + 1e-6), rel=1e-5)


def test_brac_kl_estimator_by_hand():
    """pi = tanh N(0, 0.5^2), pi_b = tanh N(0.3, 1) (constant in the state): at a = tanh(u) the
    tanh Jacobians cancel, so log pi(a) - log pi_b(a) = -2 u^2 - log 0.5 + (u - 0.3)^2 / 2; its mean
    over pi's samples estimates KL(N(0, 0.25) || N(0.3, 1)) = log 2 + (0.25 + 0.09) / 2 - 1/2 = 0.363147."""
    def constant(policy, mu, log_std):
        with torch.no_grad():
            policy.net[-1].weight.zero_()
            policy.net[-1].bias.copy_(torch.tensor([mu, log_std]))

    torch.manual_seed(0)
    cfg = OfflineAgentConfig(kl_samples=4, q_hidden=8, pi_hidden=8)
    agent = BRAC(3, 2, 1, 1.0, cfg, BehaviourClone(2, 1, 1.0, cfg))
    constant(agent.policy, 0.0, math.log(0.5))
    constant(agent.behaviour, 0.3, 0.0)
    x, obs = torch.randn(3, 3), torch.randn(3, 2)
    with torch.no_grad():
        kl, a = agent.divergence(x, obs)
    assert a.shape == (4, 3, 1)
    u = torch.atanh(a[..., 0].double())
    by_hand = (-2 * u ** 2 - math.log(0.5) + (u - 0.3) ** 2 / 2).mean(0)
    np.testing.assert_allclose(kl.numpy(), by_hand.numpy(), rtol=1e-4, atol=1e-5)
    agent.cfg = OfflineAgentConfig(kl_samples=20_000, q_hidden=8, pi_hidden=8)
    with torch.no_grad():
        kl, _ = agent.divergence(x, obs)
    np.testing.assert_allclose(kl.numpy(), math.log(2) + 0.17 - 0.5, atol=0.02)  # 5 standard errors


def test_vae_loss_is_bcqs_mean_weighting(monkeypatch):
    """BCQ's code: F.mse_loss(recon, a) (mean over batch x action dims) + 0.5 * KL.mean() (mean of
    the element term -0.5 (1 + log std^2 - mu^2 - std^2) over batch x latent dims).
    recon - a: (-0.2, 0), (0, -1): MSE = 1.04 / 4 = 0.26.  KL elements: 0 for mu = 0, std = 1;
    0.5 for mu = 1, std = 1; -0.5 (1 + log 0.25 - 0.25) = 0.318147 for std = 0.5; mean over 8:
    0.818147 / 8.  Loss 0.26 + 0.5 * 0.102268 = 0.311134 (the former sums: 0.52 + 0.204537)."""
    from dher.offline.nets import VAE

    act = torch.tensor([[0.5, -0.5], [0.0, 1.0]])
    recon = torch.tensor([[0.3, -0.5], [0.0, 0.0]])
    mu = torch.tensor([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
    std = torch.tensor([[1.0, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 0.5]])
    kl_mean = (0.5 + 0.5 * (-math.log(0.25) - 0.75)) / 8
    for max_u in (1.0, 2.0):  # the error in units of the action box: scaled data, scaled recon, one loss
        vae = VAE(1, 2, max_u, hidden=4)
        assert vae.latent == 4
        monkeypatch.setattr(vae, "forward", lambda x, a: (max_u * recon, mu, std))
        loss = float(vae.loss(torch.zeros(2, 1), max_u * act))
        assert loss == pytest.approx(0.26 + 0.5 * kl_mean, rel=1e-6)
    assert 0.26 + 0.5 * kl_mean == pytest.approx(0.311134, abs=1e-6)


class _LinearQ(torch.nn.Module):
    """Q_1(a) = 4 a, Q_2(a) = 1 - 2 a (of the first action dim); records the rows it was asked about."""

    def __init__(self):
        super().__init__()
        self.rows = []

    def forward(self, x, a):
        self.rows.append(a.shape[:-1].numel())
        return torch.stack([4 * a[..., 0], 1 - 2 * a[..., 0]])


def test_bcq_target_by_hand():
    """Decoded candidates (3 per state) -0.5, 0, 0.5 and 0.2, 0.4, 0.9, perturbed by the target
    actor's +0.1 (clipped to the box): -0.4, 0.1, 0.6 and 0.3, 0.5, 1.0.  With Q_1 = 4a, Q_2 = 1 - 2a
    and lambda 0.75, 0.75 min + 0.25 max is -0.75, 0.5, 0.45 and 0.6, 0.5, 0.25: the maxima 0.5 and 0.6
    (the hard minimum's would be 0.4 and 0.4).  y = r + 0.9 mask v = 1 + 0.45, -1 + 0.9 * 0.6."""
    cfg = OfflineAgentConfig(gamma=0.9, lam=0.75, n_action_samples=3, q_hidden=8, vae_hidden=8)
    agent = BCQ(2, 1, 1.0, cfg)
    cands = torch.tensor([-0.5, 0.0, 0.5, 0.2, 0.4, 0.9]).unsqueeze(1)
    agent.vae.decode = lambda x, z=None: cands[: len(x)]
    agent.actor_t = lambda x, a: (a + 0.1).clamp(-1.0, 1.0)
    agent.actor = lambda x, a: (a - 0.5).clamp(-1.0, 1.0)  # the online actor: not the target's
    agent.q_t = _LinearQ()
    agent.q = _LinearQ()
    batch = OfflineBatch(x=torch.zeros(2, 2), obs=torch.zeros(2, 2), actions=torch.zeros(2, 1),
                         reward=torch.tensor([1.0, -1.0]), next_x=torch.zeros(2, 2), next_obs=torch.zeros(2, 2),
                         mask=torch.ones(2))
    np.testing.assert_allclose(agent.target(batch).numpy(), [1.45, -1.0 + 0.54], rtol=1e-6)
    assert agent.q_t.rows == [6] and agent.q.rows == []


def test_bcq_acts_with_100_candidates_and_bear_with_10():
    """BCQ's select_action ranks 100 decoded and perturbed actions by Q_1 (``bcq_act_samples``);
    its target keeps ``n_action_samples`` (10); BEAR acts on 10 actor samples, as BEAR evaluates."""
    torch.manual_seed(0)
    cfg = OfflineAgentConfig(q_hidden=8, pi_hidden=8, vae_hidden=8)
    assert (cfg.bcq_act_samples, cfg.n_action_samples) == (100, 10)
    bcq = BCQ(2, 1, 1.0, cfg)
    bcq.q = _LinearQ()
    a = bcq.act(torch.zeros(3, 2))
    assert bcq.q.rows == [300] and a.shape == (3, 1)
    # the action taken is the candidate of highest Q_1 = 4 a, i.e. the largest of the 100
    torch.manual_seed(1)
    with torch.no_grad():
        _, cands = bcq._candidates(torch.zeros(3, 2), bcq.actor, 100)
    torch.manual_seed(1)
    np.testing.assert_allclose(bcq.act(torch.zeros(3, 2)).numpy(), cands.view(3, 100, 1).max(1).values.numpy())
    bear = BEAR(2, 1, 1.0, cfg)
    bear.q = _LinearQ()
    bear.act(torch.zeros(3, 2))
    assert bear.q.rows == [30]
    with pytest.raises(ValueError, match="--bcq-act-samples must be an integer >= 1, got 0"):
        OfflineAgentConfig(bcq_act_samples=0).validate()


def _saturated_bear(space):
    """A BEAR whose actor's raw mean is 10 (std e^-5) and whose decoder's raw output is 5: both
    beyond the tanh's saturation, so their squashed actions nearly agree (0.99999999 and 0.99991)."""
    torch.manual_seed(0)
    cfg = OfflineAgentConfig(mmd_sigma=20.0, mmd_samples=4, q_hidden=8, pi_hidden=8, vae_hidden=8,
                             bear_mmd_space=space)
    agent = BEAR(2, 1, 1.0, cfg)
    with torch.no_grad():
        agent.policy.net[-1].weight.zero_()
        agent.policy.net[-1].bias.copy_(torch.tensor([10.0, -5.0]))
        agent.vae.dec[-1].weight.zero_()
        agent.vae.dec[-1].bias.fill_(5.0)
    return agent


def test_bear_mmd_compares_raw_actions_by_default():
    """BEAR's code computes the MMD on pre-tanh values (``decode_multiple``'s and ``sample_multiple``'s
    raw outputs).  Raw: k(a,a') = 1, k(b,b') ~ 1 (std e^-5), k(a,b) = exp(-|5 - 10| / 40), so
    MMD = sqrt(2 - 2 e^-0.125) = 0.4847; squashed: the two sets differ by 9e-5, MMD ~ 0.002."""
    x = torch.randn(3, 2)
    agent = _saturated_bear("raw")
    loss, mmd = agent.actor_loss(x, step=0)
    np.testing.assert_allclose(mmd.detach().numpy(), math.sqrt(2 - 2 * math.exp(-5 / 40)), atol=2e-3)
    assert float(loss.detach()) == pytest.approx(float(mmd.detach().mean()), rel=1e-6)  # lag e^0 = 1, no Q term yet
    loss.backward()  # the raw MMD's gradient reaches the saturated actor's mean
    assert float(agent.policy.net[-1].bias.grad[0].abs()) > 1e-3
    squashed = _saturated_bear("squashed")
    loss, mmd_sq = squashed.actor_loss(x, step=0)
    assert float(mmd_sq.detach().max()) < 0.01
    loss.backward()  # through the saturated tanh the gradient all but vanishes
    assert float(squashed.policy.net[-1].bias.grad[0].abs()) < 1e-6
    with pytest.raises(ValueError, match="--bear-mmd-space must be one of raw, squashed, got 'tanh'"):
        OfflineAgentConfig(bear_mmd_space="tanh").validate()
    with pytest.raises(ValueError, match="bear_mmd_space must be one of raw, squashed, got 'tanh'"):
        BEAR(2, 1, 1.0, OfflineAgentConfig(bear_mmd_space="tanh"))


def test_bear_actor_loss_averages_q_over_samples_then_takes_the_ensemble_minimum():
    """BEAR's code: ``critic_qs.mean(1)`` over the actor's samples, then ``.min(0)`` over the
    ensemble.  Two raw samples 0 and atanh(0.5) (actions 0 and 0.5), decoded raw actions 0 and 0;
    Q_1 = 4a, Q_2 = 1 - 2a.  Means over samples: Q_1 1, Q_2 0.5, minimum 0.5 (the first sample alone:
    min(0, 1) = 0; the minimum per sample, then the mean: 0).  MMD, sigma 0.5, kernel exp(-L1):
    E k(a,a') = 1, E k(b,b') = E k(a,b) = (1 + e^-c) / 2 with e^-c = exp(-atanh 0.5) = 3^-1/2,
    so MMD^2 = (1 - 3^-1/2) / 2; squashed actions: (1 - e^-0.5) / 2."""
    from types import SimpleNamespace

    from torch.distributions.transforms import AffineTransform, TanhTransform

    raw = torch.tensor([[[0.0], [math.atanh(0.5)]]], requires_grad=True)
    fake_dist = SimpleNamespace(base_dist=SimpleNamespace(rsample=lambda shape=(): raw),
                                transforms=[TanhTransform(), AffineTransform(0.0, 1.0)])
    for space, mmd2 in (("raw", (1 - 3 ** -0.5) / 2), ("squashed", (1 - math.exp(-0.5)) / 2)):
        cfg = OfflineAgentConfig(mmd_sigma=0.5, mmd_samples=2, warm_start=5, q_hidden=8, pi_hidden=8, vae_hidden=8,
                                 bear_mmd_space=space)
        agent = BEAR(2, 1, 1.0, cfg)
        agent.vae.decode_raw = lambda x, z=None: torch.zeros(*x.shape[:-1], 1)
        agent.policy = SimpleNamespace(dist=lambda x: fake_dist)
        agent.q = _LinearQ()
        x = torch.zeros(1, 2)
        loss, mmd = (v.detach() for v in agent.actor_loss(x, step=5))
        assert float(mmd) == pytest.approx(math.sqrt(mmd2 + 1e-6), rel=1e-5)
        assert float(loss) == pytest.approx(float(mmd) - 0.5, rel=1e-5)
        assert agent.q.rows == [2]  # both samples of the one state
        before_warm_start = agent.actor_loss(x, step=4)[0].detach()
        assert float(before_warm_start) == pytest.approx(float(mmd), rel=1e-6)


def _bear_batch(n=4):
    g = torch.Generator().manual_seed(5)
    return OfflineBatch(x=torch.randn(n, 2, generator=g), obs=torch.randn(n, 2, generator=g),
                        actions=torch.rand(n, 1, generator=g) - 0.5, reward=torch.ones(n),
                        next_x=torch.randn(n, 2, generator=g), next_obs=torch.randn(n, 2, generator=g),
                        mask=torch.ones(n))


def test_bear_target_uses_a_polyak_target_actor_and_checkpoints_it():
    """BEAR's code builds the critic target from ``actor_target``'s samples, Polyak-averaged with
    the critic's tau: changing the actor leaves the target alone; an update moves the target actor by
    tau toward the actor; a checkpoint from before the target actor starts it at the actor."""
    torch.manual_seed(0)
    cfg = OfflineAgentConfig(q_hidden=8, pi_hidden=8, vae_hidden=8, warm_start=0, tau=0.1)
    agent = BEAR(2, 1, 1.0, cfg)
    batch = _bear_batch()
    torch.manual_seed(3)
    y0 = agent.target(batch)
    with torch.no_grad():
        for p in agent.policy.parameters():
            p.add_(0.5)
    torch.manual_seed(3)
    assert torch.equal(agent.target(batch), y0)
    with torch.no_grad():
        for p in agent.policy_t.parameters():
            p.add_(0.5)
    torch.manual_seed(3)
    assert not torch.equal(agent.target(batch), y0)
    before_t = [p.detach().clone() for p in agent.policy_t.parameters()]
    agent.update(batch, step=0)
    for t0, t1, w in zip(before_t, agent.policy_t.parameters(), agent.policy.parameters()):
        torch.testing.assert_close(t1, 0.9 * t0 + 0.1 * w)
    assert all(not p.requires_grad for p in agent.policy_t.parameters())
    state = agent.state_dict()
    assert "policy_t" in state
    fresh = BEAR(2, 1, 1.0, cfg)
    fresh.load_state_dict(state)
    assert all(torch.equal(a, b) for a, b in zip(fresh.policy_t.parameters(), agent.policy_t.parameters()))
    old = {k: v for k, v in state.items() if k != "policy_t"}
    fresh = BEAR(2, 1, 1.0, cfg)
    fresh.load_state_dict(old)
    assert all(torch.equal(a, b) for a, b in zip(fresh.policy_t.parameters(), agent.policy.parameters()))


def test_a_bear_checkpoint_from_before_the_changes_loads_as_it_ran(point_data, tmp_path):
    """A checkpoint written before the target actor and the new learner fields: it loads (its target
    actor starting at its actor) with the settings it ran under (squashed MMD, BCQ's acting count
    of then); a run made now has them at today's defaults."""
    import dataclasses

    import dher
    from dher.core import runio
    from dher.offline.train import stored_config

    tr = OfflineTrainer(_cfg(point_data, tmp_path, algo="bear", steps=4, warm_start=2, eval_every=4,
                             eval_episodes=1, final_episodes=1))
    tr.train(log=lambda *_: None)
    tr.close()
    assert (tr.cfg.bear_mmd_space, tr.cfg.bcq_act_samples) == ("raw", 100)
    ckpt = tmp_path / "run" / runio.CHECKPOINT
    state = runio.safe_load(ckpt)
    del state["agent"]["policy_t"]
    old = dataclasses.asdict(tr.cfg)
    del old["bear_mmd_space"], old["bcq_act_samples"]
    state["config"] = old
    torch.save(state, ckpt)
    policy = dher.load(tmp_path / "run")
    assert (policy.agent.cfg.bear_mmd_space, policy.agent.cfg.bcq_act_samples) == ("squashed", 10)
    assert all(torch.equal(a, b) for a, b in zip(policy.agent.policy_t.parameters(), policy.agent.policy.parameters()))
    assert stored_config({"n_action_samples": 7})["bcq_act_samples"] == 7


def test_the_datasets_table_gives_no_local_score_from_one_reference(tmp_path):
    """A dataset with a local random return but no expert one: '-' (it raised, blaming a missing
    D4RL reference for None)."""
    import h5py

    from dher.offline.report import datasets_table

    p = point_dataset(tmp_path / "d" / "point" / "point-medium.hdf5", episodes=20, seed=0)
    with h5py.File(p, "a") as f:
        attrs = f["metadata"].attrs
        attrs["local_random_return"] = -20.0
        if "local_expert_return" in attrs:
            del attrs["local_expert_return"]
    row = next(ln for ln in datasets_table(tmp_path / "d").splitlines() if ln.startswith("| point-medium |"))
    assert [c.strip() for c in row.split("|")][5] == "-"


def test_figure6_names_an_empty_progress_csv(tmp_path):
    """A run whose progress.csv holds only its header: an error naming the file (an IndexError before)."""
    import re

    from dher.offline.report import figure6

    run = tmp_path / "runs" / "hopper-medium-gc-s0"
    run.mkdir(parents=True)
    (run / "progress.csv").write_text("step,return_mean\n")
    with pytest.raises(ValueError, match=re.escape(str(run / "progress.csv")) + " holds no evaluation row"):
        figure6([run], "hopper", tmp_path / "fig.png")
    assert not (tmp_path / "fig.png").exists()


def test_figure6_leaves_diverged_runs_out_and_refuses_mixed_settings_or_scores(tmp_path):
    """A diverged seed is left out of the curve (and counted in its legend); seeds of one cell
    logging different scores, or trained with different settings, are refused, never averaged."""
    import matplotlib

    matplotlib.use("Agg")
    from dher.core.guards import MARKER
    from dher.offline.report import figure6

    def run(name, rows, cfg=None, key="return_mean"):
        r = tmp_path / "runs" / name
        r.mkdir(parents=True)
        (r / "progress.csv").write_text(f"step,{key}\n" + "".join(f"{s},{v}\n" for s, v in rows))
        if cfg is not None:
            (r / "config.json").write_text(json.dumps(cfg))
        return r

    good = run("hopper-medium-gc-s0", [(10, 1.0), (20, 2.0)])
    bad = run("hopper-medium-gc-s1", [(10, 1.0), (20, 900.0)])
    (bad / MARKER).write_text(json.dumps({"diverged": True, "where": "step 20"}))
    assert figure6([good, bad], "hopper", tmp_path / "f.png") and (tmp_path / "f.png").exists()
    other = run("hopper-medium-gc-s2", [(10, 5.0), (20, 6.0)], key="score_local_ref")
    with pytest.raises(ValueError, match="log different scores"):
        figure6([good, other], "hopper", tmp_path / "g.png")
    base = {"dataset": "d/hopper-medium.hdf5", "algo": "brac", "goal_conditioned": True, "correction": "her"}
    a = run("x0", [(10, 1.0)], {**base, "seed": 0})
    b = run("x1", [(10, 1.0)], {**base, "seed": 1, "lr_pi": 1.0})
    with pytest.raises(ValueError, match="differ in lr_pi"):
        figure6([a, b], "hopper", tmp_path / "h.png")


def test_table7_checks_every_seed_for_the_score(tmp_path):
    """Seeds of one cell of which one final.json lacks a score the others have: an error naming that
    file, whichever seed it is (before: a KeyError when a later seed lacked it, a silent '-' when the
    first did); no seed scored is '-', as before."""
    import re

    from dher.offline.report import table7

    scored = {"episodes": 2, "references": {"local": [0.0, 100.0], "d4rl": [-20.272305, 3234.3]},
              "behaviour_return_mean": 50.0, "return_mean": 40.0, "score_local_ref": 40.0, "score_d4rl_ref": 1.85}
    unscored = {k: v for k, v in scored.items() if k != "score_local_ref"}
    runs = [tmp_path / "runs" / f"hopper-medium-bcq-s{i}" for i in range(2)]
    for r in runs:
        r.mkdir(parents=True)
        (r / "final.json").write_text(json.dumps(scored))
    assert "40.0 +- 0.0 (2)" in table7(runs)
    for lacking in runs:
        for r in runs:
            (r / "final.json").write_text(json.dumps(unscored if r == lacking else scored))
        with pytest.raises(ValueError, match=re.escape(str(lacking / "final.json")) + " has no 'score_local_ref', "
                                             "but other seeds of hopper-medium BCQ have one"):
            table7(runs)
    for r in runs:
        (r / "final.json").write_text(json.dumps(unscored))
    assert "| hopper-medium | 50.0 | - |" in table7(runs)


def test_tanh_gaussian_log_prob_matches_change_of_variables():
    torch.manual_seed(0)
    pi = TanhGaussianPolicy(3, 2, 2.0, hidden=8)
    x, a = torch.randn(4, 3), torch.tensor([[0.5, -1.0], [1.9, 0.0], [-0.2, 0.3], [0.0, 1.5]])
    mu, log_std = pi.net(x).chunk(2, -1)
    u = torch.atanh(a / 2.0)
    expect = (torch.distributions.Normal(mu, log_std.clamp(-5, 2).exp()).log_prob(u)
              - torch.log(2.0 * (1 - (a / 2.0) ** 2))).sum(-1)
    np.testing.assert_allclose(pi.log_prob(x, a).detach().numpy(), expect.detach().numpy(), rtol=1e-4, atol=1e-4)
    assert torch.isfinite(pi.log_prob(x, torch.full((4, 2), 2.0))).all()  # actions on the bound


@pytest.fixture(scope="module")
def point_data(tmp_path_factory):
    return point_dataset(tmp_path_factory.mktemp("point") / "point.hdf5", episodes=200, seed=0)


def _cfg(data, tmp_path, **kw):
    base = dict(dataset=str(data), algo="brac", steps=1000, bc_steps=300, warm_start=200, eval_every=500,
                eval_episodes=20, final_episodes=50, torch_threads=1, progress=False, run_dir=str(tmp_path / "run"))
    return OfflineConfig(**{**base, **kw})


def test_brac_beats_the_behaviour_on_the_point_dataset(point_data, tmp_path):
    """Behaviour: 70 % uniform random actions, 30 % noisy goal-directed; BRAC must do better."""
    tr = OfflineTrainer(_cfg(point_data, tmp_path))
    tr.train(log=lambda *_: None)
    final = json.loads((tmp_path / "run" / "final.json").read_text())
    behaviour = final["behaviour_return_mean"]
    assert behaviour < -14.0
    assert final["return_mean"] > behaviour + 6.0, final
    assert final["success"] > 0.6
    lo, hi = final["references"]["local"]
    assert final["score_local_ref"] == pytest.approx(100 * (final["return_mean"] - lo) / (hi - lo))


@pytest.mark.parametrize("algo", ["bcq", "bear", "bc"])
def test_other_learners_train_and_resume(point_data, tmp_path, algo):
    cfg = _cfg(point_data, tmp_path, algo=algo, steps=40, warm_start=10, eval_every=20, eval_episodes=2,
               final_episodes=2)
    straight = OfflineTrainer(cfg)
    straight.train(log=lambda *_: None)
    cut = OfflineTrainer(_cfg(point_data, tmp_path, algo=algo, steps=20, warm_start=10, eval_every=20,
                              eval_episodes=2, final_episodes=2, run_dir=str(tmp_path / "cut")))
    cut.train(log=lambda *_: None)
    resumed = OfflineTrainer.resume(tmp_path / "cut", steps=40)
    (tmp_path / "cut" / "final.json").unlink()
    resumed.history[0]["wall_s"] = 1000.0  # as if the first part had taken 1000 s
    resumed.train(log=lambda *_: None)
    assert [r["step"] for r in resumed.history] == [20, 40]
    assert 1000.0 < resumed.history[1]["wall_s"] < 1100.0  # the clock counts on over the resume
    # same seeds, same sampling: resuming gives the same run as running straight through
    for a, b in zip(straight.history, resumed.history):
        assert a["return_mean"] == pytest.approx(b["return_mean"], abs=1e-6)


def test_offline_dh_runs_goal_conditioned_and_logs_m(point_data, tmp_path):
    tr = OfflineTrainer(_cfg(point_data, tmp_path, goal_conditioned=True, correction="decayed", steps=20,
                             bc_steps=5, warm_start=5, eval_every=10, eval_episodes=2, final_episodes=2))
    tr.train(log=lambda *_: None)
    row = tr.history[-1]
    assert 0.0 <= row["dh_m_mean"] <= 0.99 and 0.0 <= row["dh_m_below_1e-3"] <= 1.0
    assert 0.0 <= row["success"] <= 1.0


def test_offline_config_errors(point_data, tmp_path):
    with pytest.raises(ValueError, match="needs --algo brac --goal-conditioned"):
        OfflineTrainer(_cfg(point_data, tmp_path, correction="decayed"))
    with pytest.raises(ValueError, match="--algo must be one of bc, brac, bcq, bear"):
        OfflineTrainer(_cfg(point_data, tmp_path, algo="cql"))
    with pytest.raises(ValueError, match=r"--dh-min must be in \[0, --dh-c\)"):
        OfflineTrainer(_cfg(point_data, tmp_path, dh_min=0.99))
    with pytest.raises(ValueError, match="--env-id Hopper-v5 does not match the dataset's env dher/PointGoal-v0"):
        OfflineTrainer(_cfg(point_data, tmp_path, env_id="Hopper-v5"))
    bare = tmp_path / "bare.hdf5"
    write_d4rl(bare, trajectories_to_d4rl(_line_trajs()), {})
    with pytest.raises(ValueError, match="no env_id in the metadata"):
        OfflineTrainer(_cfg(bare, tmp_path))
    with pytest.raises(ValueError, match="observations have 2 dims but Hopper-v5 gives 11"):
        OfflineTrainer(_cfg(bare, tmp_path, env_id="Hopper-v5"))
    OfflineTrainer(_cfg(point_data, tmp_path, steps=1, warm_start=0, eval_every=1, eval_episodes=1, final_episodes=1)).train(
        log=lambda *_: None)
    with pytest.raises(FileExistsError, match="already holds a run"):
        OfflineTrainer(_cfg(point_data, tmp_path))


def test_goal_distance_is_rms():
    assert goal_distance(np.array([3.0, 4.0]), np.zeros(2)) == pytest.approx(np.sqrt(12.5))


def test_offline_compare_plans_runs_and_tabulates(point_data, tmp_path):
    import shutil

    from dher.compare.pool import execute
    from dher.compare.offline import plan, run_one
    from dher.offline.report import datasets_table, figure6, table7

    root = tmp_path / "datasets" / "point"
    root.mkdir(parents=True)
    shutil.copy(point_data, root / "point-medium.hdf5")
    with pytest.raises(FileNotFoundError, match="point-medium-replay.hdf5 is missing"):
        plan(tmp_path / "datasets", ["point"], ["medium-replay"], ["brac"], [0], {}, tmp_path / "runs")
    with pytest.raises(ValueError, match="unknown methods"):
        plan(tmp_path / "datasets", ["point"], ["medium"], ["cql"], [0], {}, tmp_path / "runs")
    small = {"steps": 10, "bc_steps": 5, "warm_start": 5, "eval_every": 5, "eval_episodes": 2, "final_episodes": 3,
             "torch_threads": 1}
    cfgs = plan(tmp_path / "datasets", ["point"], ["medium"], ["gc", "dh"], [0, 1], small, tmp_path / "runs")
    runs = execute(cfgs, run_one, jobs=1, log=lambda *_: None)
    assert len(runs) == 4
    text = table7(runs)
    finals = [json.loads((Path(r) / "final.json").read_text()) for r in runs if r.endswith(("-dh-s0", "-dh-s1"))]
    mean = np.mean([f["score_local_ref"] for f in finals])
    std = np.std([f["score_local_ref"] for f in finals])
    assert f"{mean:.1f} +- {std:.1f} (2)" in text and "built-in point env" in text and "NOT the D4RL" not in text
    assert "the paper's Table 7" not in text  # no row of the paper's for this task: no empty section
    # the DH runs' last m statistics, averaged over the two seeds
    last = [read_csv(Path(r) / "progress.csv")[-1] for r in runs if r.endswith(("-dh-s0", "-dh-s1"))]
    m_mean = np.mean([x["dh_m_mean"] for x in last])
    raised = np.mean([x["dh_raised"] for x in last])
    assert f"| point-medium | offline Decayed-HER | {m_mean:.3f} |" in text and f"| {raised:.2f} |" in text
    assert figure6(runs, "point", tmp_path / "fig6.png") and (tmp_path / "fig6.png").stat().st_size > 1000
    assert not figure6(runs, "hopper", tmp_path / "none.png") and not (tmp_path / "none.png").exists()
    assert "point-medium | 4000 | 200 |" in datasets_table(tmp_path / "datasets")
    # running the same plan again keeps the finished runs
    before = (Path(runs[0]) / "final.json").stat().st_mtime
    execute(cfgs[:1], run_one, jobs=1, log=lambda *_: None)
    assert (Path(runs[0]) / "final.json").stat().st_mtime == before
    # a longer budget resumes it, and its final score is the new last step's
    execute([{**cfgs[0], "steps": 15}], run_one, jobs=1, log=lambda *_: None)
    assert json.loads((Path(runs[0]) / "final.json").read_text())["step"] == 15
    # Table 7 never averages seeds of other settings (gc seed 0 now has 15 steps, seed 1 10) ...
    with pytest.raises(ValueError, match="are seeds of point-medium gc but differ in steps \\(15 and 10\\)"):
        table7(runs)
    dh = [r for r in runs if "-dh-" in r]
    assert "(2)" in table7(dh)
    # ... nor a final.json of another step than the budget's (a resume to more steps, cut off) ...
    cfg_path = Path(dh[1]) / "config.json"
    cfg_path.write_text(json.dumps({**json.loads(cfg_path.read_text()), "steps": 20}))
    with pytest.raises(ValueError, match="scores step 10, but .* is configured for 20 steps: it is no final score"):
        table7(dh)
    cfg_path.write_text(json.dumps({**json.loads(cfg_path.read_text()), "steps": 10}))
    # ... and a diverged run that kept an older final.json is counted once, as diverged
    (Path(dh[1]) / "diverged.json").write_text(json.dumps({"diverged": True, "what": "q is nan", "where": "step 9"}))
    one = json.loads((Path(dh[0]) / "final.json").read_text())["score_local_ref"]
    assert f"{one:.1f} +- 0.0 (1, 1 diverged)" in table7(dh)


def test_offline_cli_runs_resumes_and_reports_errors(point_data, tmp_path, capsys):
    from dher.cli import main
    from dher.compare.pool import parse_set

    run = tmp_path / "cli-run"
    args = ["offline", "--dataset", str(point_data), "--algo", "bc", "--steps", "10", "--eval-every", "5",
            "--eval-episodes", "1", "--final-episodes", "1", "--progress", "false", "--run-dir", str(run)]
    assert main(args) == 0
    assert json.loads((run / "final.json").read_text())["step"] == 10
    assert list((run / "tb").glob("events.out.tfevents.*"))
    assert main(["offline", "--resume", str(run), "--steps", "15"]) == 0
    assert json.loads((run / "final.json").read_text())["step"] == 15  # the step-10 score is replaced
    before = (run / "final.json").read_bytes()
    assert main(["offline", "--resume", str(run), "--steps", "15"]) == 0  # nothing to train: kept as it is
    assert (run / "final.json").read_bytes() == before
    (run / "final.json").unlink()  # killed between the last checkpoint and final.json: written on resume
    assert main(["offline", "--resume", str(run), "--steps", "15"]) == 0
    assert json.loads((run / "final.json").read_text())["step"] == 15
    assert main(["offline", "--dataset", str(tmp_path / "missing.hdf5"), "--run-dir", str(tmp_path / "x")]) == 2
    assert "missing.hdf5: no such file" in capsys.readouterr().err
    with pytest.raises(ValueError, match="no config field 'bogus'"):
        parse_set(["bogus=1"], OfflineConfig)


def test_offline_config_sections_and_an_earlier_checkpoint(point_data, tmp_path):
    """The learner section reaches the agent by pick (q_hidden, tau were not settable before); a
    checkpoint whose config has the former name dh_clip and '' / 0 for automatic still resumes."""
    import dataclasses

    import torch

    from dher.core import runio
    from dher.core.fields import sections_of
    from dher.offline.agents import OfflineAgentConfig
    from dher.offline.train import OfflineRunConfig

    assert sections_of(OfflineConfig) == [OfflineRunConfig, OfflineAgentConfig]
    cfg = _cfg(point_data, tmp_path, algo="bc", steps=4, eval_every=2, eval_episodes=1, final_episodes=1,
               pi_hidden=8, lr_bc=1e-3, correction="her")
    tr = OfflineTrainer(cfg)
    assert tr.agent.policy.net[0].out_features == 8 and tr.agent.opt.param_groups[0]["lr"] == 1e-3
    tr.train(log=lambda *_: None)
    tr.close()
    ckpt = tmp_path / "run" / runio.CHECKPOINT
    state = runio.safe_load(ckpt)
    old = dataclasses.asdict(cfg)
    old.pop("dh_c")
    old["dh_clip"] = 0.9
    old.update(env_id="", max_episode_steps=0, run_dir="")
    state["config"] = old
    torch.save(state, ckpt)
    (tmp_path / "run" / "config.json").write_text(json.dumps(old))  # as that version wrote it too
    back = OfflineTrainer.resume(tmp_path / "run", steps=6, progress=False)
    assert (back.cfg.dh_c, back.cfg.env_id, back.cfg.max_episode_steps, back.step) == (0.9, None, None, 4)
    back.close()


def test_offline_and_online_share_one_metric_vocabulary(tmp_path):
    """An offline log of an earlier version (q_loss, pi_loss, m_mean, ...) reads under today's
    names, the online ones; today's offline learners log those names."""
    path = tmp_path / "progress.csv"
    path.write_text("step,q_loss,pi_loss,m_mean,m_at_clip,m_below_1e-3\n10,1.5,-2.0,0.25,0.5,0.0\n")
    row = read_csv(path)[0]
    assert row == {"step": 10.0, "critic_loss": 1.5, "actor_loss": -2.0, "dh_m_mean": 0.25, "dh_m_at_clip": 0.5,
                   "dh_m_below_1e-3": 0.0}


def test_the_data_note_follows_the_datasets_metadata():
    """Table 7 and the datasets table say what the data is from its own metadata, never assume it."""
    from dher.offline.report import NOT_D4RL, provenance

    local = {"recipe": "D4RL (Fu et al. 2020) regenerated locally; NOT the D4RL files"}
    d4rl = {"algorithm": "SAC", "iteration": 1000000}  # what a D4RL file's metadata looks like: no dher recipe
    point = {"recipe": "built-in point env: random and noisy goal-directed actions"}
    assert provenance([local, local]) == NOT_D4RL
    assert "did not generate" in provenance([d4rl]) and "NOT the D4RL" not in provenance([d4rl])
    assert "point env" in provenance([point]) and "NOT the D4RL" not in provenance([point])
    mixed = provenance([local, d4rl, local])
    assert mixed.startswith("Data: MIXED (2 local, 1 other of 3")
    assert "no dataset metadata" in provenance([])


def test_the_datasets_table_counts_minari_folders_too(tmp_path):
    from dher.offline.datasets import load, write_minari
    from dher.offline.generate import point_dataset
    from dher.offline.report import datasets_table

    p = point_dataset(tmp_path / "d" / "point" / "point-medium.hdf5", episodes=20, seed=0)
    ds = load(p)
    write_minari(tmp_path / "d" / "point" / "point-expert", ds.trajectories, ds.metadata)
    text = datasets_table(tmp_path / "d")
    assert "| point-medium | 400 | 20 |" in text and "| point-expert | 400 | 20 |" in text


def test_the_datasets_table_counts_complete_episodes_as_generate_does(tmp_path):
    """A dataset whose last episode was cut off by the sample budget: the table counts the complete
    episodes and their mean return (what dher generate prints and records), and says one was cut."""
    from dher.offline.datasets import write_d4rl
    from dher.offline.report import datasets_table

    # two complete episodes (returns 3 and 5: a terminal, a timeout), then two steps cut off (return 100)
    obs = np.zeros((7, 2), np.float32)
    data = {"observations": obs, "next_observations": obs, "actions": np.zeros((7, 1), np.float32),
            "rewards": np.array([1, 2, 5, 0, 1, 50, 50], np.float32),
            "terminals": np.array([0, 1, 0, 0, 0, 0, 0], bool), "timeouts": np.array([0, 0, 0, 0, 1, 0, 0], bool)}
    write_d4rl(tmp_path / "d" / "toy" / "toy-medium.hdf5", data, {"policy": "hand-made"})
    row = next(ln for ln in datasets_table(tmp_path / "d").splitlines() if ln.startswith("| toy-medium |"))
    assert [c.strip() for c in row.split("|")[2:5]] == ["7", "2 (+1 cut off)", "4.5 +- 1.5"]  # returns 3 and 6
    # without next_observations a one-row tail is dropped by the loader, and so is the last step of the
    # episode its time limit ended (its next state is unknown), whose reward (1) stays in its return
    short = {k: v[:6] for k, v in data.items() if k != "next_observations"}
    write_d4rl(tmp_path / "e" / "toy" / "toy-medium.hdf5", short, {"policy": "hand-made"})
    with pytest.warns(UserWarning, match="the last step of 2 episode"):
        row = next(ln for ln in datasets_table(tmp_path / "e").splitlines() if ln.startswith("| toy-medium |"))
    assert [c.strip() for c in row.split("|")[2:5]] == ["4", "2", "4.5 +- 1.5"], row  # rows 0, 1 and 2, 3


def test_episodes_the_sample_budget_cut_are_told_apart_from_time_limit_ends(tmp_path):
    """dher generate marks a budget's cut as a timeout (medium-expert, two datasets end to end, needs
    the mark), so the datasets table counted a cut episode as complete: 1 episode and its return where
    generate said 0 and nan, and medium's cut episode inside medium-expert too.  The rows it cut are
    recorded (``budget_cut_rows``) and the table sets those episodes aside."""
    from dher.offline.datasets import write_d4rl
    from dher.offline.generate import budget_cuts
    from dher.offline.report import datasets_table

    # A: rows 0-1 (terminal, return 3); B: rows 2-4, cut by the budget at 4 (return 5); C: rows 5-6, its time
    # limit at 6 (return 100)
    obs = np.zeros((7, 2), np.float32)
    data = {"observations": obs, "next_observations": obs, "actions": np.zeros((7, 1), np.float32),
            "rewards": np.array([1, 2, 5, 0, 0, 50, 50], np.float32),
            "terminals": np.array([0, 1, 0, 0, 0, 0, 0], bool), "timeouts": np.array([0, 0, 0, 0, 1, 0, 1], bool)}
    write_d4rl(tmp_path / "d" / "toy" / "toy-medium-expert.hdf5", data, {"policy": "hand-made", "budget_cut_rows": [4]})
    row = next(ln for ln in datasets_table(tmp_path / "d").splitlines() if ln.startswith("| toy-medium-expert |"))
    assert [c.strip() for c in row.split("|")[2:5]] == ["7", "2 (+1 cut off)", "51.5 +- 48.5"], row  # A and C
    # collect's data: the env ended 1 episode (a terminal), its budget cut the second at the last row
    assert budget_cuts({"rewards": np.zeros(5), "terminals": np.array([0, 1, 0, 0, 0], bool),
                        "timeouts": np.array([0, 0, 0, 0, 1], bool)}, [3.0]) == [4]
    assert budget_cuts({"rewards": np.zeros(5), "terminals": np.array([0, 1, 0, 0, 0], bool),
                        "timeouts": np.array([0, 0, 0, 0, 1], bool)}, [3.0, 1.0]) == []  # the env's own end


def test_the_datasets_table_names_the_point_datasets_behaviour(tmp_path):
    """Both point datasets say what behaviour recorded them (the column was empty for them); a
    dataset whose metadata names no policy shows '-'."""
    import h5py

    from dher.offline.generate import point_dataset, point_goal_dataset
    from dher.offline.report import datasets_table

    p = point_dataset(tmp_path / "d" / "point" / "point-medium.hdf5", episodes=20, expert_share=0.25, noise=0.5)
    point_goal_dataset(tmp_path / "d" / "point" / "point-goals", episodes=20, expert_share=0.25, noise=0.5)
    rows = {ln.split("|")[1].strip(): ln.split("|")[7].strip() for ln in datasets_table(tmp_path / "d").splitlines()
            if ln.startswith("| point-")}
    said = "uniform random; in 25% of episodes goal-directed (5 x the goal offset) + N(0, 0.5^2) noise"
    assert rows == {"point-medium": said, "point-goals": said}
    with h5py.File(p, "a") as f:
        del f["metadata"].attrs["policy"]
    assert "| - |" in next(ln for ln in datasets_table(tmp_path / "d").splitlines() if ln.startswith("| point-medium"))


def test_a_dataset_off_the_envs_action_scale_is_refused_and_n_by_1_rewards_train(point_data, tmp_path):
    """Actions 10x outside the env's box are refused before training, naming the dimension and the
    box (the policy can only act inside it; a likelihood clamps them to its edge); rewards and
    terminals stored (N, 1) train as (N,) (they used to fail in the first update)."""
    import shutil

    import h5py

    scaled, column = tmp_path / "scaled.hdf5", tmp_path / "column.hdf5"
    for p in (scaled, column):
        shutil.copy(point_data, p)
    with h5py.File(scaled, "a") as f:
        a = f["actions"][()]
        del f["actions"]
        f.create_dataset("actions", data=10.0 * a)
    with pytest.raises(ValueError, match=r"scaled\.hdf5: actions of dimension 0 span \[-\d+(\.\d+)?, \d+(\.\d+)?\], "
                                         r"outside dher/PointGoal-v0's action space \[-1, 1\]"):
        OfflineTrainer(_cfg(scaled, tmp_path, algo="bc"))
    with h5py.File(column, "a") as f:
        for key in ("rewards", "terminals"):
            v = f[key][()]
            del f[key]
            f.create_dataset(key, data=v[:, None])
    tr = OfflineTrainer(_cfg(column, tmp_path, algo="bcq", steps=4, warm_start=2, eval_every=4, eval_episodes=1,
                             final_episodes=1))
    tr.train(log=lambda *_: None)
    assert tr.step == 4 and np.isfinite(tr.history[-1]["return_mean"])


def test_a_reference_without_a_finite_expert_return_scores_nothing_and_the_report_says_so(point_data, tmp_path):
    """A tiny generated dataset whose expert rollouts hold no complete episode measures its local
    expert return as NaN: no local score is made from it, and Table 7 shows '-' (it used to crash
    after every run had trained, blaming a missing D4RL reference)."""
    import shutil

    import h5py

    from dher.offline.report import table7

    data = tmp_path / "point-noexpert.hdf5"
    shutil.copy(point_data, data)
    with h5py.File(data, "a") as f:
        f["metadata"].attrs["local_random_return"] = -20.0
        f["metadata"].attrs["local_expert_return"] = float("nan")
    tr = OfflineTrainer(_cfg(data, tmp_path, algo="bc", steps=2, eval_every=2, eval_episodes=1, final_episodes=1))
    assert tr.references()["local"] is None
    tr.train(log=lambda *_: None)
    final = json.loads((tmp_path / "run" / "final.json").read_text())
    assert "score_local_ref" not in final and final["references"]["local"] is None
    text = table7([str(tmp_path / "run")])
    assert "| point-noexpert | - | - |" in text  # the data and the run: no local score


def test_a_run_evaluated_at_another_time_limit_than_its_references_gets_no_score(tmp_path, capsys):
    """The point dataset's local references were measured at the env's 20 steps: a run evaluated
    with --max-episode-steps 2 collects 2-step returns (a small penalty, no success) and would score
    above the expert; it gets no normalised score, says why, and Table 7 shows '-'.  At 20 steps,
    the same limit as the references', it is scored."""
    from dher.offline.report import table7

    data = point_dataset(tmp_path / "point.hdf5", episodes=20, seed=0)

    def run(name, limit):
        tr = OfflineTrainer(OfflineConfig(dataset=str(data), algo="bc", steps=2, eval_every=2, eval_episodes=1,
                                          final_episodes=2, pi_hidden=8, run_dir=str(tmp_path / name), progress=False,
                                          tensorboard=False, torch_threads=1, max_episode_steps=limit))
        tr.train(log=lambda *_: None)
        tr.close()
        return json.loads((tmp_path / name / "final.json").read_text())

    short = run("point-mixed-bc-s0", 2)
    assert "score_local_ref" not in short and "not the 20 steps the reference returns" in short["references"]["unscored"]
    assert "--max-episode-steps 2 is not the 20 steps" in capsys.readouterr().err
    local = table7([tmp_path / "point-mixed-bc-s0"]).split("locally measured")[1].split("###")[0]
    assert [ln for ln in local.splitlines() if ln.startswith("| point")] == ["| point-- | - | - |"]  # no score
    same = run("same", 20)
    assert "score_local_ref" in same and "unscored" not in same["references"]


def test_a_dataset_given_by_a_relative_path_is_found_from_any_folder(tmp_path, monkeypatch):
    """A run started with ``--dataset d/point.hdf5`` records the file's absolute path, so resuming or
    evaluating it from another folder reads the same file (it failed with 'no such file'); a comparison
    planned with the relative spelling is the same setting as the recorded one."""
    import dher
    from dher.compare.pool import config_mismatch

    monkeypatch.chdir(tmp_path)
    point_dataset(Path("d") / "point.hdf5", episodes=20, seed=0)
    r = dher.learn_offline("d/point.hdf5", algo="bc", steps=2, eval_every=2, eval_episodes=1, final_episodes=1,
                           pi_hidden=8, torch_threads=1, progress=False, run_dir="run")
    stored = json.loads((tmp_path / "run" / "config.json").read_text())["dataset"]
    assert stored == str(tmp_path / "d" / "point.hdf5")
    assert config_mismatch({"dataset": "d/point.hdf5", "alpha": 1.0}, {"dataset": stored, "alpha": 1.0}, ()) is None
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert dher.evaluate(tmp_path / "run", episodes=1)["episodes"] == 1
    assert dher.resume_offline(tmp_path / "run", steps=4, progress=False).history[-1]["step"] == 4
    assert Path(r.run_dir) == Path("run")  # the run folder stays as it was named


def test_the_point_goal_minari_folder_carries_the_same_references_as_the_d4rl_file(tmp_path):
    """Both layouts of the point dataset record the locally measured random and expert returns (the
    Minari folder had none, so its runs had no normalised score): the same numbers, from the same
    rollouts of the same env."""
    from dher.offline.datasets import load
    from dher.offline.generate import point_goal_dataset

    flat = load(point_dataset(tmp_path / "p.hdf5", episodes=5, seed=3)).metadata
    goals = load(point_goal_dataset(tmp_path / "p-goals", episodes=5, seed=3)).metadata
    for key in ("local_random_return", "local_expert_return"):
        assert math.isfinite(goals[key]) and goals[key] == pytest.approx(flat[key])
    assert goals["local_random_return"] < goals["local_expert_return"]


def test_table7_says_when_the_methods_of_a_task_differ_in_budget(tmp_path):
    """Methods side by side in one row of Table 7 at other budgets (steps, batch size, final
    episodes): the table says so under the row's task, naming each method's value; at one budget,
    nothing is said; a run without its config has no budget to compare."""
    from dher.offline.report import table7

    final = {"episodes": 2, "references": {"local": [0.0, 100.0], "d4rl": [-20.272305, 3234.3]},
             "behaviour_return_mean": 50.0, "return_mean": 40.0, "score_local_ref": 40.0, "score_d4rl_ref": 1.85}

    def run(name, **cfg):
        r = tmp_path / "runs" / name
        r.mkdir(parents=True)
        (r / "final.json").write_text(json.dumps({**final, "step": cfg.get("steps", 100)}))
        if cfg:
            (r / "config.json").write_text(json.dumps({"dataset": "d/hopper-medium.hdf5", "seed": 0, "batch_size": 256,
                                                       "final_episodes": 2, **cfg}))
        return r

    bcq = run("bcq", algo="bcq", steps=100)
    brac = run("brac", algo="brac", steps=200)
    assert ("**Not one budget** on hopper-medium: its methods differ in steps (BCQ: 100, BRAC-v: 200); the row "
            "compares budgets as well as methods.") in table7([bcq, brac])
    bear = run("bear", algo="bear", steps=100, batch_size=64)
    assert "its methods differ in batch_size (BCQ: 256, BEAR: 64)" in table7([bcq, bear])
    same = run("bear2", algo="bear", steps=100)
    assert "Not one budget" not in table7([bcq, same])
    bare = run("hopper-medium-bc-s0")
    assert "Not one budget" not in table7([bcq, bare])


def test_a_missing_subset_or_a_folder_of_datasets_names_what_is_there(tmp_path):
    """offline-compare on an env folder that holds other subsets names them and the --subsets that
    takes them (it sent the user to a script that makes none of them); a folder of D4RL files given
    as one dataset names its files (it asked for a Minari metadata.json)."""
    from dher.compare.offline import plan
    from dher.offline.datasets import DatasetError, load

    point_dataset(tmp_path / "d" / "point" / "point-mixed.hdf5", episodes=20, seed=0)
    with pytest.raises(FileNotFoundError, match="point holds the subsets mixed: pass --subsets mixed$"):
        plan(tmp_path / "d", ["point"], ["medium"], ["bc"], [0], {}, tmp_path / "runs")
    with pytest.raises(FileNotFoundError, match=r"generate it with dher generate --env hopper --out-dir .*/d \("):
        plan(tmp_path / "d", ["hopper"], ["medium"], ["bc"], [0], {}, tmp_path / "runs")
    with pytest.raises(DatasetError, match=r"point is a folder of datasets, not one: it holds point-mixed.hdf5; pass"):
        load(tmp_path / "d" / "point")


def test_an_action_space_the_offline_learners_cannot_act_in_is_refused():
    """The offline learners act in [-h, h] on every dimension: a box [0, 1] x [-3, 3] trained without a
    word (its second action stuck below 1), and a discrete space raised an IndexError."""
    import gymnasium as gym

    from dher.offline.train import refuse_unsupported_actions

    refuse_unsupported_actions(gym.spaces.Box(-2.0, 2.0, (3,)), "ok-v0")  # one h for all: taken
    with pytest.raises(ValueError, match=r"^asym-v0's action box is \[0, -3\] to \[1, 3\]; dher's offline learners "
                                         r"act in \[-h, h\] on every dimension .*RescaleAction\(env, -1, 1\)"):
        refuse_unsupported_actions(gym.spaces.Box(np.array([0.0, -3.0]), np.array([1.0, 3.0])), "asym-v0")
    with pytest.raises(ValueError, match=r"box is \[-1, -2\] to \[1, 2\]"):  # symmetric, two scales
        refuse_unsupported_actions(gym.spaces.Box(np.array([-1.0, -2.0]), np.array([1.0, 2.0])), "two-v0")
    with pytest.raises(ValueError, match=r"^cart-v0 has Discrete actions; dher's offline learners take a flat "
                                         r"continuous \(Box\) action space only$"):
        refuse_unsupported_actions(gym.spaces.Discrete(2), "cart-v0")


def test_observations_at_a_huge_scale_are_normalised_not_zeroed():
    """Observations near 1e30 made the float32 std inf, so every normalised input was 0 and a run
    trained on nothing without a word; their moments are summed in float64 now, and ordinary data
    keep the float32 moments they always had."""
    from dher.offline.replay import _moments

    x = np.array([[1.0, 2.0], [3.0, 6.0]], np.float32)
    mean, std = _moments(x, "observations")
    np.testing.assert_array_equal(mean, [2.0, 4.0])
    np.testing.assert_array_equal(std, np.float32([1.0, 2.0]) + np.float32(1e-3))  # hand-computed: |x - mean|
    mean, std = _moments(x * np.float32(1e30), "observations")
    np.testing.assert_allclose(mean, [2e30, 4e30], rtol=1e-6)
    np.testing.assert_allclose(std, [1e30, 2e30], rtol=1e-6)
    assert np.all(np.isfinite((x * np.float32(1e30) - mean) / std))


def test_an_evaluation_repeats_itself_and_takes_nothing_from_training(tmp_path):
    """BCQ and BEAR sample candidate actions when they act, from torch's generator: one policy
    evaluated twice gave two results (a hopper BEAR policy scored 104 at its last evaluation and 1015
    in final.json), and each evaluation's draws moved training's generator, so how often a run
    evaluated changed what it learnt.  An evaluation seeds its own fork of the generator now."""
    from dher.offline.train import OfflineConfig, OfflineTrainer

    data = point_dataset(tmp_path / "p.hdf5", episodes=30, seed=0)

    def run(name, eval_every):
        t = OfflineTrainer(OfflineConfig(dataset=str(data), algo="bear", steps=20, bc_steps=10, warm_start=5,
                                         eval_every=eval_every, eval_episodes=1, final_episodes=2, vae_hidden=32,
                                         torch_threads=1, progress=False, tensorboard=False,
                                         run_dir=str(tmp_path / name)))
        t.train(log=lambda *_: None)
        return t

    a, b = run("a", 10), run("b", 20)  # a evaluates at step 10 too, b only at its end
    weights = [[p.detach().clone() for p in t.agent.policy.parameters()] for t in (a, b)]
    assert all(torch.equal(x, y) for x, y in zip(*weights))
    torch.manual_seed(123)
    first = a.evaluate(3)
    after = torch.rand(1)
    torch.manual_seed(123)
    assert a.evaluate(3) == first and torch.equal(torch.rand(1), after)  # the same, and the generator untouched


def test_each_offline_learner_names_the_fields_it_reads_and_others_are_said_to_do_nothing(tmp_path):
    """``learn_offline(algo="bc", alpha=5.0)``, ``bcq_phi`` with BRAC and ``dh_c`` with plain hindsight ran
    without a word (the online side warns).  Each learner names the learner fields it reads (``reads``,
    checked here against its code, BRAC's behaviour clone included), and a field the run never
    reads is said to do nothing, from Python and from the command line."""
    import dataclasses
    import inspect
    import re
    import subprocess
    import sys
    import warnings

    import dher
    from dher.offline import agents
    from dher.offline.agents import REGISTRY, OfflineAgentConfig
    from dher.offline.train import OfflineConfig

    fields = {f.name for f in dataclasses.fields(OfflineAgentConfig)}
    for name, cls in REGISTRY.items():
        code = "".join(inspect.getsource(c) for c in cls.__mro__ if c.__module__ == agents.__name__)
        if cls.clones_first:
            code += inspect.getsource(agents.BehaviourClone)
        read = set(re.findall(r"cfg\.(\w+)", code)) & fields
        assert read - {"dh_value_penalty"} == set(cls.reads), (name, sorted(read ^ set(cls.reads)))
    cfg = OfflineConfig(dataset="x.hdf5", algo="bc")
    assert cfg.idle_fields(["alpha", "lr_bc", "steps", "relabel_p", "dh_c"]) == [
        "alpha does nothing in this run: it is read by algo brac only (this run: algo bc)",
        "relabel_p does nothing in this run: it is read by goal-conditioned runs only (this run: goal_conditioned false)",
        "dh_c does nothing in this run: it is read by correction decayed only (this run: correction her)"]
    assert OfflineConfig(dataset="x", algo="brac").idle_fields(["bcq_phi", "n_q"]) == [
        "bcq_phi does nothing in this run: it is read by algo bcq only (this run: algo brac)"]
    data = point_dataset(tmp_path / "p.hdf5", episodes=10, seed=0)
    tiny = dict(steps=4, eval_every=4, eval_episodes=1, final_episodes=1, bc_steps=2, warm_start=1, torch_threads=1,
                log=None)
    with pytest.warns(UserWarning, match=r"^learn_offline: bcq_phi does nothing in this run: it is read by algo bcq "
                                         r"only \(this run: algo brac\)$"):
        dher.learn_offline(str(data), "brac", run_dir=tmp_path / "r", bcq_phi=0.1, **tiny)
    with warnings.catch_warnings():  # the fields the run reads: no word
        warnings.filterwarnings("error", message=".*does nothing")
        dher.learn_offline(str(data), "brac", run_dir=tmp_path / "q", alpha=0.2, **tiny)
    out = subprocess.run([sys.executable, "-m", "dher", "offline", "--dataset", str(data), "--algo", "bc", "--steps",
                          "4", "--eval-every", "4", "--eval-episodes", "1", "--final-episodes", "1", "--alpha", "2",
                          "--progress", "false", "--run-dir", str(tmp_path / "c")], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert "dher: warning: --alpha does nothing in this run: it is read by algo brac only (this run: --algo bc)" in out.stderr


def test_a_stand_in_last_state_is_never_a_goal():
    """A terminal step of a D4RL file without next_observations keeps its own state as the next one:
    as a hindsight goal (the only one its last step can take) it was a success by construction.  Its
    last step is no hindsight row now, and the goal pool leaves that state out."""
    from dher.offline.replay import OfflineReplay

    obs = np.arange(8, dtype=np.float32).reshape(4, 2)  # 3 steps, the last state a stand-in
    stand_in = Trajectory(np.concatenate([obs[:3], obs[2:3]]), np.zeros((3, 1), np.float32), np.ones(3, np.float32),
                          np.array([0, 0, 1], bool), np.zeros(3, bool), last_known=False)
    known = Trajectory(obs + 10, np.zeros((3, 1), np.float32), np.zeros(3, np.float32), np.zeros(3, bool),
                       np.array([0, 0, 1], bool))
    replay = OfflineReplay([stand_in, known], goal_conditioned=True, relabel_p=1.0, window=3, goal_top_frac=1.0)
    assert len(replay.goal_pool) == 3 + 4  # the stand-in's 3 real states and the other's 4
    hind, seg = replay._hindsight(np.array([2, 2, 2, 5, 5, 0]), np.random.default_rng(0))
    assert hind.tolist() == [False, False, False, True, True, True]  # step 2 of the stand-in: no goal to take
    assert seg.tolist()[:3] == [0, 0, 0] and all(1 <= x <= 2 for x in seg.tolist()[5:])  # step 0: L in 1..2


def test_a_run_trained_on_the_earlier_reading_of_a_file_is_told_so(tmp_path):
    """A D4RL file without next_observations is read otherwise since 2026-12-24 (no next state from
    another episode), so a run trained before has another fingerprint of the same file: it was told
    "restore that file", though the file is unchanged.  It is told what changed."""
    import h5py

    import dher
    from dher.core import runio
    from dher.offline.datasets import legacy_fingerprint

    src = point_dataset(tmp_path / "p.hdf5", episodes=6, seed=0)
    with h5py.File(src, "a") as f:
        del f["next_observations"]
    run = dher.learn_offline(str(src), "bc", run_dir=tmp_path / "r", steps=4, eval_every=4, eval_episodes=1,
                             final_episodes=1, torch_threads=1, log=None).run_dir
    ckpt = run / runio.CHECKPOINT
    state = torch.load(ckpt, weights_only=False)
    state["dataset"] = legacy_fingerprint(src)  # as a run trained before the change recorded it
    torch.save(state, ckpt)
    with pytest.raises(runio.RunDirError, match=r"is the file .* was trained on, but dher reads it otherwise since "
                                                r"2026-12-24: it has no 'next_observations'"):
        dher.evaluate(run, episodes=1)
