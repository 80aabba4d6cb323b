"""The robot side's one dependency: `RobotInterface`, a protocol any driver implements.

A driver (a ROS 2 `ros2_control` hardware interface, a vendor SDK, the
simulation below) gives armjax three calls:

    state = robot.read()          # JointState: time, joint angles, velocities
    robot.command(q_target)       # joint position targets (rad), at the servo rate
    robot.stop()                  # hold where the arm is, brakes on

Everything else (observation, inference, the safety checker, shaping, fault
handling) runs in `armjax.deploy.controller.Controller` on top of it.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol, runtime_checkable

import numpy as np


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
