"""Traced programs kept beside the compile cache (`armjax.compile_cache.trace`):
loaded by a later start with the same key, traced again for any other, and
a file that cannot be used costs a trace, never a wrong program."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from armjax import compile_cache
from armjax.compile_cache import trace

ARGS = ({"w": jax.ShapeDtypeStruct((3, 2), jnp.float32)}, jax.ShapeDtypeStruct((2,), jnp.float32))


def _counted():
    calls = []

    def fn(params, x):
        calls.append(1)  # runs only while tracing
        return {"y": params["w"] @ x, "n": jnp.sum(x)}

    return fn, calls


def _stored(tmp_path):
    return list((tmp_path / compile_cache.PROGRAMS).rglob("*.bin"))


def test_a_second_trace_of_the_same_key_loads_the_stored_program(tmp_path):
    fn, calls = _counted()
    first = trace(fn, ARGS, name="f", key="k", folder=str(tmp_path))
    again = trace(fn, ARGS, name="f", key="k", folder=str(tmp_path))
    assert len(calls) == 1 and len(_stored(tmp_path)) == 1
    params, x = {"w": jnp.arange(6.0).reshape(3, 2)}, jnp.array([1.0, -2.0])
    want = fn(params, x)
    for traced in (first, again):
        got = traced.compile()(params, x)
        assert jax.tree.structure(got) == jax.tree.structure(want)
        assert all(jax.tree.leaves(jax.tree.map(np.array_equal, got, want)))
    assert jax.tree.structure(again.out_shapes()) == jax.tree.structure(want)


def test_another_key_other_shapes_or_no_folder_trace_again(tmp_path):
    fn, calls = _counted()
    trace(fn, ARGS, name="f", key="k", folder=str(tmp_path))
    trace(fn, ARGS, name="f", key="other", folder=str(tmp_path))
    wider = ({"w": jax.ShapeDtypeStruct((3, 4), jnp.float32)}, jax.ShapeDtypeStruct((4,), jnp.float32))
    trace(fn, wider, name="f", key="k", folder=str(tmp_path))  # the same key, other arguments: not loaded
    trace(fn, ARGS, name="f", key=None, folder=str(tmp_path))
    trace(fn, ARGS, name="f", key="k", folder=None)
    assert len(calls) == 5


def test_a_torn_stored_program_is_traced_again_and_written_whole(tmp_path):
    fn, calls = _counted()
    trace(fn, ARGS, name="f", key="k", folder=str(tmp_path))
    (path,) = _stored(tmp_path)
    whole = path.read_bytes()
    path.write_bytes(whole[: len(whole) // 2])
    traced = trace(fn, ARGS, name="f", key="k", folder=str(tmp_path))
    assert len(calls) == 2 and len(path.read_bytes()) > len(whole) // 2
    trace(fn, ARGS, name="f", key="k", folder=str(tmp_path))  # the file written anew is whole
    assert len(calls) == 2
    assert float(traced.compile()({"w": jnp.ones((3, 2))}, jnp.ones(2))["n"]) == 2.0


def test_a_folder_that_refuses_the_program_is_one_warning(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    fn, _ = _counted()
    traced = trace(fn, ARGS, name="f", key="k", folder=str(blocker))
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "warning:" in err and "the next start traces it again" in err
    assert float(traced.compile()({"w": jnp.ones((3, 2))}, jnp.ones(2))["n"]) == 2.0


def test_donated_arguments_are_given_to_the_result(tmp_path):
    traced = trace(lambda x: x + 1, (jax.ShapeDtypeStruct((4,), jnp.float32),), name="g", key="k",
                   folder=str(tmp_path), donate=True)
    x = jnp.zeros(4)
    assert np.array_equal(traced.compile()(x), np.ones(4))
    if jax.default_backend() != "cpu":  # XLA:CPU ignores donation
        assert x.is_deleted()


def test_the_code_fingerprint_covers_the_sources_and_the_trace_flags():
    before = compile_cache.code_fingerprint()
    assert compile_cache.code_fingerprint() == before
    with jax.numpy_rank_promotion("raise"):
        assert compile_cache.code_fingerprint() != before


def test_a_program_jax_export_refuses_is_one_warning_and_runs_unkept(tmp_path, capsys):
    def with_callback(x):  # a host callback holds this process's Python: no export can keep it
        return jax.pure_callback(lambda v: np.asarray(v) * 2, jax.ShapeDtypeStruct((2,), jnp.float32), x)

    traced = trace(with_callback, (jax.ShapeDtypeStruct((2,), jnp.float32),), name="cb", key="k",
                   folder=str(tmp_path))
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "program cb cannot be kept" in err and "traced on every start" in err
    assert not _stored(tmp_path)
    assert np.array_equal(traced.compile()(jnp.array([1.0, 2.0])), [2.0, 4.0])


def test_an_error_in_the_traced_code_is_raised_as_it_is(tmp_path, capsys):
    def broken(x):
        raise ValueError("shapes (3,) and (2,) do not match")

    with pytest.raises(ValueError, match="do not match"):
        trace(broken, (jax.ShapeDtypeStruct((2,), jnp.float32),), name="b", key="k", folder=str(tmp_path))
    assert capsys.readouterr().err == ""
