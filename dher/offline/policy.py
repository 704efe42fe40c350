"""An offline run's trained policy, to act with outside its trainer: what :func:`dher.load` and
``dher.learn_offline(...).predict`` give for an offline run.

The policy acts on what the env gives, as the run's own evaluation does:

- a plain env (``bc``, ``brac``, ``bcq``, ``bear`` on a D4RL file): the observation array;
- a goal env (a Minari dataset with the env's goal dicts): its dict observation, whose
  ``desired_goal`` is the goal (the flat ``[observation, desired_goal]`` the evaluation env gives
  is taken too);
- goal-conditioned on a plain env (``--goal-conditioned``, goals are states): the observation and
  ``goal=``, a state to reach, in the env's own units (:meth:`OfflinePolicy.example_goal` draws
  one of the evaluation's goals).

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

    @property
    def obs_dim(self) -> int:
        return int(self.mean.shape[0])

    def _norm(self, x: np.ndarray) -> np.ndarray:
        return ((x - self.mean) / self.std).astype(np.float32)

    def _inputs(self, observation: Any, goal: Any) -> tuple[np.ndarray, bool]:
        od = self.obs_dim
        if isinstance(observation, dict):
            if self.goals == "env" and goal is not None:
                raise ValueError("this policy takes the env's own goal (the observation's desired_goal): leave goal out")
            if "observation" not in observation:
                raise ValueError(f"a dict observation needs an 'observation' key, got {sorted(observation)}")
            obs = np.asarray(observation["observation"], np.float32)
            if self.goals == "env":
                if "desired_goal" not in observation:
                    raise ValueError("this policy is conditioned on the env's goal: the observation needs its "
                                     "'desired_goal'")
                goal = observation["desired_goal"]
            elif self.goals == "states" and goal is None and "desired_goal" in observation:
                goal = observation["desired_goal"]
        else:
            obs = np.asarray(observation, np.float32)
            if self.goals == "env":  # the flat [observation, desired_goal] of the evaluation env
                gd = int(self.g_mean.shape[0])
                if obs.shape[-1] != od + gd:
                    raise ValueError(f"this policy takes the env's goal dict, or a flat [observation, desired_goal] "
                                     f"of {od} + {gd} values; got {obs.shape[-1]}")
                if goal is not None:
                    raise ValueError("this policy takes the env's own goal (the observation's desired_goal): "
                                     "leave goal out")
                obs, goal = obs[..., :od], obs[..., od:]
        single = obs.ndim == 1
        obs = obs[None] if single else obs
        if obs.shape[-1] != od:
            raise ValueError(f"the policy takes {od}-dim observations, got {obs.shape[-1]}")
        if self.goals == "none":
            if goal is not None:
                raise ValueError(f"this {self.algo} policy is not goal-conditioned: leave goal out")
            return self._norm(obs), single
        if goal is None:
            raise ValueError("this policy is goal-conditioned on states: pass goal=... (a state to reach, in the env's "
                             "units; policy.example_goal() draws one of the evaluation's goals)")
        g = np.asarray(goal, np.float32)
        g = np.broadcast_to(g[None] if g.ndim == 1 else g, (len(obs), g.shape[-1]))
        want = od if self.goals == "states" else int(self.g_mean.shape[0])
        if g.shape[-1] != want:
            raise ValueError(f"the policy takes {want}-dim goals, got {g.shape[-1]}")
        g = self._norm(g) if self.goals == "states" else ((g - self.g_mean) / self.g_std).astype(np.float32)
        return np.concatenate([self._norm(obs), g], axis=1), single

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True,
                goal: Any = None) -> tuple[np.ndarray, None]:
        """``(action, None)`` as Stable-Baselines3's ``predict``, for one observation or a batch
        (``state`` and ``episode_start`` are accepted and unused); ``goal``: a state to reach, for a
        policy goal-conditioned on states."""
        if not deterministic:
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
