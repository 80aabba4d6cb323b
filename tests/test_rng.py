"""The environments' unrolled threefry gives JAX's own threefry numbers."""

import jax
import numpy as np
import pytest

from armjax.envs import rng


@pytest.mark.parametrize("seed", [0, 42, 2**31 - 1])
def test_same_keys_and_numbers_as_jax_threefry(seed):
    key = jax.random.PRNGKey(seed)
    typed = rng.typed(key)
    np.testing.assert_array_equal(rng.split(key, 7), jax.random.split(key, 7))
    np.testing.assert_array_equal(rng.raw(jax.random.fold_in(typed, 3)), jax.random.fold_in(key, 3))
    for draw in (
        lambda k: jax.random.bits(k, (5, 3)),
        lambda k: jax.random.uniform(k, (16, 3), minval=-2.0, maxval=0.5),
        lambda k: jax.random.normal(k, (11,)),
        lambda k: jax.random.randint(k, (4,), 1, 4),
    ):
        np.testing.assert_array_equal(draw(typed), draw(key))


def test_batched_and_compiled_draws_match():
    keys = jax.random.split(jax.random.PRNGKey(1), 33)
    ours = jax.jit(jax.vmap(lambda k: jax.random.normal(rng.typed(k), (4, 3))))(keys)
    theirs = jax.jit(jax.vmap(lambda k: jax.random.normal(k, (4, 3))))(keys)
    np.testing.assert_array_equal(ours, theirs)
    np.testing.assert_array_equal(jax.jit(jax.vmap(rng.split))(keys), jax.vmap(jax.random.split)(keys))


def test_the_hash_is_unrolled_on_the_cpu():
    draw = jax.jit(lambda k: jax.random.uniform(rng.typed(k), (64,)))
    assert " while(" not in draw.lower(jax.random.PRNGKey(0)).compile().as_text()
