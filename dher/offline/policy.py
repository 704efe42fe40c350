"""An offline run's trained policy, to act with outside its trainer: what :func:`dher.load` and
``dher.learn_offline(...).predict`` give for an offline run.

The policy acts on what the env gives, as the run's own evaluation does:

- not goal-conditioned (``bc``, ``brac``, ``bcq``, ``bear``): the env's observation, an array or,
  from a goal env, its dict, flattened to ``[observation, desired_goal]`` as the evaluation env
  flattens it;
- goal-conditioned on the env's own goals (a Minari dataset with the env's goal dicts): the
  dict, whose ``desired_goal`` is the goal (or the same flattened array);
- goal-conditioned on states (``--goal-conditioned`` on data without goals): the observation as
  above and ``goal=``, a state to reach in the same flattened units
  (:meth:`OfflinePolicy.example_goal` draws one of the evaluation's goals).

It normalises its input with the statistics of the run's dataset (kept with the policy), and
returns actions in the env's box.  BRAC and behaviour cloning act deterministically (the policy's
mean); BCQ and BEAR pick the best of sampled candidate actions, as they do in their evaluation.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch


@dataclasses.dataclass
class OfflinePolicy:
    """A trained offline learner with the normalisation it was trained under."""

    agent: Any
    algo: str
    mean: np.ndarray  # the state statistics of the dataset
    std: np.ndarray
    goals: str  # "none", "states" (goals are normalised states) or "env" (the env's desired goals)
    g_mean: np.ndarray | None = None  # "env": the achieved goals' statistics
    g_std: np.ndarray | None = None
    goal_pool: np.ndarray | None = None  # "states": the evaluation's goals, normalised

    @classmethod
    def of(cls, trainer) -> "OfflinePolicy":
        rep = trainer.replay
        if trainer.dataset_goals:
            return cls(trainer.agent, trainer.cfg.algo, rep.mean, rep.std, "env", rep.g_mean, rep.g_std)
        if trainer.cfg.goal_conditioned:
            return cls(trainer.agent, trainer.cfg.algo, rep.mean, rep.std, "states", goal_pool=rep.goal_pool)
        return cls(trainer.agent, trainer.cfg.algo, rep.mean, rep.std, "none")

    def inputs_state(self, x_dim: int, act_dim: int, max_u: float) -> dict:
        """What acting needs besides the weights, as plain values and tensors (a checkpoint's
        ``policy_inputs``): :meth:`from_checkpoint` rebuilds the policy from it, without the dataset."""
        def t(a):
            return None if a is None else torch.as_tensor(np.asarray(a, np.float32))

        return {"algo": self.algo, "goals": self.goals, "mean": t(self.mean), "std": t(self.std),
                "g_mean": t(self.g_mean), "g_std": t(self.g_std), "goal_pool": t(self.goal_pool),
                "x_dim": int(x_dim), "act_dim": int(act_dim), "max_u": float(max_u)}

    @classmethod
    def from_checkpoint(cls, state: dict, saved: dict) -> "OfflinePolicy | None":
        """The policy an offline checkpoint holds (its weights, and the inputs it was trained on),
        with ``saved`` its config in today's field names (``dher.offline.train.stored_config``);
        None for a checkpoint written before the inputs were kept (its dataset then gives them)."""
        from .agents import OfflineAgentConfig, make_agent

        io = state.get("policy_inputs")
        if not isinstance(io, dict):
            return None
        missing = [f.name for f in dataclasses.fields(OfflineAgentConfig) if f.name not in saved]
        if missing:  # an acting field at its default would act otherwise, with no weight to say so
            raise ValueError(f"the checkpoint's config lacks the learner's fields {missing}")
        acfg = OfflineAgentConfig(**{f.name: saved[f.name] for f in dataclasses.fields(OfflineAgentConfig)})

        def a(key):
            return None if io.get(key) is None else np.asarray(io[key], np.float32)

        mean = a("mean")
        agent = make_agent(io["algo"], io["x_dim"], int(mean.shape[0]), io["act_dim"], io["max_u"], acfg)
        agent.load_state_dict(state["agent"])
        return cls(agent, io["algo"], mean, a("std"), io["goals"], a("g_mean"), a("g_std"), a("goal_pool"))

    @property
    def obs_dim(self) -> int:
        return int(self.mean.shape[0])

    def _norm(self, x: np.ndarray) -> np.ndarray:
        return ((x - self.mean) / self.std).astype(np.float32)

    def _inputs(self, observation: Any, goal: Any) -> tuple[np.ndarray, bool]:
        od = self.obs_dim
        if isinstance(observation, dict):
            from ..envs.goal import goal_dict_arrays

            o, d = goal_dict_arrays(observation, "a dict observation is a goal env's, with 'observation' and "
                                                 "'desired_goal'")
            if self.goals == "env":
                obs, env_goal = o, d
            else:  # the evaluation env's flattening of a goal env: [observation, desired_goal]
                obs, env_goal = np.concatenate([o, d], axis=-1), None
        else:
            obs, env_goal = np.asarray(observation, np.float32), None
            if self.goals == "env":  # the flat [observation, desired_goal] of the evaluation env
                gd = int(self.g_mean.shape[0])
                if obs.ndim == 0 or obs.shape[-1] != od + gd:
                    raise ValueError(f"this policy takes the env's goal dict, or a flat [observation, desired_goal] "
                                     f"of {od} + {gd} values; got {obs.shape[-1] if obs.ndim else 'a scalar'}")
                obs, env_goal = obs[..., :od], obs[..., od:]
        if obs.ndim not in (1, 2):
            raise ValueError(f"an observation is one {od}-dim vector or a batch of them, got shape {obs.shape}")
        if not np.all(np.isfinite(obs)):
            raise ValueError("the observation holds NaN or inf (the policy would answer NaN actions)")
        single = obs.ndim == 1
        obs = obs[None] if single else obs
        if obs.shape[-1] != od:
            raise ValueError(f"the policy takes {od}-dim observations, got {obs.shape[-1]}")
        if self.goals == "none":
            if goal is not None:
                raise ValueError(f"this {self.algo} policy is not goal-conditioned: leave goal out")
            return self._norm(obs), single
        if self.goals == "env":
            if goal is not None:
                raise ValueError("this policy takes the env's own goal (the observation's desired_goal): leave goal out")
            g, want = env_goal, int(self.g_mean.shape[0])
        else:
            if goal is None:
                raise ValueError("this policy is goal-conditioned on states: pass goal=... (a state to reach, in the "
                                 "observation's units; policy.example_goal() draws one of the evaluation's goals)")
            g, want = np.asarray(goal, np.float32), od
        g = g[None] if g.ndim == 1 else g
        if g.ndim != 2 or g.shape[-1] != want:
            raise ValueError(f"the policy takes {want}-dim goals (one, or one per observation), got shape {g.shape}")
        if len(g) not in (1, len(obs)):
            raise ValueError(f"{len(g)} goals for {len(obs)} observations: give one goal, or one per observation")
        g = np.broadcast_to(g, (len(obs), want))
        g = self._norm(g) if self.goals == "states" else ((g - self.g_mean) / self.g_std).astype(np.float32)
        return np.concatenate([self._norm(obs), g], axis=1), single

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True,
                goal: Any = None) -> tuple[np.ndarray, None]:
        """``(action, None)`` as Stable-Baselines3's ``predict``, for one observation or a batch
        (``state`` and ``episode_start`` are accepted and unused); ``goal``: a state to reach, for a
        policy goal-conditioned on states."""
        if not deterministic:  # as SB3's deterministic=False would sample: refused, never silently ignored
            raise ValueError("predict gives the learner's evaluation action; deterministic=False has no meaning here")
        x, single = self._inputs(observation, goal)
        a = self.agent.act(torch.as_tensor(x)).numpy()
        return (a[0] if single else a), None

    def example_goal(self, seed: int = 0) -> np.ndarray:
        """One of the goals the run's evaluation draws (a state of a high-return episode of the
        dataset), in the env's units; only for a policy goal-conditioned on states."""
        if self.goals != "states":
            raise ValueError("only a policy goal-conditioned on states draws its goals (a goal env gives its own)")
        g = self.goal_pool[np.random.default_rng(seed).integers(len(self.goal_pool))]
        return (g * self.std + self.mean).astype(np.float32)
