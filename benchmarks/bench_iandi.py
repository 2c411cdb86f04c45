"""I&I adaptive hybrid force-motion control (Chapter 5): the vmapped random-plane robustness batch."""

from __future__ import annotations

import time

import jax

from benchmarks._util import QUICK, block


def bench_iandi_plane_batch():
    """``iandi_plane_batch_wall``: wall time [s] of the >= 1000-plane batch (6 s horizon at 1 ms, 3-DoF
    sensor, float32 unless x64 is enabled), after compilation; compile time reported separately."""
    from jaxaero.thesis import ch5

    n, t_final = (64, 1.0) if QUICK else (1000, 6.0)
    f = jax.jit(lambda k: ch5.robustness_batch(k, n, t_final=t_final, chunk=min(250, n)))
    t0 = time.perf_counter()
    block(f(jax.random.PRNGKey(0)))
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = block(f(jax.random.PRNGKey(1)))
    wall = time.perf_counter() - t0
    steps = n * round(t_final / 1e-3)
    return [
        ("iandi_plane_batch_wall", wall, f"s ({n} planes x {t_final:g} s)"),
        ("iandi_plane_batch_first_call", t_compile, "s (compile + run)"),
        ("iandi_plane_batch_throughput", steps / wall, "closed-loop steps/s"),
        ("iandi_plane_batch_diverged", float(out["diverged"].sum()), "runs"),
    ]
