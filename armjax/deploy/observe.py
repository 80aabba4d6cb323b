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
        pts = self.chain.points_world(q.reshape(-1, q.shape[-1]))
        start, direction, first, second, radii = self._segments(obstacles)
        gap = clearance.segment_gaps(pts, links, start, direction, first, second, radii).reshape(lead + (-1,))
        pts = pts.reshape(lead + pts.shape[1:])
        self_pairs = len(self.pair_i)
        link_slot = None if obstacles is None else gap[..., self_pairs:].reshape(lead + (links, -1))
        table = (np.minimum(pts[..., :links, 2], pts[..., links:2 * links, 2]) - self.table_offset).min(axis=-1)
        return Measure(pts[..., -1, :], link_slot, table, gap[..., :self_pairs])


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
        self._frame = np.zeros(self.frame_size)
        self.tracking = getattr(env, "bank", None) is not None  # a task that follows a plan (`ArmTrack`)
        self.track = c.track if self.tracking else None
        if self.tracking and planner is None:
            raise ValueError("a tracking policy needs a planner: its observation holds the plan")
        self.planner = planner
        self.reach = _reach(env, self.geometry, self.lo, self.hi)
        self._scene: Scene | None = None
        self._measured: tuple[np.ndarray, Measure] | None = None
        self._own_cache: dict[bytes, float] = {}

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
        if self.tracking:
            plan = self.planner(scene)
            if plan is None:
                return "plan failed: no collision-free path to the target"
            self._plan = np.asarray(plan, np.float64)
        self._prev_ee = self.geometry.ee(np.asarray(scene.start, np.float64))
        self._settled = 0
        self._history: list[np.ndarray] = []
        self._measured, self._own_cache = None, {}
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
            self._centres = np.where(active[:, None], scene.obstacles["center"], 0.0)
            self._used = active[:, None].astype(np.float64)
        return frame

    def observe(self, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray, prev_action: np.ndarray,
                step: int) -> np.ndarray:
        """The policy's observation, as `ArmReach` builds it (newest frame first)."""
        c, r, at, frame = self.config, self.radius, self.layout, self._frame
        q = np.asarray(qpos, np.float64)
        m = self._measure(q)
        to_target = self._scene.target - m.ee
        np.copyto(frame, self._static)
        frame[at["qpos"]] = (q[: len(self.lo)] - self.mid) / self.half
        frame[at["qvel"]] = np.tanh(np.asarray(qvel) / c.velocity_obs_scale)
        frame[at["ee"]] = m.ee / r
        frame[at["to_target"]] = to_target / r
        frame[at["distance"]] = np.sqrt(to_target @ to_target) / r
        frame[at["prev_action"]] = prev_action
        if c.target_fine_scale > 0:
            frame[at["to_target_fine"]] = np.tanh(to_target / c.target_fine_scale)
        if self._obstacle_obs:
            self._obstacle_features(frame, m)
        if self._self_obs:
            frame[at["self_clearance"]] = np.clip(m.self_pairs, 0.0, c.clearance_obs_scale) / c.clearance_obs_scale
        if self.tracking:
            self._plan_features(frame, np.asarray(ctrl, np.float64), step)
        out = frame.astype(np.float32)
        if self.history == 1:
            return out
        # the env starts an episode's history with copies of its first frame
        self._history = ([out] + self._history)[: self.history] if self._history else [out] * self.history
        return np.concatenate(self._history)

    def _measure(self, qpos: np.ndarray) -> Measure:
        """The geometry at `qpos`, once per reading: the outcome check and the observation share it."""
        if self._measured is None or not np.array_equal(self._measured[0], qpos):
            self._measured = (np.array(qpos), self.geometry.measure(qpos, self._scene.obstacles))
        return self._measured[1]

    def _obstacle_features(self, frame: np.ndarray, m: Measure) -> None:
        at, r, scale = self.layout, self.radius, self.config.clearance_obs_scale
        per_slot = m.link_slot.min(axis=0)
        nearest = int(np.argmin(per_slot))
        rel = self._centres - m.ee * self._used
        frame[at["obstacle_position"]] = rel.ravel() / r
        frame[at["nearest_obstacle"]] = rel[nearest] / r
        frame[at["clearance"]] = min(max(per_slot[nearest], 0.0), scale) / scale
        if self._link_obs:
            frame[at["link_clearance"]] = np.clip(m.link_slot.min(axis=1), 0.0, scale) / scale

    def _reference(self, step: int) -> np.ndarray:
        return self._plan[min(step, len(self._plan) - 1)]

    def _plan_features(self, frame: np.ndarray, ctrl: np.ndarray, step: int) -> None:
        """`armjax.envs.track.bank.features` for this scene's plan."""
        plan = frame[self.layout["plan"]].reshape(len(self.track.lookahead), -1)
        for row, k in zip(plan, self.track.lookahead):
            row[:] = np.clip((self._reference(step + k) - ctrl) / (k * self.step_size), -2.0, 2.0)
        length = len(self._plan)
        frame[self.layout["plan_left"]] = 1.0 - min(step, length) / max(length, 1)

    # -------------------------------------------------------------- command
    def command(self, ctrl: np.ndarray, action: np.ndarray, step: int) -> np.ndarray:
        """The joint targets `action` leads to from targets `ctrl`, as the env's step makes them."""
        t = self.track
        applied = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        if self.tracking and t.feedforward:
            length = len(self._plan)
            share = t.residual if t.fade is None else \
                t.residual * np.clip((length - 1 + t.fade - step) / t.fade, 0.0, 1.0)
            feedforward = np.clip((self._reference(step + 1) - ctrl) / self.step_size, -1.0, 1.0)
            applied = np.clip(share * applied + feedforward, -1.0, 1.0)
        new = np.clip(ctrl + applied * self.step_size, self.lo, self.hi)
        if self.guard is not None:
            # the env's guard: hold where the new targets bring two links within
            # the margin and closer than the current targets have them
            now, then = self._own(ctrl), self._own(new)
            if not (then >= self.guard or then >= now):
                return np.asarray(ctrl, np.float64)
        return new

    def _own(self, q: np.ndarray) -> float:
        """The self clearance of joint targets; the last step's new targets are this step's current ones."""
        key = q.tobytes()
        if key not in self._own_cache:
            self._own_cache = {k: v for k, v in list(self._own_cache.items())[-1:]}
            self._own_cache[key] = float(self.geometry.measure(q, None).own)
        return self._own_cache[key]

    # -------------------------------------------------------------- outcome
    def judge(self, qpos: np.ndarray, step: int) -> tuple[float, float, float, bool]:
        """(distance to the target, world margin, self margin, success) at a policy step, as the env ends episodes."""
        s = self.success
        m = self._measure(np.asarray(qpos, np.float64))
        ee = m.ee
        dist = float(np.linalg.norm(self._scene.target - ee))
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
