"""bf16 mixed precision (``--precision bf16``): fp32 master weights, hidden layers in bfloat16,
fp32 output layer, targets and losses.  On fixed batches its gradients and its first update
must match fp32 within the stated tolerances; a CPU without native bfloat16 is refused by name
(or, with DHER_BF16=emulated, warned about), never silently slowed down.

Tolerances (measured here at batch 1280, obs 25, 3 x 256 nets: gradient relative error 2.7e-3,
Q difference 7e-4, 99.8 % of first-update signs equal):
- gradients of critic and actor losses: relative error ||g16 - g32|| / ||g32|| < 1e-2;
- Q on the batch: |Q16 - Q32| < 5e-3 (bf16's 8-bit mantissa on the hidden layers);
- Adam's first step is lr * g / (|g| + eps), below lr per weight, so the updates differ by at
  most 2 lr anywhere; they must move at least 99 % of the weights the same way, and 95 % of the
  weights by within 5 % of lr of what fp32 moves them.
"""

import numpy as np
import pytest
import torch

from dher.core import nets
from dher.agents import DDPG, TD3, DDPGConfig, TD3Config
from dher.online.config import TrainConfig
from dher.online.train import Trainer

native = pytest.mark.skipif(not nets.bf16_native(), reason="this CPU has no native bfloat16")


def _pair(cls, cfg_cls):
    torch.manual_seed(0)
    a = cls(25, 3, 4, 1.0, 0.98, cfg_cls(precision="fp32"))
    b = cls(25, 3, 4, 1.0, 0.98, cfg_cls(precision="bf16"))
    b.load_state_dict(a.state_dict())
    return a, b


def _batch(toy_batch):
    batch = toy_batch(b=1280, od=25, gd=3, ad=4)
    batch.reward = np.where(np.random.default_rng(1).random(1280) < 0.3, 0.0, -1.0).astype(np.float32)
    return batch


def _grads(module):
    return torch.cat([p.grad.flatten() for p in module.parameters()])


@native
@pytest.mark.parametrize("cls,cfg_cls", [(DDPG, DDPGConfig), (TD3, TD3Config)])
def test_bf16_gradients_and_q_match_fp32(cls, cfg_cls, toy_batch):
    batch = _batch(toy_batch)
    out = []
    for agent in _pair(cls, cfg_cls):
        torch.manual_seed(3)  # TD3's target smoothing noise: the same draws for both
        x, a, y = agent.inputs_and_target(batch)
        q = agent.critic(x, a)
        assert q.dtype == torch.float32 and y.dtype == torch.float32  # the output layer and targets stay fp32
        agent.critic_opt.zero_grad()
        (q - y).pow(2).mean().backward()
        g_critic = _grads(agent.critic)
        agent.actor_backward(x)
        out.append((q.detach(), y, g_critic, _grads(agent.actor)))
    (q32, y32, gc32, ga32), (q16, y16, gc16, ga16) = out
    assert float((q16 - q32).abs().max()) < 5e-3
    assert float((y16 - y32).abs().max()) < 5e-3 * (1 + 0.98 * (cls is TD3))
    for g32, g16 in ((gc32, gc16), (ga32, ga16)):
        assert float((g16 - g32).norm() / g32.norm()) < 1e-2
    assert not torch.equal(gc16, gc32)  # bf16 really ran: not the fp32 path


@native
@pytest.mark.parametrize("cls,cfg_cls", [(DDPG, DDPGConfig), (TD3, TD3Config)])
def test_bf16_first_update_matches_fp32_within_two_lr(cls, cfg_cls, toy_batch):
    batch = _batch(toy_batch)
    a32, a16 = _pair(cls, cfg_cls)
    params = lambda ag: [*ag.critic.parameters(), *ag.actor.parameters()]  # noqa: E731
    before = [p.detach().clone() for p in params(a32)]
    for agent in (a32, a16):
        torch.manual_seed(5)
        agent.update(batch)
    d32 = torch.cat([(p.detach() - b).flatten() for p, b in zip(params(a32), before)])
    d16 = torch.cat([(p.detach() - b).flatten() for p, b in zip(params(a16), before)])
    lr = a32.cfg.lr_critic
    assert float((d16 - d32).abs().max()) <= 2 * lr + 1e-6  # Adam's first step is below lr per weight
    assert float((torch.sign(d16) == torch.sign(d32)).float().mean()) >= 0.99
    # bf16 really ran, and moved most weights by nearly what fp32 did: within 5 % of lr for 95 % of them
    assert not torch.equal(d16, d32)
    assert float(torch.quantile((d16 - d32).abs() / lr, 0.95)) < 0.05
    assert all(p.dtype == torch.float32 for p in params(a16))  # master weights stay fp32


@native
def test_bf16_trains_through_the_trainer(tmp_path):
    cfg = TrainConfig(env_id="dher/PointGoal-v0", n_workers=1, n_cycles=2, n_batches=2, batch_size=16, hidden=16,
                      layers=1, n_test_rollouts=1, progress=False, tensorboard=False, torch_threads=1, epochs=1,
                      precision="bf16", correction="decayed", dh_precision="bf16")
    t = Trainer(cfg, tmp_path / "r")
    try:
        t.train()
        assert t.agent.actor.mlp.bf16 and np.isfinite(t.history[-1]["q_mean"])
    finally:
        t.close()


def test_no_native_bf16_is_refused_or_warned(monkeypatch):
    monkeypatch.setattr(nets, "cpu_flags", lambda: {"avx2", "avx512f"})
    monkeypatch.delenv(nets.BF16_ENV, raising=False)
    assert not nets.bf16_native()
    with pytest.raises(ValueError, match="--precision bf16 needs a CPU with native bfloat16.*use --precision fp32"):
        DDPG(3, 2, 2, 1.0, 0.9, DDPGConfig(precision="bf16"))
    from dher import corrections

    with pytest.raises(ValueError, match="--dh-precision bf16 needs a CPU with native bfloat16"):
        corrections.make(corrections.CorrectionConfig(correction="decayed", dh_precision="bf16"))
    monkeypatch.setenv(nets.BF16_ENV, "emulated")
    with pytest.warns(RuntimeWarning, match="emulates it, slower than fp32"):
        DDPG(3, 2, 2, 1.0, 0.9, DDPGConfig(precision="bf16"))
    DDPG(3, 2, 2, 1.0, 0.9, DDPGConfig(precision="fp32"))  # fp32 never asks
    monkeypatch.setattr(nets, "cpu_flags", lambda: {"amx_bf16"})
    assert nets.bf16_native()


def test_no_grad_pass_in_blocks_matches_the_plain_pass(monkeypatch):
    """Without autograd the fp32 MLP runs in blocks of INFER_ROWS rows with in-place ReLUs: the
    same values as the plain Sequential pass, across block edges, without touching its input."""
    monkeypatch.setattr(nets, "INFER_ROWS", 7)
    torch.manual_seed(0)
    m = nets.MLP(5, 3, 16, 2)
    x = torch.randn(23, 5)  # 3 full blocks and one of 2 rows
    x0 = x.clone()
    plain = m.net(x).detach()
    with torch.no_grad():
        blocks = m(x)
        one_row = m(x[:1])
        flat = m(x[0])  # not a batch: the plain pass
    assert blocks.shape == (23, 3)
    torch.testing.assert_close(blocks, plain, rtol=0, atol=1e-6)
    torch.testing.assert_close(one_row, plain[:1], rtol=0, atol=1e-6)
    torch.testing.assert_close(flat, plain[0], rtol=0, atol=1e-6)
    assert torch.equal(x, x0)
    # with autograd on, the plain pass (a graph to back-propagate through)
    y = m(x)
    assert y.requires_grad and y.grad_fn is not None

    # a first layer that is a ReLU must not clobber the caller's tensor
    m.net = torch.nn.Sequential(torch.nn.ReLU(), *m.net)
    m.net[1] = torch.nn.Linear(5, 16)
    with torch.no_grad():
        m(x)
    assert torch.equal(x, x0)
