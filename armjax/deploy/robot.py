"""The robot side's one dependency: `RobotInterface`, a protocol any driver implements.

A driver (a ROS 2 `ros2_control` hardware interface, a vendor SDK, the
simulation below) gives armjax three calls:

    state = robot.read()          # JointState: time, joint angles, velocities
    robot.command(q_target)       # joint position targets (rad), at the servo rate
    robot.stop()                  # hold where the arm is, brakes on

Everything else (observation, inference, the safety checker, shaping, fault
handling) runs in `armjax.deploy.controller.Controller` on top of it.

Two drivers live here: `SimRobot`, the arm simulated in MuJoCo C at the
servo rate (with a `Mismatch` from the trained dynamics, latency, sensor
noise, injectable faults, and optionally paced to the wall clock), and
`LogReplayer`, which plays a recorded `Trace` back. Only NumPy, MuJoCo and
the standard library are imported: the robot side runs without JAX.
"""

from __future__ import annotations

import collections
import copy
import dataclasses
import math
import time
from pathlib import Path
from typing import Protocol, runtime_checkable

import mujoco
import numpy as np

# ReachConfig.ctrl_dt's default (the policy period the env trains with); not
# imported from the env, which needs JAX (a test checks that they agree)
CTRL_DT = 0.02
SERVO_DT = 0.002  # the servo period of the robot-side loop: 500 Hz
FAULTS = ("lost", "stale", "raise")


@dataclasses.dataclass(frozen=True)
class JointState:
    """One reading of the arm. `stamp` is the driver's clock (s) when it was
    measured: the controller calls a reading stale when it is older than its
    limit, and lost when `read` raises or returns None."""

    stamp: float
    qpos: np.ndarray  # (nu,) rad
    qvel: np.ndarray  # (nu,) rad/s


@runtime_checkable
class RobotInterface(Protocol):
    def read(self) -> JointState | None: ...

    def command(self, q_target: np.ndarray) -> None: ...

    def stop(self) -> None: ...


@dataclasses.dataclass(frozen=True)
class Mismatch:
    """How a simulated arm differs from the trained one (1.0 / 0 = as trained).

    The names match the env's randomisation options (`armjax.envs.robust`),
    so an identified mismatch turns into a training range directly.
    """

    mass_scale: float = 1.0  # link masses and inertias
    damping_scale: float = 1.0  # joint damping
    armature_scale: float = 1.0
    gain_scale: float = 1.0  # servo stiffness kp
    latency: int = 0  # policy steps between a command and its effect
    qpos_noise: float = 0.0  # std of the joint-angle reading, rad
    qvel_noise: float = 0.0  # std of the velocity reading, rad/s

    def __post_init__(self):
        scales = {k: getattr(self, k) for k in ("mass_scale", "damping_scale", "armature_scale", "gain_scale")}
        bad = {k: v for k, v in scales.items() if not (math.isfinite(v) and v > 0)}
        if bad:
            raise ValueError(f"Mismatch scale(s) {bad} must be finite and > 0 (1.0: as trained)")
        if int(self.latency) != self.latency or self.latency < 0:
            raise ValueError(f"Mismatch latency={self.latency!r} must be a whole number of policy steps >= 0")
        noise = {k: getattr(self, k) for k in ("qpos_noise", "qvel_noise")}
        bad = {k: v for k, v in noise.items() if not (math.isfinite(v) and v >= 0)}
        if bad:
            raise ValueError(f"Mismatch noise std(s) {bad} must be finite and >= 0")


@dataclasses.dataclass(frozen=True)
class Trace:
    """The arm's response at the servo rate: what identification fits.

    Row i: the reading at `stamp[i]` and the target commanded right after it.
    """

    stamp: np.ndarray  # (T,) s
    qpos: np.ndarray  # (T, nu)
    qvel: np.ndarray  # (T, nu)
    command: np.ndarray  # (T, nu)

    def save(self, path) -> None:
        np.savez(path, **dataclasses.asdict(self))

    @classmethod
    def load(cls, path) -> "Trace":
        with np.load(path) as f:
            return cls(**{k.name: f[k.name] for k in dataclasses.fields(cls)})


class RobotFault(RuntimeError):
    """What `read` raises while a "raise" fault is injected (a driver error)."""


def apply_mismatch(model: mujoco.MjModel, mismatch: Mismatch) -> mujoco.MjModel:
    """A copy of `model` with `mismatch`'s scales, field for field as
    `armjax.envs.robust.Dynamics.sample` writes them (one multiplier for
    every link / joint / actuator instead of one draw each)."""
    m = copy.deepcopy(model)
    # only bodies moved by a joint (the links): the world and mocap bodies keep theirs
    links = m.body_dofnum > 0
    m.body_mass[links] *= mismatch.mass_scale
    m.body_inertia[links] *= mismatch.mass_scale
    m.dof_damping[:] *= mismatch.damping_scale
    m.dof_armature[:] *= mismatch.armature_scale
    # a position servo's kp sits in gainprm[0] and, negated, in biasprm[1]
    m.actuator_gainprm[:, 0] *= mismatch.gain_scale
    m.actuator_biasprm[:, 1] *= mismatch.gain_scale
    return m


def whole_ratio(num: float, den: float, what: str) -> int:
    """`num / den` as a whole number >= 1, or one clear error naming `what`."""
    n = num / den
    if not (math.isfinite(n) and n >= 1 - 1e-9 and abs(n - round(n)) < 1e-6):
        raise ValueError(f"{what}: {num} is not a whole multiple (>= 1) of {den}")
    return int(round(n))


def servo_substeps(timestep: float, servo_dt: float) -> tuple[float, int]:
    """(physics timestep, physics steps per servo period).

    The servo target can only change between physics steps, so the servo
    period must be a whole number of them. The model's timestep (0.004 s for
    the shipped arm, the env's) is longer than the 2 ms servo period, so it is
    shortened to the largest step <= the model's that divides the period
    (2 ms: one step a tick). Never lengthened: the servo gains are designed to
    be stable at the model's timestep (`armjax.urdf`), and a shorter step only
    makes the stiff servos more stable. Against the env, the integrator's
    discretisation then differs slightly; with servo_dt = 0.004 s it is the
    env's to float precision."""
    if not (timestep > 0 and servo_dt > 0):
        raise ValueError(f"timestep={timestep} and servo_dt={servo_dt} must be > 0")
    n = max(1, math.ceil(servo_dt / timestep - 1e-9))
    return servo_dt / n, n


@dataclasses.dataclass
class _Fault:
    kind: str
    ticks: int | None  # servo ticks left; None: until cleared
    frozen: JointState | None  # the reading a "stale" fault keeps returning


class _Pacer:
    """Paces servo ticks to the wall clock: tick k ends no earlier than
    anchor + k·dt. Sleeps to within `spin_s` of the deadline (a sleep wakes up
    to ~100 µs late), then spins; a caller more than a period behind re-anchors
    instead of bursting ticks to catch up (counted as an overrun)."""

    def __init__(self, dt: float, spin_s: float = 2e-4):
        self.dt, self.spin_s = dt, spin_s
        self.reset()

    def reset(self) -> None:
        self.anchor: float | None = None
        self.k = 0
        self.late: list[float] = []  # s past each deadline when the tick ended
        self.overruns = 0
        self.last_wake = 0.0

    def wait(self) -> None:
        now = time.perf_counter()
        if self.anchor is None:
            self.anchor = now
        self.k += 1
        deadline = self.anchor + self.k * self.dt
        if now > deadline + self.dt:
            self.overruns += 1
            self.anchor, self.k, deadline = now - self.dt, 1, now
        if deadline - now > self.spin_s:
            time.sleep(deadline - now - self.spin_s)
        while (now := time.perf_counter()) < deadline:
            pass
        self.late.append(now - deadline)
        self.last_wake = now

    def stats(self) -> dict[str, float]:
        late = np.asarray(self.late) if self.late else np.zeros(1)
        return {"ticks": len(self.late), "late_p50_us": float(np.percentile(late, 50) * 1e6),
                "late_p99_us": float(np.percentile(late, 99) * 1e6), "late_max_us": float(late.max() * 1e6),
                "overruns": self.overruns}


def _copied(s: JointState) -> JointState:
    """A reading the caller may change without changing the driver's log."""
    return JointState(s.stamp, s.qpos.copy(), s.qvel.copy())


def _quat_z_to(v: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) turning +z onto `v` (identity for ~0)."""
    n = np.linalg.norm(v)
    if n < 1e-9:
        return np.array([1.0, 0.0, 0.0, 0.0])
    z = np.asarray(v, float) / n
    axis = np.cross([0.0, 0.0, 1.0], z)
    s, c = np.linalg.norm(axis), z[2]
    if s < 1e-9:
        return np.array([1.0, 0.0, 0.0, 0.0]) if c > 0 else np.array([0.0, 1.0, 0.0, 0.0])
    half = math.atan2(s, c) / 2
    return np.concatenate([[math.cos(half)], axis / s * math.sin(half)])


class SimRobot:
    """The arm simulated in MuJoCo C behind `RobotInterface`, one servo tick a `command`.

    `model`: the arm's MjModel (`env.model` for the env's physics exactly:
    contacts, joint-limit solver and warm start as the env has them; a fresh
    `armjax.mjcf.load_model` keeps MuJoCo's joint limits on). `mismatch`
    changes it as `Mismatch` says; `realtime` paces every servo period to at
    least `servo_dt` of wall time, else it runs as fast as it can.

    Timeline: `read()` is the sensor sample at the start of the current tick
    (stamp = tick · servo_dt on the sim clock); `command(q)` queues the target,
    applies the one sent `latency` policy steps ago, and advances the
    simulation one servo period (then, if realtime, waits for its end).
    """

    def __init__(self, model: mujoco.MjModel, mismatch: Mismatch = Mismatch(), servo_dt: float = SERVO_DT,
                 ctrl_dt: float = CTRL_DT, realtime: bool = True, seed: int = 0):
        if not isinstance(mismatch, Mismatch):
            raise TypeError(f"mismatch must be a Mismatch, got {type(mismatch).__name__}")
        self.mismatch, self.servo_dt, self.ctrl_dt, self.realtime = mismatch, servo_dt, ctrl_dt, realtime
        self.ticks_per_step = whole_ratio(ctrl_dt, servo_dt, "ctrl_dt (policy period) / servo_dt")
        self.model = apply_mismatch(model, mismatch)
        self.model.opt.timestep, self.substeps = servo_substeps(model.opt.timestep, servo_dt)
        self.data = mujoco.MjData(self.model)
        self.nu = self.model.nu
        self.latency_ticks = int(mismatch.latency) * self.ticks_per_step
        self._rng = np.random.default_rng(seed)
        self._pacer = _Pacer(servo_dt)
        self._slots = self._obstacle_slots()
        self._shown: list[int | None] = [None] * len(self._slots)  # the active geom of each slot
        self._arm_geoms = [g for g in range(self.model.ngeom)
                           if self.model.geom_group[g] == 3 and self.model.body_dofnum[self.model.geom_bodyid[g]] > 0]
        self.reset(self.model.qpos0.copy())

    # ---------------------------------------------------------------- setup
    def reset(self, qpos: np.ndarray, ctrl: np.ndarray | None = None) -> JointState:
        """Places the arm at rest at `qpos`, servo targets `ctrl` (default: the
        pose; so is the latency queue), sim clock 0, trace and faults cleared."""
        qpos = self._vector(qpos, self.model.nq, "qpos")
        ctrl = qpos[: self.nu] if ctrl is None else self._vector(ctrl, self.nu, "ctrl")
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:], self.data.ctrl[:] = qpos, ctrl
        mujoco.mj_forward(self.model, self.data)
        self._queue = collections.deque([ctrl.copy() for _ in range(self.latency_ticks)])
        self._tick, self._stopped, self._fault = 0, False, None
        self._log: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
        self._pacer.reset()
        self._reading = self._sample()
        return self._reading

    def set_target_marker(self, pos: np.ndarray) -> None:
        """Moves the scene's target marker (mocap body "target", if any): display only."""
        if "target" in self._body_names():
            self.data.mocap_pos[self.model.body("target").mocapid[0]] = pos

    def set_obstacles(self, obstacles: dict | None) -> None:
        """Poses the scene's obstacle mocap slots as the env's `info["obstacles"]`
        dict (center, half_axis, radius, active per slot) describes them; None
        clears them. The obstacles never touch the arm in MuJoCo (contacts are
        off in the scene); `clearance()` measures the gap."""
        for i, (body, sphere, capsule) in enumerate(self._slots):
            active = obstacles is not None and i < len(obstacles["active"]) and bool(obstacles["active"][i])
            mocap = self.model.body_mocapid[body]
            self.data.mocap_pos[mocap] = obstacles["center"][i] if active else (0.0, 0.0, -10.0)
            self._shown[i] = None
            if not active:
                continue
            half = np.asarray(obstacles["half_axis"][i], float)
            length, r = float(np.linalg.norm(half)), float(obstacles["radius"][i])
            is_capsule = length > 1e-6
            self.model.geom_rgba[sphere, 3] = 0.0 if is_capsule else 0.6
            self.model.geom_rgba[capsule, 3] = 0.6 if is_capsule else 0.0
            self.model.geom_size[sphere, 0] = r
            self.model.geom_size[capsule, :2] = (r, max(length, 1e-6))
            self.data.mocap_quat[mocap] = _quat_z_to(half)
            self._shown[i] = capsule if is_capsule else sphere

    def clearance(self) -> float:
        """Ground truth: the smallest signed distance (m) between the arm's
        collision capsules (geom group 3) and the active obstacles; < 0 is a
        collision, inf with none. One narrow-phase query per pair (~20)."""
        shown = [g for g in self._shown if g is not None]
        if not shown:
            return math.inf
        mujoco.mj_kinematics(self.model, self.data)
        return min(mujoco.mj_geomDistance(self.model, self.data, a, b, 10.0, None)
                   for a in self._arm_geoms for b in shown)

    def _body_names(self) -> set[str]:
        return {self.model.body(i).name for i in range(self.model.nbody)}

    def _obstacle_slots(self) -> list[tuple[int, int, int]]:
        """(body, sphere geom, capsule geom) of each `obstacle_<i>` slot of the scene."""
        names, slots = self._body_names(), []
        while f"obstacle_{len(slots)}" in names:
            i = len(slots)
            slots.append((self.model.body(f"obstacle_{i}").id, self.model.geom(f"obstacle_{i}_sphere").id,
                          self.model.geom(f"obstacle_{i}_capsule").id))
        return slots

    def _vector(self, x: np.ndarray, n: int, what: str) -> np.ndarray:
        x = np.asarray(x, np.float64)
        if x.shape != (n,) or not np.isfinite(x).all():
            raise ValueError(f"{what} must be {n} finite values, got shape {x.shape}: {x}")
        return x.copy()

    # ------------------------------------------------------------ interface
    def read(self) -> JointState | None:
        """This tick's sensor sample (noisy per `mismatch`), or what an
        injected fault makes of it: None ("lost"), the sample frozen when the
        fault began ("stale"), or `RobotFault` ("raise")."""
        f = self._fault
        if f is None:
            return _copied(self._reading)
        if f.kind == "lost":
            return None
        if f.kind == "stale":
            return _copied(f.frozen)
        raise RobotFault(f"injected read fault at t={self.time:.3f} s")

    def command(self, q_target: np.ndarray) -> None:
        """Sends joint position targets (rad) and advances one servo period.
        After `stop()` the next command releases the hold (a retreat is
        commanded after a stop)."""
        q = self._vector(q_target, self.nu, "q_target")
        self._log.append((self._reading.stamp, self._reading.qpos, self._reading.qvel, q))
        self._stopped = False
        if self._queue:
            self._queue.append(q)
            q = self._queue.popleft()
        self.data.ctrl[:] = q
        self.advance()

    def advance(self) -> None:
        """One servo period with the servos on the targets they have (a tick
        without a command: after `stop()`, the hold)."""
        for _ in range(self.substeps):
            mujoco.mj_step(self.model, self.data)
        self._tick += 1
        self._reading = self._sample()
        self._count_down_fault()
        if self.realtime:
            self._pacer.wait()

    def stop(self) -> None:
        """Brakes on: the servos hold the pose the arm has now until the next
        command (the latency queue is flushed: a stop does not wait behind
        commands in flight)."""
        self._stopped = True
        self.data.ctrl[:] = self.data.qpos[: self.nu]
        self._queue = collections.deque(self.data.ctrl.copy() for _ in range(self.latency_ticks))

    def now(self) -> float:
        """The driver's clock on the stamps' time base (s since reset): with
        realtime pacing the wall time past the last tick is added, so a caller
        can tell how old a reading is; without, the sim clock itself."""
        t = self._tick * self.servo_dt
        if self.realtime and self._pacer.anchor is not None:
            t += max(0.0, time.perf_counter() - self._pacer.last_wake)
        return t

    # --------------------------------------------------------------- faults
    def inject_fault(self, kind: str, ticks: int | None = None) -> None:
        """Makes `read` fail as `kind` (one of FAULTS) for the next `ticks`
        servo ticks (None: until `clear_fault`). The simulation goes on."""
        if kind not in FAULTS:
            raise ValueError(f"fault kind {kind!r}; choose one of {FAULTS}")
        if ticks is not None and (int(ticks) != ticks or ticks < 1):
            raise ValueError(f"fault ticks={ticks!r} must be a whole number >= 1, or None (until cleared)")
        self._fault = _Fault(kind, None if ticks is None else int(ticks), self._reading)

    def clear_fault(self) -> None:
        self._fault = None

    def _count_down_fault(self) -> None:
        f = self._fault
        if f is not None and f.ticks is not None:
            f.ticks -= 1
            if f.ticks <= 0:
                self._fault = None

    # ----------------------------------------------------------- inspection
    @property
    def time(self) -> float:
        """The sim clock (s since reset)."""
        return self._tick * self.servo_dt

    @property
    def stopped(self) -> bool:
        return self._stopped

    @property
    def ctrl(self) -> np.ndarray:
        """The targets the servos track now (after latency)."""
        return self.data.ctrl.copy()

    def true_state(self) -> JointState:
        """The state without sensor noise or faults (ground truth)."""
        return JointState(self.time, self.data.qpos[: self.nu].copy(), self.data.qvel[: self.nu].copy())

    def trace(self) -> Trace:
        """Every servo tick since reset: the sensor sample (noisy, as the
        driver reported it without faults) and the target sent after it."""
        if not self._log:
            z = np.zeros((0, self.nu))
            return Trace(stamp=np.zeros(0), qpos=z, qvel=z.copy(), command=z.copy())
        stamp, qpos, qvel, cmd = zip(*self._log)
        return Trace(stamp=np.asarray(stamp), qpos=np.stack(qpos), qvel=np.stack(qvel), command=np.stack(cmd))

    def timing(self) -> dict[str, float]:
        """Realtime pacing so far: ticks, how late each tick ended past its
        deadline (p50 / p99 / max, µs) and overruns (ticks a caller missed)."""
        return self._pacer.stats()

    def _sample(self) -> JointState:
        m, q, v = self.mismatch, self.data.qpos[: self.nu], self.data.qvel[: self.nu]
        if m.qpos_noise > 0:
            q = q + m.qpos_noise * self._rng.standard_normal(self.nu)
        if m.qvel_noise > 0:
            v = v + m.qvel_noise * self._rng.standard_normal(self.nu)
        return JointState(self.time, q.copy(), v.copy())


class LogReplayer:
    """`RobotInterface` over a recorded `Trace` (a path to its .npz, or the
    Trace): `read()` returns the recorded readings in order, one a call, then
    None (lost) once the log is over; `command()` records what it is sent, so
    a replay's commands compare with the log's (`commands()` vs `log.command`)."""

    def __init__(self, source: "str | Path | Trace"):
        self.log = source if isinstance(source, Trace) else Trace.load(source)
        self.nu = self.log.qpos.shape[1]
        self._next = 0
        self._sent: list[np.ndarray] = []
        self.stopped = False

    def __len__(self) -> int:
        return len(self.log.stamp)

    @property
    def remaining(self) -> int:
        return len(self) - self._next

    def read(self) -> JointState | None:
        if self._next >= len(self):
            return None
        i, self._next = self._next, self._next + 1
        return JointState(float(self.log.stamp[i]), self.log.qpos[i].copy(), self.log.qvel[i].copy())

    def command(self, q_target: np.ndarray) -> None:
        q = np.asarray(q_target, np.float64)
        if q.shape != (self.nu,):
            raise ValueError(f"q_target must have shape ({self.nu},), got {q.shape}")
        self._sent.append(q.copy())

    def stop(self) -> None:
        self.stopped = True

    def commands(self) -> np.ndarray:
        """(N, nu): every command sent so far, in order."""
        return np.stack(self._sent) if self._sent else np.zeros((0, self.nu))
