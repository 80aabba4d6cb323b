"""Reaching a random target, with and without obstacles.

One file per task family, in the style of MuJoCo Playground: a config
dataclass with defaults, reward terms as a dict of named scales, and pure
`reset`/`step_episode` functions. Kinematics and collision checks are computed
here in JAX from qpos, so both physics backends feed the task the same numbers.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from armjax import geometry, kinematics, physics as physics_lib
from armjax.envs import rng, robust
from armjax.envs.base import Env, PhysicsState, State

DEFAULT_REWARD_SCALES = {
    "distance": -2.0,  # × end-effector–target distance (m)
    "success": 10.0,  # once, when the target is reached
    "collision": -5.0,  # once, when a link touches an obstacle or the table
    "action_rate": -0.1,  # × ‖a − a_prev‖
    "joint_limit": -0.5,  # per joint beyond `joint_limit_fraction` of its range
    # on a collision, × the distance term for the steps the episode had left:
    # without it, ending an episode by crashing saves the distance penalty of
    # the remaining horizon, and crashing early beats reaching slowly
    "collision_horizon": 0.0,
    # per step, × how far the arm is inside `proximity_margin` of an obstacle
    # (0 at the margin, 1 at contact): shaping that keeps a safety distance
    "proximity": 0.0,
}


@dataclasses.dataclass(frozen=True)
class ReachConfig:
    scene: str = "scene_reach"
    physics: str = "auto"  # mujoco | mjx | auto
    constraints: bool = False  # MuJoCo's joint-limit solver (targets are clipped anyway)
    ctrl_dt: float = 0.02
    episode_length: int = 100
    success_radius: float = 0.02
    # targets: end-effector positions of joint configurations drawn within
    # ±target_range rad of the home pose ("home"), or from the whole joint
    # range ("full"), kept only if above min_target_height and table-clear
    target_region: str = "home"
    target_range: float = 1.0
    min_target_height: float = 0.1
    init_noise: float = 0.1  # start pose: home ± this, rad
    velocity_limits: tuple[float, ...] = (3.14, 3.14, 3.14, 2.6, 2.6, 2.6)
    velocity_obs_scale: float = 5.0  # observation: tanh(qvel / scale)
    # m; > 0 adds tanh(end-effector→target / scale): the same vector at a
    # centimetre scale, where the workspace-scaled one is nearly zero.
    # Measured (obstacle preset + 0.05, five 2-core CPU runs, 1000 held-out
    # scenes): time-outs 2-6 instead of 4-16 (policies hovering 2-3 cm short
    # of the target), but collisions 1.1-1.7 % instead of 0.6-1.7 %
    target_fine_scale: float = 0.0
    joint_limit_fraction: float = 0.95
    table_height: float = 0.0
    table_collision: bool = True
    reward_scales: dict[str, float] = dataclasses.field(
        default_factory=lambda: dict(DEFAULT_REWARD_SCALES)
    )
    # obstacles: how many per episode (uniform in [min, max]), their sizes and
    # how far from the straight start→target line they are placed
    min_obstacles: int = 0
    max_obstacles: int = 0
    obstacle_radius: tuple[float, float] = (0.03, 0.06)
    obstacle_half_length: tuple[float, float] = (0.04, 0.10)
    capsule_probability: float = 0.5
    obstacle_path_offset: float = 0.06
    obstacle_path_span: tuple[float, float] = (0.3, 0.7)
    obstacle_margin: float = 0.03  # free space kept around start and goal poses
    clearance_obs_scale: float = 0.2  # observation: clip(clearance, 0, s) / s
    # observe each link's clearance to its nearest obstacle (as above, scaled),
    # so the policy need not infer from joint angles which link is close
    link_clearance_obs: bool = False
    proximity_margin: float = 0.05  # m, for the "proximity" reward term
    # m; closer than this to the target the proximity term fades linearly to
    # zero: a goal pose may lie inside the margin (`obstacle_margin` < it),
    # and a full penalty there teaches the arm to hover just outside
    proximity_fade: float = 0.0
    # candidates drawn per reset; the first valid one is used (≈77% of
    # "home" targets are valid, so 8 candidates fail about once in 10^5)
    sample_candidates: int = 8
    obstacle_candidates: int = 16
    # --- sim-to-real gap (armjax/envs/robust.py); all off by default, and off
    # costs nothing: none of it is traced unless configured.
    # per-episode multipliers drawn uniformly in [lo, hi] (null: not randomized)
    mass_scale: tuple[float, float] | None = None  # link masses and inertias
    damping_scale: tuple[float, float] | None = None  # joint damping
    armature_scale: tuple[float, float] | None = None  # joint armature
    gain_scale: tuple[float, float] | None = None  # servo stiffness kp
    # the policy's action reaches the arm this many control steps late, drawn
    # per episode uniformly from [lo, hi]
    action_delay: tuple[int, int] = (0, 0)
    action_noise: float = 0.0  # std of Gaussian noise on the applied action ([-1, 1] units)
    # std of per-step Gaussian noise on what the policy observes: joint angles
    # (rad), joint velocities (rad/s), target and obstacle positions (m)
    obs_noise: dict[str, float] = dataclasses.field(
        default_factory=lambda: {"qpos": 0.0, "qvel": 0.0, "target": 0.0, "obstacles": 0.0}
    )
    history: int = 1  # the observation stacks this many latest frames (newest first)


TARGET_REGIONS = ("home", "full")
# per-env task parameters a curriculum may set at reset (armjax/curriculum.py);
# without them the config's values are used as Python constants
TASK_KEYS = ("min_obstacles", "max_obstacles", "obstacle_scale", "obstacle_path_offset", "target_range")
SLOT_COUNT = 3  # obstacle slots in scene_reach.xml
_FAR = np.array([0.0, 0.0, -10.0], np.float32)  # numpy: importing must not touch a device


def _first_valid(valid: jax.Array, candidates: Any) -> Any:
    """The first candidate whose `valid` is set (the first one if none is)."""
    i = jnp.argmax(valid)
    return jax.tree.map(lambda c: c[i], candidates)


class ArmReach(Env):
    """`arm_reach` and, with obstacles configured, `arm_reach_obstacles`."""

    def __init__(self, config: ReachConfig, model: mujoco.MjModel | None = None):
        if config.target_region not in TARGET_REGIONS:
            raise ValueError(
                f"target_region={config.target_region!r}; choose one of {TARGET_REGIONS}"
            )
        if not 0 <= config.min_obstacles <= config.max_obstacles <= SLOT_COUNT:
            raise ValueError(
                f"need 0 <= min_obstacles <= max_obstacles <= {SLOT_COUNT}, got "
                f"{config.min_obstacles}, {config.max_obstacles}"
            )
        unknown = set(config.reward_scales) - set(DEFAULT_REWARD_SCALES)
        if unknown:
            raise ValueError(
                f"unknown reward terms {sorted(unknown)}; valid: {sorted(DEFAULT_REWARD_SCALES)}"
            )
        if model is None:
            from armjax.mjcf import load_model

            model = load_model(config.scene)
        self.config = config
        self.physics = physics_lib.make(
            config.physics, model, config.ctrl_dt, constraints=config.constraints
        )
        self.model = self.physics.model
        self.chain = kinematics.chain_from_model(self.model)
        nu = self.model.nu
        if len(config.velocity_limits) != nu:
            raise ValueError(f"velocity_limits has {len(config.velocity_limits)} entries, model has {nu} actuators")
        # joint indices of the actuated joints, in actuator order
        jnt = self.model.actuator_trnid[:, 0]
        self._lo = jnp.asarray(self.model.jnt_range[jnt, 0], jnp.float32)
        self._hi = jnp.asarray(self.model.jnt_range[jnt, 1], jnp.float32)
        self._step_size = jnp.asarray(config.velocity_limits, jnp.float32) * config.ctrl_dt
        key_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, "home")
        home = self.model.key_qpos[key_id] if key_id >= 0 else self.model.qpos0
        self._home = jnp.asarray(home, jnp.float32)
        self.workspace_radius = float(
            np.linalg.norm(np.asarray(self.chain.ee_pos(jnp.zeros(self.model.nq))))
        )
        # the first moving link sits on the table by construction
        first_moving = min(b for b, q in enumerate(self.chain.body_qadr) if q >= 0)
        self._table_checked = jnp.asarray(
            [b != first_moving for b in self.chain.capsule_body], bool
        )
        self.reward_scales = {**{k: 0.0 for k in DEFAULT_REWARD_SCALES}, **config.reward_scales}
        optional = {"proximity": self.has_obstacles, "collision_horizon": True}
        self._terms = tuple(
            k for k in DEFAULT_REWARD_SCALES if k not in optional or (optional[k] and self.reward_scales[k])
        )
        self.dynamics = robust.Dynamics(self.model, config)
        self._delay = robust.check_delay(config.action_delay)
        self._obs_noise = robust.check_obs_noise(config.obs_noise)
        if config.action_noise < 0:
            raise ValueError(f"action_noise must be >= 0, got {config.action_noise}")
        if config.history < 1:
            raise ValueError(f"history must be >= 1, got {config.history}")
        if config.target_fine_scale < 0:
            raise ValueError(f"target_fine_scale must be >= 0 (0: off), got {config.target_fine_scale}")
        self._noisy_obs = any(v > 0 for v in self._obs_noise.values())
        self._needs_noise_key = self._noisy_obs or config.action_noise > 0

    # ----------------------------------------------------------------- sizes
    @property
    def action_size(self) -> int:
        return self.model.nu

    @property
    def has_obstacles(self) -> bool:
        return self.config.max_obstacles > 0

    @property
    def frame_size(self) -> int:
        """Size of one observation frame (`observation_size` stacks `history` of them)."""
        size = 28 + (8 * SLOT_COUNT + 4 if self.has_obstacles else 0)
        if self.has_obstacles and self.config.link_clearance_obs:
            size += len(self.chain.capsule_body)
        if self.config.target_fine_scale > 0:
            size += 3
        return size

    @property
    def observation_size(self) -> int:
        return self.frame_size * self.config.history

    def default_task(self) -> dict[str, jax.Array]:
        """The config's task parameters as arrays: what `reset(key, task)` reads."""
        c = self.config
        return {
            "min_obstacles": jnp.asarray(c.min_obstacles, jnp.int32),
            "max_obstacles": jnp.asarray(c.max_obstacles, jnp.int32),
            "obstacle_scale": jnp.asarray(1.0, jnp.float32),
            "obstacle_path_offset": jnp.asarray(c.obstacle_path_offset, jnp.float32),
            "target_range": jnp.asarray(c.target_range, jnp.float32),
        }

    def _task(self, task: dict | None) -> dict:
        c = self.config
        if task is None:
            # Python constants: without a curriculum nothing new is traced
            return {
                "min_obstacles": c.min_obstacles,
                "max_obstacles": c.max_obstacles,
                "obstacle_scale": 1.0,
                "obstacle_path_offset": c.obstacle_path_offset,
                "target_range": c.target_range,
            }
        bad = sorted(set(task) ^ set(TASK_KEYS))
        if bad:
            raise ValueError(f"task parameters {bad} missing or unknown; expected {TASK_KEYS}")
        # a curriculum may ask for fewer obstacles than the slots, never more
        return {
            **task,
            "min_obstacles": jnp.clip(task["min_obstacles"], 0, c.max_obstacles),
            "max_obstacles": jnp.clip(task["max_obstacles"], task["min_obstacles"], c.max_obstacles),
        }

    # --------------------------------------------------------------- geometry
    def _table_clearance(self, caps: kinematics.Capsules) -> jax.Array:
        low = jnp.minimum(caps.a[:, 2], caps.b[:, 2]) - caps.radius - self.config.table_height
        return jnp.min(jnp.where(self._table_checked, low, jnp.inf))

    def _slot_clearance(self, caps: kinematics.Capsules, obstacles: dict) -> jax.Array:
        """Clearance (slots,) between the arm and each obstacle; inf for empty slots."""
        return jnp.where(obstacles["active"], self._obstacle_gap(caps, obstacles), jnp.inf)

    def _link_slot_clearance(self, caps: kinematics.Capsules, obstacles: dict) -> jax.Array:
        """Clearance (links, slots) between each link capsule and each obstacle; inf for empty slots."""
        gap = self._obstacle_gap(caps, obstacles, per_link=True)
        return jnp.where(obstacles["active"][None], gap, jnp.inf)

    def clearance(self, qpos: jax.Array, obstacles: dict) -> jax.Array:
        """The arm's smallest distance to any active obstacle (m); inf if none."""
        return jnp.min(self._slot_clearance(self.chain.capsules(qpos), obstacles))

    def collision_margin(self, qpos: jax.Array, obstacles: dict | None) -> jax.Array:
        """The distance (m) by which the arm at `qpos` clears everything a
        collision counts (obstacles, and the table where it is checked); < 0 is a collision."""
        caps = self.chain.capsules(qpos)
        margin = jnp.asarray(jnp.inf, jnp.float32)
        if self.config.table_collision:
            margin = jnp.minimum(margin, self._table_clearance(caps))
        if self.has_obstacles:
            margin = jnp.minimum(margin, jnp.min(self._slot_clearance(caps, obstacles)))
        return margin

    def commanded(self, ctrl: jax.Array, action: jax.Array) -> jax.Array:
        """The joint position targets after `action` (in [-1, 1]) is applied to targets `ctrl`."""
        return jnp.clip(ctrl + action * self._step_size, self._lo, self._hi)

    # -------------------------------------------------------------- sampling
    def _sample_joint_targets(self, key: jax.Array, n: int, target_range: Any) -> jax.Array:
        c = self.config
        if c.target_region == "home":
            q = self._home + jax.random.uniform(key, (n, self.model.nq), minval=-target_range, maxval=target_range)
        else:
            q = jax.random.uniform(key, (n, self.model.nq), minval=self._lo, maxval=self._hi)
        return jnp.clip(q, self._lo, self._hi)

    def _sample_target(self, key: jax.Array, task: dict) -> tuple[jax.Array, jax.Array]:
        """A reachable target and a joint configuration that reaches it."""
        c = self.config
        q = self._sample_joint_targets(key, c.sample_candidates, task["target_range"])
        ee, caps = jax.vmap(self.chain.ee_and_capsules)(q)
        valid = ee[:, 2] >= c.min_target_height
        if c.table_collision:
            valid &= jax.vmap(self._table_clearance)(caps) > c.obstacle_margin
        return _first_valid(valid, (ee, q))

    def _sample_obstacles(
        self, key: jax.Array, start: jax.Array, goal_q: jax.Array, ee0: jax.Array, target: jax.Array,
        task: dict,
    ) -> dict:
        """Obstacles near the start→target line, clear of start and goal poses."""
        c = self.config
        c_k = c.obstacle_candidates
        keys = jax.random.split(key, 7)
        shape = (c_k, SLOT_COUNT)
        t = jax.random.uniform(keys[0], shape, minval=c.obstacle_path_span[0], maxval=c.obstacle_path_span[1])
        # later candidates stray further from the path, so short paths (where
        # the arm itself is near the line) still find room for an obstacle
        spread = jnp.linspace(1.0, 3.0, c_k)[:, None, None]
        offset = jax.random.normal(keys[1], shape + (3,)) * task["obstacle_path_offset"] * spread
        center = ee0 + t[..., None] * (target - ee0) + offset
        radius = jax.random.uniform(keys[2], shape, minval=c.obstacle_radius[0], maxval=c.obstacle_radius[1])
        radius = radius * task["obstacle_scale"]
        direction = jax.random.normal(keys[3], shape + (3,))
        direction /= jnp.linalg.norm(direction, axis=-1, keepdims=True) + 1e-9
        half = jax.random.uniform(keys[4], shape, minval=c.obstacle_half_length[0], maxval=c.obstacle_half_length[1])
        is_capsule = jax.random.uniform(keys[5], shape) < c.capsule_probability
        half_axis = direction * jnp.where(is_capsule, half * task["obstacle_scale"], 0.0)[..., None]
        count = jax.random.randint(keys[6], (), task["min_obstacles"], task["max_obstacles"] + 1)
        active = jnp.broadcast_to(jnp.arange(SLOT_COUNT) < count, shape)
        cand = {"center": center, "half_axis": half_axis, "radius": radius, "active": active, "capsule": is_capsule}

        caps_start = self.chain.capsules(start)
        caps_goal = self.chain.capsules(goal_q)
        # validity per (candidate, slot): clear of the arm at start and goal, above the table
        free_start = self._obstacle_gap(caps_start, cand) > c.obstacle_margin
        free_goal = self._obstacle_gap(caps_goal, cand) > c.obstacle_margin
        low = cand["center"][..., 2] - jnp.abs(cand["half_axis"][..., 2]) - cand["radius"]
        valid = free_start & free_goal & (low > c.table_height)
        # each slot takes its first valid candidate; a slot with none stays empty
        first = jnp.argmax(valid, axis=0)
        chosen = jax.tree.map(lambda x: x[first, jnp.arange(SLOT_COUNT)], cand)
        chosen["active"] = chosen["active"] & valid.any(axis=0)
        chosen["center"] = jnp.where(chosen["active"][:, None], chosen["center"], _FAR)
        return chosen

    def _obstacle_gap(self, caps: kinematics.Capsules, obstacles: dict, per_link: bool = False) -> jax.Array:
        """Clearance between every obstacle in `obstacles` (any leading shape) and the arm."""
        a = obstacles["center"] - obstacles["half_axis"]
        b = obstacles["center"] + obstacles["half_axis"]
        d = geometry.segment_segment_distance(
            caps.a.reshape((-1,) + (1,) * (a.ndim - 1) + (3,)),
            caps.b.reshape((-1,) + (1,) * (a.ndim - 1) + (3,)),
            a[None],
            b[None],
        )
        gap = d - caps.radius.reshape((-1,) + (1,) * (a.ndim - 1)) - obstacles["radius"][None]
        return gap if per_link else gap.min(axis=0)

    # ------------------------------------------------------------------- API
    def reset(self, key: jax.Array, task: dict[str, jax.Array] | None = None) -> State:
        """A fresh episode; `task` (see `default_task`) overrides the config's task parameters."""
        c = self.config
        t = self._task(task)
        key = rng.typed(key)
        k_start, k_target, k_obs, k_next = jax.random.split(key, 4)
        qpos = jnp.clip(
            self._home + jax.random.uniform(k_start, self._home.shape, minval=-c.init_noise, maxval=c.init_noise),
            self._lo,
            self._hi,
        )
        target, goal_q = self._sample_target(k_target, t)
        ee = self.chain.ee_pos(qpos)
        info: dict[str, Any] = {
            "rng": rng.raw(k_next),
            "target": target,
            "goal_qpos": goal_q,
            "prev_action": jnp.zeros(self.action_size),
            "step": jnp.zeros((), jnp.int32),
            "episode_return": jnp.zeros(()),
        }
        if self.has_obstacles:
            info["obstacles"] = self._sample_obstacles(k_obs, qpos, goal_q, ee, target, t)
        if task is not None:
            info["task"] = task
        # the sim-to-real options draw from keys of their own, so the task
        # itself (start, target, obstacles) is the same with or without them
        if self.dynamics.enabled:
            info["dynamics"] = self.dynamics.sample(jax.random.fold_in(key, 1))
        if self._delay[1] > 0:
            info["delay"] = jax.random.randint(
                jax.random.fold_in(key, 2), (), self._delay[0], self._delay[1] + 1
            )
            info["action_queue"] = jnp.zeros((self._delay[1], self.action_size))
        k_noise = None
        if self._needs_noise_key:
            k_noise, noise_next = jax.random.split(jax.random.fold_in(key, 3))
            info["noise_rng"] = rng.raw(noise_next)
        phys = PhysicsState(qpos=qpos, qvel=jnp.zeros(self.model.nv), ctrl=qpos[: self.model.nu])
        frame, _ = self._observe(phys, info, k_noise)
        obs = frame
        if c.history > 1:
            info["obs_history"] = jnp.broadcast_to(frame, (c.history - 1, frame.shape[0]))
            obs, _ = robust.push_history(info["obs_history"], frame)
        zero = jnp.zeros(())
        metrics = {f"reward/{k}": zero for k in self._terms}
        metrics.update(
            distance=jnp.linalg.norm(ee - target),
            success=zero,
            collision=zero,
            episode_end=zero,
            episode_return=zero,
            episode_length=zero,
            nan_actions=zero,
            physics_resets=zero,
        )
        info["final_obs"] = obs
        return State(physics=phys, obs=obs, reward=zero, done=zero, truncation=zero, metrics=metrics, info=info)

    def _observe(
        self, phys: PhysicsState, info: dict, noise_key: jax.Array | None = None
    ) -> tuple[jax.Array, dict]:
        """(one observation frame, the true geometry the reward and termination use).

        With observation noise on, the frame is computed from noisy joint
        angles, velocities, target and obstacle positions (so the end-effector
        position it reports is off too); the geometry stays exact.
        """
        c = self.config
        r = self.workspace_radius
        ee, caps = self.chain.ee_and_capsules(phys.qpos)
        dist = jnp.linalg.norm(info["target"] - ee)
        geo = {"ee": ee, "dist": dist, "table": self._table_clearance(caps)}
        if self.has_obstacles:
            if c.link_clearance_obs:
                geo["per_link"] = self._link_slot_clearance(caps, info["obstacles"])
                geo["per_slot"] = geo["per_link"].min(axis=0)
            else:
                geo["per_slot"] = self._slot_clearance(caps, info["obstacles"])
            geo["clearance"] = jnp.min(geo["per_slot"])
        qpos, qvel, target = phys.qpos, phys.qvel, info["target"]
        obstacles = info.get("obstacles")
        per_slot, per_link = geo.get("per_slot"), geo.get("per_link")
        if self._noisy_obs and noise_key is not None:
            n = self._obs_noise
            kq, kv, kt, ko = jax.random.split(noise_key, 4)
            qpos = qpos + n["qpos"] * jax.random.normal(kq, qpos.shape)
            qvel = qvel + n["qvel"] * jax.random.normal(kv, qvel.shape)
            target = target + n["target"] * jax.random.normal(kt, target.shape)
            ee, caps = self.chain.ee_and_capsules(qpos)
            if self.has_obstacles:
                noise = n["obstacles"] * jax.random.normal(ko, obstacles["center"].shape)
                obstacles = {**obstacles, "center": obstacles["center"] + noise}
                if c.link_clearance_obs:
                    per_link = self._link_slot_clearance(caps, obstacles)
                    per_slot = per_link.min(axis=0)
                else:
                    per_slot = self._slot_clearance(caps, obstacles)
        to_target = target - ee
        seen_dist = jnp.linalg.norm(to_target)
        mid, half_range = (self._hi + self._lo) / 2, (self._hi - self._lo) / 2
        parts = [
            (qpos - mid) / half_range,
            jnp.tanh(qvel / c.velocity_obs_scale),
            ee / r,
            target / r,
            to_target / r,
            seen_dist[None] / r,
            info["prev_action"],
        ]
        if c.target_fine_scale > 0:
            parts.append(jnp.tanh(to_target / c.target_fine_scale))
        if self.has_obstacles:
            nearest = jnp.argmin(per_slot)
            clearance = per_slot[nearest]
            active = obstacles["active"][:, None]
            rel = jnp.where(active, obstacles["center"] - ee, 0.0)
            parts += [
                (rel / r).ravel(),
                jnp.where(active, obstacles["half_axis"] / r, 0.0).ravel(),
                jnp.where(obstacles["active"], obstacles["radius"] / r, 0.0),
                obstacles["active"].astype(jnp.float32),
                rel[nearest] / r,
                jnp.clip(clearance, 0.0, c.clearance_obs_scale)[None] / c.clearance_obs_scale,
            ]
            if c.link_clearance_obs:
                link = per_link.min(axis=1)
                parts.append(jnp.clip(link, 0.0, c.clearance_obs_scale) / c.clearance_obs_scale)
        return jnp.concatenate(parts).astype(jnp.float32), geo

    def step_episode(self, state: State, action: jax.Array) -> State:
        c = self.config
        finite = jnp.isfinite(action)
        nan_actions = (~finite).any().astype(jnp.float32)
        action = jnp.clip(jnp.where(finite, action, 0.0), -1.0, 1.0)

        info = dict(state.info)
        applied = action
        if self._delay[1] > 0:
            applied, info["action_queue"] = robust.delay_action(info["action_queue"], action, info["delay"])
        k_obs = None
        if self._needs_noise_key:
            k_obs, k_act, noise_next = jax.random.split(rng.typed(info["noise_rng"]), 3)
            info["noise_rng"] = rng.raw(noise_next)
            if c.action_noise > 0:
                applied = applied + c.action_noise * jax.random.normal(k_act, applied.shape)
                applied = jnp.clip(applied, -1.0, 1.0)

        p = state.physics
        ctrl = self.commanded(p.ctrl, applied)
        qpos, qvel = self.physics.step(p.qpos, p.qvel, ctrl, info.get("dynamics"))
        diverged = ~(jnp.isfinite(qpos).all() & jnp.isfinite(qvel).all())
        # a diverged arm is put back where it was; the episode ends below
        qpos = jnp.where(diverged, p.qpos, qpos)
        qvel = jnp.where(diverged, jnp.zeros_like(qvel), qvel)
        phys = PhysicsState(qpos=qpos, qvel=qvel, ctrl=ctrl)

        obs, geo = self._observe(phys, {**info, "prev_action": action}, k_obs)
        if c.history > 1:
            obs, info["obs_history"] = robust.push_history(info["obs_history"], obs)
        success = geo["dist"] < c.success_radius
        collided = jnp.zeros((), bool)
        if c.table_collision:
            collided |= geo["table"] < 0.0
        if self.has_obstacles:
            collided |= geo["clearance"] < 0.0
        success &= ~collided

        u = (qpos[: self.model.nu] - self._lo) / (self._hi - self._lo)
        near_limit = jnp.abs(2.0 * u - 1.0) > c.joint_limit_fraction
        terms = {
            "distance": geo["dist"],
            "success": success.astype(jnp.float32),
            "collision": collided.astype(jnp.float32),
            "action_rate": jnp.linalg.norm(action - state.info["prev_action"]),
            "joint_limit": near_limit.sum().astype(jnp.float32),
        }
        # the optional terms exist only when switched on, so that they cost
        # nothing (not even a logged zero per env and step) otherwise
        if "proximity" in self._terms:
            m = c.proximity_margin
            terms["proximity"] = jnp.clip((m - geo["clearance"]) / m, 0.0, 1.0)
            if c.proximity_fade > 0:
                terms["proximity"] *= jnp.clip(geo["dist"] / c.proximity_fade, 0.0, 1.0)
        if "collision_horizon" in self._terms:
            remaining = (c.episode_length - state.info["step"] - 1).astype(jnp.float32)
            terms["collision_horizon"] = (
                collided * remaining * geo["dist"] * self.reward_scales["distance"]
            )
        terms = {k: v * self.reward_scales[k] for k, v in terms.items()}
        reward = sum(terms.values())
        reward = jnp.where(diverged, 0.0, reward)

        step = state.info["step"] + 1
        terminated = success | collided | diverged
        truncated = (step >= c.episode_length) & ~terminated
        done = (terminated | truncated).astype(jnp.float32)
        episode_return = state.info["episode_return"] + reward

        info.update(prev_action=action, step=step, episode_return=episode_return)
        metrics = {f"reward/{k}": v for k, v in terms.items()}
        metrics.update(
            distance=geo["dist"],
            success=success.astype(jnp.float32),
            collision=collided.astype(jnp.float32),
            episode_end=done,
            episode_return=jnp.where(done > 0, episode_return, 0.0),
            episode_length=jnp.where(done > 0, step, 0).astype(jnp.float32),
            nan_actions=nan_actions,
            physics_resets=diverged.astype(jnp.float32),
        )
        info["step"] = jnp.where(done > 0, 0, step)
        info["episode_return"] = jnp.where(done > 0, 0.0, episode_return)
        return state.replace(
            physics=phys,
            obs=obs,
            reward=reward,
            done=done,
            truncation=truncated.astype(jnp.float32),
            metrics=metrics,
            info=info,
        )
