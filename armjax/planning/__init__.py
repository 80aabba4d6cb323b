"""Planning in joint space around the obstacles, from Cartesian goals.

- `rrt`: the hand-written RRT*, shortcuts, a cubic B-spline, and the
  batched collision checker every planner here uses (the env's own analytic
  capsule distances: table, obstacles, the arm itself).
- `ik`: goal configurations from Cartesian targets, batched damped least
  squares from many restarts, kept only where collision-free; unreachable
  targets are reported, never solved wrongly.
"""

from armjax.planning.ik import IKConfig, IKOutcome, IKResult, solve_ik, solve_ik_target
from armjax.planning.rrt import (
    Checker,
    Plan,
    PlannerConfig,
    bspline,
    densify,
    follow,
    plan_path,
    rrt_star,
    shortcut,
)

__all__ = ["Checker", "Plan", "PlannerConfig", "bspline", "densify", "follow", "plan_path", "rrt_star", "shortcut",
           "IKConfig", "IKOutcome", "IKResult", "solve_ik", "solve_ik_target"]
