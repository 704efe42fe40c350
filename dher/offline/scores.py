"""D4RL-normalised scores (Fu et al. 2020): ``100 * (return - random) / (expert - random)``.

The D4RL reference returns are those of D4RL's ``infos.py`` for the v2 locomotion datasets
(Fu et al. 2020, D4RL).  Scores on locally generated data must be labelled as such, never
as D4RL scores: :func:`normalized_score` also takes locally measured random / expert returns.
"""

from __future__ import annotations

import numpy as np

D4RL_REF = {
    "hopper": (-20.272305, 3234.3),
    "halfcheetah": (-280.178953, 12135.0),
    "walker2d": (1.629008, 4592.3),
}


#: D4RL's dataset subsets of the locomotion tasks.
SUBSETS = ("random", "medium", "expert", "medium-replay", "medium-expert", "full-replay")


def reference_task(env: str | None) -> str | None:
    """The D4RL task whose reference returns score ``env``: a task name (``hopper``), a Gymnasium
    env id (``Hopper-v5``), a D4RL dataset name (``hopper-medium-replay-v2``) or a Minari id
    (``D4RL/hopper/medium-v2``); None for another (``hopper-sparse-v0`` too: no D4RL subset)."""
    if not isinstance(env, str):
        return None
    import re

    tasks, subsets = "|".join(D4RL_REF), "|".join(SUBSETS)
    parts = env.lower().split("/")
    for i, part in enumerate(parts):  # a segment that is the task, with a subset and a version or neither
        m = re.fullmatch(rf"({tasks})(?:-({subsets}))?(?:-v\d+)?", part)
        rest = parts[i + 1:]  # a Minari id's subset segment (D4RL/hopper/medium-v2), or nothing
        if m and (not rest or (len(rest) == 1 and m.group(2) is None
                               and re.fullmatch(rf"(?:{subsets})(?:-v\d+)?", rest[0]))):
            return m.group(1)
    return None


def normalized_score(returns, env: str | None = None, random_return: float | None = None,
                     expert_return: float | None = None) -> np.ndarray:
    """Scores of ``returns``; reference returns from ``env`` (D4RL's) unless both local ones are
    given.  One local reference alone is refused (it would be silently replaced by D4RL's)."""
    if (random_return is None) != (expert_return is None):
        given, missing = ("random_return", "expert_return") if expert_return is None else ("expert_return",
                                                                                             "random_return")
        raise ValueError(f"{given} given without {missing}: local references go in pairs"
                         + (f" (D4RL's for {env!r} are used only when neither is given)" if env is not None else ""))
    if random_return is None:
        task = reference_task(env)
        if task is None:
            raise ValueError(f"no D4RL reference returns for {env!r}: dher holds D4RL's v2 locomotion ones, "
                             f"{', '.join(sorted(D4RL_REF))} (an env id such as Hopper-v5 or a dataset name such "
                             "as hopper-medium-v2 names its task); give random_return= and expert_return= for "
                             "another task")
        random_return, expert_return = D4RL_REF[task]
    if expert_return == random_return:
        raise ValueError("expert and random returns are equal: the score is undefined")
    return 100.0 * (np.asarray(returns, np.float64) - random_return) / (expert_return - random_return)


def summarize(final_scores_per_seed) -> tuple[float, float]:
    """Mean and (population) standard deviation over seeds of final (not best) scores."""
    x = np.asarray(final_scores_per_seed, np.float64)
    return float(x.mean()), float(x.std())
