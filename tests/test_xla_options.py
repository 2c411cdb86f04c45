"""jaxaero._xla.jit: jax.jit with XLA:CPU compile options for the studies' programs."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import _xla


def _rollout(x0):
    def body(x, _):
        x = x + 1e-2 * jnp.stack([x[1], -jnp.sin(x[0]) - 0.1 * x[1]])
        return x, x[0]

    xf, traj = jax.lax.scan(body, x0, None, length=500)
    return xf, jnp.max(jnp.abs(traj))


def test_agrees_with_jax_jit_to_rounding_and_is_deterministic(default_codegen_jit):
    f = jax.vmap(_rollout)
    x0 = jax.random.normal(jax.random.PRNGKey(0), (64, 2))
    ref = default_codegen_jit(f)(x0)  # what a user's jax.jit compiles (the suite's XLA_FLAGS overridden)
    got = _xla.jit(f)(x0)
    again = _xla.jit(f)(x0)
    for a, b, c in zip(jax.tree.leaves(ref), jax.tree.leaves(got), jax.tree.leaves(again)):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-12, atol=1e-12)
        assert np.array_equal(np.asarray(b), np.asarray(c))  # same options, same bits


@pytest.mark.skipif(jax.default_backend() != "cpu", reason="the options are applied on the CPU backend only")
def test_options_reach_the_compiler_and_an_unknown_option_falls_back(monkeypatch):
    f = jax.vmap(_rollout)
    x0 = jnp.ones((4, 2))
    # the option is really passed: a bogus one is rejected by XLA ...
    with pytest.raises(Exception):
        jax.jit(f, compiler_options={"xla_cpu_no_such_option_for_the_test": True})(x0)
    # ... and jaxaero._xla.jit then warns once and runs with jax.jit's defaults
    monkeypatch.setattr(_xla, "CPU_COMPILER_OPTIONS", {"xla_cpu_no_such_option_for_the_test": True})
    g = _xla.jit(f)
    with pytest.warns(RuntimeWarning, match="xla_cpu_no_such_option_for_the_test"):
        out = g(x0)
    np.testing.assert_allclose(np.asarray(out[0]), np.asarray(jax.jit(f)(x0)[0]), rtol=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        g(x0)  # no second warning


def test_errors_of_the_function_itself_are_not_swallowed():
    def bad(x):
        return x @ jnp.ones((3, 3))  # shape error at trace time

    with pytest.raises(TypeError):
        _xla.jit(bad)(jnp.ones((2, 2)))


def test_fast_false_is_plain_jit():
    f = jax.vmap(_rollout)
    g = _xla.jit(f, fast=False)
    assert not hasattr(g, "compiler_options")  # plain jax.jit
    if jax.default_backend() == "cpu":
        assert _xla.jit(f).compiler_options == _xla.CPU_COMPILER_OPTIONS
