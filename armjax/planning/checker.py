"""The collision check every planner here uses, and the path helpers around it.

The check is the environment's own analytic capsule distances
(`Env.collision_margin`: obstacles and table, by `margin`; `Env.self_clearance`:
the links among themselves), jitted and batched: a call takes up to `chunk`
configurations, so it compiles for a handful of sizes once per env and margin.

    checker = Checker(env, state.info["obstacles"], CheckConfig())
    checker.free(q)                     # (N, nq) -> (N,) bool
    checker.segment(a, b)               # a straight joint-space segment, every `resolution` rad
    actions = follow(env, state, path)  # joint-target increments per control step along a path

OMPL searches (`planners`), `shortcut` cuts the corners of its path, and
`trajectory.smooth` fits a re-checked spline; all return a `Plan`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import numpy as np

from armjax.envs.base import Env, State
from armjax.planning.config import CheckConfig


class Plan(NamedTuple):
    found: bool
    path: np.ndarray  # (M, nq) dense, collision-checked configurations from start to goal
    waypoints: np.ndarray  # (K, nq) the shortcut path the spline follows
    iterations: int  # the planner's motion checks
    nodes: int  # its state checks
    seconds: float
    smoothed: bool  # False where the spline failed its check and the polyline stands


class Checker:
    """Batched collision checks for one scene (its obstacles), compiled once per env and
    margin. No call takes more than `chunk` configurations, so that the jitted check
    compiles for a handful of sizes (1, 16, ..., chunk), where a first plan would
    otherwise compile every size its long segments need: longer batches go in chunks,
    a straight segment coarse to fine, stopping at the first collision."""

    def __init__(self, env: Env, obstacles: dict | None, config: CheckConfig = CheckConfig(), chunk: int = 64):
        if chunk < 16:
            raise ValueError(f"chunk={chunk}: must be >= 16")
        # on the device once, not converted again on every call
        self.obstacles = None if obstacles is None else jax.device_put(obstacles)
        self.config = config
        self.chunk = chunk
        self._free = _free_fn(env, config.margin)

    def free(self, q: np.ndarray) -> np.ndarray:
        """(N, nq) → (N,) bool: the configurations that keep the margin."""
        if len(q) > self.chunk:
            return np.concatenate([self.free(q[i : i + self.chunk]) for i in range(0, len(q), self.chunk)])
        n = len(q)
        # a few batch sizes, a few compiles; one configuration on its own (OMPL's
        # per-state callback) costs half the padded batch's call
        size = 1 if n == 1 else max(16, 1 << (n - 1).bit_length())
        return np.asarray(self._free(_pad(q, size), self.obstacles))[:n]

    def segment(self, a: np.ndarray, b: np.ndarray) -> bool:
        """A straight segment of any length, checked every `resolution` rad."""
        return all(self.free(batch).all() for batch in segment_batches(a, b, self.config.resolution, self.chunk))

    def warm(self, nq: int) -> None:
        """Compile every size it calls (a first plan would spend its time limit compiling)."""
        size = 1
        while size <= self.chunk:
            self.free(np.zeros((size, nq)))
            size = 16 if size == 1 else size * 2


def segment_batches(a: np.ndarray, b: np.ndarray, resolution: float, chunk: int) -> list[np.ndarray]:
    """The configurations every `resolution` rad from a to b (both included), in
    batches of at most `chunk`, coarse to fine: the first batch spans the whole
    segment every few points, so a blocked one mostly fails on its first call."""
    n = max(2, int(math.ceil(np.linalg.norm(b - a) / resolution)) + 1)
    points = np.linspace(a, b, n)
    stride = int(math.ceil(n / chunk))
    return [points[k::stride] for k in range(stride)]


def _pad(x: np.ndarray, k: int) -> np.ndarray:
    # NumPy float32: the jitted check takes it as is, where jnp.asarray's cast is a dispatch of its own
    return np.asarray(np.concatenate([x, np.repeat(x[-1:], k - len(x), 0)]) if len(x) < k else x, np.float32)


@functools.lru_cache(maxsize=8)
def _free_fn(env: Env, margin: float) -> Callable[[jax.Array, dict | None], jax.Array]:
    """(N, nq), obstacles → (N,) bool: the configurations that keep the margin
    from the world and do not touch themselves."""

    def free(q: jax.Array, obs: dict | None) -> jax.Array:
        return (env.collision_margin(q, obs) >= margin) & (env.self_clearance(q) >= 0.0)

    return jax.jit(jax.vmap(free, in_axes=(0, None)))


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


def densify(points: np.ndarray, spacing: float) -> np.ndarray:
    """Points along the polyline, no two consecutive ones farther apart than `spacing`."""
    out = [points[0]]
    for a, b in zip(points[:-1], points[1:]):
        m = max(1, int(math.ceil(np.linalg.norm(b - a) / spacing)))
        out += [a + (b - a) * (i / m) for i in range(1, m + 1)]
    return np.asarray(out)


def follow(env: Env, state: State, path: np.ndarray, speed: float = 0.5) -> np.ndarray:
    """Actions (steps, nq) that move the joint targets along `path` (from the
    state's commanded configuration) at `speed` × the joints' velocity limits."""
    step = np.asarray(env.velocity_limits, np.float64) * env.config.ctrl_dt * speed
    # progress in control steps: each segment takes as long as its slowest joint needs
    seg = np.max(np.abs(np.diff(path, axis=0)) / step, axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = int(math.ceil(s[-1]))
    targets = np.stack([np.interp(np.linspace(0, s[-1], n + 1), s, path[:, j]) for j in range(path.shape[1])], 1)
    targets[0] = np.asarray(state.physics.ctrl)
    return np.clip(np.diff(targets, axis=0) / (step / speed), -1.0, 1.0)
