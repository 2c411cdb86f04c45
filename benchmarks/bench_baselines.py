"""Cost of the baseline controllers in float32: the slung-load GC, Lee SE(3), the PX4 cascade.

* ``gc_eval_*``: one GC evaluation (flatness map by ``jet`` to order 6 + the three loops), jitted,
  single state and vmapped over a batch of states.
* ``gc_rollout_*``: closed-loop rollouts of the Section 3.2 ``stab_222`` study on the full 16-state
  SLS (RK4, dt = 2 ms, control 4 ms), vmapped over initial load positions; reported as simulated
  plant steps per second and rollouts per second.
* ``se3_rollout`` / ``px4_rollout``: the Chapter 6 quadrotor (6.24) at dt = 1 ms under Lee SE(3)
  control (position hover from [1, 1, 0]) and under the PX4 attitude cascade + Iris chain (attitude
  step), vmapped over a batch.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks._util import QUICK, on_gpu, timeit
from jaxaero import sim, trajectories as tr
from jaxaero.control import geometric as G
from jaxaero.control import px4
from jaxaero.models import quadrotor as quad
from jaxaero.models import sls

F32 = jnp.float32


def _sls_setup():
    p = sls.SLSParams.table_3_1().astype(F32)
    m = G.SLSGCModel.from_sls(sls.SLSParams.table_3_1())
    from jaxaero.thesis import ch3_gc  # noqa: PLC0415

    gains = ch3_gc.gc_gains(ch3_gc.GC_TUNED)
    m = jax.tree_util.tree_map(lambda v: jnp.asarray(v, F32), m)
    gains = jax.tree_util.tree_map(lambda v: jnp.asarray(v, F32), gains)
    return p, m, gains


def bench_gc_eval():
    p, m, gains = _sls_setup()
    ctrl = G.sls_geometric_controller(m, gains, tr.figure8_sls)
    one = jax.jit(lambda t, x: ctrl.update(t, x, ())[0])
    x = jnp.zeros(16, F32).at[0:3].set(jnp.array([0.1, -0.2, -8.9], F32))
    t1 = timeit(one, jnp.float32(1.0), x, repeat=5, number=20)
    B = (2**16 if on_gpu() else 2**10) if not QUICK else 64
    xs = x + 0.01 * jax.random.normal(jax.random.PRNGKey(0), (B, 16), F32)
    many = jax.jit(jax.vmap(lambda xx: ctrl.update(jnp.float32(1.0), xx, ())[0]))
    tB = timeit(many, xs, repeat=3)
    return [("gc_eval_single_latency", t1 * 1e6, "us"), (f"gc_eval_batch{B}_throughput", B / tB, "evals/s")]


def bench_gc_rollout():
    p, m, gains = _sls_setup()
    ctrl = G.sls_geometric_controller(m, gains, tr.setpoint([0.0, 0.0, 0.0, 0.0]))
    T = 20.0 if not QUICK else 1.0
    dt, cdt = 2e-3, 4e-3
    plant = lambda t, x, u: sls.full_dynamics(x, u, p)
    B = (4096 if on_gpu() else 32) if not QUICK else 4
    p0 = jax.random.uniform(jax.random.PRNGKey(1), (B, 3), F32, -2.0, 2.0)
    X0 = jnp.zeros((B, 16), F32).at[:, 0:3].set(p0)
    run = jax.jit(jax.vmap(lambda x0: sim.simulate(plant, ctrl, x0, T, dt, control_dt=cdt).x_final))
    t = timeit(run, X0, repeat=2)
    steps = B * int(round(T / dt))
    out = np.asarray(run(X0))
    ok = float(np.mean(np.isfinite(out).all(axis=1)))
    return [
        (f"gc_rollout_stab_B{B}_plant_steps", steps / t, "steps/s"),
        (f"gc_rollout_stab_B{B}_rollouts", B / t, "rollouts/s"),
        (f"gc_rollout_stab_B{B}_finite_fraction", ok, "fraction"),
    ]


def bench_quad_baselines():
    P = quad.QuadParams.section_6_3_1().__class__(m=0.5, g=9.81, J=jnp.asarray([0.0135, 0.0135, 0.024], F32))
    plant = sim.DiscretePlant(lambda t, x, u, dt: quad.step(x, u, P, dt))
    T = 10.0 if not QUICK else 0.5
    B = (4096 if on_gpu() else 64) if not QUICK else 4
    m = G.QuadSE3Model(m=0.5, J=(0.0135, 0.0135, 0.024), g=9.81)
    g = G.SE3Gains.from_bandwidths(m)
    m = jax.tree_util.tree_map(lambda v: jnp.asarray(v, F32), m)
    g = jax.tree_util.tree_map(lambda v: jnp.asarray(v, F32), g)
    se3 = G.se3_controller(m, g, tr.setpoint([0.0, 0.0, 0.0, 0.0]))
    X0 = jnp.zeros((B, 12), F32).at[:, 0:3].set(jax.random.uniform(jax.random.PRNGKey(2), (B, 3), F32, -1.0, 1.0))
    run = jax.jit(jax.vmap(lambda x0: sim.simulate(plant, se3, x0, T, 1e-3).x_final))
    t_se3 = timeit(run, X0, repeat=2)
    chain = px4.QuadRotorChain()
    sp = px4.euler_setpoint(jnp.array([0.2, -0.1, 0.5], F32), jnp.float32(0.5 * 9.81 / 20.0))
    casc = px4.px4_attitude_controller(lambda t, y: sp, chain=chain, dt=4e-3)
    runp = jax.jit(jax.vmap(lambda x0: sim.simulate(plant, casc, x0, T, 1e-3, control_dt=4e-3).x_final))
    t_px4 = timeit(runp, X0, repeat=2)
    steps = B * int(round(T / 1e-3))
    return [
        (f"se3_rollout_B{B}_plant_steps", steps / t_se3, "steps/s"),
        (f"px4_cascade_rollout_B{B}_plant_steps", steps / t_px4, "steps/s"),
    ]
