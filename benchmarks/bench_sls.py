"""Throughput of the slung-load models (jaxaero.models.sls) under RK4, float32.

``sls_full_step_throughput``: RK4 steps/s of :func:`sls.full_dynamics` (16 states, 4 evaluations per
step), ``jax.vmap`` over a batch of states with ``lax.scan`` over steps inside one ``jit``; best over a
few batch sizes. ``sls_outer_step_throughput``: the same for :func:`sls.outer_dynamics` (10 states).
The plant is evaluated through the public API (no hand-fused batch code): this is the rate a
controller/Monte-Carlo study gets from the model as written. Inputs are held constant (hover thrust
plus small torques) so the measured time is the model, not a controller.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from benchmarks._util import QUICK, on_gpu, timeit
from jaxaero import sim
from jaxaero.models import sls

DT = 1e-3


def _batch(B, n, dtype=jnp.float32):
    key = jax.random.PRNGKey(0)
    return 0.1 * jax.random.normal(key, (B, n), dtype)


def _throughput(rhs, X, U, n_steps, unroll):
    step = jax.vmap(lambda x, u: sim.rk4_step(rhs, 0.0, x, u, DT))

    @jax.jit
    def run(X, U):
        return jax.lax.scan(lambda x, _: (step(x, U), None), X, None, length=n_steps, unroll=unroll)[0]

    t = timeit(run, X, U, repeat=3)
    return X.shape[0] * n_steps / t


def _sizes():
    if on_gpu():
        return ([2**16, 2**18, 2**20] if not QUICK else [2**14]), (1000 if not QUICK else 100)
    return ([2**8, 2**10, 2**12] if not QUICK else [2**8]), (200 if not QUICK else 20)


def _best(rhs, n, u0):
    sizes, n_steps = _sizes()
    best, best_cfg = 0.0, None
    for B in sizes:
        X = _batch(B, n)
        U = jnp.broadcast_to(u0, (B, u0.shape[0]))
        for unroll in (1, 4):
            r = _throughput(rhs, X, U, n_steps, unroll)
            if r > best:
                best, best_cfg = r, (B, unroll)
    return best, best_cfg


def _rows(name, rhs, n_state, u0):
    """The best throughput of ``rhs`` over the batch sizes and unrolls of :func:`_best`, as result rows."""
    best, (B, unroll) = _best(rhs, n_state, u0)
    return [
        (name, best, "steps/s"),
        (f"{name}_best_batch", B, "envs"),
        (f"{name}_best_unroll", unroll, "steps/iter"),
    ]


def bench_sls_full_step_throughput():
    p = sls.SLSParams.table_3_1().astype(jnp.float32)
    u0 = (sls.hover_input(p) + jnp.array([0.0, 1e-3, -1e-3, 1e-3])).astype(jnp.float32)
    return _rows("sls_full_step_throughput", lambda t, x, u: sls.full_dynamics(x, u, p), 16, u0)


def bench_sls_outer_step_throughput():
    p = sls.SLSParams.table_3_1().astype(jnp.float32)
    F0 = (sls.hover_force(p) + jnp.array([0.1, -0.1, 0.0])).astype(jnp.float32)
    return _rows("sls_outer_step_throughput", lambda t, x, F: sls.outer_dynamics(x, F, p), 10, F0)
