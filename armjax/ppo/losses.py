"""GAE and the clipped PPO objective, as pure functions over arrays."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gae(
    rewards: jax.Array,
    values: jax.Array,
    dones: jax.Array,
    truncations: jax.Array,
    final_values: jax.Array,
    last_value: jax.Array,
    gamma: float,
    lam: float,
) -> tuple[jax.Array, jax.Array]:
    """Generalized advantage estimates and value targets over a (T, N) rollout.

    `dones[t]` marks that the episode ended at step t (the next observation
    belongs to a new episode); `truncations[t]` that it ended by the time limit,
    in which case the return is bootstrapped from `final_values[t]`, the value
    of the episode's true last observation. Terminal steps bootstrap nothing.
    """
    next_values = jnp.concatenate([values[1:], last_value[None]], axis=0)
    not_done = 1.0 - dones
    deltas = rewards + gamma * (not_done * next_values + truncations * final_values) - values

    def backward(carry, x):
        delta, nd = x
        carry = delta + gamma * lam * nd * carry
        return carry, carry

    _, advantages = jax.lax.scan(
        backward, jnp.zeros_like(last_value), (deltas, not_done), reverse=True
    )
    return advantages, advantages + values


def ppo_loss_terms(
    new_logp: jax.Array,
    old_logp: jax.Array,
    advantages: jax.Array,
    new_values: jax.Array,
    old_values: jax.Array,
    returns: jax.Array,
    entropy: jax.Array,
    *,
    clip_eps: float,
    value_clip_eps: float | None,
    normalize_advantages: bool = True,
    per_head: bool = False,
) -> dict[str, jax.Array]:
    """The clipped surrogate, value loss and entropy, plus diagnostics.

    Log-probabilities and entropies are (B, heads). With `per_head=False` the
    heads' log-probabilities are summed into one ratio (the joint policy);
    with `per_head=True` each head gets its own clipped objective, summed.
    """
    if normalize_advantages:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    if not per_head:
        new_logp = new_logp.sum(-1, keepdims=True)
        old_logp = old_logp.sum(-1, keepdims=True)
    log_ratio = new_logp - old_logp
    ratio = jnp.exp(log_ratio)
    adv = advantages[:, None]
    surrogate = jnp.minimum(ratio * adv, jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps) * adv)
    policy_loss = -surrogate.sum(-1).mean()

    value_err = jnp.square(new_values - returns)
    if value_clip_eps is not None:
        clipped = old_values + jnp.clip(new_values - old_values, -value_clip_eps, value_clip_eps)
        value_err = jnp.maximum(value_err, jnp.square(clipped - returns))
    value_loss = 0.5 * value_err.mean()

    return {
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy": entropy.sum(-1).mean(),
        # k3 estimator (Schulman): unbiased, always ≥ 0
        "approx_kl": ((ratio - 1.0) - log_ratio).sum(-1).mean(),
        "clip_fraction": (jnp.abs(ratio - 1.0) > clip_eps).mean(),
    }
