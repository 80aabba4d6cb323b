"""`SimRobot` in a process of its own, on its own clock: a rehearsal robot the
controller cannot slow down, and whose simulation costs the controller nothing.

In the same process, `SimRobot.command` steps MuJoCo inside the controller's
cycle, so the cycle's figures would include the simulator, and the arm would
wait for a late controller instead of moving on as a real one does. Here
the simulated arm runs at the servo rate in a child process (one core
spinning), as a robot runs on its own computer: every tick it takes the
newest target written to shared memory (holding the last one when none came,
as a servo does) and publishes its sensor sample there. The controller's
`read` and `command` are then copies in and out of that memory, as they are
with a driver's network buffers.

Readings and targets pass through a seqlock (a counter that is odd while a
block is being written; a reader copies until it sees the same even count
before and after), so neither side ever waits on the other. Everything
between episodes (reset, obstacles, faults, the trace) goes over a pipe and
waits for the child's answer; `stop` does not wait: the child applies it at
its next tick, before any newer target.
"""

from __future__ import annotations

import secrets
import subprocess
import sys
import tempfile
from multiprocessing import resource_tracker
from multiprocessing.connection import Client, Listener
from multiprocessing.shared_memory import SharedMemory
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from armjax.deploy.robot import CTRL_DT, SERVO_DT, JointState, Mismatch, RobotFault, SimRobot, Trace, whole_ratio

_OK, _LOST, _RAISED = 0.0, 1.0, 2.0
_CALLS = ("reset", "set_obstacles", "set_target_marker", "inject_fault", "clear_fault", "trace", "timing",
          "true_state", "ctrl", "stopped", "time")


class _Block:
    """Two seqlocked float64 blocks over one shared buffer: the reading
    [seq, status, stamp, qpos (nu), qvel (nu)] and the command [seq, target (nu)]."""

    def __init__(self, buf: Any, nu: int):
        self.nu = nu
        whole = np.ndarray((3 + 2 * nu + 1 + nu,), np.float64, buf)
        self.reading, self.command = whole[: 3 + 2 * nu], whole[3 + 2 * nu:]

    @staticmethod
    def size(nu: int) -> int:
        return 8 * (4 + 3 * nu)

    # the counter as a Python float (`item`): NumPy scalar arithmetic costs a
    # microsecond a step, and these run inside the robot's cycle
    @staticmethod
    def write(block: np.ndarray, values: np.ndarray) -> None:
        seq = block.item(0)
        block[0] = seq + 1  # odd: being written
        block[1:] = values
        block[0] = seq + 2

    @staticmethod
    def read(block: np.ndarray) -> np.ndarray:
        while True:
            seq = block.item(0)
            if seq % 2 == 0:
                out = block.copy()
                if block.item(0) == seq:
                    return out


def _publish(sim: SimRobot, block: _Block) -> None:
    status, stamp, q, v = _OK, 0.0, np.zeros(block.nu), np.zeros(block.nu)
    try:
        r = sim.read()
        if r is None:
            status = _LOST
        else:
            stamp, q, v = r.stamp, r.qpos, r.qvel
    except RobotFault:
        status = _RAISED
    _Block.write(block.reading, np.concatenate([[status, stamp], q, v]))


def _serve(address: str, authkey: bytes) -> None:
    """The child: the simulated arm at the servo rate until told to close."""
    conn = Client(address, authkey=authkey)
    model_path, mismatch, servo_dt, ctrl_dt, seed, shm_name = conn.recv()
    sim = SimRobot(mujoco.MjModel.from_binary_path(model_path), mismatch, servo_dt, ctrl_dt, realtime=True,
                   seed=seed)
    shm = SharedMemory(name=shm_name)
    # attaching registers the block with this process's resource tracker, which
    # would unlink it at exit (Python < 3.13): the parent owns it
    resource_tracker.unregister(shm._name, "shared_memory")
    block = _Block(shm.buf, sim.nu)
    seen, held = block.command[0], True  # no target yet: hold the pose
    _publish(sim, block)
    conn.send("ready")
    try:
        while True:
            while conn.poll():
                name, args = conn.recv()
                if name == "close":
                    return
                if name == "stop":
                    sim.stop()
                    held, seen = True, block.command[0]  # targets sent before the stop are void
                    continue
                value = getattr(sim, name)
                conn.send(value(*args) if callable(value) else value)
                if name == "reset":
                    held, seen = True, block.command[0]
                _publish(sim, block)
            if block.command[0] != seen:
                command = _Block.read(block.command)
                seen, held, target = command[0], False, command[1:]
            if held:
                sim.advance()
            else:
                sim.command(target)
            _publish(sim, block)
    finally:
        del block
        shm.close()


class ProcessRobot:
    """`RobotInterface` to a `SimRobot` (same arguments) that runs in its own
    process at the servo rate. Use it as a context manager, or `close()` it."""

    def __init__(self, model: mujoco.MjModel, mismatch: Mismatch = Mismatch(), servo_dt: float = SERVO_DT,
                 ctrl_dt: float = CTRL_DT, seed: int = 0):
        self.nu, self.servo_dt, self.ctrl_dt = model.nu, servo_dt, ctrl_dt
        self.ticks_per_step = whole_ratio(ctrl_dt, servo_dt, "ctrl_dt (policy period) / servo_dt")
        self._dir = tempfile.TemporaryDirectory(prefix="armjax-robot-")
        path = str(Path(self._dir.name) / "arm.mjb")
        mujoco.mj_saveModel(model, path, None)
        self._shm = SharedMemory(create=True, size=_Block.size(self.nu))
        self._block = _Block(self._shm.buf, self.nu)
        self._block.reading[:], self._block.command[:] = 0.0, 0.0
        # a fresh interpreter (not multiprocessing's spawn, which re-runs the caller's main module)
        authkey = secrets.token_bytes(16)
        listener = Listener(str(Path(self._dir.name) / "socket"), authkey=authkey)
        code = f"from armjax.deploy.remote import _serve; _serve({listener.address!r}, {authkey!r})"
        self._process = subprocess.Popen([sys.executable, "-c", code])
        self._conn = None
        try:
            # Listener has no public timeout: a child that dies before it connects must not hang the caller
            listener._listener._socket.settimeout(60)
            self._conn = listener.accept()
            self._conn.send((path, mismatch, servo_dt, ctrl_dt, seed, self._shm.name))
            if not self._conn.poll(60) or self._conn.recv() != "ready":
                raise TimeoutError
        except (OSError, TimeoutError, EOFError) as err:
            self.close()
            raise RuntimeError(f"the simulated robot's process did not start: {err!r}") from err
        finally:
            listener.close()

    # ------------------------------------------------------------ interface
    def read(self) -> JointState | None:
        r = _Block.read(self._block.reading)
        status = r.item(1)
        if status == _LOST:
            return None
        if status == _RAISED:
            raise RobotFault("the simulated robot's read failed (injected fault)")
        return JointState(r.item(2), r[3:3 + self.nu], r[3 + self.nu:])

    def command(self, q_target: np.ndarray) -> None:
        _Block.write(self._block.command, np.asarray(q_target, np.float64))

    def stop(self) -> None:
        self._conn.send(("stop", ()))

    # ------------------------------------------------- between episodes
    def _call(self, name: str, *args: Any) -> Any:
        self._conn.send((name, args))
        return self._conn.recv()

    def __getattr__(self, name: str) -> Any:
        if name in _CALLS:
            if name in ("ctrl", "stopped", "time"):
                return self._call(name)
            return lambda *args: self._call(name, *args)
        raise AttributeError(name)

    def trace(self) -> Trace:
        return self._call("trace")

    def close(self) -> None:
        if self._conn is not None and self._process.poll() is None:
            try:
                self._conn.send(("close", ()))
                self._process.wait(5)
            except (OSError, subprocess.TimeoutExpired):
                pass
        if self._process.poll() is None:
            self._process.kill()
            self._process.wait()
        if self._conn is not None:
            self._conn.close()
        del self._block
        self._shm.close()
        self._shm.unlink()
        self._dir.cleanup()

    def __enter__(self) -> "ProcessRobot":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
