"""Value-bias diagnostic (paper section 3.2, Figure 2): the critic's Q against the true return.

Every epoch, (s, a, g) pairs are drawn from the replay buffer as the updates draw theirs: the
HER sampler, the goal selector if any, the correction's resampling (so hindsight goals appear as
often as in the updates, and Filtered-HER's rejected goals not at all).  For each pair the simulator is put back
into the exact state it had at s (MuJoCo state of the Gymnasium-Robotics envs, the ego vehicle
and time of highway-env's parking, the point envs' state), the stored action a is executed,
then the current deterministic policy with goal g, for ``horizon`` steps (:func:`rollout_horizon`:
the episode length T by default, or long enough for ``gamma^H < 1e-3``, the horizon of the
infinite-horizon value that a critic bootstrapping through time limits learns).  The discounted
return of the rewards ``reward_fn(ag', g)`` is the Monte-Carlo value, compared with
``Q(s, g, a)``.  A rollout stops early only if the env reports ``terminated``.

The pairs are drawn from a generator of the diagnostic's own (the trainer's ``diag_rng``), and
every rollout starts from a restored state and ends before the next episode's reset, so a run
with the diagnostic learns exactly what it learns without it (tested, on the point env and on
MuJoCo).  Runs checkpointed before 2026-12-17 drew the pairs from the run's generator, so their
diagnostic did change their random stream; resumed, they keep doing so.

Simulator states are flat float64 vectors so that the replay buffer can keep one per step.
An env that knows its optimal values (``exact_q``, ``policy_stats``: ``dher/RiskyLine-v0``) also
gets the gap of Q to the exact optimal Q of each pair and statistics of its greedy policy.
"""

from __future__ import annotations

from typing import Callable

import numpy as np


class StateIO:
    """get / set the full simulator state of a supported env, and read its observation."""

    def __init__(self, env):
        self.env = env
        u = env.unwrapped
        self.kind = self._kind(u)
        if self.kind is None:
            raise ValueError(f"{type(u).__name__}: the value-bias diagnostic cannot restore its state")
        if self.kind == "mujoco":
            import mujoco

            self._mj = mujoco
            self.spec = (mujoco.mjtState.mjSTATE_FULLPHYSICS | mujoco.mjtState.mjSTATE_MOCAP_POS
                         | mujoco.mjtState.mjSTATE_MOCAP_QUAT)
            self._n = mujoco.mj_stateSize(u.model, self.spec)
            self.size = self._n + len(u.goal)
        elif self.kind == "parking":
            self.size = 9
        else:
            self.size = len(u.get_state())

    @staticmethod
    def _kind(u) -> str | None:
        if hasattr(u, "get_state") and hasattr(u, "set_state") and hasattr(u, "_obs"):
            return "point"
        if hasattr(u, "model") and hasattr(u, "data") and hasattr(u, "goal") and hasattr(u, "_get_obs"):
            return "mujoco"
        if type(u).__name__ == "ParkingEnv":
            return "parking"
        return None

    def get(self) -> np.ndarray:
        u = self.env.unwrapped
        if self.kind == "mujoco":
            s = np.empty(self._n)
            self._mj.mj_getState(u.model, u.data, s, self.spec)
            return np.concatenate([s, u.goal])
        if self.kind == "parking":
            v = u.vehicle
            return np.array([*v.position, v.heading, v.speed, float(v.crashed), *v.goal.position, u.time, u.steps],
                            np.float64)
        return u.get_state().astype(np.float64)

    def set(self, state: np.ndarray) -> dict:
        """Restore ``state``; returns the observation dict there."""
        u = self.env.unwrapped
        if self.kind == "mujoco":
            self._mj.mj_setState(u.model, u.data, np.asarray(state[: self._n], np.float64), self.spec)
            self._mj.mj_forward(u.model, u.data)
            u.goal = np.array(state[self._n:])
            return u._get_obs()
        if self.kind == "parking":
            v = u.vehicle
            v.position = np.array(state[0:2])
            v.heading, v.speed, v.crashed = float(state[2]), float(state[3]), bool(state[4])
            v.goal.position = np.array(state[5:7])
            u.time, u.steps = float(state[7]), int(state[8])
            return u.observation_type.observe()
        u.set_state(np.asarray(state))
        return u._obs()

    def step(self, action: np.ndarray):
        """Step the unwrapped env (no time-limit wrapper: the rollout sets its own horizon)."""
        return self.env.unwrapped.step(action)


def mc_return(
    io: StateIO,
    state: np.ndarray,
    first_action: np.ndarray,
    goal: np.ndarray,
    policy: Callable[[np.ndarray, np.ndarray], np.ndarray],
    reward_fn,
    gamma: float,
    horizon: int,
) -> float:
    """Discounted return of: restore ``state``, do ``first_action``, then follow ``policy`` with ``goal``."""
    io.set(state)
    ret, discount, action = 0.0, 1.0, first_action
    for _ in range(horizon):
        obs, _, terminated, _, _ = io.step(action)
        ret += discount * float(reward_fn(obs["achieved_goal"][None], goal[None], None)[0])
        discount *= gamma
        if terminated:
            break
        action = policy(obs["observation"][None], goal[None])[0]
    return ret


def rollout_horizon(setting: int, episode_length: int, gamma: float, tol: float = 1e-3) -> int:
    """Steps of a diagnostic rollout: ``setting`` steps; 0: ``episode_length``; -1: the least H
    with ``gamma^H < tol`` (at least ``episode_length``)."""
    if setting > 0:
        return setting
    if setting == 0 or gamma <= 0.0:
        return episode_length
    return max(episode_length, int(np.ceil(np.log(tol) / np.log(gamma))))


def value_bias(trainer, n_pairs: int, rng: np.random.Generator) -> dict[str, float]:
    """Mean Q, mean Monte-Carlo return and their gap over ``n_pairs`` replayed (s, a, g).

    Q is read in the env's reward units: a correction that multiplies the rewards by a fixed
    factor (ARCHER: real rows by lambda_real, relabelled ones by lambda_hindsight) has a critic
    on that scale, so each pair's Q is divided by its row's factor (``reward_scale``), and the
    critic's own mean is logged as ``diag_q_critic``."""
    buf, io = trainer.buffer, trainer.state_io
    batch = trainer.diagnostic_batch(n_pairs, rng)
    critic = trainer.agent.q_value(batch.obs, batch.g, batch.actions)
    scale = trainer.correction.reward_scale(batch)
    q = critic if scale is None else critic / scale
    states = buf.states[batch.episode, batch.t]
    horizon = rollout_horizon(trainer.cfg.diagnostic_horizon, trainer.spec.horizon, trainer.gamma)
    rets = np.array([
        mc_return(io, states[i], batch.actions[i], batch.g[i], trainer.agent.act, trainer.spec.reward_fn,
                  trainer.gamma, horizon)
        for i in range(n_pairs)
    ])
    rel = batch.relabelled
    out = {"diag_q": float(q.mean()), "diag_return": float(rets.mean()), "diag_gap": float((q - rets).mean())}
    if scale is not None:
        out["diag_q_critic"] = float(critic.mean())
    u = io.env.unwrapped
    if hasattr(u, "exact_q"):  # an env that knows its optimal values (dher/RiskyLine-v0)
        exact = np.array([u.exact_q(states[i], batch.actions[i], batch.g[i], trainer.gamma) for i in range(n_pairs)])
        ok = np.isfinite(exact)
        if ok.any():
            out["diag_exact"] = float(exact[ok].mean())
            out["diag_gap_exact"] = float((q[ok] - exact[ok]).mean())
            if (ok & rel).any():
                out["diag_gap_exact_hindsight"] = float((q[ok & rel] - exact[ok & rel]).mean())
        out.update(u.policy_stats(trainer.agent.act, trainer.agent.q_value, trainer.gamma))
    if rel.any():
        out["diag_gap_hindsight"] = float((q[rel] - rets[rel]).mean())
    if (~rel).any():
        out["diag_gap_original"] = float((q[~rel] - rets[~rel]).mean())
    return out
