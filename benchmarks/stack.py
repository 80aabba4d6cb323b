"""The planner-guided recipe on the workspace, timed whole: bank, training, held-out run.

    python benchmarks/stack.py                                  # seeds 0 1, all cores
    python benchmarks/stack.py --seeds 0 --workers 2
    python benchmarks/stack.py --scenes 64 --episodes 20 -- ppo.total_env_steps=2e5   # a smoke run
    python benchmarks/stack.py --seeds 0 --robot panda          # another arm: its bank, policy and run

The three shipped commands, each in a fresh process and timed from outside:

    python -m armjax plan bank -o <bank> env=arm_reach_obstacles_workspace planning.workers=W
    python train.py env=arm_track_workspace env.track.bank=<bank> seed=S
    python -m armjax plan run <run> env=arm_reach_obstacles_workspace planning.timing.acceleration=4 planning.workers=W

The bank does not depend on the policy's seed, so it is planned once and its
time is counted in every seed's recipe (`wall_s` = bank + training + run).
Goals (issue: reach anywhere): ≥ 95 % settled success and ≤ 1 % collisions
on the 1000 held-out scenes; the recipe ≤ 10 min on one GPU, ≤ 60 min on a
CPU.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402

from benchmarks.common import print_table, run_timed, seed_summary, write_results  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
TASK, TRACK = "arm_reach_obstacles_workspace", "arm_track_workspace"
GOALS = {"success": 0.95, "collision": 0.01, "wall_s": {"cpu": 3600.0, "gpu": 600.0}}


def _arm(args: argparse.Namespace) -> list[str]:
    return [f"robot={args.robot}"] if args.robot else []


def run_seed(seed: int, bank: Path, bank_s: float, runs_dir: Path, args: argparse.Namespace) -> dict:
    name = f"{TRACK}-seed{seed}"
    train_s, _ = run_timed([sys.executable, "train.py", f"env={TRACK}", f"env.track.bank={bank}", f"seed={seed}",
                            f"runs_dir={runs_dir}", f"run_name={name}", "progress=false", "compile_cache=null",
                            *_arm(args), *args.overrides], args.timeout, ROOT)
    summary = json.loads((runs_dir / name / "summary.json").read_text())
    out = runs_dir / f"{name}-run.json"
    run_s, _ = run_timed([sys.executable, "-m", "armjax", "plan", "run", str(runs_dir / name), "--json", str(out),
                          f"env={TASK}", "planning.timing.acceleration=4", f"planning.workers={args.workers}",
                          f"planning.episodes={args.episodes}", *_arm(args)], args.timeout, ROOT)
    stack = json.loads(out.read_text())
    tracking = stack["tracking"]
    return {
        "seed": seed, "success": tracking["success_rate"], "collision": tracking["collision_rate"],
        **{k: tracking.get(f"collision_{k}_rate") for k in ("table", "self", "obstacle")},
        "planned": stack["planned"], "plan_ms_p50": stack["plan_ms_p50"],
        "bank_s": round(bank_s, 1), "train_s": round(train_s, 1), "run_s": round(run_s, 1),
        "wall_s": round(bank_s + train_s + run_s, 1), "physics": summary["physics"],
        "env_steps": summary["env_steps"],
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    p.add_argument("--workers", type=int, default=os.cpu_count(), help="planning processes (default: all cores)")
    p.add_argument("--scenes", type=int, default=8192, help="training bank scenes")
    p.add_argument("--episodes", type=int, default=1000, help="held-out scenes")
    p.add_argument("--runs-dir", type=Path, default=None, help="where the bank and runs go (default: a temporary folder)")
    p.add_argument("--timeout", type=float, default=3600.0, help="seconds per command")
    p.add_argument("--tag", default=None, help="suffix of the results file (default: machine)")
    p.add_argument("--robot", default=None, help="the arm (robot=) of the bank, the training and the held-out run")
    p.add_argument("overrides", nargs="*", help="extra train.py overrides, after `--`")
    args = p.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        runs_dir = (args.runs_dir or Path(tmp)).resolve()
        runs_dir.mkdir(parents=True, exist_ok=True)
        bank = runs_dir / f"{TRACK}.npz"
        bank_s, _ = run_timed([sys.executable, "-m", "armjax", "plan", "bank", "-o", str(bank), f"env={TASK}",
                               f"planning.scenes={args.scenes}", f"planning.workers={args.workers}", *_arm(args)],
                              args.timeout, ROOT)
        rows = []
        for seed in args.seeds:
            rows.append(run_seed(seed, bank, bank_s, runs_dir, args))
            print_table(rows[-1:], header=len(rows) == 1)
    kind = "cpu" if jax.default_backend() == "cpu" else "gpu"  # only now: the commands need the accelerator
    goals = {**GOALS, "wall_s": GOALS["wall_s"][kind]}
    med, met = seed_summary(rows, goals, "recipe")
    write_results("stack-workspace", rows, vars(args), tag=args.tag, median=med, goals=goals, seeds_meeting=met)


if __name__ == "__main__":
    main()
