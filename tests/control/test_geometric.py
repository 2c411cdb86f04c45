"""Tests of the slung-load GC of Sreenath-Lee-Kumar and the Lee-Leok-McClamroch SE(3) control.

The GC is checked on an independent plant written here: the point-mass, massless-rod model of [3]
in its own coordinates ``(x_L, v_L, q, w, R, Omega)`` converted to NED (not the thesis's 16-state
model), so a sign slip in either the controller or the conversion shows up as a failure.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import sim, trajectories as tr
from jaxaero.control import geometric as G
from jaxaero.models import rotations as rot

N3 = jnp.array([0.0, 0.0, 1.0])
MODEL = G.SLSGCModel()  # Table 3.1 masses, L = 1 m
GAINS = G.SLSGCGains.from_bandwidths(MODEL)


# ----------------------------------------------------------------------------------------------
# independent plant: [3]'s model (z-up in the paper) mapped to NED, state (24,)


def sreenath_ned(t, s, u, m=MODEL):
    _xL, vL, q, w, R, Om = s[0:3], s[3:6], s[6:9], s[9:12], s[12:21].reshape(3, 3), s[21:24]
    f, M = u[0], u[1:]
    dq = jnp.cross(w, q)
    b3 = R @ N3
    vLd = m.g * N3 + (-f * jnp.dot(q, b3) - m.m_Q * m.L * jnp.dot(dq, dq)) * q / (m.m_Q + m.m_L)
    wd = f * jnp.cross(q, b3) / (m.m_Q * m.L)
    Rd = R @ rot.skew(Om)
    Omd = (M - jnp.cross(Om, m.J * Om)) / m.J
    return jnp.concatenate([vL, vLd, dq, wd, Rd.reshape(-1), Omd])


def to_sls16(s):
    """(24,) plant state -> (16,) thesis SLS state [p_L, alpha, beta, eta, v_L, g_a, g_b, omega]."""
    q, w, R = s[6:9], s[9:12], s[12:21].reshape(3, 3)
    beta = jnp.arcsin(jnp.clip(q[0], -1, 1))
    alpha = jnp.arctan2(-q[1], q[2])
    dq = jnp.cross(w, q)
    Jab = jax.jacfwd(lambda ab: rot.pendulum_q(ab[0], ab[1]))(jnp.stack([alpha, beta]))
    gam = jnp.linalg.lstsq(Jab, dq)[0]
    return jnp.concatenate([s[0:3], jnp.stack([alpha, beta]), rot.R_to_euler(R), s[3:6], gam, s[21:24]])


def from_nominal(r: G.SLSFlatRef):
    """(24,) plant state on the nominal motion of a flat reference."""
    w = jnp.cross(r.q, r.dq)
    return jnp.concatenate([r.p_L, r.v_L, r.q, w, r.R.reshape(-1), r.Omega])


def gc_on_24(ref, gains=GAINS):
    ctrl = G.sls_geometric_controller(MODEL, gains, ref)
    return sim.Controller(init=lambda x0: (), update=lambda t, y, c: ctrl.update(t, to_sls16(y), c))


def rest_state(pL, psi=0.0):
    R = rot.euler_to_R(jnp.array([0.0, 0.0, psi]))
    return jnp.concatenate([jnp.asarray(pL, float), jnp.zeros(3), N3, jnp.zeros(3), R.reshape(-1), jnp.zeros(3)])


# ----------------------------------------------------------------------------------------------
# flatness map


def test_flat_reference_derivatives_match_finite_differences():
    f = lambda t: G.sls_flat_reference(MODEL, tr.derivatives(tr.figure8_sls, t, 6))
    t, h = 2.7, 1e-5
    r, a, b = f(t), f(t + h), f(t - h)
    np.testing.assert_allclose((a.q - b.q) / (2 * h), r.dq, atol=1e-8)
    np.testing.assert_allclose((a.dq - b.dq) / (2 * h), r.ddq, atol=1e-8)
    np.testing.assert_allclose(G._vee_skew(r.R.T @ (a.R - b.R) / (2 * h)), r.Omega, atol=1e-8)
    np.testing.assert_allclose((a.Omega - b.Omega) / (2 * h), r.dOmega, atol=1e-7)
    assert np.isclose(np.linalg.norm(r.q), 1.0) and not bool(r.singular)
    # yaw of the nominal attitude is exactly the reference ZYX yaw
    assert np.isclose(rot.R_to_euler(r.R)[2], tr.figure8_sls(t)[3], atol=1e-12)


def test_nominal_motion_satisfies_the_gc_model():
    """Along the flat reference, the nominal input makes the model reproduce a_L and dOmega (flatness)."""
    t = 1.9
    r = G.sls_flat_reference(MODEL, tr.derivatives(tr.figure8_sls, t, 6))
    sd = sreenath_ned(t, from_nominal(r), r.u)
    np.testing.assert_allclose(sd[3:6], r.a_L, atol=1e-9)
    np.testing.assert_allclose(sd[21:24], r.dOmega, atol=1e-8)
    np.testing.assert_allclose(sd[6:9], r.dq, atol=1e-12)


# ----------------------------------------------------------------------------------------------
# GC properties


def test_gc_hover_input_at_equilibrium():
    ctrl = G.sls_geometric_controller(MODEL, GAINS, tr.setpoint([0.3, -0.2, 1.0, 0.4]))
    x = jnp.zeros(16).at[0:3].set(jnp.array([0.3, -0.2, 1.0])).at[7].set(0.4)
    u, _, aux = ctrl.update(0.0, x, ())
    np.testing.assert_allclose(u, [(MODEL.m_Q + MODEL.m_L) * MODEL.g, 0, 0, 0], atol=1e-10)
    assert not bool(aux["singular"])
    assert float(jnp.linalg.norm(aux["e_x"])) < 1e-14


def test_gc_zero_error_stays_zero_on_figure8():
    r0 = G.sls_flat_reference(MODEL, tr.derivatives(tr.figure8_sls, 0.0, 6))
    traj = jax.jit(
        lambda: sim.simulate(sreenath_ned, gc_on_24(tr.figure8_sls), from_nominal(r0), 6.0, 2e-3, control_dt=2e-3)
    )()
    ref = jax.vmap(tr.figure8_sls)(traj.t)
    err = np.abs(np.asarray(traj.x[:, 0:3] - ref[:, 0:3])).max()
    assert err < 1e-4, err
    assert not bool(traj.diverged) and not bool(jnp.any(traj.aux["singular"]))


def test_gc_shift_and_yaw_rotation_equivariance():
    """A shifted reference + state gives the same input; a yaw-rotated one the same body-frame input."""
    ref = tr.figure8_sls
    t = 1.1
    r0 = G.sls_flat_reference(MODEL, tr.derivatives(ref, t, 6))
    s = from_nominal(r0) + jnp.concatenate([jnp.array([0.2, -0.1, 0.3, 0.1, 0.0, -0.2]), jnp.zeros(18)])
    ctrl = gc_on_24(ref)
    u0 = ctrl.update(t, s, ())[0]
    d = jnp.array([5.0, -3.0, 2.0])
    ref_s = lambda tt: ref(tt) + jnp.concatenate([d, jnp.zeros(1)])
    u1 = gc_on_24(ref_s).update(t, s.at[0:3].add(d), ())[0]
    np.testing.assert_allclose(u1, u0, atol=1e-9)
    # yaw rotation by c about n3: positions/velocities/cable rotate, R -> Rz R, psi_d -> psi_d + c
    c = 0.7
    Rz = rot.rot_z(jnp.asarray(c))
    ref_r = lambda tt: jnp.concatenate([Rz @ ref(tt)[0:3], ref(tt)[3:] + c])
    R = s[12:21].reshape(3, 3)
    s_r = jnp.concatenate([Rz @ s[0:3], Rz @ s[3:6], Rz @ s[6:9], Rz @ s[9:12], (Rz @ R).reshape(-1), s[21:24]])
    u2 = gc_on_24(ref_r).update(t, s_r, ())[0]
    np.testing.assert_allclose(u2, u0, atol=1e-9)


@pytest.mark.parametrize("p0", [(2.0, 2.0, 2.0), (-0.5, 1.5, 0.0)])
def test_gc_stabilises_its_own_model(p0):
    traj = jax.jit(
        lambda: sim.simulate(
            sreenath_ned, gc_on_24(tr.setpoint([0.0, 0, 0, 0])), rest_state(p0), 15.0, 2e-3, control_dt=2e-3
        )
    )()
    assert not bool(traj.diverged)
    pf = np.asarray(traj.x_final[0:3])
    assert np.abs(pf).max() < 2e-2, pf
    # exponential decay: the error over the last 5 s is far below the error over the first 5 s
    e = np.linalg.norm(np.asarray(traj.x[:, 0:3]), axis=1)
    assert e[-2500:].max() < 0.05 * e[:2500].max()


def test_gc_flags_singular_states_without_nan():
    ctrl = G.sls_geometric_controller(MODEL, GAINS, tr.setpoint([0.0, 0, 0, 0]))
    x = jnp.zeros(16).at[4].set(jnp.pi / 2)  # cable horizontal: cos(beta) = 0
    u, _, aux = ctrl.update(0.0, x, ())
    assert bool(aux["singular"]) and bool(jnp.all(jnp.isfinite(u)))
    # free-fall reference a_L = g n3: no cable direction in the flatness map
    free_fall = lambda t: jnp.stack([0.0 * t, 0.0 * t, 0.5 * MODEL.g * t**2, 0.0 * t])
    u, _, aux = G.sls_geometric_controller(MODEL, GAINS, free_fall).update(0.5, jnp.zeros(16), ())
    assert bool(aux["singular"]) and bool(jnp.all(jnp.isfinite(u)))
    g = jax.grad(lambda x: G.sls_geometric_controller(MODEL, GAINS, free_fall).update(0.5, x, ())[0].sum())(
        jnp.zeros(16)
    )
    assert bool(jnp.all(jnp.isfinite(g)))


def test_gains_validation():
    with pytest.raises(ValueError, match="k_q"):
        G.SLSGCGains(k_q=-1.0)
    with pytest.raises(ValueError, match="m_L"):
        G.SLSGCModel(m_L=0.0)


# ----------------------------------------------------------------------------------------------
# SE(3) control on the Chapter 6 quadrotor


def _quad():
    from jaxaero.models import quadrotor as quad

    return quad, quad.QuadParams.section_6_3_1()


def _fig8_quad(t):
    w = jnp.pi / 8
    return jnp.stack([1.5 * jnp.sin(w * t), 0.75 * jnp.sin(2 * w * t), 0.5 * jnp.sin(w * t) - 1.0, 0.05 * t])


def test_se3_hover_and_zero_error():
    quad, p = _quad()
    m = G.QuadSE3Model.from_quad(p)
    gains = G.SE3Gains.from_bandwidths(m)
    ctrl = G.se3_controller(m, gains, tr.setpoint([1.0, 2.0, -3.0, 0.3]))
    s = jnp.zeros(12).at[0:3].set(jnp.array([1.0, 2.0, -3.0])).at[5].set(0.3)
    u, _, aux = ctrl.update(0.0, s, ())
    np.testing.assert_allclose(u, quad.hover_input(p), atol=1e-12)
    # zero error stays zero along a figure-8 (continuous dynamics, RK4)
    r0 = G.quad_flat_reference(m, tr.derivatives(_fig8_quad, 0.0, 4))
    s0 = jnp.concatenate([r0.p, rot.R_to_euler(r0.R), r0.v, r0.Omega])
    plant = lambda t, x, u: quad.dynamics(x, u, p)
    traj = jax.jit(lambda: sim.simulate(plant, G.se3_controller(m, gains, _fig8_quad), s0, 8.0, 1e-3))()
    ref = jax.vmap(_fig8_quad)(traj.t)
    assert np.abs(np.asarray(traj.x[:, 0:3] - ref[:, 0:3])).max() < 1e-5
    assert np.abs(np.asarray(traj.x[:, 5] - ref[:, 3])).max() < 1e-5


def test_se3_equivariance_and_convergence():
    quad, p = _quad()
    m = G.QuadSE3Model.from_quad(p)
    gains = G.SE3Gains.from_bandwidths(m)
    t = 0.9
    s = jnp.array([0.3, -0.2, 0.1, 0.05, -0.1, 0.2, 0.1, 0.0, -0.3, 0.2, -0.1, 0.05])
    u0 = G.se3_controller(m, gains, _fig8_quad).update(t, s, ())[0]
    c = -1.2
    Rz = rot.rot_z(jnp.asarray(c))
    ref_r = lambda tt: jnp.concatenate([Rz @ _fig8_quad(tt)[:3] + 1.0, _fig8_quad(tt)[3:] + c])
    eta_r = rot.R_to_euler(Rz @ rot.euler_to_R(s[3:6]))
    s_r = jnp.concatenate([Rz @ s[0:3] + 1.0, eta_r, Rz @ s[6:9], s[9:12]])
    u1 = G.se3_controller(m, gains, ref_r).update(t, s_r, ())[0]
    np.testing.assert_allclose(u1, u0, atol=1e-10)
    # from p(0) = [1, 1, 0] to hover at the origin on the (6.24) discretisation
    step = sim.DiscretePlant(lambda tt, x, u, dt: quad.step(x, u, p, dt))
    s0 = jnp.zeros(12).at[0:3].set(jnp.array([1.0, 1.0, 0.0]))
    traj = jax.jit(
        lambda: sim.simulate(step, G.se3_controller(m, gains, tr.setpoint([0.0, 0, 0, 0])), s0, 10.0, 1e-3)
    )()
    assert np.abs(np.asarray(traj.x_final[0:6])).max() < 1e-3


# ----------------------------------------------------------------------------------------------
# on the thesis's full 16-state model (jaxaero.models.sls)


def test_gc_zero_error_on_full_sls_model_without_rod_and_drag():
    """With m_C = 0 and no drag the full model is [3]'s model: the GC's nominal motion is exact there."""
    from jaxaero.models import sls

    p = sls.SLSParams(m_Q=MODEL.m_Q, m_L=MODEL.m_L, m_C=0.0, L=MODEL.L, g=MODEL.g, J=np.asarray(MODEL.J))
    m = G.SLSGCModel.from_sls(p)
    r0 = G.sls_flat_reference(m, tr.derivatives(tr.figure8_sls, 0.0, 6))
    x0 = to_sls16(from_nominal(r0))
    ctrl = G.sls_geometric_controller(m, GAINS, tr.figure8_sls)
    traj = jax.jit(lambda: sim.simulate(lambda t, x, u: sls.full_dynamics(x, u, p), ctrl, x0, 4.0, 2e-3))()
    ref = jax.vmap(tr.figure8_sls)(traj.t)
    assert np.abs(np.asarray(traj.x[:, 0:3] - ref[:, 0:3])).max() < 1e-4
    # and the hover input of the GC equals the model's hover input when the rod is massless
    u, _, _ = G.sls_geometric_controller(m, GAINS, tr.setpoint([0.0, 0, 0, 0])).update(0.0, jnp.zeros(16), ())
    np.testing.assert_allclose(u, sls.hover_input(p), atol=1e-10)


def test_section_3_2_scenario_data():
    from jaxaero.thesis import ch3_gc as S

    t = np.linspace(0, 12, 121)
    y = S.qsf_target_response((2.0, 2.0, 2.0), t)
    np.testing.assert_allclose(y[0], [2, 2, 2])
    assert np.abs(y[-1]).max() < 0.01 and y.min() > -0.05  # LTI: converges, no real overshoot
    g = S.gc_gains(S.GC_TUNED)
    assert bool(jnp.all(g.k_x > 0)) and g.k_x[2] > g.k_x[0]
    x0 = S.initial_state(S.STUDIES["fig8"])
    np.testing.assert_allclose(x0[0:3], [0, 0, -9])


def test_gc_vmap_over_gains_matches_loop_and_pytree_roundtrip():
    gains = [G.SLSGCGains.from_bandwidths(MODEL, w_x=w, w_q=4 * w, w_R=20 * w) for w in (0.8, 1.0, 1.3)]
    batched = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *gains)
    x = jnp.zeros(16).at[0:3].set(jnp.array([0.5, -0.3, 0.2])).at[13].set(0.1)
    f = lambda g: G.sls_geometric_controller(MODEL, g, tr.figure8_sls).update(0.7, x, ())[0]
    # vmap (jitted: eager it was ~100 more op-by-op compiles) == the eager loop, and jit == eager
    np.testing.assert_allclose(jax.jit(jax.vmap(f))(batched), jnp.stack([f(g) for g in gains]), rtol=1e-12)
    np.testing.assert_allclose(jax.jit(f)(gains[0]), f(gains[0]), rtol=1e-12)
    # placeholders survive unflattening (no validation of non-numbers)
    assert jax.tree_util.tree_map(lambda a: None, gains[0]).k_x is None
