"""Tests of the PX4-style attitude/rate cascade, the K_P mixer with PX4 desaturation and the rotor chain."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import sim
from jaxaero.control import px4
from jaxaero.models import quadrotor as quad
from jaxaero.models import rotations as rot

CHAIN = px4.QuadRotorChain()
GAINS = px4.PX4Gains()
QP = quad.QuadParams.section_6_3_1()
DT = 4e-3


def test_scaling_matches_2_31():
    from jaxaero.models import rotors

    np.testing.assert_allclose(CHAIN.scaling(), [20.0, 1.8383, 1.8383, 0.9546], atol=2e-4)
    np.testing.assert_allclose(CHAIN.scaling(), rotors.px4_scaling(CHAIN.rotor), rtol=1e-12)
    # the chain's rotor speeds are those of the rotors module's PX4 chain
    u = jnp.array([12.0, 0.2, -0.1, 0.05])
    w2 = CHAIN.K_P @ (u / CHAIN.scaling())
    np.testing.assert_allclose(CHAIN.rotor.C_Omega * jnp.sqrt(w2), rotors.px4_mix(u[0], u[1:], CHAIN.rotor), rtol=1e-12)
    # the chain's A K_P is diagonal, which is what makes the per-axis scaling (2.31) exact
    AK = CHAIN.allocation() @ CHAIN.K_P
    assert np.abs(AK - np.diag(np.diag(AK))).max() < 1e-3


def test_chain_reproduces_requested_wrench_when_unsaturated():
    key = jax.random.PRNGKey(0)
    c = jnp.array([0.5, 0.0, 0.0, 0.0]) + jax.random.uniform(key, (64, 4), minval=-0.15, maxval=0.15)
    w2, c_alloc, sat, _, _ = jax.vmap(lambda ci: px4.allocate(ci, CHAIN))(c)
    assert not bool(jnp.any(sat))
    np.testing.assert_allclose(w2, c @ CHAIN.K_P.T, atol=1e-12)  # no desaturation touched it
    np.testing.assert_allclose(c_alloc, c, atol=1e-12)
    wrench = jax.vmap(CHAIN.wrench_from_normalized_speeds2)(w2)
    # the printed 4-digit K_P (2.29) couples the axes by rounding: ~1e-4 of each axis's full scale S
    err = np.abs(np.asarray(wrench - c * CHAIN.scaling())) / np.asarray(CHAIN.scaling())
    assert err.max() < 2e-4 and err.max() > 1e-8
    # with the exact mixer the chain reproduces the requested wrench to rounding
    ex = CHAIN.with_exact_mixer()
    np.testing.assert_allclose(ex.scaling(), CHAIN.scaling(), rtol=1e-12)
    w2e = jax.vmap(lambda ci: px4.allocate(ci, ex)[0])(c)
    np.testing.assert_allclose(jax.vmap(ex.wrench_from_normalized_speeds2)(w2e), c * ex.scaling(), rtol=1e-10)
    # and so does the whole cascade: a requested physical wrench w, sent as w / S, comes out as w
    w = jnp.array([11.0, 0.12, -0.2, 0.05])
    np.testing.assert_allclose(ex.wrench_from_normalized_speeds2(px4.allocate(w / ex.scaling(), ex)[0]), w, rtol=1e-10)


def test_saturation_prioritises_roll_pitch_and_reduces_thrust():
    # high thrust + large roll: thrust is reduced (airmode disabled) so roll is delivered in full,
    # yaw is cut first; every rotor command stays in [0, 1]
    c = jnp.array([0.9, 0.5, 0.0, 0.3])
    w2, ca, sat, sat_pos, sat_neg = px4.allocate(c, CHAIN)
    assert bool(sat) and bool(jnp.all((w2 >= 0) & (w2 <= 1)))
    assert abs(float(ca[1]) - 0.5) < 1e-9  # roll delivered
    assert float(ca[0]) < 0.9  # thrust reduced
    assert 0 <= float(ca[3]) < 0.3  # yaw reduced, same sign
    assert bool(sat_pos[2]) and not bool(sat_neg[2])  # yaw saturated in the positive direction
    # low thrust + large roll: thrust is never raised to unsaturate; roll is scaled down instead
    c = jnp.array([0.1, 0.5, 0.0, 0.0])
    w2, ca, sat, sat_pos, _ = px4.allocate(c, CHAIN)
    assert bool(sat) and float(ca[0]) <= 0.1 + 1e-9 and 0 < float(ca[1]) < 0.5 and bool(sat_pos[0])
    assert bool(jnp.all((w2 >= 0) & (w2 <= 1)))
    # the physical wrench of a saturated command is what the clipped rotors produce, not the request
    u = CHAIN.wrench_from_normalized_speeds2(w2)
    np.testing.assert_allclose(u / CHAIN.scaling(), ca, atol=2e-4)


def _setpoint(eta, thrust_N, yawspeed=0.0):
    sp = px4.euler_setpoint(jnp.asarray(eta, float), thrust_N / CHAIN.scaling()[0], yawspeed)
    return lambda t, y: sp


def test_cascade_at_equilibrium_returns_hover_input():
    for psi in (0.0, 1.3, -2.9):
        ctrl = px4.px4_attitude_controller(_setpoint([0, 0, psi], QP.m * QP.g), dt=DT)
        s = jnp.zeros(12).at[0:3].set(jnp.array([1.0, -2.0, 3.0])).at[5].set(psi)
        cs = ctrl.init(s)
        for _ in range(3):  # also after the rate derivative and integrator have run
            u, cs, aux = ctrl.update(0.0, s, cs)
        np.testing.assert_allclose(u, quad.hover_input(QP), atol=1e-10)
        np.testing.assert_allclose(aux["rate_sp"], 0.0, atol=1e-12)


def test_zero_error_stays_zero_in_closed_loop():
    ctrl = px4.px4_attitude_controller(_setpoint([0, 0, 0.4], QP.m * QP.g), dt=DT)
    s0 = jnp.zeros(12).at[5].set(0.4)
    plant = sim.DiscretePlant(lambda t, x, u, dt: quad.step(x, u, QP, dt))
    traj = jax.jit(lambda: sim.simulate(plant, ctrl, s0, 3.0, 1e-3, control_dt=DT))()
    assert np.abs(np.asarray(traj.x - s0)).max() < 1e-9


def test_yaw_rotated_setpoint_and_state_give_the_same_command():
    eta, eta_d = jnp.array([0.1, -0.05, 0.2]), jnp.array([-0.1, 0.15, 0.5])
    om = jnp.array([0.3, -0.2, 0.1])

    def cmd(c):
        R = rot.rot_z(jnp.asarray(c)) @ rot.euler_to_R(eta)
        Rd = rot.rot_z(jnp.asarray(c)) @ rot.euler_to_R(eta_d)
        ctrl = px4.px4_attitude_controller(lambda t, y: px4.AttitudeSetpoint(Rd, 0.4), dt=DT)
        s = jnp.zeros(12).at[3:6].set(rot.R_to_euler(R)).at[9:12].set(om)
        return ctrl.update(0.0, s, ctrl.init(s))[0]

    np.testing.assert_allclose(cmd(0.9), cmd(0.0), atol=1e-10)
    np.testing.assert_allclose(cmd(-2.0), cmd(0.0), atol=1e-10)


def test_attitude_loop_signs_gains_and_limits():
    R = jnp.eye(3)
    small = 0.01
    r = px4.attitude_rate_setpoint(R, px4.euler_setpoint([small, 0, 0], 0.5), GAINS)
    np.testing.assert_allclose(r, [6.5 * small, 0, 0], rtol=1e-4, atol=1e-12)  # P = MC_ROLL_P, positive
    r = px4.attitude_rate_setpoint(R, px4.euler_setpoint([0, 0, small], 0.5), GAINS)
    np.testing.assert_allclose(r, [0, 0, 2.8 * small], rtol=1e-3, atol=1e-12)  # yaw weight compensated
    r = px4.attitude_rate_setpoint(R, px4.euler_setpoint([1.2, 0, 0], 0.5), GAINS)
    np.testing.assert_allclose(r[0], np.radians(220.0), rtol=1e-12)  # MC_ROLLRATE_MAX
    # yaw weighting (reduced attitude): a pure yaw error gives (P_yaw / w) 2 sin(w e / 2) about b3,
    # and nothing at all with MC_YAW_WEIGHT = 0
    e = 1.0
    r = px4.attitude_rate_setpoint(R, px4.euler_setpoint([0, 0, e], 0.5), GAINS)
    np.testing.assert_allclose(r, [0, 0, 2.8 / 0.4 * 2 * np.sin(0.4 * e / 2)], atol=1e-12)
    g0 = px4.PX4Gains(yaw_weight=0.0)
    r = px4.attitude_rate_setpoint(R, px4.euler_setpoint([0, 0, e], 0.5), g0)
    np.testing.assert_allclose(r, 0.0, atol=1e-12)
    # the thrust-axis (roll/pitch) correction does not depend on the heading about the desired axis
    Rd = rot.euler_to_R(jnp.array([0.2, -0.1, 0.3]))
    r_a = px4.attitude_rate_setpoint(R, px4.AttitudeSetpoint(Rd, 0.5), g0)
    r_b = px4.attitude_rate_setpoint(R, px4.AttitudeSetpoint(Rd @ rot.rot_z(jnp.asarray(1.1)), 0.5), g0)
    np.testing.assert_allclose(r_b, r_a, atol=1e-12)


def test_rate_integrator_freezes_in_saturated_direction():
    rs = px4.RateState(
        jnp.zeros(3), jnp.zeros(3), jnp.zeros(3), jnp.array([True, False, False]), jnp.zeros(3, bool), jnp.array(True)
    )
    _, rs1 = px4.rate_control(jnp.array([1.0, 1.0, 0.0]), jnp.zeros(3), rs, GAINS, DT)
    assert float(rs1.integral[0]) == 0.0 and float(rs1.integral[1]) > 0.0
    # clamped at MC_RR_INT_LIM
    rs2 = rs._replace(sat_pos=jnp.zeros(3, bool))
    for _ in range(2000):
        _, rs2 = px4.rate_control(jnp.array([3.0, 0.0, 0.0]), jnp.zeros(3), rs2, GAINS, DT)
    np.testing.assert_allclose(rs2.integral[0], 0.3)


def test_closed_loop_attitude_step_converges():
    eta_d = jnp.array([0.2, -0.15, 0.6])
    ctrl = px4.px4_attitude_controller(_setpoint(eta_d, QP.m * QP.g), dt=DT)
    plant = sim.DiscretePlant(lambda t, x, u, dt: quad.step(x, u, QP, dt))
    traj = jax.jit(lambda: sim.simulate(plant, ctrl, jnp.zeros(12), 6.0, 1e-3, control_dt=DT))()
    eta_f = np.asarray(traj.x_final[3:6])
    np.testing.assert_allclose(eta_f, eta_d, atol=3e-3)
    # the step saturates the torque (hover needs only u_tilde = 0.25 of the Iris chain) at first;
    # the integrator wound up during it unwinds slowly (the yaw tail), as on PX4
    sat = np.asarray(traj.aux["saturated"])
    assert sat[0] and not sat[int(0.3 / DT) :].any()
    assert not bool(traj.diverged)


def test_from_rotor_params_matches_mjx_chain():
    pytest.importorskip("mujoco")
    from jaxaero.models.mjx import plant as mp

    rp = mp.RotorParams.iris()
    ch = px4.QuadRotorChain.from_rotor_params(rp)
    np.testing.assert_allclose(ch.scaling(), mp.px4_scaling(rp), rtol=1e-12)
    u = jnp.array([12.0, 0.2, -0.1, 0.05])
    Om, sat = mp.px4_mix(u, rp)
    w2 = ch.K_P @ (u / ch.scaling())
    np.testing.assert_allclose(Om, ch.rotor.C_Omega * jnp.sqrt(w2), rtol=1e-12)
    assert not bool(sat)


@pytest.mark.parametrize(
    "build, field",
    [
        (lambda: px4.PX4Gains(yaw_weight=1.5), "yaw_weight"),
        (lambda: px4.PX4Gains(rate_max=0.0), "rate_max"),
        (lambda: px4.QuadRotorChain(K_P=np.ones((3, 4))), "K_P"),
    ],
)
def test_validation(build, field):
    with pytest.raises(ValueError, match=field):
        build()


def _attitude_rate_setpoint_px4_formula(R, sp, gains):
    """PX4's own yaw-weighting formula (acos/asin of the clipped q_mix entries), for comparison."""
    q = px4.quat_from_R(R)
    qd = px4.quat_from_R(sp.R)
    qd_red = px4.quat_from_two_vectors(R[:, 2], sp.R[:, 2])
    full = (jnp.abs(qd_red[1]) > 1 - 1e-5) | (jnp.abs(qd_red[2]) > 1 - 1e-5)
    qd_red = jnp.where(full, qd, px4.quat_mul(qd_red, q))
    q_mix = px4._canonical(px4.quat_mul(px4.quat_conj(qd_red), qd))
    w = jnp.clip(gains.yaw_weight, 0.0, 1.0)
    qm0, qm3 = jnp.clip(q_mix[0], -1.0, 1.0), jnp.clip(q_mix[3], -1.0, 1.0)
    qd_w = px4.quat_mul(
        qd_red, jnp.stack([jnp.cos(w * jnp.arccos(qm0)), 0.0 * qm0, 0.0 * qm0, jnp.sin(w * jnp.arcsin(qm3))])
    )
    qe = px4._canonical(px4.quat_mul(px4.quat_conj(q), qd_w))
    p = gains.att_p.at[2].set(gains.att_p[2] / w)
    return jnp.clip(p * 2.0 * qe[1:] + R.T[:, 2] * sp.yawspeed, -gains.rate_max, gains.rate_max)


def test_yaw_weighting_equals_px4_formula_and_is_differentiable_at_zero_yaw_error():
    was_x64 = bool(jax.config.jax_enable_x64)  # restore what conftest set (float64), not False
    jax.config.update("jax_enable_x64", True)
    try:
        # every evaluation jitted (eager dispatch of these small graphs was ~240 op-by-op compiles)
        rng = np.random.default_rng(0)
        law, formula = jax.jit(px4.attitude_rate_setpoint), jax.jit(_attitude_rate_setpoint_px4_formula)
        for _ in range(20):
            R = rot.euler_to_R(jnp.asarray(rng.uniform(-0.6, 0.6, 3)))
            sp = px4.AttitudeSetpoint(rot.euler_to_R(jnp.asarray(rng.uniform(-0.6, 0.6, 3))), 0.3)
            np.testing.assert_allclose(law(R, sp, GAINS), formula(R, sp, GAINS), atol=1e-12)

        # gradients through the loop, at the set point itself (q_mix exactly the identity: the acos form's
        # derivative is inf * 0 = NaN there) and next to it
        sp = px4.euler_setpoint(jnp.zeros(3), 0.0)

        def f(th, law=px4.attitude_rate_setpoint):
            return law(rot.euler_to_R(jnp.stack([th[0], th[1], 0.0])), sp, GAINS)

        h = 1e-6
        fj, jf, jr = jax.jit(f), jax.jit(jax.jacfwd(f)), jax.jit(jax.jacrev(f))
        for th in (jnp.zeros(2), jnp.asarray([0.02, -0.01])):
            J, Jr = jf(th), jr(th)
            assert np.all(np.isfinite(J)) and np.all(np.isfinite(Jr))
            Jfd = np.stack([(fj(th + h * e) - fj(th - h * e)) / (2 * h) for e in np.eye(2)], axis=1)
            np.testing.assert_allclose(J, Jfd, rtol=1e-5, atol=1e-7)
            np.testing.assert_allclose(Jr, J, rtol=1e-10, atol=1e-12)
        old = jax.jit(jax.jacfwd(lambda t: f(t, _attitude_rate_setpoint_px4_formula)))(jnp.zeros(2))
        assert not np.all(np.isfinite(old))  # what the atan2 form removes
    finally:
        jax.config.update("jax_enable_x64", was_x64)


def test_rate_k_enters_p_i_d_once_and_not_ff():
    """PX4 folds MC_*RATE_K into P, I and D (not FF): torque = K P e + I_int - K D dw/dt + FF rate_sp with
    I_int += i_factor K I e dt, so the integrator state (which already carries K) enters the torque once."""
    g = px4.PX4Gains(rate_k=(2.0, 0.5, 3.0), rate_ff=(0.1, 0.2, 0.3))
    K, P, I, D, FF = (np.asarray(a) for a in (g.rate_k, g.rate_p, g.rate_i, g.rate_d, g.rate_ff))
    I0 = np.array([0.1, -0.05, 0.02])
    last = np.array([0.05, -0.1, 0.2])
    rs = px4.RateState(
        jnp.asarray(I0), jnp.asarray(last), jnp.zeros(3), jnp.zeros(3, bool), jnp.zeros(3, bool), jnp.array(True)
    )
    rate_sp, omega = np.array([0.4, -0.3, 0.2]), np.array([0.1, 0.2, -0.1])
    torque, rs1 = px4.rate_control(jnp.asarray(rate_sp), jnp.asarray(omega), rs, g, DT)
    e = rate_sp - omega
    a = 1.0 - np.exp(-2 * np.pi * float(g.d_cutoff_hz) * DT)
    rate_dot = a * (omega - last) / DT
    np.testing.assert_allclose(torque, K * P * e + I0 - K * D * rate_dot + FF * rate_sp, rtol=1e-12, atol=1e-15)
    i_factor = 1.0 - (e / np.radians(400.0)) ** 2
    np.testing.assert_allclose(rs1.integral, I0 + i_factor * K * I * e * DT, rtol=1e-12)
    # with no rate error and no rate change the torque is the integrator state itself, whatever K is
    rs0 = rs._replace(last_rate=jnp.zeros(3))
    torque0, _ = px4.rate_control(jnp.zeros(3), jnp.zeros(3), rs0, g, DT)
    np.testing.assert_allclose(torque0, I0, rtol=1e-12)


def test_zero_force_setpoint_is_level_and_keeps_the_cascade_finite():
    """|F| = 0 has no thrust direction: the set point is level at yaw psi with zero thrust (PX4's
    bodyzToAttitude), not a zero 'rotation' whose NaN rate set point poisons the integrator for good."""
    sp = px4.setpoint_from_force(jnp.zeros(3), 0.7, CHAIN)
    np.testing.assert_allclose(sp.R, rot.euler_to_R(jnp.array([0.0, 0.0, 0.7])), atol=1e-12)
    assert float(sp.thrust) == 0.0
    # non-zero forces are unchanged: hover force gives the level attitude and u_tilde = m g / S_1
    sp_h = px4.setpoint_from_force(jnp.array([0.0, 0.0, -QP.m * QP.g]), 0.7, CHAIN)
    np.testing.assert_allclose(sp_h.R, sp.R, atol=1e-12)
    np.testing.assert_allclose(sp_h.thrust, QP.m * QP.g / CHAIN.scaling()[0], rtol=1e-12)
    # one zero-force call (t = 0), then hover: the cascade recovers and delivers the hover thrust
    F = lambda t: jnp.where(t < 0.5 * DT, 0.0, 1.0) * jnp.array([0.0, 0.0, -QP.m * QP.g])
    ctrl = px4.px4_attitude_controller(lambda t, y: px4.setpoint_from_force(F(t), 0.0, CHAIN), dt=DT)
    s = jnp.zeros(12)
    cs = ctrl.init(s)
    upd = jax.jit(ctrl.update)
    u0, cs, _ = upd(0.0, s, cs)
    u1, cs, _ = upd(DT, s, cs)
    assert bool(jnp.all(jnp.isfinite(cs.integral)))
    np.testing.assert_allclose(u0, 0.0, atol=1e-12)
    np.testing.assert_allclose(u1, quad.hover_input(QP), atol=1e-10)


def test_controller_period_must_be_positive():
    with pytest.raises(ValueError, match="attitude_loop.dt"):
        px4.px4_attitude_controller(_setpoint([0, 0, 0], QP.m * QP.g), dt=0.0)
    with pytest.raises(ValueError, match="attitude_loop.dt"):
        px4.attitude_loop(dt=-0.004)


def test_non_finite_rate_sample_does_not_poison_the_integrator():
    """PX4 RateControl stores the integrator only when finite (``if (PX4_ISFINITE(rate_i))``): a single NaN
    gyro sample must not leave a NaN integrator (and so NaN torque) for the rest of the flight."""
    I0 = jnp.array([0.1, -0.05, 0.02])
    rs = px4.RateState(I0, jnp.zeros(3), jnp.zeros(3), jnp.zeros(3, bool), jnp.zeros(3, bool), jnp.array(True))
    rc = jax.jit(px4.rate_control)
    _, rs1 = rc(jnp.array([0.3, 0.3, 0.0]), jnp.array([jnp.nan, 0.0, jnp.inf]), rs, GAINS, DT)
    assert bool(jnp.all(jnp.isfinite(rs1.integral)))
    np.testing.assert_allclose(
        np.asarray(rs1.integral)[[0, 2]], np.asarray(I0)[[0, 2]]
    )  # non-finite axes keep their value
    assert float(rs1.integral[1]) != float(I0[1])  # the finite axis still integrates
    # with finite samples again the integrator (and the torque) stay finite
    rs1 = rs1._replace(last_rate=jnp.zeros(3), rate_dot=jnp.zeros(3))
    torque, rs2 = rc(jnp.array([0.3, 0.0, 0.0]), jnp.zeros(3), rs1, GAINS, DT)
    assert bool(jnp.all(jnp.isfinite(torque))) and bool(jnp.all(jnp.isfinite(rs2.integral)))
