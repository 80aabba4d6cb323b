"""A sweep end to end on this machine, with Hydra's basic launcher.

    python benchmarks/sweep.py                                  # the 2 × 3 grid of arm_reach
    python benchmarks/sweep.py -- ppo.total_env_steps=3e5      # overrides added to the sweep's command

runs, as a user would,

    python train.py -m env=arm_reach seed=0,1,2 ppo.learning_rate=1e-3,3e-4 runs_dir=<scratch> run_name=sweep

timed whole (process start to exit), and writes
`benchmarks/results/sweep-<machine>.json` (one row per run: its swept
values, status, held-out evaluation and its setup and training seconds,
then a row for the whole command) and `sweep-<machine>.md` (the summary
table the sweep wrote). The compile cache is a fresh folder, so the sweep
pays what a first sweep on a new machine pays: each distinct program (one
per learning rate: it is a constant of the program; the seed is an input)
compiles cold once, and the other runs load it.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks.common import RESULTS_DIR, machine_tag, run_timed, write_results  # noqa: E402

GRID = ["env=arm_reach", "seed=0,1,2", "ppo.learning_rate=1e-3,3e-4"]
TIMES = ("setup_s", "compile_s", "train_s", "checkpoint_s", "eval_s", "total_s")


def _number(text: str) -> float | None:
    return float(text) if text not in ("", None) else None


def run_rows(sweep_dir: Path) -> list[dict]:
    """One row per run: summary.csv's columns with the run's own timings (summary.json)."""
    with (sweep_dir / "summary.csv").open() as f:
        table = list(csv.DictReader(f))
    rows = []
    for r in table:
        summary = json.loads((Path(r["run_dir"]) / "summary.json").read_text())
        rows.append({"job": int(r["job"]), "swept": r["swept"], "status": r["status"],
                     "success": _number(r["success"]), "collisions": _number(r["collisions"]),
                     "final_dist_cm": _number(r["final_dist_cm"]), "env_steps": int(r["env_steps"]),
                     **{k: summary.get(k) for k in TIMES}})
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tag", default=None, help="results file tag (default: the machine's)")
    p.add_argument("--timeout", type=float, default=3 * 3600)
    p.add_argument("overrides", nargs="*", help="after --: added to the sweep's command")
    args = p.parse_args()
    load_before = list(os.getloadavg())
    with tempfile.TemporaryDirectory(prefix="armjax-sweep-") as scratch:
        scratch = Path(scratch)
        cmd = [sys.executable, str(ROOT / "train.py"), "-m", *GRID, *args.overrides, f"runs_dir={scratch}",
               "run_name=sweep", f"compile_cache={scratch / 'jax-cache'}", "progress=false"]
        wall, stdout = run_timed(cmd, args.timeout, cwd=ROOT)
        rows = run_rows(scratch / "sweep")
        summary_md = (scratch / "sweep" / "summary.md").read_text()
    print(stdout)
    rows.append({"job": "all", "swept": "the whole command", "status": "done" if all(
        r["status"] == "done" for r in rows) else "failed", "total_s": round(wall, 1)})
    tag = args.tag or machine_tag()
    command = "python train.py -m " + " ".join(GRID + args.overrides) + " runs_dir=<scratch> run_name=sweep"
    write_results("sweep", rows, {"command": command, "launcher": "basic", "compile_cache": "fresh"}, tag=tag,
                  wall_s=round(wall, 1), load_average={"before": load_before, "after": list(os.getloadavg())})
    md = RESULTS_DIR / f"sweep-{tag}.md"
    md.write_text(f"<!-- {command}: the sweep's summary.md, {wall:.0f} s wall -->\n" + summary_md)
    print(f"wrote {md}; the sweep took {wall:.0f} s")


if __name__ == "__main__":
    main()
