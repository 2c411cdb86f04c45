"""Lie derivatives, Taylor mode, the generic QSFA and its feedback on small systems with known answers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from jax.experimental import jet

from jaxaero import sim
from jaxaero.control import lie, qsf
from jaxaero.jaxpr import compact, count_eqns
from jaxaero.control.qsfa import QSFAError, qsfa

M_, J_, G_ = 1.2, 0.05, 9.81


# planar VTOL (NED-like, z down): the textbook flat system that is not statically linearizable
def pvtol_f(x):
    return jnp.array([x[3], x[4], x[5], 0.0, G_, 0.0])


def pvtol_g(x):
    th = x[2]
    z = jnp.zeros_like(th)
    return jnp.stack(
        [
            jnp.stack([z, z]),
            jnp.stack([z, z]),
            jnp.stack([z, z]),
            jnp.stack([-jnp.sin(th) / M_, z]),
            jnp.stack([-jnp.cos(th) / M_, z]),
            jnp.stack([z, 1.0 / J_ + z]),
        ]
    )


def pvtol_h(x):
    return x[:2]


@pytest.fixture(scope="module")
def pvtol():
    return qsfa(pvtol_f, pvtol_g, pvtol_h, jnp.zeros(6))


def test_lie_closed_form_linear_system():
    A = jnp.array(np.random.default_rng(0).normal(size=(4, 4)))
    C = jnp.array(np.random.default_rng(1).normal(size=(2, 4)))
    x = jnp.array([0.3, -0.2, 0.5, 1.0])
    f = lambda x: A @ x
    h = lambda x: C @ x
    exact = jnp.stack([C @ np.linalg.matrix_power(np.asarray(A), k) @ x for k in range(6)])
    np.testing.assert_allclose(lie.lie_derivatives_jvp(h, f, x, 5), exact, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lie.lie_derivatives_taylor(h, f, x, 5), exact, rtol=1e-12, atol=1e-12)


def test_lie_taylor_equals_nested_jvp_nonlinear():
    f = lambda x: jnp.array([x[1], -jnp.sin(x[0]) - 0.1 * x[1] * jnp.cos(x[1])])
    h = lambda x: jnp.array([jnp.cos(x[0]) * x[1], jnp.exp(0.3 * x[0])])
    x = jnp.array([0.4, -0.7])
    a = lie.lie_derivatives_jvp(h, f, x, 6)
    b = lie.lie_derivatives_taylor(h, f, x, 6)
    np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize("fn", [jnp.tan, jnp.arcsin, jnp.arccos, jnp.arctan])
def test_extra_jet_rules_match_nested_grad(fn):
    f = lambda t: fn(0.3 + t + 0.5 * t**2 - 0.2 * t**3)
    _, s = jet.jet(f, (0.0,), ([1.0, 0.0, 0.0, 0.0, 0.0],))
    g, ref = f, []
    for _ in range(5):
        g = jax.grad(g)
        ref.append(g(0.0))
    np.testing.assert_allclose(np.array(s), np.array(ref), rtol=1e-10)


def test_lie_bracket_and_LgLf():
    f = lambda x: jnp.array([x[1], -x[0]])
    g = lambda x: jnp.array([[0.0], [1.0 + x[0] ** 2]])
    h = lambda x: jnp.array([x[0]])
    x = jnp.array([0.5, 0.2])
    # L_g L_f h = d(x1_dot)/dx g = [0, 1] g
    np.testing.assert_allclose(lie.LgLf(h, f, g, 1)(x), [[1.0 + 0.25]])
    br = lie.lie_bracket(f, lambda z: g(z)[:, 0])(x)
    # [f, g] = dg/dx f - df/dx g = [0, 2 x1 x2] - [g2, 0]
    np.testing.assert_allclose(br, [-(1 + 0.25), 2 * 0.5 * 0.2])


def test_qsfa_static_case_is_io_linearization():
    # fully actuated coupled pair: relative degree (2, 2), D0 full rank -> one step
    f = lambda x: jnp.array([x[2], x[3], -jnp.sin(x[0]) + x[3] ** 2, -x[1] * x[2]])
    g = lambda x: jnp.array([[0.0, 0.0], [0.0, 0.0], [2.0 + jnp.cos(x[1]), 0.3], [0.1, 1.0 + x[0] ** 2]])
    h = lambda x: x[:2]
    qs = qsfa(f, g, h, jnp.zeros(4))
    st = qs.structure
    assert st.static and st.r == ((2, 2),) and st.s == (2,)
    x = jnp.array([0.2, -0.4, 0.3, 0.1])
    v = jnp.array([0.7, -1.1])
    u = qs.feedback(x, v[:, None])
    # y'' = L_f^2 h + L_g L_f h u must equal v
    ydd = jax.jacfwd(lambda z: jax.jacfwd(h)(z) @ f(z))(x) @ (f(x) + g(x) @ u)
    np.testing.assert_allclose(ydd, v, rtol=1e-12, atol=1e-12)


def test_qsfa_pvtol_structure(pvtol):
    st = pvtol.structure
    assert st.r == ((2, 2), (2,)), st
    assert st.s == (1, 1)
    assert st.v == ((1, 2), (0, 4))  # v = (z'', x^(4))
    assert st.chain_order == 2
    assert "step 1" in str(st)


def test_qsfa_pvtol_feedback_assigns_derivatives(pvtol):
    """u = Phi(x, v1, v1', v1'', v2) makes z'' = v1 and x^(4) = v2 (checked by independent nested jvp)."""
    x = jnp.array([0.1, -0.2, 0.15, 0.3, -0.1, 0.2])
    V = jnp.array([[0.3, -0.2, 0.1]])
    v2 = 0.7
    u = pvtol.feedback(x, V, jnp.array([v2]))
    xd = pvtol_f(x) + pvtol_g(x) @ u
    np.testing.assert_allclose(xd[4], V[0, 0], rtol=1e-12, atol=1e-12)
    # x'''' along the true system with u(t) such that z'' = v1(t): theta is the only path; check via the
    # flatness relation x'' = -tan(theta)(g - z''), differentiated twice by nested jvp in time
    Y, a, D = pvtol.evaluate(x, V)
    np.testing.assert_allclose(a[1] + D[1] @ u, v2, rtol=1e-10)
    th, thd = x[2], x[5]
    np.testing.assert_allclose(Y[0, 2], -jnp.tan(th) * (G_ - V[0, 0]), rtol=1e-12)
    x3 = -(thd / jnp.cos(th) ** 2) * (G_ - V[0, 0]) + jnp.tan(th) * V[0, 1]
    np.testing.assert_allclose(Y[0, 3], x3, rtol=1e-12)


def test_pvtol_closed_loop_equals_lti_prediction(pvtol):
    """Exact linearisation: continuous closed loop (RK4) vs expm((A_c - B_c K) t) z~(0)."""
    A, B = qsf.brunovsky([4, 2])
    K = np.asarray(qsf._lqr(A, B, np.eye(6), 0.1 * np.eye(2)))
    ctrl = qsf.TrackingQSF(pvtol, K, x_nominal=jnp.zeros(6), u_nominal=jnp.array([M_ * G_, 0.0]))
    ref = lambda t: jnp.stack([0.5 * jnp.sin(t), -0.2 * jnp.cos(0.5 * t)])
    from jaxaero.trajectories import derivatives

    order = ctrl.ref_order
    fcl = lambda t, x, _: pvtol_f(x) + pvtol_g(x) @ ctrl(x, derivatives(ref, t, order))
    x0 = jnp.array([0.3, 0.2, 0.0, 0.0, 0.0, 0.0])
    dt, n = 2e-3, 1000
    ts, xs = jax.jit(lambda x0: sim.integrate(fcl, x0, lambda t: None, n * dt, dt))(x0)
    # (jitted: eager dispatch of the vmapped law was ~190 op-by-op compiles)
    zs = jax.jit(jax.vmap(lambda t, x: ctrl.info(x, derivatives(ref, t, order)).z))(ts[::100], xs[::100])
    Acl = ctrl.closed_loop_matrix()
    pred = np.stack([scipy.linalg.expm(Acl * float(t)) @ np.asarray(zs[0]) for t in ts[::100]])
    assert np.abs(np.asarray(zs[0])).max() > 0.1
    np.testing.assert_allclose(np.asarray(zs), pred, atol=1e-8)


def test_qsfa_raises_naming_the_step():
    # the second output is a state the input never reaches
    f = lambda x: jnp.array([x[1], 0.0, -x[2]])
    g = lambda x: jnp.array([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    h = lambda x: jnp.array([x[0], x[2]])
    with pytest.raises(QSFAError, match="step 0"):
        qsfa(f, g, h, jnp.zeros(3), max_order=4)


def test_qsfa_raises_when_outputs_do_not_match_inputs():
    with pytest.raises(QSFAError, match="as many outputs as inputs"):
        qsfa(pvtol_f, pvtol_g, lambda x: x[:3], jnp.zeros(6))


def test_compact_is_exact_and_smaller(pvtol):
    x = jnp.array([0.1, -0.2, 0.15, 0.3, -0.1, 0.2])
    v = jnp.array([0.3])
    F = lambda x, v: pvtol.extended_field(x, v)
    Fc = compact(F, x, v)
    np.testing.assert_allclose(Fc(x, v), F(x, v), rtol=1e-14)
    assert count_eqns(Fc, x, v) < count_eqns(F, x, v)
    # and with a nested jit, duplicated sub-expressions and dead code
    inner = jax.jit(lambda z: jnp.sin(z) * jnp.cos(z))
    fun = lambda z: (inner(z) + inner(z), jnp.exp(z) * 0 + z)[0] + jnp.sin(z) * jnp.cos(z)
    fc = compact(fun, 0.3)
    np.testing.assert_allclose(fc(0.7), fun(0.7), rtol=1e-15)
    assert count_eqns(fc, 0.3) < count_eqns(fun, 0.3)


def test_affine_readoff_equals_linearised_series(pvtol):
    """The default feedback (exact affine read-off from w-perturbed primal series) equals the
    linearised-series feedback (forward-mode u-coefficients), at random states and chains."""
    assert pvtol.affine_exact
    rng = np.random.default_rng(3)
    for _ in range(3):
        x = jnp.asarray(rng.normal(size=6) * 0.4)
        V = jnp.asarray(rng.normal(size=(1, 3)))
        v2 = jnp.asarray(rng.normal(size=1))
        Y1, a1, D1 = pvtol._evaluate_affine(x, V)
        Y2, a2, D2 = pvtol._evaluate_lin(x, V)
        np.testing.assert_allclose(Y1, Y2, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(D1), np.linalg.det(D2), rtol=1e-10)
        v = jnp.concatenate([V[:, 0], v2])
        np.testing.assert_allclose(np.linalg.solve(D1, v - a1), np.linalg.solve(D2, v - a2), rtol=1e-10, atol=1e-12)


def test_order_by_order_series_equals_field_series_where_the_feedback_reads_it(pvtol):
    """series_u (input solved order by order) against series_w (Taylor mode through F_w = f + g (u* + N w)):
    the dependent outputs agree up to their order rho_j (w-affine at rho_j), and along series_u the
    step-0 outputs follow the auxiliary chain exactly: y_i^(r_i + k) = v1^(k)."""
    st = pvtol.structure
    I0 = list(st.steps[0].independent)
    J0 = list(st.steps[0].dependent)
    r0, k1 = st.steps[0].orders, st.steps[1].orders
    rng = np.random.default_rng(7)
    for _ in range(3):
        x = jnp.asarray(rng.normal(size=6) * 0.4)
        V = jnp.asarray(rng.normal(size=(len(I0), st.chain_order + 1)))
        w = jnp.asarray(rng.normal(size=len(J0)))
        order = max(r0[j] + k1[n] for n, j in enumerate(J0))
        Yu = np.asarray(pvtol.series_u(x, V, w, order))
        Yw = np.asarray(pvtol.series_w(x, V, w, order))
        for n, j in enumerate(J0):
            rho = r0[j] + k1[n]
            np.testing.assert_allclose(Yu[j, : rho + 1], Yw[j, : rho + 1], rtol=1e-11, atol=1e-11)
        for n, i in enumerate(I0):
            for k in range(order - r0[i] + 1):
                want = V[n, k] if k < V.shape[1] else 0.0
                np.testing.assert_allclose(Yu[i, r0[i] + k], want, rtol=1e-11, atol=1e-11)
        # and w enters the dependent rows' top derivative, so the check above is not vacuous
        Yu0 = np.asarray(pvtol.series_u(x, V, jnp.zeros_like(w), order))
        assert all(abs(Yu[j, r0[j] + k1[n]] - Yu0[j, r0[j] + k1[n]]) > 1e-6 for n, j in enumerate(J0))


def _pvtol_coupled_f(x):
    # x'' gains zd * thd: the torque then enters x''' with the coefficient zd, zero at x0 only
    return pvtol_f(x).at[3].add(x[4] * x[5])


def test_qsfa_notes_a_coefficient_vanishing_only_at_x0_and_falls_back():
    qs = qsfa(_pvtol_coupled_f, pvtol_g, pvtol_h, jnp.zeros(6))
    assert not qs.affine_exact
    assert any("vanishes at x0" in n for n in qs.structure.notes)
    assert qs.structure.r == ((2, 2), (2,))  # decided at x0, as the thesis does
    x = jnp.array([0.1, -0.2, 0.15, 0.3, -0.1, 0.2])
    V = jnp.array([[0.3, -0.2, 0.1]])
    u = qs.feedback(x, V, jnp.array([0.4]))
    # the step-0 row z'' = v1 holds exactly on the true system
    np.testing.assert_allclose((_pvtol_coupled_f(x) + pvtol_g(x) @ u)[4], V[0, 0], rtol=1e-12)


def test_numpy_evaluator_equals_xla():
    """The NumPy interpreter the QSFA uses for its probe points gives XLA's numbers."""
    from jaxaero.jaxpr import eval_jaxpr_numpy  # noqa: F401

    def fun(x, M):
        y = jnp.sin(x) * jnp.cos(x[::-1]) + jnp.tan(0.1 * x) ** 2
        z = M @ y + jnp.einsum("ij,jk->ik", M, M).sum(0)
        w = jnp.where(z > 0, jnp.sqrt(jnp.abs(z)), -z) / (1.0 + x @ x)
        return jnp.concatenate([w, jnp.stack([jnp.arctan2(x[0], x[1]), jnp.max(z)])]), jnp.linalg.solve(M, y)

    x = jnp.array([0.3, -0.7, 1.1])
    M = jnp.array([[2.0, 0.1, 0.0], [0.3, 1.5, -0.2], [0.0, 0.4, 3.0]])
    c = compact(fun, x, M)
    ref = jax.jit(fun)(x, M)
    got = c.numpy(np.asarray(x), np.asarray(M))
    for a, b in zip(got, ref):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
