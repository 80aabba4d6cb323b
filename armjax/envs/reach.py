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
from armjax.envs.base import Env, PhysicsState, State

DEFAULT_REWARD_SCALES = {
    "distance": -2.0,  # × end-effector–target distance (m)
    "success": 10.0,  # once, when the target is reached
    "collision": -5.0,  # once, when a link touches an obstacle or the table
    "action_rate": -0.1,  # × ‖a − a_prev‖
    "joint_limit": -0.5,  # per joint beyond `joint_limit_fraction` of its range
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
    # candidates drawn per reset; the first valid one is used (≈77% of
    # "home" targets are valid, so 8 candidates fail about once in 10^5)
    sample_candidates: int = 8
    obstacle_candidates: int = 16


TARGET_REGIONS = ("home", "full")
SLOT_COUNT = 3  # obstacle slots in scene_reach.xml
_FAR = jnp.array([0.0, 0.0, -10.0])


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

    # ----------------------------------------------------------------- sizes
    @property
    def action_size(self) -> int:
        return self.model.nu

    @property
    def has_obstacles(self) -> bool:
        return self.config.max_obstacles > 0

    @property
    def observation_size(self) -> int:
        return 28 + (8 * SLOT_COUNT + 4 if self.has_obstacles else 0)

    # --------------------------------------------------------------- geometry
    def _table_clearance(self, caps: kinematics.Capsules) -> jax.Array:
        low = jnp.minimum(caps.a[:, 2], caps.b[:, 2]) - caps.radius - self.config.table_height
        return jnp.min(jnp.where(self._table_checked, low, jnp.inf))

    def _slot_clearance(self, caps: kinematics.Capsules, obstacles: dict) -> jax.Array:
        """Clearance (slots,) between the arm and each obstacle; inf for empty slots."""
        return jnp.where(obstacles["active"], self._obstacle_gap(caps, obstacles), jnp.inf)

    def clearance(self, qpos: jax.Array, obstacles: dict) -> jax.Array:
        """The arm's smallest distance to any active obstacle (m); inf if none."""
        return jnp.min(self._slot_clearance(self.chain.capsules(qpos), obstacles))

    # -------------------------------------------------------------- sampling
    def _sample_joint_targets(self, key: jax.Array, n: int) -> jax.Array:
        c = self.config
        if c.target_region == "home":
            q = self._home + jax.random.uniform(key, (n, self.model.nq), minval=-c.target_range, maxval=c.target_range)
        else:
            q = jax.random.uniform(key, (n, self.model.nq), minval=self._lo, maxval=self._hi)
        return jnp.clip(q, self._lo, self._hi)

    def _sample_target(self, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        """A reachable target and a joint configuration that reaches it."""
        c = self.config
        q = self._sample_joint_targets(key, c.sample_candidates)
        ee, caps = jax.vmap(self.chain.ee_and_capsules)(q)
        valid = ee[:, 2] >= c.min_target_height
        if c.table_collision:
            valid &= jax.vmap(self._table_clearance)(caps) > c.obstacle_margin
        return _first_valid(valid, (ee, q))

    def _sample_obstacles(
        self, key: jax.Array, start: jax.Array, goal_q: jax.Array, ee0: jax.Array, target: jax.Array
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
        offset = jax.random.normal(keys[1], shape + (3,)) * c.obstacle_path_offset * spread
        center = ee0 + t[..., None] * (target - ee0) + offset
        radius = jax.random.uniform(keys[2], shape, minval=c.obstacle_radius[0], maxval=c.obstacle_radius[1])
        direction = jax.random.normal(keys[3], shape + (3,))
        direction /= jnp.linalg.norm(direction, axis=-1, keepdims=True) + 1e-9
        half = jax.random.uniform(keys[4], shape, minval=c.obstacle_half_length[0], maxval=c.obstacle_half_length[1])
        is_capsule = jax.random.uniform(keys[5], shape) < c.capsule_probability
        half_axis = direction * jnp.where(is_capsule, half, 0.0)[..., None]
        count = jax.random.randint(keys[6], (), c.min_obstacles, c.max_obstacles + 1)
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

    def _obstacle_gap(self, caps: kinematics.Capsules, obstacles: dict) -> jax.Array:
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
        return gap.min(axis=0)

    # ------------------------------------------------------------------- API
    def reset(self, key: jax.Array) -> State:
        c = self.config
        k_start, k_target, k_obs, k_next = jax.random.split(key, 4)
        qpos = jnp.clip(
            self._home + jax.random.uniform(k_start, self._home.shape, minval=-c.init_noise, maxval=c.init_noise),
            self._lo,
            self._hi,
        )
        target, goal_q = self._sample_target(k_target)
        ee = self.chain.ee_pos(qpos)
        info: dict[str, Any] = {
            "rng": k_next,
            "target": target,
            "goal_qpos": goal_q,
            "prev_action": jnp.zeros(self.action_size),
            "step": jnp.zeros((), jnp.int32),
            "episode_return": jnp.zeros(()),
        }
        if self.has_obstacles:
            info["obstacles"] = self._sample_obstacles(k_obs, qpos, goal_q, ee, target)
        phys = PhysicsState(qpos=qpos, qvel=jnp.zeros(self.model.nv), ctrl=qpos[: self.model.nu])
        obs, _ = self._observe(phys, info)
        zero = jnp.zeros(())
        metrics = {f"reward/{k}": zero for k in self.reward_scales}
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

    def _observe(self, phys: PhysicsState, info: dict) -> tuple[jax.Array, dict]:
        c = self.config
        r = self.workspace_radius
        ee, caps = self.chain.ee_and_capsules(phys.qpos)
        to_target = info["target"] - ee
        dist = jnp.linalg.norm(to_target)
        mid, half_range = (self._hi + self._lo) / 2, (self._hi - self._lo) / 2
        parts = [
            (phys.qpos - mid) / half_range,
            jnp.tanh(phys.qvel / c.velocity_obs_scale),
            ee / r,
            info["target"] / r,
            to_target / r,
            dist[None] / r,
            info["prev_action"],
        ]
        geo = {"ee": ee, "dist": dist, "table": self._table_clearance(caps)}
        if self.has_obstacles:
            obstacles = info["obstacles"]
            per_slot = self._slot_clearance(caps, obstacles)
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
            geo["clearance"] = clearance
        return jnp.concatenate(parts).astype(jnp.float32), geo

    def step_episode(self, state: State, action: jax.Array) -> State:
        c = self.config
        finite = jnp.isfinite(action)
        nan_actions = (~finite).any().astype(jnp.float32)
        action = jnp.clip(jnp.where(finite, action, 0.0), -1.0, 1.0)

        p = state.physics
        ctrl = jnp.clip(p.ctrl + action * self._step_size, self._lo, self._hi)
        qpos, qvel = self.physics.step(p.qpos, p.qvel, ctrl)
        diverged = ~(jnp.isfinite(qpos).all() & jnp.isfinite(qvel).all())
        # a diverged arm is put back where it was; the episode ends below
        qpos = jnp.where(diverged, p.qpos, qpos)
        qvel = jnp.where(diverged, jnp.zeros_like(qvel), qvel)
        phys = PhysicsState(qpos=qpos, qvel=qvel, ctrl=ctrl)

        info = dict(state.info)
        obs, geo = self._observe(phys, {**info, "prev_action": action})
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
