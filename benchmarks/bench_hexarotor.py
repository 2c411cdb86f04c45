"""Throughput of the tilted hexarotor (2.23)-(2.24) in float32, vmapped over a batch.

``hexarotor_step_throughput``: one RK4 step (4 evaluations of the 12-state rigid body driven by six
rotor speeds through the 6x6 allocation, A6 precomputed) per env, ``jax.vmap`` over B envs inside a
``lax.scan`` over steps; best over batch sizes. ``hexarotor_closed_loop_step_throughput``: the same with
the SE(3) controller (5.85*)-(5.88) and the prioritized allocation (a 6x6 solve per group) evaluated every
step, i.e. the cost of one step of the Fig. 5.10 rollout.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from benchmarks._util import QUICK, on_gpu, timeit
from jaxaero import sim
from jaxaero.control import se3
from jaxaero.models import hexarotor as hx
from jaxaero.models import rotations as rot

DT = 1e-3


def _f32(tree):
    return jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float32), tree)


def _states(B):
    key = jax.random.PRNGKey(0)
    return 0.1 * jax.random.normal(key, (B, 12), jnp.float32)


def _open_loop(B, n_steps):
    P = _f32(hx.HexarotorParams.tarot680())
    A6 = hx.allocation_matrix(P)
    Om = jnp.broadcast_to(hx.hover_rotor_speeds(P), (B, 6)) * 1.001

    def f(t, x, om):
        return hx.dynamics(x, A6 @ (om * om), P)

    step = jax.vmap(lambda x, om: sim.rk4_step(f, 0.0, x, om, jnp.float32(DT)))

    def run(X, Om):
        return jax.lax.scan(lambda X, _: (step(X, Om), None), X, None, length=n_steps)[0]

    t = timeit(jax.jit(run), _states(B), Om, repeat=3)
    return B * n_steps / t


def _closed_loop(B, n_steps):
    P = _f32(hx.HexarotorParams.tarot680())
    G = _f32(se3.SE3Gains.table_5_2())
    A6 = hx.allocation_matrix(P)
    ctrl = se3.fully_actuated_se3(P, G)
    z = jnp.zeros(3, jnp.float32)
    p_d = jnp.array([1.0, 2.0, 3.0], jnp.float32)
    R_d = rot.euler_to_R(jnp.array([0.1, 0.2, 0.3], jnp.float32))

    def f(t, x, om):
        return hx.dynamics(x, A6 @ (om * om), P)

    def one(x):
        om = hx.allocate(ctrl(x, p_d, z, z, R_d, z, z), P, "prioritized")[0]
        return sim.rk4_step(f, 0.0, x, om, jnp.float32(DT))

    step = jax.vmap(one)

    def run(X):
        return jax.lax.scan(lambda X, _: (step(X), None), X, None, length=n_steps)[0]

    t = timeit(jax.jit(run), _states(B), repeat=3)
    return B * n_steps / t


def bench_hexarotor_step_throughput():
    if on_gpu():
        sizes = [2**16, 2**18, 2**20] if not QUICK else [2**14]
        n_steps = 200 if not QUICK else 20
    else:
        sizes = [2**8, 2**10, 2**12] if not QUICK else [2**8]
        n_steps = 200 if not QUICK else 20
    best, best_B = 0.0, None
    for B in sizes:
        r = _open_loop(B, n_steps)
        if r > best:
            best, best_B = r, B
    best_cl, best_cl_B = 0.0, None
    for B in sizes[:2]:
        r = _closed_loop(B, n_steps)
        if r > best_cl:
            best_cl, best_cl_B = r, B
    return [
        ("hexarotor_step_throughput", best, "steps/s"),
        ("hexarotor_step_throughput_best_batch", best_B, "envs"),
        ("hexarotor_closed_loop_step_throughput", best_cl, "steps/s"),
        ("hexarotor_closed_loop_step_throughput_best_batch", best_cl_B, "envs"),
    ]
