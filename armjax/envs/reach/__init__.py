"""The reach tasks: `arm_reach` and, with obstacles, `arm_reach_obstacles`.

One package per task family, in the style of MuJoCo Playground:
`config.py` (every setting and its default), `rewards.py` (one function
per term, plus the scales), `scene.py` (start, target, obstacles and the
clearances), `observation.py` (named features), `track.py` (scene banks
of planned trajectories and their features, for `arm_track`) and `env.py`
(the environment that wires them together).
"""

from armjax.envs.reach.config import TARGET_REGIONS, TASK_KEYS, ReachConfig
from armjax.envs.reach.env import ArmReach
from armjax.envs.reach.rewards import DEFAULT_REWARD_SCALES
from armjax.envs.reach.scene import OBSTACLE_SLOTS

__all__ = ["ArmReach", "DEFAULT_REWARD_SCALES", "OBSTACLE_SLOTS", "ReachConfig", "TARGET_REGIONS", "TASK_KEYS"]
