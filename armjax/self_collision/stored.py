"""The ACM files beside the models (``mjcf/<model>.acm.json``): where a
model's lives, reading one, and the ACM of a model as the envs take it
(the stored one, checked against the model, else a fresh computation).
"""

from __future__ import annotations

import json
from pathlib import Path

import mujoco

from armjax import mjcf
from armjax.self_collision.generate import compute_acm
from armjax.self_collision.matrix import ACM, FORMAT, LETTERS, all_pairs, check_acm

__all__ = ["acm_for", "acm_path", "load_acm"]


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
