"""Network parts shared by every learner, online and offline: the ReLU MLP (with its bf16
variant), the tanh-squashed Gaussian policy and Polyak averaging of target networks."""

from __future__ import annotations

from typing import Iterable

import math

import torch
from torch import nn
from torch.distributions import AffineTransform, Independent, Normal, TanhTransform, TransformedDistribution
from torch.nn import functional as F

#: Network arithmetic choices (MLP's ``bf16``: hidden layers in bfloat16, fp32 master weights).
PRECISIONS = ("fp32", "bf16")
#: Set to ``emulated`` to run bf16 on a CPU without native bfloat16 anyway (slower than fp32).
BF16_ENV = "DHER_BF16"
#: CPU flags (Linux /proc/cpuinfo) of native bfloat16 arithmetic.
BF16_FLAGS = ("avx512_bf16", "amx_bf16")


def cpu_flags() -> set[str]:
    """The CPU's feature flags (Linux), or an empty set where they cannot be read."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def bf16_native() -> bool:
    """Whether this CPU computes bfloat16 natively (AVX512-BF16 or AMX-BF16); elsewhere torch
    emulates it, several times slower than fp32.  Without readable flags (not Linux), oneDNN's
    own check decides."""
    flags = cpu_flags()
    if flags:
        return any(f in flags for f in BF16_FLAGS)
    check = getattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", None)
    return bool(check()) if check is not None else False


def require_bf16(flag: str) -> None:
    """Refuse ``flag bf16`` on a CPU without native bfloat16 (it would be a silent slowdown), unless
    ``DHER_BF16=emulated``, which runs it with a warning that names the cost."""
    import os
    import warnings

    if bf16_native():
        return
    if os.environ.get(BF16_ENV) == "emulated":
        warnings.warn(f"{flag} bf16 on a CPU without native bfloat16 ({' / '.join(BF16_FLAGS)}): torch emulates "
                      "it, slower than fp32 (DHER_BF16=emulated)", RuntimeWarning, stacklevel=2)
        return
    raise ValueError(f"{flag} bf16 needs a CPU with native bfloat16 ({' or '.join(BF16_FLAGS)}); this one has "
                     f"neither, so bf16 would be emulated and slower than fp32: use {flag} fp32 (or set "
                     f"{BF16_ENV}=emulated to run it anyway)")


def mlp(inp: int, out: int, hidden: int, layers: int) -> nn.Sequential:
    """``layers`` hidden ReLU layers of width ``hidden``, then a linear output layer."""
    mods: list[nn.Module] = []
    d = inp
    for _ in range(layers):
        mods += [nn.Linear(d, hidden), nn.ReLU()]
        d = hidden
    mods.append(nn.Linear(d, out))
    return nn.Sequential(*mods)


#: Initial weights of the learners' networks: ``torch``, PyTorch's default for a linear layer
#: (weights and biases uniform in +-1/sqrt(fan_in)); ``glorot``, the reference HER's TensorFlow
#: layers (Glorot-uniform weights, +-sqrt(6 / (fan_in + fan_out)), and zero biases).
NET_INITS = ("torch", "glorot")


def initialise(net: nn.Module, init: str) -> nn.Module:
    """Re-initialise every linear layer of ``net`` by ``init`` (one of :data:`NET_INITS`; ``torch``
    keeps what the layers were built with)."""
    if init not in NET_INITS:
        raise ValueError(f"--net-init must be one of {', '.join(NET_INITS)}, got {init!r}")
    if init == "glorot":
        for m in net.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
    return net


#: Rows per block of :meth:`MLP._infer` (1024 rows of a 256-wide layer: 1 MiB of activations).
INFER_ROWS = 1024


class MLP(nn.Module):
    """ReLU MLP.  With ``bf16`` the hidden layers run in bfloat16 (weights cast from the fp32
    master copy at each call, so the optimiser still updates fp32 weights) and the output layer
    runs in fp32, so Q values keep fp32 resolution.  On CPUs with AMX / AVX512-BF16 this makes
    a 256-wide layer 2-7x cheaper; elsewhere it may be slower.
    """

    def __init__(self, inp: int, out: int, hidden: int, layers: int, bf16: bool = False):
        super().__init__()
        self.net = mlp(inp, out, hidden, layers)
        self.bf16 = bf16

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.bf16:
            if torch.is_grad_enabled() or x.dim() != 2:
                return self.net(x)
            return self._infer(x)
        *hidden, last = self.net
        h = x.to(torch.bfloat16)
        for m in hidden:
            if isinstance(m, nn.Linear):
                h = F.linear(h, m.weight.to(torch.bfloat16), m.bias.to(torch.bfloat16))
            else:
                h = m(h)
        return last(h.float())

    def _infer(self, x: torch.Tensor) -> torch.Tensor:
        """The fp32 pass without autograd, :data:`INFER_ROWS` rows at a time with the ReLUs in
        place: the same products as ``self.net(x)`` row by row, but each block's activations stay
        in cache.  On the segment passes of BHER and Decayed-HER (tens of thousands of rows) this
        is 2-3x cheaper on a 2-core AVX2 machine (``benchmarks/bench_segment_pass.py``)."""
        *hidden, last = self.net
        out = []
        for block in x.split(INFER_ROWS):
            h = block
            for m in hidden:
                if isinstance(m, nn.Linear):
                    h = torch.addmm(m.bias, h, m.weight.t())
                else:  # in place only on this pass's own activations, never on the input
                    h = h.relu_() if isinstance(m, nn.ReLU) and h is not block else m(h)
            out.append(torch.addmm(last.bias, h, last.weight.t()))
        return out[0] if len(out) == 1 else torch.cat(out)


#: Dataset actions on the bound (|a| = max_u) have no finite tanh-Gaussian density; ``log_prob``
#: pulls them inside by this fraction of max_u first.
ACTION_EPS = 1e-4


class TanhGaussian(nn.Module):
    """``pi(a | x) = max_u * tanh(N(mu(x), sigma(x)^2))``, a diagonal Gaussian whose
    ``log sigma`` is clamped to ``[log_std_min, log_std_max]``: the offline learners' policy
    (bounds -5, 2) and SAC's actor (-20, 2).  Two ways to use it, one network:

    - ``forward(x, deterministic)``: a reparameterised action and its log-density by the tanh
      change of variables (SAC);
    - ``dist(x)`` (a ``torch.distributions`` object, so that sampled divergences and likelihood
      ratios share one code path), ``log_prob(x, a)`` of given actions and ``mean_action(x)``.
    """

    def __init__(self, inp: int, act_dim: int, max_u: float, hidden: int = 200, layers: int = 2,
                 log_std_min: float = -5.0, log_std_max: float = 2.0):
        super().__init__()
        self.net = mlp(inp, 2 * act_dim, hidden, layers)
        self.max_u = float(max_u)
        self.log_std_min, self.log_std_max = log_std_min, log_std_max

    def _mu_std(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, log_std = self.net(x).chunk(2, dim=-1)
        return mu, log_std.clamp(self.log_std_min, self.log_std_max).exp()

    def forward(self, x: torch.Tensor, deterministic: bool = False):
        """Actions in [-max_u, max_u] and their log-density (tanh change of variables)."""
        mu, std = self._mu_std(x)
        u = mu if deterministic else mu + std * torch.randn_like(mu)
        logp = (-0.5 * ((u - mu) / std).pow(2) - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1)
        logp = logp - (2 * (math.log(2.0) - u - F.softplus(-2 * u))).sum(-1)  # log(1 - tanh(u)^2)
        return self.max_u * torch.tanh(u), logp - math.log(self.max_u) * u.shape[-1]

    def dist(self, x: torch.Tensor) -> TransformedDistribution:
        mu, std = self._mu_std(x)
        base = Independent(Normal(mu, std, validate_args=False), 1, validate_args=False)
        return TransformedDistribution(base, [TanhTransform(cache_size=1), AffineTransform(0.0, self.max_u, cache_size=1)],
                                       validate_args=False)

    def mean_action(self, x: torch.Tensor) -> torch.Tensor:
        mu, _ = self.net(x).chunk(2, dim=-1)
        return self.max_u * torch.tanh(mu)

    def log_prob(self, x: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Log-density of given (dataset) actions, clamped inside the open action box."""
        lim = self.max_u * (1.0 - ACTION_EPS)
        return self.dist(x).log_prob(act.clamp(-lim, lim))


@torch.no_grad()
def polyak_update(pairs: Iterable[tuple[nn.Module, nn.Module]], keep: float, mix: float) -> None:
    """``theta' <- keep * theta' + mix * theta`` for every (net, target) pair, in place.

    The two factors are passed separately (``keep = polyak, mix = 1 - polyak`` for the HER
    frame, ``keep = 1 - tau, mix = tau`` for the offline learners) so that each caller's
    arithmetic is exactly what it was.
    """
    for net, tgt in pairs:
        for w, wt in zip(net.parameters(), tgt.parameters()):
            wt.mul_(keep).add_(w, alpha=mix)
