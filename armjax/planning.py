"""Joint-space planning around the obstacles: RRT*, shortcuts, a cubic B-spline.

A classical baseline for the learned obstacle policy, and a fallback where a
scene needs a guaranteed-clear path. The planner runs on the host (NumPy);
its collision checks are the environment's own analytic capsule distances
(`Env.collision_margin`: obstacles and table), jitted and batched so that a
tree step checks every candidate edge in one call.

    plan = plan_path(env, state)            # one scene (an env state)
    actions = follow(env, state, plan.path) # joint-target increments per control step

`benchmarks/planner.py` plays the planned paths in the held-out obstacle
scenes next to the policy's figures.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from armjax.envs.base import Env, State


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    # m: every checked configuration clears obstacles and table by this much;
    # the arm trails its targets, so the margin also covers the tracking error
    # (benchmarks/planner.py, 40 held-out scenes at half speed: 1 cm gave
    # collisions, 2 cm none)
    margin: float = 0.02
    step: float = 0.3  # rad: longest tree edge (Euclidean in joint space)
    resolution: float = 0.02  # rad between the checked configurations along an edge
    goal_bias: float = 0.1  # probability of sampling the goal
    # rad: the rewiring neighbourhood of RRT*, at most `step` (the longest
    # edge the batched check covers)
    radius: float = 0.9
    neighbours: int = 32  # at most this many of them (one compiled batch size)
    max_iterations: int = 4000
    # after the first solution, keep improving it this many iterations
    improve_iterations: int = 300
    # samples come from the box around start and goal grown by this much
    # (rad, within the joint limits), else from the whole joint range
    box_margin: float = 1.0
    box_probability: float = 0.8
    spline_samples: int = 200
    seed: int = 0

    def __post_init__(self):
        for name in ("margin", "step", "resolution", "radius"):
            if getattr(self, name) < 0 or (name != "margin" and getattr(self, name) == 0):
                raise ValueError(f"{name}={getattr(self, name)}: must be > 0")
        if not 0 <= self.goal_bias < 1:
            raise ValueError(f"goal_bias={self.goal_bias}: must be in [0, 1)")


class Plan(NamedTuple):
    found: bool
    path: np.ndarray  # (M, nq) dense, collision-checked configurations from start to goal
    waypoints: np.ndarray  # (K, nq) the shortcut tree path the spline follows
    iterations: int
    nodes: int
    seconds: float
    smoothed: bool  # False where the spline failed its check and the polyline stands


class Checker:
    """Batched collision checks for one scene (its obstacles), compiled once per env."""

    def __init__(self, env: Env, obstacles: dict | None, config: PlannerConfig):
        self.obstacles = obstacles
        self.config = config
        self._edge_points = int(math.ceil(config.step / config.resolution)) + 1
        self._free = _free_fn(env, config.margin)
        self._edges = _edges_fn(env, config.margin, self._edge_points)

    def free(self, q: np.ndarray) -> np.ndarray:
        """(N, nq) → (N,) bool: the configurations that keep the margin."""
        n = len(q)
        size = max(16, 1 << (n - 1).bit_length())  # a few batch sizes, a few compiles
        return np.asarray(self._free(_pad(q, size), self.obstacles))[:n]

    def edges(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(N, nq) × (N, nq) → (N,) bool for straight edges no longer than `step`,
        padded to the batch size `neighbours` so that every call is one compile."""
        n, k = len(a), self.config.neighbours
        out = np.zeros(n, bool)
        for i in range(0, n, k):
            pa, pb = _pad(a[i : i + k], k), _pad(b[i : i + k], k)
            out[i : i + k] = np.asarray(self._edges(pa, pb, self.obstacles))[: min(k, n - i)]
        return out

    def segment(self, a: np.ndarray, b: np.ndarray) -> bool:
        """A straight segment of any length, checked at `resolution`."""
        n = max(2, int(math.ceil(np.linalg.norm(b - a) / self.config.resolution)) + 1)
        return bool(self.free(np.linspace(a, b, n)).all())


def _pad(x: np.ndarray, k: int) -> jax.Array:
    return jnp.asarray(np.concatenate([x, np.repeat(x[-1:], k - len(x), 0)]) if len(x) < k else x, jnp.float32)


def _clear(env: Env, margin: float):
    """(N, nq), obstacles → (N,) bool: the configurations that keep the margin."""
    return jax.vmap(lambda q, obs: env.collision_margin(q, obs) >= margin, in_axes=(0, None))


@functools.lru_cache(maxsize=8)
def _free_fn(env: Env, margin: float):
    return jax.jit(_clear(env, margin))


@functools.lru_cache(maxsize=8)
def _edges_fn(env: Env, margin: float, points: int):
    t = jnp.linspace(0.0, 1.0, points)
    clear = _clear(env, margin)

    def one(a, b, obs):
        return jnp.all(clear(a + t[:, None] * (b - a), obs))

    return jax.jit(jax.vmap(one, in_axes=(0, 0, None)))


def rrt_star(checker: Checker, start: np.ndarray, goal: np.ndarray, lo: np.ndarray, hi: np.ndarray,
             config: PlannerConfig) -> tuple[list[np.ndarray] | None, int, int]:
    """The cheapest tree path start → goal found (None if none), iterations, tree size."""
    rng = np.random.default_rng(config.seed)
    box_lo = np.maximum(lo, np.minimum(start, goal) - config.box_margin)
    box_hi = np.minimum(hi, np.maximum(start, goal) + config.box_margin)
    nodes = np.zeros((config.max_iterations + 2, len(start)))
    nodes[0] = start
    cost = np.zeros(len(nodes))
    parent = [-1]
    children: list[list[int]] = [[]]
    best, best_cost, found_at = None, np.inf, None
    reach = min(config.radius, config.step)  # edges longer than `step` go unchecked

    def reparent(j: int, new_parent: int, new_cost: float) -> None:
        children[parent[j]].remove(j)
        parent[j] = new_parent
        children[new_parent].append(j)
        delta = new_cost - cost[j]
        stack = [j]
        while stack:  # the subtree's costs move with it
            k = stack.pop()
            cost[k] += delta
            stack.extend(children[k])

    it = 0
    for it in range(1, config.max_iterations + 1):
        n = len(parent)
        r = rng.random()
        if r < config.goal_bias:
            sample = goal
        else:
            in_box = r < config.goal_bias + (1 - config.goal_bias) * config.box_probability
            sample = rng.uniform(box_lo, box_hi) if in_box else rng.uniform(lo, hi)
        d = np.linalg.norm(nodes[:n] - sample, axis=1)
        nearest = int(np.argmin(d))
        direction = sample - nodes[nearest]
        length = np.linalg.norm(direction)
        new = sample if length <= config.step else nodes[nearest] + direction * (config.step / length)
        dn = np.linalg.norm(nodes[:n] - new, axis=1)
        near = np.argsort(dn)[: config.neighbours]
        near = near[dn[near] <= max(reach, dn[nearest]) + 1e-9]
        if len(near) == 0:
            continue
        ok = checker.edges(nodes[near], np.repeat(new[None], len(near), 0))
        if not ok.any():
            continue
        through = cost[near] + dn[near]
        through[~ok] = np.inf
        p = int(near[np.argmin(through)])
        k = n
        nodes[k] = new
        parent.append(p)
        cost[k] = through.min()
        children.append([])
        children[p].append(k)
        for j, good in zip(near, ok):  # rewire through the new node where cheaper
            if good and j != p and cost[k] + dn[j] < cost[j] - 1e-12:
                reparent(int(j), k, cost[k] + dn[j])
        to_goal = np.linalg.norm(goal - new)
        if to_goal <= config.step and cost[k] + to_goal < best_cost and checker.segment(new, goal):
            best, best_cost = k, cost[k] + to_goal
            found_at = found_at or it
        if best is not None:
            # rewiring may have lowered the best node's cost since
            best_cost = cost[best] + np.linalg.norm(goal - nodes[best])
            if it - found_at >= config.improve_iterations:
                break
    if best is None:
        return None, it, len(parent)
    path = [goal]
    k = best
    while k != -1:
        path.append(nodes[k].copy())
        k = parent[k]
    return path[::-1], it, len(parent)


def shortcut(checker: Checker, path: list[np.ndarray]) -> np.ndarray:
    """Greedy shortcuts: from each kept point, jump to the farthest one in plain sight."""
    out, i = [path[0]], 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not checker.segment(path[i], path[j]):
            j -= 1
        out.append(path[j])
        i = j
    return np.asarray(out)


def bspline(control: np.ndarray, samples: int) -> np.ndarray:
    """A clamped uniform cubic B-spline through the first and last control points."""
    k = 3
    n = len(control)
    if n <= k:
        return np.linspace(control[0], control[-1], samples) if n == 2 else control
    knots = np.concatenate([np.zeros(k), np.linspace(0.0, 1.0, n - k + 1), np.ones(k)])
    u = np.linspace(0.0, 1.0, samples)
    u[-1] = 1.0 - 1e-12
    basis = np.zeros((samples, n + k))  # Cox–de Boor, degree 0 upward
    for i in range(len(knots) - 1):
        basis[:, i] = (knots[i] <= u) & (u < knots[i + 1])
    for d in range(1, k + 1):
        nxt = np.zeros_like(basis)
        for i in range(len(knots) - d - 1):
            left = knots[i + d] - knots[i]
            right = knots[i + d + 1] - knots[i + 1]
            a = (u - knots[i]) / left * basis[:, i] if left > 0 else 0.0
            b = (knots[i + d + 1] - u) / right * basis[:, i + 1] if right > 0 else 0.0
            nxt[:, i] = a + b
        basis = nxt
    return basis[:, :n] @ control


def densify(points: np.ndarray, spacing: float) -> np.ndarray:
    """Points along the polyline, no two consecutive ones farther apart than `spacing`."""
    out = [points[0]]
    for a, b in zip(points[:-1], points[1:]):
        m = max(1, int(math.ceil(np.linalg.norm(b - a) / spacing)))
        out += [a + (b - a) * (i / m) for i in range(1, m + 1)]
    return np.asarray(out)


def plan_path(env: Env, state: State, config: PlannerConfig = PlannerConfig()) -> Plan:
    """A clear path from the commanded configuration of one env `state` to its goal configuration."""
    t0 = time.perf_counter()
    obstacles = state.info.get("obstacles")
    checker = Checker(env, obstacles, config)
    start = np.asarray(state.physics.ctrl, np.float64)
    goal = np.asarray(state.info["goal_qpos"], np.float64)
    lo, hi = (np.asarray(env.model.jnt_range[:, i], np.float64) for i in (0, 1))
    tree_path, iterations, nodes = rrt_star(checker, start, goal, lo, hi, config)
    if tree_path is None:
        empty = np.zeros((0, len(start)))
        return Plan(False, empty, empty, iterations, nodes, time.perf_counter() - t0, False)
    waypoints = shortcut(checker, tree_path)
    # a spline over densified control points stays near the (clear) polyline;
    # where it still cuts a corner into the margin, tighter control points
    path, smoothed = densify(waypoints, config.resolution), False
    for spacing in (config.step, config.step / 2, config.step / 4):
        curve = bspline(densify(waypoints, spacing), config.spline_samples)
        dense = densify(curve, config.resolution)
        if checker.free(dense).all():
            path, smoothed = dense, True
            break
    return Plan(True, path, waypoints, iterations, nodes, time.perf_counter() - t0, smoothed)


def follow(env: Env, state: State, path: np.ndarray, speed: float = 0.5) -> np.ndarray:
    """Actions (steps, nq) that move the joint targets along `path` (from the
    state's commanded configuration) at `speed` × the joints' velocity limits."""
    step = np.asarray(env.config.velocity_limits, np.float64) * env.config.ctrl_dt * speed
    # progress in control steps: each segment takes as long as its slowest joint needs
    seg = np.max(np.abs(np.diff(path, axis=0)) / step, axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = int(math.ceil(s[-1]))
    targets = np.stack([np.interp(np.linspace(0, s[-1], n + 1), s, path[:, j]) for j in range(path.shape[1])], 1)
    targets[0] = np.asarray(state.physics.ctrl)
    return np.clip(np.diff(targets, axis=0) / (step / speed), -1.0, 1.0)
