"""Sampled divergences for behaviour-regularised offline RL (BRAC, Wu et al. 2019, section 3:
``D(pi, pi_b)`` estimated from a few actions drawn from pi per state; BRAC uses 4)."""

from __future__ import annotations

import torch
from torch.distributions import Distribution


def sampled_kl(pi: Distribution, behaviour: Distribution, n_samples: int = 4) -> torch.Tensor:
    """Per-state estimate of ``KL(pi || behaviour) = E_{a ~ pi}[log pi(a) - log behaviour(a)]``.

    Both distributions are batched over states with event shape [A] (e.g. ``Independent(Normal)``);
    the actions are reparameterised samples, so the estimate carries gradients to pi.
    Returns a tensor of shape [batch].
    """
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    a = pi.rsample((n_samples,))
    return (pi.log_prob(a) - behaviour.log_prob(a)).mean(0)
