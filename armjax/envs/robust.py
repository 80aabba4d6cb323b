"""The sim-to-real gap for the reach tasks: randomized dynamics, late and noisy
actions, noisy observations, stacked observation history.

Pure helpers of `armjax.envs.reach.sim_to_real.SimToReal` and checks of
`RobustConfig`'s values; everything is drawn per
episode at reset (dynamics, delay) or per step (noise) from keys the episode
carries, so a rollout is still a pure function of its keys.

Randomized dynamics travel with the episode as `info["dynamics"]`: a dict of
MjModel field name -> this episode's value, which both physics backends write
into their model on every step (the MuJoCo C batch into per-simulation model
fields, MJX into a vmapped `mjx.Model`).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import mujoco

# the config fields of randomized dynamics
DYNAMICS_OPTIONS = ("mass_scale", "damping_scale", "armature_scale", "gain_scale")
OBS_NOISE_KEYS = ("qpos", "qvel", "target", "obstacles")


def check_range(name: str, r: Any) -> tuple[float, float] | None:
    """A multiplier range [lo, hi] as floats (None: not randomized)."""
    if r is None:
        return None
    r = tuple(float(x) for x in r)
    if len(r) != 2 or not 0.0 < r[0] <= r[1]:
        raise ValueError(f"{name}={list(r)}: need [lo, hi] with 0 < lo <= hi")
    return r


class Dynamics:
    """Per-episode model fields for the randomizations a config switches on."""

    def __init__(self, model: mujoco.MjModel, config: Any):
        self.ranges = {k: check_range(k, getattr(config, k)) for k in DYNAMICS_OPTIONS}
        # only bodies moved by a joint (the links) have their mass randomized;
        # the world and the obstacle mocap bodies keep theirs
        self._links = jnp.asarray(model.body_dofnum > 0)
        self._mass = jnp.asarray(model.body_mass, jnp.float32)
        self._inertia = jnp.asarray(model.body_inertia, jnp.float32)
        self._damping = jnp.asarray(model.dof_damping, jnp.float32)
        self._armature = jnp.asarray(model.dof_armature, jnp.float32)
        self._gainprm = jnp.asarray(model.actuator_gainprm, jnp.float32)
        self._biasprm = jnp.asarray(model.actuator_biasprm, jnp.float32)

    @property
    def enabled(self) -> bool:
        return any(r is not None for r in self.ranges.values())

    def nominal(self) -> dict[str, jax.Array]:
        """The unrandomized values of every field `sample` may return."""
        return {
            "body_mass": self._mass,
            "body_inertia": self._inertia,
            "dof_damping": self._damping,
            "dof_armature": self._armature,
            "actuator_gainprm": self._gainprm,
            "actuator_biasprm": self._biasprm,
        }

    def sample(self, key: jax.Array) -> dict[str, jax.Array]:
        """Model fields of one episode, with a multiplier per link / joint / actuator."""
        k_mass, k_damp, k_arm, k_gain = jax.random.split(key, 4)
        out: dict[str, jax.Array] = {}

        def draw(k, shape, r):
            return jax.random.uniform(k, shape, minval=r[0], maxval=r[1])

        if (r := self.ranges["mass_scale"]) is not None:
            # mass and inertia together: a denser link, not a different shape
            s = jnp.where(self._links, draw(k_mass, self._mass.shape, r), 1.0)
            out["body_mass"] = self._mass * s
            out["body_inertia"] = self._inertia * s[:, None]
        if (r := self.ranges["damping_scale"]) is not None:
            out["dof_damping"] = self._damping * draw(k_damp, self._damping.shape, r)
        if (r := self.ranges["armature_scale"]) is not None:
            out["dof_armature"] = self._armature * draw(k_arm, self._armature.shape, r)
        if (r := self.ranges["gain_scale"]) is not None:
            # a position servo's kp sits in gainprm[0] and, negated, in
            # biasprm[1]; both scale so it still servos to its target
            g = draw(k_gain, self._gainprm.shape[:1], r)
            out["actuator_gainprm"] = self._gainprm.at[:, 0].multiply(g)
            out["actuator_biasprm"] = self._biasprm.at[:, 1].multiply(g)
        return out


def check_delay(delay: Any) -> tuple[int, int]:
    """The delay range [lo, hi] in control steps, as ints."""
    lo, hi = (int(x) for x in delay)
    if not 0 <= lo <= hi:
        raise ValueError(f"env.robust.action_delay={[lo, hi]}: need 0 <= lo <= hi")
    return lo, hi


def delay_action(
    queue: jax.Array, action: jax.Array, delay: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """(applied action, new queue): the action commanded `delay` steps ago.

    `queue` (K, nu) holds the last K commanded actions, newest first; before
    an episode has K of its own the queue holds zeros (hold the target).
    """
    buf = jnp.concatenate([action[None], queue])
    return buf[delay], buf[:-1]


def check_obs_noise(noise: Any) -> dict[str, float]:
    """Every observation-noise std (0 for those `noise` leaves out)."""
    noise = dict(noise or {})
    bad = sorted(set(noise) - set(OBS_NOISE_KEYS))
    if bad:
        raise ValueError(f"unknown env.robust.obs_noise key(s) {bad}; valid: {', '.join(OBS_NOISE_KEYS)}")
    out = {k: float(noise.get(k, 0.0)) for k in OBS_NOISE_KEYS}
    if any(v < 0 for v in out.values()):
        raise ValueError(f"env.robust.obs_noise must be >= 0, got {out}")
    return out


def push_history(history: jax.Array, frame: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(stacked observation, new history) with `frame` the newest of k frames."""
    obs = jnp.concatenate([frame, history.ravel()])
    return obs, jnp.concatenate([frame[None], history[:-1]])


def noisy_inputs(
    noise: dict[str, float], key: jax.Array, qpos: jax.Array, qvel: jax.Array, target: jax.Array,
    obstacles: dict | None,
) -> tuple[jax.Array, jax.Array, jax.Array, dict | None]:
    """What a noisy sensor reports: joint angles, velocities, target and
    obstacle positions, each with Gaussian noise of its own std."""
    kq, kv, kt, ko = jax.random.split(key, 4)
    qpos = qpos + noise["qpos"] * jax.random.normal(kq, qpos.shape)
    qvel = qvel + noise["qvel"] * jax.random.normal(kv, qvel.shape)
    target = target + noise["target"] * jax.random.normal(kt, target.shape)
    if obstacles is not None:
        shift = noise["obstacles"] * jax.random.normal(ko, obstacles["center"].shape)
        obstacles = {**obstacles, "center": obstacles["center"] + shift}
    return qpos, qvel, target, obstacles
