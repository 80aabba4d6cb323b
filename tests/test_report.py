"""benchmarks/report.py: tables carry each benchmark's own figures, plots keep machines apart."""

import json

from benchmarks import report


def _write(folder, name, rows):
    (folder / f"{name}.json").write_text(json.dumps({"machine": {"cpu": name}, "rows": rows}))


def test_report_tables_and_series(tmp_path):
    _write(tmp_path, "env_throughput-cpu-2core",
           [{"backend": "mujoco", "num_envs": 1024, "env_steps_per_s": 70e3, "raw_batch_steps_per_s": 75e3}])
    _write(tmp_path, "train_throughput-cpu-2core",
           [{"backend": "mujoco", "num_envs": 1024, "train_steps_per_s": 65e3, "bare_rollout_steps_per_s": 125e3,
             "ratio_to_bare": 0.52, "raw_batch_steps_per_s": 150e3}])
    (tmp_path / "broken-cpu.json").write_text("{")

    text = report.build(tmp_path, report.EXCLUDE).read_text()
    assert "| backend | num_envs | train_steps_per_s | bare_rollout_steps_per_s | ratio_to_bare |" in text
    assert "65,000" in text and "broken-cpu.json" in text

    docs, _ = report.load(tmp_path, report.EXCLUDE)
    series = report.throughput_series(docs)
    # the two files share a tag but may come from different machines: one raw line each
    assert series["raw mujoco.batch (cpu-2core, env_throughput)"] == [(1024, 75e3)]
    assert series["raw mujoco.batch (cpu-2core, train_throughput)"] == [(1024, 150e3)]
    assert series["train_throughput mujoco (cpu-2core)"] == [(1024, 65e3)]
