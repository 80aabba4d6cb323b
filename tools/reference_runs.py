"""Behaviour-preservation check: three short training runs, compared bit for bit.

    python tools/reference_runs.py record   # writes tests/reference/<cpu generation>/<name>/{metrics.jsonl,eval.json}
    python tools/reference_runs.py check    # runs them again and compares every number

Each run is `python train.py <overrides>` on the CPU (MuJoCo C backend) in a
scratch directory. Timing fields (wall_s, env_steps_per_s) are dropped; every
other column of the reference must be equal, float for float (columns added
since are listed, not compared). XLA's CPU code differs between processor
generations, so references are kept per generation
(tests/reference/<family>-<model>-<isa>/<name>/, the CPU stored beside
them): `check` compares against this machine's; on a generation without
any, `record` at the commit before a refactor, then `check` after it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks.common import cpu_generation, cpu_model  # noqa: E402


def _generation() -> str:
    g = cpu_generation()
    return f"{g['cpu_family']}-{g['cpu_model_number']}-{g['vector_isa']}"


REFERENCE = ROOT / "tests" / "reference" / _generation()
RUNS = {
    "arm_reach": ["env=arm_reach", "ppo.total_env_steps=3e5", "seed=0"],
    "arm_reach_obstacles": ["env=arm_reach_obstacles", "ppo.total_env_steps=3e5", "seed=0"],
    "h_ppo": ["action_space=h_ppo", "ppo.total_env_steps=2e5"],
}
TIMING = {"wall_s", "env_steps_per_s"}


def run(name: str, scratch: Path) -> dict:
    """The run's metrics rows (timing dropped) and eval.json."""
    cmd = [sys.executable, str(ROOT / "train.py"), *RUNS[name], f"run_name={name}", f"runs_dir={scratch}",
           "physics=mujoco", "progress=false", "compile_cache=null"]
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    rows = [json.loads(line) for line in (scratch / name / "metrics.jsonl").read_text().splitlines() if line]
    rows = [{k: v for k, v in r.items() if k not in TIMING} for r in rows]
    return {"metrics": rows, "eval": json.loads((scratch / name / "eval.json").read_text())}


def differences(want: dict, got: dict) -> list[str]:
    out = []
    if len(want["metrics"]) != len(got["metrics"]):
        out.append(f"{len(got['metrics'])} metrics rows, reference {len(want['metrics'])}")
    for i, (a, b) in enumerate(zip(want["metrics"], got["metrics"])):
        # columns added since the reference are new figures, not changed ones
        for k in sorted(a):
            if a.get(k) != b.get(k):
                out.append(f"iteration {i + 1} {k}: {b.get(k)!r}, reference {a.get(k)!r}")
    if want["eval"] != got["eval"]:
        out.append(f"eval.json: {json.dumps(got['eval'])}, reference {json.dumps(want['eval'])}")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mode", choices=("record", "check"))
    p.add_argument("--runs", nargs="+", choices=tuple(RUNS), default=list(RUNS))
    args = p.parse_args(argv)
    failed = 0
    with tempfile.TemporaryDirectory() as scratch:
        for name in args.runs:
            got = run(name, Path(scratch))
            ref = REFERENCE / name
            if args.mode == "check" and not ref.is_dir():
                print(f"{name}: no reference for this CPU generation ({REFERENCE.name}); record one at the "
                      "commit before the change, then check", file=sys.stderr)
                failed += 1
                continue
            if args.mode == "record":
                ref.mkdir(parents=True, exist_ok=True)
                (ref / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in got["metrics"]))
                (ref / "eval.json").write_text(json.dumps(got["eval"], indent=2) + "\n")
                (ref / "command.json").write_text(json.dumps(
                    {"overrides": RUNS[name], "cpu": cpu_model(), **cpu_generation()}, indent=2) + "\n")
                print(f"{name}: recorded {len(got['metrics'])} iterations")
                continue
            want = {"metrics": [json.loads(x) for x in (ref / "metrics.jsonl").read_text().splitlines() if x],
                    "eval": json.loads((ref / "eval.json").read_text())}
            diff = differences(want, got)
            failed += bool(diff)
            new = sorted(set(got["metrics"][0]) - set(want["metrics"][0])) if got["metrics"] else []
            print(f"{name}: " + ("bitwise equal" if not diff else f"{len(diff)} differences")
                  + (f" (new columns: {', '.join(new)})" if new else ""))
            for line in diff[:10]:
                print("   ", line)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
