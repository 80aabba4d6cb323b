"""The bundled MJCF models: where they live, and loading one by name or path.

`MJCF_DIR` is the repository's ``mjcf/`` folder: the arm (its URDF and the
MJCF converted from it), the task scene and the arm's allowed-collision
matrix. A ``.urdf`` path is converted on the fly by `armjax.urdf`.
"""

from __future__ import annotations

from pathlib import Path

import mujoco

from armjax.urdf import convert_urdf

__all__ = [
    "MJCF_DIR",
    "load_model",
]

MJCF_DIR: Path = Path(__file__).resolve().parents[1] / "mjcf"


def _mjcf_dir() -> Path:
    if not MJCF_DIR.is_dir():
        raise FileNotFoundError(
            f"MJCF folder not found at {MJCF_DIR}; armjax expects the repository's "
            "mjcf/ directory next to the armjax package")
    return MJCF_DIR


def load_model(name_or_path: str = "scene_reach") -> mujoco.MjModel:
    """Load a model by file name in MJCF_DIR (".xml" optional) or by path.

    A ``.urdf`` path is converted on the fly with default settings.
    """
    p = Path(name_or_path)
    candidates = [p]
    if not p.is_absolute() and len(p.parts) == 1:  # a bare name: look in MJCF_DIR first
        d = _mjcf_dir()
        candidates = [d / p, d / f"{p}.xml", p]
    for c in candidates:
        if c.is_file():
            if c.suffix == ".urdf":
                return mujoco.MjModel.from_xml_string(convert_urdf(c))
            return mujoco.MjModel.from_xml_path(str(c))
    raise FileNotFoundError(f"no model {name_or_path!r}; looked at "
                            + ", ".join(str(c) for c in candidates))
