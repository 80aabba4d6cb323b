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
from collections.abc import Callable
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

    def __post_init__(self) -> None:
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
        # a few batch sizes, a few compiles; one configuration on its own (OMPL's
        # per-state callback) costs half the padded batch's call
        size = 1 if n == 1 else max(16, 1 << (n - 1).bit_length())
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


def _pad(x: np.ndarray, k: int) -> np.ndarray:
    # NumPy float32: the jitted check takes it as is, where jnp.asarray's cast is a dispatch of its own
    return np.asarray(np.concatenate([x, np.repeat(x[-1:], k - len(x), 0)]) if len(x) < k else x, np.float32)


def _clear(env: Env, margin: float) -> Callable[[jax.Array, dict | None], jax.Array]:
    """(N, nq), obstacles → (N,) bool: the configurations that keep the margin
    from the world and do not touch themselves."""

    def free(q: jax.Array, obs: dict | None) -> jax.Array:
        return (env.collision_margin(q, obs) >= margin) & (env.self_clearance(q) >= 0.0)

    return jax.vmap(free, in_axes=(0, None))


@functools.lru_cache(maxsize=8)
def _free_fn(env: Env, margin: float) -> Callable[[jax.Array, dict | None], jax.Array]:
    return jax.jit(_clear(env, margin))


@functools.lru_cache(maxsize=8)
def _edges_fn(env: Env, margin: float, points: int) -> Callable[[jax.Array, jax.Array, dict | None], jax.Array]:
    t = jnp.linspace(0.0, 1.0, points)
    clear = _clear(env, margin)

    def one(a: jax.Array, b: jax.Array, obs: dict | None) -> jax.Array:
        return jnp.all(clear(a + t[:, None] * (b - a), obs))

    return jax.jit(jax.vmap(one, in_axes=(0, 0, None)))


class _Tree:
    """An RRT* tree in preallocated storage; a node's cost is its path length from the root."""

    def __init__(self, root: np.ndarray, capacity: int):
        self.nodes = np.zeros((capacity, len(root)))
        self.nodes[0] = root
        self.cost = np.zeros(capacity)
        self.parent: list[int] = [-1]
        self.children: list[list[int]] = [[]]

    def __len__(self) -> int:
        return len(self.parent)

    def add(self, q: np.ndarray, parent: int, cost: float) -> int:
        k = len(self.parent)
        self.nodes[k] = q
        self.parent.append(parent)
        self.cost[k] = cost
        self.children.append([])
        self.children[parent].append(k)
        return k

    def reparent(self, j: int, new_parent: int, new_cost: float) -> None:
        self.children[self.parent[j]].remove(j)
        self.parent[j] = new_parent
        self.children[new_parent].append(j)
        delta = new_cost - self.cost[j]
        stack = [j]
        while stack:  # the subtree's costs move with it
            k = stack.pop()
            self.cost[k] += delta
            stack.extend(self.children[k])

    def path_to(self, k: int) -> list[np.ndarray]:
        """Copies of the configurations from the root to node `k`."""
        path = []
        while k != -1:
            path.append(self.nodes[k].copy())
            k = self.parent[k]
        return path[::-1]


@dataclasses.dataclass
class _Best:
    """The node the cheapest known solution leaves the tree from, straight to the goal."""

    node: int | None = None
    cost: float = np.inf
    found_at: int | None = None  # the iteration of the first solution


def _sample(rng: np.random.Generator, goal: np.ndarray, lo: np.ndarray, hi: np.ndarray,
            box: tuple[np.ndarray, np.ndarray], config: PlannerConfig) -> np.ndarray:
    # one draw chooses: the goal with probability goal_bias, else the box with
    # probability box_probability
    r = rng.random()
    if r < config.goal_bias:
        return goal
    in_box = r < config.goal_bias + (1 - config.goal_bias) * config.box_probability
    return rng.uniform(*box) if in_box else rng.uniform(lo, hi)


def _steer(tree: _Tree, sample: np.ndarray, step: float) -> tuple[np.ndarray, int]:
    """The point at most `step` from the node nearest the sample towards it, and that node."""
    nodes = tree.nodes[: len(tree)]
    nearest = int(np.argmin(np.linalg.norm(nodes - sample, axis=1)))
    direction = sample - nodes[nearest]
    length = np.linalg.norm(direction)
    return (sample if length <= step else nodes[nearest] + direction * (step / length)), nearest


def _near(tree: _Tree, new: np.ndarray, nearest: int, reach: float,
          neighbours: int) -> tuple[np.ndarray, np.ndarray]:
    """The candidate parents of `new` (node indices) and every node's distance to it."""
    dist = np.linalg.norm(tree.nodes[: len(tree)] - new, axis=1)
    near = np.argsort(dist)[:neighbours]
    # the node it was steered from stays a candidate even beyond `reach`
    return near[dist[near] <= max(reach, dist[nearest]) + 1e-9], dist


def _choose_parent(checker: Checker, tree: _Tree, new: np.ndarray, near: np.ndarray,
                   dist: np.ndarray) -> tuple[int, float, np.ndarray] | None:
    """The candidate with the cheapest clear edge to `new`, the cost through it, and
    which candidates' edges are clear; None where none is."""
    if len(near) == 0:
        return None
    ok = checker.edges(tree.nodes[near], np.repeat(new[None], len(near), 0))
    if not ok.any():
        return None
    through = tree.cost[near] + dist[near]
    through[~ok] = np.inf
    return int(near[np.argmin(through)]), through.min(), ok


def _rewire(tree: _Tree, k: int, clear: np.ndarray, dist: np.ndarray) -> None:
    """Hang the nodes `clear` (with a checked edge to node k) from k where that is cheaper."""
    for j in clear:
        if j != tree.parent[k] and tree.cost[k] + dist[j] < tree.cost[j] - 1e-12:
            tree.reparent(int(j), k, tree.cost[k] + dist[j])


def _extend(checker: Checker, tree: _Tree, sample: np.ndarray, reach: float,
            config: PlannerConfig) -> tuple[int, np.ndarray] | None:
    """One RRT* step towards `sample`: the new node's index and configuration, or None."""
    new, nearest = _steer(tree, sample, config.step)
    near, dist = _near(tree, new, nearest, reach, config.neighbours)
    choice = _choose_parent(checker, tree, new, near, dist)
    if choice is None:
        return None
    parent, cost, ok = choice
    k = tree.add(new, parent, cost)
    # edge checks are symmetric: the clear parent candidates are the clear rewiring ones
    _rewire(tree, k, near[ok], dist)
    return k, new


def _connect_goal(checker: Checker, tree: _Tree, best: _Best, k: int, new: np.ndarray,
                  goal: np.ndarray, step: float, it: int) -> None:
    """Take node k (configuration `new`) as the best solution where its straight goal edge
    is clear and cheaper, then bring the best cost up to date."""
    to_goal = np.linalg.norm(goal - new)
    if to_goal <= step and tree.cost[k] + to_goal < best.cost and checker.segment(new, goal):
        best.node, best.cost = k, tree.cost[k] + to_goal
        best.found_at = best.found_at or it
    if best.node is not None:
        # rewiring may have lowered the best node's cost since
        best.cost = tree.cost[best.node] + np.linalg.norm(goal - tree.nodes[best.node])


def rrt_star(checker: Checker, start: np.ndarray, goal: np.ndarray, lo: np.ndarray, hi: np.ndarray,
             config: PlannerConfig) -> tuple[list[np.ndarray] | None, int, int]:
    """The cheapest tree path start → goal found (None if none), iterations, tree size."""
    rng = np.random.default_rng(config.seed)
    box = (np.maximum(lo, np.minimum(start, goal) - config.box_margin),
           np.minimum(hi, np.maximum(start, goal) + config.box_margin))
    tree = _Tree(start, config.max_iterations + 2)
    best = _Best()
    reach = min(config.radius, config.step)  # edges longer than `step` go unchecked
    it = 0
    for it in range(1, config.max_iterations + 1):
        grown = _extend(checker, tree, _sample(rng, goal, lo, hi, box, config), reach, config)
        if grown is None:
            continue
        _connect_goal(checker, tree, best, *grown, goal, config.step, it)
        if best.node is not None and it - best.found_at >= config.improve_iterations:
            break
    if best.node is None:
        return None, it, len(tree)
    return tree.path_to(best.node) + [goal], it, len(tree)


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
