"""The task model's per-step arithmetic, compiled with Numba: the observation and the command.

`armjax.deploy.observe.TaskModel` builds the policy's observation and turns
its action into joint targets once a policy step, inside the robot's cycle.
In NumPy each is a dozen or two calls of ~1-3 us each, whatever the arrays'
size (on a loaded 2-core VM several times that); compiled, each is one call.
The arithmetic is NumPy's, operation for operation (the same float64 steps,
then one cast to float32), so the observation and the commands are the ones
the NumPy code made.

The kernels live in `armjax.deploy.kernels_numba`, imported (and Numba with
it) on first use, so importing `armjax.deploy` never pays for it; compiled
once, they are cached on disk next to it where it is writable.
"""

from __future__ import annotations

import functools

import numpy as np


# where each feature starts in the frame (`frame_offsets`); -1: not in this task's observation
FEATURES = ("qpos", "qvel", "ee", "to_target", "distance", "prev_action", "to_target_fine", "obstacle_position",
            "nearest_obstacle", "clearance", "link_clearance", "self_clearance", "plan", "plan_left", "qpos_turn")
# the scalars `observe` takes, in `scalars`' order
SCALARS = ("radius", "velocity_obs_scale", "target_fine_scale", "clearance_obs_scale")


def frame_offsets(layout: dict[str, slice]) -> np.ndarray:
    """(len(FEATURES),) int64: each feature's first index in the frame, -1 where absent."""
    return np.asarray([layout[f].start if f in layout else -1 for f in FEATURES], np.int64)


@functools.cache  # one import and tuple, not one a call inside the robot's cycle
def _kernels() -> tuple:
    from armjax.deploy import kernels_numba as k

    return k.observe, k.command


def observe(out: np.ndarray, static: np.ndarray, at: np.ndarray, q: np.ndarray, qvel: np.ndarray,
            prev_action: np.ndarray, ee: np.ndarray, target: np.ndarray, mid_half: np.ndarray, turns: np.ndarray,
            scalars: np.ndarray, link_slot: np.ndarray, centres: np.ndarray, used: np.ndarray, self_pairs: np.ndarray,
            plan: np.ndarray, lookahead: np.ndarray, step_size: np.ndarray, ctrl: np.ndarray, step: int) -> None:
    """One observation frame into `out` (frame_size,) float32: `static` (the
    scene's features), then each feature `at` (`frame_offsets`) says is
    there, as `TaskModel.observe` computes it (`turns`: the env's
    `turn_joints`). Absent parts take empty arrays."""
    _kernels()[0](out, static, at, q, qvel, prev_action, ee, target, mid_half, turns, scalars, link_slot, centres,
                  used, self_pairs, plan, lookahead, step_size, ctrl, step)


def command(ctrl: np.ndarray, action: np.ndarray, step_size: np.ndarray, lo: np.ndarray, hi: np.ndarray,
            share: float, reference: np.ndarray, feedforward: bool, guard: float | None, chain: tuple,
            pair_i: np.ndarray, pair_j: np.ndarray, pair_radius: np.ndarray) -> tuple[np.ndarray, bool]:
    """(clip(ctrl + applied · step_size, lo, hi), held): applied the action
    clipped to ±1 (with `feedforward`: share · it + the plan's clipped step to
    `reference`, clipped again), as `TaskModel.command`; `held` where the
    env's self-collision guard holds the arm: the new targets' self clearance
    (`chain`: `NumpyChain.kernel_args`, the checked pairs and their summed
    radii) under `guard` and under the current targets' (None: no guard)."""
    out = np.empty(ctrl.shape[0])
    held = _kernels()[1](ctrl, action, step_size, lo, hi, share, reference, feedforward,
                         np.nan if guard is None else float(guard), chain, pair_i, pair_j, pair_radius, out)
    return out, bool(held)
