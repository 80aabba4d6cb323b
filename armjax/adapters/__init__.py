"""Adapters exposing the armjax tasks to other RL stacks.

Each submodule imports its framework on import, so the frameworks stay
optional dependencies (`pip install armjax[bench]` for Gymnasium and SB3):

* `armjax.adapters.gymnasium`: Gymnasium `Env` / `VectorEnv` over the MuJoCo C
  batch; importing it registers `armjax/ArmReach-v0` and
  `armjax/ArmReachObstacles-v0`.
* `armjax.adapters.brax`: a Brax `Env` (MJX physics) for `brax.training`.
"""

# env ids for gymnasium.make -> armjax environment names
GYMNASIUM_IDS: dict[str, str] = {
    "armjax/ArmReach-v0": "arm_reach",
    "armjax/ArmReachObstacles-v0": "arm_reach_obstacles",
}

__all__ = ["GYMNASIUM_IDS"]
