"""The reach tasks: `arm_reach`, with obstacles `arm_reach_obstacles`, over
the whole workspace `arm_reach_workspace`, and their variants.

One package per task family, in the style of MuJoCo Playground:
`config.py` (every setting and its default, one group per optional part),
`world.py` (the arm, its table and clearances), `scene.py` (start and
target), `observation.py` (named features), `rewards.py` (one function per
term, plus the scales) and `env.py` (`ArmReach`, the core). The optional
parts, each a real one or a null one chosen at construction: `obstacles.py`,
`self_collision.py`, `success.py`, `sim_to_real.py` and `plan.py` (none
here; `armjax.envs.track` follows one).
"""

from armjax.envs.reach.config import (OBSTACLE_SLOTS, TARGET_REGIONS, TASK_KEYS, ObstacleConfig, ReachConfig,
                                      RobustConfig, SelfCollisionConfig, SuccessConfig)
from armjax.envs.reach.env import ArmReach
from armjax.envs.reach.rewards import DEFAULT_REWARD_SCALES

__all__ = ["ArmReach", "DEFAULT_REWARD_SCALES", "OBSTACLE_SLOTS", "ObstacleConfig", "ReachConfig", "RobustConfig",
           "SelfCollisionConfig", "SuccessConfig", "TARGET_REGIONS", "TASK_KEYS"]
