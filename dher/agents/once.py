"""DDPG with a second critic, the head, that learns the corrected target bootstrapped from an
uncorrected critic: Decayed-HER's ``once`` bootstrap (``--dh-bootstrap once``) runs on it.

The proof of the paper's Theorem 1 ends with ``E_h[m(e) (r + gamma E_f[Q(e')])]``: the decayed
value bootstraps from the *undecayed* value of the next experience, where dher's default reading
(``compound``) bootstraps the decayed critic from itself, so the decay compounds over every step
(on a 5-step chain with m = 0.99 and gamma 0.98: -21.4 against HER's -4.80; once: -5.26).

Here the critic Q learns the plain TD target ``y = clip(r + gamma Q'(s', g, mu'(s', g)))`` and the
head learns ``batch.target(y)``, the correction's target hook applied once to that ``y`` (for
Decayed-HER ``m y + (1 - m) v_miss``); the learner knows no correction.  Decision: the actor
maximises the head, the surrogate the paper proposes to learn (section 3.3), so that the
correction acts on the policy; ``q_value`` (the diagnostic's Q) is the head too, and
``q_her_mean`` logs the plain critic.  Rows of a batch without a hook train both critics on the
same target.  The head has no target network: its targets come from Q'.
"""

from __future__ import annotations

import torch

from .ddpg import DDPG, Critic, DDPGConfig


class DDPGOnce(DDPG):
    def __init__(self, obs_dim, goal_dim, act_dim, max_u, gamma, cfg: DDPGConfig | None = None, **kw):
        super().__init__(obs_dim, goal_dim, act_dim, max_u, gamma, cfg, **kw)
        c = self.cfg
        self.critic_dh = Critic(obs_dim + goal_dim, act_dim, c.hidden, c.layers, max_u, c.precision == "bf16",
                                c.net_init)
        self.critic_opt = torch.optim.Adam([*self.critic.parameters(), *self.critic_dh.parameters()],
                                           lr=c.lr_critic, fused=True)

    @property
    def policy_critic(self):
        """The head: the actor maximises it and ``q_value`` reads it."""
        return self.critic_dh

    def update(self, batch) -> dict[str, float]:
        x, a, y = self.inputs_and_target(batch, corrected=False)  # the plain target
        hook = getattr(batch, "target", None)
        with torch.no_grad():
            y_dh = y if hook is None else hook(y)
        actor_loss = self.actor_backward(x)
        q, q_dh = self.critic(x, a), self.critic_dh(x, a)
        err = (q - y).pow(2) + (q_dh - y_dh).pow(2)
        weights = getattr(batch, "weight", None)
        critic_loss = err.mean() if weights is None else (err * torch.as_tensor(weights, dtype=torch.float32)).mean()
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.actor_opt.step()
        self.critic_opt.step()
        return {"critic_loss": float(critic_loss.detach()), "actor_loss": float(actor_loss.detach()),
                "q_mean": float(q_dh.detach().mean()), "q_her_mean": float(q.detach().mean()),
                "target_mean": float(y_dh.mean()), "target_her_mean": float(y.mean())}

    def state_dict(self) -> dict:
        return {**super().state_dict(), "critic_dh": self.critic_dh.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.critic_dh.load_state_dict(state["critic_dh"])
