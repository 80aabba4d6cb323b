"""The allowed-collision matrix (ACM): which pairs of the arm's link capsules
self-collision checks, and why each pair is checked or not.

`ACM` is the record, one reason per link pair ("adjacent", "always",
"never" or "checked"; `armjax.self_collision.generate` says how each is
decided) with the sample statistics behind it. `geometry_digest` ties an ACM
to the arm it was computed for, and `check_acm` refuses one whose arm has
changed since.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json

import mujoco
import numpy as np

from armjax import kinematics

__all__ = [
    "ACM",
    "FORMAT",
    "LETTERS",
    "all_pairs",
    "capsule_geoms",
    "capsule_names",
    "check_acm",
    "geometry_digest",
    "joint_ranges",
    "model_name",
]

FORMAT = "armjax-acm/1"
LETTERS = {"adjacent": "A", "always": "T", "never": "N", "checked": "C"}


def all_pairs(n: int) -> tuple[tuple[int, int], ...]:
    """Every unordered capsule pair (i, j), i < j, in row-major order."""
    return tuple((i, j) for i in range(n) for j in range(i + 1, n))


@dataclasses.dataclass(frozen=True)
class ACM:
    """An allowed-collision matrix over the arm's link capsules.

    Per-pair fields are in `all_pairs(len(names))` order. `pairs` are the
    checked ones, to pass to `self_clearance`.
    """

    names: tuple[str, ...]  # one per capsule, in `Chain.capsules` order
    reasons: tuple[str, ...]  # "adjacent", "always", "never" or "checked", per pair
    contacts: tuple[int, ...]  # samples with clearance < margin, per pair
    min_clearance: tuple[float, ...]  # smallest clearance over the samples (m), per pair
    samples: int
    seed: int
    margin: float
    always: float
    never_min_samples: int
    self_colliding: int  # samples with a negative clearance on a checked pair
    model: str = ""
    geometry: str = ""  # digest of the arm's capsules, kinematics and joint ranges

    @property
    def all_pairs(self) -> tuple[tuple[int, int], ...]:
        return all_pairs(len(self.names))

    @property
    def pairs(self) -> tuple[tuple[int, int], ...]:
        """The checked pairs."""
        return tuple(p for p, r in zip(self.all_pairs, self.reasons) if r == "checked")

    @property
    def fractions(self) -> tuple[float, ...]:
        """Per pair: the fraction of samples in contact."""
        return tuple(c / self.samples for c in self.contacts)

    @property
    def self_colliding_fraction(self) -> float:
        return self.self_colliding / self.samples

    def reason(self, i: int, j: int) -> str:
        if i == j:
            raise ValueError("a capsule is not paired with itself")
        return self.reasons[self.all_pairs.index((min(i, j), max(i, j)))]

    def matrix(self) -> list[str]:
        """One string per link: the letter of each pair (A, T, N, C; '-' on the diagonal)."""
        n = len(self.names)
        return ["".join("-" if i == j else LETTERS[self.reason(i, j)] for j in range(n)) for i in range(n)]


def capsule_geoms(model: mujoco.MjModel, collision_group: int = kinematics.COLLISION_GROUP) -> list[int]:
    """Geom ids of the link capsules, in `chain_from_model`'s order."""
    return [g for g in range(model.ngeom)
            if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE
            and model.geom_group[g] == collision_group
            and model.body_mocapid[model.geom_bodyid[g]] < 0
            and model.geom_bodyid[g] > 0]


def capsule_names(model: mujoco.MjModel, geoms: list[int]) -> tuple[str, ...]:
    bodies = [int(model.geom_bodyid[g]) for g in geoms]
    out = []
    for g, b in zip(geoms, bodies):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
        if bodies.count(b) > 1:  # several capsules on one link: name them apart
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"{name}/geom{g}"
        out.append(name)
    return tuple(out)


def joint_ranges(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """Per qpos entry: the joint's range, or [-pi, pi] for an unlimited hinge."""
    lo, hi = np.full(model.nq, -np.pi), np.full(model.nq, np.pi)
    for j in range(model.njnt):
        if model.jnt_limited[j]:
            a = model.jnt_qposadr[j]
            lo[a], hi[a] = model.jnt_range[j]
    return lo, hi


def geometry_digest(chain: kinematics.Chain, names: tuple[str, ...], lo: np.ndarray, hi: np.ndarray) -> str:
    """SHA-256 of what the ACM depends on, rounded to 1e-9 so that it is the
    same on every machine: names, capsules, arm kinematics, sampled ranges."""
    arm = [b for b in range(chain.nbody) if chain.body_in_arm[b]]
    new = {0: -1, **{b: k for k, b in enumerate(arm)}}

    def r(x) -> list:
        return [round(float(v), 9) + 0.0 for v in np.ravel(x)]

    doc = {
        "names": list(names),
        "capsules": [[new[b]] + r(c) + r(a) + r([h, rad]) for b, c, a, h, rad in zip(
            chain.capsule_body, chain.capsule_center, chain.capsule_axis, chain.capsule_half,
            chain.capsule_radius)],
        "bodies": [[new[chain.body_parent[b]], chain.body_qadr[b]] + r(chain.body_pos[b]) + r(chain.body_rot[b])
                   + r(chain.joint_axis[b]) + r(chain.joint_pos[b]) for b in arm],
        "ranges": r(lo) + r(hi),
    }
    return hashlib.sha256(json.dumps(doc, separators=(",", ":")).encode()).hexdigest()


def model_name(model: mujoco.MjModel) -> str:
    return bytes(model.names).split(b"\0", 1)[0].decode()


def check_acm(acm: ACM, model: mujoco.MjModel) -> None:
    """Raises ValueError unless `acm` was computed for this arm (names, capsules,
    kinematics and joint ranges; the rest of the model, e.g. a scene, may differ)."""
    chain = kinematics.chain_from_model(model)
    names = capsule_names(model, capsule_geoms(model))
    if tuple(acm.names) != names:
        raise ValueError(f"ACM links {list(acm.names)} are not the model's {list(names)}")
    lo, hi = joint_ranges(model)
    if acm.geometry != geometry_digest(chain, names, lo, hi):
        raise ValueError(f"the ACM of {acm.model!r} was computed for other link geometry, kinematics "
                         f"or joint ranges; recompute it (python -m armjax acm --model ... --write ...)")
