"""The robustness table: trained policies on held-out scenes, nominal vs perturbed dynamics.

    python benchmarks/robustness.py --run plain=runs/<obstacles run> --run robust=runs/<robust run>

Each run's policy plays the same 1000 held-out scenes (`armjax.scenes`) twice:
on the nominal arm (every sim-to-real option off) and on perturbed dynamics
it was not trained on (`armjax.scenes.PERTURBED`: link masses ×0.7–1.3, two
control steps of action latency, action noise, sensor noise). Success,
collision rate and the median minimum clearance per condition go to
`benchmarks/results/robustness-<machine>.json` and a bar plot beside it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.common import RESULTS_DIR, machine_tag, print_table, write_results

CONDITIONS = ("nominal", "perturbed")


def plot(rows: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    labels = list(dict.fromkeys(r["policy"] for r in rows))
    by = {(r["policy"], r["dynamics"]): r for r in rows}
    fig, ax = plt.subplots(figsize=(7, 3.6))
    x = np.arange(len(labels))
    for i, dyn in enumerate(CONDITIONS):
        succ = [by[(p, dyn)]["success_rate"] for p in labels]
        coll = [by[(p, dyn)]["collision_rate"] for p in labels]
        bars = ax.bar(x + 0.2 * (2 * i - 1), succ, width=0.4, label=f"success, {dyn}")
        for b, c in zip(bars, coll):
            ax.annotate(f"{c:.1%} coll.", (b.get_x() + b.get_width() / 2, b.get_height()),
                        ha="center", va="bottom", fontsize=8)
    ax.set_xticks(x, labels)
    ax.set_ylim(0, 1.08)
    ax.axhline(0.95, c="gray", ls="--", lw=1)
    ax.set_ylabel("held-out success")
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def lineage(run_dir: Path) -> str:
    """How a run was trained, following `init_from` back to a fresh start:
    "RB1 40M (lr 0.0005) → FT2 30M (lr 0.00025)", from each run's config.yaml."""
    from armjax.artifacts import read_config

    legs, seen = [], set()
    d: Path | None = run_dir
    while d is not None and (d / "config.yaml").exists() and d.resolve() not in seen:
        seen.add(d.resolve())
        cfg = read_config(d)
        legs.append(f"{d.name} {cfg.ppo.total_env_steps / 1e6:g}M (lr {cfg.ppo.learning_rate:g})")
        d = Path(cfg.init_from) if cfg.init_from else None
    if d is not None:
        legs.append(f"{d.name} (not found)")
    return " → ".join(reversed(legs))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", action="append", required=True, metavar="LABEL=RUN_DIR",
                   help="a policy to evaluate (repeatable)")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--tag", default=None)
    args = p.parse_args()
    runs = []
    for item in args.run:
        label, sep, path = item.partition("=")
        if not sep or not label:
            p.error(f"--run {item!r}: expected LABEL=RUN_DIR")
        runs.append((label, Path(path)))

    from armjax import scenes
    from armjax.artifacts import load_run

    rows = []
    for label, path in runs:
        run = load_run(path)
        for dyn, overrides in (("nominal", scenes.NOMINAL), ("perturbed", scenes.PERTURBED)):
            res = scenes.evaluate_run(run, args.episodes, env=scenes.env_like(run, **overrides))
            rows.append({
                "policy": label,
                "dynamics": dyn,
                "run": str(path),
                "training": lineage(path),
                "env": run.config.env.name,
                "success_rate": res["success_rate"],
                "collision_rate": res["collision_rate"],
                "min_clearance_median_m": res["min_clearance_percentiles_m"]["50"],
                "episodes": res["episodes"],
            })
            print_table(rows[-1:], header=len(rows) == 1)
    config = {"args": vars(args), "perturbed": scenes.PERTURBED, "nominal": scenes.NOMINAL,
              "heldout_seed": scenes.HELDOUT_SEED}
    write_results("robustness", rows, config, tag=args.tag)
    plot(rows, RESULTS_DIR / f"robustness-{args.tag or machine_tag()}.png")


if __name__ == "__main__":
    main()
