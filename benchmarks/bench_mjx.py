"""MJX slung-load plant throughput next to the analytic full SLS model.

``mjx_sls_step_throughput``: plant steps per second of the MJX SLS (Gazebo bodies, PX4 mixer, motor
lag, per-rotor drag in wind; MuJoCo RK4, dt = 2 ms) for a vmapped batch, float32, ``lax.scan`` over
``K`` steps under one ``jit``. ``analytic_sls_step_throughput``: the same for (2.14) with RK4.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from benchmarks._util import QUICK, on_gpu, timeit


def _sizes():
    if QUICK:
        return 32, 20
    return (4096, 200) if on_gpu() else (256, 100)


def bench_mjx_sls_step_throughput():
    from jaxaero.models import sls
    from jaxaero.models.mjx import plant as P

    batch, K = _sizes()
    dt = 0.002
    pl = P.MJXSLSPlant(
        P.SLSBodyParams.gazebo(),
        P.RotorParams.iris(),
        actuation="px4",
        wind=jnp.array([0.0, 5.0, 0.0], jnp.float32),
        dt=dt,
    )
    p = sls.SLSParams.table_3_1().astype(jnp.float32)
    key = jax.random.PRNGKey(0)
    xa = jnp.zeros((batch, 16), jnp.float32).at[:, :5].set(0.1 * jax.random.normal(key, (batch, 5), jnp.float32))
    x0 = jax.vmap(pl.from_analytic)(xa).astype(jnp.float32)
    u = jnp.broadcast_to(sls.hover_input(p).astype(jnp.float32), (batch, 4))

    @jax.jit
    def run_mjx(x):
        def body(x, _):
            return jax.vmap(lambda xi, ui: pl.step(0.0, xi, ui, dt))(x, u), None

        return jax.lax.scan(body, x, None, length=K)[0]

    xa0 = xa

    @jax.jit
    def run_analytic(x):
        from jaxaero.sim import rk4_step

        f = lambda t, xi, ui: sls.full_dynamics(xi, ui, p)  # noqa: E731

        def body(x, _):
            return jax.vmap(lambda xi, ui: rk4_step(f, 0.0, xi, ui, dt))(x, u), None

        return jax.lax.scan(body, x, None, length=K)[0]

    t_m = timeit(run_mjx, x0, repeat=3)
    t_a = timeit(run_analytic, xa0, repeat=3)
    return [
        (f"mjx_sls_step_throughput[batch={batch}]", batch * K / t_m, "steps/s"),
        (f"analytic_sls_step_throughput[batch={batch}]", batch * K / t_a, "steps/s"),
    ]
