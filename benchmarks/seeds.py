"""Seeds of one setting: vmapped inside one process, or one process each.

    python benchmarks/seeds.py                                # 3 seeds of arm_reach
    python benchmarks/seeds.py --seeds 4 --repeats 2 -- ppo.total_env_steps=3e5

The same seeds of the same config trained both ways, one after the other in
one run of this script, each timed whole (process start to exit):

* **vmapped**: one process initialises each seed's state (`trainer.init`,
  the key `train.py` uses for that seed), stacks them and runs
  `jax.vmap(trainer.iterate)` over the whole run: one program, traced and
  compiled once, the seeds batched (seeds × `ppo.num_envs` environments).
  No logs, checkpoints or evaluation: the trained states and per-iteration
  metrics are all it gives.
* **separate**: `python train.py seed=<i>` once per seed, one after another
  (a job array on one machine), with `eval_episodes=0`: the first compiles,
  the others load its program from the shared compile cache. Each writes
  its run directory (logs, checkpoints) as any run does.

Both start from an empty compile cache. Per seed, the last iteration's
training success rate of each way is recorded, to show that both trained
(they are not bit for bit equal: batched programs round differently).
Writes `benchmarks/results/seeds-<machine>.json`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks.common import print_table, run_timed, write_results  # noqa: E402

BASE = ["env=arm_reach", "progress=false"]


def vmapped(seeds: int, overrides: list[str]) -> dict:
    """In this process: the seeds' runs as one vmapped program; seconds to
    build, trace and compile it (no persistent cache: it compiles once
    anyway), seconds to run it, and each seed's last success rate.

    Each seed's state is initialised alone and the states stacked; only
    `iterate` is vmapped. `jax.vmap(trainer.train)` (the init inside the
    program) hangs on the 2-core CPU with jaxlib 0.10.2: the batched QR of
    the orthogonal initialisation waits, on both threads of XLA's CPU pool,
    for work queued on that same pool."""
    import jax

    from armjax.config import build, compose
    from armjax.runner import schedule

    cfg = compose([*BASE, *overrides])
    t0 = time.perf_counter()
    _, _, trainer = build(cfg, devices=1)
    init = jax.jit(trainer.init)
    states = [init(jax.random.PRNGKey(seed)) for seed in range(seeds)]  # train.py's key for seed=i
    stacked = jax.tree.map(lambda *x: jax.numpy.stack(x), *states)
    iterations = schedule(cfg)[1]  # train.py's: whole chunks, so the same number of iterations
    run = jax.vmap(lambda state: trainer.iterate(state, iterations))
    program = jax.jit(run).lower(stacked).compile()
    t1 = time.perf_counter()
    _, metrics = jax.block_until_ready(program(stacked))
    t2 = time.perf_counter()
    success = jax.device_get(metrics["success_rate"])[:, -1]
    return {"setup_s": round(t1 - t0, 2), "train_s": round(t2 - t1, 2), "iterations": iterations,
            "final_success": [round(float(s), 4) for s in success]}


def _vmapped_process(seeds: int, overrides: list[str]) -> dict:
    cmd = [sys.executable, __file__, "--inner", "--seeds", str(seeds), "--", *overrides]
    wall, stdout = run_timed(cmd, 3 * 3600, cwd=ROOT)
    inner = json.loads(stdout.strip().splitlines()[-1])
    return {"way": "vmapped", "processes": 1, "wall_s": round(wall, 1), **inner}


def _separate_processes(seeds: int, overrides: list[str], scratch: Path) -> dict:
    walls, success = [], []
    for seed in range(seeds):
        cmd = [sys.executable, str(ROOT / "train.py"), *BASE, *overrides, f"seed={seed}", "eval_episodes=0",
               f"runs_dir={scratch}", f"run_name=seed{seed}", f"compile_cache={scratch / 'jax-cache'}"]
        wall, _ = run_timed(cmd, 3 * 3600, cwd=ROOT)
        walls.append(round(wall, 1))
        last = (scratch / f"seed{seed}" / "metrics.jsonl").read_text().strip().splitlines()[-1]
        success.append(round(json.loads(last)["success_rate"], 4))
    summaries = [json.loads((scratch / f"seed{s}" / "summary.json").read_text()) for s in range(seeds)]
    return {"way": "separate", "processes": seeds, "wall_s": round(sum(walls), 1), "per_process_s": walls,
            "setup_s": round(sum(s["setup_s"] for s in summaries), 2),
            "train_s": round(sum(s["train_s"] + s["checkpoint_s"] for s in summaries), 2),
            "iterations": summaries[0]["iterations"], "final_success": success}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--repeats", type=int, default=1, help="each way this many times, alternating")
    p.add_argument("--tag", default=None)
    p.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)  # the vmapped process itself
    p.add_argument("overrides", nargs="*", help="after --: config overrides for both ways")
    args = p.parse_args()
    if args.inner:
        print(json.dumps(vmapped(args.seeds, args.overrides)))
        return
    load_before, rows = list(os.getloadavg()), []
    for repeat in range(args.repeats):
        for way in ("vmapped", "separate"):
            with tempfile.TemporaryDirectory(prefix="armjax-seeds-") as scratch:
                scratch = Path(scratch)
                row = (_vmapped_process(args.seeds, args.overrides) if way == "vmapped"
                       else _separate_processes(args.seeds, args.overrides, scratch))
            rows.append({"repeat": repeat, "seeds": args.seeds, **row})
            print_table([{k: v for k, v in rows[-1].items() if not isinstance(v, list)}], header=len(rows) == 1)
    by_way = {r["way"]: r["wall_s"] for r in rows if r["repeat"] == 0}
    print(f"separate / vmapped wall time: {by_way['separate'] / by_way['vmapped']:.2f}x")
    write_results("seeds", rows, {"overrides": BASE + args.overrides, "seeds": args.seeds}, tag=args.tag,
                  load_average={"before": load_before, "after": list(os.getloadavg())})


if __name__ == "__main__":
    main()
