"""The robot side's copy of a reach task, in NumPy: observation, command, outcome.

On the robot there is no env state to step: the controller has a reading
of the arm, the scene it was given (target, obstacles, a plan) and its own
last command. `TaskModel` turns those into the observation the policy was
trained on (the env's features in the env's layout, frame history included),
turns the policy's action into joint targets as the env does (increment,
joint limits, the tracking feed-forward, the self-collision guard), and
judges the outcome with the env's geometry (success radius, settling, table,
obstacle and self clearances). A test holds it to the env's own observation
and commands; NumPy keeps it inside the cycle's budget, where a JAX call
costs ~90 us of dispatch alone.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from armjax import clearance, safety
from armjax.deploy import kernels
from armjax.envs.base import Env, State
from armjax.kinematics import NumpyChain


@dataclasses.dataclass(frozen=True)
class Measure:
    """The geometry of one configuration (or a batch, leading axes)."""

    ee: np.ndarray  # (..., 3)
    link_slot: np.ndarray | None  # (..., links, slots) clearance to each obstacle, inf for empty slots
    table: np.ndarray  # (...,) clearance to the table, inf where it is not checked
    self_pairs: np.ndarray  # (..., pairs) clearance of each link pair the ACM checks

    @property
    def world(self) -> np.ndarray:
        """`env.collision_margin`: the smaller of the table's and the obstacles' clearance."""
        if self.link_slot is None:
            return self.table
        return np.minimum(self.table, self.link_slot.min(axis=(-2, -1)))

    @property
    def own(self) -> np.ndarray:
        """`env.self_clearance`: inf without checked pairs."""
        return self.self_pairs.min(axis=-1) if self.self_pairs.shape[-1] else np.full(self.table.shape, np.inf)


class NumpyGeometry:
    """The env's clearances (`armjax.envs.reach.world.ArmWorld`) in NumPy: the end
    effector, and the link capsules' distances to the table, the obstacles
    and each other. `measure` makes one forward-kinematics pass and one
    segment-distance pass for all of them, both compiled (`armjax.clearance`)."""

    def __init__(self, env: Env):
        self.chain = NumpyChain.from_chain(env.chain)
        self.radius = self.chain.radius
        pairs = np.asarray(env.self_collision.pairs, np.intp).reshape(-1, 2)
        self.pair_i, self.pair_j = pairs[:, 0], pairs[:, 1]
        # a capsule's lowest point clears the table by min(z) - (radius + height);
        # -inf for the links it does not count (the first sits on it) gives +inf
        checked = np.asarray(env.scene.table_checked, bool) & bool(env.config.table_collision)
        self.table_offset = np.where(checked, self.radius + env.config.table_height, -np.inf)
        self._static: dict[int, tuple] = {}  # id(obstacles) -> (obstacles, segments)
        self._chain = self.chain.kernel_args
        # the compiled kernels compile at their first call: here, not inside the control loop
        self.measure(np.zeros(env.model.nq), None)

    def ee(self, qpos: np.ndarray) -> np.ndarray:
        return self.chain.ee_and_capsules(qpos)[0]

    def _segments(self, obstacles: dict | None) -> tuple:
        """What a scene's distances need besides the arm's pose, once per
        obstacle set (a scene's obstacles stay put): the obstacle segments
        (start, direction), the pairs to measure in `clearance.segment_gaps`'
        numbering (the checked link pairs, then each link with each slot) and
        the radii to subtract (-inf for an empty slot, so its clearance is +inf)."""
        held = self._static.get(id(obstacles))
        if held is not None and held[0] is obstacles:
            return held[1]
        links, first, second = len(self.radius), self.pair_i, self.pair_j
        radii = self.radius[first] + self.radius[second]
        start, direction, slot_radius = safety.parse_obstacles(obstacles)
        slots = len(slot_radius)
        if slots:
            first = np.concatenate([first, np.repeat(np.arange(links), slots)])
            second = np.concatenate([second, links + np.tile(np.arange(slots), links)])
            radii = np.concatenate([radii, np.repeat(self.radius, slots) + np.tile(slot_radius, links)])
        static = (start, direction, first.astype(np.intp), second.astype(np.intp), radii)
        if len(self._static) > 4:  # a new scene: the last one's sets are done with
            self._static.clear()
        self._static[id(obstacles)] = (obstacles, static)
        return static

    def measure(self, qpos: np.ndarray, obstacles: dict | None) -> Measure:
        q = np.asarray(qpos, np.float64)
        lead, links = q.shape[:-1], len(self.radius)
        start, direction, first, second, radii = self._segments(obstacles)
        # one compiled call: in the robot's cycle each NumPy call costs microseconds
        ee, table, gap = clearance.measure(np.ascontiguousarray(q.reshape(-1, q.shape[-1])), self._chain, links,
                                           start, direction, first, second, radii, self.table_offset)
        self_pairs = len(self.pair_i)
        link_slot = None if obstacles is None else gap[:, self_pairs:].reshape(lead + (links, -1))
        own = gap[:, :self_pairs].reshape(lead + (-1,))
        return Measure(ee.reshape(lead + (3,)), link_slot, table.reshape(lead), own)


@dataclasses.dataclass(frozen=True)
class Scene:
    """One episode as the robot side is given it."""

    start: np.ndarray  # (nq,) the arm's start pose
    target: np.ndarray  # (3,) the Cartesian target, m
    obstacles: dict[str, np.ndarray] | None = None  # as the env's info["obstacles"]
    goal_qpos: np.ndarray | None = None  # the planner's goal, where known
    index: int = 0  # its place in a scene set: the planner draws its IK seeds by it, as for the whole set


def scenes_from_states(states: State) -> list[Scene]:
    """The episodes of a batch of first states (`armjax.scenes.scene_set`), as `Scene`s."""
    host = {"start": np.asarray(states.physics.qpos), "target": np.asarray(states.info["target"]),
            "goal": np.asarray(states.info["goal_qpos"])}
    obstacles = states.info.get("obstacles")
    obstacles = None if obstacles is None else {k: np.asarray(v) for k, v in obstacles.items()}
    return [Scene(host["start"][i], host["target"][i],
                  None if obstacles is None else {k: v[i] for k, v in obstacles.items()}, host["goal"][i], i)
            for i in range(len(host["start"]))]


Planner = Callable[[Scene], "np.ndarray | None"]  # a scene -> its joint targets per policy step, or None


class TaskModel:
    """`armjax.deploy.controller.Task` for the reach tasks (`ArmReach`), tracking included.

    `planner`: for a tracking policy, the plan of each scene (IK → OMPL →
    TOPP-RA), made in `start` before the arm moves.
    """

    def __init__(self, env: Env, planner: Planner | None = None):
        c = self.config = env.config
        self.episode_length, self.ctrl_dt = c.episode_length, c.ctrl_dt
        self.success, self.guard = c.success, c.self_collision.guard
        self.history = c.robust.history
        # the optional features, read once (observe runs every policy step)
        self._obstacle_obs, self._link_obs = c.obstacles.enabled, c.obstacles.link_clearance_obs
        self._self_obs = c.self_collision.clearance_obs
        self.geometry = NumpyGeometry(env)
        self.lo, self.hi = np.asarray(env.joint_low, np.float64), np.asarray(env.joint_high, np.float64)
        self.mid, self.half = (self.hi + self.lo) / 2, (self.hi - self.lo) / 2
        self.step_size = np.asarray(env.step_size, np.float64)
        self.radius = float(env.workspace_radius)
        self.home = np.asarray(env.scene.home, np.float64)[: len(self.lo)]
        self.layout = env.observation_layout
        self.frame_size = max(s.stop for s in self.layout.values())
        self._frames = np.zeros((self.history, self.frame_size), np.float32)  # newest first
        self.tracking = getattr(env, "bank", None) is not None  # a task that follows a plan (`ArmTrack`)
        self.track = c.track if self.tracking else None
        if self.tracking and planner is None:
            raise ValueError("a tracking policy needs a planner: its observation holds the plan")
        self.planner = planner
        self.reach = _reach(env, self.geometry, self.lo, self.hi)
        self._scene: Scene | None = None
        self._measured: tuple[bytes, Measure] | None = None
        self._kernel_constants(env)

    def _kernel_constants(self, env: Env) -> None:
        """What `kernels.observe` takes besides the reading, laid out once; compiled here, not in the loop."""
        c, at = self.config, dict(self.layout)
        # the optional features this task leaves out are absent for the kernel
        for name, on in (("to_target_fine", c.target_fine_scale > 0), ("obstacle_position", self._obstacle_obs),
                         ("link_clearance", self._obstacle_obs and self._link_obs),
                         ("self_clearance", self._self_obs), ("plan", self.tracking)):
            if not on:
                at.pop(name, None)
        self._at = kernels.frame_offsets(at)
        self._mid_half = np.stack([self.mid, self.half])
        self._turns = np.asarray(env.turns, np.int64)
        self._scalars = np.asarray([self.radius, c.velocity_obs_scale, c.target_fine_scale, c.clearance_obs_scale],
                                   np.float64)
        self._lookahead = np.asarray(self.track.lookahead if self.tracking else (), np.int64)
        nu = len(self.lo)
        # link_slot, centres, used, plan where the task has none
        self._empty = (np.zeros((0, 0)), np.zeros((0, 3)), np.zeros((0, 1)), np.zeros((1, nu)))
        zero = np.zeros(nu)
        base = self._at.copy()
        base[kernels.FEATURES.index("obstacle_position"):] = -1  # the features that read the scene's arrays
        kernels.observe(self._frames[0], np.zeros(self.frame_size), base,
                        zero, zero, zero, np.zeros(3), np.zeros(3), self._mid_half, np.zeros(0, np.int64),
                        self._scalars, *self._empty[:3], np.zeros(0), self._empty[3], self._lookahead, self.step_size,
                        zero, 0)
        g = self.geometry
        # the guard's self clearance: the chain, the checked pairs and their summed radii
        self._own_pairs = (g.chain.kernel_args, g.pair_i.astype(np.intp), g.pair_j.astype(np.intp),
                           g.radius[g.pair_i] + g.radius[g.pair_j])
        kernels.command(zero, zero, self.step_size, self.lo, self.hi, 1.0, zero, False, 0.0, *self._own_pairs)

    # ---------------------------------------------------------------- scene
    @property
    def obstacles(self) -> dict | None:
        return None if self._scene is None else self._scene.obstacles

    def start(self, scene: Scene) -> str | None:
        """Takes `scene`; returns why it is refused, or None. A target beyond
        the arm's reach is refused before anything moves, as is a scene whose
        plan fails (for a tracking policy)."""
        far = np.linalg.norm(np.asarray(scene.target) - self.reach[0])
        if far > self.reach[1]:
            return f"target {np.round(scene.target, 3).tolist()} is {far:.3f} m from the base, beyond the " \
                   f"arm's reach of {self.reach[1]:.3f} m"
        self._scene, self._plan = scene, None
        self._target = np.ascontiguousarray(scene.target, np.float64)  # float64: see `_scene_frame`
        if self.tracking:
            plan = self.planner(scene)
            if plan is None:
                return "plan failed: no collision-free path to the target"
            self._plan = np.ascontiguousarray(plan, np.float64)
        self._prev_ee = self.geometry.ee(np.asarray(scene.start, np.float64))
        self._settled = 0
        self._fresh = True  # the next frame starts the history
        self._measured = None
        self._static = self._scene_frame(scene)
        return None

    # ---------------------------------------------------------- observation
    def _scene_frame(self, scene: Scene) -> np.ndarray:
        """A frame holding the features that stay put for an episode (the
        target, the obstacles' sizes and which slots are used); 0 elsewhere."""
        frame, at, r = np.zeros(self.frame_size), self.layout, self.radius
        frame[at["target"]] = scene.target / r
        if scene.obstacles is not None:
            active = np.asarray(scene.obstacles["active"], bool)
            frame[at["obstacle_half_axis"]] = np.where(active[:, None], scene.obstacles["half_axis"], 0.0).ravel() / r
            frame[at["obstacle_radius"]] = np.where(active, scene.obstacles["radius"], 0.0) / r
            frame[at["obstacle_active"]] = active
            # the obstacle positions relative to the end effector: centre - ee where a slot is used, else 0
            # float64 (a float32 scene's values exactly): the compiled observation takes one layout of arrays,
            # and a new one would compile inside the control loop
            self._centres = np.ascontiguousarray(np.where(active[:, None], scene.obstacles["center"], 0.0), np.float64)
            self._used = active[:, None].astype(np.float64)
        return frame

    def observe(self, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray, prev_action: np.ndarray,
                step: int) -> np.ndarray:
        """The policy's observation, as `ArmReach` builds it (newest frame first): one compiled call
        (`armjax.deploy.kernels.observe`) on the geometry the outcome check measured."""
        q = np.asarray(qpos, np.float64)
        m = self._measure(q)
        empty, frames = self._empty, self._frames
        link_slot = m.link_slot if self._obstacle_obs else empty[0]
        centres, used = (self._centres, self._used) if self._obstacle_obs else (empty[1], empty[2])
        if self.history > 1:
            frames[1:] = frames[:-1]  # the oldest frame out
        kernels.observe(frames[0], self._static, self._at, q, np.asarray(qvel, np.float64),
                        np.asarray(prev_action, np.float64), m.ee, self._target, self._mid_half, self._turns,
                        self._scalars, link_slot, centres, used, m.self_pairs,
                        self._plan if self.tracking else empty[3], self._lookahead, self.step_size,
                        np.asarray(ctrl, np.float64), step)
        if self.history == 1:
            return frames[0].copy()
        if self._fresh:  # the env starts an episode's history with copies of its first frame
            self._fresh = False
            frames[1:] = frames[0]
        return frames.ravel().copy()

    def _measure(self, qpos: np.ndarray) -> Measure:
        """The geometry at `qpos`, once per reading: the outcome check and the observation share it."""
        key = qpos.tobytes()  # the same bytes, the same geometry (a cheaper test than np.array_equal)
        if self._measured is None or self._measured[0] != key:
            self._measured = (key, self.geometry.measure(qpos, self._scene.obstacles))
        return self._measured[1]

    def _reference(self, step: int) -> np.ndarray:
        return self._plan[min(step, len(self._plan) - 1)]

    # -------------------------------------------------------------- command
    def command(self, ctrl: np.ndarray, action: np.ndarray, step: int) -> np.ndarray:
        """The joint targets `action` leads to from targets `ctrl`, as the env's step makes them."""
        t, ctrl = self.track, np.asarray(ctrl, np.float64)
        feedforward = self.tracking and t.feedforward
        share, reference = 1.0, ctrl
        if feedforward:
            share = t.residual if t.fade is None else \
                t.residual * min(max((len(self._plan) - 1 + t.fade - step) / t.fade, 0.0), 1.0)
            reference = self._reference(step + 1)
        # with the env's guard: held where the new targets bring two links within
        # the margin and closer than the current targets have them
        new, held = kernels.command(ctrl, np.asarray(action, np.float64), self.step_size, self.lo, self.hi, share,
                                    reference, feedforward, self.guard, *self._own_pairs)
        return ctrl if held else new

    # -------------------------------------------------------------- outcome
    def judge(self, qpos: np.ndarray, step: int) -> tuple[float, float, float, bool]:
        """(distance to the target, world margin, self margin, success) at a policy step, as the env ends episodes."""
        s = self.success
        m = self._measure(np.asarray(qpos, np.float64))
        ee = m.ee
        dist = float(np.linalg.norm(self._target - ee))
        world, own = float(m.world), float(m.own)
        speed = float(np.linalg.norm(ee - self._prev_ee)) / self.ctrl_dt
        self._prev_ee = ee
        reached = dist < s.radius and world >= 0 and own >= 0
        if step == 0:
            return dist, world, own, False
        if s.mode == "touch":
            return dist, world, own, reached
        self._settled = self._settled + 1 if reached and speed <= s.settle_speed else 0
        return dist, world, own, self._settled >= s.settle_steps


def _reach(env: Env, geometry: NumpyGeometry, lo: np.ndarray, hi: np.ndarray,
           samples: int = 4096) -> tuple[np.ndarray, float]:
    """(the first joint's position, the farthest the end effector gets from it
    over random configurations, plus 5 %): a target beyond that cannot be reached."""
    q = np.random.default_rng(0).uniform(lo, hi, (samples, len(lo)))
    first = min(b for b, j in enumerate(env.chain.body_qadr) if j >= 0)
    base = np.asarray(env.chain.body_poses(np.zeros(env.model.nq, np.float32))[0][first], np.float64)
    return base, 1.05 * float(np.linalg.norm(geometry.ee(q) - base, axis=-1).max())
