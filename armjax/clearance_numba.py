"""`armjax.clearance`'s kernels, compiled with Numba: imported on first use.

Module-level functions, so that Numba's on-disk cache (next to this file,
where it is writable) serves every later process: a kernel that calls
another kernel held in a closure is compiled anew by every process.
"""

import numba
import numpy as np

njit = numba.njit(cache=True, nogil=True, error_model="numpy")


@njit
def chain_points(q, angle_index, angle_shift, joint_parent, constant, linear, frame_points, point_slot, out):
    k, joints = q.shape[0], joint_parent.shape[0]
    nframe, m = frame_points.shape[0], frame_points.shape[1]
    frames = np.zeros((joints + 1, 3, 4))
    hinge = np.empty((4, 4))
    world = np.empty((nframe * m, 3))
    for c in range(k):
        for r in range(3):
            for s in range(4):
                frames[0, r, s] = 1.0 if r == s else 0.0
        for j in range(joints):
            sn = np.sin(q[c, angle_index[j]] + angle_shift[j])
            cs = np.sin(q[c, angle_index[joints + j]] + angle_shift[joints + j])
            for e in range(16):
                hinge[e // 4, e % 4] = constant[j, e // 4, e % 4] + sn * linear[j, 0, e] + cs * linear[j, 1, e]
            p = joint_parent[j] + 1
            for r in range(3):
                for s in range(4):
                    acc = 0.0
                    for t in range(4):
                        acc += frames[p, r, t] * hinge[t, s]
                    frames[j + 1, r, s] = acc
        for f in range(nframe):
            for i in range(m):
                for r in range(3):
                    acc = 0.0
                    for t in range(4):
                        acc += frames[f, r, t] * frame_points[f, i, t]
                    world[f * m + i, r] = acc
        for i in range(point_slot.shape[0]):
            for r in range(3):
                out[c, i, r] = world[point_slot[i], r]


@njit
def _segment(points, c, n, obstacle_start, obstacle_dir, seg, r):
    # (start, direction) component r of segment `seg` (`segment_gaps`' numbering)
    if seg < n:
        return points[c, seg, r], points[c, n + seg, r] - points[c, seg, r]
    return obstacle_start[seg - n, r], obstacle_dir[seg - n, r]


@njit
def segment_gaps(points, n, obstacle_start, obstacle_dir, pair_i, pair_j, pair_radius, out):
    # segment s < n: arm capsule s (start points[s], end points[n + s]); s >= n: obstacle s - n.
    # Scalars only: a loop over (index, start, direction) tuples cost ~10x the arithmetic
    for c in range(points.shape[0]):
        for p in range(pair_i.shape[0]):
            a = b = cc = e = f = rr = 0.0
            for r in range(3):
                p1, d1 = _segment(points, c, n, obstacle_start, obstacle_dir, pair_i[p], r)
                p2, d2 = _segment(points, c, n, obstacle_start, obstacle_dir, pair_j[p], r)
                w = p1 - p2
                a += d1 * d1
                b += d1 * d2
                cc += d1 * w
                e += d2 * d2
                f += d2 * w
                rr += w * w
            denom = a * e - b * b
            s = (b * f - cc * e) / max(denom, 1e-9) if denom > 1e-9 else 0.0
            s = min(max(s, 0.0), 1.0)
            t = min(max((b * s + f) / max(e, 1e-9), 0.0), 1.0)
            s = min(max((b * t - cc) / max(a, 1e-9), 0.0), 1.0)
            # |w + s d1 - t d2|^2 expanded over the dot products
            sq = rr + s * (s * a + 2.0 * (cc - t * b)) + t * (t * e - 2.0 * f)
            out[c, p] = np.sqrt(max(sq, 0.0)) - pair_radius[p]


@njit
def arm_margins(points, box_low, box_high, table_index, table_offset, gaps, split, out):
    inf = np.inf
    for c in range(points.shape[0]):
        box = world = own = inf
        for p in range(points.shape[1]):
            for r in range(3):
                box = min(box, points[c, p, r] - box_low[p, r], box_high[p, r] - points[c, p, r])
        for t in range(table_index.shape[0]):
            world = min(world, points[c, table_index[t], 2] - table_offset[t])
        for g in range(split):
            world = min(world, gaps[c, g])
        for g in range(split, gaps.shape[1]):
            own = min(own, gaps[c, g])
        out[c, 0], out[c, 1], out[c, 2] = box, world, own


@njit
def command_clear(qpos, qvel, prev, x, mid, half, dt, thresholds, chain, box_low, box_high, table_index,
                  table_offset, obstacle_start, obstacle_dir, pair_i, pair_j, pair_radius, split, margins):
    # 2: a value is not finite or a joint-interval rule breaks; else the
    # whole step's margins into margins (1, 3), then 1 if one is under its
    # threshold (or NaN), 0 if none: the command passes untouched
    nu = x.shape[0]
    for a in range(nu):
        if not (np.isfinite(qpos[a]) and np.isfinite(qvel[a]) and np.isfinite(prev[a]) and np.isfinite(x[a])):
            return 2
        centres = (mid[a], prev[a], qpos[a], qpos[a] + qvel[a] * dt)
        for r in range(4):
            if abs(x[a] - centres[r]) > half[r, a]:
                return 2
    angle_index, angle_shift, joint_parent, constant, linear, frame_points, point_slot = chain
    q = np.empty((1, nu))
    q[0, :] = x
    points = np.empty((1, point_slot.shape[0], 3))
    chain_points(q, angle_index, angle_shift, joint_parent, constant, linear, frame_points, point_slot, points)
    gaps = np.empty((1, pair_i.shape[0]))
    segment_gaps(points, (point_slot.shape[0] - 1) // 2, obstacle_start, obstacle_dir, pair_i, pair_j,
                 pair_radius, gaps)
    arm_margins(points, box_low, box_high, table_index, table_offset, gaps, split, margins)
    for r in range(3):
        if not margins[0, r] >= thresholds[r]:
            return 1
    return 0


@njit
def space_ladder(prev, x, fractions, holds, thresholds, chain, box_low, box_high, table_index, table_offset,
                 obstacle_start, obstacle_dir, pair_i, pair_j, pair_radius, split, whole, target, fired):
    # the safety checker's rules 5-6 over the ladder of shorter steps, as
    # `safety._candidates`, `_keeps` and `_select` write them for NumPy and JAX
    k, nu = fractions.shape[0], x.shape[0]
    cands = np.empty((k, nu))
    for i in range(k):
        f = fractions[i]
        for a in range(nu):
            cands[i, a] = x[a] if f == 1.0 else prev[a] if f == 0.0 else prev[a] + f * (x[a] - prev[a])
    angle_index, angle_shift, joint_parent, constant, linear, frame_points, point_slot = chain
    points = np.empty((k - 1, point_slot.shape[0], 3))
    chain_points(cands[1:], angle_index, angle_shift, joint_parent, constant, linear, frame_points, point_slot,
                 points)
    gaps = np.empty((k - 1, pair_i.shape[0]))
    segment_gaps(points, (point_slot.shape[0] - 1) // 2, obstacle_start, obstacle_dir, pair_i, pair_j,
                 pair_radius, gaps)
    m = np.empty((k, 3))
    m[0, :] = whole[0]
    arm_margins(points, box_low, box_high, table_index, table_offset, gaps, split, m[1:])
    so_far = np.ones(k, np.bool_)
    cur = 0
    for r in range(holds.shape[0]):
        for i in range(k):
            # a candidate keeps the rule at its threshold or no closer than the previous target; that one always
            so_far[i] = so_far[i] and (m[i, r] >= thresholds[r] or m[i, r] >= m[k - 1, r] or i == k - 1)
        ok_cur = m[cur, r] >= thresholds[r] or m[cur, r] >= m[k - 1, r] or cur == k - 1
        fired[r] = not ok_cur
        if not ok_cur:
            nxt = 0  # argmax of an all-false mask
            if holds[r]:
                nxt = k - 1
            else:
                for i in range(cur + 1, k):
                    if so_far[i]:
                        nxt = i
                        break
            cur = nxt
    target[:] = cands[cur]


@njit
def measure(q, chain, n, obstacle_start, obstacle_dir, pair_i, pair_j, pair_radius, table_offset, ee, table, gaps):
    # `deploy.observe.NumpyGeometry.measure` in one call: the site, the table
    # clearance (each capsule's lower end less its offset, the least of them)
    # and every pair's gap, for configurations q (k, nq)
    angle_index, angle_shift, joint_parent, constant, linear, frame_points, point_slot = chain
    points = np.empty((q.shape[0], point_slot.shape[0], 3))
    chain_points(q, angle_index, angle_shift, joint_parent, constant, linear, frame_points, point_slot, points)
    segment_gaps(points, n, obstacle_start, obstacle_dir, pair_i, pair_j, pair_radius, gaps)
    site = point_slot.shape[0] - 1
    for c in range(q.shape[0]):
        for r in range(3):
            ee[c, r] = points[c, site, r]
        low = np.inf
        for i in range(n):
            low = min(low, min(points[c, i, 2], points[c, n + i, 2]) - table_offset[i])
        table[c] = low
