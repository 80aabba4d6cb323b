"""Collects benchmarks/results/*.json into REPORT.md (tables) and PNG plots.

    python benchmarks/report.py            # writes benchmarks/results/REPORT.md and *.png

Every number and curve comes from a results file written by a benchmark
script; the report adds nothing by hand. Missing or unreadable files are
skipped (and listed), missing fields print as "–".
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import sys
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"
EXCLUDE = ("*-test.json", "*-smoke.json")
THROUGHPUT_PREFIXES = ("env_throughput", "train_throughput")
COMPARE_PREFIX = "compare_"


def load(results: Path, exclude: tuple[str, ...]) -> tuple[dict[str, dict], list[str]]:
    docs, skipped = {}, []
    for path in sorted(results.glob("*.json")):
        if any(fnmatch.fnmatch(path.name, pat) for pat in exclude):
            continue
        try:
            doc = json.loads(path.read_text())
            if not isinstance(doc.get("rows"), list):
                raise ValueError("no rows")
        except (OSError, ValueError) as e:
            skipped.append(f"{path.name} ({e})")
            continue
        docs[path.stem] = doc
    return docs, skipped


def fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        if v == 0:
            return "0"
        if abs(v) >= 1000:
            return f"{v:,.0f}"
        if abs(v) >= 10:
            return f"{v:.1f}"
        return f"{v:.3g}"
    return str(v).replace("|", "/")


def table(rows: list[dict], columns: list[str]) -> list[str]:
    cols = [c for c in columns if any(c in r for r in rows)]
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    out += ["| " + " | ".join(fmt(r.get(c)) for c in cols) + " |" for r in rows]
    return out


def machine_line(doc: dict) -> str:
    m, v = doc.get("machine", {}), doc.get("versions", {})
    vers = ", ".join(f"{k} {v[k]}" for k in sorted(v))
    load = doc.get("load_average")
    load_s = ""
    if isinstance(load, dict):
        b, a = ([round(x, 2) for x in load.get(k) or []] for k in ("before", "after"))
        load_s = f"; 1/5/15-min load average before {b}, after {a} (shared machine)"
    generation = ""
    if m.get("cpu_family"):
        generation = f" (family {m['cpu_family']} model {m['cpu_model_number']}, {m.get('vector_isa') or 'no AVX2'})"
    note = f" {doc['note']}" if doc.get("note") else ""
    return (
        f"{m.get('cpu', '?')}{generation}, {m.get('cores', '?')} cores, JAX backend {m.get('jax_backend', '?')} "
        f"({m.get('device', '?')}); {doc.get('date', '?')}{load_s}.{note} Versions: {vers}."
    )


def throughput_series(docs: dict[str, dict]) -> dict[str, list[tuple[int, float]]]:
    series: dict[str, list[tuple[int, float]]] = {}
    for name, doc in docs.items():
        if not name.startswith(THROUGHPUT_PREFIXES):
            continue
        tag = name.split("-", 1)[1] if "-" in name else name
        kind = name.split("-", 1)[0]
        for r in doc["rows"]:
            n, sps = r.get("num_envs"), r.get("env_steps_per_s") or r.get("train_steps_per_s")
            if n is None or sps is None:
                continue
            backend = r.get("backend") or r.get("physics") or "?"
            series.setdefault(f"{kind} {backend} ({tag})", []).append((n, sps))
            if r.get("raw_batch_steps_per_s"):
                # per file: two files of one tag may come from different machines
                series.setdefault(f"raw mujoco.batch ({tag}, {kind})", []).append((n, r["raw_batch_steps_per_s"]))
    return {k: sorted(set(v)) for k, v in series.items()}


def plot_throughput(series: dict, out: Path) -> bool:
    if not series:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4.5))
    for label, pts in sorted(series.items()):
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=label)
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("number of envs")
    ax.set_ylabel("env steps / s")
    ax.set_title("Throughput vs number of envs")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return True


def _plot_points(pts: list, min_episodes: float) -> list:
    """Points resting on at least `min_episodes` episodes (where recorded), one
    per wall time: iterations run in one compiled chunk share the chunk's end
    time, and the last of them is what the host saw then."""
    by_wall: dict[float, list] = {}
    for p in pts:
        if len(p) < 4 or p[3] >= min_episodes:
            by_wall[p[0]] = p
    return [by_wall[w] for w in sorted(by_wall)]


def plot_curves(name: str, doc: dict, out: Path) -> bool:
    curves = doc.get("curves") or {}
    curves = {k: v for k, v in curves.items() if v}
    if not curves:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    target = (doc.get("config") or {}).get("target")
    min_ep = (doc.get("config") or {}).get("min_episodes", 100)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, pts in sorted(curves.items()):
        pts = _plot_points(pts, min_ep)
        ax.plot([p[0] for p in pts], [p[2] for p in pts], ".-", label=label)
    if target:
        ax.axhline(target, color="gray", ls="--", lw=0.8, label=f"target {target}")
    ax.set_xscale("log")
    ax.set_xlabel("wall-clock s (compilation included)")
    ax.set_ylabel("training success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"{name}: success vs wall-clock")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return True


COMPARE_COLS = [
    "trainer", "physics", "num_envs", "env_steps_per_s", "env_steps_per_s_incl_compile", "compile_s",
    "first_step_s", "time_to_98_s", "steps_to_98", "env_steps", "wall_s", "max_success", "notes",
]
THROUGHPUT_COLS = ["backend", "physics", "num_envs", "env_steps_per_s", "train_steps_per_s", "bare_rollout_steps_per_s",
                   "ratio_to_bare", "raw_batch_steps_per_s", "ratio_to_raw", "compile_s"]


# the held-out figures of the workspace rows, where a results file has them
HELDOUT_COLS = ["collision_table_rate", "collision_self_rate", "collision_obstacle_rate", "reach_speed_p95",
                "overshoot_p95"]


def _command_section(found: dict, task: str) -> list[str]:
    """The shipped `python train.py env=<task>` per seed (benchmarks/obstacles.py)."""
    if not found:
        return []
    lines = [f"## The shipped command (env={task})", "",
             f"`python train.py env={task}` per seed in a fresh process, its whole wall-clock time taken from "
             "outside, then the policy on the 1000 held-out scenes, deterministic "
             f"(`benchmarks/obstacles.py --env {task}`).", ""]
    for name, doc in found.items():
        lines += [f"### {name}", "", machine_line(doc), ""]
        if doc["config"].get("commands"):  # a run made by hand, not by benchmarks/obstacles.py
            lines += ["Commands: " + doc["config"]["commands"], ""]
        columns = ["seed", "physics", "num_envs", "success", "collision", "timeouts", "wall_s", "setup_s",
                   "compile_s", "train_s", "checkpoint_s", "eval_s"]
        columns += [c for c in ["compile_cache"] + HELDOUT_COLS if any(c in r for r in doc["rows"])]
        lines += table(doc["rows"], columns) + [""]
        if doc.get("median"):
            g, met = doc.get("goals", {}), doc.get("seeds_meeting", {})
            row = {"median of": f"{len(doc['rows'])} seeds", **doc["median"],
                   "goals": f"≥ {g.get('success')} / ≤ {g.get('collision')} / ≤ {g.get('wall_s')} s",
                   "seeds meeting each": " / ".join(str(met.get(k, "–")) for k in ("success", "collision", "wall_s"))}
            lines += table([row], list(row)) + [""]
    return lines


# the sections that are one table per results file: (file prefix, title, intro, columns)
SIMPLE_SECTIONS = (
    ("planners", "Planners side by side (OMPL's, held-out scenes)",
     "Each planner on the same scenes, interleaved per scene; paths played at half speed, and the "
     "RRTConnect trajectory timed by TOPP-RA (`benchmarks/planners.py`). A `rrt (hand-written RRT*)` row "
     "is the planner armjax had before OMPL, measured at commit e731eef (`git checkout e731eef && python "
     "benchmarks/planners.py`); it lost to RRTConnect on every column and was removed.",
     ["planner", "plans_found", "plan_ms_p50", "plan_ms_p95", "length_median", "length_common_median",
      "state_checks_per_s", "callback_share", "success", "collision"]),
    ("ik", "Inverse kinematics (held-out obstacle targets)",
     "Batched damped least squares from many restarts, kept where collision-free (`benchmarks/ik.py`).",
     ["targets", "success", "out_of_reach", "colliding_only", "compile_s", "per_target_ms", "error_mm_p50",
      "error_mm_p95", "error_mm_max", "goals_per_target"]),
    ("hierarchy", "Planner-guided PPO (held-out and hard obstacle scenes)",
     "PPO alone, the planner alone (IK → OMPL → spline + TOPP-RA, open loop) and the planner with the "
     "tracking policy; pushed rows move the arm mid-path (`benchmarks/hierarchy.py`).",
     ["set", "method", "episodes", "success", "collision", "table", "self", "obstacle", "path_joint_rad",
      "path_cartesian_m", "time_to_target_s", "plan_ms_p50", "plan_ms_p95"]),
    ("stack", "The planner-guided stack, whole recipe (across the workspace)",
     "Plan the bank, train the tracking policy on it, play the 1000 held-out obstacle scenes, timed "
     "whole (`benchmarks/stack.py`).",
     ["seed", "success", "collision", "table", "self", "obstacle", "planned", "plan_ms_p50", "bank_s",
      "train_s", "run_s", "wall_s"]),
    ("generalisation", "Generalisation (every policy on every held-out set it can play)",
     "Success in the set's own mode, the touch outcome, collisions by kind (`benchmarks/generalisation.py`).",
     ["policy", "heldout", "success", "reach", "collision", "table", "self", "obstacle", "final_distance_m",
      "reach_step_p50", "reach_speed_p50"]),
    ("compile_time", "Compile time of a training start",
     "Each program of a `train.py` start, and the env step with its parts switched off one by one, "
     "compiled alone and cold (`benchmarks/compile_time.py`): a part's share is the difference of two rows.",
     ["table", "part", "trace_lower_s", "compile_s"]),
    ("deploy_parity", "Deployment: the robot-side loop against the compiled evaluation",
     "The same 1000 held-out scenes played by the compiled evaluation (without and with the JAX checker) and by "
     "the `Controller` on a simulated arm (exported policy, NumPy task model and checker, no shaping, as fast as it "
     "runs); `new_collisions`: collisions the controller has that the compiled evaluation does not "
     "(`benchmarks/deploy.py --sections parity`).",
     ["policy", "episodes", "compiled_success", "compiled_collision", "compiled_checked_success",
      "controller_success", "controller_collision", "new_collisions", "same_success_as_checked"]),
    ("deploy_shaping", "Deployment: command shaping",
     "Success and peak joint acceleration and jerk (any joint, any episode) of the commanded setpoints and of the "
     "measured motion, per shaper (`benchmarks/deploy.py --sections shaping`).",
     ["policy", "shaping", "episodes", "success", "collision", "peak_acc_commanded", "peak_jerk_commanded",
      "peak_acc_measured", "peak_jerk_measured", "jerk_reduction_measured"]),
    ("deploy_latency", "Deployment: the real-time loop (50 Hz policy, 500 Hz servo)",
     "Paced to the wall clock on a simulated arm: per-stage time of every policy cycle and servo tick, and the "
     "deadline misses (`benchmarks/deploy.py --sections latency`).",
     ["policy", "loop", "stage", "n", "p50_us", "p99_us", "max_us", "policy_steps", "misses_policy",
      "misses_servo", "success"]),
    ("deploy_adapt", "Deployment: online adaptation",
     "Record on a mismatched simulated arm, identify the mismatch, fine-tune around it, then 1000 held-out scenes "
     "on both arms before and after (`python -m armjax deploy adapt`).",
     ["policy", "arm", "success", "collision", "timeouts", "mismatch", "estimate", "fine_tune_steps"]),
    ("deploy_inference", "Deployment: inference, one observation at a time",
     "The exported policy in ONNX Runtime and in the NumPy runtime, microseconds a call "
     "(`benchmarks/deploy_inference.py`).",
     ["space", "ops", "onnx_p50", "onnx_p99", "onnx_max", "numpy_p50", "numpy_p99", "numpy_max"]),
    ("shaping", "Shaping on step sequences",
     "Synthetic target sequences through each shaper on the simulated arm: peaks commanded and measured, the gap "
     "to the unshaped arm, the cost per call (`benchmarks/shaping.py`).",
     ["sequence", "shaper", "cmd_acc_peak", "cmd_jerk_peak", "meas_acc_peak", "meas_jerk_peak", "cmd_jerk_reduction",
      "meas_jerk_reduction", "gap_rms_rad", "cycle_p99_us", "set_target_p99_us", "next_p99_us"]),
    ("safety", "Safety filter (held-out scenes)",
     "One obstacle policy with the deployment filter off and at several clearances "
     "(`python -m armjax deploy safety`).",
     ["filter", "success_rate", "collision_rate", "timeouts", "min_clearance_p5_m"]),
    ("sweep", "Sweeps: a 3 × 2 grid with the basic launcher",
     "`python train.py -m env=arm_reach seed=0,1,2 ppo.learning_rate=1e-3,3e-4` end to end, a fresh compile "
     "cache; each run's held-out evaluation and times, then the whole command's wall time "
     "(`benchmarks/sweep.py`).",
     ["job", "swept", "status", "success", "collisions", "final_dist_cm", "setup_s", "train_s", "total_s"]),
    ("seeds", "Seeds of one setting: vmapped in one process, or a process each",
     "The same seeds trained as one vmapped `make_train` program and as one `python train.py` each, one after "
     "the other, each from an empty compile cache; wall time from process start to exit (`benchmarks/seeds.py`).",
     ["repeat", "way", "seeds", "processes", "wall_s", "setup_s", "train_s", "final_success"]),
)


def _compare_section(docs: dict, results: Path) -> list[str]:
    compares = {k: v for k, v in docs.items() if k.startswith(COMPARE_PREFIX)}
    if not compares:
        return []
    lines = ["## Trainer comparisons", "",
             "`env_steps_per_s`: training throughput with compilation excluded; "
             "`time_to_98_s`: wall-clock from start (compilation included) to the first logged "
             "training success ≥ 0.98 (– = not reached within the budget). Ratio rows: steps/s "
             "armjax ÷ other, time other ÷ armjax.", ""]
    for name, doc in compares.items():
        lines += [f"### {name}", "", machine_line(doc), ""]
        lines += table(doc["rows"], COMPARE_COLS) + [""]
        png = results / f"{name}-success.png"
        if plot_curves(name, doc, png):
            lines += [f"![{name} success vs wall-clock]({png.name})", ""]
    return lines


def _throughput_section(docs: dict, results: Path) -> list[str]:
    thr = {k: v for k, v in docs.items() if k.startswith(THROUGHPUT_PREFIXES)}
    if not thr:
        return []
    lines = ["## Throughput", ""]
    if plot_throughput(throughput_series(thr), results / "throughput.png"):
        lines += ["![throughput vs number of envs](throughput.png)", ""]
    for name, doc in thr.items():
        lines += [f"### {name}", "", machine_line(doc), ""]
        lines += table(doc["rows"], THROUGHPUT_COLS) + [""]
    return lines


def _solve_section(docs: dict) -> list[str]:
    solves = {k: v for k, v in docs.items() if k.startswith("time_to_solve")}
    if not solves:
        return []
    lines = ["## Time to 98% deterministic success (arm_reach)", "",
             "Compilation + training wall-clock until a deterministic evaluation on 1000 fresh "
             "episodes reaches 98%; medians over seeds (`benchmarks/time_to_solve.py`).", ""]
    columns = ("cache", "physics", "num_envs", "seeds_solved", "median_time_to_solve_s",
               "median_env_steps_to_solve", "median_compile_s")
    for name, doc in solves.items():
        summary = doc.get("summary") or []
        summary = summary if isinstance(summary, list) else [summary]
        lines += [f"### {name}", "", machine_line(doc), ""]
        lines += table(summary, [c for c in columns if any(c in r for r in summary)]) + [""]
    return lines


def _robust_section(docs: dict, results: Path) -> list[str]:
    robust = {k: v for k, v in docs.items() if k.startswith("robustness")}
    if not robust:
        return []
    lines = ["## Robustness (arm_reach_obstacles, held-out scenes)", "",
             "Each policy on the same 1000 held-out scenes, on the nominal arm and on dynamics it "
             "was not trained on (`armjax.scenes.PERTURBED`; `benchmarks/robustness.py`).", ""]
    for name, doc in robust.items():
        lines += [f"### {name}", "", machine_line(doc), ""]
        lines += table(doc["rows"], ["policy", "dynamics", "env", "success_rate", "collision_rate",
                                     "min_clearance_median_m", "episodes", "training"]) + [""]
        if (results / f"{name}.png").exists():
            lines += [f"![{name}]({name}.png)", ""]
    return lines


def _profile_section(docs: dict) -> list[str]:
    """`benchmarks/profile.py`'s tables per file: the whole command cold and
    warm, each program's compile, each part of an iteration, the host's work."""
    found = {k: v for k, v in docs.items() if k.startswith("profile-")}
    if not found:
        return []
    lines = ["## Where a start spends its time", "",
             "`python benchmarks/profile.py --env <task> --whole cold-warm [-- overrides]`: the whole command "
             "in fresh processes, then each program's compile and each part of a PPO iteration compiled alone "
             "(parts of the update are timed alone, so they need not add up to it).", ""]
    for name, doc in found.items():
        lines += [f"### {name}", "", machine_line(doc), ""]
        if doc["config"].get("command"):
            lines += [f"`{doc['config']['command']}`", ""]
        for kind in dict.fromkeys(r.get("table") for r in doc["rows"]):
            rows = [{k: v for k, v in r.items() if k not in ("table", "command")} for r in doc["rows"]
                    if r.get("table") == kind]
            lines += table(rows, list(dict.fromkeys(k for r in rows for k in r))) + [""]
    return lines


def _simple_sections(docs: dict) -> list[str]:
    lines = []
    for prefix, title, intro, columns in SIMPLE_SECTIONS:
        found = {k: v for k, v in docs.items() if k.startswith(prefix)}
        if found:
            lines += [f"## {title}", "", intro, ""]
        for name, doc in found.items():
            lines += [f"### {name}", "", machine_line(doc), ""] + table(doc["rows"], columns) + [""]
    return lines


def build(results: Path, exclude: tuple[str, ...]) -> Path:
    docs, skipped = load(results, exclude)
    lines = ["# armjax benchmark report", "",
             "Generated by `python benchmarks/report.py` from `benchmarks/results/*.json`; "
             "every figure below is copied from those files.", ""]
    lines += _compare_section(docs, results) + _throughput_section(docs, results) + _solve_section(docs)
    for prefix, task in (("arm_reach-", "arm_reach"), ("obstacles", "arm_reach_obstacles"),
                         ("arm_reach_workspace-", "arm_reach_workspace"),
                         ("arm_reach_obstacles_workspace-", "arm_reach_obstacles_workspace")):
        lines += _command_section({k: v for k, v in docs.items() if k.startswith(prefix)}, task)
    lines += _robust_section(docs, results) + _profile_section(docs) + _simple_sections(docs)
    for notes in ("choices.md", "faults.md"):  # hand-written: how the presets were chosen, fault injection
        if (results / notes).exists():
            lines += [(results / notes).read_text().rstrip(), ""]
    if not docs:
        lines += ["No results files found.", ""]
    if skipped:
        lines += ["Skipped: " + ", ".join(skipped), ""]
    out = results / "REPORT.md"
    out.write_text("\n".join(lines))
    print(f"wrote {out}")
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--results", type=Path, default=RESULTS)
    p.add_argument("--exclude", nargs="*", default=list(EXCLUDE), help="file-name patterns to leave out")
    args = p.parse_args()
    if not args.results.is_dir():
        sys.exit(f"no results folder {args.results}")
    build(args.results, tuple(args.exclude))


if __name__ == "__main__":
    main()
