"""The robot-side loop: read → observe → infer → check → shape → command.

Two rates: once per policy period (50 Hz) the controller reads the arm,
builds the observation, runs the exported policy, passes its joint targets
through the safety checker and hands them to the shaper; at every servo tick
in between (500 Hz) it reads the arm again and commands the shaper's next
setpoint. Each cycle has a deadline (its servo tick); the time of every stage
is recorded, so `latency()` gives the table a robot engineer asks for first.

Faults are handled where they show, each logged with its time:

* an inference slower than its budget: its result is dropped and the last
  safe target held;
* the checker holding the arm (a command cut to no motion at all): the
  task's command for a zero action instead where it moves (a tracking
  policy's plan, the preset safe trajectory), checked again;
* a non-finite command, or the checker holding the arm `trips_to_stop`
  policy steps in a row: stop, then retreat to home along a path the
  planner checks;
* a lost reading (`read` returns None or raises) or a stale one (its stamp
  does not advance for `stale_ticks` servo ticks): stop;
* a target out of reach, or a plan that fails: refused before the arm moves.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import os
import time
from typing import Any, Callable, Protocol

import numpy as np

from armjax.deploy.robot import JointState, RobotInterface

POLICY_STAGES = ("read", "observe", "infer", "check", "shape", "command")
SERVO_STAGES = ("read", "shape", "command")
# how an episode ended (the first four as the env counts them)
OUTCOMES = ("success", "collision", "timeout", "refused", "plan_failed", "stopped", "retreated")


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    servo_dt: float = 0.002  # s: the servo rate, 500 Hz
    realtime: bool = True  # pace every tick to the wall clock (False: as fast as it runs, for evaluations)
    inference_budget: float = 0.001  # s: an inference slower than this is an overrun
    stale_ticks: int = 5  # servo ticks without a new reading before it counts as stale
    # policy steps in a row with the checker holding the arm before a stop: a
    # command it only shortens or clamps (near an obstacle, at a joint's end)
    # still moves the arm, one it cuts to nothing leaves it stuck; a policy
    # held beside an obstacle for a few steps often finds its way round
    # (0.1 s stopped 1.3 % of the stack's held-out scenes that it solves
    # when it goes on), so a stop waits for half a second stuck
    trips_to_stop: int = 25
    # wait for the next tick by spinning (True) or by sleeping most of the
    # way: a thread that sleeps between ticks wakes to cold caches and a
    # descheduled core, and every stage then runs several times slower
    spin: bool = True
    # no garbage collection inside an episode (collected between episodes): a
    # full collection stalls the loop for milliseconds
    gc_pause: bool = True
    # SCHED_FIFO priority (1-99) of the controller's thread while an episode
    # runs, None: the default scheduler. On a host of few cores every other
    # thread that wakes takes a core from one of the two spinning loops (the
    # controller's, the robot's); at a real-time priority it is never the
    # controller's. Needs CAP_SYS_NICE; the spinning loop then owns its core,
    # so leave the others to the rest of the host (no more spinning loops at
    # such a priority than cores less one)
    rt_priority: int | None = None
    # paced (realtime) only: in the wait before each policy cycle, run the
    # policy and the checker once on the last cycle's inputs, so the cycle
    # finds them in the caches (`Controller._warm`)
    warm: bool = True

    def __post_init__(self) -> None:
        for name in ("servo_dt", "inference_budget"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}={getattr(self, name)}: must be > 0")
        for name in ("stale_ticks", "trips_to_stop"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)}: must be >= 1")
        if self.rt_priority is not None and not 1 <= self.rt_priority <= 99:
            raise ValueError(f"rt_priority={self.rt_priority}: a SCHED_FIFO priority is 1-99 (None: the default)")


class Policy(Protocol):
    def __call__(self, obs: np.ndarray) -> np.ndarray: ...


class Checker(Protocol):
    def check(self, qpos: np.ndarray, qvel: np.ndarray, prev_target: np.ndarray, target: np.ndarray,
              obstacles: dict | None) -> tuple[np.ndarray, Any]: ...


class Shaper(Protocol):
    def reset(self, q: np.ndarray) -> None: ...

    def set_target(self, q: np.ndarray) -> None: ...

    def next(self) -> np.ndarray: ...


@dataclasses.dataclass(frozen=True)
class Event:
    t: float  # s since the episode started
    kind: str  # overrun, nonfinite, checker_trips, lost, stale, refused, plan_failed, retreat, plan_fallback,
    # safety:<rule>
    detail: str = ""


@dataclasses.dataclass
class Episode:
    outcome: str
    steps: int
    final_distance: float
    min_world_margin: float
    min_self_margin: float
    events: list[Event]
    longest_hold: int = 0  # the most policy steps in a row the checker held the arm


def _realtime(priority: int | None) -> tuple[int, os.sched_param] | None:
    """Puts this thread at SCHED_FIFO `priority`; the (policy, param) to restore, None where unchanged."""
    if priority is None:
        return None
    before = (os.sched_getscheduler(0), os.sched_getparam(0))
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # PermissionError without CAP_SYS_NICE
    return before


def _finite(x: np.ndarray) -> bool:
    """Every value finite: a finite sum says so in one call (only a sum that overflows needs the element-wise test)."""
    return math.isfinite(x.sum()) or bool(np.isfinite(x).all())


class _Fault(Exception):
    """A fault that ends the episode: `kind` is its event, `retreat` whether to go home."""

    def __init__(self, kind: str, detail: str, retreat: bool):
        super().__init__(detail)
        self.kind, self.detail, self.retreat = kind, detail, retreat


class Timing:
    """Per-stage durations (s) of policy cycles and servo ticks, and deadline misses."""

    def __init__(self) -> None:
        self.policy: dict[str, list[float]] = {s: [] for s in POLICY_STAGES + ("cycle",)}
        self.servo: dict[str, list[float]] = {s: [] for s in SERVO_STAGES + ("cycle",)}
        self.misses = {"policy": 0, "servo": 0}
        self.cycles = {"policy": 0, "servo": 0}

    def table(self) -> list[dict[str, Any]]:
        """Rows of (loop, stage, n, p50, p99, max) in microseconds."""
        rows = []
        for loop, stages in (("policy", self.policy), ("servo", self.servo)):
            for stage, values in stages.items():
                if values:
                    us = 1e6 * np.asarray(values)
                    rows.append({"loop": loop, "stage": stage, "n": len(us), "p50_us": float(np.median(us)),
                                 "p99_us": float(np.percentile(us, 99)), "max_us": float(us.max())})
        return rows


@dataclasses.dataclass
class _Cycle:
    """What one policy step leaves for the next."""

    target: np.ndarray  # the last safe joint targets
    action: np.ndarray  # the action the observation reports as previous
    stamp: float
    unchanged: int = 0  # servo ticks since the reading last advanced
    trips: int = 0  # policy steps in a row with the checker holding the arm
    longest_hold: int = 0  # the longest such run so far


class Task(Protocol):
    """The robot side's view of one task (`armjax.deploy.observe.TaskModel`)."""

    episode_length: int
    ctrl_dt: float
    home: np.ndarray

    def start(self, scene: Any) -> str | None: ...  # None, or why the scene is refused

    @property
    def obstacles(self) -> dict | None: ...

    def observe(self, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray, prev_action: np.ndarray,
                step: int) -> np.ndarray: ...

    def command(self, ctrl: np.ndarray, action: np.ndarray, step: int) -> np.ndarray: ...

    def judge(self, qpos: np.ndarray, step: int) -> tuple[float, float, float, bool]: ...


Retreat = Callable[[np.ndarray, dict | None], "np.ndarray | None"]  # (q, obstacles) -> (T, nu) path home or None


class Controller:
    """Runs one policy on one robot behind the checker and the shaper.

    `retreat(q, obstacles)`: a planner-checked path of joint targets (one per
    policy step) from `q` to home, or None when none is found; without it a
    stop stays a stop.
    """

    def __init__(self, robot: RobotInterface, task: Task, policy: Policy, checker: Checker, shaper: Shaper,
                 config: ControllerConfig = ControllerConfig(), retreat: Retreat | None = None,
                 log: Callable[[dict], None] | None = None):
        ticks = task.ctrl_dt / config.servo_dt
        if abs(ticks - round(ticks)) > 1e-6 or round(ticks) < 1:
            raise ValueError(f"servo_dt={config.servo_dt}: the policy period {task.ctrl_dt} s must be a whole "
                             "number of servo periods")
        self.robot, self.task, self.policy, self.checker, self.shaper = robot, task, policy, checker, shaper
        self.config, self.retreat, self.log = config, retreat, log
        self.ticks = int(round(ticks))
        self.timing = Timing()
        self._next = 0.0  # the wall-clock time of the next servo tick
        self._warm_args: tuple | None = None  # the last policy cycle's (obs, qpos, qvel, prev target, target)
        self._t0 = 0.0

    # ------------------------------------------------------------- episodes
    def run(self, scene: Any) -> Episode:
        """One episode from where the arm stands: refused, or played to its end."""
        scheduler = _realtime(self.config.rt_priority)  # first: where it is refused nothing else has changed
        paused = self.config.gc_pause and gc.isenabled()
        if paused:
            gc.disable()
        try:
            return self._run(scene)
        finally:
            if scheduler is not None:
                os.sched_setscheduler(0, *scheduler)
            if paused:
                gc.enable()

    def _run(self, scene: Any) -> Episode:
        self._t0 = time.perf_counter()
        self._warm_args = None
        events: list[Event] = []
        refusal = self.task.start(scene)  # planning, where the task plans, happens here: before the arm moves
        if refusal is not None:
            kind = "plan_failed" if refusal.startswith("plan") else "refused"
            return Episode(kind, 0, float("nan"), float("nan"), float("nan"), [Event(self._since(), kind, refusal)])
        self._next = time.perf_counter()
        cycle = _Cycle(target=np.zeros(len(self.task.home)), action=np.zeros(len(self.task.home)), stamp=-np.inf)
        margins = [np.inf, np.inf]
        try:
            reading = self._read(cycle)
            cycle.target = np.array(reading.qpos, np.float64)
            self.shaper.reset(cycle.target)
            for step in range(self.task.episode_length + 1):
                start = time.perf_counter()
                if step > 0:
                    reading = self._read(cycle)
                read = time.perf_counter()
                # the observation first: it measures the geometry at the reading
                # (timed, as on a robot), which the outcome check then reads
                obs = self.task.observe(reading.qpos, reading.qvel, cycle.target, cycle.action, step)
                observed = time.perf_counter()
                dist, world, own, success = self.task.judge(reading.qpos, step)
                margins = [min(margins[0], world), min(margins[1], own)]
                if world < 0 or own < 0 or success or step == self.task.episode_length:
                    outcome = "collision" if world < 0 or own < 0 else "success" if success else "timeout"
                    if outcome == "collision":
                        self.robot.stop()
                    return Episode(outcome, step, dist, *margins, events, cycle.longest_hold)
                self._policy_cycle(reading, obs, cycle, step, events, (start, read, observed))
                for tick in range(self.ticks - 1):
                    self._servo_tick(cycle, warm=tick == self.ticks - 2)
        except _Fault as fault:
            return self._fault(fault, cycle, events, margins)
        raise AssertionError("unreachable")

    def _fault(self, fault: _Fault, cycle: _Cycle, events: list[Event], margins: list[float]) -> Episode:
        events.append(Event(self._since(), fault.kind, fault.detail))
        self.robot.stop()
        outcome = "stopped"
        if fault.retreat and self.retreat is not None:
            outcome = self._go_home(cycle, events)
        dist = float("nan")
        return Episode(outcome, -1, dist, *margins, events, cycle.longest_hold)

    def _go_home(self, cycle: _Cycle, events: list[Event]) -> str:
        """Follows the planner's path home; a fault on the way stops the arm there."""
        try:
            reading = self._read(cycle)
            path = self.retreat(np.asarray(reading.qpos), self.task.obstacles)
            if path is None:
                events.append(Event(self._since(), "retreat", "no clear path home: holding"))
                return "stopped"
            events.append(Event(self._since(), "retreat", f"{len(path)} steps home"))
            self._next = time.perf_counter()  # the arm held still while the planner ran: a fresh schedule
            for target in path:
                self.shaper.set_target(np.asarray(target))
                for _ in range(self.ticks):
                    self._servo_tick(cycle)
            return "retreated"
        except _Fault as fault:
            events.append(Event(self._since(), fault.kind, fault.detail))
            self.robot.stop()
            return "stopped"

    # --------------------------------------------------------------- cycles
    def _policy_cycle(self, reading: JointState, obs: np.ndarray, cycle: _Cycle, step: int, events: list[Event],
                      marks: tuple[float, float, float]) -> None:
        """infer → check → shape → command, on the period's first reading and its observation;
        `marks`: when the cycle started, the reading came and the observation was made."""
        now = time.perf_counter
        start, read, observed = marks
        t_obs = now()  # the outcome check since the observation is the evaluation's, not the robot's
        prev = cycle.target
        action = self.policy(obs)
        t_inf = now()
        if t_inf - t_obs > self.config.inference_budget:
            events.append(Event(self._since(), "overrun", f"inference {1e6 * (t_inf - t_obs):.0f} us: held"))
            cycle.action = np.zeros_like(cycle.action)
        elif not _finite(action):
            raise _Fault("nonfinite", f"policy step {step}: non-finite action", retreat=True)
        else:
            self._checked(reading, cycle, self.task.command(cycle.target, action, step), step, events)
            cycle.action = np.asarray(action, np.float64)
        t_check = now()
        self.shaper.set_target(cycle.target)
        setpoint = self.shaper.next()
        t_shape = now()
        self.robot.command(setpoint)
        t_cmd = now()
        stages = self.timing.policy
        for name, a, b in (("read", start, read), ("observe", read, observed), ("infer", t_obs, t_inf),
                           ("check", t_inf, t_check), ("shape", t_check, t_shape), ("command", t_shape, t_cmd)):
            stages[name].append(b - a)
        stages["cycle"].append((observed - start) + (t_cmd - t_obs))
        self._warm_args = None
        if self.config.warm and (t_inf - t_obs) + (t_check - t_inf) < self.config.servo_dt / 4:
            qpos, qvel = self._commanded_state(reading)
            self._warm_args = (obs, qpos, qvel, prev, cycle.target)
        if self.log is not None:
            self.log({"t": self._since(), "step": step, "qpos": reading.qpos.tolist(), "qvel": reading.qvel.tolist(),
                      "action": cycle.action.tolist(), "target": cycle.target.tolist(), "setpoint": setpoint.tolist()})
        self._pace("policy")

    def _checked(self, reading: JointState, cycle: _Cycle, target: np.ndarray, step: int,
                 events: list[Event]) -> None:
        """The checker on `target`; its safe targets become the cycle's, and N holds in a row a fault.

        Where it holds the arm, the task's own command for a zero action is
        tried instead: for a tracking policy the plan's next target, a path
        planned clear of the obstacles (the preset safe trajectory); for a
        reach policy the current targets, which leave it held."""
        qpos, qvel = self._commanded_state(reading)
        safe, verdict = self.checker.check(qpos, qvel, cycle.target, target, self.task.obstacles)
        fired = verdict.names() if verdict.fired else ()
        if fired:
            events.append(Event(self._since(), f"safety:{fired[0]}", ",".join(fired)))
        held = bool(fired) and np.array_equal(safe, cycle.target) and not np.array_equal(target, cycle.target)
        if held:
            planned = self.task.command(cycle.target, np.zeros_like(cycle.action), step)
            if not np.array_equal(planned, cycle.target):
                along, _ = self.checker.check(qpos, qvel, cycle.target, planned, self.task.obstacles)
                if not np.array_equal(along, cycle.target):
                    safe, held = along, False
                    events.append(Event(self._since(), "plan_fallback", "held: the plan's next target instead"))
        cycle.trips = cycle.trips + 1 if held else 0
        cycle.longest_hold = max(cycle.longest_hold, cycle.trips)
        if cycle.trips >= self.config.trips_to_stop:
            raise _Fault("checker_trips", f"the checker held the arm {cycle.trips} policy steps in a row", retreat=True)
        cycle.target = np.asarray(safe, np.float64)

    def _commanded_state(self, reading: JointState) -> tuple[np.ndarray, np.ndarray]:
        """Where the arm is being driven: a shaper with a state of its own (Ruckig)
        leads the servo along a trajectory within the arm's limits, and the
        checker judges the next target from there; else the reading."""
        state = getattr(self.shaper, "state", None)
        if state is None:
            return reading.qpos, reading.qvel
        return state[0], state[1]

    def _servo_tick(self, cycle: _Cycle, warm: bool = False) -> None:
        now = time.perf_counter
        t0 = now()
        self._read(cycle)
        t1 = now()
        setpoint = self.shaper.next()
        t2 = now()
        self.robot.command(setpoint)
        t3 = now()
        stages = self.timing.servo
        for name, a, b in (("read", t0, t1), ("shape", t1, t2), ("command", t2, t3), ("cycle", t0, t3)):
            stages[name].append(b - a)
        self._pace("servo", warm)

    def _read(self, cycle: _Cycle) -> JointState:
        """The arm's state; a lost or stale reading is a fault (stop, no retreat: the arm's state is unknown)."""
        try:
            reading = self.robot.read()
        except Exception as err:  # a driver's error of any kind means the same: no state
            raise _Fault("lost", f"read() raised {type(err).__name__}: {err}", retreat=False) from err
        if reading is None or not (_finite(reading.qpos) and _finite(reading.qvel)):
            raise _Fault("lost", "no reading" if reading is None else "non-finite reading", retreat=False)
        if reading.stamp <= cycle.stamp:
            cycle.unchanged += 1
            if cycle.unchanged >= self.config.stale_ticks:
                raise _Fault("stale", f"no new reading for {cycle.unchanged} servo ticks "
                                      f"(stamp {reading.stamp:.4f} s)", retreat=False)
        else:
            cycle.unchanged, cycle.stamp = 0, reading.stamp
        return reading

    def _pace(self, loop: str, warm: bool = False) -> None:
        """Waits for the next servo tick; a cycle that ends after it missed its deadline.
        `warm`: the next tick is a policy cycle's, whose stages are run once on the
        last cycle's inputs first, where the wait leaves time for them."""
        self.timing.cycles[loop] += 1
        if not self.config.realtime:
            return
        self._next += self.config.servo_dt
        if warm and self._warm_args is not None and self._next - time.perf_counter() > self.config.servo_dt / 2:
            self._warm()  # (`_warm_args` only where the last cycle's policy and checker took < a quarter tick)
        remaining = self._next - time.perf_counter()
        if remaining < 0:
            self.timing.misses[loop] += 1
            self._next = time.perf_counter()  # a late tick starts the schedule again, it does not rush to catch up
            return
        if not self.config.spin and remaining > 3e-4:  # sleep most of the way: sleep alone wakes ~0.1 ms late
            time.sleep(remaining - 3e-4)
        while time.perf_counter() < self._next:
            pass

    def _warm(self) -> None:
        """The policy and the checker once on the last cycle's inputs, results
        dropped: between policy cycles the servo ticks and the host's other
        work evict their code and constants from the caches, and the next
        cycle would fetch them again from memory (on a shared 2-core VM that
        made inference in the loop ~10x its cost in a tight loop). Both are
        pure: nothing they return or keep changes."""
        obs, qpos, qvel, prev, target = self._warm_args
        self.policy(obs)
        self.checker.check(qpos, qvel, prev, target, self.task.obstacles)

    def _since(self) -> float:
        return time.perf_counter() - self._t0
