"""Test configuration: control math is tested in float64; throughput paths cast to float32 explicitly."""

import os

os.environ.setdefault("JAXAERO_QUICK", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)


import pytest  # noqa: E402

#: XLA:CPU compile options for a test that compiles a large program only to check its values (not its speed):
#: LLVM optimisation off and the legacy fusion emitters (as jaxaero._xla does for the studies). Code generation
#: only: the same values to rounding, in a fraction of the compile time (the full-SLS QSF vmapped: 13 -> 4.5 s)
FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_cpu_use_fusion_emitters": False}


@pytest.fixture(scope="session")
def fast_jit():
    """``fast_jit(fun, **jit_kwargs)``: ``jax.jit`` with :data:`FAST_COMPILE` on the CPU backend (plain
    ``jax.jit`` elsewhere)."""
    opts = FAST_COMPILE if jax.default_backend() == "cpu" else {}

    def jit(fun, **kw):
        return jax.jit(fun, compiler_options=dict(opts), **kw)
    return jit


@pytest.fixture(autouse=True)
def _x64_stays_on():
    """Every test must leave float64 on: a test that turns it off (even in a ``finally``) silently
    runs every later test of its xdist worker in float32, where the control-math tolerances fail far
    from the culprit.  Restore it and fail the test that leaked."""
    yield
    if not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)
        pytest.fail("this test left jax_enable_x64 off; restore the previous value instead")
