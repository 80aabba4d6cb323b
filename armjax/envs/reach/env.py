"""`ArmReach`: reach a random target; the task's optional parts plug in.

The core draws the start and the target (`scene.py`), steps the physics,
observes (`observation.py`) and pays the reach reward (`rewards.py`). Its
parts are chosen once, from the config, when the env is built: obstacles
(`obstacles.py`), self-collision and its guard (`self_collision.py`), the
success mode (`success.py`), the sim-to-real gap (`sim_to_real.py`) and the
plan a task follows (`plan.py`; `armjax.envs.track` has a real one). Each is
a real part or a null one with the same methods, so the step calls every
part and branches on none. Kinematics and collision checks are computed in
JAX from qpos, so every physics backend feeds the task the same numbers.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco

from armjax import kinematics
from armjax.envs import rng
from armjax.envs.base import PhysicsState, State
from armjax.envs.reach import observation, rewards, success
from armjax.envs.reach.config import TASK_KEYS, ReachConfig
from armjax.envs.reach.plan import NoPlan
from armjax.envs.reach.sim_to_real import SimToReal
from armjax.envs.reach.world import ArmWorld

# episode metrics every step reports, besides one "reward/<term>" per term
_METRICS = ("distance", "success", "collision", "episode_end", "episode_return", "episode_length",
            "nan_actions", "physics_resets", "reached", "ee_speed", "collision_table", "collision_obstacle",
            "collision_self", "self_guard")
# the reward terms every reach task pays, in the reward's order
_CORE_TERMS = ("distance", "success", "collision", "action_rate", "joint_limit")


class ArmReach(ArmWorld):
    """Reach a target within `success.radius`; a collision ends the episode."""

    def __init__(self, config: ReachConfig, model: mujoco.MjModel | None = None):
        super().__init__(config, model)
        c, nu = config, self.model.nu
        self.reward_scales = scales = {**{k: 0.0 for k in c.REWARD_TERMS}, **c.reward_scales}
        self.success = success.make(c.success, scales)
        self.sim_to_real = SimToReal(c.robust, self.model)
        self.plan = self._plan(c)
        horizon = ("collision_horizon",) if scales["collision_horizon"] else ()
        self.reward_terms = (_CORE_TERMS + self.obstacles.terms_on + self.self_collision.terms_on
                             + self.success.terms_on + horizon + self.plan.terms_on)
        sizes = {**observation.feature_sizes(c, nu, self.turns), **self.obstacles.sizes(len(self.chain.capsule_body)),
                 **self.self_collision.sizes(), **self.plan.sizes(nu)}
        self.observation_layout = observation.layout(sizes)
        self.frame_size = sum(sizes.values())

    def _plan(self, config: ReachConfig) -> NoPlan:
        """The plan the task follows (a task that has one builds its part here)."""
        return NoPlan()

    @property
    def observation_size(self) -> int:
        return self.frame_size * self.sim_to_real.history

    def default_task(self) -> dict[str, jax.Array]:
        """The config's task parameters as arrays: what `reset(key, task)` reads."""
        return {k: jnp.asarray(v, jnp.int32 if k.endswith("obstacles") else jnp.float32)
                for k, v in self._task(None).items()}

    def _task(self, task: dict | None) -> dict:
        if task is None:  # Python constants: without a curriculum nothing new is traced
            return {**self.obstacles.task(), "target_range": self.config.target_range,
                    "workspace_scale": self.config.workspace_scale}
        bad = sorted(set(task) ^ set(TASK_KEYS))
        if bad:
            raise ValueError(f"task parameters {bad} missing or unknown; expected {TASK_KEYS}")
        return self.obstacles.bound(task)

    # ------------------------------------------------------------------ reset
    def reset(self, key: jax.Array, task: dict[str, jax.Array] | None = None, scene: jax.Array | None = None) -> State:
        """A fresh episode; `task` (see `default_task`) overrides the config's
        task parameters; `scene`: the plan's scene to play (a task with a plan)."""
        t, key = self._task(task), rng.typed(key)
        k_start, k_target, k_obs, k_next = jax.random.split(key, 4)
        qpos, target, goal_q, obstacles, info = self.plan.draw((k_start, k_target, k_obs), t, scene, self._sample)
        ee = self.chain.ee_pos(qpos)
        info.update(rng=rng.raw(k_next), target=target, goal_qpos=goal_q, prev_action=jnp.zeros(self.action_size),
                    step=jnp.zeros((), jnp.int32), episode_return=jnp.zeros(()), prev_ee=ee,
                    settled=jnp.zeros((), jnp.int32), **self.obstacles.carry(obstacles))  # settled: the streak
        if task is not None:
            info["task"] = task
        k_noise = self.sim_to_real.reset(key, info)
        phys = PhysicsState(qpos=qpos, qvel=jnp.zeros(self.model.nv), ctrl=qpos[: self.model.nu])
        obs = info["final_obs"] = self.sim_to_real.first(self._observe(phys, info, k_noise)[0], info)
        zero = jnp.zeros(())
        metrics = {**{f"reward/{k}": zero for k in self.reward_terms}, **{k: zero for k in _METRICS}}
        metrics["distance"] = jnp.linalg.norm(ee - target)
        return State(physics=phys, obs=obs, reward=zero, done=zero, truncation=zero, metrics=metrics, info=info)

    def _sample(self, keys: tuple, t: dict) -> tuple:
        """(start, target, goal configuration, obstacles or None, {}), drawn."""
        k_start, k_target, k_obs = keys
        qpos = self.scene.start(k_start, t)
        target, goal_q = self.scene.target(k_target, t)
        return qpos, target, goal_q, self.obstacles.sample(k_obs, qpos, goal_q, self.chain.ee_pos(qpos), target, t), {}

    # ------------------------------------------------------------ observation
    def _clearances(self, caps: kinematics.Capsules, obstacles: dict | None) -> dict[str, jax.Array]:
        return {**self.self_collision.clearances(caps), **self.obstacles.clearances(caps, obstacles)}

    def _sensed(self, qpos: jax.Array, obstacles: dict | None) -> tuple[jax.Array, dict[str, jax.Array]]:
        """(end effector, clearances) of sensed joint angles and obstacles."""
        ee, caps = self.chain.ee_and_capsules(qpos)
        return ee, self._clearances(caps, obstacles)

    def _observe(self, phys: PhysicsState, info: dict, noise_key: jax.Array | None = None) -> tuple[jax.Array, dict]:
        """(one observation frame, the true geometry the reward and termination use)."""
        ee, caps = self.chain.ee_and_capsules(phys.qpos)
        geo = {"ee": ee, "dist": jnp.linalg.norm(info["target"] - ee), "table": self.scene.table_clearance(caps),
               **self._clearances(caps, info.get("obstacles"))}
        qpos, qvel, target, obstacles, ee, seen = self.sim_to_real.sense(noise_key, phys, info, geo, self._sensed)
        r = self.workspace_radius
        parts = observation.features(self.config, r, (self.joint_low, self.joint_high, self.turns), qpos, qvel, ee,
                                     target, info["prev_action"])
        parts += self.obstacles.features(r, ee, obstacles, seen) + self.self_collision.features(seen)
        parts += self.plan.features(info, phys.ctrl)  # info["step"]: the step this observation is for
        return jnp.concatenate(parts).astype(jnp.float32), geo

    # ------------------------------------------------------------------- step
    def _outcome(self, geo: dict, info: dict) -> tuple[dict, jax.Array, jax.Array, dict]:
        """(what the arm touches, whether it collided, success, the reach
        metrics): within the radius and clear, judged by the success mode."""
        hits = {"table": geo["table"] < 0.0 if self.config.table_collision else jnp.zeros((), bool),
                "obstacle": self.obstacles.hit(geo), "self": geo["self"] < 0.0}
        collided = hits["table"] | hits["obstacle"] | hits["self"]
        reached = (geo["dist"] < self.config.success.radius) & ~collided
        speed = jnp.linalg.norm(geo["ee"] - info["prev_ee"]) / self.config.ctrl_dt
        return hits, collided, self.success.judge(reached, speed, info), {"reached": reached, "ee_speed": speed}

    def _reward_terms(self, geo: dict, qpos: jax.Array, action: jax.Array, prev_action: jax.Array,
                      success: jax.Array, collided: jax.Array, step: jax.Array, reach: dict) -> dict[str, jax.Array]:
        """Every switched-on term of the core and the parts, times its scale."""
        unit = (qpos[: self.model.nu] - self.joint_low) / (self.joint_high - self.joint_low)
        terms = {"distance": rewards.distance(geo["dist"]), "success": rewards.success(success),
                 "collision": rewards.collision(collided), "action_rate": rewards.action_rate(action, prev_action),
                 "joint_limit": rewards.joint_limit(unit, self.config.joint_limit_fraction),
                 **self.obstacles.terms(geo), **self.self_collision.terms(geo),
                 **self.success.terms(reach["reached"], reach["ee_speed"])}
        if "collision_horizon" in self.reward_terms:
            remaining = (self.config.episode_length - step - 1).astype(jnp.float32)
            terms["collision_horizon"] = rewards.collision_horizon(collided, remaining, geo["dist"],
                                                                   self.reward_scales["distance"])
        return {k: v * self.reward_scales[k] for k, v in terms.items()}

    def step_episode(self, state: State, action: jax.Array) -> State:
        finite = jnp.isfinite(action)
        action = jnp.clip(jnp.where(finite, action, 0.0), -1.0, 1.0)
        info, ctrl = dict(state.info), state.physics.ctrl
        applied, k_obs = self.sim_to_real.applied(action, info)
        applied = self.plan.command(applied, info, ctrl)
        ctrl, guarded = self.self_collision.guard(ctrl, self.commanded(ctrl, applied))
        phys, diverged = self.integrate(state.physics, ctrl, info.get("dynamics"))
        step = state.info["step"] + 1
        obs, geo = self._observe(phys, {**info, "prev_action": action, "step": step}, k_obs)
        obs = self.sim_to_real.stack(obs, info)
        hits, collided, success, reach = self._outcome(geo, info)
        terms = self._reward_terms(geo, phys.qpos, action, state.info["prev_action"], success, collided,
                                   state.info["step"], reach)
        terms.update(self.plan.terms(phys.qpos, info, step))
        reward = jnp.where(diverged, 0.0, sum(terms.values()))
        terminated = success | collided | diverged
        truncated = (step >= self.config.episode_length) & ~terminated
        done = (terminated | truncated).astype(jnp.float32)
        episode_return = state.info["episode_return"] + reward
        metrics = {f"reward/{k}": v for k, v in terms.items()}
        metrics.update(
            distance=geo["dist"], success=success.astype(jnp.float32), collision=collided.astype(jnp.float32),
            episode_end=done, episode_return=jnp.where(done > 0, episode_return, 0.0),
            episode_length=jnp.where(done > 0, step, 0).astype(jnp.float32),
            nan_actions=(~finite).any().astype(jnp.float32), physics_resets=diverged.astype(jnp.float32),
            self_guard=guarded.astype(jnp.float32), **{k: v.astype(jnp.float32) for k, v in reach.items()},
            **{f"collision_{k}": v.astype(jnp.float32) for k, v in hits.items()})
        info.update(prev_action=action, step=jnp.where(done > 0, 0, step), prev_ee=geo["ee"],
                    episode_return=jnp.where(done > 0, 0.0, episode_return),
                    settled=jnp.where(done > 0, 0, info["settled"]))
        return state.replace(physics=phys, obs=obs, reward=reward, done=done,
                             truncation=truncated.astype(jnp.float32), metrics=metrics, info=info)
