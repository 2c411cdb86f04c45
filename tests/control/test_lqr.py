"""LQR / CARE / Lyapunov in pure JAX: against scipy, gradients vs finite differences, jit and vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sl

from jaxaero.control import lqr as L


def _qsf_weights():
    Q = np.diag([100.0, 100, 100, 1, 1, 1] * 2 + [1.0] * 4)
    R = 0.1 * np.eye(4)
    return Q, R


def _random_system(rng, n, m):
    """A random (generically controllable, often open-loop unstable) system with PD weights."""
    A = rng.normal(size=(n, n))
    B = rng.normal(size=(n, m))
    M = rng.normal(size=(n, n))
    Q = M @ M.T + 0.1 * np.eye(n)
    N = rng.normal(size=(m, m))
    R = N @ N.T + 0.5 * np.eye(m)
    return A, B, Q, R


def test_brunovsky_structure():
    A, B = L.brunovsky([6, 6, 2, 2])
    assert A.shape == (16, 16) and B.shape == (16, 4)
    A, B = np.asarray(A), np.asarray(B)
    # each chain: z_k' = z_{k+1}; last state driven by its own input; blocks decoupled
    starts = [0, 6, 12, 14]
    for j, (s, r) in enumerate(zip(starts, [6, 6, 2, 2])):
        for k in range(r - 1):
            assert A[s + k, s + k + 1] == 1.0
        assert B[s + r - 1, j] == 1.0
    assert A.sum() == 16 - 4 and B.sum() == 4
    # controllable: Kalman rank 16
    C = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(16)])
    assert np.linalg.matrix_rank(C) == 16
    with pytest.raises(ValueError, match="orders"):
        L.brunovsky([6, 0])


@pytest.mark.parametrize("seed,n,m", [(0, 3, 1), (1, 6, 2), (2, 8, 3), (3, 5, 5), (4, 10, 2)])
def test_care_matches_scipy_random(seed, n, m):
    A, B, Q, R = _random_system(np.random.default_rng(seed), n, m)
    S, info = L.care(A, B, Q, R, return_info=True)
    S_ref = sl.solve_continuous_are(A, B, Q, R)
    assert bool(info["ok"])
    np.testing.assert_allclose(S, S_ref, rtol=1e-9, atol=1e-9 * np.abs(S_ref).max())
    np.testing.assert_allclose(S, np.asarray(S).T, atol=0)
    # residual of the Riccati equation computed independently in numpy
    G = B @ np.linalg.solve(R, B.T)
    res = A.T @ S + S @ A - S @ G @ S + Q
    assert np.abs(res).max() < 1e-9 * np.abs(Q).max() * max(1.0, np.abs(S).max())


def test_lqr_qsf_brunovsky_chains():
    A, B = L.brunovsky([6, 6, 2, 2])
    Q, R = _qsf_weights()
    K, S, E = L.lqr(A, B, Q, R)
    S_ref = sl.solve_continuous_are(np.asarray(A), np.asarray(B), Q, R)
    K_ref = np.linalg.solve(R, np.asarray(B).T @ S_ref)
    np.testing.assert_allclose(S, S_ref, rtol=1e-9, atol=1e-10 * np.abs(S_ref).max())
    np.testing.assert_allclose(K, K_ref, rtol=1e-9, atol=1e-10 * np.abs(K_ref).max())
    assert K.shape == (4, 16)
    # closed loop Hurwitz, E are its eigenvalues
    E_ref = np.linalg.eigvals(np.asarray(A) - np.asarray(B) @ K_ref)
    assert np.max(E.real) < 0
    # same multiset of eigenvalues (matched by nearest: sort order of conjugate pairs is not stable at 1e-15)
    E = np.asarray(E)
    assert max(np.min(np.abs(E_ref - e)) for e in E) < 1e-8 and max(np.min(np.abs(E - e)) for e in E_ref) < 1e-8
    # decoupled chains: K is block-diagonal (row j touches only chain j)
    starts = [0, 6, 12, 14, 16]
    for j in range(4):
        mask = np.ones(16, bool)
        mask[starts[j] : starts[j + 1]] = False
        assert np.abs(np.asarray(K)[j, mask]).max() < 1e-10


def test_lyap_matches_scipy():
    rng = np.random.default_rng(5)
    A = rng.normal(size=(7, 7)) - 4 * np.eye(7)
    Q = rng.normal(size=(7, 7))
    X = L.lyap(A, Q)
    np.testing.assert_allclose(X, sl.solve_continuous_lyapunov(A, -Q), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(A @ X + X @ A.T + Q, 0, atol=1e-11)


def test_not_stabilisable_raises():
    # an unstable mode the input cannot reach: no stabilising solution
    A = np.array([[1.0, 0.0], [0.0, -1.0]])
    B = np.array([[0.0], [1.0]])
    with pytest.raises(ValueError, match="stabilis"):
        L.care(A, B, np.eye(2), np.eye(1))
    # under jit the failure is a flag, not an exception
    S, info = jax.jit(lambda a: L.care(a, B, np.eye(2), np.eye(1), return_info=True))(A)
    assert not bool(info["ok"])


def test_lqr_flags_invalid_gain_under_jit():
    """Under jit lqr cannot raise: lqr(..., return_info=True) returns care's ok flag with the gain
    (the default 3-tuple is unchanged for existing callers)."""
    A = np.array([[1.0, 0.0], [0.0, -1.0]])
    B = np.array([[0.0], [1.0]])
    with pytest.raises(ValueError, match="stabilis"):
        L.lqr(A, B, np.eye(2), np.eye(1), return_info=True)
    K, S, E, info = jax.jit(lambda a: L.lqr(a, B, np.eye(2), np.eye(1), eigvals=False, return_info=True))(A)
    assert E is None and not bool(info["ok"])
    # a stabilisable system: ok, and the gain is the default call's
    A2, B2 = L.brunovsky([2])
    K2, S2, _, info2 = jax.jit(lambda a: L.lqr(a, B2, np.eye(2), np.eye(1), eigvals=False, return_info=True))(A2)
    assert bool(info2["ok"])
    np.testing.assert_allclose(K2, L.lqr(A2, B2, np.eye(2), np.eye(1))[0], rtol=1e-10)
    assert len(L.lqr(A2, B2, np.eye(2), np.eye(1))) == 3


def test_bad_weights_raise():
    A, B = L.brunovsky([2])
    with pytest.raises(ValueError, match="R"):
        L.lqr(A, B, np.eye(2), -np.eye(1))
    with pytest.raises(ValueError, match="Q"):
        L.lqr(A, B, np.array([[1.0, 2.0], [0.0, 1.0]]), np.eye(1))
    with pytest.raises(ValueError, match="shape"):
        L.lqr(A, B, np.eye(3), np.eye(1))


def _fd_directional(f, args, dirs, h=1e-6):
    plus = f(*[a + h * d for a, d in zip(args, dirs)])
    minus = f(*[a - h * d for a, d in zip(args, dirs)])
    return (plus - minus) / (2 * h)


@pytest.mark.parametrize("seed", [0, 1])
def test_jvp_and_grad_vs_finite_differences(seed):
    rng = np.random.default_rng(seed + 10)
    A, B, Q, R = _random_system(rng, 5, 2)
    args = [jnp.asarray(M) for M in (A, B, Q, R)]
    dirs = [rng.normal(size=M.shape) for M in (A, B, Q, R)]
    dirs[2] = dirs[2] + dirs[2].T  # symmetric weight perturbations
    dirs[3] = dirs[3] + dirs[3].T

    def gain(A, B, Q, R):
        return L.lqr(A, B, Q, R, eigvals=False)[0]

    _, jvp = jax.jvp(gain, args, [jnp.asarray(d) for d in dirs])
    fd = _fd_directional(gain, args, dirs)
    np.testing.assert_allclose(jvp, fd, rtol=1e-6, atol=1e-7 * np.abs(fd).max())

    # reverse mode agrees with forward mode: <grad, d> == jvp of the scalar
    W = rng.normal(size=(2, 5))

    def scalar(A, B, Q, R):
        K = gain(A, B, Q, R)
        S = L.care(A, B, Q, R)
        return jnp.sum(W * K) + jnp.trace(S)

    grads = jax.grad(scalar, argnums=(0, 1, 2, 3))(*args)
    lin = sum(jnp.sum(g * d) for g, d in zip(grads, dirs))
    fd_s = _fd_directional(scalar, args, dirs)
    np.testing.assert_allclose(lin, fd_s, rtol=1e-6)


def test_grad_qsf_weights_vs_fd():
    """Gradient of a cost in the LQR weights (what tuning uses) on the QSF chains."""
    A, B = L.brunovsky([6, 6, 2, 2])

    @jax.jit
    def cost(logq):
        K, S, _ = L.lqr(A, B, jnp.diag(jnp.exp(logq)), 0.1 * jnp.eye(4), eigvals=False)
        return jnp.sum(K**2) + 1e-3 * jnp.trace(S)

    logq = jnp.log(jnp.asarray(_qsf_weights()[0].diagonal()))
    g = jax.grad(cost)(logq)
    h = 1e-6
    fd = np.array([(cost(logq.at[i].add(h)) - cost(logq.at[i].add(-h))) / (2 * h) for i in range(16)])
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_jit_equals_eager_and_vmap_equals_loop():
    A, B = L.brunovsky([6, 6, 2, 2])
    Q, R = _qsf_weights()
    K_e, S_e, _ = L.lqr(A, B, Q, R)
    K_j, S_j, E_j = jax.jit(L.lqr)(A, B, Q, R)
    np.testing.assert_allclose(K_j, K_e, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(S_j, S_e, rtol=1e-12, atol=1e-12)
    scales = jnp.array([0.1, 1.0, 10.0])
    Ks = jax.vmap(lambda s: L.lqr(A, B, s * jnp.asarray(Q), jnp.asarray(R), eigvals=False)[0])(scales)
    for i, s in enumerate(scales):
        K_ref = np.linalg.solve(
            R, np.asarray(B).T @ sl.solve_continuous_are(np.asarray(A), np.asarray(B), float(s) * Q, R)
        )
        np.testing.assert_allclose(Ks[i], K_ref, rtol=1e-8, atol=1e-9 * np.abs(K_ref).max())


def test_float32():
    A, B = L.brunovsky([6, 6, 2, 2], dtype=jnp.float32)
    Q, R = _qsf_weights()
    K, S, E = L.lqr(A, B, Q.astype(np.float32), R.astype(np.float32))
    assert K.dtype == jnp.float32
    S_ref = sl.solve_continuous_are(np.asarray(A, float), np.asarray(B, float), Q, R)
    np.testing.assert_allclose(S, S_ref, rtol=2e-3, atol=2e-3 * np.abs(S_ref).max())
    assert np.max(np.asarray(E).real) < 0


def test_lyap_singular_equation_raises():
    """lambda_i + lambda_j = 0 (a zero eigenvalue, an imaginary pair, or +-1) makes the Kronecker solve
    singular: a clear error on concrete inputs instead of a NaN solution."""
    for A in (np.zeros((2, 2)), np.array([[0.0, 1.0], [-1.0, 0.0]]), np.diag([1.0, -1.0])):
        with pytest.raises(ValueError, match="lyap: the solution is not finite"):
            L.lyap(A, np.eye(2))
    # a Hurwitz A still solves (and under jit no check runs: the value is returned as computed)
    A = np.array([[-1.0, 2.0], [0.0, -3.0]])
    np.testing.assert_allclose(L.lyap(A, np.eye(2)), sl.solve_continuous_lyapunov(A, -np.eye(2)), rtol=1e-12)
    assert bool(jnp.all(jnp.isfinite(jax.jit(L.lyap)(A, np.eye(2)))))
