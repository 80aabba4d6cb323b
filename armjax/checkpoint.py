"""Checkpoints of the complete TrainState with Orbax, with content checksums.

The whole state goes in: parameters, optimizer state, normalizers, every
environment's state (physics included), RNG key and counters, so a resumed run
continues bit for bit. Orbax writes each step to a temporary directory
(`<step>.orbax-checkpoint-tmp-<timestamp>`) and renames it when complete, so a
run killed mid-save leaves no checkpoint that looks finished; `latest_step`
only ever sees complete ones.

Orbax does not notice damaged bytes, so each step also gets a checksum file,
`<dir>/<step>/armjax_checksum.json`: a SHA-256 over the host copy of the saved
arrays (every leaf's dtype, shape and bytes, in tree order; independent of
Orbax's storage format) plus the step. It lives inside the step directory, so
Orbax's `max_to_keep` cleanup removes it with its step. It is written once the
step's (possibly background) write is complete: by the next `save`, or by
`wait(mngr)`, which a host loop calls instead of `mngr.wait_until_finished()`.
A run killed between Orbax's rename and that write leaves a step without a
checksum, which is accepted as checkpoints of older runs are: checked for
finiteness only.

Restoring verifies: structure, shapes and dtypes against the config
(`IncompatibleCheckpoint`, a config problem raised at once), then the checksum
and finiteness of every floating leaf (`CorruptCheckpoint`). `restore_valid`
falls back from a damaged newest step to the newest intact one.

Usage::

    mngr = checkpoint.manager(run_dir / "checkpoints")
    state, step, skipped = checkpoint.restore_valid(mngr, template)  # resume
    ...
    checkpoint.save(mngr, it, state, wait=False)  # in the loop
    ...
    checkpoint.wait(mngr)  # at the end, instead of mngr.wait_until_finished()
"""

from __future__ import annotations

import contextlib
import gc
import hashlib
import json
import logging
import os
import re
import shutil
import sys
import threading
import time
import weakref
from pathlib import Path
from typing import Any, Iterator

import jax
import numpy as np
import orbax.checkpoint as ocp
from flax import serialization
from jax.experimental import multihost_utils

from armjax import rundir

CHECKSUM_FILE = "armjax_checksum.json"
_FORMAT = 1


class IncompatibleCheckpoint(ValueError):
    """The checkpoint's arrays differ in structure, shape or dtype from what the config builds."""


class CorruptCheckpoint(ValueError):
    """A checkpoint that cannot be read, fails its checksum or holds non-finite values."""


def steps(directory: Path) -> list[int]:
    """The complete steps in a checkpoint directory, oldest first, without
    creating anything (Orbax renames a step's directory to its number only
    once its write is complete)."""
    d = Path(directory)
    return sorted(int(p.name) for p in d.iterdir() if p.name.isdigit()) if d.is_dir() else []


def newest_intact(directory: Path) -> int | None:
    """The newest complete step whose checksum file is written (its write
    was seen through to the end), else the newest complete one; a restore
    verifies it and falls back past damage."""
    done = steps(directory)
    summed = [n for n in done if (Path(directory) / str(n) / CHECKSUM_FILE).is_file()]
    return (summed or done or [None])[-1]


_PARTIAL = re.compile(r"^(\d+)\.orbax-checkpoint-tmp")


def remove_partial(directory: Path) -> list[int]:
    """Removes the temporary directories of steps whose write did not
    finish (they take space and are never read); the steps they were."""
    d = Path(directory)
    found = [(p, int(m.group(1))) for p in (d.iterdir() if d.is_dir() else []) if (m := _PARTIAL.match(p.name))]
    for p, _ in found:
        shutil.rmtree(p, ignore_errors=True)
    return sorted({n for _, n in found})


def set_aside(mngr: ocp.CheckpointManager, damaged: list[int]) -> list[Path]:
    """Renames damaged steps `<step>` to `<step>.damaged` (`-2`, ... if taken):
    kept for a look, out of Orbax's sight (it reads only numbered steps);
    the manager is reloaded. Orbax saves no step at or below its newest, so a
    damaged newest step left in place would keep a resume from saving that
    step again once retrained: it would stay damaged, and a second
    interruption would lose the retrained iterations once more."""
    moved = []
    if jax.process_index() == 0:
        for step in damaged:
            source = _step_dir(mngr, step)
            target, n = source.with_name(f"{step}.damaged"), 1
            while target.exists():
                n += 1
                target = source.with_name(f"{step}.damaged-{n}")
            os.rename(source, target)
            moved.append(target)
    if jax.process_count() > 1:
        multihost_utils.sync_global_devices("armjax_checkpoint_set_aside")
    mngr.reload()
    return moved


def describe_path(path: str, run_dir: Path) -> str:
    """A failed write's file for a message: a checkpoint's files as
    `checkpoint <step> (<dir>)`, others as they are."""
    m = re.search(r"^(.*/checkpoints)/(\d+)(?:\.orbax-checkpoint-tmp[^/]*)?(?:/|$)", path)
    if m:
        return f"checkpoint {m.group(2)} ({m.group(1)}/{m.group(2)})"
    return path


class _DropWriteFailures(logging.Filter):
    """Orbax logs a failed background write (with its traceback) before it
    raises it; the raised error is reported in one line (`armjax.runner`),
    so the log record of a write the storage refused is dropped, unless
    ARMJAX_DEBUG=1."""

    def filter(self, record: logging.LogRecord) -> bool:
        if os.environ.get("ARMJAX_DEBUG") == "1":
            return True
        error = record.exc_info[1] if record.exc_info else None
        if error is not None and rundir.disk_failure(error) is not None:
            return False
        return rundir.disk_failure(Exception(record.getMessage())) is None


_DROP = _DropWriteFailures()


def manager(directory: Path, max_to_keep: int = 3) -> ocp.CheckpointManager:
    for name in ("absl", "orbax"):
        if _DROP not in logging.getLogger(name).filters:
            logging.getLogger(name).addFilter(_DROP)
    options = ocp.CheckpointManagerOptions(
        max_to_keep=max_to_keep, enable_async_checkpointing=True, create=True
    )
    # one unnamed item, fixed here: left to Orbax, the first restore decides from
    # that step's directory, and a damaged one (no `default/`) would switch the
    # manager to multi-item mode, failing every later restore of intact steps
    return ocp.CheckpointManager(
        Path(directory).resolve(), options=options, item_handlers=ocp.StandardCheckpointHandler()
    )


# ------------------------------------------------------------------ digests
def _describe(tree: Any) -> dict[str, tuple]:
    flat = jax.tree_util.tree_flatten_with_path(tree)[0]
    return {jax.tree_util.keystr(p): (np.shape(x), str(np.asarray(x).dtype)) for p, x in flat}


def digest(tree: Any) -> str:
    """SHA-256 (hex) over every leaf's dtype, shape and bytes, in tree order."""
    h = hashlib.sha256()
    for x in jax.tree_util.tree_leaves(tree):
        a = np.ascontiguousarray(np.asarray(x))
        h.update(f"{a.dtype}{a.shape};".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _structure_digest(tree: Any) -> str:
    return hashlib.sha256(json.dumps(sorted(_describe(tree).items())).encode()).hexdigest()


def _record(step: int, tree: Any) -> dict:
    return {"format": _FORMAT, "step": int(step), "sha256": digest(tree),
            "leaves": len(jax.tree_util.tree_leaves(tree)), "structure_sha256": _structure_digest(tree)}


def _non_finite(tree: Any) -> list[str]:
    """The paths of floating leaves holding NaN or inf."""
    bad = []
    for path, x in jax.tree_util.tree_flatten_with_path(tree)[0]:
        a = np.asarray(x)
        if a.size and jax.dtypes.issubdtype(a.dtype, np.inexact):
            if a.dtype.kind not in "fc":  # bfloat16 and other ml_dtypes
                a = a.astype(np.float32)
            if not np.isfinite(a).all():
                bad.append(jax.tree_util.keystr(path))
    return bad


# ----------------------------------------------------------------- saving
# steps saved through `save` whose checksum is not on disk yet, per manager
_pending: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_lock = threading.Lock()


def _step_dir(mngr: ocp.CheckpointManager, step: int) -> Path:
    return Path(mngr.directory) / str(step)


def _write_checksum(mngr: ocp.CheckpointManager, record: dict) -> None:
    step_dir = _step_dir(mngr, record["step"])
    if not step_dir.is_dir():  # the write failed, or max_to_keep already removed it
        return
    tmp = step_dir / f".{CHECKSUM_FILE}.tmp"
    tmp.write_text(json.dumps(record, indent=1) + "\n")
    os.replace(tmp, step_dir / CHECKSUM_FILE)


def wait(mngr: ocp.CheckpointManager) -> None:
    """Waits for the background write of the last `save` and writes the
    checksums of every step completed since; use it instead of
    `mngr.wait_until_finished()` (at the end of a run, before restoring or
    reading a checkpoint this process is writing)."""
    mngr.wait_until_finished()
    with _lock:
        records = _pending.pop(mngr, [])
    if records and jax.process_index() == 0:
        done = set(mngr.all_steps())
        for record in records:
            if record["step"] in done:
                _write_checksum(mngr, record)
    if records and jax.process_count() > 1:
        multihost_utils.sync_global_devices("armjax_checkpoint_checksums")


def save(mngr: ocp.CheckpointManager, step: int, state: Any, wait: bool = True) -> None:
    """Writes `state` as step `step`; with `wait=False` the write finishes in the background.

    The state is copied to host memory first: on the CPU `device_get` may
    return views of buffers that the next (donating) training call reuses.
    With several processes, each first gathers the shards the others hold,
    so every checkpoint is the one-device layout whatever the run's devices.
    A background write is complete, its checksum on disk, once `wait(mngr)`
    returns; the next `save` waits for it and writes its checksum too.
    """
    if jax.process_count() > 1:
        state = multihost_utils.process_allgather(state, tiled=True)
    tree = serialization.to_state_dict(jax.tree.map(np.array, jax.device_get(state)))
    record = _record(step, tree)
    _wait(mngr)  # Orbax's save waits for the previous one anyway; this also writes its checksum
    if mngr.save(step, args=ocp.args.StandardSave(tree)):
        with _lock:
            _pending.setdefault(mngr, []).append(record)
    if wait:
        _wait(mngr)


_wait = wait  # `save`'s parameter `wait` shadows the function


# -------------------------------------------------------------- restoring
_NOISY_LOGGERS = ("absl", "orbax", "asyncio", "jax._src.distributed", "tensorstore")


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silences what Orbax (absl logging, asyncio, background threads) prints
    while it fails to read damaged files; errors still raise."""
    loggers = [logging.getLogger(n) for n in _NOISY_LOGGERS]
    before = [(lg, lg.disabled) for lg in loggers]
    hooks = threading.excepthook, sys.unraisablehook
    for lg in loggers:
        lg.disabled = True
    threading.excepthook = lambda args: None
    sys.unraisablehook = lambda unraisable: None
    # tensorstore's callbacks print "Event loop is closed" tracebacks straight
    # to file descriptor 2 when a damaged read is cancelled
    sys.stderr.flush()
    saved_fd = os.dup(2)
    with open(os.devnull, "w") as devnull:
        os.dup2(devnull.fileno(), 2)
    try:
        yield
    finally:
        sys.stderr.flush()
        os.dup2(saved_fd, 2)
        os.close(saved_fd)
        for lg, disabled in before:
            lg.disabled = disabled
        threading.excepthook, sys.unraisablehook = hooks


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    text = text if len(text) <= 160 else text[:157] + "..."
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def _read_record(mngr: ocp.CheckpointManager, step: int) -> dict | None:
    """The step's checksum record; None for a step without one (older runs)."""
    path = _step_dir(mngr, step) / CHECKSUM_FILE
    if not path.exists():
        return None
    try:
        record = json.loads(path.read_text())
        if not isinstance(record, dict) or not isinstance(record.get("sha256"), str):
            raise ValueError("no sha256")
        return record
    except (OSError, ValueError) as e:
        raise CorruptCheckpoint(f"checksum file unreadable ({_one_line(e)})") from e


def _read_raw(mngr: ocp.CheckpointManager, step: int) -> dict:
    """Step `step`'s arrays as saved; CorruptCheckpoint where Orbax cannot read them."""
    with _quiet():
        try:
            return mngr.restore(step, args=ocp.args.StandardRestore())
        except Exception as e:  # noqa: BLE001 - anything Orbax raises on damaged files
            gc.collect()  # what the failed read left (event loops, futures) goes quietly now
            time.sleep(0.5)  # and the reads it cancelled report (to fd 2) while it is still silenced
            raise CorruptCheckpoint(f"unreadable ({_one_line(e)})") from e


def _load(mngr: ocp.CheckpointManager, step: int, template: Any) -> Any:
    """Step `step` shaped like `template`, verified. Raises IncompatibleCheckpoint
    (config problem) or CorruptCheckpoint (damage) whose message is the reason."""
    record = _read_record(mngr, step)
    raw = _read_raw(mngr, step)
    want = _describe(serialization.to_state_dict(jax.device_get(template)))
    have = _describe(raw)
    problems = [f"{k}: missing" for k in want if k not in have]
    problems += [f"{k}: unexpected" for k in have if k not in want]
    problems += [
        f"{k}: checkpoint {have[k]} vs config {v}" for k, v in want.items() if k in have and have[k] != v
    ]
    if problems:
        if record is not None and record.get("structure_sha256") not in (None, _structure_digest(raw)):
            # the arrays read back are not those that were saved: damaged metadata
            raise CorruptCheckpoint("structure differs from the one its checksum file records")
        raise IncompatibleCheckpoint(
            f"checkpoint step {step} in {mngr.directory} does not match this config "
            f"({len(problems)} differences): " + "; ".join(problems[:5])
        )
    _check_intact(raw, record, step)
    return serialization.from_state_dict(template, raw)


def _check_intact(raw: dict, record: dict | None, step: int) -> None:
    """CorruptCheckpoint where the arrays read back are not those saved (the
    checksum file's record) or hold NaN/inf."""
    if record is not None:
        if record.get("step") != step:
            raise CorruptCheckpoint(f"checksum file is for step {record.get('step')}")
        got = digest(raw)
        if got != record["sha256"]:
            raise CorruptCheckpoint(f"checksum mismatch (sha256 {got[:12]}..., saved {record['sha256'][:12]}...)")
    bad = _non_finite(raw)
    if bad:
        more = f" and {len(bad) - 3} more" if len(bad) > 3 else ""
        raise CorruptCheckpoint(f"non-finite values (NaN/inf) in {', '.join(bad[:3])}{more}")


def damage(directory: Path, step: int) -> str | None:
    """Why step `step` of a checkpoint directory does not read back intact
    (unreadable, its checksum, NaN/inf), or None; no template needed, so a
    resume can ask before it builds anything."""
    with contextlib.closing(manager(directory)) as mngr:
        try:
            record = _read_record(mngr, step)
            _check_intact(_read_raw(mngr, step), record, step)
        except CorruptCheckpoint as e:
            return str(e)
    return None


def restore(mngr: ocp.CheckpointManager, template: Any, step: int | None = None) -> Any:
    """The checkpoint at `step` (default: latest) shaped like `template`, verified.

    A checkpoint whose arrays differ in structure, shape or dtype from what the
    current config builds raises IncompatibleCheckpoint naming the first few;
    one that cannot be read, fails its checksum or holds NaN/inf raises
    CorruptCheckpoint (`restore_valid` falls back to an older step instead).
    """
    _wait_if_pending(mngr)
    step = mngr.latest_step() if step is None else step
    if step is None:
        raise FileNotFoundError(f"no complete checkpoint in {mngr.directory}")
    if step not in mngr.all_steps():
        raise FileNotFoundError(f"no complete checkpoint of step {step} in {mngr.directory}")
    try:
        return _load(mngr, step, template)
    except CorruptCheckpoint as e:
        raise CorruptCheckpoint(f"checkpoint step {step} in {mngr.directory} is damaged: {e}") from e


def restore_valid(mngr: ocp.CheckpointManager, template: Any) -> tuple[Any, int, list[tuple[int, str]]]:
    """The newest checkpoint that reads back intact: (state, step, skipped).

    Steps are tried newest first; one that fails to load, fails its checksum
    or holds NaN/inf is skipped, and `skipped` lists (step, one-line reason)
    for each, newest first. IncompatibleCheckpoint (a config problem, not
    damage) raises at once. No complete step raises FileNotFoundError; none
    intact raises CorruptCheckpoint naming each step and why.
    """
    _wait_if_pending(mngr)
    steps = sorted(mngr.all_steps(), reverse=True)
    if not steps:
        raise FileNotFoundError(f"no complete checkpoint in {mngr.directory}")
    skipped: list[tuple[int, str]] = []
    for step in steps:
        try:
            return _load(mngr, step, template), step, skipped
        except CorruptCheckpoint as e:
            skipped.append((step, str(e)))
    raise CorruptCheckpoint(
        f"no intact checkpoint in {mngr.directory}: " + "; ".join(f"step {s}: {why}" for s, why in skipped)
    )


def _wait_if_pending(mngr: ocp.CheckpointManager) -> None:
    with _lock:
        pending = bool(_pending.get(mngr))
    if pending:
        wait(mngr)
