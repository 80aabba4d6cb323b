"""Shared pieces of the benchmark scripts: machine description, tables, JSON results."""

from __future__ import annotations

import datetime
import functools
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any, Iterable

import jax

RESULTS_DIR = Path(__file__).resolve().parent / "results"
PACKAGES = ("armjax", "jax", "jaxlib", "mujoco", "mujoco-mjx", "flax", "optax", "brax", "torch", "stable-baselines3", "gymnasium")


@functools.cache  # cpu_model and cpu_generation both read it, once a process
def _cpuinfo() -> dict[str, str]:
    """The first processor's fields of /proc/cpuinfo (empty where there is none)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return {}
    fields = {}
    for line in text.split("\n\n")[0].splitlines():
        key, _, value = line.partition(":")
        fields[key.strip()] = value.strip()
    return fields


def cpu_model() -> str:
    return _cpuinfo().get("model name") or platform.processor() or "unknown"


def cpu_generation() -> dict[str, Any]:
    """Family and model numbers and the widest vector instructions: a cloud VM
    named only "AMD EPYC" runs on hosts of different generations, and XLA's
    vectorised code gains more than MuJoCo C's from AVX-512."""
    info = _cpuinfo()
    flags = set(info.get("flags", "").split())
    isa = next((name for name, flag in (("avx512", "avx512f"), ("avx2", "avx2")) if flag in flags), None)
    return {"cpu_family": info.get("cpu family"), "cpu_model_number": info.get("model"), "vector_isa": isa}


def machine() -> dict[str, Any]:
    dev = jax.devices()[0]
    return {
        "cpu": cpu_model(),
        **cpu_generation(),
        "cores": os.cpu_count(),
        "jax_backend": jax.default_backend(),
        "device": dev.device_kind,
        "device_count": jax.device_count(),
        "hostname": platform.node(),
        "python": platform.python_version(),
    }


def machine_tag() -> str:
    """Short file-name tag: `cpu-2core`, `nvidia-h100-80gb-hbm3`, ..."""
    if jax.default_backend() == "cpu":
        return f"cpu-{os.cpu_count()}core"
    kind = jax.devices()[0].device_kind
    n = jax.device_count()
    tag = re.sub(r"[^a-z0-9]+", "-", kind.lower()).strip("-")
    return tag if n == 1 else f"{tag}-x{n}"


def versions() -> dict[str, str]:
    out = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def run_timed(cmd: list[str], timeout: float, cwd: Path) -> tuple[float, str]:
    """(wall-clock seconds, stdout) of `cmd`, printed first; a failure shows
    the command's last output and stops the benchmark."""
    print("$", " ".join(cmd), flush=True)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.stderr.write(proc.stdout[-4000:] + proc.stderr[-4000:])
        raise SystemExit(f"{' '.join(cmd[1:4])} exited with {proc.returncode}")
    return wall, proc.stdout


def seed_summary(rows: list[dict], goals: dict, what: str) -> tuple[dict, dict]:
    """(medians, seeds meeting each goal) of per-seed rows with success,
    collision and wall_s, printed as one line; `what`: what wall_s times."""
    med = {k: statistics.median(r[k] for r in rows) for k in ("success", "collision", "wall_s")}
    met = {k: sum(r[k] >= goals[k] if k == "success" else r[k] <= goals[k] for r in rows)
           for k in ("success", "collision", "wall_s")}
    print(f"median over {len(rows)} seed(s): success {med['success']:.1%}  collisions {med['collision']:.1%}  "
          f"{what} {med['wall_s']:.0f} s  (goals >= {goals['success']:.0%}, <= {goals['collision']:.0%}, "
          f"<= {goals['wall_s']:.0f} s; met by {met['success']}/{met['collision']}/{met['wall_s']} of {len(rows)})")
    return med, met


def write_results(name: str, rows: list[dict], config: dict, tag: str | None = None, **extra: Any) -> Path:
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    path = RESULTS_DIR / f"{name}-{tag or machine_tag()}.json"
    doc = {
        "benchmark": name,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": machine(),
        "versions": versions(),
        "config": config,
        "rows": rows,
        **extra,
    }
    path.write_text(json.dumps(doc, indent=2, default=str) + "\n")
    print(f"wrote {path}")
    return path


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:,.0f}" if abs(v) >= 100 else f"{v:.3g}"
    return str(v)


def print_table(rows: Iterable[dict], header: bool = True) -> None:
    rows = list(rows)
    if not rows:
        return
    keys = list(rows[0])
    widths = {k: max(len(k), 14) for k in keys}
    if header:
        print("  ".join(k.rjust(widths[k]) for k in keys))
    for r in rows:
        print("  ".join(_fmt(r.get(k)).rjust(widths[k]) for k in keys), flush=True)
