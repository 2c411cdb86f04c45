"""Rotor level of the Iris (Section 2.3.3): (2.26)-(2.31), RotorS drag, PX4 chain, limits, motor lag."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from jaxaero.models import rotations as rot
from jaxaero.models import rotors as r

P = r.RotorParams.iris()
# eager op-by-op dispatch is slow on the shared 2-core machine: jit the calls under test
MIX = jax.jit(r.px4_mix, static_argnums=3)
WRENCH = jax.jit(r.rotor_wrench)
ZERO3 = jnp.zeros(3)
I3 = jnp.eye(3)


def test_scaling_S_matches_thesis():
    S = np.asarray(r.px4_scaling(P))
    # (2.31): S = [20, 1.8383, 1.8383, 0.9546] to 4 significant digits
    np.testing.assert_allclose(S, [20.0, 1.8383, 1.8383, 0.9546], rtol=1e-4)
    # S is not hard-coded: it follows C_T and C_Omega
    np.testing.assert_allclose(r.px4_scaling(r.RotorParams.iris(C_T=1e-5)), 2 * S, rtol=1e-12)


def test_allocation_and_mixer_are_consistent():
    """(2.28) and (2.29) number the rotors the same way: A K_P is diagonal with a positive diagonal."""
    AK = np.asarray(r.allocation_matrix(P) @ r.K_P)
    off = AK - np.diag(np.diag(AK))
    assert np.all(np.diag(AK) > 0)
    assert np.max(np.abs(off)) < 1e-4 * np.min(np.diag(AK))  # only the 4-digit rounding of K_P
    # the (-1)^i spin pattern printed in (2.26d) would break this (yaw row no longer decoupled)
    bad = r.RotorParams.iris(spin=[-1.0, 1.0, -1.0, 1.0])
    AKb = np.asarray(r.allocation_matrix(bad) @ r.K_P)
    assert np.max(np.abs(AKb - np.diag(np.diag(AKb)))) > 1e-2 * np.min(np.abs(np.diag(AKb)))


def test_arm_geometry_px4_quad_x():
    arm = np.asarray(r.arm_positions(P))
    np.testing.assert_allclose(arm, [[0.13, 0.22, 0], [-0.13, -0.2, 0], [0.13, -0.22, 0], [-0.13, 0.2, 0]])


def test_allocation_equals_per_rotor_sum_at_zero_airspeed():
    rng = np.random.default_rng(0)
    Om = jnp.asarray(rng.uniform(300, 1000, (20, 4)))
    F, tau = jax.vmap(WRENCH, (0, None, None, None, None, None))(Om, ZERO3, ZERO3, I3, ZERO3, P)
    w = jnp.einsum("ij,bj->bi", r.allocation_matrix(P), Om**2)
    np.testing.assert_allclose(F[:, :2], 0.0, atol=1e-12)
    np.testing.assert_allclose(-F[:, 2], w[:, 0], rtol=1e-12)
    np.testing.assert_allclose(tau, w[:, 1:], rtol=1e-10, atol=1e-12)
    # inverse
    np.testing.assert_allclose(jax.vmap(r.wrench_to_omega_sq, (0, 0, None))(w[:, 0], w[:, 1:], P), Om**2, rtol=1e-9)


def test_px4_chain_reproduces_requested_wrench():
    rng = np.random.default_rng(1)
    for _ in range(10):
        ubar = rng.uniform(6.0, 15.0)  # PX4 range: at most 4 C_T C_Omega^2 = 20 N
        tau = jnp.asarray(rng.uniform(-0.1, 0.1, 3) * [1, 1, 0.3])
        Om, sat = MIX(ubar, tau, P, True)
        assert not bool(jnp.any(sat))
        F, T = WRENCH(Om, ZERO3, ZERO3, I3, ZERO3, P)
        np.testing.assert_allclose(-F[2], ubar, rtol=1e-4)
        # residual only from the 4-digit K_P (A K_P off-diagonal 2e-5 relative)
        np.testing.assert_allclose(T, tau, rtol=1e-4, atol=1e-4 * ubar * 0.22)
    # saturated: flags set, clipped to the PX4 range (C_Omega) and the motor limit
    Om, sat = MIX(60.0, jnp.array([3.0, 0.0, 0.0]), P, True)
    assert bool(jnp.any(sat))
    assert bool(jnp.all((Om >= 0) & (Om <= P.C_Omega)))
    assert float(jnp.min(Om)) == 0.0 or float(jnp.max(Om)) == float(P.C_Omega)
    F, T = WRENCH(Om, ZERO3, ZERO3, I3, ZERO3, P)
    assert abs(float(T[0]) - 3.0) > 0.1  # the saturated command does not realise the request


def test_clip_rotor_speeds():
    Om, sat = r.clip_rotor_speeds(jnp.array([-10.0, 500.0, 1100.0, 1500.0]), P)
    np.testing.assert_allclose(Om, [0.0, 500.0, 1100.0, 1100.0])
    np.testing.assert_array_equal(sat, [True, False, False, True])


def test_rotor_drag_and_rolling_moment():
    Om = jnp.array([600.0, 620.0, 640.0, 660.0])
    # pure vertical air velocity: no drag (it is along b3)
    F0, T0 = WRENCH(Om, ZERO3, ZERO3, I3, ZERO3, P)
    F, T = WRENCH(Om, jnp.array([0.0, 0.0, 3.0]), ZERO3, I3, ZERO3, P)
    np.testing.assert_allclose(F, F0, atol=1e-12)
    np.testing.assert_allclose(T, T0, atol=1e-12)
    # forward flight: drag -C_D sum(Omega) v, opposing the motion
    v = jnp.array([4.0, -1.0, 0.0])
    F, T = WRENCH(Om, v, ZERO3, I3, ZERO3, P)
    np.testing.assert_allclose(F - F0, -P.C_D * jnp.sum(Om) * v, rtol=1e-12)
    # rolling moment and drag moment, computed independently
    arm = np.asarray(r.arm_positions(P))
    exp = np.zeros(3)
    for i in range(4):
        d = -float(P.C_D) * float(Om[i]) * np.asarray(v)
        exp += np.cross(arm[i], d) - float(P.spin[i]) * float(P.C_R) * float(Om[i]) * np.asarray(v)
    np.testing.assert_allclose(T - T0, exp, rtol=1e-10, atol=1e-14)
    # wind: only the air-relative velocity matters
    F_w, T_w = WRENCH(Om, v, ZERO3, I3, v, P)
    np.testing.assert_allclose(F_w, F0, atol=1e-12)
    np.testing.assert_allclose(T_w, T0, atol=1e-12)
    # frame: v_Q in N is rotated into B (yaw 90 deg: north becomes body -y)
    R = rot.euler_to_R(jnp.array([0.0, 0.0, jnp.pi / 2]))
    vA = r.rotor_air_velocity(R, jnp.array([1.0, 0.0, 0.0]), ZERO3, ZERO3, P)
    np.testing.assert_allclose(vA, np.tile([0.0, -1.0, 0.0], (4, 1)), atol=1e-12)


def test_yaw_rate_drag_damps_rotation():
    Om = jnp.full(4, 700.0)
    F0, T0 = WRENCH(Om, ZERO3, ZERO3, I3, ZERO3, P)
    wz = 2.0
    F, T = WRENCH(Om, ZERO3, jnp.array([0.0, 0.0, wz]), I3, ZERO3, P)
    arm = np.asarray(r.arm_positions(P))
    # hub velocities w x r_i cancel in sum (sum r_i = 0); their drag moment opposes the yaw rate
    np.testing.assert_allclose(F, F0, atol=1e-12)
    exp = -float(P.C_D) * 700.0 * wz * np.sum(arm[:, 0] ** 2 + arm[:, 1] ** 2)
    assert float(T[2] - T0[2]) < 0
    np.testing.assert_allclose(T[2] - T0[2], exp, rtol=1e-10)


def test_motor_step():
    cmd = jnp.array([800.0, 500.0, 0.0, 1200.0])
    Om = jnp.array([500.0, 500.0, 300.0, 900.0])
    np.testing.assert_allclose(r.motor_step(Om, cmd, 1e-3, P), jnp.clip(cmd, 0, P.Omega_max))  # tau_m = 0
    p = r.RotorParams.iris(tau_m=0.02)
    one = r.motor_step(Om, cmd, 0.01, p)
    two = r.motor_step(r.motor_step(Om, cmd, 0.005, p), cmd, 0.005, p)
    np.testing.assert_allclose(one, two, rtol=1e-12)  # exact discretisation composes
    np.testing.assert_allclose(one[:3], cmd[:3] + np.exp(-0.5) * (Om[:3] - cmd[:3]), rtol=1e-12)
    assert float(one[3]) <= float(p.Omega_max)
    # the ODE form agrees with the exact step for small dt
    np.testing.assert_allclose(Om + 1e-6 * r.motor_derivative(Om, cmd, p), r.motor_step(Om, cmd, 1e-6, p), rtol=1e-8)


def test_jit_vmap_grad():
    rng = np.random.default_rng(2)
    Om = jnp.asarray(rng.uniform(400, 900, (4, 4)))
    v = jnp.asarray(rng.normal(size=(4, 3)))
    w = jnp.asarray(rng.normal(size=(4, 3)))
    R = jax.vmap(rot.euler_to_R)(jnp.asarray(rng.uniform(-0.5, 0.5, (4, 3))))
    out = jax.vmap(WRENCH, (0, 0, 0, 0, None, None))(Om, v, w, R, ZERO3, P)
    for i in range(4):
        Fi, Ti = r.rotor_wrench(Om[i], v[i], w[i], R[i], ZERO3, P)
        np.testing.assert_allclose(out[0][i], Fi, rtol=1e-12)
        np.testing.assert_allclose(out[1][i], Ti, rtol=1e-12)
    check_grads(
        jax.jit(lambda o, vv: jnp.concatenate(r.rotor_wrench(o, vv, w[0], R[0], ZERO3, P))),
        (Om[0], v[0]),
        order=1,
        modes=["rev"],
    )
    g = jax.grad(lambda u: jnp.sum(r.px4_mix(u, jnp.array([0.1, 0.0, 0.0]), P)))(15.0)
    assert np.isfinite(float(g)) and float(g) > 0


def test_invalid_params_raise():
    with pytest.raises(ValueError, match="RotorParams.C_T"):
        r.RotorParams.iris(C_T=-1.0)
    with pytest.raises(ValueError, match="RotorParams.ell"):
        r.RotorParams.iris(ell=[0.2, 0.1, 0.2])
    with pytest.raises(ValueError, match="RotorParams.tau_m"):
        r.RotorParams.iris(tau_m=-0.1)
    with pytest.raises(ValueError, match="RotorParams.spin"):
        r.RotorParams.iris(spin=[1.0, 1.0, 0.0, -1.0])
    with pytest.raises(ValueError, match="RotorParams.Omega_max"):
        r.RotorParams.iris(Omega_max=0.0)
