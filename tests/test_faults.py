"""Fault injection: every way a run can go wrong ends in one clear error or a
recovery that loses nothing, never in silence.

Each test names the fault it injects. The training runs are small (64 envs,
32-32 nets) and share one base run, copied before each fault; the signal and
lock faults share one pair of real training processes (`racing`)."""

from __future__ import annotations

import contextlib
import errno
import itertools
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import jax
import numpy as np
import pytest
import yaml

from armjax import artifacts, checkpoint, compile_cache, config, rundir, runner
from armjax.cli import train as train_cli
from armjax.envs import migrate

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["ppo.num_envs=64", "ppo.rollout_length=8", "ppo.num_minibatches=2", "ppo.num_epochs=1",
         "ppo.hidden=[32,32]", "chunk_iterations=2", "checkpoint_every=2", "eval_episodes=0",
         "progress=false"]
ITERATIONS = 6
STEPS = f"ppo.total_env_steps={64 * 8 * ITERATIONS}"
EXTENDED = f"ppo.total_env_steps={64 * 8 * (ITERATIONS + 2)}"
FAULTS = pytest.mark.xdist_group("faults")  # one worker trains the base run once
pytestmark = FAULTS


def _train(*overrides: str) -> dict:
    return runner.train(config.compose(list(overrides)))


@pytest.fixture(scope="module")
def base_run(tmp_path_factory) -> Path:
    """A finished run with checkpoints at iterations 2, 4 and 6."""
    runs = tmp_path_factory.mktemp("runs")
    _train(*SMALL, STEPS, f"runs_dir={runs}", "run_name=base")
    return runs / "base"


@pytest.fixture
def copy(base_run, tmp_path) -> Path:
    target = tmp_path / "run"
    shutil.copytree(base_run, target)
    cfg = yaml.safe_load((target / "config.yaml").read_text())
    (target / "config.yaml").write_text(yaml.safe_dump({**cfg, "runs_dir": str(tmp_path)}, sort_keys=False))
    return target


def _rows(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def _largest_data_file(step_dir: Path) -> Path:
    return max((p for p in step_dir.rglob("*") if p.is_file() and "ocdbt" in str(p)), key=lambda p: p.stat().st_size)


def _tb_steps(run_dir: Path, tag: str) -> list[int]:
    """The steps of scalar `tag` in a run's TensorBoard events (TFRecord framing)."""
    from tensorboardX.proto import event_pb2

    steps = []
    for path in sorted((run_dir / "tb").glob("events.*")):
        data, i = path.read_bytes(), 0
        while i < len(data):
            (n,) = struct.unpack("<Q", data[i:i + 8])
            event = event_pb2.Event.FromString(data[i + 12:i + 12 + n])
            i += 12 + n + 4
            steps += [event.step for v in event.summary.value if v.tag == tag]
    return steps


# ---------------------------------------------------------------- checkpoints
@pytest.mark.slow
@pytest.mark.parametrize("damage", ["flip bytes", "truncate", "delete"])
def test_damaged_newest_checkpoint_falls_back_to_an_intact_one(copy, damage, capsys):
    data = _largest_data_file(copy / "checkpoints" / str(ITERATIONS))
    if damage == "flip bytes":
        raw = bytearray(data.read_bytes())
        raw[len(raw) // 2: len(raw) // 2 + 3] = bytes(255 - b for b in raw[len(raw) // 2: len(raw) // 2 + 3])
        data.write_bytes(bytes(raw))
    elif damage == "truncate":
        data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    else:
        data.unlink()
    run = artifacts.load_run(copy)
    assert int(run.state.iteration) == ITERATIONS - 2
    assert all(np.isfinite(x).all() for x in jax.tree.leaves(jax.device_get(run.params)))
    err = capsys.readouterr().err
    assert f"checkpoint {ITERATIONS} skipped" in err and "Traceback" not in err


# resuming past a damaged checkpoint, end to end: tests/test_train.py


def test_a_damaged_newest_checkpoint_is_set_aside_and_saved_anew(copy, capsys):
    """A resume past a damaged newest checkpoint retrains its iterations and
    saves that step again, intact. Orbax saves no step at or below the
    newest it sees: left in place, the damaged step would stay, and a second
    interruption would lose the retrained iterations once more. It is kept,
    renamed, for a look."""
    data = _largest_data_file(copy / "checkpoints" / str(ITERATIONS))
    data.write_bytes(b"\0" * data.stat().st_size)
    _train(f"resume={copy}", EXTENDED)
    err = capsys.readouterr().err
    assert f"checkpoint {ITERATIONS} skipped" in err
    assert (f"{copy / 'checkpoints'}: damaged {ITERATIONS}.damaged kept beside the others; training again from "
            f"iteration {ITERATIONS - 2}") in err
    assert checkpoint.steps(copy / "checkpoints") == [ITERATIONS - 2, ITERATIONS, ITERATIONS + 2]
    assert (copy / "checkpoints" / f"{ITERATIONS}.damaged").is_dir()
    assert [r["iteration"] for r in _rows(copy)] == list(range(1, ITERATIONS + 3))
    template = artifacts.load_run(copy).state
    with contextlib.closing(checkpoint.manager(copy / "checkpoints")) as mngr:
        assert int(checkpoint.restore(mngr, template, step=ITERATIONS).iteration) == ITERATIONS  # verified


def test_every_checkpoint_damaged_is_one_clear_error(copy):
    for step in checkpoint.steps(copy / "checkpoints"):
        _largest_data_file(copy / "checkpoints" / str(step)).unlink()
    with pytest.raises(checkpoint.CorruptCheckpoint, match="step 6.*step 4.*step 2"):
        artifacts.load_run(copy)


# ----------------------------------------------------------------- divergence
def test_a_diverging_run_stops_with_a_clear_error(copy, monkeypatch):
    """A state that overflows (the resumed parameters scaled by 1e20: the
    values and log-probabilities leave float32's range) makes the first
    iteration's losses non-finite: the guard stops the run at once, names the
    last good checkpoint, and no checkpoint of a non-finite state is written.
    (The base run's training program: no compile of its own.)"""
    restore = runner.restore

    def blown_up(s, mngr):
        at = restore(s, mngr)
        s.state = s.state.replace(params=jax.tree.map(lambda x: x * 1e20, s.state.params))
        return at

    monkeypatch.setattr(runner, "restore", blown_up)
    with pytest.raises(runner.Diverged, match=f"diverged at iteration {ITERATIONS + 1}: non-finite .*value_loss.*"
                                              f"the last good checkpoint is .*iteration {ITERATIONS}\\)"):
        _train(f"resume={copy}", EXTENDED)
    assert checkpoint.steps(copy / "checkpoints") == [2, 4, ITERATIONS]
    assert len(_rows(copy)) > ITERATIONS  # the diverged rows are logged


def test_the_guard_catches_sustained_nan_actions_and_bad_numbers():
    guard = runner.Guard(steps_per_iteration=1000)
    row = {"policy_loss": 0.1, "value_loss": 0.2, "grad_norm": 1.0, "nonfinite_params": 0.0, "nan_actions": 0.0}
    assert guard.check([{**row, "iteration": 1}]) is None
    assert "grad_norm" in runner.Guard(1000).check([{**row, "iteration": 2, "grad_norm": float("inf")}])
    assert "3 parameters" in runner.Guard(1000).check([{**row, "iteration": 2, "nonfinite_params": 3.0}])
    nan = [{**row, "iteration": i, "nan_actions": 500.0} for i in range(3, 6)]
    assert guard.check(nan[:2]) is None  # not yet sustained
    assert "NaN/inf actions" in guard.check(nan[2:])


def test_non_finite_metrics_stay_out_of_tensorboard(tmp_path, capsys):
    log = artifacts.MetricsLog(tmp_path)
    log.write([{"iteration": 1, "env_steps": 10.0, "policy_loss": float("nan"), "success_rate": 0.5}])
    log.close()
    assert _tb_steps(tmp_path, "policy_loss") == [] and _tb_steps(tmp_path, "success_rate") == [10]
    assert "NaN" not in capsys.readouterr().err


# -------------------------------------------------------------------- resume
def test_resume_applies_continuation_settings_and_rejects_others(copy, capsys):
    cfg = config.compose([f"resume={copy}", EXTENDED, "eval_episodes=5"])
    assert cfg.ppo.total_env_steps == 64 * 8 * (ITERATIONS + 2) and cfg.eval_episodes == 5
    assert "total_env_steps" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"cannot change: ppo.hidden \(run: \[32, 32\], given: \[16,16\]\)"):
        config.compose([f"resume={copy}", "ppo.hidden=[16,16]"])
    assert config.compose([f"resume={copy}", "ppo.hidden=[32,32]"]).ppo.hidden == (32, 32)


def test_a_second_start_of_the_same_programs_compiles_nothing_and_trains_alike(base_run, tmp_path):
    """This process compiled base_run's programs: a start with its settings
    under another name and seed traces and compiles nothing, and the kept
    programs leave nothing behind (the donated state, a seed's draws)."""
    def final(run: Path):
        with contextlib.closing(checkpoint.manager(run / "checkpoints")) as mngr:
            return mngr.restore(ITERATIONS, args=checkpoint.ocp.args.StandardRestore())["params"]

    other = _train(*SMALL, STEPS, "seed=1", f"runs_dir={tmp_path}", "run_name=seed1")
    again = _train(*SMALL, STEPS, f"runs_dir={tmp_path}", "run_name=again")  # base_run's seed
    assert other["compile_s"] == again["compile_s"] == other["trace_s"] == 0.0
    same = jax.tree.map(np.array_equal, final(base_run), final(tmp_path / "again"))
    assert all(jax.tree.leaves(same))
    assert not all(jax.tree.leaves(jax.tree.map(np.array_equal, final(base_run), final(tmp_path / "seed1"))))


def test_a_start_in_a_fresh_process_loads_the_traced_programs_and_trains_alike(base_run, tmp_path, monkeypatch):
    """The programs a start traced are kept beside the compile cache: a start
    of the same settings that keeps no programs (a new process) loads them,
    tracing nothing, and trains bit for bit as the start that traced them."""
    def final(run: Path):
        with contextlib.closing(checkpoint.manager(run / "checkpoints")) as mngr:
            return mngr.restore(ITERATIONS, args=checkpoint.ocp.args.StandardRestore())["params"]

    monkeypatch.setattr(runner, "_kept", {})  # as in a new process
    monkeypatch.setattr(compile_cache.export, "export", None)  # a trace would call it
    loaded = _train(*SMALL, STEPS, f"runs_dir={tmp_path}", "run_name=loaded")
    assert loaded["compile_s"] > 0
    assert all(jax.tree.leaves(jax.tree.map(np.array_equal, final(base_run), final(tmp_path / "loaded"))))


def test_which_starts_keep_their_traces(tmp_path):
    """The compile cache's folder by default; none with keep_traces=false
    (exported all the same: the same programs); not exported at all where
    the physics calls the host or the task is a user's own class."""
    def store(*overrides, env_class=None):
        cfg = config.compose([*SMALL, f"compile_cache={tmp_path}", *overrides])
        env, space, _ = config.build(cfg)
        if env_class is not None:
            env.__class__ = type("Mine", (type(env),), {"__module__": "my_tasks"})
        return runner.trace_store(cfg, 2, env, space)

    assert store()["folder"] == str(tmp_path) and store()["key"] == store()["key"]
    assert store("keep_traces=false")["folder"] is None
    assert store("ppo.hidden=[16,16]")["key"] != store()["key"]
    assert store("physics=mujoco") is None and store(env_class=True) is None


def test_kept_programs_whose_evaluation_was_cancelled_are_compiled_again(tmp_path):
    """A start stopped before its evaluation compiled leaves that compile
    cancelled in the programs it kept: the next start compiles anew."""
    from concurrent.futures import Future

    cfg = config.compose([*SMALL[:-2], "eval_episodes=4", "progress=false", STEPS, f"runs_dir={tmp_path}"])
    s = runner.prepare(cfg)
    cancelled = Future()
    cancelled.cancel()
    runner._kept[runner.program_key(cfg, s.chunk)] = runner.Programs(None, None, None, None, None, None, cancelled)
    try:
        runner.compile_programs(s)
        assert s.times["compile_s"] > 0 and s.evaluate_program.result() is not None
    finally:
        s.pool.shutdown()
        s.lock.release()


def test_resuming_a_finished_run_says_so_and_changes_nothing(copy):
    before = (copy / "summary.json").read_text()
    with pytest.raises(runner.Finished, match="has finished.*total_env_steps=<more than"):
        _train(f"resume={copy}")
    assert (copy / "summary.json").read_text() == before


def test_a_finished_run_whose_last_checkpoint_is_damaged_trains_its_last_chunk_again(copy, capsys):
    """Finished counts intact checkpoints, not complete ones: resumed, the
    run trains from the one before the damaged last, and is finished after."""
    data = _largest_data_file(copy / "checkpoints" / str(ITERATIONS))
    data.write_bytes(b"\0" * data.stat().st_size)
    _train(f"resume={copy}")
    err = capsys.readouterr().err
    assert f"damaged {ITERATIONS}.damaged kept beside the others; training again from iteration {ITERATIONS - 2}" in err
    assert checkpoint.steps(copy / "checkpoints") == [ITERATIONS - 4, ITERATIONS - 2, ITERATIONS]
    assert [r["iteration"] for r in _rows(copy)] == list(range(1, ITERATIONS + 1))
    assert checkpoint.damage(copy / "checkpoints", ITERATIONS) is None
    with pytest.raises(runner.Finished):
        _train(f"resume={copy}")


def test_resume_before_the_first_checkpoint_cuts_the_logs_back(copy):
    """A run killed before its first checkpoint starts again at 0: its log
    (metrics.jsonl and TensorBoard) is cut back, not appended to."""
    assert len(_rows(copy)) == ITERATIONS
    artifacts.MetricsLog(copy, resume_iteration=0).close()
    assert _rows(copy) == [] and _tb_steps(copy, "success_rate") == []
    shutil.copytree(copy.parent / "run", copy.parent / "again")
    log = artifacts.MetricsLog(copy, resume_iteration=0)
    log.write([{"iteration": 1, "env_steps": 512.0, "success_rate": 0.0}])
    log.close()
    assert _tb_steps(copy, "success_rate") == [512]


def test_metrics_are_cut_back_to_the_restored_iteration(copy):
    artifacts.MetricsLog(copy, resume_iteration=4).close()
    assert [r["iteration"] for r in _rows(copy)] == [1, 2, 3, 4]
    assert _tb_steps(copy, "success_rate") == [64 * 8 * i for i in range(1, 5)]


# ------------------------------------------------------------ invalid values
@pytest.mark.parametrize("override, message", [
    ("ppo.num_envs=abc", "ppo.num_envs=abc: must be an integer"),
    ("ppo.num_envs=0", "ppo.num_envs=0: must be >= 1"),
    ("ppo.num_envs=-5", "ppo.num_envs=-5: must be >= 1"),
    ("ppo.learning_rate=abc", "ppo.learning_rate=abc: must be a number"),
    ("ppo.learning_rate=nan", "ppo.learning_rate=nan: must be finite"),
    ("ppo.total_env_steps=abc", "ppo.total_env_steps=abc: must be a number"),
    ("ppo.total_env_steps=-1", "ppo.total_env_steps=-1.0: must be > 0"),
    ("seed=1.5", "seed=1.5: must be an integer"),
    ("ppo.anneal_lr=maybe", "ppo.anneal_lr=maybe: must be true or false"),
    ("planning.hard=maybe", "planning.hard=maybe: must be true or false"),
    ("eval_episodes=-3", "eval_episodes=-3: must be >= 0"),
    ("env.success.radius=0", "env.success.radius=0.0: must be > 0"),
    ("curriculum.threshold=2", "curriculum.threshold=2.0: must be (0, 1]"),
    ("devices=0", "devices=0: choose 'all' or a count"),
    ("env=nope", "env=nope: no such preset; choose one of arm_reach"),
])
def test_bad_values_are_one_clear_error_before_anything_runs(override, message):
    with pytest.raises(ValueError) as e:
        config.compose([override])
    assert message in str(e.value)


def test_train_cli_exit_codes(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "train.py"), "ppo.num_envs=0", f"runs_dir={tmp_path}"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and out.stderr.strip() == "error: ppo.num_envs=0: must be >= 1"
    assert list(tmp_path.iterdir()) == []


def test_evaluate_cli_rejects_bad_episode_counts(copy, capsys):
    from armjax.cli import evaluate

    for bad in ("episodes=0", "episodes=-3", "episodes=abc"):
        with pytest.raises(SystemExit) as e:
            evaluate.main([str(copy), bad])
        assert e.value.code == 2
    assert "episodes" in capsys.readouterr().err


def test_gymnasium_rejects_wrong_shape_actions():
    gymnasium = pytest.importorskip("gymnasium")
    import armjax.adapters.gymnasium  # noqa: F401

    env = gymnasium.make("armjax/ArmReach-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action of shape \(5,\); this env takes shape \(6,\)"):
        env.step(np.zeros(5))


# ------------------------------------------------------------ failed starts
def test_a_failed_start_leaves_no_run_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match="init_from=/nope: no checkpoints there"):
        _train(*SMALL, f"runs_dir={tmp_path}", "run_name=a", "init_from=/nope")
    assert not (tmp_path / "a").exists()


def test_an_incompatible_init_from_fails_before_compiling_and_leaves_nothing(base_run, tmp_path, monkeypatch):
    compiled = []
    monkeypatch.setattr(runner, "enable_compile_cache", lambda path: compiled.append("build"))
    real_jit = jax.jit

    def no_compile(fn, *a, **k):
        if getattr(fn, "__name__", "") == "iterate":
            raise AssertionError("the training program was compiled before init_from was checked")
        return real_jit(fn, *a, **k)

    monkeypatch.setattr(runner.jax, "jit", no_compile)
    real_trace = runner.trace

    def no_trace(fn, args, *, name, **options):  # the exported path (compile_cache.trace)
        if name == "iterate":
            raise AssertionError("the training program was traced before init_from was checked")
        return real_trace(fn, args, name=name, **options)

    monkeypatch.setattr(runner, "trace", no_trace)
    with pytest.raises(ValueError, match=r"init_from=.*parameter .* has shape \(32,\) there and \(16,\) here"):
        _train(*SMALL[:4], "ppo.hidden=[16,16]", *SMALL[5:], f"runs_dir={tmp_path}", "run_name=b",
               f"init_from={base_run}")
    assert not (tmp_path / "b").exists()


def test_evaluating_a_run_without_checkpoints_creates_nothing(tmp_path):
    run = tmp_path / "config-only"
    run.mkdir()
    (run / "config.yaml").write_text(yaml.safe_dump(config.to_dict(config.compose(SMALL))))
    with pytest.raises(FileNotFoundError, match="holds no checkpoint yet"):
        artifacts.load_run(run)
    assert sorted(p.name for p in run.iterdir()) == ["config.yaml"]


# --------------------------------------------------------- timing, warnings
def test_logged_times_are_the_runs_real_times(base_run):
    rows, summary = _rows(base_run), json.loads((base_run / "summary.json").read_text())
    walls = [r["wall_s"] for r in rows]
    assert walls == sorted(walls) and walls[-1] <= summary["train_s"] + summary["checkpoint_s"] + 1.0
    # each chunk's speed is its steps over its own time: never the burst of a flush
    sps = {r["env_steps_per_s"] for r in rows}
    assert max(sps) < 10 * summary["env_steps_per_s"]
    assert {"video_s", "eval_s"} <= set(summary)


def test_mjx_on_a_cpu_warns_once_and_warp_stays_quiet():
    code = ("from armjax import envs; envs.make('arm_reach', physics='mjx'); envs.make('arm_reach', physics='mjx')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stderr.count("physics=mjx on a CPU") == 1
    assert "warp" not in out.stderr.lower() and "warp" not in out.stdout.lower()


# ------------------------------------------- cluster faults: signals, locks
LONG = f"ppo.total_env_steps={64 * 8 * 5000}"  # far longer than any test waits: a signal ends it


def _popen(runs: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(ROOT / "train.py"), *SMALL, f"runs_dir={runs}", *args],
                            cwd=runs, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_rows(proc: subprocess.Popen, run_dir: Path, n: int = 1) -> None:
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if (run_dir / "metrics.jsonl").exists() and len(_rows(run_dir)) >= n:
            return
        time.sleep(0.05)
    proc.kill()
    raise AssertionError(f"the run ended (or hung) before logging {n} rows: {proc.communicate()[1][-2000:]}")


@pytest.fixture(scope="module")
def racing(tmp_path_factory) -> SimpleNamespace:
    """Two real `python train.py ... run_name=dup` processes on one run
    directory: A trains; B, started once A has logged a row, must be turned
    away; then A gets SIGTERM, as Slurm or Kubernetes send before a kill."""
    runs = tmp_path_factory.mktemp("race")
    run = runs / "dup"
    a = _popen(runs, LONG, "run_name=dup")
    try:
        _wait_for_rows(a, run)
        config_written = (run / "config.yaml").stat().st_mtime_ns
        t = time.perf_counter()
        b = _popen(runs, LONG, "run_name=dup")
        _, b_err = b.communicate(timeout=300)
        b_s = time.perf_counter() - t
        holder = json.loads((run / rundir.LOCK_FILE).read_text())
        seen = len(_rows(run))
        a.send_signal(signal.SIGTERM)
        _, a_err = a.communicate(timeout=300)
    finally:
        if a.poll() is None:
            a.kill()
    return SimpleNamespace(run=run, a_pid=a.pid, a_code=a.returncode, a_err=a_err, b_code=b.returncode,
                           b_err=b_err, b_s=b_s, holder=holder, seen=seen,
                           config_unchanged=config_written == (run / "config.yaml").stat().st_mtime_ns)


@pytest.mark.slow
def test_sigterm_finishes_the_chunk_checkpoints_and_exits_143(racing):
    """SIGTERM mid-run: the chunk in flight is finished and checkpointed, so
    no completed iteration is lost; one line, exit 128 + 15."""
    assert racing.a_code == 143, racing.a_err[-2000:]
    assert "Traceback" not in racing.a_err
    assert "SIGTERM: stopping after this chunk, with a checkpoint" in racing.a_err
    last = racing.a_err.strip().splitlines()[-1]
    assert last.startswith("interrupted by SIGTERM: the last checkpoint is iteration") and "resume=" in last
    rows = _rows(racing.run)
    assert [r["iteration"] for r in rows] == list(range(1, len(rows) + 1)) and len(rows) >= racing.seen
    assert checkpoint.steps(racing.run / "checkpoints")[-1] == rows[-1]["iteration"]  # nothing lost
    assert (racing.run / rundir.LOCK_FILE).read_text() == ""  # released


@pytest.mark.slow
def test_a_second_process_on_a_run_directory_is_turned_away_writing_nothing(racing):
    """Two processes on one run directory (an array job, colliding names):
    the second gets one line naming the directory and the holder, exit 75,
    before it compiles anything, and writes nothing."""
    assert racing.b_code == 75, racing.b_err[-2000:]
    err = racing.b_err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert err.startswith(f"error: {racing.run} is in use by another training process (pid {racing.a_pid} on "
                          f"host {socket.gethostname()}")
    assert racing.holder["pid"] == racing.a_pid and racing.config_unchanged
    print(f"turned away in {racing.b_s:.1f} s")


def _hold_lock(run_dir: Path) -> subprocess.Popen:
    """A real process holding `run_dir`'s lock (armjax.rundir alone: no JAX)."""
    code = "import sys, time; from armjax.rundir import RunLock; RunLock(sys.argv[1]).acquire(); print(1, flush=True); time.sleep(600)"
    proc = subprocess.Popen([sys.executable, "-c", code, str(run_dir)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "1"
    return proc


def test_a_lock_left_by_a_killed_process_is_taken_over_with_one_line(copy, capsys):
    holder = _hold_lock(copy)
    try:
        with pytest.raises(rundir.RunDirLocked, match=f"in use by another training process \\(pid {holder.pid} "):
            _train(f"resume={copy}", EXTENDED)  # turned away in prepare, before anything compiles
        before = sorted((p.name, p.stat().st_mtime_ns) for p in copy.rglob("*") if p.name != rundir.LOCK_FILE)
    finally:
        holder.kill()  # SIGKILL: its record stays in the lock file
        holder.wait()
    assert sorted((p.name, p.stat().st_mtime_ns) for p in copy.rglob("*") if p.name != rundir.LOCK_FILE) == before
    capsys.readouterr()
    lock = rundir.RunLock(copy).acquire()
    lock.release()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"{copy}: taking over the lock left by pid {holder.pid} on host "
                                               f"{socket.gethostname()}, since ")
    assert err[0].endswith(", whose process is gone")


MOUNTS = """\
/dev/vda1 / ext4 rw,relatime 0 0
server:/export /shared nfs4 rw,vers=4.2,hard,proto=tcp,local_lock=none,addr=10.0.0.1 0 0
server:/scratch /shared/scratch nfs rw,vers=3,nolock,proto=tcp,local_lock=all 0 0
server:/home /home/me\\040too nfs rw,vers=3,proto=tcp,local_lock=flock 0 0
"""


def test_nfs_mounts_whose_locks_stay_on_the_host_are_named():
    """On NFS, Linux maps flock() to the server's byte-range locks, which
    every client sees; a mount with `nolock` or `local_lock=flock|all` keeps
    them on the host, and a process on another client would not be stopped."""
    assert rundir.local_locks_only(Path("/shared/runs/a"), MOUNTS) is None  # NFSv4, server-side locks
    assert rundir.local_locks_only(Path("/shared/scratch/runs/a"), MOUNTS) == "nolock"  # the innermost mount
    assert rundir.local_locks_only(Path("/home/me too/runs"), MOUNTS) == "local_lock=flock"
    assert rundir.local_locks_only(Path("/srv/runs"), MOUNTS) is None  # a local disk


def test_a_run_directory_on_such_a_mount_gets_one_warning(tmp_path, monkeypatch, capsys):
    mounts = tmp_path / "mounts"
    mounts.write_text(f"/dev/vda1 / ext4 rw 0 0\nserver:/x {tmp_path} nfs rw,vers=3,local_lock=all 0 0\n")
    monkeypatch.setattr(rundir, "MOUNTS", mounts)
    rundir.RunLock(tmp_path).acquire().release()
    assert capsys.readouterr().err.strip() == (f"warning: {tmp_path} is on NFS mounted with local_lock=all: its lock "
                                               "keeps out other processes on this host only, not those of other hosts")


def test_sigusr1_and_a_second_signal(monkeypatch):
    """SIGUSR1 (Slurm's warning before a time limit) stops as SIGTERM does:
    while training, after the chunk (a second signal at once); outside
    training, at once. The exit code is 128 + the signal."""
    with runner.StopRequest() as stop:
        with pytest.raises(runner.Interrupted) as e:
            os.kill(os.getpid(), signal.SIGUSR1)
            time.sleep(1)
        assert e.value.exit_code == 138
        stop.training = True
        os.kill(os.getpid(), signal.SIGUSR1)
        time.sleep(0.1)
        assert stop.requested and stop.signum == signal.SIGUSR1
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # handlers restored


def test_sigusr2_checkpoints_before_the_launchers_handler_requeues():
    """Under submitit (the Slurm launcher) SIGUSR2 means "requeue": the run
    stops after its chunk, checkpointed, and then submitit's handler runs."""
    calls = []
    previous = signal.signal(signal.SIGUSR2, lambda signum, frame: calls.append(signum))  # as submitit's
    try:
        with pytest.raises(runner.Interrupted):
            with runner.StopRequest() as stop:
                stop.training = True
                os.kill(os.getpid(), signal.SIGUSR2)
                time.sleep(0.1)
                assert stop.requested and calls == []  # not handed on before the checkpoint
                raise runner.Interrupted(signal.SIGUSR2, "checkpointed")
        assert calls == [signal.SIGUSR2]
    finally:
        signal.signal(signal.SIGUSR2, previous)


def test_sigterm_before_training_leaves_no_run_directory(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "compile_programs", lambda s: os.kill(os.getpid(), signal.SIGTERM))
    with pytest.raises(runner.Interrupted, match="interrupted by SIGTERM before training began; nothing was written"):
        _train(*SMALL, f"runs_dir={tmp_path}", "run_name=early")
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------- torn writes, full disks
def test_a_torn_last_line_in_a_run_moved_from_another_machine_mid_run(base_run, tmp_path, capfd):
    """A run directory copied to another machine while it trained, and
    renamed there: its config.yaml names the old runs_dir, run_name and
    compile cache (a folder that cannot be made here), its lock the old
    host's process, and its metrics.jsonl ends in half a line (as a kill or a
    power cut mid-write leaves it too). The resume there takes the lock over,
    cuts the line off and compiles without the cache, one line each; the log
    stays whole, and config.yaml and summary.json name the run's new place."""
    moved = tmp_path / "elsewhere" / "renamed"
    shutil.copytree(base_run, moved)
    (tmp_path / "a-file").write_text("")
    old_cache = tmp_path / "a-file" / "cache"  # under a file: no folder can be made there, even by root
    cfg = yaml.safe_load((moved / "config.yaml").read_text())
    (moved / "config.yaml").write_text(yaml.safe_dump({**cfg, "compile_cache": str(old_cache)}, sort_keys=False))
    (moved / rundir.LOCK_FILE).write_text(json.dumps({"pid": 4711, "host": "old-node", "started": "yesterday"}))
    with (moved / "metrics.jsonl").open("a") as f:
        f.write('{"iteration": 7, "env_steps": 3584.0, "wall_s": 1.2, "policy_lo')
    assert train_cli.main([f"resume={moved}", EXTENDED]) == 0
    err = capfd.readouterr().err
    assert f"{moved}: taking over the lock left by pid 4711 on host old-node, since yesterday" in err
    assert f"{moved / 'metrics.jsonl'}: line 7 is not a whole row" in err and "Traceback" not in err
    assert f"warning: compile_cache={old_cache}: Not a directory; compiling without a cache" in err
    assert [r["iteration"] for r in _rows(moved)] == list(range(1, ITERATIONS + 3))
    assert artifacts.read_metrics(moved)["iteration"].tolist() == list(range(1, ITERATIONS + 3))
    assert not (tmp_path / "elsewhere" / "base").exists() and checkpoint.steps(moved / "checkpoints")[-1] == 8
    saved = yaml.safe_load((moved / "config.yaml").read_text())
    assert (saved["runs_dir"], saved["run_name"]) == (str(moved.parent), "renamed")
    assert json.loads((moved / "summary.json").read_text())["run_dir"] == str(moved)
    assert str(base_run) not in (moved / "config.yaml").read_text() + (moved / "summary.json").read_text()


def _older_layout(cfg: dict) -> dict:
    """A run config as an older armjax wrote it (what `armjax.envs.migrate`
    reads): every env setting flat (`env.min_obstacles`, `env.self_collision:
    true`), the run's length at the top, a physics node; no `env.family`,
    `env.robot` or `planning`, which came later."""
    grouped = cfg["env"]
    env = {k: v for k, v in grouped.items() if not isinstance(v, dict) or k == "reward_scales"}
    for flat, place in migrate.FLAT_KEYS.items():
        group, _, leaf = place.rpartition(".")
        source = grouped.get(group, {}) if group else grouped
        if leaf in source:
            env[flat] = source[leaf]
    for later in ("family", "robot", "pose_margin"):
        env.pop(later, None)
    old = {k: v for k, v in cfg.items() if k != "planning"}
    old["ppo"] = {k: v for k, v in cfg["ppo"].items() if k != "total_env_steps"}
    return {**old, "total_env_steps": cfg["ppo"]["total_env_steps"], "env": env,
            "physics": {"backend": env["physics"], "constraints": env["constraints"]}}


def test_a_run_of_an_older_armjax_resumes(copy):
    """A newer armjax resuming a run an older one wrote: its config.yaml of
    the older layout is read in today's, the checkpoint restores into it,
    training goes on, and config.yaml is written anew in today's layout."""
    old = _older_layout(yaml.safe_load((copy / "config.yaml").read_text()))
    assert migrate.is_flat(old["env"]) and "total_env_steps" not in old["ppo"]
    (copy / "config.yaml").write_text(yaml.safe_dump(old, sort_keys=False))
    summary = _train(f"resume={copy}", EXTENDED)
    assert summary["resumed_at_iteration"] == ITERATIONS
    assert [r["iteration"] for r in _rows(copy)] == list(range(1, ITERATIONS + 3))
    saved = yaml.safe_load((copy / "config.yaml").read_text())
    assert "total_env_steps" not in saved and "physics" not in saved and not migrate.is_flat(saved["env"])
    assert saved["ppo"]["total_env_steps"] == 64 * 8 * (ITERATIONS + 2) and saved["env"]["self_collision"]["enabled"]


def test_a_run_of_a_newer_armjax_is_a_clear_error(copy):
    """A config.yaml naming a setting this armjax does not know (written by a
    newer one): one error naming it and the valid ones; nothing written."""
    cfg = yaml.safe_load((copy / "config.yaml").read_text())
    cfg["env"]["obstacles"]["shape"] = "box"
    (copy / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    before = sorted((p.name, p.stat().st_mtime_ns) for p in copy.rglob("*"))
    with pytest.raises(ValueError, match=r"obstacles option\(s\) \['shape'\]; valid: min_count, max_count"):
        config.compose([f"resume={copy}", EXTENDED])
    assert sorted((p.name, p.stat().st_mtime_ns) for p in copy.rglob("*")) == before


def test_the_wall_clock_stepped_back_changes_no_timing(copy, monkeypatch):
    """The wall clock stepped back an hour at every reading (NTP correcting
    a drifted clock, a VM's clock resynchronised after a pause, an operator's
    `date -s`): the run times itself with the monotonic clock
    (time.perf_counter), so its rows keep a rising wall_s, every duration is
    positive, and it checkpoints as it would have."""
    now, steps = time.time(), itertools.count()
    monkeypatch.setattr(time, "time", lambda: now - 3600.0 * next(steps))
    summary = _train(f"resume={copy}", EXTENDED)
    monkeypatch.undo()
    assert next(steps) > 0  # the clock was read, and went back
    rows = _rows(copy)[ITERATIONS:]
    assert [r["iteration"] for r in rows] == [ITERATIONS + 1, ITERATIONS + 2]
    walls = [r["wall_s"] for r in rows]
    assert walls == sorted(walls) and 0 <= walls[0] <= summary["train_s"] + summary["checkpoint_s"] + 1.0
    assert all(summary[k] >= 0 for k in ("setup_s", "train_s", "checkpoint_s", "total_s"))
    assert summary["env_steps_per_s"] > 0 and checkpoint.steps(copy / "checkpoints")[-1] == ITERATIONS + 2


def test_results_are_written_atomically(tmp_path, monkeypatch):
    """config.yaml, eval.json, summary.json: a write that fails half-way
    leaves the old file whole, and no temporary file."""
    path = tmp_path / "summary.json"
    artifacts.write_json(path, {"a": 1})

    def torn(fd, *a):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", torn)
    with pytest.raises(OSError, match="No space left") as e:
        artifacts.write_json(path, {"a": 2})
    assert e.value.filename == str(path)
    assert json.loads(path.read_text()) == {"a": 1} and [p.name for p in tmp_path.iterdir()] == ["summary.json"]


@pytest.mark.parametrize("number", [errno.EROFS, errno.EDQUOT, errno.ESTALE])
def test_a_refused_run_directory_is_one_line_and_nothing_written(tmp_path, monkeypatch, number):
    def refuse(runs_dir, name, fixed):
        raise OSError(number, os.strerror(number), str(Path(runs_dir) / name))

    monkeypatch.setattr(rundir, "claim", refuse)
    with pytest.raises(runner.WriteFailed) as e:
        _train(*SMALL, f"runs_dir={tmp_path}", "run_name=ro")
    assert str(e.value) == (f"cannot write {tmp_path / 'ro'}: {os.strerror(number)} ({errno.errorcode[number]}); "
                            f"nothing was written; {rundir.REMEDY[number]}, run the same command again")


def test_a_full_disk_while_logging_names_the_file_and_the_checkpoint(copy, monkeypatch):
    def full(self, rows):
        raise OSError(errno.ENOSPC, "No space left on device", str(self.path))

    monkeypatch.setattr(artifacts.MetricsLog, "write", full)
    with pytest.raises(runner.WriteFailed) as e:
        _train(f"resume={copy}", EXTENDED)
    assert str(e.value) == (f"cannot write {copy / 'metrics.jsonl'}: No space left on device (ENOSPC); the newest "
                            f"intact checkpoint is iteration {ITERATIONS} ({copy / 'checkpoints' / str(ITERATIONS)}); "
                            f"once space is freed, continue with python train.py resume={copy}")
    assert e.value.__cause__ is None and e.value.__suppress_context__


@pytest.fixture
def tmpfs(tmp_path):
    """A 3 MiB tmpfs: a real file system that fills up (root only)."""
    mount = tmp_path / "tmpfs"
    mount.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3M", "tmpfs", str(mount)],
                                           capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], check=False)


@pytest.mark.slow
def test_a_full_disk_during_a_checkpoint_is_one_line_and_resumes_once_freed(base_run, tmpfs, capfd, monkeypatch):
    """The disk fills up (a real tmpfs) while a checkpoint is written: one
    line naming it, the newest intact checkpoint and the resume command, no
    Orbax traceback; the partial checkpoint is removed, and once space is
    freed the resume trains to the end with nothing lost."""
    run = tmpfs / "run"
    shutil.copytree(base_run, run)
    filler = tmpfs / "filler"
    with filler.open("wb") as f:  # leave ~48 KiB: the logs fit, a checkpoint (~200 KiB) does not
        free = os.statvfs(tmpfs).f_bavail * os.statvfs(tmpfs).f_frsize
        f.write(b"\0" * max(0, free - 48 * 1024))
    monkeypatch.setattr(threading, "excepthook", threading.excepthook)  # report() quiets these
    monkeypatch.setattr(sys, "unraisablehook", sys.unraisablehook)
    assert train_cli.main([f"resume={run}", f"ppo.total_env_steps={64 * 8 * (ITERATIONS + 4)}"]) == 74
    err = capfd.readouterr().err
    assert "Traceback" not in err and "ERROR:absl" not in err, err[-3000:]
    line = err.strip().splitlines()[-1]
    assert line.startswith(f"error: cannot write checkpoint {ITERATIONS + 2} ({run / 'checkpoints'}/{ITERATIONS + 2}); "
                           f"its partial files removed: No space left on device (ENOSPC); the newest intact "
                           f"checkpoint is iteration {ITERATIONS}"), line
    assert line.endswith(f"once space is freed, continue with python train.py resume={run}")
    assert checkpoint.steps(run / "checkpoints")[-1] == ITERATIONS
    assert not list((run / "checkpoints").glob("*.orbax-checkpoint-tmp*"))
    filler.unlink()
    assert train_cli.main([f"resume={run}", f"ppo.total_env_steps={64 * 8 * (ITERATIONS + 4)}"]) == 0
    assert [r["iteration"] for r in _rows(run)] == list(range(1, ITERATIONS + 5))
