"""Tests of the slung-load models (jaxaero.models.sls) against independent computations.

* MuJoCo multibody model (free quadrotor + universal joint + rod + load) at random states and inputs;
* energy conservation of conservative motions and the power balance of the non-conservative forces;
* outer model == translational part of the full model; disturbance fields == force/torque perturbations;
* vmap == loop, jit == eager, check_grads; parameter validation; the decoupling ranks (3.33), (4.19).
"""

from __future__ import annotations

import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from jaxaero import sim
from jaxaero.models import rotations as rot
from jaxaero.models import sls
from jaxaero.models.sls import FULL, OUTER

ASSET = pathlib.Path(sls.__file__).parent / "mjx" / "assets" / "sls_reference.xml"


def random_state(rng, ang=1.0, vel=2.0):
    """A random full state away from the singularities (|beta|, |theta| <= ang < pi/2)."""
    x = np.zeros(16)
    x[FULL.p_L] = rng.normal(size=3)
    x[FULL.angles] = rng.uniform(-ang, ang, 2)
    x[FULL.phi], x[FULL.theta] = rng.uniform(-ang, ang, 2)
    x[FULL.psi] = rng.uniform(-np.pi, np.pi)
    x[FULL.v_L] = vel * rng.normal(size=3)
    x[FULL.gammas] = vel * rng.normal(size=2)
    x[FULL.omega] = vel * rng.normal(size=3)
    return x


def random_input(rng):
    return np.concatenate([[rng.uniform(0.0, 40.0)], rng.normal(size=3)])


# ----------------------------------------------------------------------------------------------
# MuJoCo multibody reference


def _mujoco_accels(p, eps, n, seed, with_drag_and_disturbance=False, p_mine=None):
    """Max and median relative error between full_dynamics and MuJoCo's qacc over n random samples."""
    mujoco = pytest.importorskip("mujoco")
    p_mine = p if p_mine is None else p_mine
    model = mujoco.MjModel.from_xml_string(sls.reference_mjcf(p, eps=eps))
    data = mujoco.MjData(model)
    quad = model.body("quad").id
    rng = np.random.default_rng(seed)
    xs, us, fes, tes, mj = [], [], [], [], []
    while len(xs) < n:
        x = random_state(rng, ang=1.2)
        qpos, qvel = sls.to_mujoco(x, p)
        if abs(np.cos(qpos[8])) < 0.3:  # keep the body-fixed universal joint off its gimbal lock
            continue
        u = random_input(rng)
        fe, te = (rng.normal(size=3), rng.normal(size=3)) if with_drag_and_disturbance else (np.zeros(3),) * 2
        R = np.asarray(rot.euler_to_R(x[FULL.eta]))
        vQ = np.asarray(sls.quad_velocity(x, p))
        vb = R.T @ vQ
        D, A, B = (np.asarray(v, float) for v in (p.D, p.A, p.B))
        FQ = -u[0] * R[:, 2] - R @ (D * vb) - fe  # (2.16a) without gravity
        tau_b = u[1:] - te - A @ vb - B @ x[FULL.omega]  # (2.16b) without -w x Jw
        data.qpos[:], data.qvel[:] = qpos, qvel
        data.xfrc_applied[:] = 0.0
        data.xfrc_applied[quad, :3] = sls.MJ_P @ FQ
        data.xfrc_applied[quad, 3:] = sls.MJ_P @ R @ tau_b  # world-frame torque
        mujoco.mj_forward(model, data)
        mj.append(sls.from_mujoco_acc(x, data.qacc.copy(), p))
        xs.append(x), us.append(u), fes.append(fe), tes.append(te)
    xd = jax.jit(jax.vmap(lambda x, u, fe, te: sls.full_dynamics(x, u, p_mine, fe, te)))(
        *map(jnp.asarray, (xs, us, fes, tes))
    )
    xd = np.asarray(xd)
    mine = np.concatenate([xd[:, FULL.v_L], xd[:, FULL.gammas], xd[:, FULL.omega]], axis=1)
    mj = np.asarray(mj)
    err = np.linalg.norm(mine - mj, axis=1) / np.linalg.norm(mj, axis=1)
    return err.max(), np.median(err)


@pytest.mark.parametrize("preset", ["table_3_1", "table_4_1"])
def test_matches_mujoco_multibody(preset):
    """>= 100 random states/inputs, no drag: relative acceleration error <= 1e-6 (float64).

    MuJoCo needs positive inertias: the point load gets diag(eps, eps, eps), the thin rod eps about its
    axis (and mass eps when m_C = 0). eps = 1e-12 kg m^2 is used; the error is linear in eps (below),
    so it is the only difference between the two models.
    """
    p = getattr(sls.SLSParams, preset)().without_drag()
    emax, _ = _mujoco_accels(p, 1e-12, 120, seed=0)
    assert emax <= 1e-6, emax


def test_mujoco_difference_is_the_tiny_inertia():
    """The model difference shrinks linearly with the tiny inertias MuJoCo needs (convergence)."""
    p = sls.SLSParams.table_3_1().without_drag()
    errs = [_mujoco_accels(p, eps, 30, seed=1)[0] for eps in (1e-6, 1e-8, 1e-10)]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(50 < r < 200 for r in ratios), (errs, ratios)  # ~100x per 100x less eps
    assert errs[0] > 1e-5  # the check can see eps


def test_mujoco_with_drag_and_disturbances():
    """Drag D, A, B and f_e, tau_e applied as external force/torque in MuJoCo (Table 3.1 with rod mass)."""
    p = sls.SLSParams.table_3_1()
    emax, _ = _mujoco_accels(p, 1e-12, 40, seed=2, with_drag_and_disturbance=True)
    assert emax <= 1e-6, emax


def test_mujoco_detects_a_wrong_model():
    """The comparison is sensitive: a 1 % error in the rod mass is far above tolerance."""
    p = sls.SLSParams.table_3_1().without_drag()
    wrong = sls.SLSParams(**{**p.__dict__, "m_C": 0.0505})
    emax, med = _mujoco_accels(p, 1e-12, 20, seed=3, p_mine=wrong)
    assert med > 1e-5, med


def test_reference_asset_is_generated():
    """The committed MJCF asset is reference_mjcf(Table 3.1), so it cannot drift from the generator."""
    p = sls.SLSParams.table_3_1()
    assert ASSET.read_text() == sls.reference_mjcf(p, eps=1e-10)


# ----------------------------------------------------------------------------------------------
# energy


def _rk4_rollout(p, x0, u, dt, n):
    f = lambda t, x, u: sls.full_dynamics(x, u, p)  # noqa: E731

    def body(x, _):
        x = sim.rk4_step(f, 0.0, x, u, dt)
        return x, x

    _, xs = jax.lax.scan(body, x0, None, length=n)
    return jnp.concatenate([x0[None], xs])


def _internal_energy(x, p):
    """Kinetic energy relative to the centre of mass (a positive scale for drift)."""
    qd = sls.load_direction_rate(x)
    vL = x[FULL.v_L]
    vQ, vC = vL - p.L * qd, vL - p.L / 2 * qd
    M = p.m_Q + p.m_L + p.m_C
    vcm = (p.m_L * vL + p.m_Q * vQ + p.m_C * vC) / M
    om = x[FULL.omega]
    ke = (
        p.m_L * vL @ vL
        + p.m_Q * vQ @ vQ
        + p.m_C * vC @ vC
        + p.m_C * p.L**2 / 12 * qd @ qd
        + om @ (jnp.asarray(p.J) * om)
    ) / 2
    return ke - M * vcm @ vcm / 2


def test_energy_conserved_free_fall_and_swing():
    """u = 0, no drag: free fall of a tumbling quadrotor with a swinging massive rod and load.

    Conservative (gravity only). RK4, dt = 1 ms, 10 s: |E(t) - E(0)| < 1e-6 of the internal
    (relative-to-CoM) kinetic energy, a far smaller scale than the free-fall energy.
    """
    p = sls.SLSParams.table_3_1().without_drag()
    x0 = np.zeros(16)
    x0[FULL.angles] = [0.7, -0.5]
    x0[FULL.eta] = [0.2, -0.3, 0.5]
    x0[FULL.gammas] = [1.0, 2.0]
    x0[FULL.omega] = [0.5, -1.0, 2.0]
    x0[FULL.v_L] = [0.3, 0.0, -20.0]
    xs = _rk4_rollout(p, jnp.asarray(x0), jnp.zeros(4), 1e-3, 10_000)
    E = jax.vmap(lambda x: sls.energy(x, p))(xs)
    scale = _internal_energy(xs[0], p)
    drift = float(jnp.max(jnp.abs(E - E[0])) / scale)
    assert drift < 1e-6, drift
    assert float(jnp.max(jnp.abs(xs[:, FULL.beta]))) < 1.4  # stayed in the domain
    assert float(jnp.ptp(xs[:, FULL.alpha])) > 0.5  # and really swung


def test_energy_conserved_constant_thrust_swing():
    """Hover thrust at a fixed level attitude (omega = 0, tau = 0, A = B = 0 keep R = I): the thrust is a
    constant force, conservative with potential ``ubar n3 . p_Q``. 10 s of large swings, RK4 at 1 ms."""
    p = sls.SLSParams.table_4_1(drag=False)
    u = sls.hover_input(p)
    x0 = np.zeros(16)
    x0[FULL.angles] = [0.8, 0.6]
    x0[FULL.gammas] = [-1.0, 1.5]
    xs = _rk4_rollout(p, jnp.asarray(x0), u, 1e-3, 10_000)
    E = jax.vmap(lambda x: sls.energy(x, p) + u[0] * sls.quad_position(x, p)[2])(xs)
    scale = _internal_energy(xs[0], p)
    drift = float(jnp.max(jnp.abs(E - E[0])) / scale)
    assert drift < 1e-6, drift
    assert float(jnp.max(jnp.abs(xs[:, FULL.eta]))) == 0.0  # attitude stayed level


def test_power_balance():
    """d energy / dt along full_dynamics == power of thrust, drag, torques and disturbances (all on)."""
    p = sls.SLSParams.table_3_1()
    rng = np.random.default_rng(4)
    n = 50
    X, U = (jnp.asarray(np.stack([fn(rng) for _ in range(n)])) for fn in (random_state, random_input))
    FE, TE = jnp.asarray(rng.normal(size=(n, 3))), jnp.asarray(rng.normal(size=(n, 3)))

    @jax.jit
    @jax.vmap
    def balance(x, u, fe, te):
        xd = sls.full_dynamics(x, u, p, fe, te)
        _, dE = jax.jvp(lambda x: sls.energy(x, p), (x,), (xd,))
        return dE, sls.power(x, u, p, fe, te)

    dE, P = balance(X, U, FE, TE)
    np.testing.assert_allclose(dE, P, rtol=1e-10, atol=1e-10)
    assert float(jnp.std(P)) > 1.0  # the forces do real work


def test_outer_energy_matches_full():
    p = sls.SLSParams.table_3_1()
    x = jnp.asarray(random_state(np.random.default_rng(5)))
    x = x.at[FULL.omega].set(0.0)
    np.testing.assert_allclose(sls.outer_energy(sls.full_to_outer(x, p), p), sls.energy(x, p), rtol=1e-12)


# ----------------------------------------------------------------------------------------------
# outer loop, control-affine structure, disturbances


@pytest.mark.parametrize("preset", ["table_3_1", "table_4_1"])
def test_outer_model_is_translational_part_of_full(preset):
    """d/dt full_to_outer(x) along the full model == outer_dynamics(full_to_outer(x), outer_force(x, ubar))."""
    p = getattr(sls.SLSParams, preset)()
    rng = np.random.default_rng(6)
    n = 50
    X, U = (jnp.asarray(np.stack([fn(rng) for _ in range(n)])) for fn in (random_state, random_input))
    FE = jnp.asarray(rng.normal(size=(n, 3)))

    @jax.jit
    @jax.vmap
    def both(x, u, fe):
        xd = sls.full_dynamics(x, u, p, f_e=fe)
        _, dxo = jax.jvp(lambda x: sls.full_to_outer(x, p), (x,), (xd,))
        xo, F = sls.full_to_outer(x, p), sls.outer_force(x, u[0], p)
        fo, go = sls.outer_vector_fields(xo, p)
        return dxo, sls.outer_dynamics(xo, F, p, f_e=fe), fo + go @ F, sls.outer_dynamics(xo, F, p)

    dxo, xdo, affine, xdo0 = both(X, U, FE)
    np.testing.assert_allclose(xdo, dxo, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(affine, xdo0, rtol=1e-12, atol=1e-12)


def test_control_affine_fields_reproduce_dynamics():
    p = sls.SLSParams.table_3_1()
    rng = np.random.default_rng(7)
    n = 20
    X, U = (jnp.asarray(np.stack([fn(rng) for _ in range(n)])) for fn in (random_state, random_input))
    F, G = jax.jit(jax.vmap(lambda x: sls.full_vector_fields(x, p)))(X)
    XD = jax.jit(jax.vmap(lambda x, u: sls.full_dynamics(x, u, p)))(X, U)
    for x, u, f, g, xd in zip(X, U, F, G, XD):
        assert f.shape == (16,) and g.shape == (16, 4)
        np.testing.assert_allclose(f + g @ u, xd, rtol=1e-12, atol=1e-12)
        # kinematic rows carry no input; omega rows are J^-1 tau
        np.testing.assert_array_equal(g[:8], 0.0)
        np.testing.assert_allclose(g[13:, 1:], np.diag(1 / np.asarray(p.J)), rtol=1e-15)
        np.testing.assert_array_equal(g[13:, 0], 0.0)
        np.testing.assert_array_equal(g[8:13, 1:], 0.0)
        # f contains the kinematics (2.4)
        np.testing.assert_allclose(f[FULL.eta], rot.euler_rate_matrix(x[FULL.eta]) @ x[FULL.omega])


def test_disturbance_fields_are_force_and_torque_perturbations():
    """d_f f_e == effect of adding -f_e to the quadrotor force (finite difference of full_dynamics in f_e),
    d_tau tau_e likewise; and d_f (R n3) == g[:, 0] (thrust -ubar R n3 is the same force as f_e = R n3)."""
    p = sls.SLSParams.table_3_1()
    rng = np.random.default_rng(8)
    h = 1e-3
    for _ in range(4):
        x, u = jnp.asarray(random_state(rng)), jnp.asarray(random_input(rng))
        d_f, d_tau = sls.disturbance_fields(x, p)
        x0 = sls.full_dynamics(x, u, p)
        for i in range(3):
            e = jnp.zeros(3).at[i].set(h)
            fd_f = (sls.full_dynamics(x, u, p, f_e=e) - x0) / h
            fd_t = (sls.full_dynamics(x, u, p, tau_e=e) - x0) / h
            np.testing.assert_allclose(fd_f, d_f[:, i], rtol=1e-8, atol=1e-9)
            np.testing.assert_allclose(fd_t, d_tau[:, i], rtol=1e-8, atol=1e-9)
        _, g = sls.full_vector_fields(x, p)
        R = rot.euler_to_R(x[FULL.eta])
        np.testing.assert_allclose(d_f @ R[:, 2], g[:, 0], rtol=1e-12, atol=1e-13)


def test_hover_is_equilibrium():
    for p in (sls.SLSParams.table_3_1(), sls.SLSParams.table_4_1()):
        x = jnp.zeros(16)
        np.testing.assert_allclose(sls.full_dynamics(x, sls.hover_input(p), p), 0.0, atol=1e-12)
        np.testing.assert_allclose(sls.outer_dynamics(jnp.zeros(10), sls.hover_force(p), p), 0.0, atol=1e-12)
        np.testing.assert_allclose(sls.outer_force(x, sls.hover_input(p)[0], p), sls.hover_force(p))


def test_attitude_thrust_from_force_inverts_outer_force():
    """(phi, theta, ubar) from F (with drag) reproduce F through outer_force, for a given yaw."""
    p = sls.SLSParams.table_3_1()
    rng = np.random.default_rng(9)
    X = jnp.asarray(np.stack([random_state(rng, ang=0.8, vel=3.0) for _ in range(50)]))
    ubar = jnp.asarray(rng.uniform(5.0, 40.0, 50))

    @jax.jit
    @jax.vmap
    def roundtrip(x, ub):
        F = sls.outer_force(x, ub, p)
        return jnp.stack(sls.attitude_thrust_from_force(F, x[FULL.psi], sls.quad_velocity(x, p), p))

    out = roundtrip(X, ubar)
    np.testing.assert_allclose(out, jnp.stack([X[:, FULL.phi], X[:, FULL.theta], ubar], 1), rtol=1e-9, atol=1e-9)


def test_rod_mass_equivalent_point_load():
    """A massive rod == a point load m_L' at L' plus mass lumped into the quadrotor: the outer accelerations of
    (p_Q, q) agree with the m_C = 0 model of the equivalent parameters."""
    p = sls.SLSParams.table_3_1().without_drag()
    mQe, mLe, Le = sls.equivalent_point_load(p)
    pe = sls.SLSParams(m_Q=mQe, m_L=mLe, m_C=0.0, L=Le, g=p.g, J=p.J)
    np.testing.assert_allclose(Le, (0.16 + 0.05 / 3) / (0.16 + 0.05 / 2), rtol=1e-14)  # 0.955 m < L
    np.testing.assert_allclose(mQe + mLe, p.m_Q + p.m_L + p.m_C, rtol=1e-14)
    rng = np.random.default_rng(10)
    for _ in range(10):
        xo = jnp.asarray(sls.full_to_outer(jnp.asarray(random_state(rng)), p))
        F = jnp.asarray(rng.normal(size=3) * 5 + [0, 0, 17])
        np.testing.assert_allclose(sls.outer_dynamics(xo, F, p), sls.outer_dynamics(xo, F, pe), rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(sls.equivalent_point_load(sls.SLSParams.table_4_1()), (1.412, 0.08, 1.0))


# ----------------------------------------------------------------------------------------------
# decoupling structure (3.33), (4.19): L_g L_f h by jvp, independent of any control module


def _LgLfh(h, f_of, g_of, x):
    """L_g L_f h (m, n_u) at x: nested jvp (L_f h = dh . f, then its derivative along each column of g)."""

    def lglfh(x):
        Lfh = lambda x: jax.jvp(h, (x,), (f_of(x),))[1]  # noqa: E731
        g = g_of(x)
        return jax.vmap(lambda gj: jax.jvp(Lfh, (x,), (gj,))[1], out_axes=1)(g.T)

    return jax.jit(lglfh)(x)


def _rank(A):
    s = np.linalg.svd(np.asarray(A), compute_uv=False)
    return int(np.sum(s > 1e-9 * max(s.max(), 1.0)))


def test_decoupling_rank_full_model_3_33():
    """y = [p_L, psi]: D^<0>(0) has rank 2 (3.33); structure [d_i1 0 0 0; 0 0 s_phi/(J2 c_th) c_phi/(J3 c_th)]."""
    p = sls.SLSParams.table_3_1()
    h = lambda x: jnp.concatenate([x[FULL.p_L], x[FULL.psi][None]])  # noqa: E731
    fo = lambda x: sls.full_vector_fields(x, p)[0]  # noqa: E731
    go = lambda x: sls.full_vector_fields(x, p)[1]  # noqa: E731
    fs, gs, hs = sls.full_system(p)
    z = jnp.asarray(random_state(np.random.default_rng(17)))
    np.testing.assert_array_equal(hs(z), h(z))
    np.testing.assert_array_equal(fs(z), fo(z))
    np.testing.assert_array_equal(gs(z), go(z))
    D0 = _LgLfh(h, fo, go, jnp.zeros(16))
    assert _rank(D0) == 2
    np.testing.assert_allclose(D0[2, 0], -1 / (p.m_Q + p.m_L + p.m_C), rtol=1e-12)
    x = jnp.asarray(random_state(np.random.default_rng(11)))
    D = _LgLfh(h, fo, go, x)
    np.testing.assert_array_equal(D[:3, 1:], 0.0)
    phi, th = x[FULL.phi], x[FULL.theta]
    np.testing.assert_allclose(
        D[3], [0, 0, np.sin(phi) / (p.J[1] * np.cos(th)), np.cos(phi) / (p.J[2] * np.cos(th))], rtol=1e-12, atol=1e-14
    )
    assert _rank(D) == 2


def test_decoupling_rank_outer_model_4_19():
    """y = p_L on the outer model, Table 4.1 (m_C = 0): D^0(0) = -(1/(m_Q+m_L)) e3 e3^T, rank 1 (4.19);
    D^0(x) = -q q^T / (m_Q+m_L) (4.18, our sign of F). With a rod mass the rank-1 output is p_O."""
    p = sls.SLSParams.table_4_1()
    h = lambda x: x[OUTER.p_Q] + p.L * sls.load_direction(x)  # noqa: E731
    fo = lambda x: sls.outer_vector_fields(x, p)[0]  # noqa: E731
    go = lambda x: sls.outer_vector_fields(x, p)[1]  # noqa: E731
    D0 = _LgLfh(h, fo, go, jnp.zeros(10))
    assert _rank(D0) == 1
    np.testing.assert_allclose(D0, -np.diag([0, 0, 1.0]) / (p.m_Q + p.m_L), atol=1e-14)
    xo = sls.full_to_outer(jnp.asarray(random_state(np.random.default_rng(12))), p)
    q = sls.load_direction(xo)
    np.testing.assert_allclose(_LgLfh(h, fo, go, xo), -np.outer(q, q) / (p.m_Q + p.m_L), atol=1e-13)
    # Table 3.1 (rod mass): p_L has full rank 3 (rod shear), the centre of oscillation has rank 1
    p3 = sls.SLSParams.table_3_1()
    fo3 = lambda x: sls.outer_vector_fields(x, p3)[0]  # noqa: E731
    go3 = lambda x: sls.outer_vector_fields(x, p3)[1]  # noqa: E731
    hL = lambda x: x[OUTER.p_Q] + p3.L * sls.load_direction(x)  # noqa: E731
    hO = lambda x: x[OUTER.p_Q] + sls.equivalent_point_load(p3)[2] * sls.load_direction(x)  # noqa: E731
    assert _rank(_LgLfh(hL, fo3, go3, xo)) == 3
    assert _rank(_LgLfh(hO, fo3, go3, xo)) == 1
    f_s, g_s, h_s = sls.outer_system(p3, output="oscillation")
    assert _rank(_LgLfh(h_s, f_s, g_s, xo)) == 1
    assert _rank(_LgLfh(sls.outer_system(p3)[2], f_s, g_s, xo)) == 3
    with pytest.raises(ValueError, match="output"):
        sls.outer_system(p3, output="cable")


# ----------------------------------------------------------------------------------------------
# transformations


def test_vmap_equals_loop_and_jit_equals_eager():
    p = sls.SLSParams.table_3_1()
    rng = np.random.default_rng(13)
    X = jnp.asarray(np.stack([random_state(rng) for _ in range(3)]))
    U = jnp.asarray(np.stack([random_input(rng) for _ in range(3)]))
    for fn, args in [
        (lambda x, u: sls.full_dynamics(x, u, p), (X, U)),
        (lambda x, u: sls.full_vector_fields(x, p), (X, U)),
        (lambda x, u: sls.disturbance_fields(x, p), (X, U)),
        (lambda x, u: sls.outer_dynamics(sls.full_to_outer(x, p), u[1:] + 15, p), (X, U)),
        (lambda x, u: sls.outer_vector_fields(sls.full_to_outer(x, p), p), (X, U)),
        (lambda x, u: sls.energy(x, p), (X, U)),
    ]:
        batched = jax.vmap(fn)(*args)
        looped = [fn(*(a[i] for a in args)) for i in range(X.shape[0])]
        looped = jax.tree_util.tree_map(lambda *v: jnp.stack(v), *looped)
        jax.tree_util.tree_map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13), batched, looped)
        jitted = jax.jit(jax.vmap(fn))(*args)
        jax.tree_util.tree_map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12), jitted, batched)


def test_vmap_over_params():
    ps = [sls.SLSParams.table_3_1(), sls.SLSParams.table_4_1()]
    P = jax.tree_util.tree_map(lambda *v: jnp.stack([jnp.asarray(a, float) for a in v]), *ps)
    x = jnp.asarray(random_state(np.random.default_rng(14)))
    u = jnp.array([15.0, 0.1, 0.0, -0.1])
    out = jax.vmap(lambda p: sls.full_dynamics(x, u, p))(P)
    for i, p in enumerate(ps):
        np.testing.assert_allclose(out[i], sls.full_dynamics(x, u, p), rtol=1e-13)


def test_check_grads():
    p = sls.SLSParams.table_3_1()
    rng = np.random.default_rng(15)
    x, u = jnp.asarray(random_state(rng, vel=1.0)), jnp.asarray(random_input(rng))
    fe, te = jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=3))
    check_grads(lambda x, u, fe, te: sls.full_dynamics(x, u, p, fe, te), (x, u, fe, te), order=2, modes=("fwd", "rev"))
    xo = sls.full_to_outer(x, p)
    F = jnp.asarray([1.0, -2.0, 17.0])
    check_grads(lambda x, F: sls.outer_dynamics(x, F, p), (xo, F), order=2, modes=("fwd", "rev"))
    # gradients with respect to the physical parameters (identification)
    check_grads(
        lambda m: sls.full_dynamics(x, u, sls.SLSParams(m_Q=m[0], m_L=m[1], m_C=m[2], L=m[3], J=p.J)),
        (jnp.array([1.6, 0.16, 0.05, 1.0]),),
        order=1,
        modes=("rev",),
    )


def test_float32_stays_float32():
    p = sls.SLSParams.table_3_1()
    x = jax.ShapeDtypeStruct((16,), jnp.float32)
    u = jax.ShapeDtypeStruct((4,), jnp.float32)
    assert jax.eval_shape(lambda x, u: sls.full_dynamics(x, u, p), x, u).dtype == jnp.float32
    f, g = jax.eval_shape(lambda x: sls.full_vector_fields(x, p), x)
    assert f.dtype == jnp.float32 and g.dtype == jnp.float32
    xo, F = jax.ShapeDtypeStruct((10,), jnp.float32), jax.ShapeDtypeStruct((3,), jnp.float32)
    assert jax.eval_shape(lambda x, F: sls.outer_dynamics(x, F, p), xo, F).dtype == jnp.float32


def test_trace_is_small():
    """QSF differentiates f, g up to 6 times: the fields must stay a small closed-form graph."""
    p = sls.SLSParams.table_3_1()
    n = len(jax.make_jaxpr(lambda x: sls.full_vector_fields(x, p))(jnp.zeros(16)).eqns)
    no = len(jax.make_jaxpr(lambda x: sls.outer_vector_fields(x, p))(jnp.zeros(10)).eqns)
    assert n < 400 and no < 200, (n, no)


# ----------------------------------------------------------------------------------------------
# parameters and singularities


@pytest.mark.parametrize(
    "field,value",
    [
        ("m_Q", -1.0),
        ("m_Q", 0.0),
        ("m_L", -0.1),
        ("m_C", -0.01),
        ("L", 0.0),
        ("L", -1.0),
        ("J", (0.03, 0.0, 0.05)),
        ("J", (0.03, -0.03, 0.05)),
        ("D", (0.49, -0.24, 0.0)),
        ("B", -np.eye(3)),
        ("g", -9.81),
        ("J", (0.03, 0.03)),
        ("m_L", float("nan")),
    ],
)
def test_invalid_params_raise(field, value):
    base = sls.SLSParams.table_3_1()
    with pytest.raises(ValueError, match=rf"SLSParams\.{field}"):
        sls.SLSParams(**{**base.__dict__, field: value})


def test_presets():
    p = sls.SLSParams.table_3_1()
    assert (p.m_Q, p.m_L, p.m_C, p.L, p.g) == (1.6, 0.16, 0.05, 1.0, 9.81)
    np.testing.assert_array_equal(p.J, [0.03, 0.03, 0.05])
    np.testing.assert_array_equal(p.D, [0.49, 0.24, 0.0])
    np.testing.assert_allclose(p.A, [[0, 0, 0], [0, 0, -0.01], [0, 0.01, 0]])
    np.testing.assert_array_equal(p.B, np.diag([0.9, 0.9, 0.01]))
    q = sls.SLSParams.table_4_1()
    assert (q.m_Q, q.m_L, q.m_C, q.L) == (1.412, 0.08, 0.0, 1.0)
    np.testing.assert_array_equal(sls.SLSParams.table_4_1(drag=False).D, 0.0)


def test_singularity_flag():
    x = jnp.zeros(16)
    assert not sls.singular(x)
    assert sls.singular(x.at[FULL.beta].set(np.pi / 2))
    assert sls.singular(x.at[FULL.theta].set(-np.pi / 2))
    assert sls.singular(jnp.zeros(10).at[OUTER.beta].set(np.pi / 2))
    # near (not at) the singularity the fields are finite, never NaN
    f, g = sls.full_vector_fields(x.at[FULL.beta].set(np.pi / 2).at[FULL.g_alpha].set(1.0), sls.SLSParams())
    assert np.all(np.isfinite(f)) and np.all(np.isfinite(g))


def test_layout_slices():
    x = jnp.arange(16.0)
    assert x[FULL.p_L].tolist() == [0, 1, 2] and x[FULL.alpha] == 3 and x[FULL.beta] == 4
    assert x[FULL.eta].tolist() == [5, 6, 7] and x[FULL.v_L].tolist() == [8, 9, 10]
    assert x[FULL.g_alpha] == 11 and x[FULL.g_beta] == 12 and x[FULL.omega].tolist() == [13, 14, 15]
    xo = jnp.arange(10.0)
    assert xo[OUTER.p_Q].tolist() == [0, 1, 2] and xo[OUTER.v_Q].tolist() == [5, 6, 7]
    assert xo[OUTER.gammas].tolist() == [8, 9]
