"""The inner-outer PD (6.29) on the Chapter 6 quadrotor (6.24)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import sim
from jaxaero.control.pd import PDGains, pd_controller, pd_law
from jaxaero.models import quadrotor as quad

P = quad.QuadParams.section_6_3_1()
G = PDGains.thesis()


def _sim(ref, s0, t_final, dt=1e-3):
    plant = sim.DiscretePlant(lambda t, x, u, h: quad.step(x, u, P, h))
    return jax.jit(lambda s: sim.simulate(plant, pd_controller(G, P, ref, dt), s, t_final, dt))(s0)


def test_thesis_gains():
    assert (G.k1p_o, G.k1d_o, G.k1p_i, G.k1d_i, G.k3p, G.k_hp, G.k_hd) == (0.07, 0.09, 0.07, 0.09, 0.1, 2.0, 8.0)
    with pytest.raises(ValueError, match="k_hp"):
        PDGains(k_hp=-1.0)


def test_equilibrium_gives_hover_input_and_zero_error_stays_zero():
    s = jnp.zeros(12).at[0:3].set([0.3, -1.0, -2.0])
    u, _ = pd_law(G, P, s, s[0:3], jnp.zeros(3))
    np.testing.assert_allclose(u, quad.hover_input(P), atol=1e-12)
    tr = _sim(lambda t: jnp.array([0.3, -1.0, -2.0]) + 0.0 * t, s, 2.0)
    np.testing.assert_allclose(tr.x_final, s, atol=1e-10)


def test_shift_and_yaw_equivariance():
    key = jax.random.PRNGKey(0)
    s = 0.3 * jax.random.normal(key, (12,))
    p_r, v_r = jnp.array([0.5, -0.2, 0.1]), jnp.array([0.1, 0.2, -0.3])
    d = jnp.array([3.0, -7.0, 2.0])
    u1, sp1 = pd_law(G, P, s, p_r, v_r)
    u2, sp2 = pd_law(G, P, s.at[0:3].add(d), p_r + d, v_r)
    np.testing.assert_allclose(u1, u2, atol=1e-12)
    # rotating the horizontal error with the heading leaves the set points unchanged
    psi = 0.7
    Rz = jnp.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1.0]])
    s0 = jnp.zeros(12)
    _, a = pd_law(G, P, s0, jnp.array([0.4, -0.3, 0.0]), jnp.zeros(3))
    _, b = pd_law(G, P, s0.at[5].set(psi), Rz @ jnp.array([0.4, -0.3, 0.0]), jnp.zeros(3))
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_hover_from_1_1_0_converges():
    """Section 6.3.3 scenario: from p(0) = [1, 1, 0] the PD reaches the origin."""
    tr = _sim(lambda t: jnp.zeros(3) + 0.0 * t, jnp.zeros(12).at[0:2].set(1.0), 30.0)
    assert not bool(tr.diverged)
    p = np.asarray(tr.x[:, 0:3])
    # moves toward the target from the start (signs of the outer loop are right) ...
    assert np.linalg.norm(p[2000]) < np.linalg.norm(p[0])
    # ... and settles
    assert np.linalg.norm(tr.x_final[0:3]) < 0.05
    assert np.max(np.abs(np.asarray(tr.x[:, 3:5]))) < 0.3


def test_singular_euler_state_is_flagged_and_period_validated():
    """At |cos theta| ~ 0 the d(phi)/dt of the law goes through W(eta) (2.4) and the torque is ~1e14 N m:
    the controller's aux says so instead of passing it on silently."""
    ctrl = pd_controller(G, P, lambda t: jnp.zeros(3) + 0.0 * t, 1e-3)
    s_sing = jnp.zeros(12).at[4].set(jnp.pi / 2).at[9:12].set(0.1)
    s_ok = jnp.zeros(12).at[4].set(0.3).at[9:12].set(0.1)
    for s, singular in ((s_sing, True), (s_ok, False)):
        u, _, aux = ctrl.update(0.0, s, ctrl.init(s))
        assert bool(aux["singular"]) is singular
        assert bool(jnp.all(jnp.abs(u) < 1e3)) is not singular
    with pytest.raises(ValueError, match="pd_controller.control_dt"):
        pd_controller(G, P, lambda t: jnp.zeros(3) + 0.0 * t, 0.0)
