"""Tilted hexarotor: allocation (2.18)-(2.22), rigid body (2.23)-(2.24), end effector, plane contact."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from jaxaero.models import hexarotor as hx
from jaxaero.models import rotations as rot

P0 = hx.HexarotorParams.tarot680()

# eager op-by-op dispatch is slow on the 2-core CI machine: every model call in these tests is jitted
JD = jax.jit(hx.dynamics)
JRD = jax.jit(hx.rotor_dynamics)
JC = jax.jit(hx.contact_dynamics)
JW = jax.jit(hx.rotor_speeds_to_wrench)
JA = jax.jit(hx.allocation_matrix)
JAL = jax.jit(hx.allocate, static_argnums=2)
JEE = jax.jit(hx.end_effector)
JEA = jax.jit(hx.end_effector_acceleration)
JFS = jax.jit(hx.force_sensor)
JHR = jax.jit(hx.hover_rotor_speeds)
JWR = jax.jit(hx.wrench_to_rotor_speeds)
JCON = jax.jit(hx._constraint)


def _rand_state(rng, scale=1.0):
    return jnp.asarray(
        np.concatenate(
            [rng.normal(size=3), rng.uniform(-0.6, 0.6, 3) * scale, rng.normal(size=3), rng.normal(size=3) * scale]
        )
    )


# ---------------------------------------------------------------------------------------------
# allocation


def test_allocation_full_rank_only_with_tilt():
    A = np.asarray(JA(P0))
    assert A.shape == (6, 6)
    assert np.linalg.matrix_rank(A) == 6
    assert np.linalg.cond(A) < 1e2
    # an untilted hexarotor is underactuated: no lateral thrust -> rank 4
    flat = hx.HexarotorParams.tarot680(alpha0=0.0)
    assert np.linalg.matrix_rank(np.asarray(JA(flat)), tol=1e-12) == 4


def test_allocation_against_independent_rotor_sum():
    """A6 against forces/moments summed rotor by rotor with scipy rotations (physical thrust -C_T w^2 z_P)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    p = hx.HexarotorParams.tarot680(beta=jnp.asarray(rng.uniform(-0.3, 0.3, 6)))
    Om = rng.uniform(300, 900, 6)
    F = np.zeros(3)
    tau = np.zeros(3)
    for i in range(6):
        # R_z(lambda) R_x(alpha) R_y(beta): intrinsic z-x-y
        Rp = Rotation.from_euler("ZXY", [float(p.lam[i]), float(p.alpha[i]), float(p.beta[i])]).as_matrix()
        pos = Rotation.from_euler("Z", float(p.lam[i])).as_matrix() @ np.array([float(p.L_x[i]), 0, 0])
        f = -float(p.C_T) * Om[i] ** 2 * Rp[:, 2]  # force on the body
        F += f
        tau += np.cross(pos, f) + float(p.C_D) * float(p.spin[i]) * Om[i] ** 2 * Rp[:, 2]
    w = np.asarray(JW(jnp.asarray(Om), p))
    np.testing.assert_allclose(w[:3], -F, rtol=1e-12)  # T_sum = -(force on body)
    np.testing.assert_allclose(w[3:], tau, rtol=1e-10, atol=1e-12)


def test_wrench_rotor_speed_round_trip():
    rng = np.random.default_rng(1)
    Om = jnp.asarray(rng.uniform(100, 990, (50, 6)))
    w = jax.vmap(hx.rotor_speeds_to_wrench, (0, None))(Om, P0)
    Om2, sat = jax.vmap(hx.wrench_to_rotor_speeds, (0, None))(w, P0)
    assert not bool(jnp.any(sat))
    np.testing.assert_allclose(Om2, Om, rtol=1e-10)
    np.testing.assert_allclose(jax.vmap(hx.rotor_speeds_to_wrench, (0, None))(Om2, P0), w, rtol=1e-10, atol=1e-9)


def test_hover():
    Om = JHR(P0)
    assert np.allclose(Om, Om[0]) and 0 < float(Om[0]) < float(P0.Omega_max)
    # level hover: T_sum = [0, 0, m g] at equal speeds
    np.testing.assert_allclose(JW(Om, P0), [0, 0, 2.5 * 9.81, 0, 0, 0], atol=1e-10)
    xd = JD(hx.make_state(p=[1.0, 2.0, -3.0]), hx.hover_wrench(P0), P0)
    np.testing.assert_allclose(xd, 0.0, atol=1e-12)


def test_saturation_clip_and_prioritized():
    # the Fig. 5.10 initial demand: lateral thrust and a 9 N m yaw moment -> infeasible
    w = jnp.array([-4.0, -8.0, 12.5, 3.0, 6.0, 9.0])
    Om_c, sat_c, sc_c = JAL(w, P0, "clip")
    Om_p, sat_p, sc_p = JAL(w, P0, "prioritized")
    assert bool(jnp.any(sat_c)) and bool(jnp.any(sat_p))
    for Om in (Om_c, Om_p):
        assert bool(jnp.all((Om >= 0) & (Om <= P0.Omega_max)))
    np.testing.assert_allclose(sc_c, [1.0, 1.0])
    w_p = np.asarray(JW(Om_p, P0))
    s_tau, s_xy = float(sc_p[0]), float(sc_p[1])
    assert 0.0 <= s_xy < 1.0 and 0.0 < s_tau <= 1.0
    # priorities: T_3 exact, moment and x-y thrust scaled along their own directions
    np.testing.assert_allclose(w_p[2], 12.5, rtol=1e-9)
    np.testing.assert_allclose(w_p[3:], s_tau * np.asarray(w[3:]), rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(w_p[:2], s_xy * np.asarray(w[:2]), rtol=1e-8, atol=1e-9)
    # the scales are maximal: a bit more violates a rotor bound
    A = np.asarray(JA(P0))
    w_more = np.concatenate([w[:2] * min(s_xy + 1e-3, 1), w_p[2:3], w_p[3:]])
    w2 = np.linalg.solve(A, w_more)
    assert w2.min() < 0 or w2.max() > float(P0.Omega_max) ** 2
    # a feasible wrench is reproduced exactly by both modes
    wf = JW(jnp.full(6, 600.0).at[0].set(700.0), P0)
    for mode in ("clip", "prioritized"):
        Om, sat, _ = JAL(wf, P0, mode)
        assert not bool(jnp.any(sat))
        np.testing.assert_allclose(JW(Om, P0), wf, rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="mode"):
        JAL(w, P0, "scale")


# ---------------------------------------------------------------------------------------------
# rigid body


def test_dynamics_against_mujoco_free_body():
    """Accelerations of (2.23)-(2.24) against MuJoCo's free body (independent Newton-Euler)."""
    mujoco = pytest.importorskip("mujoco")
    xml = """<mujoco><option gravity="0 0 9.81" integrator="RK4"/>
      <worldbody><body name="b"><freejoint/>
        <inertial pos="0 0 0" mass="2.5" fullinertia="0.05 0.06 0.08 0.004 -0.003 0.002"/>
      </body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    J = np.array([[0.05, 0.004, -0.003], [0.004, 0.06, 0.002], [-0.003, 0.002, 0.08]])
    p = hx.HexarotorParams.tarot680(J=jnp.asarray(J))
    rng = np.random.default_rng(2)
    for _ in range(20):
        x = _rand_state(rng)
        w = jnp.asarray(rng.normal(size=6) * [3, 3, 10, 1, 1, 1] + [0, 0, 24, 0, 0, 0])
        f_e = jnp.asarray(rng.normal(size=3))
        tau_e = jnp.asarray(rng.normal(size=3) * 0.3)
        R = np.asarray(rot.euler_to_R(x[3:6]))
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, R.reshape(-1))
        d.qpos[:3], d.qpos[3:] = np.asarray(x[:3]), quat
        d.qvel[:3], d.qvel[3:] = np.asarray(x[6:9]), np.asarray(x[9:12])  # free joint: omega in B
        # xfrc_applied: world-frame force and torque at the CoM
        d.xfrc_applied[1, :3] = -R @ np.asarray(w[:3]) - np.asarray(f_e)
        d.xfrc_applied[1, 3:] = R @ (np.asarray(w[3:]) - np.asarray(tau_e))
        mujoco.mj_forward(m, d)
        xd = np.asarray(JD(x, w, p, f_e, tau_e))
        np.testing.assert_allclose(xd[6:9], d.qacc[:3], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(xd[9:12], d.qacc[3:], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(xd[3:6], rot.euler_rate_matrix(x[3:6]) @ x[9:12], rtol=1e-12)


def test_vmap_jit_grad():
    rng = np.random.default_rng(3)
    xs = jnp.stack([_rand_state(rng) for _ in range(5)])
    Om = jnp.asarray(rng.uniform(400, 800, (5, 6)))
    loop = jnp.stack([JRD(x, o, P0) for x, o in zip(xs, Om)])
    np.testing.assert_allclose(jax.jit(jax.vmap(hx.rotor_dynamics, (0, 0, None)))(xs, Om, P0), loop, rtol=1e-12)
    # jit == eager (one eager call: op-by-op dispatch is slow here)
    np.testing.assert_allclose(hx.rotor_dynamics(xs[0], Om[0], P0), loop[0], rtol=1e-12)
    w = JW(Om[0], P0)
    _check_vjp(lambda x, w: hx.dynamics(x, w, P0), (xs[0], w), rng)
    check_grads(jax.jit(lambda o: hx.rotor_speeds_to_wrench(o, P0)), (Om[0],), order=1, modes=["rev"])
    pl = hx.Plane.thesis_5_126()
    # pressed 1 mm into the plane, so finite-difference steps do not cross the contact switch
    x_c = _on_plane_state(P0, pl, eta=[0.1, 0.2, 0.3], omega=[0.2, -0.1, 0.3])
    x_c = x_c.at[:3].add(1e-3 * pl.normal / jnp.linalg.norm(pl.normal))
    w_c = _pushing_wrench(P0, x_c, pl.normal, 5.0)
    assert bool(JC(x_c, w_c, P0, pl)[2])
    _check_vjp(lambda x, w: hx.contact_dynamics(x, w, P0, pl)[0], (x_c, w_c), rng)


def _check_vjp(f, args, rng, n_dirs=3, eps=1e-5):
    """Reverse-mode gradient of a random projection of f against central differences (jitted, cheap).

    (jax.test_util.check_grads does the same with many more eager evaluations: ~1 min on the shared CPU.)
    """
    out = f(*args)
    u = jnp.asarray(rng.normal(size=out.shape))
    g = jax.jit(jax.grad(lambda *a: jnp.vdot(u, f(*a)), argnums=tuple(range(len(args)))))(*args)
    fj = jax.jit(lambda *a: jnp.vdot(u, f(*a)))
    for _ in range(n_dirs):
        d = [jnp.asarray(rng.normal(size=a.shape)) for a in args]
        plus = fj(*[a + eps * di for a, di in zip(args, d)])
        minus = fj(*[a - eps * di for a, di in zip(args, d)])
        fd = (plus - minus) / (2 * eps)
        ad = sum(jnp.vdot(gi, di) for gi, di in zip(g, d))
        np.testing.assert_allclose(ad, fd, rtol=1e-6, atol=1e-8)


def test_singular_flag_and_finite():
    x = hx.make_state(eta=[0.1, math.pi / 2, 0.2], omega=[0.1, 0.2, 0.3])
    assert bool(hx.is_singular(x))
    assert bool(jnp.all(jnp.isfinite(JD(x, hx.hover_wrench(P0), P0))))
    assert not bool(hx.is_singular(hx.make_state(eta=[0.1, 0.5, 0.2])))


def test_invalid_params_raise():
    with pytest.raises(ValueError, match="HexarotorParams.m"):
        hx.HexarotorParams.tarot680(m=-1.0)
    with pytest.raises(ValueError, match="HexarotorParams.J"):
        hx.HexarotorParams.tarot680(J=jnp.diag(jnp.array([0.05, -0.05, 0.08])))
    with pytest.raises(ValueError, match="HexarotorParams.L_x"):
        hx.HexarotorParams.tarot680(L_x=jnp.zeros(6))
    with pytest.raises(ValueError, match="HexarotorParams.alpha"):
        hx.HexarotorParams.tarot680(alpha0=2.0)
    with pytest.raises(ValueError, match="HexarotorParams.Omega_max"):
        hx.HexarotorParams.tarot680(Omega_max=0.0)
    with pytest.raises(ValueError, match="ee_model"):
        hx.HexarotorParams.tarot680(ee_model="soft")
    with pytest.raises(ValueError, match="HexarotorParams.spin"):
        hx.HexarotorParams.tarot680(spin=jnp.full(6, 0.5))


# ---------------------------------------------------------------------------------------------
# end effector and contact


@pytest.mark.parametrize("model", ["rigid", "thesis"])
def test_end_effector_velocity_and_acceleration_are_derivatives(model):
    p = hx.HexarotorParams.tarot680(ee_model=model)
    rng = np.random.default_rng(4)
    x = _rand_state(rng)
    xd = JRD(x, jnp.asarray(rng.uniform(400, 800, 6)), p)
    pE_dot = jax.jvp(lambda s: JEE(s, p)[0], (x,), (xd,))[1]
    vE_dot = jax.jvp(lambda s: JEE(s, p)[1], (x,), (xd,))[1]
    np.testing.assert_allclose(JEE(x, p)[1], pE_dot, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(JEA(x, xd, p), vE_dot, rtol=1e-10, atol=1e-10)
    if model == "rigid":
        R = rot.euler_to_R(x[3:6])
        np.testing.assert_allclose(JEE(x, p)[0], x[:3] + R @ p.r_e, rtol=1e-12)


def _on_plane_state(p, plane, eta, omega=(0.0, 0.0, 0.0), v_tangent=(0.0, 0.0, 0.0)):
    """A state whose end effector is on the plane, moving tangentially."""
    n = np.asarray(plane.normal)
    R = np.asarray(rot.euler_to_R(jnp.asarray(eta)))
    r = np.asarray(p.r_e)
    offs = R @ r if p.ee_model == "rigid" else r
    pE = np.array([-3.0, 1.0, 2.0 / 3.0])
    pE = pE - (n @ pE + float(plane.b)) / (n @ n) * n
    x = hx.make_state(p=pE - offs, eta=eta, omega=omega)
    _, vE = JEE(x, p)
    vt = np.asarray(v_tangent) - (n @ np.asarray(v_tangent)) / (n @ n) * n
    v = vt - np.asarray(vE)  # choose v_Q so that v_E = v_t (tangential)
    return hx.make_state(p=pE - offs, eta=eta, v=v, omega=omega)


def _pushing_wrench(p, x, n, lam_d):
    # F = -lam_d n: the rotors push the body towards +n (into the plane)
    R = rot.euler_to_R(x[3:6])
    T = R.T @ (p.m * p.g * rot.E3 - p.m * lam_d * n)
    return jnp.concatenate([T, jnp.array([0.05, -0.1, 0.02])])


@pytest.mark.parametrize("model", ["rigid", "thesis"])
def test_contact_constraint_consistency(model):
    p = hx.HexarotorParams.tarot680(ee_model=model)
    plane = hx.Plane.thesis_5_126()
    n = plane.normal
    x = _on_plane_state(p, plane, eta=[0.1, 0.2, 0.3], omega=[0.2, -0.1, 0.3], v_tangent=[0.5, 0.2, -0.4])
    _, q1, qd1 = JCON(x, p, plane)
    assert abs(float(q1)) < 1e-12 and abs(float(qd1)) < 1e-12
    w = _pushing_wrench(p, x, n, 5.0)
    xd, lam, c = JC(x, w, p, plane)
    assert bool(c) and float(lam) > 0
    # normal end-effector acceleration is zero in contact
    aE = JEA(x, xd, p)
    assert abs(float(n @ aE)) < 1e-10
    # the contact force is along the normal, and the generalised force is that of a force at p_E
    fr = JFS(x, lam, p, plane)
    np.testing.assert_allclose(jnp.cross(fr.f_world, n), 0.0, atol=1e-12)
    np.testing.assert_allclose(fr.f_normal, jnp.linalg.norm(fr.f_world), rtol=1e-12)
    np.testing.assert_allclose(fr.f_body, rot.euler_to_R(x[3:6]).T @ fr.f_world, rtol=1e-12)
    f_e = -fr.f_world  # (2.23) convention: f_e is what the environment takes
    tau_e = jnp.cross(p.r_e, fr.f_body) * (-1.0) if model == "rigid" else jnp.zeros(3)
    np.testing.assert_allclose(xd, JD(x, w, p, f_e, tau_e), rtol=1e-10, atol=1e-10)
    if model == "thesis":
        # (5.105) verbatim
        R = rot.euler_to_R(x[3:6])
        F = (R @ w[:3] - p.m * p.g * rot.E3) / p.m
        lam_thesis = -(F[0] + plane.A1 * F[1] + plane.A2 * F[2]) / (1 + plane.A1**2 + plane.A2**2)
        np.testing.assert_allclose(lam, lam_thesis, rtol=1e-12)


def test_rigid_contact_against_kkt_solve():
    """Rigid contact against an independent constrained Newton-Euler (KKT) solve in (v_dot, omega_dot)."""
    p = P0
    plane = hx.Plane(A1=jnp.asarray(-0.4), A2=jnp.asarray(0.7), b=jnp.asarray(1.5))
    n = np.asarray(plane.normal)
    x = _on_plane_state(p, plane, eta=[-0.2, 0.3, 1.0], omega=[0.4, 0.3, -0.5], v_tangent=[0.3, -0.7, 0.2])
    w = _pushing_wrench(p, x, plane.normal, 3.0)
    xd, lam, c = JC(x, w, p, plane)
    assert bool(c)
    R = np.asarray(rot.euler_to_R(x[3:6]))
    om = np.asarray(x[9:12])
    J = np.asarray(p.J)
    r = np.asarray(p.r_e)
    m, g = float(p.m), float(p.g)
    M = np.block([[m * np.eye(3), np.zeros((3, 3))], [np.zeros((3, 3)), J]])
    f = np.concatenate(
        [m * g * np.array([0, 0, 1.0]) - R @ np.asarray(w[:3]), -np.cross(om, J @ om) + np.asarray(w[3:])]
    )
    S = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    Jc = np.concatenate([n, -(n @ R @ S)])  # n . a_E = Jc @ [v_dot, w_dot] + n . R (w x (w x r))
    bias = n @ R @ np.cross(om, np.cross(om, r))
    K = np.block([[M, -Jc[:, None]], [Jc[None, :], np.zeros((1, 1))]])
    sol = np.linalg.solve(K, np.concatenate([f, [-bias]]))
    acc, mu = sol[:6], sol[6]  # mu: contact force magnitude along -n ... f_contact = -mu n
    np.testing.assert_allclose(np.asarray(xd[6:12]), acc, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(float(lam) * m, -mu, rtol=1e-9)


def test_lift_off_and_free_flight():
    p = P0
    plane = hx.Plane.thesis_5_126()
    n = plane.normal
    x = _on_plane_state(p, plane, eta=[0.0, 0.0, 0.0])
    # pulling away from the plane: the surface cannot pull -> free flight
    w_pull = _pushing_wrench(p, x, n, -5.0)
    xd, lam, c = JC(x, w_pull, p, plane)
    assert not bool(c) and float(lam) == 0.0
    np.testing.assert_allclose(xd, JD(x, w_pull, p), rtol=1e-14)
    # off the plane (free side) while pushing: free flight
    x_off = x.at[0].add(-0.1)
    w = _pushing_wrench(p, x_off, n, 5.0)
    xd, lam, c = JC(x_off, w, p, plane)
    assert not bool(c) and float(lam) == 0.0
    np.testing.assert_allclose(xd, JD(x_off, w, p), rtol=1e-14)


@pytest.mark.parametrize("model", ["rigid", "thesis"])
def test_contact_rollout_stays_on_plane_then_lifts_off(model):
    """Push for 0.5 s (stays on the plane, lambda = lam_d for the thesis model), then pull (lifts off)."""
    from jaxaero import sim

    p = hx.HexarotorParams.tarot680(ee_model=model)
    plane = hx.Plane.thesis_5_126()
    n = plane.normal
    x0 = _on_plane_state(p, plane, eta=[0.0, 0.0, 0.0], v_tangent=[0.0, 0.3, -0.1])

    def plant(t, x, u):
        return JC(x, u, p, plane)[0]

    def ctrl(t, x):
        lam_d = jnp.where(t < 0.5, 5.0, -2.0)
        R = rot.euler_to_R(x[3:6])
        T = R.T @ (p.m * p.g * rot.E3 - p.m * lam_d * n)
        tau = -2.0 * x[9:12] - 5.0 * x[3:6]  # keep the attitude near level
        return jnp.concatenate([T, tau])

    tr = jax.jit(lambda x0: sim.simulate(plant, ctrl, x0, 0.8, 1e-3))(x0)
    q1, lam = jax.jit(jax.vmap(lambda x, u: (JCON(x, p, plane)[1], JC(x, u, p, plane)[1])))(tr.x, tr.u)
    before = tr.t < 0.5
    assert float(jnp.max(jnp.abs(q1[before]))) < 1e-8
    assert bool(jnp.all(lam[before] > 0))
    if model == "thesis":
        np.testing.assert_allclose(lam[before], 5.0, rtol=1e-6)
    assert float(q1[-1]) < -1e-3  # lifted off to the free side
    assert float(lam[-1]) == 0.0


def test_float32_stays_float32():
    p32 = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float32), P0)
    x = hx.make_state(eta=[0.1, 0.2, 0.3]).astype(jnp.float32)
    Om = jnp.full(6, 600.0, jnp.float32)
    assert JRD(x, Om, p32).dtype == jnp.float32
    w = JW(Om, p32)
    assert w.dtype == jnp.float32
    assert JAL(w, p32, "prioritized")[0].dtype == jnp.float32
    xd, lam, _ = JC(x, w, p32, hx.Plane.thesis_5_126())
    assert xd.dtype == jnp.float32 and lam.dtype == jnp.float32


def test_singular_allocation_is_flagged_as_saturated():
    """An untilted layout (alpha = 0, a valid parameter set) has a rank-4 A6: the inverse is not finite and
    the returned rotor speeds do not realise the wrench, which ``saturated`` must report."""
    flat = hx.HexarotorParams.tarot680(alpha0=0.0)
    w = hx.hover_wrench(flat)
    for mode in ("clip", "prioritized"):
        Om, sat, _ = JAL(w, flat, mode)
        assert bool(jnp.all(jnp.isfinite(Om)))
        realised = np.asarray(JW(Om, flat))
        # never silently wrong: either the wrench is realised or the result is flagged
        assert np.allclose(realised, np.asarray(w), rtol=1e-6, atol=1e-6) or bool(jnp.any(sat)), (mode, Om)
    # the tilted preset is unaffected: hover is feasible and unsaturated
    assert not bool(jnp.any(JAL(hx.hover_wrench(P0), P0, "prioritized")[1]))


def test_singular_flag_catches_non_finite_states_like_quadrotor():
    """is_singular is the controllers' ``singular`` aux flag: a NaN/inf state (diverged) must raise it,
    as quadrotor.is_singular does, instead of NaN < tol silently reading False."""
    from jaxaero.models import quadrotor as quad

    for i, bad in ((4, jnp.nan), (0, jnp.inf), (10, jnp.nan)):
        x = hx.make_state(eta=[0.1, 0.5, 0.2]).at[i].set(bad)
        assert bool(hx.is_singular(x)) and bool(quad.is_singular(x))
        assert bool(jax.jit(hx.is_singular)(x))
    assert not bool(hx.is_singular(hx.make_state(eta=[0.1, 0.5, 0.2], omega=[0.1, 0.2, 0.3])))
