"""BRAC's sampled KL against the closed form for two Gaussians."""

import math

import pytest
import torch
from torch.distributions import Independent, Normal

from dher.offline.divergence import sampled_kl


def test_sampled_kl_matches_closed_form():
    torch.manual_seed(0)
    n = 50_000
    # KL(N(0, 1) || N(1, 2^2)) per dimension = log 2 + (1 + 1) / 8 - 1/2 = 0.44315; 2 dimensions
    pi = Independent(Normal(torch.zeros(n, 2), torch.ones(n, 2)), 1)
    b = Independent(Normal(torch.ones(n, 2), 2 * torch.ones(n, 2)), 1)
    est = sampled_kl(pi, b, n_samples=4)
    assert est.shape == (n,)
    expected = 2 * (math.log(2.0) + 2.0 / 8.0 - 0.5)
    assert est.mean().item() == pytest.approx(expected, abs=0.01)
    assert torch.distributions.kl_divergence(pi, b).mean().item() == pytest.approx(expected, rel=1e-6)


def test_sampled_kl_is_zero_for_equal_distributions_and_has_gradients():
    mu = torch.zeros(8, 3, requires_grad=True)
    pi = Independent(Normal(mu, torch.ones(8, 3)), 1)
    same = Independent(Normal(torch.zeros(8, 3), torch.ones(8, 3)), 1)
    est = sampled_kl(pi, same)
    assert torch.allclose(est, torch.zeros(8), atol=1e-6)
    far = Independent(Normal(torch.full((8, 3), 3.0), torch.ones(8, 3)), 1)
    sampled_kl(pi, far).sum().backward()
    assert mu.grad is not None and torch.all(mu.grad < 0)  # moving toward the behaviour lowers KL
    with pytest.raises(ValueError):
        sampled_kl(pi, same, n_samples=0)
