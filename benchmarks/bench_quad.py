"""Throughput of the Chapter 6 quadrotor discretisation (6.24) in float32.

Where the time goes (measured on the 2-core CPU, see BENCHMARKS.md): a naive ``vmap`` over (B, 12)
states inside a per-step ``lax.scan`` pays a loop trip, gather/scatter of the 12 columns and a
concatenate per step. The fast path (:func:`jaxaero.models.quadrotor.rollout_state_major`) keeps the
batch state-major ``(12, B)`` so every line of (6.24) is one contiguous vector op over B, computes
sin/cos of (phi, theta, psi) once per step and shares them between ``R n3`` and ``W(eta)``, uses one
W product for ``W (omega dt + omega_dot dt^2 / 2)``, and unrolls ``fuse`` steps per scan iteration so
XLA fuses them into one loop body. ``quad_step_throughput`` reports the best over batch sizes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from benchmarks._util import QUICK, on_gpu, timeit
from jaxaero.models import quadrotor as quad


def _inputs(B, dtype=jnp.float32):
    key = jax.random.PRNGKey(0)
    S = 0.1 * jax.random.normal(key, (12, B), dtype)
    U = jnp.zeros((4, B), dtype).at[0].set(4.905).at[1:].set(1e-3)
    return S, U


def _fast(B, n_steps, fuse):
    P = quad.QuadParams.section_6_3_1()
    f = jax.jit(lambda S, U: quad.rollout_state_major(S, U, P, n_steps, fuse=fuse))
    S, U = _inputs(B)
    t = timeit(f, S, U, repeat=3)
    return B * n_steps / t


def _naive(B, n_steps):
    P = quad.QuadParams.section_6_3_1()
    stepv = jax.vmap(lambda s, u: quad.step(s, u, P))

    def run(S, U):
        return jax.lax.scan(lambda s, _: (stepv(s, U), None), S, None, length=n_steps)[0]

    S, U = _inputs(B)
    t = timeit(jax.jit(run), S.T, U.T, repeat=3)
    return B * n_steps / t


def bench_quad_step_throughput():
    if on_gpu():
        sizes = [2**20, 2**22, 2**24] if not QUICK else [2**18]
        n_steps, fuses = 1000, [10, 50]
    else:
        sizes = [2**10, 2**12, 2**14] if not QUICK else [2**10]
        n_steps, fuses = (1000 if not QUICK else 100), [10, 20]
    best, best_cfg = 0.0, None
    for B in sizes:
        for fuse in fuses:
            r = _fast(B, n_steps, fuse)
            if r > best:
                best, best_cfg = r, (B, fuse)
    naive = _naive(sizes[0], n_steps)
    return [
        ("quad_step_throughput", best, "steps/s"),
        ("quad_step_throughput_best_batch", best_cfg[0], "envs"),
        ("quad_step_throughput_best_fuse", best_cfg[1], "steps/iter"),
        ("quad_step_throughput_naive_vmap_scan", naive, "steps/s"),
    ]
