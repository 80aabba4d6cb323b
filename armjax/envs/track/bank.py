"""Banks of planned scenes, and what a tracking task reads of a plan.

A bank is planned ahead (`python -m armjax plan bank`: IK on the
Cartesian target, a joint-space plan, a B-spline timed by TOPP-RA). The
functions below are pure functions of a bank and a scene index: the plan's
reference at a control step, the features the policy sees of it, the
feedforward action, the policy's share, and the progress along the plan.

A bank is an `.npz` of arrays over its N scenes: `start`, `goal_qpos` (N, nq),
`target` (N, 3), `path` (N, T, nq) joint targets at each control step (the
last one repeated to T), `length` (N,) and, for obstacle tasks,
`obstacles/<field>` (N, slots, ...) as the env's reset draws them.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

OBSTACLE_FIELDS = ("center", "half_axis", "radius", "active", "capsule")


class Bank(NamedTuple):
    """Planned scenes, as arrays the compiled step indexes by scene."""

    start: jax.Array
    goal_qpos: jax.Array
    target: jax.Array
    path: jax.Array
    length: jax.Array
    obstacles: dict | None

    @property
    def size(self) -> int:
        return int(self.start.shape[0])


def save_bank(path: Path, arrays: dict) -> Path:
    """Writes a bank (`arrays` as `Bank`'s fields; obstacles a dict or None)."""
    flat = {k: np.asarray(v) for k, v in arrays.items() if k != "obstacles"}
    for k, v in (arrays.get("obstacles") or {}).items():
        flat[f"obstacles/{k}"] = np.asarray(v)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **flat)
    return Path(path)


def load_bank(path: str | Path, nq: int, slots: int, has_obstacles: bool) -> Bank:
    """The bank at `path`, checked against the task that plays it."""
    p = Path(path).expanduser()
    if not p.is_file():
        raise FileNotFoundError(f"env.track.bank={str(path)!r}: no such file; plan one with "
                                f"`python -m armjax plan bank -o {path}`")
    with np.load(p) as f:
        data = {k: f[k] for k in f.files}
    missing = {"start", "goal_qpos", "target", "path", "length"} - set(data)
    if missing:
        raise ValueError(f"env.track.bank={str(path)!r} lacks {sorted(missing)}: not a scene bank")
    n, t, q = data["path"].shape
    if q != nq or data["start"].shape != (n, nq):
        raise ValueError(f"env.track.bank={str(path)!r} plans {q} joints; this arm has {nq}")
    obstacles = {k[len("obstacles/"):]: jnp.asarray(v) for k, v in data.items() if k.startswith("obstacles/")}
    if has_obstacles and (not obstacles or obstacles["center"].shape[1] != slots):
        raise ValueError(f"env.track.bank={str(path)!r} has no obstacles for {slots} slots; this task has obstacles")
    return Bank(*(jnp.asarray(data[k], jnp.int32 if k == "length" else jnp.float32)
                  for k in ("start", "goal_qpos", "target", "path", "length")),
                obstacles=obstacles if has_obstacles else None)


def scene(bank: Bank, index: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, dict | None]:
    """(start, target, goal configuration, obstacles) of scene `index`."""
    obstacles = None if bank.obstacles is None else jax.tree.map(lambda x: x[index], bank.obstacles)
    return bank.start[index], bank.target[index], bank.goal_qpos[index], obstacles


def reference(bank: Bank, index: jax.Array, step: jax.Array) -> jax.Array:
    """The plan's joint target at control step `step` (its last one after the end)."""
    return bank.path[index, jnp.minimum(step, bank.path.shape[1] - 1)]


def features(bank: Bank, index: jax.Array, step: jax.Array, ctrl: jax.Array, step_size: jax.Array,
             lookahead: tuple[int, ...]) -> list[jax.Array]:
    """Per lookahead k: (plan at step + k − commanded targets) / (k · largest
    increment), the action that would be on the plan in k steps at constant
    speed (clipped to ±2); then the fraction of the plan's duration left."""
    out = [jnp.clip((reference(bank, index, step + k) - ctrl) / (k * step_size), -2.0, 2.0) for k in lookahead]
    left = 1.0 - jnp.minimum(step, bank.length[index]) / jnp.maximum(bank.length[index], 1)
    return out + [left[None].astype(jnp.float32)]


def feedforward(bank: Bank, index: jax.Array, step: jax.Array, ctrl: jax.Array, step_size: jax.Array) -> jax.Array:
    """The action (in [-1, 1]) that moves the commanded targets `ctrl` onto
    the plan's target of the next control step, as far as one step reaches."""
    return jnp.clip((reference(bank, index, step + 1) - ctrl) / step_size, -1.0, 1.0)


def residual_share(bank: Bank, index: jax.Array, step: jax.Array, fade: int | None, share: float = 1.0) -> jax.Array:
    """The weight of the policy's action on top of the feedforward: `share`
    until the plan's last target, then falling linearly to 0 over `fade` steps."""
    if fade is None:
        return jnp.full((), share, jnp.float32)
    return share * jnp.clip((bank.length[index] - 1 + fade - step) / fade, 0.0, 1.0).astype(jnp.float32)


def progress(bank: Bank, index: jax.Array, qpos: jax.Array) -> jax.Array:
    """How far along the plan the arm is: the index of its nearest waypoint
    (of the first `length`), as a fraction of the plan."""
    path = bank.path[index]
    length = bank.length[index]
    gap = jnp.linalg.norm(path - qpos, axis=-1)
    gap = jnp.where(jnp.arange(path.shape[0]) < length, gap, jnp.inf)
    return jnp.argmin(gap) / jnp.maximum(length - 1, 1)
