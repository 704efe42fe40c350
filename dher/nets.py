"""Network parts shared by every learner, online and offline: the ReLU MLP (with its bf16
variant) and Polyak averaging of target networks."""

from __future__ import annotations

from typing import Iterable

import torch
from torch import nn
from torch.nn import functional as F

#: Network arithmetic choices (MLP's ``bf16``: hidden layers in bfloat16, fp32 master weights).
PRECISIONS = ("fp32", "bf16")


def mlp(inp: int, out: int, hidden: int, layers: int) -> nn.Sequential:
    """``layers`` hidden ReLU layers of width ``hidden``, then a linear output layer."""
    mods: list[nn.Module] = []
    d = inp
    for _ in range(layers):
        mods += [nn.Linear(d, hidden), nn.ReLU()]
        d = hidden
    mods.append(nn.Linear(d, out))
    return nn.Sequential(*mods)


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
            return self.net(x)
        *hidden, last = self.net
        h = x.to(torch.bfloat16)
        for m in hidden:
            if isinstance(m, nn.Linear):
                h = F.linear(h, m.weight.to(torch.bfloat16), m.bias.to(torch.bfloat16))
            else:
                h = m(h)
        return last(h.float())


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
