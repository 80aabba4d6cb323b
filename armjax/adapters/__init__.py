"""Adapters exposing the armjax tasks to other RL stacks.

Each submodule imports its framework on import, so the frameworks stay
optional dependencies (`pip install armjax[bench]` for Gymnasium and SB3):

* `armjax.adapters.gymnasium`: Gymnasium `Env` / `VectorEnv` over the MuJoCo C
  batch; importing it registers one id per task (`armjax/ArmReach-v0`,
  `armjax/ArmReachObstacles-v0`, ...).
* `armjax.adapters.brax`: a Brax `Env` (MJX physics) for `brax.training`.
"""

from armjax import envs


def gymnasium_id(task: str) -> str:
    """`arm_reach_obstacles` -> `armjax/ArmReachObstacles-v0`."""
    return "armjax/" + "".join(part.capitalize() for part in task.split("_")) + "-v0"


# env ids for gymnasium.make -> armjax task names, one per registered task
GYMNASIUM_IDS: dict[str, str] = {gymnasium_id(name): name for name in envs.names()}

__all__ = ["GYMNASIUM_IDS", "gymnasium_id"]
