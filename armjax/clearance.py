"""The arm's points and capsule clearances on the robot side, compiled with Numba.

The robot-side loop measures one configuration (or a short ladder of them)
per command: the safety checker and the task model both need the capsules'
ends and their distances to the table, the obstacles and each other. In
NumPy that is a few dozen calls of ~1-3 us each, whatever the arrays' size;
compiled, the whole measurement costs about as much as one of those calls.

Kernels, over a batch of configurations:

* `chain_points`: forward kinematics of `kinematics.NumpyChain`'s constants
  (each hinge one 4×4 transform linear in sin θ and cos θ) to the capsules'
  starts, their ends, then the site;
* `segment_gaps`: for pairs of segments (an arm capsule, or an obstacle's
  axis), their distance minus the pair's summed radius, by the clamped steps
  of `geometry.segment_segment_distance` (s from the unconstrained solution,
  t for it, s again for the clamped t);
* `arm_margins`: the safety checker's three margins from both;
* `measure`: the task model's geometry of a configuration in one call (the
  site, the table clearance and every pair's gap);
* `command_clear`: the safety checker's common case in one call: whether a
  command passes every rule untouched (all finite, inside every joint
  interval, every margin of the whole step above its threshold);
* `space_ladder`: its rules 5-6 where the whole step breaks one: the
  ladder of shorter steps measured and the first that keeps them chosen.

The kernels live in `armjax.clearance_numba`, imported (and Numba with it)
on first use, so `import armjax` and training never pay for it; compiled
once, they are cached on disk next to it where it is writable.
"""

from __future__ import annotations

import functools

import numpy as np


@functools.cache  # one import and tuple, not one a call inside the robot's cycle
def _kernels() -> tuple:
    from armjax import clearance_numba as k

    return k.chain_points, k.segment_gaps, k.arm_margins, k.command_clear, k.space_ladder, k.measure


def compiled() -> tuple:
    """The kernels themselves (chain_points, segment_gaps, arm_margins, command_clear, space_ladder,
    measure), for other compiled code to call; their arguments as the wrappers below, outputs last."""
    return _kernels()


def chain_points(q: np.ndarray, angle_index: np.ndarray, angle_shift: np.ndarray, joint_parent: np.ndarray,
                 constant: np.ndarray, linear: np.ndarray, frame_points: np.ndarray,
                 point_slot: np.ndarray) -> np.ndarray:
    """(k, points, 3) for configurations q (k, nq), float64; see `kinematics.NumpyChain`."""
    out = np.empty((q.shape[0], point_slot.shape[0], 3))
    _kernels()[0](q, angle_index, angle_shift, joint_parent, constant, linear, frame_points, point_slot, out)
    return out


def segment_gaps(points: np.ndarray, n: int, obstacle_start: np.ndarray, obstacle_dir: np.ndarray,
                 pair_i: np.ndarray, pair_j: np.ndarray, pair_radius: np.ndarray) -> np.ndarray:
    """(k, pairs): each pair's segment distance minus `pair_radius` (-inf: +inf).

    points (k, 2n + ..., 3) from `chain_points` (capsule starts, then ends);
    segment index s < n is arm capsule s, s >= n obstacle s - n (start, direction (slots, 3))."""
    out = np.empty((points.shape[0], pair_i.shape[0]))
    _kernels()[1](points, n, obstacle_start, obstacle_dir, pair_i, pair_j, pair_radius, out)
    return out


def arm_margins(points: np.ndarray, box_low: np.ndarray, box_high: np.ndarray, table_index: np.ndarray,
                table_offset: np.ndarray, gaps: np.ndarray, split: int) -> np.ndarray:
    """(k, 3) per configuration: the workspace margin (every point's least
    distance inside its box (points, 3)), the world margin (the table under
    points `table_index`, offset by their radius and the table's height, and
    gaps[:, :split]) and the self margin (gaps[:, split:]); inf where nothing is measured."""
    out = np.empty((points.shape[0], 3))
    _kernels()[2](points, box_low, box_high, table_index, table_offset, gaps, split, out)
    return out


def command_clear(qpos: np.ndarray, qvel: np.ndarray, prev: np.ndarray, x: np.ndarray, mid: np.ndarray,
                  half: np.ndarray, dt: float, thresholds: np.ndarray, chain: tuple, box_low: np.ndarray,
                  box_high: np.ndarray, table_index: np.ndarray, table_offset: np.ndarray,
                  obstacle_start: np.ndarray, obstacle_dir: np.ndarray, pair_i: np.ndarray, pair_j: np.ndarray,
                  pair_radius: np.ndarray, split: int, margins: np.ndarray) -> int:
    """The safety checker's rules 1-6 on one command (nu,), float64, without acting:
    2 where a value is not finite or a target leaves one of the joint
    intervals |x - centre| <= half (rows: the joint range's middle, prev,
    qpos, qpos + qvel dt); else the whole step's margins go into `margins`
    (1, 3) (`arm_margins`) and 1 where one is below its threshold, 0 where
    none is: then no rule fires. `chain`: `NumpyChain.kernel_args`."""
    return int(_kernels()[3](qpos, qvel, prev, x, mid, half, dt, thresholds, chain, box_low, box_high, table_index,
                             table_offset, obstacle_start, obstacle_dir, pair_i, pair_j, pair_radius, split,
                             margins))


def space_ladder(prev: np.ndarray, x: np.ndarray, fractions: np.ndarray, holds: np.ndarray,
                 thresholds: np.ndarray, chain: tuple, box_low: np.ndarray, box_high: np.ndarray,
                 table_index: np.ndarray, table_offset: np.ndarray, obstacle_start: np.ndarray,
                 obstacle_dir: np.ndarray, pair_i: np.ndarray, pair_j: np.ndarray, pair_radius: np.ndarray,
                 split: int, whole: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(target (nu,), fired (rules,) bool): the safety checker's rules 5-6
    (`safety._select` over `_keeps` of `_candidates`) on the step from `prev`
    to `x`, each rule `holds[r]` (else scales); `whole` (1, 3) the margins of
    `x`, the other candidates' (`fractions[1:]`) measured here."""
    target, fired = np.empty(x.shape[0]), np.zeros(holds.shape[0], np.bool_)
    _kernels()[4](prev, x, fractions, holds, thresholds, chain, box_low, box_high, table_index, table_offset,
                  obstacle_start, obstacle_dir, pair_i, pair_j, pair_radius, split, whole, target, fired)
    return target, fired


def measure(q: np.ndarray, chain: tuple, n: int, obstacle_start: np.ndarray, obstacle_dir: np.ndarray,
            pair_i: np.ndarray, pair_j: np.ndarray, pair_radius: np.ndarray,
            table_offset: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(site (k, 3), table clearance (k,), gaps (k, pairs)) of configurations q (k, nq):
    `chain_points` then `segment_gaps` (n arm capsules), the table clearance the
    least over the capsules of their lower end's height less `table_offset`."""
    k = q.shape[0]
    ee, table, gaps = np.empty((k, 3)), np.empty(k), np.empty((k, pair_i.shape[0]))
    _kernels()[5](q, chain, n, obstacle_start, obstacle_dir, pair_i, pair_j, pair_radius, table_offset, ee, table,
                  gaps)
    return ee, table, gaps
