"""Offline learners: behaviour cloning, BRAC (value penalty and policy regularised), offline
Decayed-HER on top of BRAC, BCQ and BEAR.

Every agent takes an :class:`~dher.offline.replay.OfflineBatch` of tensors, in the online batch's
words: ``x`` (the network input: the normalised observation, followed by the goal when learning
goal-conditioned), ``obs`` (the normalised observation alone, the input of the cloned behaviour
policy), ``actions``, ``reward``, ``next_x``, ``next_obs`` and ``mask`` (``1 - terminal`` masks the
bootstrap; time-limit ends bootstrap), and for offline DH ``relabelled`` and ``decay`` (m).
``update(batch, step) -> metrics`` does one gradient step; ``act(x)`` is the evaluation action.

BRAC (Wu et al. 2019, "Behavior Regularized Offline Reinforcement Learning"), with the
settings of that paper: a tanh-Gaussian behaviour policy cloned first by maximum
likelihood; ``D = KL(pi(.|x) || pi_b(.|obs))`` estimated from 4 actions drawn from pi; alpha 0.1;
two critics and their minimum;

- ``brac-v``: ``y = r + gamma (1 - d) [min_j Q'_j(x', a') - alpha D(x')]``, ``a' ~ pi(x')``;
- ``brac-p``: the same target without ``- alpha D``;
- policy loss ``alpha D(x) - min_j Q_j(x, a)``, ``a ~ pi(x)``, the Q term only after
  ``warm_start`` steps.  No entropy term.

Offline Decayed-HER (paper section 3.5): for a hindsight sample (goal relabelled to a state
reached later in the same trajectory) the reward becomes
``r~ = m r - (1 - m)(gamma eta(e') + alpha)`` with ``eta(e') = min_j Q'_j(x', a')`` the target
value of the next step under the hindsight goal.  Put into the TD target
``y = r~ + gamma (1 - d) eta`` this is ``y = m (r + gamma (1 - d) eta) - (1 - m) alpha``
(:func:`offline_dh_target`; the ``(1 - d)`` on the paper's ``eta`` term is ours, so that a
terminal carries no value).  The penalty ``(1 - m) alpha`` replaces the behaviour divergence on
hindsight samples ("gets rid of the estimation of mu"); samples under their original goal keep
BRAC's target.  With ``dh_value_penalty`` the decayed target is built on BRAC-v's penalised
value ``v = eta - alpha D(x')`` instead of ``eta`` (not in the paper): then m = 1 gives exactly
BRAC-v's target, so the comparison with goal-conditioned BRAC isolates the decay.  m is computed
by the caller from the current policy's density (:func:`dher.offline.replay.segment_m`).

BCQ (Fujimoto et al. 2019, "Off-Policy Deep RL without Exploration"): a conditional VAE of
the data's actions, a perturbation ``xi(x, a)`` of at most ``phi * max_u``, twin critics with
the soft clipped double-Q target ``lambda min + (1 - lambda) max`` (lambda 0.75) maximised over
10 decoded and perturbed actions; the actor maximises ``Q_1``; acting picks the best of 100 by
``Q_1`` (``bcq_act_samples``; BCQ's ``select_action`` decodes 100).  The VAE's loss is BCQ's code's:
mean squared error plus 0.5 times the mean KL term (:meth:`dher.offline.nets.VAE.loss`).

BEAR (Kumar et al. 2019, "Stabilizing Off-Policy Q-Learning via Bootstrapping Error
Reduction"), as its public code (aviralkumar2907/BEAR algos.py) runs it: a tanh-Gaussian actor
constrained by the sampled MMD (Laplacian kernel) to the VAE's actions, computed on the pre-tanh
values of both (the decoder's raw output and the actor's Gaussian sample: "to prevent gradient
dying out due to saturation"; ``bear_mmd_space squashed`` compares the squashed actions, as dher
did before 2026-12-21); a Lagrange multiplier keeping MMD below ``epsilon``; the actor's Q term is
the minimum over the ensemble of each critic's mean over the actor's ``mmd_samples`` actions; the
target is the soft clipped double-Q value maximised over 10 actions drawn from a Polyak-averaged
target actor; acting picks the best of 10 actor samples by ``Q_1``.

BCQ and BEAR are the peers of Table 7's BRAC columns, so they share BRAC's sizes and step sizes
here (``q_hidden`` 300 x 300 critics, ``lr_q`` for critics, VAE and BCQ's perturbation, ``lr_pi``
for BEAR's actor, one MMD kernel width ``mmd_sigma``) rather than each paper's own (BCQ's code:
400 x 300 critics and actor; BEAR's: its own learning rates and a kernel width per task). Their
mechanisms (above) are each paper's.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
from torch import nn

from ..core.decay import decayed_target
from ..core.fields import check_finite_fields, choice, doc, require
from ..core.nets import mlp
from .nets import VAE, QEnsemble, TanhGaussianPolicy, soft_update
from .replay import OfflineBatch

#: BRAC's divergence weight: Wu et al. (2019) search alpha in [0.1, 1000]; beyond, the penalty
#: swamps every reward and the learner only clones.
MAX_ALPHA = 1000.0
#: Where BEAR's MMD compares actions (``bear_mmd_space``): before the tanh (BEAR's code) or after it.
MMD_SPACES = ("raw", "squashed")


def offline_dh_target(reward: torch.Tensor, mask: torch.Tensor, eta: torch.Tensor, m: torch.Tensor,
                      gamma: float, alpha: float) -> torch.Tensor:
    """``m (r + gamma mask eta) - (1 - m) alpha`` (``mask = 1 - d``): the TD target of a hindsight
    sample with the paper's decayed reward ``r~ = m r - (1 - m)(gamma eta + alpha)`` (section 3.5),
    which is Decayed-HER's shared target (:func:`dher.core.decay.decayed_target`) toward ``-alpha``."""
    return decayed_target(reward + gamma * mask * eta, m, -alpha)


def soft_clipped_q(q: torch.Tensor, lam: float) -> torch.Tensor:
    """``lambda min_j Q_j + (1 - lambda) max_j Q_j`` over the ensemble axis 0 (BCQ, BEAR)."""
    return lam * q.min(0).values + (1.0 - lam) * q.max(0).values


def mmd_laplacian(a: torch.Tensor, b: torch.Tensor, sigma: float) -> torch.Tensor:
    """Sampled MMD between action sets ``a [B, n, A]`` and ``b [B, m, A]`` with the kernel
    ``exp(-||x - y||_1 / (2 sigma))``, per state: ``sqrt(E k(a,a') + E k(b,b') - 2 E k(a,b))``."""

    def k(x, y):
        return torch.exp(-(x.unsqueeze(2) - y.unsqueeze(1)).abs().sum(-1) / (2.0 * sigma)).mean((1, 2))

    return (k(a, a) + k(b, b) - 2.0 * k(a, b)).clamp_min(0.0).add(1e-6).sqrt()


@dataclass
class OfflineAgentConfig:
    """The learner section of an offline run: every offline learner's parameters (BRAC's paper's
    defaults; BCQ and BEAR share BRAC's sizes and step sizes, as the module docstring says)."""

    algo: str = doc("bc, brac, bcq or bear", "brac")
    gamma: float = doc("discount", 0.99)
    tau: float = doc("Polyak step of the target nets after every update", 0.005)
    q_hidden: int = doc("width of the critics' two hidden layers", 300)
    pi_hidden: int = doc("width of the policies' two hidden layers", 200)
    lr_q: float = doc("critic learning rate (Adam)", 1e-3)
    lr_pi: float = doc("policy learning rate (Adam)", 3e-4)
    lr_bc: float = doc("learning rate of BRAC's cloned behaviour policy and of BC", 5e-4)
    n_q: int = doc("BRAC / BEAR: critics in the ensemble (their minimum makes the target; BCQ keeps its 2)", 2)
    brac_variant: str = doc("BRAC's penalty: v (in the target value) or p (in the policy loss only)", "v")
    alpha: float = doc("BRAC's divergence weight, and offline DH's penalty alpha", 0.1)
    kl_samples: int = doc("BRAC: actions drawn from pi to estimate KL(pi || pi_b)", 4)
    warm_start: int = doc("BRAC / BEAR: steps before the Q term enters the policy loss", 20_000)
    bc_steps: int = doc("steps of behaviour cloning before BRAC (BRAC: 3e5)", 300_000)
    dh_value_penalty: bool = doc("offline DH: decay BRAC-v's penalised value eta - alpha D(x') instead of eta, "
                                 "so that m = 1 is BRAC-v's target (the paper drops the penalty)", False)
    bcq_phi: float = doc("BCQ: the perturbation's bound, in units of max_u", 0.05)
    lam: float = doc("BCQ / BEAR: weight of the minimum in the soft clipped double-Q target", 0.75)
    n_action_samples: int = doc("BCQ / BEAR: actions sampled to maximise the target, and BEAR's to act", 10)
    bcq_act_samples: int = doc("BCQ: decoded and perturbed actions ranked by Q_1 when acting (BCQ's code: 100)", 100)
    vae_hidden: int = doc("BCQ / BEAR: width of the action VAE's two hidden layers (BCQ: 750)", 750)
    mmd_sigma: float = doc("BEAR: bandwidth of the Laplacian MMD kernel", 20.0)
    mmd_samples: int = doc("BEAR: actions per state in the sampled MMD", 5)
    mmd_epsilon: float = doc("BEAR: the MMD threshold its Lagrange multiplier keeps", 0.05)
    bear_mmd_space: str = doc("BEAR: the MMD compares raw (pre-tanh) actions, as BEAR's code, or squashed ones "
                              "(dher before 2026-12-21)", "raw")

    def validate(self) -> None:
        check_finite_fields(self, OfflineAgentConfig)
        choice(self, "algo", ALGOS)
        choice(self, "brac_variant", ("v", "p"))
        choice(self, "bear_mmd_space", MMD_SPACES)
        require(self, "gamma", 0.0 <= self.gamma < 1.0, "in [0, 1)")
        require(self, "alpha", 0.0 <= self.alpha <= MAX_ALPHA, f"in [0, {MAX_ALPHA:g}]")
        require(self, "tau", 0.0 < self.tau <= 1.0, "in (0, 1]")
        require(self, "lam", 0.0 <= self.lam <= 1.0, "in [0, 1]")
        for name in ("q_hidden", "pi_hidden", "n_q", "kl_samples", "n_action_samples", "bcq_act_samples", "vae_hidden",
                     "mmd_samples"):
            require(self, name, getattr(self, name) >= 1, "an integer >= 1")
        for name in ("lr_q", "lr_pi", "lr_bc", "mmd_sigma", "mmd_epsilon", "bcq_phi"):
            require(self, name, getattr(self, name) > 0, "> 0")
        for name in ("warm_start", "bc_steps"):
            require(self, name, getattr(self, name) >= 0, "an integer >= 0")


class _Base:
    """State-dict plumbing: every ``nn.Module`` / optimiser attribute named in ``_parts``; and the
    pretraining hook: ``pretrain_steps`` updates of ``pretrain_update(batch)`` run before the
    learner's own (0 for every learner but BRAC, which first clones the behaviour policy)."""

    _parts: tuple[str, ...] = ()
    pretrain_steps: int = 0
    #: the learner first clones the behaviour for ``bc_steps`` (BRAC), on top of ``--steps``
    clones_first = False
    #: the Q term enters its policy loss only after ``warm_start`` steps (BRAC, BEAR)
    warm_started = False
    #: offline Decayed-HER can decay its hindsight targets (BRAC's target takes ``decay``)
    takes_decay = False

    @classmethod
    def build(cls, x_dim: int, obs_dim: int, act_dim: int, max_u: float, cfg: "OfflineAgentConfig"):
        """The learner for inputs of ``x_dim`` (the observation, and the goal when goal-conditioned),
        observations of ``obs_dim`` and actions of ``act_dim`` in ``[-max_u, max_u]``."""
        return cls(x_dim, act_dim, max_u, cfg)

    def pretrain_update(self, batch: OfflineBatch) -> dict[str, float]:
        raise NotImplementedError(f"{type(self).__name__} has no pretraining")

    def state_dict(self) -> dict:
        return {k: getattr(self, k).state_dict() for k in self._parts}

    def load_state_dict(self, state: dict) -> None:
        for k in self._parts:
            getattr(self, k).load_state_dict(state[k])


class BehaviourClone(_Base):
    """Maximum-likelihood tanh-Gaussian ``pi_b(a | obs)``: BRAC's cloned behaviour policy, and
    the ``bc`` baseline when trained on ``x``."""

    _parts = ("policy", "opt")
    #: The learner section's fields this learner reads (the idle-field warning; a test reads the code)
    reads = ("lr_bc", "pi_hidden")

    @classmethod
    def build(cls, x_dim, obs_dim, act_dim, max_u, cfg):
        return cls(x_dim, act_dim, max_u, cfg, key="x")  # as a learner: on the full input

    def __init__(self, inp: int, act_dim: int, max_u: float, cfg: OfflineAgentConfig, key: str = "obs"):
        self.policy = TanhGaussianPolicy(inp, act_dim, max_u, cfg.pi_hidden)
        self.opt = torch.optim.Adam(self.policy.parameters(), lr=cfg.lr_bc)
        self.key = key

    def update(self, batch: OfflineBatch, step: int = 0) -> dict[str, float]:
        loss = -self.policy.log_prob(getattr(batch, self.key), batch.actions).mean()
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        return {"bc_nll": float(loss.detach())}

    @torch.no_grad()
    def act(self, x: torch.Tensor) -> torch.Tensor:
        return self.policy.mean_action(x)


class BRAC(_Base):
    """BRAC-v / BRAC-p, and offline Decayed-HER when batches carry ``relabelled`` rows and their
    ``decay`` (m(e), set by the trainer)."""

    _parts = ("policy", "q", "q_t", "pi_opt", "q_opt")
    reads = ("lr_bc", "pi_hidden", "alpha", "bc_steps", "brac_variant", "gamma", "kl_samples", "lr_pi", "lr_q", "n_q",
             "q_hidden", "tau", "warm_start")  # and its clone's; dh_value_penalty: offline DH's (correction decayed)
    clones_first = warm_started = takes_decay = True

    @classmethod
    def build(cls, x_dim, obs_dim, act_dim, max_u, cfg):
        return cls(x_dim, obs_dim, act_dim, max_u, cfg, BehaviourClone(obs_dim, act_dim, max_u, cfg))

    def __init__(self, x_dim: int, obs_dim: int, act_dim: int, max_u: float, cfg: OfflineAgentConfig,
                 behaviour: BehaviourClone):
        if cfg.brac_variant not in ("v", "p"):
            raise ValueError(f"brac_variant must be 'v' or 'p', got {cfg.brac_variant!r}")
        self.cfg = cfg
        self.policy = TanhGaussianPolicy(x_dim, act_dim, max_u, cfg.pi_hidden)
        self.q = QEnsemble(x_dim, act_dim, max_u, cfg.n_q, cfg.q_hidden)
        self.q_t = copy.deepcopy(self.q).requires_grad_(False)
        self.pi_opt = torch.optim.Adam(self.policy.parameters(), lr=cfg.lr_pi)
        self.q_opt = torch.optim.Adam(self.q.parameters(), lr=cfg.lr_q)
        self.behaviour_clone = behaviour
        self.behaviour = behaviour.policy
        self.pretrain_steps = cfg.bc_steps

    def pretrain_update(self, batch: OfflineBatch) -> dict[str, float]:
        """One step of cloning the behaviour policy (BRAC's first phase)."""
        return self.behaviour_clone.update(batch)

    def log_prob(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """The policy's density, which offline Decayed-HER's m(e) reads."""
        return self.policy.log_prob(x, a)

    def state_dict(self) -> dict:
        return super().state_dict() | {"behaviour_clone": self.behaviour_clone.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.behaviour_clone.load_state_dict(state["behaviour_clone"])

    def divergence(self, x: torch.Tensor, obs: torch.Tensor):
        """Sampled ``KL(pi(.|x) || pi_b(.|obs))`` per state, and pi's samples ``[k, B, A]``."""
        d = self.policy.dist(x)
        a = d.rsample((self.cfg.kl_samples,))
        logp = d.log_prob(a)
        logb = self.behaviour.log_prob(obs.expand(self.cfg.kl_samples, *obs.shape), a)
        return (logp - logb).mean(0), a

    def target(self, batch: OfflineBatch) -> tuple[torch.Tensor, dict]:
        cfg = self.cfg
        with torch.no_grad():
            kl_next, a2 = self.divergence(batch.next_x, batch.next_obs)
            eta = self.q_t(batch.next_x, a2[0]).min(0).values
            v = eta - cfg.alpha * kl_next if cfg.brac_variant == "v" else eta
            y = batch.reward + cfg.gamma * batch.mask * v
            info = {"kl_next": float(kl_next.mean())}
            if batch.decay is not None:
                base = v if cfg.dh_value_penalty else eta
                y_dh = offline_dh_target(batch.reward, batch.mask, base, batch.decay, cfg.gamma, cfg.alpha)
                hind = batch.relabelled
                # the decay pulls a target toward -alpha: upward wherever the undecayed one is below it
                raised = y_dh > batch.reward + cfg.gamma * batch.mask * base
                info["dh_raised"] = float(raised[hind].float().mean()) if bool(hind.any()) else float("nan")
                y = torch.where(hind, y_dh, y)
        return y, info

    def update(self, batch: OfflineBatch, step: int) -> dict[str, float]:
        y, info = self.target(batch)
        q = self.q(batch.x, batch.actions)
        q_loss = (q - y).pow(2).mean(1).sum()
        self.q_opt.zero_grad(set_to_none=True)
        q_loss.backward()
        self.q_opt.step()

        # the cloned behaviour is fixed here: its parameters take no gradient from the policy loss
        self.behaviour.requires_grad_(False)
        kl, a = self.divergence(batch.x, batch.obs)
        pi_loss = self.cfg.alpha * kl.mean()
        if step >= self.cfg.warm_start:
            self.q.requires_grad_(False)
            pi_loss = pi_loss - self.q(batch.x, a[0]).min(0).values.mean()
            self.q.requires_grad_(True)
        self.pi_opt.zero_grad(set_to_none=True)
        pi_loss.backward()
        self.pi_opt.step()
        self.behaviour.requires_grad_(True)
        soft_update(self.q, self.q_t, self.cfg.tau)
        return {"critic_loss": float(q_loss.detach()), "actor_loss": float(pi_loss.detach()), "kl": float(kl.mean().detach()),
                "q_mean": float(q.mean().detach()), **info}

    @torch.no_grad()
    def act(self, x: torch.Tensor) -> torch.Tensor:
        return self.policy.mean_action(x)


class BCQ(_Base):
    _parts = ("vae", "actor", "actor_t", "q", "q_t", "vae_opt", "actor_opt", "q_opt")
    reads = ("bcq_act_samples", "bcq_phi", "gamma", "lam", "lr_q", "n_action_samples", "q_hidden", "tau", "vae_hidden")

    def __init__(self, x_dim: int, act_dim: int, max_u: float, cfg: OfflineAgentConfig):
        self.cfg, self.max_u = cfg, float(max_u)
        self.vae = VAE(x_dim, act_dim, max_u, cfg.vae_hidden)
        self.actor = _Perturbation(x_dim, act_dim, max_u, cfg.bcq_phi, cfg.q_hidden)
        self.actor_t = copy.deepcopy(self.actor).requires_grad_(False)
        self.q = QEnsemble(x_dim, act_dim, max_u, 2, cfg.q_hidden)
        self.q_t = copy.deepcopy(self.q).requires_grad_(False)
        self.vae_opt = torch.optim.Adam(self.vae.parameters(), lr=cfg.lr_q)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr_q)
        self.q_opt = torch.optim.Adam(self.q.parameters(), lr=cfg.lr_q)

    def _candidates(self, x: torch.Tensor, actor, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``n`` decoded and perturbed actions per state: the repeated states ``[B n, X]`` (state-major)
        and the actions ``[B n, A]``."""
        xr = x.repeat_interleave(n, 0)
        return xr, actor(xr, self.vae.decode(xr))

    @torch.no_grad()
    def target(self, batch: OfflineBatch) -> torch.Tensor:
        """``r + gamma mask max_i [lambda min_j + (1 - lambda) max_j] Q'_j(x', a_i)`` over
        ``n_action_samples`` actions ``a_i = xi'(x', D(x', z_i))`` (BCQ's target actor on decoded actions)."""
        cfg = self.cfg
        xr, a2 = self._candidates(batch.next_x, self.actor_t, cfg.n_action_samples)
        v = soft_clipped_q(self.q_t(xr, a2), cfg.lam).view(-1, cfg.n_action_samples).max(1).values
        return batch.reward + cfg.gamma * batch.mask * v

    def update(self, batch: OfflineBatch, step: int = 0) -> dict[str, float]:
        cfg = self.cfg
        vae_loss = self.vae.loss(batch.x, batch.actions)
        self.vae_opt.zero_grad(set_to_none=True)
        vae_loss.backward()
        self.vae_opt.step()

        y = self.target(batch)
        q = self.q(batch.x, batch.actions)
        q_loss = (q - y).pow(2).mean(1).sum()
        self.q_opt.zero_grad(set_to_none=True)
        q_loss.backward()
        self.q_opt.step()

        with torch.no_grad():
            sampled = self.vae.decode(batch.x)
        self.q.requires_grad_(False)
        actor_loss = -self.q(batch.x, self.actor(batch.x, sampled))[0].mean()
        self.q.requires_grad_(True)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        soft_update(self.q, self.q_t, cfg.tau)
        soft_update(self.actor, self.actor_t, cfg.tau)
        return {"critic_loss": float(q_loss.detach()), "vae_loss": float(vae_loss.detach()),
                "actor_loss": float(actor_loss.detach()), "q_mean": float(q.mean().detach())}

    @torch.no_grad()
    def act(self, x: torch.Tensor) -> torch.Tensor:
        """The best by ``Q_1`` of ``bcq_act_samples`` (100) decoded and perturbed actions, as BCQ's
        ``select_action``."""
        n = self.cfg.bcq_act_samples
        xr, a = self._candidates(x, self.actor, n)
        best = self.q(xr, a)[0].view(-1, n).argmax(1)
        return a.view(-1, n, a.shape[-1])[torch.arange(len(x)), best]


class _Perturbation(nn.Module):
    """BCQ's ``clip(a + phi * max_u * tanh(f(x, a)), -max_u, max_u)``."""

    def __init__(self, x_dim: int, act_dim: int, max_u: float, phi: float, hidden: int):
        super().__init__()
        self.net = mlp(x_dim + act_dim, act_dim, hidden, 2)
        self.max_u, self.phi = float(max_u), phi

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        xi = self.phi * self.max_u * torch.tanh(self.net(torch.cat([x, a / self.max_u], -1)))
        return (a + xi).clamp(-self.max_u, self.max_u)


def raw_and_squashed(dist, shape: tuple[int, ...] = ()) -> tuple[torch.Tensor, torch.Tensor]:
    """A reparameterised sample of a tanh-Gaussian ``dist`` (:meth:`TanhGaussianPolicy.dist`) before
    and after its squashing: the underlying Normal's ``rsample`` (mean and std of the policy), then
    the distribution's own transforms (``max_u tanh``).  The same draw as ``dist.rsample(shape)``."""
    raw = dist.base_dist.rsample(shape)
    act = raw
    for t in dist.transforms:
        act = t(act)
    return raw, act


class BEAR(_Base):
    _parts = ("vae", "policy", "policy_t", "q", "q_t", "vae_opt", "pi_opt", "q_opt", "lag_opt")
    reads = ("bear_mmd_space", "gamma", "lam", "lr_pi", "lr_q", "mmd_epsilon", "mmd_samples", "mmd_sigma",
             "n_action_samples", "n_q", "pi_hidden", "q_hidden", "tau", "vae_hidden", "warm_start")

    warm_started = True

    def __init__(self, x_dim: int, act_dim: int, max_u: float, cfg: OfflineAgentConfig):
        if cfg.bear_mmd_space not in MMD_SPACES:
            raise ValueError(f"bear_mmd_space must be one of {', '.join(MMD_SPACES)}, got {cfg.bear_mmd_space!r}")
        self.cfg = cfg
        self.vae = VAE(x_dim, act_dim, max_u, cfg.vae_hidden)
        self.policy = TanhGaussianPolicy(x_dim, act_dim, max_u, cfg.pi_hidden)
        self.policy_t = copy.deepcopy(self.policy).requires_grad_(False)
        self.q = QEnsemble(x_dim, act_dim, max_u, cfg.n_q, cfg.q_hidden)
        self.q_t = copy.deepcopy(self.q).requires_grad_(False)
        self.log_lag = nn.Parameter(torch.zeros(()))
        self.vae_opt = torch.optim.Adam(self.vae.parameters(), lr=cfg.lr_q)
        self.pi_opt = torch.optim.Adam(self.policy.parameters(), lr=cfg.lr_pi)
        self.q_opt = torch.optim.Adam(self.q.parameters(), lr=cfg.lr_q)
        self.lag_opt = torch.optim.Adam([self.log_lag], lr=1e-3)

    def state_dict(self) -> dict:
        return super().state_dict() | {"log_lag": self.log_lag.detach().clone()}

    def load_state_dict(self, state: dict) -> None:
        if "policy_t" not in state:  # a checkpoint from before the target actor: it starts at the actor
            state = {**state, "policy_t": state["policy"]}
        super().load_state_dict(state)
        with torch.no_grad():
            self.log_lag.copy_(state["log_lag"])

    @torch.no_grad()
    def target(self, batch: OfflineBatch) -> torch.Tensor:
        """``r + gamma mask max_i [lambda min_j + (1 - lambda) max_j] Q'_j(x', a_i)`` over
        ``n_action_samples`` actions ``a_i`` of the target actor (BEAR's code: ``actor_target``)."""
        cfg = self.cfg
        xr = batch.next_x.repeat_interleave(cfg.n_action_samples, 0)
        a2 = self.policy_t.dist(xr).sample()
        v = soft_clipped_q(self.q_t(xr, a2), cfg.lam).view(-1, cfg.n_action_samples).max(1).values
        return batch.reward + cfg.gamma * batch.mask * v

    def actor_loss(self, x: torch.Tensor, step: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The actor's loss and the MMD per state: ``lag MMD(x)`` (``mmd_samples`` decoded and actor
        actions, raw or squashed by ``bear_mmd_space``), minus, from ``warm_start`` on,
        ``min_j mean_i Q_j(x, a_i)`` over the actor's samples (BEAR's code: ``critic_qs.mean(1)``
        over the samples, then the minimum over the ensemble)."""
        cfg = self.cfg
        xs = x.unsqueeze(1).expand(-1, cfg.mmd_samples, -1)
        with torch.no_grad():
            data_raw = self.vae.decode_raw(xs)
        pi_raw, pi_a = raw_and_squashed(self.policy.dist(xs))
        if cfg.bear_mmd_space == "raw":
            mmd = mmd_laplacian(data_raw, pi_raw, cfg.mmd_sigma)
        else:
            mmd = mmd_laplacian(self.vae.max_u * torch.tanh(data_raw), pi_a, cfg.mmd_sigma)
        lag = self.log_lag.exp().clamp(0.0, 1e6).detach()
        pi_loss = (lag * mmd).mean()
        if step >= cfg.warm_start:
            self.q.requires_grad_(False)
            pi_loss = pi_loss - self.q(xs, pi_a).mean(2).min(0).values.mean()  # q: [n_q, B, mmd_samples]
            self.q.requires_grad_(True)
        return pi_loss, mmd

    def update(self, batch: OfflineBatch, step: int) -> dict[str, float]:
        cfg = self.cfg
        x = batch.x
        vae_loss = self.vae.loss(x, batch.actions)
        self.vae_opt.zero_grad(set_to_none=True)
        vae_loss.backward()
        self.vae_opt.step()

        y = self.target(batch)
        q = self.q(x, batch.actions)
        q_loss = (q - y).pow(2).mean(1).sum()
        self.q_opt.zero_grad(set_to_none=True)
        q_loss.backward()
        self.q_opt.step()

        pi_loss, mmd = self.actor_loss(x, step)
        self.pi_opt.zero_grad(set_to_none=True)
        pi_loss.backward()
        self.pi_opt.step()
        lag = self.log_lag.exp().clamp(0.0, 1e6).detach()
        lag_loss = -(self.log_lag.exp() * (mmd.detach().mean() - cfg.mmd_epsilon))
        self.lag_opt.zero_grad(set_to_none=True)
        lag_loss.backward()
        self.lag_opt.step()
        with torch.no_grad():
            self.log_lag.clamp_(-5.0, 10.0)
        soft_update(self.q, self.q_t, cfg.tau)
        soft_update(self.policy, self.policy_t, cfg.tau)
        return {"critic_loss": float(q_loss.detach()), "vae_loss": float(vae_loss.detach()),
                "actor_loss": float(pi_loss.detach()), "mmd": float(mmd.mean().detach()), "lagrange": float(lag),
                "q_mean": float(q.mean().detach())}

    @torch.no_grad()
    def act(self, x: torch.Tensor) -> torch.Tensor:
        """The best of ``n_action_samples`` (10) actor samples by ``Q_1`` (as BEAR evaluates)."""
        n = self.cfg.n_action_samples
        xr = x.repeat_interleave(n, 0)
        a = self.policy.dist(xr).sample()
        best = self.q(xr, a)[0].view(-1, n).argmax(1)
        return a.view(-1, n, a.shape[-1])[torch.arange(len(x)), best]


#: Every offline learner by its ``--algo`` name (each builds itself: :meth:`_Base.build`).
REGISTRY: dict[str, type[_Base]] = {"bc": BehaviourClone, "brac": BRAC, "bcq": BCQ, "bear": BEAR}
ALGOS = tuple(REGISTRY)


def make_agent(algo: str, x_dim: int, obs_dim: int, act_dim: int, max_u: float, cfg: OfflineAgentConfig):
    if algo not in REGISTRY:
        raise ValueError(f"unknown offline algo {algo!r}; choose from {', '.join(ALGOS)}")
    return REGISTRY[algo].build(x_dim, obs_dim, act_dim, max_u, cfg)
