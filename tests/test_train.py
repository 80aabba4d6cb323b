"""train.py end to end: run directory, resume after SIGKILL, errors, evaluation."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import pytest
import yaml

from armjax import checkpoint

ROOT = Path(__file__).resolve().parents[1]
SMALL = [
    "ppo.num_envs=64",
    "ppo.rollout_length=8",
    "ppo.num_minibatches=2",
    "ppo.num_epochs=1",
    "ppo.hidden=[32,32]",
    "chunk_iterations=2",
    "checkpoint_every=2",
    "eval_episodes=16",
    "progress=false",
    # a program without a host call, so the suite's compile cache (conftest)
    # serves the killed and resumed processes: they compile once
    "physics=chain",
]


def _command(tmp_path, *args) -> list[str]:
    return [sys.executable, str(ROOT / "train.py"), f"runs_dir={tmp_path}", *SMALL, *args]


def _train(tmp_path, *args, check=True, **kw):
    cmd = _command(tmp_path, *args)
    return subprocess.run(cmd, capture_output=True, text=True, check=check, cwd=tmp_path, **kw)


def _metrics(run_dir):
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    for r in rows:
        r.pop("wall_s")
        r.pop("env_steps_per_s")
    return rows


STEPS = f"ppo.total_env_steps={64 * 8 * 40}"


# the tests that share it run on one xdist worker (`--dist loadgroup`), else
# each worker trains its own copy
SHARES_REFERENCE = pytest.mark.xdist_group("reference_run")


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    """One uninterrupted run, shared by the tests below: (runs_dir, stdout)."""
    runs = tmp_path_factory.mktemp("runs")
    return runs, _train(runs, STEPS, "run_name=full").stdout


@pytest.mark.slow
@SHARES_REFERENCE
def test_run_directory_and_bitwise_resume_after_sigkill_ctrl_c_and_a_damaged_checkpoint(reference_run):
    tmp_path, stdout = reference_run
    assert "deterministic" in stdout and "compile" in stdout
    full = tmp_path / "full"
    assert (full / "robot.txt").read_text().startswith("arm aubo_i5: 6 joints")  # the arm it was trained on
    for name in ("config.yaml", "metrics.jsonl", "eval.json", "summary.json"):
        assert (full / name).exists(), name
    assert any((full / "tb").iterdir())
    ev = json.loads((full / "eval.json").read_text())
    assert set(ev) == {"deterministic", "stochastic"} and "success_rate" in ev["deterministic"]
    cfg = yaml.safe_load((full / "config.yaml").read_text())
    assert cfg["ppo"]["num_envs"] == 64 and cfg["env"]["name"] == "arm_reach"
    summary = json.loads((full / "summary.json").read_text())
    phases = [summary[k] for k in ("setup_s", "train_s", "checkpoint_s", "eval_s")]
    assert min(phases) >= 0 and summary["compile_s"] <= summary["setup_s"] <= summary["total_s"]
    assert sum(phases) <= summary["total_s"] + 0.05

    # the same run, killed with SIGKILL once a few checkpoints exist (without
    # the final evaluation, which the training does not depend on), resumed
    # and stopped with Ctrl-C, then resumed to its end
    killed = tmp_path / "killed"
    proc = _start(tmp_path, STEPS, "run_name=killed", "eval_episodes=0")
    _wait_for_checkpoint(proc, killed, "6")
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert len(_metrics(killed)) < 40

    proc = _start(tmp_path, "resume=" + str(killed), "eval_episodes=0")
    _wait_for_checkpoint(proc, killed, "10")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("interrupted: the last checkpoint is iteration") and "resume=" in last
    steps = checkpoint.steps(killed / "checkpoints")
    assert steps[-1] >= 10 and _metrics(killed)[-1]["iteration"] >= steps[-1]  # logged up to its checkpoint

    # the newest checkpoint damaged: the resume falls back to the one before
    data = max((p for p in (killed / "checkpoints" / str(steps[-1])).rglob("*") if p.is_file() and "ocdbt" in str(p)),
               key=lambda p: p.stat().st_size)
    data.write_bytes(b"\0" * data.stat().st_size)
    # a later start of programs compiled before compiles nothing: the persistent cache serves them all
    logged = {**os.environ, "JAX_DEBUG_LOG_MODULES": "jax._src.compiler"}
    out = _train(tmp_path, "resume=" + str(killed), "eval_episodes=0", env=logged)
    assert "Persistent compilation cache hit for 'jit_iterate'" in out.stderr
    assert "PERSISTENT COMPILATION CACHE MISS" not in out.stderr
    assert f"resumed at {steps[-2]}" in out.stdout and "eval          skipped" in out.stdout
    assert f"checkpoint {steps[-1]} skipped" in out.stderr
    assert not (killed / "eval.json").exists()
    resumed = _metrics(killed)
    assert [r["iteration"] for r in resumed] == list(range(1, 41))
    assert resumed == _metrics(full)  # bit for bit, not only close


def _start(tmp_path, *args):
    cmd = _command(tmp_path, *args)
    return subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _wait_for_checkpoint(proc, run_dir, step):
    ckpts = run_dir / "checkpoints"
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if ckpts.exists() and any(p.name == step for p in ckpts.iterdir()):
            return
        time.sleep(0.01)
    raise AssertionError(f"the run ended (or hung) before checkpoint {step}")


def test_incompatible_checkpoint_is_a_clear_error(tmp_path, reach_env):
    from armjax import spaces
    from armjax.ppo import PPOConfig, make_train

    def state(hidden):
        tr = make_train(reach_env, spaces.make("continuous", reach_env),
                        PPOConfig(num_envs=8, rollout_length=4, num_minibatches=1, hidden=hidden))
        return jax.jit(tr.init)(jax.random.PRNGKey(0))

    mngr = checkpoint.manager(tmp_path / "ck")
    checkpoint.save(mngr, 1, state((16, 16)))
    with pytest.raises(checkpoint.IncompatibleCheckpoint, match=r"does not match this config.*params"):
        checkpoint.restore(mngr, state((32, 32)))
    restored = checkpoint.restore(mngr, state((16, 16)))
    assert int(restored.iteration) == 0


@pytest.mark.parametrize(
    "args, message",
    [
        (["ppo.learning_rat=0.1"], "learning_rat"),
        (["env=arm_push"], "arm_push"),
        (["physics=bullet"], "bullet"),
        (["ppo.ratio=both"], "ppo.ratio='both'"),
        (["resume=/no/such/run"], "no config.yaml"),
    ],
)
def test_bad_cli_input_fails_with_one_clear_message(tmp_path, args, message):
    out = _train(tmp_path, *args, check=False, timeout=120)
    assert out.returncode != 0
    assert message in out.stderr
    assert "Traceback" not in out.stderr


@pytest.mark.slow
@SHARES_REFERENCE
def test_evaluate_cli_and_video(reference_run, tmp_path):
    runs, _ = reference_run
    video = tmp_path / "full.mp4"
    cmd = [sys.executable, "-m", "armjax", "evaluate", str(runs / "full"), "episodes=16", "--video", str(video),
           "--video-episodes", "1", "--fast-render"]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    result = json.loads(out.stdout[: out.stdout.rindex("}") + 1])
    assert result["deterministic"]["episodes"] == 16
    assert video.stat().st_size > 1000
    assert "os.fork" not in out.stderr
    bad = subprocess.run([sys.executable, "-m", "armjax", "evaluate", str(tmp_path / "nope")], capture_output=True, text=True)
    assert bad.returncode == 2 and "not a run directory" in bad.stderr


@pytest.mark.slow
@SHARES_REFERENCE
def test_evaluate_plays_both_modes_as_their_own_rollouts_would(reference_run):
    from armjax.evaluate import evaluate, make_actor, rollout_episodes, summarize
    from armjax.artifacts import load_run

    run = load_run(reference_run[0] / "full")
    key = jax.random.PRNGKey(7)
    # 16: the run's own final evaluation, so its program comes from the cache
    both = evaluate(run.env, run.trainer, run.params, run.obs_stats, key, 16)
    for mode, det in (("deterministic", True), ("stochastic", False)):
        act = make_actor(run.trainer, run.params, run.obs_stats, det)
        alone = summarize(jax.jit(lambda k: rollout_episodes(run.env, act, k, 16)[0])(key))
        # figures of no episode (no entry into the radius) are None in both
        assert {k for k, v in both[mode].items() if v is None} == {k for k, v in alone.items() if v is None}
        numbers = {k: v for k, v in alone.items() if v is not None}
        assert {k: both[mode][k] for k in numbers} == pytest.approx(numbers, rel=1e-5, abs=1e-6), mode


@pytest.mark.slow
@SHARES_REFERENCE
def test_deploy_cli_exports_rehearses_and_compares_the_checker(reference_run, tmp_path, capsys):
    from armjax.cli import deploy

    run_dir = reference_run[0] / "full"
    assert deploy.main(["export", str(run_dir), "-o", str(tmp_path / "p.onnx"), "--check-episodes", "16"]) == 0
    assert capsys.readouterr().out.count("max |exported - jax| over 16 observations") == 2  # onnx and numpy
    table = tmp_path / "safety.json"
    assert deploy.main(["safety", str(run_dir), "--episodes", "8", "--json", str(table)]) == 0
    doc = json.loads(table.read_text())
    assert [r["filter"] for r in doc["rows"]] == ["off", "min_clearance=0.01"] and doc["scenes"]["off"]["episodes"] == 8
    assert deploy.main(["export", str(tmp_path / "nope")]) == 2
    assert "not a run directory" in capsys.readouterr().err
    log, report = tmp_path / "cycles.jsonl", tmp_path / "run.json"
    assert deploy.main(["run", str(run_dir), "--fast", "--episodes", "2", "--runtime", "numpy", "--mismatch",
                        "mass_scale=1.3,latency=1", "--log", str(log), "--json", str(report)]) == 0
    out = capsys.readouterr().out
    assert "(mass_scale=1.3,latency=1), numpy, shaping ruckig" in out and "p99 us" in out
    doc = json.loads(report.read_text())
    lines = [json.loads(line) for line in log.read_text().splitlines()]
    assert doc["episodes"] == 2 and sum("outcome" in x for x in lines) == 2
    assert sum("setpoint" in x for x in lines) == doc["policy_steps"]
    with pytest.raises(SystemExit):
        deploy.main(["run", str(run_dir), "--mismatch", "masses=2"])
    assert "unknown mismatch key 'masses'; valid keys: mass_scale" in capsys.readouterr().err
