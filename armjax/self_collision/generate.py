"""Computing an arm's allowed-collision matrix (ACM) by sampling its joint
space, and writing it as JSON: what ``python -m armjax acm`` runs.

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

The ACM's contact counts are evaluated in float64 (from the float32
capsules the env uses), so that they, and the stored JSON, do not depend on
how XLA rounds float32 arithmetic on a given CPU or GPU: a sample lying
within float32 noise of contact would otherwise flip from one machine to
the next. `self_clearance`, for use in environments, stays in float32.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from armjax import kinematics
from armjax.self_collision.clearance import pair_clearance
from armjax.self_collision.matrix import (ACM, FORMAT, LETTERS, all_pairs, capsule_geoms, capsule_names,
                                          geometry_digest, joint_ranges, model_name)

__all__ = [
    "NEVER_CLEARANCE",
    "compute_acm",
    "sample_configurations",
    "save_acm",
    "to_json",
]

# a pair is "never" only if it also stayed this far apart in every sample (m)
NEVER_CLEARANCE = 0.01
_CHUNK = 1 << 16  # samples per compiled evaluation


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


def sample_configurations(model: mujoco.MjModel, samples: int, seed: int = 0) -> jax.Array:
    """`samples` joint configurations (samples, nq), float32, uniform within the joint limits."""
    lo, hi = joint_ranges(model)
    return jax.random.uniform(jax.random.PRNGKey(seed), (samples, model.nq), jnp.float32,
                              minval=jnp.asarray(lo, jnp.float32), maxval=jnp.asarray(hi, jnp.float32))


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
    names = capsule_names(model, geoms)
    if len(names) < 2:
        raise ValueError(f"the model has {len(names)} link capsule(s) in group "
                         f"{kinematics.COLLISION_GROUP}; self-collision needs two")
    pairs = all_pairs(len(names))
    lo, hi = joint_ranges(model)
    digest = geometry_digest(chain, names, lo, hi)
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
               model=model_name(model), geometry=digest)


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
