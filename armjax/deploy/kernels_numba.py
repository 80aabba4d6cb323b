"""`armjax.deploy.kernels`' compiled code (Numba): imported on first use.

Module-level functions, so that Numba's on-disk cache serves every later
process (`armjax.clearance_numba` says why).
"""

import numba
import numpy as np

from armjax.clearance_numba import chain_points, segment_gaps

njit = numba.njit(cache=True, nogil=True, error_model="numpy")


@njit
def _clip(x: float, lo: float, hi: float) -> float:
    # np.clip's minimum(maximum(x, lo), hi): NaN stays NaN
    return x if x != x else min(max(x, lo), hi)


@njit
def _base(out, at, q, qvel, prev_action, ee, target, mid_half, turns, s):
    r = s[0]
    for a in range(mid_half.shape[1]):
        out[at[0] + a] = (q[a] - mid_half[0, a]) / mid_half[1, a]
    for a in range(qvel.shape[0]):
        out[at[1] + a] = np.tanh(qvel[a] / s[1])
    sq = 0.0
    for i in range(3):
        d = target[i] - ee[i]
        out[at[2] + i] = ee[i] / r
        out[at[3] + i] = d / r
        sq += d * d
        if at[6] >= 0:
            out[at[6] + i] = np.tanh(d / s[2])
    out[at[4]] = np.sqrt(sq) / r
    for a in range(prev_action.shape[0]):
        out[at[5] + a] = prev_action[a]
    for j in range(turns.shape[0]):  # (sin, cos) of each joint of more than a turn (none: the feature is absent)
        out[at[14] + 2 * j], out[at[14] + 2 * j + 1] = np.sin(q[turns[j]]), np.cos(q[turns[j]])


@njit
def _obstacles(out, at, ee, link_slot, centres, used, s):
    """`TaskModel._obstacle_features`: each slot's offset from the end effector,
    the nearest slot's, its clearance and each link's, scaled."""
    r, scale = s[0], s[3]
    links, slots = link_slot.shape
    nearest, best = 0, np.inf
    for k in range(slots):
        per_slot = np.inf
        for i in range(links):
            per_slot = min(per_slot, link_slot[i, k])
        if per_slot < best or k == 0:
            nearest, best = k, per_slot
        for i in range(3):
            out[at[7] + 3 * k + i] = (centres[k, i] - ee[i] * used[k, 0]) / r
    for i in range(3):
        out[at[8] + i] = (centres[nearest, i] - ee[i] * used[nearest, 0]) / r
    out[at[9]] = min(max(best, 0.0), scale) / scale
    if at[10] >= 0:
        for i in range(links):
            per_link = np.inf
            for k in range(slots):
                per_link = min(per_link, link_slot[i, k])
            out[at[10] + i] = _clip(per_link, 0.0, scale) / scale


@njit
def _plan(out, at, plan, lookahead, step_size, ctrl, step):
    """`TaskModel._plan_features`: the plan's next targets against the commanded ones, and its progress."""
    length, nu = plan.shape
    for row in range(lookahead.shape[0]):
        k = lookahead[row]
        ref = plan[min(step + k, length - 1)]
        for a in range(nu):
            out[at[12] + row * nu + a] = _clip((ref[a] - ctrl[a]) / (k * step_size[a]), -2.0, 2.0)
    out[at[13]] = 1.0 - min(step, length) / max(length, 1)


@njit
def observe(out, static, at, q, qvel, prev_action, ee, target, mid_half, turns, s, link_slot, centres, used,
             self_pairs, plan, lookahead, step_size, ctrl, step):
    for i in range(static.shape[0]):
        out[i] = static[i]
    _base(out, at, q, qvel, prev_action, ee, target, mid_half, turns, s)
    if at[7] >= 0:
        _obstacles(out, at, ee, link_slot, centres, used, s)
    if at[11] >= 0:
        for p in range(self_pairs.shape[0]):
            out[at[11] + p] = _clip(self_pairs[p], 0.0, s[3]) / s[3]
    if at[12] >= 0:
        _plan(out, at, plan, lookahead, step_size, ctrl, step)


@njit
def _own(q, chain, pair_i, pair_j, pair_radius):
    # `NumpyGeometry.measure(q, None).own`: the least clearance of the checked link pairs, inf without any
    angle_index, angle_shift, joint_parent, constant, linear, frame_points, point_slot = chain
    qs = np.empty((1, q.shape[0]))
    qs[0, :] = q
    points = np.empty((1, point_slot.shape[0], 3))
    chain_points(qs, angle_index, angle_shift, joint_parent, constant, linear, frame_points, point_slot, points)
    gaps = np.empty((1, pair_i.shape[0]))
    none = np.zeros((0, 3))
    segment_gaps(points, (point_slot.shape[0] - 1) // 2, none, none, pair_i, pair_j, pair_radius, gaps)
    own = np.inf
    for p in range(pair_i.shape[0]):
        own = min(own, gaps[0, p])
    return own


@njit
def command(ctrl, action, step_size, lo, hi, share, reference, feedforward, guard, chain, pair_i, pair_j,
             pair_radius, out):
    for a in range(ctrl.shape[0]):
        applied = _clip(action[a], -1.0, 1.0)
        if feedforward:
            ff = _clip((reference[a] - ctrl[a]) / step_size[a], -1.0, 1.0)
            applied = _clip(share * applied + ff, -1.0, 1.0)
        out[a] = _clip(ctrl[a] + applied * step_size[a], lo[a], hi[a])
    if guard != guard:  # NaN: no guard
        return False
    then = _own(out, chain, pair_i, pair_j, pair_radius)
    return not (then >= guard or then >= _own(ctrl, chain, pair_i, pair_j, pair_radius))
