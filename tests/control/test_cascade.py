"""The multi-rate cascade composer and the Chapter 4 outer loop built on it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import sim, trajectories
from jaxaero.control import cascade, outer_loop, px4, qsf
from jaxaero.models import sls


def _counting_outer():
    """An outer loop whose set point is the time of its last update; its state counts the updates."""
    return sim.Controller(
        init=lambda x0: jnp.array(0), update=lambda t, y, n: (jnp.stack([jnp.asarray(t, y.dtype)]), n + 1, {})
    )


def _echo_inner():
    return cascade.InnerLoop(
        init=lambda x0: (), update=lambda t, y, sp, s: (jnp.concatenate([sp, jnp.stack([t])]), s, {})
    )


def test_outer_output_is_refreshed_every_n_inner_periods_and_held():
    c = cascade.cascade(_counting_outer(), _echo_inner(), outer_dt=0.02, inner_dt=0.004)
    tr = sim.simulate(lambda t, x, u: jnp.zeros(1), c, jnp.zeros(1), 0.2, 0.004, control_dt=0.004)
    t = np.asarray(tr.t)
    held = np.asarray(tr.u[:, 0])
    # refreshed at k = 0, 5, 10, ... (50 Hz over 250 Hz) and held in between
    np.testing.assert_allclose(held, t - np.mod(np.round(t / 0.004), 5) * 0.004, atol=1e-12)
    np.testing.assert_allclose(tr.u[:, 1], t, atol=1e-12)
    np.testing.assert_allclose(np.asarray(tr.aux["setpoint"])[:, 0], held, atol=1e-12)


def test_equal_rates_is_outer_then_inner_every_period():
    """With outer_dt == inner_dt the cascade is the plain composition u = inner(outer(y))."""
    outer = sim.Controller(init=lambda x0: jnp.zeros(()), update=lambda t, y, s: (-2.0 * y, s + y[0], {}))
    inner = cascade.InnerLoop(init=lambda x0: (), update=lambda t, y, sp, s: (sp - 0.5 * y, s, {}))
    c = cascade.cascade(outer, inner, outer_dt=0.01, inner_dt=0.01)
    f = lambda t, x, u: u  # noqa: E731
    a = sim.simulate(f, c, jnp.ones(2), 1.0, 0.01, control_dt=0.01)
    b = sim.simulate(f, lambda t, y: -2.5 * y, jnp.ones(2), 1.0, 0.01, control_dt=0.01)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-12)


def test_singular_flags_of_both_loops_are_combined():
    outer = sim.Controller(init=lambda x0: jnp.zeros(()), update=lambda t, y, s: (y, s, {"singular": t > 0.05}))
    inner = cascade.InnerLoop(
        init=lambda x0: (), update=lambda t, y, sp, s: (jnp.zeros_like(y), s, {"singular": t < 0.015})
    )
    c = cascade.cascade(outer, inner, outer_dt=0.02, inner_dt=0.01)
    tr = sim.simulate(lambda t, x, u: u, c, jnp.zeros(1), 0.1, 0.01, control_dt=0.01)
    t = np.asarray(tr.t)
    k = np.round(t / 0.01).astype(int)
    last_outer_t = (k - k % 2) * 0.01
    np.testing.assert_array_equal(np.asarray(tr.aux["singular"]), (last_outer_t > 0.05) | (t < 0.015))


@pytest.mark.parametrize("outer_dt, inner_dt", [(0.01, 0.004), (0.002, 0.004), (0.02, 0.0), (0.02, -0.004)])
def test_rates_that_do_not_divide_are_refused(outer_dt, inner_dt):
    with pytest.raises(ValueError, match="outer_dt|inner_dt"):
        cascade.cascade(_counting_outer(), _echo_inner(), outer_dt=outer_dt, inner_dt=inner_dt)


def test_attitude_controller_with_a_fixed_setpoint_is_the_loop_with_that_input():
    sp = px4.euler_setpoint(jnp.array([0.1, -0.05, 0.2]), 0.5)
    loop = px4.attitude_loop(dt=0.004)
    ctrl = px4.px4_attitude_controller(lambda t, y: sp, dt=0.004)
    y = jnp.zeros(12).at[3:6].set(jnp.array([0.02, 0.01, -0.1])).at[9:12].set(jnp.array([0.3, -0.2, 0.1]))
    s1, s2 = loop.init(y), ctrl.init(y)
    for k in range(5):
        u1, s1, _ = loop.update(0.004 * k, y, sp, s1)
        u2, s2, _ = ctrl.update(0.004 * k, y, s2)
        np.testing.assert_array_equal(u1, u2)


def test_outer_qsf_px4_holds_the_force_and_flies_the_load_to_the_setpoint():
    """The Chapter 4 cascade on the full 16-state plant (Table 4.1): the held set point is the outer QSF's
    force at each 50 Hz update, and the load converges horizontally from 1 m away (vertically the Iris
    chain's 20 N of thrust cannot carry Table 4.1's weight: the load sags, as the thesis's SITL shows)."""
    p = sls.SLSParams.table_4_1()
    oq = qsf.outer_loop_qsf(p, qsf.sls_outer_lqr_gain())
    ref = trajectories.setpoint([0.0, 0.0, 0.0])
    c = outer_loop.outer_qsf_px4(oq, ref, params=p)
    x0 = jnp.zeros(16).at[0:3].set(jnp.array([1.0, 0.5, -0.6]))
    tr = jax.jit(
        lambda x0: sim.simulate(lambda t, x, u: sls.full_dynamics(x, u, p), c, x0, 8.0, 1e-3, control_dt=0.004)
    )(x0)
    assert not bool(tr.diverged)
    assert float(jnp.linalg.norm(tr.x_final[0:2])) < 0.15
    F = np.asarray(tr.aux["setpoint"])
    k = np.round(np.asarray(tr.t) / 0.004).astype(int)
    # held between updates: constant within each block of 5 inner periods
    blocks = F[: (len(F) // 5) * 5].reshape(-1, 5, 3)
    np.testing.assert_array_equal(blocks, np.repeat(blocks[:, :1], 5, axis=1))
    # and equal to the outer QSF's force at the update instants
    i = np.flatnonzero(k % 5 == 0)[3]
    xo = sls.full_to_outer(tr.x[i], p)
    # compiled: op by op, the outer QSF's graph cost more than compiling it (3.7-5.0 against 2.3 s of CPU)
    F_ref = jax.jit(lambda xo, d: oq.info(xo, d).u)(xo, trajectories.derivatives(ref, tr.t[i], oq.ref_order))
    np.testing.assert_allclose(F[i], F_ref, rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="thrust"):
        outer_loop.outer_qsf_px4(oq, ref, params=p, thrust="both")
