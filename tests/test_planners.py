"""OMPL's planners on the env's checker, and the SciPy spline + TOPP-RA trajectory."""

import subprocess
import sys
import textwrap
import time

import jax
import numpy as np
import pytest

from armjax import scenes
from armjax.planning import CheckConfig, Checker, densify, follow, planners, trajectory

# held-out scene 2: the straight joint-space line is blocked, every planner here
# finds a way round within its time limit
EASY = 2


@pytest.fixture(scope="module")
def scene(obstacle_env):
    held = scenes.scene_set(obstacle_env, EASY + 1)
    return jax.tree.map(lambda x: x[EASY], held)


@pytest.fixture(scope="module")
def checker(obstacle_env, scene):
    return Checker(obstacle_env, scene.info["obstacles"])


def _ends(state):
    return np.asarray(state.physics.ctrl, np.float64), np.asarray(state.info["goal_qpos"], np.float64)


def _box(env):
    return np.asarray(env.joint_low, np.float64), np.asarray(env.joint_high, np.float64)


class Shell:
    """A checker without an env: everything is clear but a shell around `centre`
    (0.2 < |q - centre| < 0.6 rad), which walls the centre in."""

    config = CheckConfig()
    chunk = 64

    def __init__(self, centre):
        self.centre = np.asarray(centre)

    def free(self, q):
        d = np.linalg.norm(np.asarray(q) - self.centre, axis=1)
        return (d < 0.2) | (d > 0.6)

    def warm(self, nq):
        pass


@pytest.mark.parametrize("name", sorted(planners.PLANNERS))
def test_each_planner_finds_a_clear_path(obstacle_env, scene, checker, name):
    start, goal = _ends(scene)
    assert not checker.segment(start, goal)  # the scene needs a detour
    plan = planners.plan_path(obstacle_env, scene, planners.OMPLConfig(planner=name))
    assert plan.found
    assert np.allclose(plan.path[0], start, atol=1e-9) and np.allclose(plan.path[-1], goal, atol=1e-9)
    assert np.linalg.norm(np.diff(plan.path, axis=0), axis=1).max() <= checker.config.resolution + 1e-9
    assert checker.free(plan.path).all()
    # how long it took is benchmarks/planners.py's figure (the first planner here
    # also pays the checker's compile); the time limit's own test is below
    assert plan.iterations > 0 and plan.seconds > 0


def test_several_goals_reach_a_clear_one(obstacle_env, scene, checker):
    start, goal = _ends(scene)
    lo, hi = _box(obstacle_env)
    colliding = next(q for q in np.random.default_rng(0).uniform(lo, hi, (64, len(lo))) if not checker.free(q[None])[0])
    plan = planners.plan_path(obstacle_env, scene, goals=np.stack([colliding, goal]))
    assert plan.found and np.allclose(plan.path[-1], goal, atol=1e-9)


def test_a_goal_walled_in_is_no_plan_within_the_time_limit():
    lo, hi = np.full(6, -3.0), np.full(6, 3.0)
    goal = np.full(6, 1.0)
    config = planners.OMPLConfig(time_limit=0.3)
    t0 = time.perf_counter()
    assert planners.solve(Shell(goal), np.zeros(6), goal[None], lo, hi, config) is None
    assert time.perf_counter() - t0 < config.time_limit + 0.2
    # the wall is the only obstacle: a goal outside it is reached
    assert planners.solve(Shell(goal), np.zeros(6), -goal[None], lo, hi, config) is not None


def test_an_invalid_goal_or_start_is_no_plan_at_once(obstacle_env, scene, checker):
    start, _ = _ends(scene)
    lo, hi = _box(obstacle_env)
    colliding = next(q for q in np.random.default_rng(0).uniform(lo, hi, (64, len(lo))) if not checker.free(q[None])[0])
    checker.warm(len(lo))  # compiled before the clock
    for s, goals in ((start, colliding[None]), (start, (hi + 0.1)[None]), (colliding, start[None])):
        t0 = time.perf_counter()
        assert planners.solve(checker, s, goals, lo, hi) is None
        assert time.perf_counter() - t0 < 0.1
    plan = planners.plan_path(obstacle_env, scene, goals=colliding[None])
    assert not plan.found and plan.path.shape == (0, len(lo))


def test_bad_settings_are_clear_errors():
    with pytest.raises(ValueError, match="planning.ompl.planner='RRTsharp'; choose one of "
                                         "RRTConnect, RRTstar, InformedRRTstar, BITstar"):
        planners.OMPLConfig(planner="RRTsharp")
    with pytest.raises(ValueError, match="planning.ompl.seed=0"):
        planners.OMPLConfig(seed=0)
    with pytest.raises(ValueError, match="planning.ompl.simplify='all'"):
        planners.OMPLConfig(simplify="all")
    with pytest.raises(ValueError, match="planning.timing.velocity_scale=1.5"):
        trajectory.TimingConfig(velocity_scale=1.5)


@pytest.mark.parametrize("name", ["RRTConnect", "RRTstar"])
def test_a_fixed_seed_gives_the_same_path(obstacle_env, scene, checker, name):
    start, goal = _ends(scene)
    lo, hi = _box(obstacle_env)

    def path(seed, runs):
        config = planners.OMPLConfig(planner=name, seed=seed, runs=runs)
        return np.asarray(planners.solve(checker, start, goal[None], lo, hi, config))

    first = path(1, 1)
    assert np.array_equal(first, path(1, 1))
    other = path(100, 1)
    assert other.shape != first.shape or not np.array_equal(other, first)
    assert np.array_equal(path(1, 5), path(1, 5))  # the shortest of several runs too


def test_trajectory_keeps_the_limits_and_ends_at_rest(obstacle_env, scene):
    env, timing = obstacle_env, trajectory.TimingConfig()
    plan, traj = planners.plan_trajectory(env, scene, timing=timing)
    start, goal = _ends(scene)
    velocity = np.asarray(env.velocity_limits) * timing.velocity_scale
    assert np.allclose(np.diff(traj.t), env.config.ctrl_dt)
    assert np.allclose(traj.q[0], start, atol=1e-9) and np.allclose(traj.q[-1], goal, atol=1e-9)
    assert np.abs(traj.qd[[0, -1]]).max() < 1e-9
    assert (np.abs(traj.qd) <= velocity * (1 + 1e-6)).all()
    assert np.abs(traj.qdd).max() <= timing.acceleration * (1 + 1e-6)
    # the targets the env is given move within the limits between control steps too
    assert (np.abs(np.diff(traj.q, axis=0)) / traj.dt <= velocity * (1 + 1e-6)).all()
    actions = trajectory.to_actions(env, traj)
    step = np.asarray(env.velocity_limits) * env.config.ctrl_dt
    assert np.abs(actions).max() <= timing.velocity_scale + 1e-6
    assert np.allclose(start + actions.sum(0) * step, goal, atol=1e-6)
    # near the time-optimal: the slowest joint's distance at full speed is a lower bound
    assert traj.duration >= np.max(np.abs(goal - start) / velocity)


class Tube:
    """Clear within `width` rad of the polyline through `points`, blocked elsewhere."""

    config = CheckConfig()

    def __init__(self, points, width):
        self.points, self.width = np.asarray(points), width

    def free(self, q):
        a, b = self.points[:-1], self.points[1:]
        t = np.clip(np.einsum("nsk,sk->ns", q[:, None] - a, b - a) / np.sum((b - a) ** 2, 1), 0, 1)
        d = np.linalg.norm(q[:, None] - (a + t[..., None] * (b - a)), axis=2).min(1)
        return d <= self.width


def test_spline_recheck_tightens_then_falls_back_to_the_polyline():
    corner = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    loose = trajectory.smooth(Tube(corner, 1.0), corner)
    assert loose.smoothed and len(loose.pieces) == 1
    # 2 cm round the corner: the loosest control points (0.3 rad apart) cut it
    # by more, the tightest (0.075) do not
    assert not Tube(corner, 0.02).free(loose.path).all()
    tight = trajectory.smooth(Tube(corner, 0.02), corner)
    assert tight.smoothed and Tube(corner, 0.02).free(tight.path).all()
    none = trajectory.smooth(Tube(corner, 1e-6), corner)
    assert not none.smoothed and len(none.pieces) == 2
    assert np.allclose(none.path, densify(corner, Tube.config.resolution))


def test_a_polyline_trajectory_stops_at_its_corners(obstacle_env):
    corner = np.array([[0.0] * 6, [0.5, 0, 0, 0, 0, 0], [0.5, 0.5, 0, 0, 0, 0]])
    traj = trajectory.timed(obstacle_env, trajectory.smooth(Tube(corner, 1e-6), corner))
    at_corner = np.argmin(np.linalg.norm(traj.q - corner[1], axis=1))
    assert np.linalg.norm(traj.q[at_corner] - corner[1]) < 0.01 and np.abs(traj.qd[at_corner]).max() < 0.2
    assert np.allclose(traj.q[-1], corner[-1])


def test_spline_is_clamped_and_stays_in_the_hull():
    control = np.array([[0.0, 0.0], [1.0, 2.0], [2.0, -1.0], [3.0, 0.5], [4.0, 0.0]])
    curve = trajectory.clamped_spline(control)(np.linspace(0.0, 1.0, 101))
    assert np.allclose(curve[0], control[0]) and np.allclose(curve[-1], control[-1], atol=1e-9)
    assert (curve.min(0) >= control.min(0) - 1e-12).all() and (curve.max(0) <= control.max(0) + 1e-12).all()
    # a straight control polygon gives a straight curve
    line = trajectory.clamped_spline(np.linspace([0.0, 0.0], [1.0, 2.0], 6))(np.linspace(0.0, 1.0, 50))
    assert np.allclose(line[:, 1], 2 * line[:, 0])


def test_a_followed_plan_moves_the_targets_to_the_goal(obstacle_env, scene):
    start, goal = _ends(scene)
    plan = planners.plan_path(obstacle_env, scene)
    actions = follow(obstacle_env, scene, plan.path, speed=0.5)
    assert np.abs(actions).max() <= 0.5 + 1e-6
    step = np.asarray(obstacle_env.velocity_limits) * obstacle_env.config.ctrl_dt
    assert np.allclose(start + actions.sum(0) * step, goal, atol=1e-5)


def test_bad_check_settings_are_clear_errors(obstacle_env):
    with pytest.raises(ValueError, match="resolution=0"):
        CheckConfig(resolution=0)
    with pytest.raises(ValueError, match="margin=-0.1"):
        CheckConfig(margin=-0.1)
    with pytest.raises(ValueError, match="chunk=4"):
        Checker(obstacle_env, None, chunk=4)


def test_no_nanobind_leak_warnings_at_exit():
    script = textwrap.dedent(
        """
        import numpy as np
        from armjax.planning import CheckConfig, planners

        class Shell:
            config, chunk = CheckConfig(), 64
            def free(self, q):
                return np.linalg.norm(np.asarray(q) - 1.0, axis=1) > 0.5
            def warm(self, nq):
                pass

        for name in planners.PLANNERS:
            lo, hi = np.full(6, -3.0), np.full(6, 3.0)
            config = planners.OMPLConfig(planner=name, time_limit=0.5, improve_motions=20)
            assert planners.solve(Shell(), np.zeros(6), np.full((1, 6), 2.0), lo, hi, config) is not None
        """
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "nanobind" not in out.stderr + out.stdout
    # the control: a motion validator that holds its SpaceInformation (a cycle
    # through C++, which planners.py avoids) is reported, so the check can see one
    leak = textwrap.dedent(
        """
        from ompl import base as ob, geometric as og

        class Motions(ob.MotionValidator):
            def checkMotion(self, a, b):
                return True

        si = og.SimpleSetup(ob.RealVectorStateSpace(2)).getSpaceInformation()
        motions = Motions(si)
        motions.si = si
        si.setMotionValidator(motions)
        del si, motions
        """
    )
    assert "nanobind: leaked" in subprocess.run([sys.executable, "-c", leak], capture_output=True, text=True,
                                                timeout=60).stderr
