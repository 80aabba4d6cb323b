"""Running mean and variance (Chan/Welford parallel update), psum-able across devices."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


CLIP = 10.0  # normalized observations are clipped to ±CLIP


@struct.dataclass
class RunningStats:
    count: jax.Array
    mean: jax.Array
    # sum of squared deviations from the mean
    m2: jax.Array

    @classmethod
    def zeros(cls, size: int) -> "RunningStats":
        return cls(count=jnp.zeros(()), mean=jnp.zeros(size), m2=jnp.zeros(size))

    @property
    def var(self) -> jax.Array:
        return self.m2 / jnp.maximum(self.count, 1.0)

    @property
    def std(self) -> jax.Array:
        return jnp.sqrt(self.var + 1e-8)

    def update(self, batch: jax.Array, axis_name: str | None = None) -> "RunningStats":
        """Folds in a batch (..., size); with `axis_name`, the batches of all devices."""
        x = batch.reshape(-1, batch.shape[-1]).astype(jnp.float32)
        n = jnp.asarray(x.shape[0], jnp.float32)
        total = x.sum(0)
        if axis_name is not None:
            n = jax.lax.psum(n, axis_name)
            total = jax.lax.psum(total, axis_name)
        batch_mean = total / n
        sq = jnp.square(x - batch_mean).sum(0)
        if axis_name is not None:
            sq = jax.lax.psum(sq, axis_name)
        count = self.count + n
        delta = batch_mean - self.mean
        mean = self.mean + delta * n / count
        m2 = self.m2 + sq + jnp.square(delta) * self.count * n / count
        return RunningStats(count=count, mean=mean, m2=m2)

    def normalize(self, x: jax.Array, clip: float = CLIP) -> jax.Array:
        # before any data, pass observations through unchanged
        z = jnp.where(self.count > 0, (x - self.mean) / self.std, x)
        return jnp.clip(z, -clip, clip)
