"""`ArmTrack`: track a planned trajectory, the bottom layer of the
planner-guided stack.

A reach task whose scenes come from a bank planned ahead (`bank.py`)
instead of being drawn: its plan part, `Tracking`, plays the bank's scenes,
shows the policy the next few joint targets of the plan relative to where
it commands the arm, adds the plan's own increment to the policy's action
(`track.feedforward`), and pays for staying on the plan and for progress
along it; reaching the target and never colliding are paid as in the reach
task. The reference is the plan at the episode's clock: after a push the
arm is behind it, and the features say by how much, so the policy learns to
catch up, not to replay the plan's increments.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from armjax.envs.reach import ArmReach
from armjax.envs.reach.plan import Sample
from armjax.envs.track import bank as bank_lib
from armjax.envs.track.config import ArmTrackConfig, TrackConfig


class Tracking:
    """The plan part of a tracking task (`armjax.envs.reach.plan`'s methods):
    one bank's scenes and plans, for an arm moving `step_size` per unit of action."""

    def __init__(self, config: TrackConfig, bank: bank_lib.Bank, step_size: jax.Array, scales: dict[str, float]):
        self.config, self.bank, self.step_size, self.scales = config, bank, step_size, scales
        self.terms_on = tuple(k for k in ("tracking", "progress") if scales[k])
        self.command = self._feedforward if config.feedforward else self._policy_alone

    def draw(self, keys: tuple, task: dict, scene: jax.Array | None, sample: Sample) -> tuple:
        """Scene `scene` of the bank (default: one drawn from the first key)."""
        index = jax.random.randint(keys[0], (), 0, self.bank.size) if scene is None else scene
        qpos, target, goal_q, obstacles = bank_lib.scene(self.bank, index)
        return qpos, target, goal_q, obstacles, {"scene": index, "progress": jnp.zeros(())}

    def sizes(self, nu: int) -> dict[str, int]:
        return {"plan": nu * len(self.config.lookahead), "plan_left": 1}

    def features(self, info: dict, ctrl: jax.Array) -> list[jax.Array]:
        return bank_lib.features(self.bank, info["scene"], info["step"], ctrl, self.step_size,
                                 self.config.lookahead)

    def _policy_alone(self, applied: jax.Array, info: dict, ctrl: jax.Array) -> jax.Array:
        return applied

    def _feedforward(self, applied: jax.Array, info: dict, ctrl: jax.Array) -> jax.Array:
        """The policy's share of `applied` plus the action that puts the targets on the plan."""
        c, scene, step = self.config, info["scene"], info["step"]
        share = bank_lib.residual_share(self.bank, scene, step, c.fade, c.residual)
        ff = bank_lib.feedforward(self.bank, scene, step, ctrl, self.step_size)
        return jnp.clip(share * applied + ff, -1.0, 1.0)

    def terms(self, qpos: jax.Array, info: dict, step: jax.Array) -> dict[str, jax.Array]:
        """The plan's terms, times their scales; updates info["progress"]."""
        gap = jnp.linalg.norm(qpos - bank_lib.reference(self.bank, info["scene"], step))
        progress = bank_lib.progress(self.bank, info["scene"], qpos)
        advanced, info["progress"] = progress - info["progress"], progress
        terms = {"tracking": gap, "progress": advanced}
        return {k: v * self.scales[k] for k, v in terms.items() if k in self.terms_on}


class ArmTrack(ArmReach):
    """`arm_track`, `arm_track_workspace`: a reach task that follows a plan."""

    config: ArmTrackConfig

    def _plan(self, config: ArmTrackConfig) -> Tracking:
        if config.track.bank is None:
            raise ValueError("env.track.bank is null: a tracking task plays the scenes of a bank; plan one with "
                             "`python -m armjax plan bank -o <file>` and set env.track.bank=<file>")
        bank = bank_lib.load_bank(config.track.bank, self.model.nq, self.obstacle_slots, self.has_obstacles)
        return Tracking(config.track, bank, self.step_size, self.reward_scales)

    @property
    def bank(self) -> bank_lib.Bank:
        """The planned scenes this task plays."""
        return self.plan.bank
