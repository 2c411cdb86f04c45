"""SITL helpers that need no MJX rollout: the integrator preset of QSF_0 (the set-point transient of the
integral-augmented LTI error chains) and the vmappable input delay (against ``sim.simulate``'s)."""

import numpy as np
import pytest
import scipy.linalg

pytest.importorskip("mujoco.mjx")  # jaxaero.thesis.sitl imports the MJX plant lazily; keep with the mjx tests

import jax.numpy as jnp  # noqa: E402

from jaxaero import sim  # noqa: E402
from jaxaero.control import qsf  # noqa: E402
from jaxaero.thesis import sitl  # noqa: E402


def _chain_response(k, ks, e0, sigma0, t_final=40.0, dt=0.01):
    A = sitl._chain_closed_loop(k, ks)
    x = np.zeros(len(k) + 1)
    x[0], x[-1] = e0, sigma0
    Phi = scipy.linalg.expm(A * dt)
    out = []
    for _ in range(int(round(t_final / dt))):
        out.append(x.copy())
        x = Phi @ x
    return np.asarray(out)


def test_zero_started_integral_must_undo_its_area_and_the_preset_removes_the_tail():
    """With sigma(0) = 0 the error's integral over the whole response is 0 (sigma returns to 0), so the
    p_L1 chain with the thesis K_sigma = 2 overshoots and keeps a slow tail (the 24 s to 5 cm of the
    LTI design, 28.7 s in MJX); with the preset of integral_preset_ratios the slow mode is not excited:
    no overshoot and |e| < 5 cm after 6.2 s (4.9 s without the integrator)."""
    K = qsf.sls_full_lqr_gain()
    k = K[0, :6]
    P = sitl.integral_preset_ratios(K)
    dt = 0.01
    e_long = _chain_response(k, 2.0, 1.0, 0.0, t_final=150.0, dt=dt)[:, 0]
    assert abs(np.sum(e_long)) < 1e-3 * np.sum(np.abs(e_long))  # int e dt = sigma(inf) = 0
    e0 = e_long[: int(40.0 / dt)]
    assert -e0.min() > 0.15  # overshoot of 0.17 m per metre
    t = np.arange(e0.size) * dt
    assert t[np.nonzero(np.abs(e0) > 0.05)[0][-1]] > 20.0  # the slow tail
    zp = _chain_response(k, 2.0, 1.0, P[0], dt=dt)
    ep = zp[:, 0]
    assert -ep.min() < 1e-3  # no overshoot
    settle = t[np.nonzero(np.abs(ep) > 0.05)[0][-1] + 1]
    assert settle < 6.5  # 6.16 s (4.89 s without integrator)
    # the preset is what the chain without integrator does, up to the fast modes' change
    zn = _chain_response(k, 0.0, 1.0, 0.0, dt=dt)
    assert np.max(np.abs(ep - zn[:, 0])) < 0.12
    # slow mode unexcited: sigma decays at the fast rates (|sigma| < 1 % of sigma(0) after 15 s)
    assert abs(zp[int(15.0 / dt), -1]) < 0.01 * abs(P[0])


def test_delayed_controller_matches_simulate_delay_steps():
    """sitl._delayed (delay as data) applies the same inputs as simulate(delay_steps=d)."""
    plant = sim.DiscretePlant(lambda t, x, u, dt: x + dt * jnp.concatenate([x[1:], u]))

    def upd(t, y, cs):
        return jnp.stack([-2.0 * y[0] - 3.0 * y[1] + jnp.sin(3.0 * t)]), cs + 1, None

    c = sim.Controller(lambda x0: jnp.array(0), upd)
    x0 = jnp.array([1.0, 0.0])
    u0 = jnp.array([0.5])
    for d in (0, 1, 2):
        ref = sim.simulate(plant, c, x0, 2.0, 0.01, control_dt=0.05, delay_steps=d, u0=u0)
        got = sim.simulate(plant, sitl._delayed(c, jnp.asarray(d), 3, u0), x0, 2.0, 0.01, control_dt=0.05)
        np.testing.assert_allclose(np.asarray(got.u), np.asarray(ref.u), atol=1e-12)
        np.testing.assert_allclose(np.asarray(got.x), np.asarray(ref.x), atol=1e-12)
