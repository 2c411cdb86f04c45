"""Fully actuated SE(3) control (5.85)-(5.88) on the hexarotor, and the Fig. 5.10 free-motion scenario."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import sim
from jaxaero.control import se3
from jaxaero.models import hexarotor as hx
from jaxaero.models import rotations as rot
from jaxaero.thesis import hexarotor_free as hf

P = hx.HexarotorParams.tarot680()
G = se3.SE3Gains.table_5_2()
CTRL = jax.jit(se3.fully_actuated_se3(P, G))
DYN = jax.jit(hx.dynamics)


def _rand_ref(rng):
    R_d = rot.euler_to_R(jnp.asarray(rng.uniform(-0.8, 0.8, 3)))
    return (
        jnp.asarray(rng.normal(size=3)),
        jnp.asarray(rng.normal(size=3)),
        jnp.asarray(rng.normal(size=3)),
        R_d,
        jnp.asarray(rng.normal(size=3)),
        jnp.asarray(rng.normal(size=3)),
    )


def _rand_state(rng):
    return jnp.asarray(
        np.concatenate([rng.normal(size=3), rng.uniform(-0.8, 0.8, 3), rng.normal(size=3), rng.normal(size=3)])
    )


def test_equilibrium_returns_hover_wrench():
    rng = np.random.default_rng(0)
    for _ in range(5):
        p_d = jnp.asarray(rng.normal(size=3))
        eta_d = jnp.asarray(rng.uniform(-0.8, 0.8, 3))
        x = hx.make_state(p=p_d, eta=eta_d)
        z = jnp.zeros(3)
        w = CTRL(x, p_d, z, z, rot.euler_to_R(eta_d), z, z)
        np.testing.assert_allclose(w, hx.hover_wrench(P, eta_d), atol=1e-12)


@pytest.mark.parametrize("printed", [False, True])
def test_closed_loop_error_dynamics(printed):
    """(5.89)-(5.91) hold exactly with the implemented (5.85*); the printed (5.85) violates (5.89)."""
    rng = np.random.default_rng(1)
    worst_t, worst_r = 0.0, 0.0
    for _ in range(10):
        x = _rand_state(rng)
        p_d, v_d, a_d, R_d, w_d, wd_d = _rand_ref(rng)
        w = CTRL(x, p_d, v_d, a_d, R_d, w_d, wd_d)
        R = rot.euler_to_R(x[3:6])
        e = se3.se3_errors(x, p_d, v_d, R_d, w_d)
        if printed:  # T_sum = R^T (m v_d_dot + m g n3 - K_p e_p - K_v e_v), verbatim
            T = R.T @ (P.m * a_d + P.m * P.g * rot.E3 - G.K_p @ e.e_p - G.K_v @ e.e_v)
            w = w.at[:3].set(T)
        xd = DYN(x, w, P)
        res_t = P.m * (xd[6:9] - a_d) + G.K_p @ e.e_p + G.K_v @ e.e_v  # (5.89)
        om = x[9:12]
        e_w_dot = xd[9:12] + jnp.cross(om, R.T @ R_d @ w_d) - R.T @ R_d @ wd_d  # (5.91)
        res_r = P.J @ e_w_dot + G.K_omega @ e.e_omega + G.K_R @ e.e_R  # (5.90)
        worst_t = max(worst_t, float(jnp.max(jnp.abs(res_t))))
        worst_r = max(worst_r, float(jnp.max(jnp.abs(res_r))))
    assert worst_r < 1e-10
    if printed:
        assert worst_t > 1.0
    else:
        assert worst_t < 1e-10


def _ref(t):
    return jnp.stack([jnp.sin(t), jnp.cos(2 * t), 0.5 * t, 0.1 * jnp.sin(t), 0.2 * jnp.cos(t), 0.3 * t])


def test_pose_reference_kinematics():
    pr = jax.jit(lambda t: se3.pose_reference(_ref, t))
    p_d, v_d, a_d, R_d, w_d, wd_d = pr(0.7)
    eta = _ref(0.7)[3:]
    eta_dot = jax.jacfwd(_ref)(0.7)[3:]
    np.testing.assert_allclose(rot.euler_rate_matrix(eta) @ w_d, eta_dot, rtol=1e-12)
    np.testing.assert_allclose(v_d, [np.cos(0.7), -2 * np.sin(1.4), 0.5], rtol=1e-12)
    np.testing.assert_allclose(a_d, [-np.sin(0.7), -4 * np.cos(1.4), 0.0], atol=1e-12)
    # R_d_dot = R_d S(w_d)
    Rdot = jax.jacfwd(lambda t: rot.euler_to_R(_ref(t)[3:]))(0.7)
    np.testing.assert_allclose(Rdot, R_d @ rot.skew(w_d), atol=1e-12)
    wd_fd = (pr(0.7 + 1e-6)[4] - pr(0.7 - 1e-6)[4]) / 2e-6
    np.testing.assert_allclose(wd_d, wd_fd, rtol=1e-6, atol=1e-8)


def test_zero_error_stays_zero_on_moving_reference():
    c = se3.tracking_controller(P, G, _ref)

    def plant(t, x, u):  # controller evaluated inside the vector field: no zero-order-hold error
        return hx.dynamics(x, c(t, x), P)

    p_d, v_d, _, _, w_d, _ = se3.pose_reference(_ref, 0.0)
    x0 = jnp.concatenate([p_d, _ref(0.0)[3:], v_d, w_d])
    ts, xs = jax.jit(lambda x0: sim.integrate(plant, x0, lambda t: jnp.zeros(1), 2.0, 1e-3))(x0)

    def err(t, x):
        p_d, v_d, _, R_d, w_d, _ = se3.pose_reference(_ref, t)
        e = se3.se3_errors(x, p_d, v_d, R_d, w_d)
        return jnp.concatenate([e.e_p, e.e_v, e.e_R, e.e_omega])

    E = jax.jit(jax.vmap(err))(ts, xs)
    assert float(jnp.max(jnp.abs(E))) < 1e-8
    # and the reference really moves (the test is not trivially at rest)
    assert float(jnp.linalg.norm(xs[-1, :3] - xs[0, :3])) > 1.0


def test_shifted_and_yaw_rotated_reference():
    """Translating state and reference gives the same wrench; rotating both about n3 too (body frame)."""
    rng = np.random.default_rng(2)
    for _ in range(5):
        x = _rand_state(rng)
        p_d, v_d, a_d, R_d, w_d, wd_d = _rand_ref(rng)
        w0 = CTRL(x, p_d, v_d, a_d, R_d, w_d, wd_d)
        d = jnp.asarray(rng.normal(size=3) * 5)
        w1 = CTRL(x.at[:3].add(d), p_d + d, v_d, a_d, R_d, w_d, wd_d)
        np.testing.assert_allclose(w1, w0, rtol=1e-10, atol=1e-10)
        psi0 = float(rng.uniform(-np.pi, np.pi))
        Rz = rot.rot_z(jnp.asarray(psi0))
        eta = x[3:6]
        x_r = jnp.concatenate([Rz @ x[:3], eta.at[2].add(psi0), Rz @ x[6:9], x[9:12]])
        w2 = CTRL(x_r, Rz @ p_d, Rz @ v_d, Rz @ a_d, Rz @ R_d, w_d, wd_d)
        np.testing.assert_allclose(w2, w0, rtol=1e-9, atol=1e-9)
        # a shifted set point shifts the command: a 1 m step north asks for thrust towards north
        z = jnp.zeros(3)
        xs = hx.make_state()
        w_n = CTRL(xs, jnp.array([1.0, 0.0, 0.0]), z, z, jnp.eye(3), z, z)
        assert float(w_n[0]) < 0 and abs(float(w_n[1])) < 1e-12  # force on body = -T_sum: north


@pytest.mark.parametrize("allocation", ["prioritized", "clip"])
def test_fig_5_10_free_motion_converges(allocation):
    sc = hf.fig_5_10(allocation=allocation)
    tr = hf.run(sc)
    m = hf.metrics(sc, tr)
    assert not m["diverged"]
    assert m["final_pos_err"] < 1e-3 and m["final_att_err"] < 1e-3
    # bounded rotor commands (through the allocation with saturation)
    assert 0.0 <= m["min_Omega"] and m["max_Omega"] <= m["Omega_max"]
    # exponential convergence: |e| drops by > e^(0.6 * 6) from t = 6 s to t = 12 s
    t = np.asarray(tr.t)
    e = np.linalg.norm(np.concatenate([np.asarray(tr.aux["e_p"]), np.asarray(tr.aux["e_R"])], 1), axis=1)
    e6, e12 = e[np.searchsorted(t, 6.0)], e[np.searchsorted(t, 12.0)]
    assert e12 < e6 * np.exp(-0.6 * 6.0)
    # the envelope decays at the rate of the position loop (5.89): roots of m s^2 + k_v s + k_p
    rate = -np.roots([float(sc.params.m), 4.0, 4.0]).real.max()
    assert abs(m["decay_rate"] - rate) < 0.05 * rate
    # the initial step saturates the rotors only briefly
    assert 0.0 < m["time_saturated"] < 2.0


def test_invalid_gains_raise():
    with pytest.raises(ValueError, match="SE3Gains.K_R"):
        se3.SE3Gains(K_p=jnp.eye(3), K_v=jnp.eye(3), K_R=-jnp.eye(3), K_omega=jnp.eye(3))
    with pytest.raises(ValueError, match="SE3Gains.K_p"):
        se3.SE3Gains(K_p=jnp.eye(2), K_v=jnp.eye(3), K_R=jnp.eye(3), K_omega=jnp.eye(3))


def test_shifted_set_point_shifts_the_rollout():
    """Closed loop with saturation: moving start and set point by d moves the whole trajectory by d."""
    d = jnp.array([3.0, -2.0, -5.0])
    sc = hf.fig_5_10(t_final=2.0)
    sc_s = hf.fig_5_10(t_final=2.0, x0=sc.x0.at[:3].add(d), p_d=sc.p_d + d)
    run = jax.jit(lambda x0, p_d: hf.run(hf.fig_5_10(t_final=2.0, x0=x0, p_d=p_d)).x)
    xa, xb = run(sc.x0, sc.p_d), run(sc_s.x0, sc_s.p_d)
    np.testing.assert_allclose(xb[:, :3] - d, xa[:, :3], atol=1e-9)
    np.testing.assert_allclose(xb[:, 3:], xa[:, 3:], atol=1e-9)
    assert float(jnp.max(jnp.abs(xa[:, :3] - xa[0, :3]))) > 0.5  # it moved
