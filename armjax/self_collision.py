"""Self-collision of the arm: capsule-capsule clearances between its links,
and the allowed-collision matrix (ACM) that says which link pairs to check.

Every link carries one collision capsule (geom group 3, see `armjax.mjcf`),
so a self-clearance is a segment-segment distance minus two radii, computed
for all checked pairs in one batched call, as the obstacle clearances of
`armjax.envs.reach.scene` are.

Which pairs are checked is decided the way MoveIt's setup assistant does:

* **adjacent** (A): capsules on the same body, or on bodies that are parent
  and child in the kinematic tree (bodies without a capsule in between are
  skipped, as MoveIt skips links without geometry). Their capsules overlap at
  the joint by construction. MuJoCo's own collision filter leaves the same
  pairs out (parent-child filtering, on unless ``<flag filterparent=
  "disable"/>``).
* **always touching** (T): the pair is in contact (clearance < `margin`) in
  at least `always` (95 %) of uniformly drawn joint configurations within the
  joint limits: it touches by design (a capsule too fat for a short link),
  and checking it would flag nearly every pose.
* **never** (N): the pair was in contact in none of the samples and never
  came closer than `NEVER_CLEARANCE`. This is a sampling-based decision, as
  MoveIt's is: a pair that touches only in a thin region of the joint space
  can be missed, and a skipped pair's collisions are never counted. It is
  therefore only taken with at least `never_min_samples` (100 000) samples;
  with fewer, such pairs stay checked.
* **checked** (C): all the others.

The shipped arm (`mjcf/aubo_i5.acm.json`, 100 000 samples, seed 0, margin 0;
reproduce it with ``python -m armjax acm --write mjcf/aubo_i5.acm.json``)::

                       0  1  2  3  4  5
    0 shoulder_link    -  A  C  C  C  C
    1 upper_arm_link   A  -  A  C  C  C
    2 forearm_link     C  A  -  A  C  C
    3 wrist1_link      C  C  A  -  A  T
    4 wrist2_link      C  C  C  A  -  A
    5 wrist3_link      C  C  C  T  A  -

wrist1-wrist3 is always touching: the wrist3 capsule (radius 0.04 m) sits
0.074 m from the wrist1 capsule's end (radius 0.04 m) whatever joints 5 and
6 do, an overlap of 6 mm in every pose. No pair is "never": every other
non-adjacent pair touches in 3 % to 32 % of the samples (forearm-wrist2 most
often: 17.5 mm apart with the wrist straight, in contact for some joint 5
angle once joint 4 folds the wrist back past ±1.74 rad, for every angle past
±2.16 rad).

**Self-colliding configurations**: 37.9 % (37 939 of 100 000; 37.95 % of
1 000 000) of uniformly drawn full-range joint configurations (joints 1-6
uniform in their ranges, [-3.05, 3.05] rad each) have a negative
self-clearance on one of the 9 checked pairs. The issue that asked for this
measured about 38 % with a similar method, which agrees. What would make
such numbers differ: which pairs are excluded (also counting the
always-touching wrist1-wrist3 pair would make every pose colliding; a
"default pose" rule as MoveIt's, or a stricter "never" rule, excludes more);
the geometry (these are the converter's capsules, whose radius is the
largest primitive radius of the link and whose hemispherical caps reach past
the link ends, so they are coarser than the real links: forearm-wrist2
alone, 32 % of the samples, may in part be a near-miss of the real wrist,
and a count on meshes may well be lower); the joint ranges sampled; and
sampling noise (one standard error: 0.15 % at 100 000 samples).

The analytic clearances agree with MuJoCo's collision detection on the same
capsules (tests/test_self_collision.py): over 2000 random configurations
`mujoco.mj_geomDistance` differs by at most ~1e-6 m (the float32 capsules),
and MuJoCo with the capsules made collidable reports exactly the pairs that
have a negative clearance, adjacent pairs excluded by its parent filter.

The ACM's contact counts are evaluated in float64 (from the float32
capsules the env uses), so that they, and the stored JSON, do not depend on
how XLA rounds float32 arithmetic on a given CPU or GPU: a sample lying
within float32 noise of contact would otherwise flip from one machine to
the next. `self_clearance`, for use in environments, stays in float32.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from armjax import geometry, kinematics, mjcf

__all__ = [
    "ACM",
    "LETTERS",
    "NEVER_CLEARANCE",
    "acm_for",
    "acm_path",
    "all_pairs",
    "capsule_geoms",
    "check_acm",
    "compute_acm",
    "load_acm",
    "pair_clearance",
    "sample_configurations",
    "save_acm",
    "self_clearance",
    "to_json",
]

FORMAT = "armjax-acm/1"
LETTERS = {"adjacent": "A", "always": "T", "never": "N", "checked": "C"}
# a pair is "never" only if it also stayed this far apart in every sample (m)
NEVER_CLEARANCE = 0.01
_CHUNK = 1 << 16  # samples per compiled evaluation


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


# ------------------------------------------------------------------ clearance
def _pair_index(pairs: ACM | Sequence[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    pairs = pairs.pairs if isinstance(pairs, ACM) else pairs
    idx = np.asarray(pairs, dtype=np.int32).reshape(-1, 2)
    return idx[:, 0], idx[:, 1]


def pair_clearance(caps: kinematics.Capsules, pairs: ACM | Sequence[tuple[int, int]]) -> jax.Array:
    """Clearance (m) of each pair (..., P): capsule distance minus radii; negative = overlap.

    `caps` may carry leading batch axes (a, b: (..., n, 3), radius (n,) or (..., n)).
    """
    a, b, r = caps.a, caps.b, caps.radius
    # one distance per pair from static slices: indexing with the pair arrays
    # would gather, and XLA:CPU then ran the whole step's self-check 10-15x slower
    gaps = [geometry.segment_segment_distance(a[..., i, :], b[..., i, :], a[..., j, :], b[..., j, :])
            - r[..., i] - r[..., j] for i, j in zip(*(idx.tolist() for idx in _pair_index(pairs)))]
    return jnp.stack(gaps, axis=-1) if gaps else jnp.zeros(a.shape[:-2] + (0,), a.dtype)


def self_clearance(chain: kinematics.Chain, pairs: ACM | Sequence[tuple[int, int]],
                   qpos: jax.Array) -> jax.Array:
    """The smallest clearance (m) over `pairs` (an ACM: its checked pairs) at `qpos`;
    negative = self-collision, inf without pairs. Jittable and vmappable."""
    if len(_pair_index(pairs)[0]) == 0:
        return jnp.asarray(jnp.inf, jnp.float32)
    return jnp.min(pair_clearance(chain.capsules(qpos), pairs), axis=-1)


# ------------------------------------------------------------------- the ACM
def capsule_geoms(model: mujoco.MjModel, collision_group: int = kinematics.COLLISION_GROUP) -> list[int]:
    """Geom ids of the link capsules, in `chain_from_model`'s order."""
    return [g for g in range(model.ngeom)
            if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE
            and model.geom_group[g] == collision_group
            and model.body_mocapid[model.geom_bodyid[g]] < 0
            and model.geom_bodyid[g] > 0]


def _names(model: mujoco.MjModel, geoms: list[int]) -> tuple[str, ...]:
    bodies = [int(model.geom_bodyid[g]) for g in geoms]
    out = []
    for g, b in zip(geoms, bodies):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
        if bodies.count(b) > 1:  # several capsules on one link: name them apart
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"{name}/geom{g}"
        out.append(name)
    return tuple(out)


def _adjacent(chain: kinematics.Chain) -> set[tuple[int, int]]:
    """Capsule pairs on one body or on parent/child bodies, capsule-less bodies skipped."""
    with_caps = set(chain.capsule_body)

    def link_parent(b: int) -> int:
        b = chain.body_parent[b]
        while b > 0 and b not in with_caps:
            b = chain.body_parent[b]
        return b

    out = set()
    for i, j in all_pairs(len(chain.capsule_body)):
        bi, bj = chain.capsule_body[i], chain.capsule_body[j]
        if bi == bj or link_parent(bi) == bj or link_parent(bj) == bi:
            out.add((i, j))
    return out


def _joint_ranges(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """Per qpos entry: the joint's range, or [-pi, pi] for an unlimited hinge."""
    lo, hi = np.full(model.nq, -np.pi), np.full(model.nq, np.pi)
    for j in range(model.njnt):
        if model.jnt_limited[j]:
            a = model.jnt_qposadr[j]
            lo[a], hi[a] = model.jnt_range[j]
    return lo, hi


def sample_configurations(model: mujoco.MjModel, samples: int, seed: int = 0) -> jax.Array:
    """`samples` joint configurations (samples, nq), float32, uniform within the joint limits."""
    lo, hi = _joint_ranges(model)
    return jax.random.uniform(jax.random.PRNGKey(seed), (samples, model.nq), jnp.float32,
                              minval=jnp.asarray(lo, jnp.float32), maxval=jnp.asarray(hi, jnp.float32))


def _digest(chain: kinematics.Chain, names: tuple[str, ...], lo: np.ndarray, hi: np.ndarray) -> str:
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


def _model_name(model: mujoco.MjModel) -> str:
    return bytes(model.names).split(b"\0", 1)[0].decode()


# compiled evaluations by arm (geometry digest) and pairs: repeated
# computations for one arm (tests, a CLI run after a library call) compile once
_COMPILED: dict[tuple[str, tuple[tuple[int, int], ...]], object] = {}


def _clearances(chain: kinematics.Chain, q: jax.Array, pairs: tuple[tuple[int, int], ...],
                digest: str) -> np.ndarray:
    """(samples, P) float64 clearances, evaluated in chunks of a power-of-two size."""
    with jax.enable_x64(True):
        f = _COMPILED.get((digest, pairs))
        if f is None:
            def one(qpos):
                caps = chain.capsules(qpos.astype(jnp.float64))
                caps = kinematics.Capsules(a=caps.a.astype(jnp.float64), b=caps.b.astype(jnp.float64),
                                           radius=jnp.asarray(chain.capsule_radius, jnp.float64))
                return pair_clearance(caps, pairs)

            f = _COMPILED[(digest, pairs)] = jax.jit(jax.vmap(one))
        n = q.shape[0]
        chunk = min(_CHUNK, 1 << max(n - 1, 1).bit_length())
        out = []
        for start in range(0, n, chunk):
            part = q[start:start + chunk]
            pad = chunk - part.shape[0]
            if pad:
                part = jnp.concatenate([part, jnp.broadcast_to(part[:1], (pad, q.shape[1]))])
            out.append(np.asarray(f(part))[: chunk - pad])
    return np.concatenate(out)


def compute_acm(model: mujoco.MjModel, samples: int = 100_000, seed: int = 0, margin: float = 0.0,
                always: float = 0.95, never_min_samples: int = 100_000) -> ACM:
    """The ACM of `model`'s arm from `samples` uniformly drawn joint configurations.

    A pair is in contact in a sample when its clearance is below `margin` (m).
    Rules and their caveats: the module docstring. Deterministic for a given
    seed (the samples come from `sample_configurations`).
    """
    if samples < 1:
        raise ValueError(f"samples={samples}: need at least 1")
    if not 0.0 < always <= 1.0:
        raise ValueError(f"always={always}: must be in (0, 1]")
    chain = kinematics.chain_from_model(model)
    geoms = capsule_geoms(model)
    if len(geoms) != len(chain.capsule_body):
        raise ValueError("capsule geoms disagree with the kinematic chain")
    names = _names(model, geoms)
    if len(names) < 2:
        raise ValueError(f"the model has {len(names)} link capsule(s) in group "
                         f"{kinematics.COLLISION_GROUP}; self-collision needs two")
    pairs = all_pairs(len(names))
    lo, hi = _joint_ranges(model)
    digest = _digest(chain, names, lo, hi)
    clear = _clearances(chain, sample_configurations(model, samples, seed), pairs, digest)
    contacts = (clear < margin).sum(axis=0)
    lowest = clear.min(axis=0)
    adjacent = _adjacent(chain)
    reasons = []
    for k, p in enumerate(pairs):
        if p in adjacent:
            reasons.append("adjacent")
        elif contacts[k] >= always * samples:
            reasons.append("always")
        elif contacts[k] == 0 and lowest[k] > NEVER_CLEARANCE + margin and samples >= never_min_samples:
            reasons.append("never")
        else:
            reasons.append("checked")
    checked = [k for k, r in enumerate(reasons) if r == "checked"]
    colliding = int((clear[:, checked] < 0.0).any(axis=1).sum()) if checked else 0
    return ACM(names=names, reasons=tuple(reasons), contacts=tuple(int(c) for c in contacts),
               min_clearance=tuple(round(float(x), 6) + 0.0 for x in lowest), samples=int(samples),
               seed=int(seed), margin=float(margin), always=float(always),
               never_min_samples=int(never_min_samples), self_colliding=colliding,
               model=_model_name(model), geometry=digest)


def check_acm(acm: ACM, model: mujoco.MjModel) -> None:
    """Raises ValueError unless `acm` was computed for this arm (names, capsules,
    kinematics and joint ranges; the rest of the model, e.g. a scene, may differ)."""
    chain = kinematics.chain_from_model(model)
    names = _names(model, capsule_geoms(model))
    if tuple(acm.names) != names:
        raise ValueError(f"ACM links {list(acm.names)} are not the model's {list(names)}")
    lo, hi = _joint_ranges(model)
    if acm.geometry != _digest(chain, names, lo, hi):
        raise ValueError(f"the ACM of {acm.model!r} was computed for other link geometry, kinematics "
                         f"or joint ranges; recompute it (python -m armjax acm --model ... --write ...)")


# ---------------------------------------------------------------------- JSON
def _command(acm: ACM) -> str:
    cmd = f"python -m armjax acm --model {acm.model} --samples {acm.samples} --seed {acm.seed}"
    if acm.margin != 0.0:
        cmd += f" --margin {acm.margin}"
    if acm.always != 0.95:
        cmd += f" --always {acm.always}"
    return cmd + " --write <this file>"


def to_json(acm: ACM) -> str:
    """The ACM as human-readable JSON text (deterministic: `save_acm` writes it)."""
    doc = {
        "format": FORMAT,
        "generated_by": _command(acm),
        "model": acm.model,
        "geometry_sha256": acm.geometry,
        "samples": acm.samples,
        "seed": acm.seed,
        "margin_m": acm.margin,
        "always": acm.always,
        "never_min_samples": acm.never_min_samples,
        "never_clearance_m": NEVER_CLEARANCE,
        "links": list(acm.names),
        "legend": {v: k for k, v in LETTERS.items()},
        "matrix": acm.matrix(),
        "checked": [list(p) for p in acm.pairs],
        "self_colliding": acm.self_colliding,
        "self_colliding_fraction": round(acm.self_colliding_fraction, 6),
        "pairs": [
            {"links": [acm.names[i], acm.names[j]], "index": [i, j], "reason": r, "contacts": c,
             "contact_fraction": round(c / acm.samples, 6), "min_clearance_m": m}
            for (i, j), r, c, m in zip(acm.all_pairs, acm.reasons, acm.contacts, acm.min_clearance)
        ],
    }
    # one line per key, per matrix row and per pair: the file reads as a table
    lines = []
    for k, v in doc.items():
        if k in ("matrix", "pairs"):
            rows = ",\n".join("    " + json.dumps(x, separators=(", ", ": ")) for x in v)
            lines.append(f'  "{k}": [\n{rows}\n  ]')
        else:
            lines.append(f'  "{k}": ' + json.dumps(v, separators=(", ", ": ")))
    return "{\n" + ",\n".join(lines) + "\n}\n"


def save_acm(acm: ACM, path: str | Path) -> Path:
    path = Path(path)
    path.write_text(to_json(acm))
    return path


def load_acm(path: str | Path) -> ACM:
    """Reads `save_acm`'s JSON; ValueError if it is not one or is inconsistent."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        if doc.get("format") != FORMAT:
            raise ValueError(f"format {doc.get('format')!r}, expected {FORMAT!r}")
        names = tuple(doc["links"])
        by_pair = {tuple(p["index"]): p for p in doc["pairs"]}
        pairs = all_pairs(len(names))
        if sorted(by_pair) != list(pairs):
            raise ValueError("the pairs do not cover every link pair once")
        reasons = tuple(by_pair[p]["reason"] for p in pairs)
        if bad := sorted(set(reasons) - set(LETTERS)):
            raise ValueError(f"unknown reasons {bad}; valid: {sorted(LETTERS)}")
        acm = ACM(names=names, reasons=reasons, contacts=tuple(int(by_pair[p]["contacts"]) for p in pairs),
                  min_clearance=tuple(float(by_pair[p]["min_clearance_m"]) for p in pairs),
                  samples=int(doc["samples"]), seed=int(doc["seed"]), margin=float(doc["margin_m"]),
                  always=float(doc["always"]), never_min_samples=int(doc["never_min_samples"]),
                  self_colliding=int(doc["self_colliding"]), model=str(doc["model"]),
                  geometry=str(doc["geometry_sha256"]))
    except (KeyError, TypeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not an ACM file ({type(e).__name__}: {e})") from None
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    if [list(p) for p in acm.pairs] != doc["checked"] or acm.matrix() != doc["matrix"]:
        raise ValueError(f"{path}: 'checked' or 'matrix' disagrees with the pairs' reasons")
    return acm


def acm_path(name_or_path: str | Path = "aubo_i5") -> Path:
    """Where the ACM of a model file lives: ``<dir>/<model>.acm.json`` beside it
    (a bare name is looked up in `mjcf.MJCF_DIR`, as `mjcf.load_model` does)."""
    p = Path(name_or_path)
    candidates = [p]
    if not p.is_absolute() and len(p.parts) == 1:
        candidates = [mjcf.MJCF_DIR / p, mjcf.MJCF_DIR / f"{p}.xml", p]
    found = next((c for c in candidates if c.is_file()), candidates[0])
    stem = found.name[:-4] if found.name.endswith(".xml") else found.name
    return found.with_name(stem + ".acm.json")


def acm_for(name_or_path: str | Path = "aubo_i5", model: mujoco.MjModel | None = None, **compute) -> ACM:
    """The stored ACM beside the model file if there is one (checked against the
    model: ValueError if stale), else a fresh `compute_acm(model, **compute)`."""
    model = mjcf.load_model(str(name_or_path)) if model is None else model
    path = acm_path(name_or_path)
    if path.is_file():
        acm = load_acm(path)
        check_acm(acm, model)
        return acm
    return compute_acm(model, **compute)
