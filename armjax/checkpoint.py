"""Checkpoints of the complete TrainState with Orbax.

The whole state goes in: parameters, optimizer state, normalizers, every
environment's state (physics included), RNG key and counters, so a resumed run
continues bit for bit. Orbax writes each step to a temporary directory and
renames it when complete, so a run killed mid-save leaves no checkpoint that
looks finished; `latest_step` only ever sees complete ones.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp
from flax import serialization
from jax.experimental import multihost_utils


class IncompatibleCheckpoint(ValueError):
    pass


def manager(directory: Path, max_to_keep: int = 3) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(
        max_to_keep=max_to_keep, enable_async_checkpointing=True, create=True
    )
    return ocp.CheckpointManager(Path(directory).resolve(), options=options)


def save(mngr: ocp.CheckpointManager, step: int, state: Any, wait: bool = True) -> None:
    """Writes `state` as step `step`; with `wait=False` the write finishes in the background.

    The state is copied to host memory first: on the CPU `device_get` may
    return views of buffers that the next (donating) training call reuses.
    With several processes, each first gathers the shards the others hold,
    so every checkpoint is the one-device layout whatever the run's devices.
    A background write is complete once `mngr.wait_until_finished()` returns
    (the next `save` waits for it too).
    """
    if jax.process_count() > 1:
        state = multihost_utils.process_allgather(state, tiled=True)
    tree = serialization.to_state_dict(jax.tree.map(np.array, jax.device_get(state)))
    mngr.save(step, args=ocp.args.StandardSave(tree))
    if wait:
        mngr.wait_until_finished()


def _describe(tree: Any) -> dict[str, tuple]:
    flat = jax.tree_util.tree_flatten_with_path(tree)[0]
    return {jax.tree_util.keystr(p): (np.shape(x), str(np.asarray(x).dtype)) for p, x in flat}


def restore(mngr: ocp.CheckpointManager, template: Any, step: int | None = None) -> Any:
    """The checkpoint at `step` (default: latest) shaped like `template`.

    A checkpoint whose arrays differ in structure, shape or dtype from what the
    current config builds raises IncompatibleCheckpoint naming the first few.
    """
    step = mngr.latest_step() if step is None else step
    if step is None:
        raise FileNotFoundError(f"no complete checkpoint in {mngr.directory}")
    raw = mngr.restore(step, args=ocp.args.StandardRestore())
    want = _describe(serialization.to_state_dict(jax.device_get(template)))
    have = _describe(raw)
    problems = [f"{k}: missing" for k in want if k not in have]
    problems += [f"{k}: unexpected" for k in have if k not in want]
    problems += [
        f"{k}: checkpoint {have[k]} vs config {v}" for k, v in want.items() if k in have and have[k] != v
    ]
    if problems:
        raise IncompatibleCheckpoint(
            f"checkpoint step {step} in {mngr.directory} does not match this config "
            f"({len(problems)} differences): " + "; ".join(problems[:5])
        )
    return serialization.from_state_dict(template, raw)
