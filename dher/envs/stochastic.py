"""A goal env whose transitions are random, so that hindsight relabelling is biased, with its
exact optimal values (``dher/RiskyLine-v0``).

In a deterministic env the next state does not depend on the goal, so the one-step HER target
is an exact Bellman sample for any relabelled goal.  Here a risky move has a random outcome, and
relabelling with the achieved goal picks its lucky outcomes: among replayed (s, jump, g) whose
goal g is where the jump happened to land, the jump looks far more reliable than it is.

The env: integer cells 0..N on a line (N = 10); the agent starts on a random cell and must reach
a random other goal cell, and stay there.  The action a in [-1, 1]^2 means:

- ``a[1] > 0.5``: a jump of D = 3 cells in the direction of ``sign(a[0])`` (right for 0), which
  lands with probability p = 0.25 and otherwise falls into a pit (position -1) that nothing
  leaves until the episode ends;
- otherwise a safe walk: one cell right if ``a[0] > 1/3``, left if ``a[0] < -1/3``, else stay.

Positions are clipped to [0, N].  Observation: the position; achieved goal: the position; the
reward of a step is 0 when the new position is the goal and -1 otherwise (the sparse reward of
Fetch); episodes end by the 20-step time limit only, gamma = 1 - 1/20.  The optimal policy never
jumps (tested: value iteration gives every jump a lower value than the best walk, in every cell
and for every goal), while HER's relabelled jumps all come from jumps that landed: after a fall
no later state lies on the line, so the relabelled (s, jump, s +- 3) always show the jump
reaching its goal at once, whose true value is about (1 - p) (-1 / (1 - gamma)) = -15.

:func:`q_table` computes the optimal Q of every (cell, action kind) for a goal by value iteration
(the infinite-horizon value that a critic bootstrapping through time limits learns),
:meth:`RiskyLineEnv.exact_q` the optimal value of a replayed (state, action) and
:func:`optimal_success` the probability that the optimal policy is on the goal at the last step.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

RISKY_ENV_ID = "dher/RiskyLine-v0"
#: action kinds, the columns of :func:`q_table`
KINDS = ("left", "stay", "right", "jump_left", "jump_right")
PIT = -1


class RiskyLineEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, n: int = 10, jump: int = 3, p_jump: float = 0.25):
        self.n, self.jump, self.p_jump = n, jump, p_jump
        box = gym.spaces.Box(float(PIT), float(n), shape=(1,), dtype=np.float64)
        self.observation_space = gym.spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box})
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._pos, self._goal = 0, 1

    # ------------------------------------------------------------------ the rules
    @staticmethod
    def kind(action) -> int:
        """The index in :data:`KINDS` of a continuous action."""
        a = np.asarray(action, np.float64)
        if a[1] > 0.5:
            return 4 if a[0] >= 0 else 3
        return 2 if a[0] > 1 / 3 else 0 if a[0] < -1 / 3 else 1

    def outcomes(self, pos: int, kind: int) -> list[tuple[int, float]]:
        """(next position, probability) of an action kind at ``pos`` (-1: the pit)."""
        if pos == PIT:
            return [(PIT, 1.0)]
        clip = lambda x: int(min(max(x, 0), self.n))  # noqa: E731
        if kind < 3:
            return [(clip(pos + kind - 1), 1.0)]
        d = self.jump if kind == 4 else -self.jump
        return [(clip(pos + d), self.p_jump), (PIT, 1.0 - self.p_jump)]

    def compute_reward(self, achieved_goal, desired_goal, info=None) -> np.ndarray:
        d = np.abs(np.asarray(achieved_goal, np.float64) - np.asarray(desired_goal, np.float64))[..., 0]
        return ((d <= 0.5).astype(np.float32) - 1.0)  # NaN is a failure

    # ------------------------------------------------------------------ gym API
    def _obs(self) -> dict[str, np.ndarray]:
        p = np.array([float(self._pos)])
        return {"observation": p, "achieved_goal": p.copy(), "desired_goal": np.array([float(self._goal)])}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._pos = int(self.np_random.integers(self.n + 1))
        self._goal = int((self._pos + 1 + self.np_random.integers(self.n)) % (self.n + 1))  # another cell
        return self._obs(), {"is_success": 0.0}

    def step(self, action):
        kind = self.kind(action)
        cells, probs = zip(*self.outcomes(self._pos, kind))
        self._pos = cells[0] if len(cells) == 1 else cells[int(self.np_random.random() >= probs[0])]
        obs = self._obs()
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"]))
        return obs, reward, False, False, {"is_success": float(reward == 0.0), "jumped": float(kind >= 3)}

    def get_state(self) -> np.ndarray:
        return np.array([float(self._pos), float(self._goal)])

    def set_state(self, state: np.ndarray) -> None:
        self._pos, self._goal = int(round(state[0])), int(round(state[1]))

    def exact_q(self, state: np.ndarray, action: np.ndarray, goal: np.ndarray, gamma: float) -> float:
        """The optimal Q of (state, action) for ``goal`` (infinite horizon); a goal off the line
        (the pit, a relabelled goal of a fallen episode) is not a task: NaN."""
        pos, g = int(round(state[0])), int(round(float(np.asarray(goal).flat[0])))
        if not 0 <= g <= self.n:
            return float("nan")
        return float(q_table(self, g, gamma)[pos, self.kind(action)])

    def policy_stats(self, act, q_value, gamma: float) -> dict[str, float]:
        """The deterministic policy on every (cell, other goal) of the line: the share of jumps
        (the optimal policy has none), its critic's Q of its own action against the optimal
        Q of that action and the optimal value V*."""
        cells = np.arange(self.n + 1)
        s, g = np.meshgrid(cells, cells, indexing="ij")
        keep = s != g
        s, g = s[keep].astype(np.float64)[:, None], g[keep].astype(np.float64)[:, None]
        a = act(s, g)
        kinds = np.array([self.kind(x) for x in a])
        q = q_value(s, g, a)
        q_star = np.array([q_table(self, int(gi), gamma)[int(si), k] for si, gi, k in zip(s[:, 0], g[:, 0], kinds)])
        v_star = np.array([q_table(self, int(gi), gamma)[int(si)].max() for si, gi in zip(s[:, 0], g[:, 0])])
        return {"diag_jump_share": float((kinds >= 3).mean()), "diag_policy_q": float(q.mean()),
                "diag_policy_q_exact": float(q_star.mean()), "diag_v_star": float(v_star.mean())}


_Q_CACHE: dict = {}


def q_table(env: RiskyLineEnv, goal: int, gamma: float, tol: float = 1e-12) -> np.ndarray:
    """Optimal ``Q[cell, kind]`` for ``goal`` by value iteration: ``Q = E[r(s') + gamma V(s')]``,
    ``r = 0`` on the goal, else -1; V = max over kinds.  Row ``n + 1`` (index -1) is the pit."""
    key = (env.n, env.jump, env.p_jump, goal, gamma)
    if key in _Q_CACHE:
        return _Q_CACHE[key]
    cells = list(range(env.n + 1)) + [PIT]  # the pit is the last row, so q[PIT] indexes it
    trans = [[env.outcomes(s, k) for k in range(len(KINDS))] for s in cells]
    r = np.array([0.0 if c == goal else -1.0 for c in cells])
    v = np.zeros(len(cells))
    while True:
        q = np.array([[sum(p * (r[s2] + gamma * v[s2]) for s2, p in trans[i][k]) for k in range(len(KINDS))]
                      for i in range(len(cells))])
        v_new = q.max(1)
        if np.max(np.abs(v_new - v)) < tol:
            _Q_CACHE[key] = q
            return q
        v = v_new


def optimal_success(env: RiskyLineEnv, start: int, goal: int, steps: int, gamma: float) -> float:
    """Probability that the optimal (greedy in :func:`q_table`) policy is on the goal after
    ``steps`` steps from ``start``."""
    q = q_table(env, goal, gamma)
    dist = np.zeros(env.n + 2)  # index -1: the pit
    dist[start] = 1.0
    for _ in range(steps):
        nxt = np.zeros_like(dist)
        for i in np.flatnonzero(dist):
            s = PIT if i == env.n + 1 else int(i)
            for s2, p in env.outcomes(s, int(q[s].argmax())):
                nxt[s2] += dist[i] * p
        dist = nxt
    return float(dist[goal])


if RISKY_ENV_ID not in gym.registry:
    gym.register(RISKY_ENV_ID, entry_point="dher.envs.stochastic:RiskyLineEnv", max_episode_steps=20)
