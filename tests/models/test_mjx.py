"""MJX slung-load plant: rotor aerodynamics by hand, state maps, agreement with the analytic model (2.14).

MJX compiles slowly on CPU, so there are two MJX rollouts only (agreement, px4 chain with wind); the
rest are pure-JAX checks.
"""

import numpy as np
import pytest

mjx_mod = pytest.importorskip("mujoco.mjx")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402

from jaxaero import sim  # noqa: E402
from jaxaero.models import rotations as rot  # noqa: E402
from jaxaero.models import rotors as RM  # noqa: E402
from jaxaero.models.mjx import plant as P  # noqa: E402
from jaxaero.models.mjx import statemap as S  # noqa: E402

sls = pytest.importorskip("jaxaero.models.sls")


# ---------------------------------------------------------------------------------------------
# rotor aerodynamics against hand computations


def _level_state(pl, v_Q=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), Omega=(0.0, 0.0, 0.0, 0.0), eta=(0.0, 0.0, 0.0)):
    """Plant state with the drone at the origin (hanging load at rest relative to it) and given rates."""
    x = pl.from_analytic(jnp.zeros(16).at[5:8].set(jnp.asarray(eta)), Omega=jnp.asarray(Omega))
    return x.at[9:12].set(jnp.asarray(v_Q)).at[12:15].set(jnp.asarray(omega))


def test_plant_rotor_wrench_hover_in_side_wind_by_hand():
    # level, at rest, 5 m/s wind along n2, all rotors at 1000 rad/s: every hub sees v_A = [0, -5, 0] in B
    rp = P.RotorParams.iris(C_D=0.000175, C_R=1e-6)
    pl = P.MJXSLSPlant(rotors=rp, actuation="px4", wind=jnp.array([0.0, 5.0, 0.0]))
    F, tau, _ = pl.body_wrench(0.0, _level_state(pl, Omega=(1000.0,) * 4), jnp.zeros(4), 0.002)
    # thrust 4 * 5e-6 * 1000^2 = 20 N up (-b3); drag 4 * 1000 * 1.75e-4 * 5 = 3.5 N downwind (+b2)
    np.testing.assert_allclose(F, [0.0, 3.5, -20.0], atol=1e-12)
    # drag moments x_i F_y cancel (sum x_i = 0); rolling moments and rotor torques cancel pairwise
    np.testing.assert_allclose(tau, 0.0, atol=1e-12)
    # per rotor (2.26c) with the physical sign -sigma_i: rotor 1 (ccw, sigma = +1) gets
    # -1e-6 * 1000 * [0, -5, 0] = [0, +5e-3, 0], rotor 3 (cw) the opposite
    parts = RM.rotor_forces(jnp.full(4, 1000.0), jnp.tile(jnp.array([0.0, -5.0, 0.0]), (4, 1)), rp)
    np.testing.assert_allclose(parts["rolling"][0], [0.0, 5e-3, 0.0], atol=1e-15)
    np.testing.assert_allclose(parts["rolling"][2], [0.0, -5e-3, 0.0], atol=1e-15)
    np.testing.assert_allclose(parts["torque"][:, 2], [0.25, 0.25, -0.25, -0.25])  # C_M C_T Omega^2


def test_plant_rolling_moment_sign_is_physical():
    """Only rotor 1 (front right, counter-clockwise seen from above) spins and the drone flies forward:
    its right blade advances, lifts more and rolls the drone left, a moment along -b1 of size
    C_R Omega v (RotorS ``-|omega| turning_direction C_R v_perp`` with ccw = +1)."""
    rp = P.RotorParams.iris(C_D=0.0, C_R=1e-6)
    pl = P.MJXSLSPlant(rotors=rp, actuation="px4")
    Om, v = 800.0, 4.0
    x = _level_state(pl, v_Q=(v, 0.0, 0.0), Omega=(Om, 0.0, 0.0, 0.0))
    F, tau, _ = pl.body_wrench(0.0, x, jnp.zeros(4), 0.002)
    T = 5e-6 * Om**2
    r1 = np.array([0.13, 0.22, 0.0])
    tau_thrust = np.cross(r1, [0.0, 0.0, -T])  # (-l1 T, l2 T, 0) of (2.28)
    tau_yaw = np.array([0.0, 0.0, 0.05 * T])  # reaction torque of a ccw rotor: +NED yaw
    np.testing.assert_allclose(F, [0.0, 0.0, -T], atol=1e-12)
    np.testing.assert_allclose(np.asarray(tau) - tau_thrust - tau_yaw, [-1e-6 * Om * v, 0.0, 0.0], atol=1e-14)
    # sideways flight (+b2): the rear blade advances, the tail lifts (nose down), a moment along -b2
    x = _level_state(pl, v_Q=(0.0, v, 0.0), Omega=(Om, 0.0, 0.0, 0.0))
    _, tau, _ = pl.body_wrench(0.0, x, jnp.zeros(4), 0.002)
    np.testing.assert_allclose(np.asarray(tau) - tau_thrust - tau_yaw, [0.0, -1e-6 * Om * v, 0.0], atol=1e-14)
    # the clockwise rotor 3 gets the opposite moment
    x = _level_state(pl, v_Q=(v, 0.0, 0.0), Omega=(0.0, 0.0, Om, 0.0))
    _, tau, _ = pl.body_wrench(0.0, x, jnp.zeros(4), 0.002)
    r3 = np.array([0.13, -0.22, 0.0])
    np.testing.assert_allclose(
        np.asarray(tau) - np.cross(r3, [0.0, 0.0, -T]) + np.array([0, 0, 0.05 * T]),
        [1e-6 * Om * v, 0.0, 0.0],
        atol=1e-14,
    )


def test_plant_rotor_wrench_general_case_by_hand():
    """The plant's rotor wrench (through jaxaero.models.rotors) against a numpy loop written from
    (2.26)-(2.27), with the rolling-moment sign -sigma_i, for a random attitude, velocity, rate and wind."""
    rp = P.RotorParams.iris(C_D=2e-4, C_R=3e-6)
    k1, k2, k3, k4, k5 = jax.random.split(jax.random.PRNGKey(1), 5)
    Om = 800.0 + 200.0 * jax.random.uniform(k1, (4,))
    eta = 0.3 * jax.random.normal(k2, (3,))
    vQ, w, vW = (jax.random.normal(k, (3,)) for k in (k3, k4, k5))
    pl = P.MJXSLSPlant(rotors=rp, actuation="px4", wind=vW)
    F, tau, _ = pl.body_wrench(0.0, _level_state(pl, vQ, w, Om, eta), jnp.zeros(4), 0.002)
    Rn = np.asarray(rot.euler_to_R(eta))
    arm = np.array([[0.13, 0.22, 0], [-0.13, -0.2, 0], [0.13, -0.22, 0], [-0.13, 0.2, 0]])
    Fh, th = np.zeros(3), np.zeros(3)
    for i in range(4):
        vA = Rn.T @ (np.asarray(vQ) - np.asarray(vW)) + np.cross(np.asarray(w), arm[i])
        vperp = np.array([vA[0], vA[1], 0.0])
        o = float(Om[i])
        f_i = np.array([0, 0, -5e-6 * o**2]) - 2e-4 * o * vperp
        sig = [1, 1, -1, -1][i]
        Fh += f_i
        th += np.cross(arm[i], f_i) - sig * 3e-6 * o * vperp + np.array([0, 0, sig * 0.05 * 5e-6 * o**2])
    np.testing.assert_allclose(F, Fh, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tau, th, rtol=1e-12, atol=1e-12)


def test_yaw_rate_drag_torque_by_hand():
    # pure yaw rate r: v_Ai = omega x l_i, drag yaw torque = -Omega C_D r sum |l_i|^2 (equal speeds)
    rp = P.RotorParams.iris(C_D=1e-4, C_R=0.0)
    pl = P.MJXSLSPlant(rotors=rp, actuation="px4")
    _, tau, _ = pl.body_wrench(0.0, _level_state(pl, omega=(0.0, 0.0, 2.0), Omega=(900.0,) * 4), jnp.zeros(4), 0.002)
    l2 = 2 * (0.13**2 + 0.22**2) + 2 * (0.13**2 + 0.2**2)
    np.testing.assert_allclose(tau[2], -900.0 * 1e-4 * 2.0 * l2, rtol=1e-12)
    np.testing.assert_allclose(tau[:2], 0.0, atol=1e-12)


def test_px4_scaling_and_mixer():
    rp = P.RotorParams.iris()
    # (2.31): S = [20, 1.8383, 1.8383, 0.9546]
    np.testing.assert_allclose(P.px4_scaling(rp), [20.0, 1.8383, 1.8383, 0.9546], atol=2e-4)
    # hover: K_P's first column is ones, so Omega = C_Omega sqrt(u / S1) on all rotors
    Om, sat = P.px4_mix(jnp.array([17.0, 0.0, 0.0, 0.0]), rp)
    np.testing.assert_allclose(Om, 1000.0 * np.sqrt(17.0 / 20.0))
    assert not bool(sat)
    # an unsaturated command is reproduced by the rotors to the rounding of the printed K_P (1e-4)
    u = jnp.array([15.0, 0.05, -0.08, 0.02])
    Om, sat = P.px4_mix(u, rp)
    np.testing.assert_allclose(RM.allocation_matrix(rp) @ Om**2, u, atol=2e-4 * 15.0)
    # saturation: more than 20 N cannot be produced, and is flagged
    Om, sat = P.px4_mix(jnp.array([30.0, 0.0, 0.0, 0.0]), rp)
    assert bool(sat) and float(jnp.max(Om)) <= 1000.0 + 1e-9


def test_motor_lag_exact_first_order():
    rp = P.RotorParams.iris()
    up = P.motor_lag(jnp.zeros(4), jnp.full(4, 800.0), 0.0125, rp, 0.0125, 0.025)
    np.testing.assert_allclose(up, 800.0 * (1 - np.exp(-1.0)))
    down = P.motor_lag(jnp.full(4, 800.0), jnp.zeros(4), 0.025, rp, 0.0125, 0.025)
    np.testing.assert_allclose(down, 800.0 * np.exp(-1.0))
    np.testing.assert_allclose(P.motor_lag(jnp.full(4, 990.0), jnp.full(4, 1500.0), 1.0, rp), float(rp.Omega_max))
    # symmetric time constants: the same as rotors.motor_step
    Om, cmd = jnp.array([500.0, 700.0, 300.0, 900.0]), jnp.array([800.0, 500.0, 0.0, 1000.0])
    np.testing.assert_allclose(
        P.motor_lag(Om, cmd, 0.004, rp, 0.02, 0.02),
        RM.motor_step(Om, cmd, 0.004, P.RotorParams.iris(tau_m=0.02)),
        rtol=1e-12,
    )


def test_params_validation():
    with pytest.raises(ValueError, match="C_T"):
        P.RotorParams.iris(C_T=-1.0)
    with pytest.raises(ValueError, match="m_C"):
        P.SLSBodyParams(m_C=0.0)
    with pytest.raises(ValueError, match="actuation"):
        P.MJXSLSPlant(actuation="magic")
    with pytest.raises(ValueError, match="tau_up"):
        P.MJXSLSPlant(tau_up=0.0)


# ---------------------------------------------------------------------------------------------
# state maps


def _random_analytic_states(key, n):
    ks = jax.random.split(key, 4)
    x = jnp.zeros((n, 16))
    x = x.at[:, 0:3].set(jax.random.normal(ks[0], (n, 3)))
    x = x.at[:, 3:5].set(jax.random.uniform(ks[1], (n, 2), minval=-1.2, maxval=1.2))
    x = x.at[:, 5:8].set(jax.random.uniform(ks[2], (n, 3), minval=-1.2, maxval=1.2) * jnp.array([1, 1, 2.5]))
    x = x.at[:, 8:16].set(jax.random.normal(ks[3], (n, 8)))
    return x


def test_statemap_round_trips():
    # every map jitted (eager dispatch of these vmaps was ~100 op-by-op compiles)
    xs = jax.jit(_random_analytic_states, static_argnums=1)(jax.random.PRNGKey(0), 64)
    qp, qv, sing = jax.jit(jax.vmap(lambda x: S.analytic_to_mjx(x, 1.3)))(xs)
    xb, sing2 = jax.jit(jax.vmap(lambda a, b: S.mjx_to_analytic(a, b, 1.3)))(qp, qv)
    np.testing.assert_allclose(xb, xs, atol=1e-10)
    assert not bool(jnp.any(sing)) and not bool(jnp.any(sing2))
    # the other direction, from MJX states with arbitrary (unit) quaternions and joint angles
    qp2, qv2, _ = jax.jit(jax.vmap(lambda a, b: S.analytic_to_mjx(S.mjx_to_analytic(a, b, 1.3)[0], 1.3)))(qp, qv)
    np.testing.assert_allclose(qp2, qp, atol=1e-10)
    np.testing.assert_allclose(qv2, qv, atol=1e-10)
    # quaternion <-> rotation
    R = jax.jit(jax.vmap(rot.euler_to_R))(xs[:, 5:8])
    np.testing.assert_allclose(jax.jit(jax.vmap(lambda R: S.quat_to_R(S.R_to_quat(R))))(R), R, atol=1e-12)


def test_statemap_flags_singular_pendulum():
    x = jnp.zeros(16).at[4].set(np.pi / 2)
    _, _, sing = S.analytic_to_mjx(x, 1.0)
    assert bool(sing)
    qp, qv, _ = S.analytic_to_mjx(jnp.zeros(16), 1.0)
    xa, sing = S.mjx_to_analytic(qp, qv.at[6].set(1.0), 1.0)
    assert not bool(sing) and bool(jnp.all(jnp.isfinite(xa)))


def test_statemap_matches_mujoco_kinematics():
    """p_L and v_L of the map equal MuJoCo's own load-body position and velocity (C bindings)."""
    m = P.load_sls_model(P.SLSBodyParams.analytic(L=1.0))
    d = mujoco.MjData(m)
    il = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "load_link")
    for x in np.asarray(_random_analytic_states(jax.random.PRNGKey(3), 5)):
        qp, qv, _ = S.analytic_to_mjx(jnp.asarray(x), 1.0)
        d.qpos[:], d.qvel[:] = np.asarray(qp), np.asarray(qv)
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.xpos[il], x[0:3], atol=1e-9)
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, il, vel, 0)  # [ang, lin] in world
        np.testing.assert_allclose(vel[3:], x[8:11], atol=1e-9)
        np.testing.assert_allclose(d.xmat[1].reshape(3, 3), rot.euler_to_R(jnp.asarray(x[5:8])), atol=1e-9)


# ---------------------------------------------------------------------------------------------
# MJX rollouts


def test_mjx_agrees_with_analytic_full_model():
    """Drag and wind off, ideal wrench input: MJX (RK4, dt = 2 ms) vs (2.14) (RK4, 2 ms), 5 s of random
    inputs held at 50 Hz: load positions agree to <= 1e-3 m (measured: ~2e-8 m)."""
    p = sls.SLSParams.table_3_1().without_drag()
    dt, cdt, T = 0.002, 0.02, 5.0
    pl = P.MJXSLSPlant(P.SLSBodyParams.from_sls(p), actuation="wrench", dt=dt)
    n = int(round(T / cdt))
    U = sls.hover_input(p)[None] + jax.random.uniform(
        jax.random.PRNGKey(0), (n, 4), minval=-1.0, maxval=1.0
    ) * jnp.array([1.0, 0.01, 0.01, 0.005])
    ctrl = lambda t, y: U[jnp.clip(jnp.round(t / cdt).astype(int), 0, n - 1)]  # noqa: E731
    xa0 = jnp.zeros(16).at[3].set(0.2).at[4].set(-0.1).at[11].set(0.3)
    # (jitted, under the suite's fast XLA flags: MJX compiles slowly on the CPU; the runs take < 1 s)
    tra = jax.jit(lambda: sim.simulate(lambda t, x, u: sls.full_dynamics(x, u, p), ctrl, xa0, T, dt, control_dt=cdt))()
    trm = jax.jit(lambda: sim.simulate(pl.discrete, ctrl, pl.from_analytic(xa0), T, dt, control_dt=cdt))()
    assert not bool(tra.diverged) and not bool(trm.diverged)
    xm = jax.vmap(lambda x: pl.to_analytic(x)[0])(trm.x)
    # the motion is far from trivial: the load travels metres and the pendulum swings
    assert float(jnp.max(jnp.linalg.norm(tra.x[:, :3] - xa0[:3], axis=1))) > 1.0
    err = float(jnp.max(jnp.linalg.norm(xm[:, :3] - tra.x[:, :3], axis=1)))
    assert err <= 1e-3, err
    assert float(jnp.max(jnp.abs(xm[:, 3:5] - tra.x[:, 3:5]))) <= 1e-4


def test_px4_chain_in_side_wind_momentum_balance():
    """PX4 mixer + motor lag + per-rotor drag in 5 m/s wind along n2, hover command from level rest:
    rotors stay at the hover speed, and the total momentum gains the hand-computed drag
    4 Omega_h C_D |v_W| along n2 (none along n1, n3)."""
    p = sls.SLSParams.table_3_1().without_drag()
    body = P.SLSBodyParams.from_sls(p)
    rp = P.RotorParams.iris(C_D=0.000175, C_R=1e-6)
    pl = P.MJXSLSPlant(body, rp, actuation="px4", wind=jnp.array([0.0, 5.0, 0.0]), dt=0.002)
    u_h = sls.hover_input(p)
    Om_h = pl.hover_speed()
    np.testing.assert_allclose(Om_h, np.sqrt(float(u_h[0]) / 4 / 5e-6))
    x0 = pl.from_analytic(jnp.zeros(16))
    tr = jax.jit(lambda: sim.simulate(pl.discrete, lambda t, y: u_h, x0, 0.1, 0.002, control_dt=0.02))()
    np.testing.assert_allclose(pl.split(tr.x_final)[2], Om_h, rtol=1e-9)
    xa = pl.to_analytic(tr.x_final)[0]
    M = float(p.m_Q + p.m_L + p.m_C)
    a = float(p.L) * float(p.m_Q + p.m_C / 2)
    qdot = S.pendulum_q_jacobian(xa[3], xa[4])
    qdot = qdot[0] * xa[11] + qdot[1] * xa[12]
    momentum = M * xa[8:11] - a * qdot  # dT/dv_L for the thin rod + point load
    F_drag = 4 * Om_h * 0.000175 * 5.0  # relative air speed stays ~5 m/s over 0.1 s
    np.testing.assert_allclose(momentum[1], F_drag * 0.1, rtol=0.02)
    assert abs(float(momentum[0])) < 1e-6 and abs(float(momentum[2])) < 1e-3 * F_drag * 0.1


def test_hexarotor_contact_force_matches_commanded_push():
    """Tarot 680 on a wall x = 0.6 m (tip on the wall), level-attitude PD plus the push m lambda_d n:
    the contact force MJX reports (constraint force on the free body) equals -m lambda_d n."""
    H = pytest.importorskip("jaxaero.models.hexarotor")
    prm = H.HexarotorParams.tarot680()
    wall = H.Plane(A1=jnp.asarray(0.0), A2=jnp.asarray(0.0), b=jnp.asarray(-0.6))
    hp = P.MJXHexarotorPlant(prm, wall, dt=0.002)
    lam_d = 5.0
    F_N = jnp.array([float(prm.m) * lam_d, 0.0, -float(prm.m) * 9.81])  # push along n + weight

    def ctrl(t, y):
        R = S.quat_to_R(y[3:7])
        eta = rot.R_to_euler(R)
        return jnp.concatenate([-(R.T @ F_N), -20.0 * eta - 3.0 * y[10:13]])  # u = [T_sum, tau_sum]

    tr = jax.jit(
        lambda: sim.simulate(hp.discrete, ctrl, hp.from_analytic(jnp.zeros(12)), 1.0, 0.002, control_dt=0.004)
    )()
    f_c = hp.split(tr.x_final)[3]
    np.testing.assert_allclose(f_c, [-float(prm.m) * lam_d, 0.0, 0.0], atol=0.02 * float(prm.m) * lam_d)
    # the robot stays at the wall (penetration below 1 mm, no drift along the wall)
    assert abs(float(tr.x_final[0])) < 1e-3 and abs(float(tr.x_final[2])) < 1e-3


# ---------------------------------------------------------------------------------------------
# SITL building blocks (pure JAX)


def test_sitl_figure8_start_is_on_the_reference():
    """The figure-8 runs start on y_d(0) with the reference velocity y_d'(0) (level, load hanging)."""
    from jaxaero.thesis import sitl
    from jaxaero.trajectories import derivatives

    scn = sitl.scenario("fig8_qsf0")
    pl = sitl.make_plant(scn)
    xa, sing = pl.to_analytic(sitl.initial_state(scn, pl))
    yd = np.asarray(derivatives(scn.ref(), 0.0, 2))
    assert not bool(sing)
    np.testing.assert_allclose(xa[0:3], yd[:3, 0], atol=1e-12)
    np.testing.assert_allclose(xa[8:11], yd[:3, 1], atol=1e-12)
    np.testing.assert_allclose(yd[:3, 2], 0.0, atol=1e-12)  # no acceleration needed at t = 0
    assert float(np.linalg.norm(yd[:3, 1])) > 1.0  # a start at rest would be 1.7 m/s off
    # the set-point runs start at rest at p0, 0.2 m below and 1 m beside the set point
    s = sitl.scenario("stab_qsf0")
    xa, _ = pl.to_analytic(sitl.initial_state(s, pl))
    np.testing.assert_allclose(xa[0:3], s.p0, atol=1e-12)
    np.testing.assert_allclose(xa[8:16], 0.0, atol=1e-12)


def test_sitl_batch_needs_one_design_model():
    from jaxaero.thesis import sitl

    with pytest.raises(ValueError, match="design model"):
        sitl.run_full_batch([sitl.scenario("fig8_qsf0"), sitl.scenario("fig8_qsf2")])
    with pytest.raises(ValueError, match="t_final"):
        sitl.run_full_batch([sitl.scenario("stab_qsf0"), sitl.scenario("wind_qsf0")])


def test_sitl_metrics_on_a_known_trajectory():
    """metrics() on a hand-made trajectory: exponential approach with a 10 % overshoot in n1, a
    saturated first second (u_bar = 25 N > 20 N), a known steady offset in n2."""
    from jaxaero.thesis import sitl

    scn = sitl.scenario("stab_qsf0")
    pl = sitl.make_plant(scn)
    t = jnp.arange(0.0, 10.0, 0.02)
    e1 = jnp.exp(-t) * jnp.cos(1.2 * t) * 1.0  # starts at +1 m, overshoots
    e2 = -1.0 * jnp.exp(-2 * t) + 0.03  # starts at -0.97 m, 3 cm steady error
    yd = jnp.asarray(scn.y_d)
    xa = jnp.zeros((t.size, 16)).at[:, 0].set(yd[0] + e1).at[:, 1].set(yd[1] + e2).at[:, 2].set(yd[2])
    x = jax.jit(jax.vmap(lambda a: pl.from_analytic(a, Omega=jnp.full(4, 900.0))))(xa)
    u = jnp.zeros((t.size, 4)).at[:, 0].set(jnp.where(t < 1.0, 25.0, 17.0))
    tr = sim.Trajectory(t=t, x=x, u=u, aux={}, valid=jnp.ones(t.size, bool), x_final=x[-1])
    m = sitl.metrics(scn, tr, xa, pl)
    last = np.asarray(t) >= float(t[-1]) - 5.0
    np.testing.assert_allclose(m["steady"][1], np.mean(np.asarray(e2)[last]), rtol=1e-9)
    np.testing.assert_allclose(m["steady"][1], 0.03, atol=1e-4)
    np.testing.assert_allclose(m["sat_frac"], 0.1, atol=1e-9)
    np.testing.assert_allclose(m["peak_rotor"], 900.0)
    # overshoot of e1 past zero: max of -e1 (first minimum at 1.2 t = pi)
    np.testing.assert_allclose(m["overshoot"], float(jnp.max(-e1)), rtol=1e-9)
    # settling to 5 cm: the last time |e| >= 5 cm is where e2 ~ 0.03 - exp(-2 t) and e1 decay below it
    en = np.linalg.norm(np.stack([np.asarray(e1), np.asarray(e2)], 1), axis=1)
    assert m["settle"] == pytest.approx(float(np.asarray(t)[np.nonzero(en > 0.05)[0][-1] + 1]))
    assert not m["diverged"] and m["u_max"] == 25.0


def test_iandi_hexarotor_push_on_mjx_contact():
    """The I&I hybrid force-motion controller on the MJX hexarotor against the plane (5.126): the
    contact multiplier measured from MuJoCo's constraint force tracks lambda_d within 2 %."""
    from jaxaero.thesis import sitl

    tr, inf = sitl.hexarotor_push(lam_d=5.0, t_final=1.0, actuation="wrench")
    assert not bool(tr.diverged)
    t = np.asarray(tr.t)
    last = t >= 0.75
    assert np.all(inf["mode"][last] == 1)  # in contact mode
    np.testing.assert_allclose(inf["lam"][last].mean(), 5.0, rtol=0.02)
    # the force is along the plane normal [1, 1, 3] (no friction drag along the plane in steady pushing)
    f = inf["f_c"][last].mean(axis=0)
    n = np.array([1.0, 1.0, 3.0]) / np.sqrt(11.0)
    assert float(np.linalg.norm(f - (f @ n) * n)) < 0.05 * float(np.linalg.norm(f))
