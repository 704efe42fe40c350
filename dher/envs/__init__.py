"""Goal envs: any registered Gymnasium goal env made and described (:mod:`dher.envs.goal`), the
lean step of the Fetch tasks (:mod:`dher.envs.lean_fetch`) and the stochastic testbed
(:mod:`dher.envs.stochastic`)."""

from .goal import (DEFAULT_HORIZON, DEFAULT_REWARD_RANGE, POINT_ENV_ID, POINT_POSITIVE_ENV_ID, SUCCESS_KEYS, GoalEnvError,
                   GoalEnvSpec, PointGoalEnv, hand_reward_fn, import_env_module, make_env, parse_reward_range,
                   reward_range, split_env_id)

__all__ = ["DEFAULT_HORIZON", "DEFAULT_REWARD_RANGE", "POINT_ENV_ID", "POINT_POSITIVE_ENV_ID", "SUCCESS_KEYS",
           "GoalEnvError", "GoalEnvSpec", "PointGoalEnv", "hand_reward_fn", "import_env_module", "make_env",
           "parse_reward_range", "reward_range", "split_env_id"]
