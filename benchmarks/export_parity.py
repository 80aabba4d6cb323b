"""Exported vs JAX: held-out success of each action space's policy through ONNX and NumPy.

    python benchmarks/export_parity.py --run continuous=runs/a cartesian_steps=runs/b
    python benchmarks/export_parity.py --train continuous cartesian_steps --steps 1e6
    python benchmarks/export_parity.py --run arm_track=runs/track            # the tracking policy

For each run: the JAX policy on `--episodes` held-out scenes
(`scenes.evaluate_run`), then the same scenes played with the policy
exported to `.onnx` and to `.npz` (`deploy.exported_success`: the exported
policy's actions called back from the compiled rollout each step), and the
largest action gap on those scenes' first observations (`deploy.verify`).
Goal: exported success within 1 point of JAX's. With `--train`, each space is
first trained briefly on arm_reach (`python train.py env=arm_reach
action_space=<name>`, one process per space). Writes `results/export_parity-<machine>.json`.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from armjax import deploy, scenes, spaces  # noqa: E402
from armjax.cli.runs import load  # noqa: E402
from benchmarks.common import print_table, run_timed, write_results  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
GOAL_POINTS = 1.0  # |exported - JAX| success, percentage points


def train(space: str, steps: float, runs_dir: Path, timeout: float) -> tuple[Path, float]:
    """(run directory, wall seconds) of a brief arm_reach training of `space`."""
    cmd = [sys.executable, "train.py", "env=arm_reach", f"action_space={space}", f"ppo.total_env_steps={int(steps)}",
           f"runs_dir={runs_dir}", f"run_name={space}", "progress=false", "video=false"]
    wall, _ = run_timed(cmd, timeout, ROOT)
    return runs_dir / space, wall


def parity(label: str, run_dir: Path, episodes: int, tmp: Path) -> dict:
    """One row: JAX, ONNX and NumPy held-out success of the run at `run_dir`."""
    run = load(run_dir)
    files = {"onnx": deploy.export_onnx(run, tmp / f"{label}.onnx"),
             "numpy": deploy.export_numpy(run, tmp / f"{label}.npz")}
    held_out = np.asarray(scenes.scene_set(run.env, episodes).obs)
    row = {"policy": label, "env": run.config.env.name, "space": run.space.name,
           "jax": scenes.evaluate_run(run, episodes)["success_rate"]}
    for fmt, path in files.items():
        row[fmt] = deploy.exported_success(run, deploy.load_policy(path), episodes)["success_rate"]
        row[f"{fmt}_gap"] = deploy.verify(run, path, held_out).max_abs_gap
    row["worst_points"] = 100 * max(abs(row["onnx"] - row["jax"]), abs(row["numpy"] - row["jax"]))
    row["within_goal"] = row["worst_points"] <= GOAL_POINTS
    return row


def _pairs(items: list[str]) -> dict[str, Path]:
    out = {}
    for item in items:
        label, sep, path = item.partition("=")
        if not sep or not path:
            raise SystemExit(f"--run {item!r}: expected <space or label>=<run dir>")
        out[label] = Path(path)
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", nargs="+", default=[], metavar="LABEL=DIR", help="trained runs (label: the space)")
    p.add_argument("--train", nargs="+", default=[], choices=list(spaces.SPACES), metavar="SPACE",
                   help="train these spaces briefly on arm_reach first")
    p.add_argument("--steps", type=float, default=1.5e6, help="env steps per --train run")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--timeout", type=float, default=3600.0, help="per training (s)")
    p.add_argument("--tag", default=None, help="results file tag (default: the machine)")
    args = p.parse_args(argv)

    runs = _pairs(args.run)
    rows, trained = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for space in args.train:
            runs[space], trained[space] = train(space, args.steps, tmp / "runs", args.timeout)
        if not runs:
            raise SystemExit("nothing to compare: give --run LABEL=DIR or --train SPACE")
        for i, (label, run_dir) in enumerate(runs.items()):
            rows.append(parity(label, run_dir, args.episodes, tmp))
            if label in trained:
                rows[-1]["train_wall_s"] = round(trained[label], 1)
            print_table([rows[-1]], header=i == 0)
    config = {**vars(args), "runs": {k: str(v) for k, v in runs.items() if k not in trained},
              "goal_points": GOAL_POINTS}
    write_results("export_parity", rows, config, tag=args.tag)


if __name__ == "__main__":
    main()
