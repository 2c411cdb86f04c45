"""I&I adaptive hybrid force-motion control (Chapter 5): predicted manifold dynamics, reductions to the
nominal controllers, steady-state behaviour of the Lyapunov law, the arm, and the hexarotor."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import sim
from jaxaero.control import iandi
from jaxaero.models import manipulators as man
from jaxaero.thesis import ch5
from jaxaero.trajectories import setpoint


# ---------------------------------------------------------------- Section 5.1


def test_scalar_example_vdot_is_below_bound_5_25():
    rng = np.random.default_rng(0)
    xs = jnp.asarray(rng.uniform(-2, 2, (200, 2)))

    @jax.jit
    @jax.vmap
    def vdot_and_bound(x, theta):
        xd = iandi.scalar_example_dynamics(x, iandi.scalar_example_control(x), theta)
        vdot = jax.grad(lambda xx: iandi.scalar_example_lyapunov(xx, theta))(x) @ xd
        return vdot, iandi.scalar_example_vdot_bound(x, theta)

    for theta in (-2.0, 0.5, 3.0):
        vdot, bound = vdot_and_bound(xs, jnp.full(xs.shape[0], theta))
        assert bool(jnp.all(vdot <= bound + 1e-12))
        assert bool(jnp.all(bound <= 1e-15))


def test_scalar_example_converges_without_knowing_theta():
    f = lambda t, x, u: iandi.scalar_example_dynamics(x, iandi.scalar_example_control(x), 2.0)
    _, xs = sim.integrate(f, jnp.array([1.2, 1.0]), lambda t: 0.0, 8.0, 1e-3)
    assert float(jnp.abs(xs[-1]).max()) < 1e-3


SYS, GAINS, THETA = iandi.thm512_example()


def test_thm512_z_dot_matches_prediction():
    """d/dt z along the closed loop (by autodiff of z) equals the predicted off-manifold dynamics."""
    f = iandi.thm512_closed_loop(THETA, SYS, GAINS)
    xas = jnp.asarray(np.random.default_rng(3).uniform(-1.5, 1.5, (40, 4)))

    @jax.jit
    @jax.vmap
    def both(xa):
        z_of = lambda s: iandi.thm512_z(s[:2], s[2:], THETA, SYS, GAINS)
        zdot = jax.jvp(z_of, (xa,), (f(0.0, xa),))[1]
        return zdot, iandi.thm512_z_dot(xa[:2], xa[2:], THETA, SYS, GAINS)

    zdot, pred = both(xas)
    assert float(jnp.abs(pred).max()) > 1e-2  # non-trivial points
    np.testing.assert_allclose(zdot, pred, atol=1e-10)


def test_thm512_closed_loop_regulates_and_z_lyapunov_decreases():
    f = iandi.thm512_closed_loop(THETA, SYS, GAINS)
    ts, xs = sim.integrate(f, jnp.array([1.0, -0.5, 0.0, 0.2]), lambda t: 0.0, 15.0, 1e-3)
    zs = jax.vmap(lambda s: iandi.thm512_z(s[:2], s[2:], THETA, SYS, GAINS))(xs)
    Vz = zs[:, 0] ** 2 / (2 * GAINS.gamma1) + THETA[1] * zs[:, 1] ** 2 / (2 * GAINS.gamma2)
    assert float(jnp.max(jnp.diff(Vz))) < 1e-12
    assert float(jnp.abs(xs[-1, :2]).max()) < 0.05 * float(jnp.abs(xs[0, :2]).max())


# ---------------------------------------------------------------- Section 5.2


def test_exact_law_gives_nominal_target_dynamics():
    """(5.45) with kf = 1: e2 = (1 + 2t) exp(-2t) (kp = kv = 4) and f1 = fd after the first sample."""
    tr = ch5.run(ch5.section_5_2("exact", t_final=4.0))
    t = np.asarray(tr.t)
    e2 = np.asarray(tr.aux["e2"])
    np.testing.assert_allclose(e2, (1 + 2 * t) * np.exp(-2 * t), atol=2e-3)  # zero-order hold at 1 ms
    np.testing.assert_allclose(np.asarray(tr.aux["f1"])[1:], 1.0, atol=1e-12)


def _z_along(xs, A, gains):
    ref_d = jnp.array([1.0, 0.0, 0.0])
    return jax.vmap(lambda s: iandi.cartesian_iandi_z(s[:6], s[6], A, ref_d, gains))(xs), jax.vmap(
        lambda s: iandi.cartesian_iandi_z_rate(s[:6], A, ref_d, 1.0, gains)
    )(xs)


def test_iandi_manifold_error_obeys_predicted_dynamics():
    """z(t) = z(0) exp(int_0^t -gamma A (r^2 + fd^2) / (1 + A^2)) to integration accuracy (5.62 corrected)."""
    for A in (1.0, 2.5):
        params = man.CartesianLineParams(A=A, b=1.0)
        gains = iandi.HybridGains(kp=4.0, kv=4.0, kf=1.0, gamma=1.0)
        f = iandi.cartesian_iandi_ode(params, setpoint([1.0]), 1.0, gains)
        ref_d = jnp.array([1.0, 0.0, 0.0])

        def g(t, s, u):  # the closed loop plus l_dot = predicted rate, in the same RK4
            xx = jnp.concatenate([s[:4], jnp.zeros(2)])
            return jnp.concatenate([f(t, s[:5]), iandi.cartesian_iandi_z_rate(xx, A, ref_d, 1.0, gains)[None]])

        x0 = jnp.concatenate([man.cartesian_state(0.0, 0.0, params)[:4], jnp.array([0.8, 0.0])])
        ts, xs = sim.integrate(g, x0, lambda t: 0.0, 6.0, 1e-3)
        xx = jnp.concatenate([xs[:, :4], jnp.zeros((xs.shape[0], 2)), xs[:, 4:5]], axis=1)
        z, _ = _z_along(xx, A, gains)
        pred = z[0] * jnp.exp(xs[:, 5])
        assert float(jnp.max(jnp.abs(z - pred))) < 1e-9 * abs(float(z[0]))
        assert abs(float(z[-1])) < abs(float(z[0])) * math.exp(-gains.gamma * A / (1 + A**2) * 6.0) * 1.01


def test_iandi_on_manifold_reduces_to_exact_controller():
    """Starting on the manifold (A_hat + beta = A), the I&I loop equals the exact controller (5.45)."""
    exact = ch5.run(ch5.section_5_2("exact", t_final=3.0))
    ii = ch5.run(ch5.section_5_2("iandi", A_hat0=1.0, t_final=3.0))  # beta(0) = 0 since e2_dot(0) = 0
    # sampled at 1 ms with the force read one step late and A_hat Euler-integrated: O(dt) apart
    np.testing.assert_allclose(ii.x[:, :4], exact.x[:, :4], atol=5e-3)
    np.testing.assert_allclose(ii.aux["theta"], 1.0, atol=5e-3)
    # and in continuous time the manifold is exactly invariant
    params = man.CartesianLineParams.section_5_2()
    gains = iandi.HybridGains(gamma=1.0)
    f = iandi.cartesian_iandi_ode(params, setpoint([1.0]), 1.0, gains)
    _, xs = sim.integrate(f, jnp.array([-1.0, 0.0, 0.0, 0.0, 1.0]), lambda t: 0.0, 3.0, 1e-3)
    xx = jnp.concatenate([xs[:, :4], jnp.zeros((xs.shape[0], 2)), xs[:, 4:]], axis=1)
    z, _ = _z_along(xx, 1.0, gains)
    assert float(jnp.abs(z).max()) < 1e-9  # RK4 at 1 ms
    t = 1e-3 * np.arange(xs.shape[0])
    np.testing.assert_allclose(1.0 - xs[:, 1], (1 + 2 * t) * np.exp(-2 * t), atol=1e-10)


def test_lyapunov_law_keeps_predicted_steady_state_error_iandi_converges():
    ly = ch5.run(ch5.section_5_2("lyapunov", t_final=12.0))
    e2, A_hat = float(ly.aux["e2"][-1]), float(ly.aux["A_hat"][-1])
    A, fd, kp = 1.0, 1.0, 4.0
    # steady state of (5.50b) with e2_dot = 0, kf = 1: kp e2 (1 + A A_hat) = -(A - A_hat) fd
    e2_pred = -(A - A_hat) * fd / (kp * (1 + A * A_hat))
    assert abs(float(ly.aux["e2_dot"][-1])) < 1e-4
    assert e2 == pytest.approx(e2_pred, abs=1e-4)
    assert abs(A - A_hat) > 0.1 and abs(e2) > 0.02
    assert abs(fd - float(ly.aux["f1"][-1])) > 0.1
    ii = ch5.run(ch5.section_5_2("iandi", t_final=12.0))
    # |z(T)| <= |z(0)| exp(-gamma A fd^2 T / (1 + A^2)) = 0.2 e^-6; A_tilde = beta - z, beta -> 0
    bound = 0.2 * math.exp(-0.5 * 12.0) * 1.1
    assert abs(A - float(ii.aux["A_hat"][-1])) < bound
    assert abs(float(ii.aux["e2"][-1])) < bound
    assert abs(fd - float(ii.aux["f1"][-1])) < bound
    for tr in (ly, ii):
        r0, r1 = man.cartesian_constraint(tr.x_final, man.CartesianLineParams.section_5_2())
        assert abs(float(r0)) < 1e-10 and abs(float(r1)) < 1e-10


def test_cartesian_iandi_vmap_over_estimates_equals_loop():
    def final(A_hat0):
        s = ch5.section_5_2("iandi", A_hat0=A_hat0, t_final=1.0)
        return ch5.run(s).x_final

    a0 = jnp.array([0.3, 0.8, 1.5])
    np.testing.assert_allclose(jax.jit(jax.vmap(final))(a0), jnp.stack([final(a) for a in a0]), atol=1e-12)


def test_plane_controller_validation():
    from jaxaero.control import se3
    from jaxaero.models import hexarotor as hx

    p, g = hx.HexarotorParams.tarot680(), se3.SE3Gains.table_5_2()
    ref = lambda t: jnp.zeros(5) + 0.0 * t
    with pytest.raises(ValueError, match="PlaneContactGains.f_on"):
        iandi.PlaneContactGains(f_on=0.1, f_off=0.2)
    with pytest.raises(ValueError, match="PlaneContactGains.lam_d"):
        iandi.PlaneContactGains(lam_d=-1.0)
    with pytest.raises(ValueError, match="sensor"):
        iandi.plane_controller(p, g, ref, iandi.PlaneContactGains(), control_dt=1e-3, sensor="6dof")
    with pytest.raises(ValueError, match="ratio"):
        iandi.plane_controller(p, g, ref, iandi.PlaneContactGains(), control_dt=1e-3, sensor="1dof", form="ratio")


@pytest.mark.parametrize(
    "build, field",
    [
        (lambda: iandi.HybridGains(kp=0.0), "HybridGains.kp"),
        (lambda: iandi.HybridGains(gamma=0.0), "HybridGains.gamma"),
        (lambda: iandi.cartesian_controller("pid", setpoint([0.0]), 1.0, iandi.HybridGains(), control_dt=1e-3), "law"),
    ],
)
def test_gain_validation(build, field):
    with pytest.raises(ValueError, match=field):
        build()


# ---------------------------------------------------------------- Section 5.2.3


def test_arm_iandi_converges_and_keeps_constraint():
    s = ch5.section_5_2_3(t_final=15.0)
    tr = ch5.run(s)
    assert not bool(tr.diverged)
    assert abs(float(tr.aux["e2"][-1])) < 1e-6
    assert abs(float(tr.aux["A_hat"][-1]) - 1.0) < 1e-6
    assert abs(float(tr.aux["f1"][-1]) - 10.0) < 1e-5
    assert float(jnp.max(tr.aux["inner_gain"])) < 1.0
    r0, r1 = man.arm_constraint(tr.x_final, s.info["params"])
    assert abs(float(r0)) < 1e-9 and abs(float(r1)) < 1e-9


def test_arm_thesis_literal_5_75_does_not_reach_the_set_point():
    """(5.75) without force compensation leaves X_e_ddot = F_n + Lambda^-1 f: it does not converge here."""
    tr = ch5.run(ch5.section_5_2_3(t_final=6.0, force_compensation=False))
    bad = bool(tr.diverged) or abs(float(tr.aux["e2"][-1])) > 1e-2 or abs(float(tr.aux["f1"][-1]) - 10.0) > 0.1
    assert bad


# ---------------------------------------------------------------- Section 5.4-5.5: hexarotor


def _hex_closed_loop(sensor, A_hat0_P, gamma=0.95, lam_d=5.0):
    """Continuous-time loop with an ideal instantaneous sensor: xa = [x (12), P_hat (2), l (1)],
    l_dot = the predicted log-rate of z (3-DoF: -gamma lambda / m; 1-DoF: -gamma f_n / m)."""
    from jaxaero.control import se3
    from jaxaero.models import hexarotor as hx
    from jaxaero.models import rotations as rot

    params = hx.HexarotorParams.tarot680(ee_model="thesis")
    plane = hx.Plane.thesis_5_126()
    gains = iandi.PlaneContactGains(gamma=gamma, lam_d=lam_d)
    se3c = se3.fully_actuated_se3(params, se3.SE3Gains.table_5_2())
    ref_q = jnp.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    R_d = rot.euler_to_R(jnp.array([0.1, 0.2, 0.3]))
    m, n3 = params.m, rot.E3

    def f(t, xa, u=None):
        x, P = xa[:12], xa[12:14]
        pE, vE = hx.end_effector(x, params)
        beta = gamma * (ref_q[:, 1] - vE[1:])
        th_P = P + beta
        theta = th_P / jnp.sqrt(1 - th_P @ th_P) if sensor == "1dof" else th_P
        F, _, _ = iandi.plane_iandi_law(pE, vE, 0.0, theta - beta, ref_q, gains, m)
        R = rot.euler_to_R(x[3:6])
        tau = se3c(x, x[:3], x[6:9], jnp.zeros(3), R_d, jnp.zeros(3), jnp.zeros(3))[3:]
        w = jnp.concatenate([R.T @ (m * (F + params.g * n3)), tau])
        xdot, lam_a, _ = hx.contact_dynamics(x, w, params, plane)
        lam = m * lam_a
        if sensor == "ratio":
            f_e = -lam * jnp.array([1.0, 1.0, 3.0])
            _, P_dot, _ = iandi.plane_iandi_law(pE, vE, lam, P, ref_q, gains, m, f_e=f_e, form="ratio")
            rate = -gamma * lam_d / m + 0.0 * lam
        elif sensor == "1dof":
            f_n = lam * jnp.sqrt(11.0)
            P_dot = -gamma * (F[1:] + (f_n / m) * th_P)
            rate = -gamma * f_n / m
        else:
            _, P_dot, _ = iandi.plane_iandi_law(pE, vE, lam, P, ref_q, gains, m, F_real=F)
            rate = -gamma * lam / m
        return jnp.concatenate([xdot, P_dot, rate[None]])

    y0 = ch5.hexarotor_y0(params, (0.0, 0.0, 0.0))[:12]
    return f, jnp.concatenate([y0, jnp.asarray(A_hat0_P), jnp.zeros(1)]), params


@pytest.mark.parametrize("sensor", ["3dof", "1dof", "ratio"])
def test_hexarotor_manifold_error_obeys_5_119(sensor):
    """z = A_hat - A + gamma e_dot obeys z_dot = -gamma lambda z / m (1-DoF: -gamma f_n z / m in phi;
    the 3-DoF "ratio" form: (5.119) literally, -gamma lambda_d z / m)."""
    A = jnp.array([1.0, 3.0])
    P_true = A / jnp.sqrt(11.0) if sensor == "1dof" else A
    A0 = jnp.array([0.3, 1.5])
    P0 = A0 / jnp.sqrt(1 + A0 @ A0) if sensor == "1dof" else A0
    f, xa0, params = _hex_closed_loop(sensor, P0)
    _, xs = sim.integrate(f, xa0, lambda t: 0.0, 3.0, 1e-3)
    vE = xs[:, 7:9]
    z = xs[:, 12:14] - P_true + 0.95 * (0.0 - vE)
    pred = z[0] * jnp.exp(xs[:, 14:15])
    assert float(jnp.max(jnp.abs(z - pred))) < 1e-7 * float(jnp.abs(z[0]).max())
    assert float(jnp.abs(z[-1]).max()) < 0.05 * float(jnp.abs(z[0]).max())  # it did converge
    # the end effector stayed on the plane (q1 = n . p_E + b)
    q1 = xs[:, 0] + params.r_e[0] + xs[:, 1] + 3 * xs[:, 2]
    assert float(jnp.abs(q1).max()) < 1e-8


def test_hexarotor_exact_estimate_reduces_to_nominal():
    """A_hat(0) = A at rest (z = 0) gives the nominal controller (5.109)-(5.113) to O(dt)."""
    f, xa0, _ = _hex_closed_loop("3dof", jnp.array([1.0, 3.0]))
    _, xs = sim.integrate(f, xa0, lambda t: 0.0, 2.0, 1e-3)
    theta = xs[:, 12:14] + 0.95 * (0.0 - xs[:, 7:9])
    assert float(jnp.abs(theta - jnp.array([1.0, 3.0])).max()) < 1e-9
    ii = ch5.run(ch5.hexarotor_stabilisation(A_hat0=(1.0, 3.0), t_final=2.0, mode0=1))
    nom = ch5.run(ch5.hexarotor_stabilisation(A_hat0=(1.0, 3.0), t_final=2.0, mode0=1, A_known=(1.0, 3.0)))
    # sampled at 1 ms with the force read one step late: equal to O(dt) (velocities reach ~2.5 m/s)
    np.testing.assert_allclose(ii.x[:, :12], nom.x[:, :12], atol=1e-2)
    assert float(jnp.abs(ii.aux["theta"] - jnp.array([1.0, 3.0])).max()) < 2e-2


def test_hexarotor_stabilisation_meets_thesis_claims_and_force_is_consistent():
    from jaxaero.models import hexarotor as hx

    s = ch5.hexarotor_stabilisation(t_final=5.0)
    tr = ch5.run(s)
    a = tr.aux
    assert not bool(tr.diverged) and not bool(jnp.any(a["singular"]))
    # "in under 5 s": p_E -> (-7, 1, 2), A_hat -> (1, 3), lambda -> 5 N
    np.testing.assert_allclose(a["pE"][-1], [-7.0, 1.0, 2.0], atol=1e-2)
    np.testing.assert_allclose(a["theta"][-1], [1.0, 3.0], atol=1e-3)
    assert abs(float(a["lam"][-1]) - 5.0) < 1e-2
    np.testing.assert_allclose(tr.x_final[3:6], [0.1, 0.2, 0.3], atol=2e-3)
    # constraint and force readings consistent along the contact phase
    _params, _plane = s.info["params"], s.info["plane"]
    contact = np.asarray(a["mode"]) == iandi.MODE_CONTACT
    pE = np.asarray(a["pE"])
    q1 = pE @ np.array([1.0, 1.0, 3.0]) + 0.0
    assert np.abs(q1[contact]).max() < 1e-4
    f_body = np.asarray(tr.x[:, 12:15])
    R = jax.vmap(lambda e: hx.rot.euler_to_R(e))(tr.x[:, 3:6])
    f_world = np.einsum("nij,nj->ni", np.asarray(R), f_body)
    n = np.array([1.0, 1.0, 3.0])
    # f_world = -lambda n and f_normal = |n| lambda
    np.testing.assert_allclose(f_world[contact], -np.asarray(a["lam"])[contact, None] * n, atol=1e-9)
    np.testing.assert_allclose(np.asarray(tr.x[contact, 15]), np.sqrt(11) * np.asarray(a["lam"])[contact], atol=1e-9)
    assert np.all(np.asarray(a["lam"])[contact] >= 0)


def test_hexarotor_one_dof_sensor_converges():
    tr = ch5.run(ch5.hexarotor_stabilisation(sensor="1dof", t_final=5.0))
    np.testing.assert_allclose(tr.aux["theta"][-1], [1.0, 3.0], atol=1e-3)
    assert abs(float(tr.aux["lam"][-1]) - 5.0) < 1e-2


def test_hexarotor_approach_contact_liftoff_switches_without_chattering():
    s = ch5.hexarotor_approach_lift(t_final=12.0)
    tr = ch5.run(s)
    mode = np.asarray(tr.aux["mode"])
    switches = np.nonzero(np.diff(mode))[0]
    assert len(switches) == 2, switches  # approach -> contact -> retreat, once each
    assert mode[0] == iandi.MODE_APPROACH and mode[-1] == iandi.MODE_RETREAT
    t_contact = float(tr.t[switches[0] + 1])
    assert 0.5 < t_contact < 2.0  # 0.3 m at 0.3 m/s, detected promptly
    np.testing.assert_allclose(tr.aux["theta"][switches[1]], [1.0, 3.0], atol=0.05)
    # after lift-off: off the plane, no force
    pE = np.asarray(tr.aux["pE"][-1])
    assert pE @ np.array([1.0, 1.0, 3.0]) < -0.3
    assert float(tr.x[-1, 15]) == 0.0


def test_controller_period_must_be_positive():
    """control_dt is the Euler step of the estimate: 0 silently freezes the adaptation, < 0 runs it backwards."""
    from jaxaero.control import se3
    from jaxaero.models import hexarotor as hx

    g = iandi.HybridGains()
    for dt in (0.0, -1e-3, float("nan")):
        with pytest.raises(ValueError, match="cartesian_controller.control_dt"):
            iandi.cartesian_controller("iandi", setpoint([0.0]), 1.0, g, control_dt=dt)
        with pytest.raises(ValueError, match="arm_controller.control_dt"):
            iandi.arm_controller(man.ArmParams.section_5_2_3(), setpoint([0.0, 0.0]), 1.0, g, control_dt=dt)
        with pytest.raises(ValueError, match="plane_controller.control_dt"):
            iandi.plane_controller(
                hx.HexarotorParams.tarot680(),
                se3.SE3Gains.table_5_2(),
                lambda t: jnp.zeros(5),
                iandi.PlaneContactGains(),
                control_dt=dt,
            )
    iandi.cartesian_controller("iandi", setpoint([0.0]), 1.0, g, control_dt=1e-3)  # valid period accepted


def test_thm512_z_rejects_zero_input_gain():
    """theta is the true plant parameter (user input) and z uses 1/theta2: theta2 = 0 is a clear error,
    not an inf/NaN manifold error."""
    x, th = jnp.array([0.3, -0.2]), jnp.array([0.1, 0.5])
    with pytest.raises(ValueError, match="thm512_z.theta.*theta2 != 0"):
        iandi.thm512_z(x, th, jnp.array([0.8, 0.0]), SYS, GAINS)
    with pytest.raises(ValueError, match="thm512_z.theta"):
        iandi.thm512_z_dot(x, th, jnp.array([0.8, 0.0]), SYS, GAINS)
    # a constant theta is still checked under jit (at trace time); valid theta unchanged
    bad = jnp.array([0.8, 0.0])
    with pytest.raises(ValueError, match="thm512_z.theta"):
        jax.jit(lambda s: iandi.thm512_z(s, th, bad, SYS, GAINS))(x)
    assert bool(jnp.all(jnp.isfinite(iandi.thm512_z(x, th, THETA, SYS, GAINS))))
