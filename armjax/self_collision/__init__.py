"""Self-collision of the arm: capsule-capsule clearances between its links,
and the allowed-collision matrix (ACM) that says which link pairs to check.

* `matrix`: the `ACM` record, and the check that it belongs to a model's arm;
* `clearance`: `pair_clearance` and `self_clearance`, what the envs compute;
* `stored`: the ACM files beside the models, and `acm_for`, a model's ACM;
* `generate`: `compute_acm`, sampling the joint space for the ACM's rules,
  and `save_acm`, writing its file (``python -m armjax acm``).

The names the envs use are importable from here.
"""

from armjax.self_collision.clearance import pair_clearance, self_clearance
from armjax.self_collision.matrix import ACM, LETTERS, all_pairs, capsule_geoms, check_acm
from armjax.self_collision.stored import acm_for, acm_path, load_acm

__all__ = [
    "ACM",
    "LETTERS",
    "acm_for",
    "acm_path",
    "all_pairs",
    "capsule_geoms",
    "check_acm",
    "load_acm",
    "pair_clearance",
    "self_clearance",
]
