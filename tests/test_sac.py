"""SAC (the D4RL recipe's behaviour learner): log-density, target by hand, a toy learning check."""

import numpy as np
import pytest
import torch
from torch.distributions import AffineTransform, Normal, TanhTransform, TransformedDistribution

from dher.offline.sac import SAC, SACConfig, TanhGaussianActor


def test_tanh_gaussian_log_prob_matches_torch():
    torch.manual_seed(0)
    actor = TanhGaussianActor(3, 2, max_u=2.0, hidden=16)
    obs = torch.randn(64, 3)
    a, logp = actor(obs)
    mu, log_std = actor.net(obs).chunk(2, -1)
    dist = TransformedDistribution(Normal(mu, log_std.clamp(-20, 2).exp()),
                                   [TanhTransform(cache_size=1), AffineTransform(0.0, 2.0)])
    ref = dist.log_prob(a.clamp(-2 + 1e-5, 2 - 1e-5)).sum(-1)
    np.testing.assert_allclose(logp.detach().numpy(), ref.detach().numpy(), rtol=1e-3, atol=1e-3)
    assert a.abs().max() <= 2.0


def test_target_by_hand():
    sac = SAC(3, 2, max_u=1.0, cfg=SACConfig(hidden=16, gamma=0.9, init_alpha=0.5))
    with torch.no_grad():
        for net, c in ((sac.q1_t, -3.0), (sac.q2_t, -5.0)):
            net[-1].weight.zero_()
            net[-1].bias.fill_(c)
    sac.actor = lambda obs: (torch.zeros(len(obs), 2), torch.full((len(obs),), -1.5))  # noqa: E731
    y = sac.target(torch.tensor([-1.0, 2.0]), torch.tensor([1.0, 0.0]), torch.zeros(2, 3))
    # min(-3, -5) - 0.5 * (-1.5) = -4.25; row 0: -1 + 0.9 * -4.25; row 1 terminal: 2
    np.testing.assert_allclose(y.numpy(), [-1.0 + 0.9 * -4.25, 2.0], rtol=1e-6)


def test_sac_learns_a_one_step_task():
    """Reward -(a - 0.5)^2, every step terminal: the mean action must move to 0.5."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    sac = SAC(1, 1, max_u=1.0, cfg=SACConfig(hidden=32, lr=3e-3, init_alpha=0.01))
    obs = np.zeros((256, 1), np.float32)
    for _ in range(600):
        act = rng.uniform(-1, 1, (256, 1)).astype(np.float32)
        sac.update(obs, act, -((act[:, 0] - 0.5) ** 2), obs, np.ones(256))
    assert sac.act(obs[:1], deterministic=True)[0, 0] == pytest.approx(0.5, abs=0.1)


def test_state_roundtrip():
    a = SAC(3, 2, 1.0, SACConfig(hidden=16))
    b = SAC(3, 2, 1.0, SACConfig(hidden=16))
    b.load_state_dict(a.state_dict())
    x = np.random.default_rng(0).normal(size=(4, 3)).astype(np.float32)
    np.testing.assert_array_equal(a.act(x, True), b.act(x, True))
