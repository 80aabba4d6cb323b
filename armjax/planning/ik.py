"""Goal configurations from Cartesian targets: batched damped-least-squares IK.

The planners need a joint-space goal, and a user has a Cartesian target.
`solve_ik` runs damped least squares on the env's own forward kinematics and
Jacobian (`env.chain`) from many random restarts at once (a fixed number of
iterations, clipped to the joint limits each one), then keeps the restarts
that end within `tolerance` of the target and clear the world by `margin`
(table, obstacles) and themselves by `self_margin`, the checks `checker.Checker`
makes. Close solutions count once; the rest come nearest-the-start first.

    result = solve_ik(env, targets, obstacles, start=q0, key=key)  # (T, 3) targets
    result.reachable       # (T,) bool
    result.qpos[:, 0]      # the nearest goal, NaN where unreachable

A target no restart gets within tolerance of is `OUT_OF_REACH`; one reached
only by colliding configurations is `COLLIDING`. Neither gets a goal: their
`qpos` rows are NaN and `valid` is False. All of it is jitted (one compile
per env, config and argument structure) and `solve_ik_target` vmaps.
"""

from __future__ import annotations

import enum
import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from armjax.envs.base import Env
from armjax.planning.config import IKConfig


class IKOutcome(enum.IntEnum):
    """Per target: why there is, or is not, a goal configuration."""

    REACHED = 0  # at least one collision-free configuration within tolerance
    OUT_OF_REACH = 1  # no restart came within tolerance (beyond the arm, or the restarts missed it)
    COLLIDING = 2  # some restarts came within tolerance, none of them collision-free


class IKResult(NamedTuple):
    """Goal configurations per target, best first; leading axes are the targets'."""

    outcome: jax.Array  # (...,) int32, an `IKOutcome`
    qpos: jax.Array  # (..., solutions, nq); NaN rows where not valid
    valid: jax.Array  # (..., solutions) bool
    error: jax.Array  # (..., solutions) m from the target; inf where not valid
    clearance: jax.Array  # (..., solutions) m from table and obstacles; -inf where not valid
    best_error: jax.Array  # (...,) m: the closest any restart came, collision-free or not

    @property
    def reachable(self) -> jax.Array:
        return self.outcome == IKOutcome.REACHED

    @property
    def goal(self) -> jax.Array:
        """(..., nq) the first solution: nearest the start where one was given; NaN if none."""
        return self.qpos[..., 0, :]


def _spread(n: int, d: int) -> np.ndarray:
    """(n, d) points of the R_d sequence in [0, 1)^d: i·α mod 1 with α the powers
    of the root of x^(d+1) = x + 1. Low-discrepancy in any dimension, without
    the correlated coordinates a Halton set has in 6-D at a few dozen points."""
    g = 2.0
    for _ in range(60):  # fixed-point iteration to the root, converged well before 60
        g = (1.0 + g) ** (1.0 / (d + 1))
    alpha = g ** -np.arange(1.0, d + 1)
    return (np.arange(1.0, n + 1)[:, None] * alpha) % 1.0


def _seeds(env: Env, key: jax.Array, start: jax.Array | None, restarts: int) -> jax.Array:
    """(restarts, nq) initial configurations spread evenly over the joint limits;
    the start (if any) is the first, so a target near the arm's own pose is
    reached by the smallest move."""
    lo, hi = env.joint_low, env.joint_high
    # a low-discrepancy set shifted by one random offset (mod 1): restarts
    # cover the joint box more evenly than independent draws, and a key costs
    # one (nq,) draw (threefry over every restart added 1.5 s CPU to the
    # compile on the 2-core CPU)
    u = (_spread(restarts, lo.shape[0]) + jax.random.uniform(key, lo.shape)) % 1.0
    q = lo + (hi - lo) * u
    return q if start is None else q.at[0].set(jnp.clip(start, lo, hi))


def _dls_step(env: Env, config: IKConfig, target: jax.Array, q: jax.Array) -> jax.Array:
    """One damped-least-squares step of one configuration toward the target."""
    e = target - env.chain.ee_pos(q)
    jac = env.chain.ee_jacobian(q)
    jjt = jac @ jac.T + config.damping**2 * jnp.eye(jac.shape[0])
    dq = jac.T @ jnp.linalg.solve(jjt, e)
    # far from the target the linearisation is poor: cap the step's length
    norm = jnp.linalg.norm(dq)
    dq = dq * jnp.minimum(1.0, config.max_step / jnp.maximum(norm, 1e-12))
    return jnp.clip(q + dq, env.joint_low, env.joint_high)


def descend(env: Env, config: IKConfig, target: jax.Array, q0: jax.Array) -> jax.Array:
    """(R, nq) restarts → (R, nq) after `config.iterations` DLS steps each."""
    step = jax.vmap(functools.partial(_dls_step, env, config, target))
    return jax.lax.fori_loop(0, config.iterations, lambda _, q: step(q), q0)


def _assess(env: Env, config: IKConfig, target: jax.Array, q: jax.Array,
            obstacles: dict | None) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Per restart: position error, world clearance, and whether both are within bounds."""
    error = jnp.linalg.norm(jax.vmap(env.chain.ee_pos)(q) - target, axis=-1)
    clearance = jax.vmap(env.collision_margin, in_axes=(0, None))(q, obstacles)
    own = jax.vmap(env.self_clearance)(q)
    ok = (error <= config.tolerance) & (clearance >= config.margin) & (own >= config.self_margin)
    return error, clearance, ok


def _distinct(q: jax.Array, ok: jax.Array, distinct: float) -> jax.Array:
    """The `ok` rows (taken in order) that are not within `distinct` of an earlier kept one."""
    near = jnp.linalg.norm(q[:, None] - q[None], axis=-1) < distinct

    def keep(kept: jax.Array, i: jax.Array) -> tuple[jax.Array, None]:
        return kept.at[i].set(ok[i] & ~jnp.any(kept & near[i])), None

    kept, _ = jax.lax.scan(keep, jnp.zeros_like(ok), jnp.arange(q.shape[0]))
    return kept


def _outcome(error: jax.Array, ok: jax.Array, tolerance: float) -> jax.Array:
    near = jnp.where((error <= tolerance).any(), IKOutcome.COLLIDING, IKOutcome.OUT_OF_REACH)
    return jnp.where(ok.any(), IKOutcome.REACHED, near).astype(jnp.int32)


def solve_ik_target(env: Env, config: IKConfig, target: jax.Array, obstacles: dict | None,
                    start: jax.Array | None, key: jax.Array) -> IKResult:
    """One target (3,): the pure, vmappable core of `solve_ik`."""
    q = descend(env, config, target, _seeds(env, key, start, config.restarts))
    error, clearance, ok = _assess(env, config, target, q, obstacles)
    # nearest the start first (the planner's shortest move); with no start,
    # the widest clearance first
    cost = -clearance if start is None else jnp.linalg.norm(q - start, axis=-1)
    order = jnp.argsort(jnp.where(ok, cost, jnp.inf), stable=True)
    q, error, clearance, ok = q[order], error[order], clearance[order], ok[order]
    kept = _distinct(q, ok, config.distinct)
    pick = jnp.argsort(~kept, stable=True)[: config.solutions]  # kept rows first, in order
    valid = kept[pick]
    return IKResult(
        outcome=_outcome(error, ok, config.tolerance),
        qpos=jnp.where(valid[:, None], q[pick], jnp.nan),
        valid=valid,
        error=jnp.where(valid, error[pick], jnp.inf),
        clearance=jnp.where(valid, clearance[pick], -jnp.inf),
        best_error=error.min(),
    )


@functools.lru_cache(maxsize=8)
def _batched(env: Env, config: IKConfig, shared_obstacles: bool) -> Callable[..., IKResult]:
    """solve_ik_target over (T, 3) targets, compiled once per env, config and argument structure."""

    def run(targets: jax.Array, obstacles: dict | None, start: jax.Array | None, key: jax.Array) -> IKResult:
        # per-target keys by index, so a target's seeds do not depend on the batch size
        keys = jax.vmap(functools.partial(jax.random.fold_in, key))(jnp.arange(targets.shape[0]))
        one = functools.partial(solve_ik_target, env, config)
        return jax.vmap(one, in_axes=(0, None if shared_obstacles else 0, 0, 0))(targets, obstacles, start, keys)

    return jax.jit(run)


def solve_ik(env: Env, targets: jax.Array, obstacles: dict | None = None, start: jax.Array | None = None, *,
             config: IKConfig = IKConfig(), key: jax.Array) -> IKResult:
    """Goal configurations for one target (3,) or a batch (T, 3).

    `obstacles`: the scene's (`state.info["obstacles"]`, batched along the
    targets or one set for all), required by envs with obstacles. `start`:
    (nq,) or (T, nq), seeds one restart and orders the solutions by joint-space
    distance from it."""
    if obstacles is None and getattr(env, "has_obstacles", False):
        raise ValueError("this env has obstacles: pass the scene's (state.info['obstacles'])")
    targets = jnp.asarray(targets, jnp.float32)
    if targets.shape[-1] != 3 or targets.ndim not in (1, 2):
        raise ValueError(f"targets of shape {targets.shape}: need (3,) or (T, 3)")
    single = targets.ndim == 1
    batch = targets.reshape(-1, 3)
    if start is not None:
        start = jnp.broadcast_to(jnp.asarray(start, jnp.float32), (batch.shape[0], env.joint_low.shape[0]))
    shared = obstacles is not None and (single or obstacles["center"].ndim == 2)
    result = _batched(env, config, shared)(batch, obstacles, start, key)
    return jax.tree.map(lambda x: x[0], result) if single else result
