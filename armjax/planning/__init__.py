"""Planning in joint space around the obstacles, from Cartesian goals.

- `rrt`: the hand-written RRT*, shortcuts, a cubic B-spline, and the
  batched collision checker every planner here uses (the env's own analytic
  capsule distances: table, obstacles, the arm itself).
"""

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

__all__ = ["Checker", "Plan", "PlannerConfig", "bspline", "densify", "follow", "plan_path", "rrt_star", "shortcut"]
