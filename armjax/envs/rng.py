"""The environments' random numbers: JAX's threefry, written out in full.

JAX lowers its threefry hash to a five-trip `while` loop on the CPU (it is
unrolled on accelerators). XLA:CPU runs every trip as a few tiny kernels, and
a control step in which some episodes reset makes a dozen small draws, each
its own loop. This module defines the same hash as a PRNG implementation for
`jax.random`, unrolled on every backend, so the environments get exactly the
keys and bits of JAX's default `threefry2x32` (the same episodes and scenes),
while the rest of the program (the trainer's draws) keeps JAX's own lowering.

Written out, the hash is twenty rounds of cheap integer ops, and XLA fuses
cheap producers into every consumer, recomputing them per consumer element:
an obstacle candidate's centre feeds a clearance to every arm link, so the
candidates were hashed six times over (`maximum_divide_fusion` kernels of
~0.6 ms a control step). `_materialized` ends each hash with an identity
gather, which XLA counts as expensive and does not duplicate; the optimization
barrier that would say this directly is dropped by XLA:CPU.

Environment keys are stored raw (`uint32[2]`, as `jax.random.PRNGKey` makes
them); `typed` wraps one for the `jax.random` functions, `split` splits raw
keys to raw keys.
"""

from __future__ import annotations

import jax
import jax.extend.random
import jax.numpy as jnp
import numpy as np

_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))


def _rotl(x: jax.Array, r: int) -> jax.Array:
    return (x << np.uint32(r)) | (x >> np.uint32(32 - r))


def threefry2x32(key: jax.Array, x0: jax.Array, x1: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Threefry-2x32, 20 rounds (Salmon et al. 2011): two uint32 words per counter pair."""
    ks = (key[0], key[1], key[0] ^ key[1] ^ np.uint32(0x1BD11BDA))
    x0, x1 = x0 + ks[0], x1 + ks[1]
    for i in range(5):
        for r in _ROTATIONS[i % 2]:
            x0 = x0 + x1
            x1 = _rotl(x1, r) ^ x0
        x0 = x0 + ks[(i + 1) % 3]
        x1 = x1 + ks[(i + 2) % 3] + np.uint32(i + 1)
    return x0, x1


def _counters(shape: tuple[int, ...]) -> tuple[jax.Array, jax.Array]:
    """The row-major index of every element, as (high, low) uint32 words."""
    size = int(np.prod(shape, dtype=np.int64))
    if size >= 2**32:
        raise ValueError(f"{size} random values in one draw; at most 2**32 - 1")
    low = jnp.arange(size, dtype=jnp.uint32).reshape(shape)
    return jnp.zeros(shape, jnp.uint32), low


def _seed(seed: jax.Array) -> jax.Array:
    seed = jnp.asarray(seed)
    high = (seed >> 32) if seed.dtype.itemsize == 8 else jnp.zeros_like(seed)
    return jnp.stack([high.astype(jnp.uint32), (seed & 0xFFFFFFFF).astype(jnp.uint32)])


def _materialized(x: jax.Array) -> jax.Array:
    """`x`, computed once: an identity gather is a fusion boundary XLA keeps."""
    flat = x.reshape(-1)
    return flat[np.arange(flat.size)].reshape(x.shape)


def _split(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    return _materialized(jnp.stack(threefry2x32(key, *_counters(shape)), axis=-1))


def _fold_in(key: jax.Array, data: jax.Array) -> jax.Array:
    zero = jnp.zeros((1,), jnp.uint32)
    a, b = threefry2x32(key, zero, jnp.asarray(data, jnp.uint32).reshape(1))
    return _materialized(jnp.concatenate([a, b]))


def _random_bits(key: jax.Array, bit_width: int, shape: tuple[int, ...]) -> jax.Array:
    a, b = threefry2x32(key, *_counters(shape))
    if bit_width == 64:
        bits = (a.astype(jnp.uint64) << np.uint64(32)) | b.astype(jnp.uint64)
    else:
        bits = (a ^ b).astype(jnp.dtype(f"uint{bit_width}"))
    return _materialized(bits)


UNROLLED_THREEFRY = jax.extend.random.define_prng_impl(
    key_shape=(2,),
    seed=_seed,
    split=_split,
    random_bits=_random_bits,
    fold_in=_fold_in,
    name="armjax_threefry2x32",
    tag="aj",
)


def typed(key: jax.Array) -> jax.Array:
    """A raw environment key (`uint32[..., 2]`) as a `jax.random` key of this implementation."""
    return jax.random.wrap_key_data(key, impl=UNROLLED_THREEFRY)


def raw(key: jax.Array) -> jax.Array:
    """A typed key's `uint32[..., 2]` data, for storing in env state."""
    return jax.random.key_data(key)


def split(key: jax.Array, num: int = 2) -> jax.Array:
    """`jax.random.split` of a raw key, to `num` raw keys (the same values)."""
    return raw(jax.random.split(typed(key), num))
