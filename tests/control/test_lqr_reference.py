"""LQR / CARE against python-control (``control.lqr``, scipy backend): the thesis chain, random systems, an
ill-conditioned family, float32 and float64, under vmap and grad; failures raise or poison the gain."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero.control import lqr as L

control = pytest.importorskip("control")


def _ref(A, B, Q, R):
    K, S, E = control.lqr(*(np.asarray(M, np.float64) for M in (A, B, Q, R)))
    return np.asarray(K), np.asarray(S), np.asarray(E)


def _relerr(K, K_ref):
    return np.linalg.norm(np.asarray(K, np.float64) - K_ref) / np.linalg.norm(K_ref)


def _residual64(A, B, Q, R, S):
    A, B, Q, R, S = (np.asarray(M, np.float64) for M in (A, B, Q, R, S))
    res = A.T @ S + S @ A - S @ B @ np.linalg.solve(R, B.T) @ S + Q
    return np.linalg.norm(res) / max(np.linalg.norm(Q), np.linalg.norm(S) * np.linalg.norm(A))


def _f32(*Ms):
    return tuple(np.asarray(M, np.float32) for M in Ms)


def _chain6():
    A, B = L.brunovsky([6])
    return np.asarray(A, np.float64), np.asarray(B, np.float64), np.diag([100.0, 100, 100, 1, 1, 1]), 0.1 * np.eye(1)


@pytest.mark.parametrize("dtype,rtol", [(np.float64, 1e-12), (np.float32, 1e-6)])
def test_thesis_chain_matches_control(dtype, rtol):
    A, B, Q, R = (np.asarray(M, dtype) for M in _chain6())
    K, S, E = L.lqr(A, B, Q, R)
    assert K.dtype == dtype and S.dtype == dtype
    K_ref, S_ref, E_ref = _ref(A, B, Q, R)
    assert _relerr(K, K_ref) < rtol
    assert _relerr(S, S_ref) < 10 * rtol
    # same eigenvalues, matched by nearest (the order of a conjugate pair is not stable under rounding)
    E = np.asarray(E, complex)
    tol = 100 * rtol * np.max(np.abs(E_ref))
    assert max(np.min(np.abs(E_ref - e)) for e in E) < tol and max(np.min(np.abs(E - e)) for e in E_ref) < tol


def test_qsf_gain_matches_control():
    """The Section 3.2 gain (chains 6, 6, 2, 2) built by qsf equals python-control's on the same chains."""
    from jaxaero.control import qsf

    A, B = (np.asarray(M, np.float64) for M in L.brunovsky([6, 6, 2, 2]))
    Q = np.diag([100.0, 100, 100, 1, 1, 1] * 2 + [1.0] * 4)
    K_ref = _ref(A, B, Q, 0.1 * np.eye(4))[0]
    assert _relerr(qsf.sls_full_lqr_gain(), K_ref) < 1e-12


@pytest.mark.parametrize("seed,n,m", [(0, 4, 1), (1, 8, 2), (2, 12, 3)])
def test_random_systems_f64_and_f32(seed, n, m):
    rng = np.random.default_rng(seed)
    for _ in range(3):
        A, B, Q, R = L.random_system(rng, n, m)
        K_ref, S_ref, _ = _ref(A, B, Q, R)
        K, S, _, info = L.lqr(A, B, Q, R, return_info=True)
        assert bool(info["ok"]) and _relerr(K, K_ref) < 1e-10
        # the reported residual is the standard scaled residual of S (recomputed here in numpy)
        assert float(info["residual"]) < 1e-13 and _residual64(A, B, Q, R, S) < 1e-13
        # float32: against the reference on the float32-rounded data (the problem the solver was given)
        A32, B32, Q32, R32 = _f32(A, B, Q, R)
        K32, S32, _, info32 = L.lqr(A32, B32, Q32, R32, return_info=True)
        K_ref32 = _ref(A32, B32, Q32, R32)[0]
        assert bool(info32["ok"]) and K32.dtype == np.float32
        assert _relerr(K32, K_ref32) < 2e-6
        assert float(info32["residual"]) < 1e-5


def test_ill_conditioned_family_reaches_scipy_residual():
    """n = 12, cond(S) ~ 1e10: the float64 solve reaches scipy's residual (or better) and agrees with it to
    the accuracy the conditioning allows."""
    for seed in range(2):
        A, B, Q, R = L.ill_conditioned_system(seed)
        K_ref, S_ref, _ = _ref(A, B, Q, R)
        assert np.linalg.cond(S_ref) > 1e9
        K, S, _, info = L.lqr(A, B, Q, R, return_info=True)
        res, res_ref = _residual64(A, B, Q, R, S), _residual64(A, B, Q, R, S_ref)
        assert bool(info["ok"]) and res <= max(res_ref, 1e-14)
        assert _relerr(K, K_ref) < 1e-4
        np.testing.assert_allclose(float(info["residual"]), res, rtol=0.5, atol=1e-15)


def test_residual_scaling_is_the_standard_one():
    """``scaled_residual`` = ||F(S)||_F / max(||Q||_F, ||S||_F ||A||_F), checked on a perturbed S where the
    residual is far above rounding."""
    A, B, Q, R = L.random_system(np.random.default_rng(4), 5, 2)
    S = _ref(A, B, Q, R)[1] * (1 + 1e-6)
    np.testing.assert_allclose(float(L.scaled_residual(A, B, Q, R, S)), _residual64(A, B, Q, R, S), rtol=1e-8)


@pytest.mark.parametrize("dtype,rtol", [(np.float64, 1e-10), (np.float32, 2e-6)])
def test_vmap_batch_matches_control_loop(dtype, rtol):
    rng = np.random.default_rng(11)
    systems = [L.random_system(rng, 4, 2) for _ in range(16)]
    args = [np.stack([np.asarray(s[i], dtype) for s in systems]) for i in range(4)]
    K, S, _, info = jax.jit(jax.vmap(lambda *a: L.lqr(*a, eigvals=False, return_info=True)))(*args)
    assert bool(np.all(info["ok"]))
    for i in range(len(systems)):
        assert _relerr(K[i], _ref(*(M[i] for M in args))[0]) < rtol
    # vmap == a loop of single (eager) calls
    K0 = L.lqr(*(M[0] for M in args))[0]
    np.testing.assert_allclose(K[0], K0, rtol=10 * np.finfo(dtype).eps, atol=0)


def test_grad_matches_finite_differences_of_control():
    """d/dtheta sum(W * K) with Q = diag(exp(theta)), R = exp(theta_r): jax.grad through lqr against central
    differences of python-control's gain (an independent solver)."""
    A, B, _, _ = L.random_system(np.random.default_rng(5), 4, 2)
    W = np.random.default_rng(6).normal(size=(2, 4))
    theta = np.array([0.1, -0.3, 0.5, 0.0, -0.2])

    def weights(t):
        return jnp.diag(jnp.exp(t[:4])), jnp.exp(t[4]) * jnp.eye(2)

    def cost(t):
        Q, R = weights(t)
        return jnp.sum(W * L.lqr(A, B, Q, R, eigvals=False)[0])

    g = jax.grad(cost)(jnp.asarray(theta))
    h = 1e-5
    fd = []
    for i in range(5):
        vals = []
        for s in (h, -h):
            t = theta.copy()
            t[i] += s
            Q, R = (np.asarray(M) for M in weights(jnp.asarray(t)))
            vals.append(np.sum(W * _ref(A, B, Q, R)[0]))
        fd.append((vals[0] - vals[1]) / (2 * h))
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8)


def _not_stabilisable():
    return np.array([[1.0, 0.0], [0.0, -1.0]]), np.array([[0.0], [1.0]]), np.eye(2), np.eye(1)


def test_eager_failure_raises_with_residual_and_eigenvalues():
    A, B, Q, R = _not_stabilisable()
    for fn in (L.lqr, L.care):
        with pytest.raises(ValueError, match=r"(?s)no stabilising solution.*residual.*eigenvalues of A - B K"):
            fn(A, B, Q, R)
    with pytest.raises(ValueError, match="no stabilising solution"):
        L.lqr(*_f32(A, B, Q, R))


def test_traced_failure_poisons_the_gain():
    """Under jit/vmap the default return carries the failure: K, S, E are NaN where info["ok"] is False,
    per batch element."""
    A, B, Q, R = _not_stabilisable()
    K, S, E = jax.jit(L.lqr)(A, B, Q, R)
    assert np.all(np.isnan(K)) and np.all(np.isnan(S)) and np.all(np.isnan(E))
    A_ok = np.array([[1.0, 1.0], [0.0, -1.0]])  # the unstable mode now reachable
    As = np.stack([A_ok, A])
    K, _, _, info = jax.vmap(lambda a: L.lqr(a, B, Q, R, eigvals=False, return_info=True))(As)
    assert bool(info["ok"][0]) and not bool(info["ok"][1])
    assert np.all(np.isfinite(K[0])) and np.all(np.isnan(K[1]))
    assert _relerr(K[0], _ref(A_ok, B, Q, R)[0]) < 1e-10


def test_qsf_builder_refuses_a_failed_gain():
    from jaxaero.control import qsf

    with pytest.raises(ValueError, match="no stabilising solution"):
        qsf._lqr(*_not_stabilisable())
    A, B, Q, R = _chain6()
    assert _relerr(qsf._lqr(A, B, Q, R), _ref(A, B, Q, R)[0]) < 1e-12


def test_eager_call_does_not_retrace():
    A, B, Q, R = _chain6()
    L.lqr(A, B, Q, R)
    before = L._lqr_jit._cache_size()
    for scale in (1.0, 2.0, 3.0):
        L.lqr(A, B, scale * Q, R)
    assert L._lqr_jit._cache_size() == before


def test_twice_precision_primitives_under_jit():
    """The error-free transformations behind the refinement stay exact when compiled (a compiler that
    contracted or reassociated them would silently cost the float32 accuracy)."""
    rng = np.random.default_rng(8)
    for q in (5, 6, 12):
        X = rng.normal(size=(3, q)).astype(np.float32)
        Y = (rng.normal(size=(q, 4)) * 10.0 ** rng.integers(-3, 3, size=(q, 4))).astype(np.float32)
        hi, lo = jax.jit(L._dot2)(X, Y)
        exact = X.astype(np.float64) @ Y.astype(np.float64)
        err = np.abs(np.asarray(hi, np.float64) + np.asarray(lo, np.float64) - exact)
        assert np.max(err) <= 1e-12 * np.max(np.abs(X) @ np.abs(Y))
