"""Soft actor-critic (Haarnoja et al. 2018), the behaviour-policy learner of the D4RL recipe
(Fu et al. 2020, section 4: "medium" and "expert" policies are SAC policies).

Standard choices: tanh-squashed Gaussian actor and twin critics of 2 x 256, Adam 3e-4, gamma
0.99, tau 0.005 per step, batch 256, temperature tuned toward the target entropy -|A|.
Terminals are real here (locomotion): ``mask = 1 - terminated``; time-limit ends bootstrap.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch

from ..core.fields import check_finite_fields, doc, require
from ..core.nets import TanhGaussian, mlp, polyak_update

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


def TanhGaussianActor(obs_dim: int, act_dim: int, max_u: float, hidden: int = 256, layers: int = 2) -> TanhGaussian:
    """SAC's actor: the shared tanh-Gaussian with log sigma in [-20, 2]."""
    return TanhGaussian(obs_dim, act_dim, max_u, hidden, layers, LOG_STD_MIN, LOG_STD_MAX)


@dataclass
class SACConfig:
    """The learner section of ``dher generate``: SAC's standard settings."""

    hidden: int = doc("SAC: hidden units of the actor's and critics' layers", 256)
    layers: int = doc("SAC: hidden layers", 2)
    lr: float = doc("SAC: learning rate of actor, critics and temperature (Adam)", 3e-4)
    gamma: float = doc("SAC: discount", 0.99)
    tau: float = doc("SAC: Polyak step of the target critics after every update", 0.005)
    batch_size: int = doc("SAC: minibatch size", 256)
    init_alpha: float = doc("SAC: initial entropy temperature (tuned toward the target entropy -|A|)", 1.0)

    def validate(self) -> None:
        check_finite_fields(self, SACConfig)
        for name in ("hidden", "layers", "batch_size"):
            require(self, name, getattr(self, name) >= 1, "an integer >= 1")
        for name in ("lr", "init_alpha"):
            require(self, name, getattr(self, name) > 0, "> 0")
        require(self, "gamma", 0.0 <= self.gamma < 1.0, "in [0, 1)")
        require(self, "tau", 0.0 < self.tau <= 1.0, "in (0, 1]")


class SAC:
    def __init__(self, obs_dim: int, act_dim: int, max_u: float, cfg: SACConfig | None = None):
        self.cfg = cfg = cfg or SACConfig()
        self.max_u = max_u
        self.actor = TanhGaussianActor(obs_dim, act_dim, max_u, cfg.hidden, cfg.layers)
        self.q1 = mlp(obs_dim + act_dim, 1, cfg.hidden, cfg.layers)
        self.q2 = mlp(obs_dim + act_dim, 1, cfg.hidden, cfg.layers)
        self.q1_t = copy.deepcopy(self.q1).requires_grad_(False)
        self.q2_t = copy.deepcopy(self.q2).requires_grad_(False)
        self.log_alpha = torch.tensor(float(np.log(cfg.init_alpha)), requires_grad=True)
        self.target_entropy = -float(act_dim)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.q_opt = torch.optim.Adam([*self.q1.parameters(), *self.q2.parameters()], lr=cfg.lr)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.lr)

    def q(self, net, obs, act):
        return net(torch.cat([obs, act / self.max_u], -1)).squeeze(-1)

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        a, _ = self.actor(torch.as_tensor(obs, dtype=torch.float32), deterministic)
        return a.numpy()

    def target(self, reward, mask, next_obs) -> torch.Tensor:
        """``r + gamma * mask * (min(Q1', Q2')(s', a') - alpha log pi(a'|s'))``, a' ~ pi(s')."""
        with torch.no_grad():
            a2, logp2 = self.actor(next_obs)
            q2 = torch.minimum(self.q(self.q1_t, next_obs, a2), self.q(self.q2_t, next_obs, a2))
            return reward + self.cfg.gamma * mask * (q2 - self.log_alpha.exp() * logp2)

    def update(self, obs, act, reward, next_obs, terminated) -> dict[str, float]:
        obs, act, next_obs = (torch.as_tensor(x, dtype=torch.float32) for x in (obs, act, next_obs))
        reward = torch.as_tensor(reward, dtype=torch.float32)
        mask = 1.0 - torch.as_tensor(terminated, dtype=torch.float32)
        y = self.target(reward, mask, next_obs)
        q_loss = (self.q(self.q1, obs, act) - y).pow(2).mean() + (self.q(self.q2, obs, act) - y).pow(2).mean()
        self.q_opt.zero_grad(set_to_none=True)
        q_loss.backward()
        self.q_opt.step()

        for p in (*self.q1.parameters(), *self.q2.parameters()):
            p.requires_grad_(False)
        a, logp = self.actor(obs)
        alpha = self.log_alpha.exp().detach()
        actor_loss = (alpha * logp - torch.minimum(self.q(self.q1, obs, a), self.q(self.q2, obs, a))).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        for p in (*self.q1.parameters(), *self.q2.parameters()):
            p.requires_grad_(True)

        alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_opt.step()

        polyak_update([(self.q1, self.q1_t), (self.q2, self.q2_t)], 1 - self.cfg.tau, self.cfg.tau)
        return {"critic_loss": float(q_loss.detach()), "actor_loss": float(actor_loss.detach()),
                "alpha": float(alpha), "entropy": float(-logp.detach().mean())}

    def state_dict(self) -> dict:
        return {k: getattr(self, k).state_dict() for k in ("actor", "q1", "q2", "q1_t", "q2_t", "actor_opt",
                                                          "q_opt", "alpha_opt")} | {"log_alpha": self.log_alpha.detach().clone()}

    def load_state_dict(self, state: dict) -> None:
        for k in ("actor", "q1", "q2", "q1_t", "q2_t", "actor_opt", "q_opt", "alpha_opt"):
            getattr(self, k).load_state_dict(state[k])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
