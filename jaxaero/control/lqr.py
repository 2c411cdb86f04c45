"""Linear-quadratic regulator with a differentiable continuous-time algebraic Riccati solver, in pure JAX.

The QSF controllers of Chapters 3-4 reduce the tracking error to LTI Brunovsky chains
``z~' = (A_c - B_c K) z~`` ((3.48), (4.29)); their gains are LQR gains on those chains (Section 3.2:
``Q = blockdiag(Q_1, Q_2, Q_3, Q_4)``, ``R = 0.1 I_4``; Section 4.3.3). This module computes them on
any JAX backend, under ``jit`` and ``vmap``, and differentiably, so LQR weights can be tuned by gradient
through closed-loop rollouts (``jaxaero.studies.tuning``).

Conventions follow python-control / scipy:

* CARE: ``A^T S + S A - S B R^{-1} B^T S + Q = 0`` with ``S = S^T >= 0`` the stabilising solution.
* ``K = R^{-1} B^T S``, the control law is ``u = -K x`` and ``A - B K`` is Hurwitz.
  (The thesis writes ``A_c + B_c K`` Hurwitz in (4.29); the QSF API uses the LQR sign,
  ``v = y_d^(r) - K z~``, i.e. the python-control ``K`` returned here.)
* ``E`` are the closed-loop eigenvalues ``eig(A - B K)``.

Algorithm (details in :func:`lqr`; no LAPACK Schur/QZ, which JAX lacks on accelerators): a Hamiltonian
matrix-sign-function start, Newton-Kleinman steps, and Newton refinement against a residual evaluated in
twice the working precision by error-free transformations, so float32 gains are accurate to float32
rounding unless the CARE itself is ill-conditioned. The Newton corrections solve their Lyapunov equations
by a matrix sign function (``O(n^3)``); :func:`lyap` and the derivative rule use the Kronecker form
``(I (x) A^T + A^T (x) I) vec X = -vec C`` -- exact, transposable, ``O(n^6)`` flops; meant for the
small systems of this library (n <= ~40; the SLS chains have n = 16).

Derivatives: implicit differentiation of the Riccati equation (``jax.custom_jvp``). With
``A_cl = A - B K``, the tangent ``dS`` solves the Lyapunov equation
``A_cl^T dS + dS A_cl + dA^T S + S dA - S (dB R^{-1} B^T + B R^{-1} dB^T - B R^{-1} dR R^{-1} B^T) S + dQ = 0``
and ``R dK = dB^T S + B^T dS - dR K``. The tangent map is linear in the tangents with primal-only
coefficients, so JAX transposes it for reverse mode: ``jax.grad`` works as well as ``jax.jvp``.

Failure is never silent: an eager (concrete) call raises ``ValueError`` with the residual and the
closed-loop eigenvalues; a traced call returns NaN-filled ``K``, ``S``, ``E`` and, with
``return_info=True``, the ``info["ok"]`` flag (:func:`lqr`).
"""

from __future__ import annotations

from typing import Any, Literal, Sequence, overload

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike, DTypeLike

from jaxaero._pytree import is_concrete

__all__ = [
    "lqr",
    "care",
    "lyap",
    "brunovsky",
    "care_residual",
    "scaled_residual",
    "residual_tolerance",
    "random_system",
    "ill_conditioned_system",
]

Array = jax.Array

_SIGN_MAX_ITER = 100
_NEWTON_MAX_ITER = 30


# ----------------------------------------------------------------------------------------------
# input checks


def _check_inputs(A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike) -> tuple[Any, Any, Any, Any, bool]:
    """Shapes, dtype and (when concrete) weight checks; returns ``(A, B, Q, R, concrete)``.

    Concrete inputs come back as numpy arrays of the result dtype (float32 unless x64 is on), so an
    eager call pays no per-argument device transfers before the single compiled solve.
    """
    concrete = is_concrete((A, B, Q, R))
    dtype = jnp.result_type(A, B, Q, R, float)
    xp = np if concrete else jnp
    A, B, Q, R = (xp.asarray(M, dtype) for M in (A, B, Q, R))
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A has shape {A.shape}; expected a square (n, n) matrix")
    n = A.shape[0]
    if B.ndim == 1:
        B = B[:, None]
    if B.ndim != 2 or B.shape[0] != n:
        raise ValueError(f"B has shape {B.shape}; expected ({n}, m)")
    m = B.shape[1]
    if Q.shape != (n, n):
        raise ValueError(f"Q has shape {Q.shape}; expected ({n}, {n})")
    R = R.reshape(1, 1) if R.ndim == 0 else R
    if R.shape != (m, m):
        raise ValueError(f"R has shape {R.shape}; expected ({m}, {m})")
    if concrete:
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            raise ValueError("A and B must be finite")
    if is_concrete((Q, R)):
        Qn, Rn = np.asarray(Q, np.float64), np.asarray(R, np.float64)
        if not np.all(np.isfinite(Qn)) or np.max(np.abs(Qn - Qn.T)) > 1e-8 * max(1.0, np.max(np.abs(Qn))):
            raise ValueError("Q is invalid: Q must be finite and symmetric")
        if np.min(np.linalg.eigvalsh((Qn + Qn.T) / 2)) < -1e-10 * max(1.0, np.max(np.abs(Qn))):
            raise ValueError("Q is invalid: Q must be positive semidefinite")
        if not np.all(np.isfinite(Rn)) or np.max(np.abs(Rn - Rn.T)) > 1e-8 * max(1.0, np.max(np.abs(Rn))):
            raise ValueError("R is invalid: R must be finite and symmetric")
        if np.min(np.linalg.eigvalsh((Rn + Rn.T) / 2)) <= 0:
            raise ValueError("R is invalid: R must be positive definite")
    return A, B, Q, R, concrete


# ----------------------------------------------------------------------------------------------
# Lyapunov


@jax.jit
def _lyap_kron(A: Array, C: Array) -> Array:
    """Solve ``A^T X + X A + C = 0`` for X by the Kronecker form (no symmetry assumed)."""
    n = A.shape[0]
    eye = jnp.eye(n, dtype=A.dtype)
    # row-major vec: vec(A^T X) = (A^T (x) I) vec X, vec(X A) = (I (x) A^T) vec X
    M = jnp.kron(A.T, eye) + jnp.kron(eye, A.T)
    x = jnp.linalg.solve(M, -C.reshape(-1))
    return x.reshape(n, n)


def lyap(A: ArrayLike, Q: ArrayLike) -> Array:
    """Solve the continuous Lyapunov equation ``A X + X A^T + Q = 0`` (python-control's ``lyap``).

    Args:
      A: (n, n), Hurwitz for a unique positive-semidefinite solution (any A with
        ``lambda_i + lambda_j != 0`` has a unique solution).
      Q: (n, n) right-hand side.

    Returns:
      X: (n, n). Differentiable (it is one linear solve); ``O(n^6)`` -- intended for n <= ~40.

    Raises:
      ValueError: on concrete inputs, when the solve is singular (``lambda_i + lambda_j = 0`` for some
        eigenvalues of A, e.g. A singular or with an imaginary pair) and X comes out non-finite.
    """
    A = jnp.asarray(A)
    Q = jnp.asarray(Q)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or Q.shape != A.shape:
        raise ValueError(f"A {A.shape} and Q {Q.shape} must be square of equal shape (n, n)")
    dtype = jnp.result_type(A, Q, float)
    # A X + X A^T + Q = 0 is the transposed-A form of _lyap_kron's A'^T X + X A' + Q = 0 with A' = A^T
    X = _lyap_kron(A.T.astype(dtype), Q.astype(dtype))
    if is_concrete(X) and not bool(np.all(np.isfinite(np.asarray(X)))):
        raise ValueError(
            "lyap: the solution is not finite: A must have no eigenvalues with lambda_i + "
            "lambda_j = 0 (no zero or imaginary-axis eigenvalue pair) and A, Q must be finite"
        )
    return X


# ----------------------------------------------------------------------------------------------
# error-free transformations: a residual in twice the working precision


def _split(a: Array) -> tuple[Array, Array]:
    """``a = hi + lo`` exactly, ``hi`` with half the significand (so products of halves are exact; in float64
    ``lo`` keeps 27 bits and only the negligible ``lo * lo`` is rounded).

    ``lax.reduce_precision`` rounds to the given significand width; unlike Veltkamp's ``c - (c - a)`` it
    cannot be undone by a compiler contracting ``c - a`` into a fused multiply-add.
    """
    if a.dtype == jnp.float64:
        hi = jax.lax.reduce_precision(a, exponent_bits=11, mantissa_bits=25)  # 26 of 53 bits
    else:
        hi = jax.lax.reduce_precision(a, exponent_bits=8, mantissa_bits=11)  # 12 of 24 bits
    return hi, a - hi


def _two_sum(a: Array, b: Array) -> tuple[Array, Array]:
    """Knuth's TwoSum: ``s = fl(a + b)`` and the rounding error ``e``, ``a + b = s + e`` exactly."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def _two_prod(a: Array, b: Array) -> tuple[Array, Array]:
    """``a b = p + e`` to ``O(eps^2 |a b|)``, from the four half-by-half products (Dekker's TwoProduct
    without the ``fl(a b)`` term).

    Every partial product is exact, so the result does not depend on whether the compiler contracts a
    multiply and an add into an FMA (XLA:CPU does, differently per fusion; the textbook
    ``(ah bh - fl(a b)) + ...`` then loses the error term).
    """
    ah, al = _split(a)
    bh, bl = _split(b)
    s, e = _two_sum(ah * bl, al * bh)
    p, f = _two_sum(ah * bh, s)
    return p, (f + e) + al * bl


def _dot2(X: Array, Y: Array) -> tuple[Array, Array]:
    """``X @ Y`` as an unevaluated sum ``hi + lo`` accurate as if computed in twice the working precision.

    (Ogita, Rump & Oishi 2005, Dot2, with a pairwise instead of a sequential TwoSum cascade.)
    X (p, q), Y (q, r) -> two (p, r) arrays.
    """
    P, E = _two_prod(X[:, :, None], Y[None, :, :])  # (p, q, r): all q products, exactly
    err = jnp.sum(E, axis=1)
    while P.shape[1] > 1:
        if P.shape[1] % 2:
            P = jnp.concatenate([P, jnp.zeros_like(P[:, :1])], axis=1)
        P, e = _two_sum(P[:, 0::2], P[:, 1::2])
        err = err + jnp.sum(e, axis=1)
    return _two_sum(P[:, 0], err)


def _mm(X: Array, Y: Array) -> Array:
    """Working-precision product at full precision (no TF32 / bf16 passes on accelerators)."""
    return jnp.matmul(X, Y, precision=jax.lax.Precision.HIGHEST)


def _riccati_residual_dd(
    A: Array, B: Array, Q: Array, R_lu: tuple[Any, Any, Array], Sh: Array, Sl: Array
) -> tuple[Array, Array, Array]:
    """Riccati residual ``F(S) = A^T S + S A + Q - S B R^{-1} B^T S`` of ``S = Sh + Sl`` (symmetric) in
    twice the working precision, and the gain ``K = R^{-1} B^T S`` as ``Kh + Kl``.

    Written as ``F = T + T^T + Q - Y^T K`` with ``T = A^T S``, ``Y = B^T S``, ``K = R^{-1} Y``, so no
    ``B R^{-1} B^T`` (whose rounding would cap the accuracy) is formed. ``K`` is solved in working precision
    and refined twice against the twice-precision residual ``Y - R K``.
    Returns ``F`` (n, n) rounded to working precision, ``Kh``, ``Kl`` (m, n).
    """
    At = A.T
    T, t = _dot2(At, Sh)
    t = t + _mm(At, Sl)
    Yh, Yl = _dot2(B.T, Sh)
    Yh, Yl = _two_sum(Yh, Yl + _mm(B.T, Sl))
    R = R_lu[2]
    Kh = jax.scipy.linalg.lu_solve(R_lu[:2], Yh)
    Kl = jnp.zeros_like(Kh)
    for _ in range(2):
        P, p = _dot2(R, Kh)
        s, e = _two_sum(Yh, -P)
        r = s + (e + Yl - p - _mm(R, Kl))
        Kh, Kl = _two_sum(Kh, Kl + jax.scipy.linalg.lu_solve(R_lu[:2], r))
    W, w = _dot2(Yh.T, Kh)
    w = w + _mm(Yh.T, Kl) + _mm(Yl.T, Kh)
    s1, e1 = _two_sum(T, T.T)
    s2, e2 = _two_sum(s1, Q)
    s3, e3 = _two_sum(s2, -W)
    F = s3 + (((e1 + e2) + e3) + ((t + t.T) - w))
    return (F + F.T) / 2, Kh, Kl


# ----------------------------------------------------------------------------------------------
# Riccati


def care_residual(A: Array, B: Array, Q: Array, R: Array, S: Array) -> Array:
    """The Riccati residual ``A^T S + S A - S B R^{-1} B^T S + Q`` (n, n), in working precision."""
    G = B @ jnp.linalg.solve(R, B.T)
    return A.T @ S + S @ A - S @ G @ S + Q


def scaled_residual(A: Array, B: Array, Q: Array, R: Array, S: Array) -> Array:
    """The standard scaled Riccati residual ``||F(S)||_F / max(||Q||_F, ||S||_F ||A||_F)`` (scalar).

    ``F(S) = A^T S + S A - S B R^{-1} B^T S + Q`` is evaluated in twice the working precision, so the value
    is the residual of ``S`` as given (not the rounding noise of evaluating it): in float32 it is what the
    same formula gives in float64 on the float32 data. A backward-stable solver reaches ``O(n eps)``; scipy's
    ``solve_continuous_are`` is measured with this scaling in ``docs/lqr.md``.
    """
    A, B, Q, R = (jnp.asarray(M) for M in (A, B, Q, R))
    dtype = jnp.result_type(A, B, Q, R, S, float)
    A, B, Q, R, S = (jnp.asarray(M, dtype) for M in (A, B, Q, R, S))
    B = B[:, None] if B.ndim == 1 else B
    R = R.reshape(1, 1) if R.ndim == 0 else R
    with jax.default_matmul_precision("highest"):
        lu, piv = jax.scipy.linalg.lu_factor(R)
        F, _, _ = _riccati_residual_dd(A, B, Q, (lu, piv, R), S, jnp.zeros_like(S))
        return _scale_residual(F, A, Q, S)


def _scale_residual(F: Array, A: Array, Q: Array, S: Array) -> Array:
    tiny = jnp.finfo(F.dtype).tiny
    den = jnp.maximum(jnp.maximum(jnp.linalg.norm(Q), jnp.linalg.norm(S) * jnp.linalg.norm(A)), tiny)
    return jnp.linalg.norm(F) / den


def residual_tolerance(dtype: DTypeLike) -> float:
    """The scaled-residual bound above which a CARE solution is rejected (``info["ok"] = False``):
    ``1e-10`` in float64, ``1e-3`` in float32 (10^5-10^6 times the residuals the solver reaches,
    ``docs/lqr.md``; scipy reaches ~1e-8 on ``cond(S) = 1e10``, so the float64 bound is not looser than
    what a user accepts from scipy)."""
    return 1e-10 if jnp.dtype(dtype) == jnp.float64 else 1e-3


def _lyap_sign(Acl: Array, C: Array) -> Array:
    """``X`` with ``Acl^T X + X Acl + C = 0`` for Hurwitz ``Acl``, from the matrix sign function:
    ``sign([[Acl^T, C], [0, -Acl]]) = [[-I, 2X], [0, I]]`` (Roberts 1971). ``O(n^3)`` per step (2n x 2n
    inverses) instead of the Kronecker form's ``O(n^6)``; its rounding is removed by the outer Newton
    refinement, whose residual is exact to twice the precision."""
    n = Acl.shape[0]
    Z = jnp.block([[Acl.T, C], [jnp.zeros_like(C), -Acl]])
    Zs, _, _ = _matrix_sign(Z)
    return 0.5 * Zs[:n, n:]


def _matrix_sign(M: Array) -> tuple[Array, Array, Array]:
    """``sign(M)`` by the determinant-scaled Newton iteration ``Z <- (Z / c + c Z^{-1}) / 2``,
    ``c = |det Z|^{1/N}`` (Byers 1987).

    Stops at convergence or, once unscaled, as soon as the step stops shrinking (the rounding floor), so an
    ill-conditioned matrix does not spin to the iteration cap. Returns ``(Z, iterations, last step)``.
    """
    N = M.shape[0]
    dtype = M.dtype
    eps = jnp.finfo(dtype).eps
    tol = 10 * eps * N

    def cond(state: tuple[Array, Array, Array, Array]) -> Array:
        Z, k, delta, prev = state
        stalled = (delta < 1e-2) & (delta > 0.5 * prev)
        return (k < _SIGN_MAX_ITER) & (delta > tol) & ~stalled

    def body(state: tuple[Array, Array, Array, Array]) -> tuple[Array, Array, Array, Array]:
        Z, k, delta, _ = state
        Zi = jnp.linalg.inv(Z)
        # c from slogdet (no overflow); scaling off near convergence so the iteration settles quadratically
        _, logdet = jnp.linalg.slogdet(Z)
        c = jnp.exp(logdet / N)
        c = jnp.where(jnp.isfinite(c) & (c > 0) & (delta > 1e-2), c, 1.0)
        Zn = 0.5 * (Z / c + c * Zi)
        dn = jnp.linalg.norm(Zn - Z, 1) / jnp.maximum(jnp.linalg.norm(Zn, 1), eps)
        return Zn, k + 1, dn, delta

    inf = jnp.asarray(jnp.inf, dtype)
    return jax.lax.while_loop(cond, body, (M, jnp.asarray(0), inf, inf))[:3]


def _is_hurwitz(Acl: Array) -> Array:
    """``Acl`` Hurwitz iff ``sign(Acl) = -I``; the trace of the computed sign counts the eigenvalues
    (``#right - #left``) and, being an integer, tolerates the sign's rounding, unlike the definiteness test of a
    Lyapunov solution (ill-conditioned in float32 for lightly damped closed loops). No nonsymmetric
    eigensolver, which accelerators lack."""
    n = Acl.shape[0]
    Z, _, delta = _matrix_sign(Acl)
    return jnp.all(jnp.isfinite(Z)) & (delta < 1e-2) & (jnp.trace(Z) < 0.5 - n)


def _sign_initial(A: Array, G: Array, Qs: Array) -> tuple[Array, Array, Array]:
    """A first stabilising ``S`` from the Hamiltonian's matrix sign function (:func:`_matrix_sign`).
    Returns ``(S, iterations, last step)``."""
    n = A.shape[0]
    dtype = A.dtype
    H = jnp.block([[A, -G], [-Qs, -A.T]])
    Z, iters, delta = _matrix_sign(H)
    W11, W12 = Z[:n, :n], Z[:n, n:]
    W21, W22 = Z[n:, :n], Z[n:, n:]
    eye = jnp.eye(n, dtype=dtype)
    # (sign(H) + I) [I; S] = 0  ->  [W12; W22 + I] S = -[W11 + I; W21]
    lhs = jnp.concatenate([W12, W22 + eye], axis=0)
    rhs = -jnp.concatenate([W11 + eye, W21], axis=0)
    # least squares by QR, without lstsq's singular-value cut-off (eps * 2n * sigma_max would discard the
    # directions of a large, ill-conditioned S in float32)
    Qf, Rf = jnp.linalg.qr(lhs)
    S = jax.scipy.linalg.solve_triangular(Rf, _mm(Qf.T, rhs), lower=False)
    return (S + S.T) / 2, iters, delta


def _solve(A: Array, B: Array, Q: Array, R: Array) -> tuple[Array, Array, dict[str, Any]]:
    """Stabilising CARE solution ``S``, gain ``K`` and ``info``: sign-function start, then Newton-Kleinman
    steps against a twice-precision residual. No validation, no derivative rule."""
    dtype = A.dtype
    eps = jnp.finfo(dtype).eps
    Qs = (Q + Q.T) / 2
    R = (R + R.T) / 2
    lu_r, piv_r = jax.scipy.linalg.lu_factor(R)
    R_lu = (lu_r, piv_r, R)
    G = _mm(B, jax.scipy.linalg.lu_solve((lu_r, piv_r), B.T))
    G = (G + G.T) / 2
    # S = sigma S' with sigma = sqrt(||Q|| / ||G||) gives the Hamiltonian blocks sigma G and Q / sigma of equal
    # norm, which keeps the sign iteration's rounding balanced between the two (float32 otherwise may
    # converge to the wrong invariant subspace on badly scaled weights)
    nq, ng = jnp.linalg.norm(Qs), jnp.linalg.norm(G)
    sigma = jnp.where((nq > 0) & (ng > 0), jnp.sqrt(nq / jnp.where(ng > 0, ng, 1.0)), 1.0)
    S0, sign_iters, sign_delta = _sign_initial(A, sigma * G, Qs / sigma)
    S0 = sigma * S0

    def add(Sh: Array, Sl: Array, dS: Array) -> tuple[Array, Array]:
        dS = (dS + dS.T) / 2
        s, e = _two_sum(Sh, dS)
        return _two_sum(s, e + Sl)

    # Newton-Kleinman: (A - G S)^T dS + dS (A - G S) + F(S) = 0, S += dS, with F in twice the precision and
    # S carried as Sh + Sl, so the iteration settles at the CARE's conditioning times eps^2 instead of eps
    def cond(state: tuple[Array, Array, Array, Array, Array]) -> Array:
        Sh, _, k, dnorm, prev = state
        # stop at convergence, at the cap, or when a step no longer shrinks after the quadratic phase
        return (k < _NEWTON_MAX_ITER) & (dnorm > eps * jnp.linalg.norm(Sh)) & ((k < 3) | (dnorm < prev))

    def body(state: tuple[Array, Array, Array, Array, Array]) -> tuple[Array, Array, Array, Array, Array]:
        Sh, Sl, k, dnorm, _ = state
        F, Kh, _ = _riccati_residual_dd(A, B, Qs, R_lu, Sh, Sl)
        dS = _lyap_sign(A - _mm(B, Kh), F)
        Sh, Sl = add(Sh, Sl, dS)
        return Sh, Sl, k + 1, jnp.linalg.norm(dS), dnorm

    inf = jnp.asarray(jnp.inf, dtype)
    Sh, Sl, iters, dnorm, _ = jax.lax.while_loop(cond, body, (S0, jnp.zeros_like(S0), jnp.asarray(0), inf, inf))
    converged = dnorm <= 4 * eps * jnp.linalg.norm(Sh)
    # K from the twice-precision S (from the rounded S it would inherit S's rounding amplified by any
    # cancellation in B^T S), and the residual of S as returned (rounded): one batched evaluation
    S = Sh + Sl
    F, Kh, Kl = jax.vmap(lambda sh, sl: _riccati_residual_dd(A, B, Qs, R_lu, sh, sl))(
        jnp.stack([Sh, S]), jnp.stack([Sl, jnp.zeros_like(S)])
    )
    K = Kh[0] + Kl[0]
    residual = _scale_residual(F[1], A, Qs, S)
    stable = _is_hurwitz(A - _mm(B, K))
    finite = jnp.all(jnp.isfinite(S)) & jnp.all(jnp.isfinite(K))
    ok = finite & converged & stable & (residual <= residual_tolerance(dtype))
    info = {
        "ok": ok,
        "residual": residual,
        "converged": converged,
        "stable": stable,
        "sign_iterations": sign_iters,
        "newton_iterations": iters,
        "sign_delta": sign_delta,
    }
    return S, K, info


@jax.custom_jvp
def _care(A: Array, B: Array, Q: Array, R: Array) -> tuple[Array, Array, dict[str, Any]]:
    with jax.default_matmul_precision("highest"):
        return _solve(A, B, Q, R)


@_care.defjvp
def _care_jvp(
    primals: tuple[Array, Array, Array, Array], tangents: tuple[Array, Array, Array, Array]
) -> tuple[tuple[Array, Array, dict[str, Any]], tuple[Array, Array, dict[str, Any]]]:
    A, B, Q, R = primals
    dA, dB, dQ, dR = tangents
    S, K, info = _care(A, B, Q, R)
    with jax.default_matmul_precision("highest"):
        Rinv_Bt = jnp.linalg.solve(R, B.T)  # R^{-1} B^T  (m, n)
        Acl = A - B @ K
        # d(B R^{-1} B^T) = dB R^{-1} B^T + B R^{-1} dB^T - B R^{-1} dR R^{-1} B^T
        dG = dB @ Rinv_Bt + Rinv_Bt.T @ dB.T - Rinv_Bt.T @ dR @ Rinv_Bt
        C = dA.T @ S + S @ dA - S @ dG @ S + dQ
        dS = _lyap_kron(Acl, C)
        dS = (dS + dS.T) / 2
        # K = R^{-1} B^T S  ->  R dK + dR K = dB^T S + B^T dS
        dK = jnp.linalg.solve(R, dB.T @ S + B.T @ dS - dR @ K)
    dinfo = jax.tree_util.tree_map(
        lambda v: jnp.zeros_like(v) if jnp.issubdtype(v.dtype, jnp.inexact) else np.zeros(v.shape, jax.dtypes.float0),
        info,
    )
    return (S, K, info), (dS, dK, dinfo)


def _lqr_impl(A: Array, B: Array, Q: Array, R: Array, eigvals: bool) -> tuple[Any, Any, Any | None, Any]:
    S, K, info = _care(A, B, Q, R)
    E = jnp.linalg.eigvals(A - B @ K) if eigvals else None
    return K, S, E, info


# one compiled program per (shapes, dtype, eigvals): an eager call dispatches it once, without re-tracing
_lqr_jit = jax.jit(_lqr_impl, static_argnums=4)


def _failure_message(fn: Any, A: Array, B: Array, K: ArrayLike, info: dict[str, Any], dtype: DTypeLike) -> str:
    """The ValueError text of a failed concrete solve: which test failed, the residual, the eigenvalues."""
    K = np.asarray(K, np.float64)
    reasons = []
    if not bool(info["converged"]):
        reasons.append(f"Newton refinement did not converge in {int(info['newton_iterations'])} steps")
    if not bool(info["stable"]):
        reasons.append("the closed loop A - B K is not Hurwitz")
    tol = residual_tolerance(dtype)
    if not float(info["residual"]) <= tol:
        reasons.append(f"the scaled residual exceeds {tol:.0e} ({np.dtype(dtype).name})")
    if np.all(np.isfinite(K)):
        eig = np.linalg.eigvals(np.asarray(A, np.float64) - np.asarray(B, np.float64) @ K)
        eig_text = np.array2string(np.sort_complex(eig), precision=4, max_line_width=10**6)
    else:
        eig_text = "not available (K is not finite)"
        reasons.append("the solution is not finite")
    return (
        f"{fn}: no stabilising solution found ({'; '.join(reasons) or 'unknown'}): scaled residual "
        f"||res||_F / max(||Q||_F, ||S||_F ||A||_F) = {float(info['residual']):.3g}, eigenvalues of A - B K "
        f"= {eig_text}, {int(info['sign_iterations'])} sign-function steps. (A, B) must be stabilisable and "
        "(Q, A) detectable (no Hamiltonian eigenvalue on the imaginary axis); in float32 an ill-conditioned "
        "CARE may need float64 (jax_enable_x64)"
    )


def _poison(ok: Array, *xs: Array | None) -> tuple[Any, ...]:
    """NaN-fill the outputs of a failed traced solve, so that the default return cannot drop the failure."""
    return tuple(None if x is None else jnp.where(ok, x, jnp.asarray(jnp.nan, x.dtype)) for x in xs)


@overload
def care(A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, *, return_info: Literal[False] = False) -> Array: ...
@overload
def care(
    A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, *, return_info: Literal[True]
) -> tuple[Array, dict[str, Any]]: ...
def care(
    A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, *, return_info: bool = False
) -> Array | tuple[Array, dict[str, Any]]:
    """Stabilising solution S of the continuous algebraic Riccati equation, differentiable.

    Solves ``A^T S + S A - S B R^{-1} B^T S + Q = 0`` (scipy's ``solve_continuous_are`` convention);
    the algorithm, accuracy and failure semantics are those of :func:`lqr`.

    Args:
      A: (n, n) state matrix.
      B: (n, m) input matrix.
      Q: (n, n) symmetric positive-semidefinite state weight, ``(Q, A)`` detectable.
      R: (m, m) symmetric positive-definite input weight.
      return_info: also return the info dict described in :func:`lqr`.

    Returns:
      S (n, n), or ``(S, info)``. Under ``jit``/``vmap``/``grad`` a failed solve returns ``S`` filled with
      NaN. Differentiable w.r.t. all inputs (forward and reverse mode) by implicit differentiation.

    Raises:
      ValueError: for bad shapes, non-symmetric / indefinite weights, and -- when the inputs are
        concrete -- when the solve failed (see :func:`lqr`), with the residual and the eigenvalues.
    """
    A, B, Q, R, concrete = _check_inputs(A, B, Q, R)
    if concrete:
        K, S, _, info = _lqr_jit(A, B, Q, R, False)
        if not bool(info["ok"]):
            raise ValueError(_failure_message("care", A, B, K, jax.device_get(info), A.dtype))
    else:
        S, _, info = _care(A, B, Q, R)
        (S,) = _poison(info["ok"], S)
    return (S, info) if return_info else S


@overload
def lqr(
    A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, *, eigvals: bool = True, return_info: Literal[False] = False
) -> tuple[Array, Array, Any]: ...
@overload
def lqr(
    A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, *, eigvals: bool = True, return_info: Literal[True]
) -> tuple[Array, Array, Any, dict[str, Any]]: ...
def lqr(
    A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, *, eigvals: bool = True, return_info: bool = False
) -> tuple[Array, Array, Any] | tuple[Array, Array, Any, dict[str, Any]]:
    """Continuous-time LQR gain, python-control convention: ``K, S, E = lqr(A, B, Q, R)``.

    Minimises ``int x^T Q x + u^T R u dt`` for ``x' = A x + B u`` with ``u = -K x``; ``K = R^{-1} B^T S``
    with ``S`` the stabilising solution of the CARE ``A^T S + S A - S B R^{-1} B^T S + Q = 0``.

    Args:
      A: (n, n); B: (n, m); Q: (n, n) PSD; R: (m, m) PD. float32 or float64 (the result type).
      eigvals: compute ``E``. ``jnp.linalg.eigvals`` has no device kernel on every backend and is not
        differentiable in general; pass ``False`` inside hot jitted/graded code to get ``E = None``.
      return_info: also return the info dict (``K, S, E, info = lqr(..., return_info=True)``):
        ``ok`` (bool: all of the following), ``converged`` (the Newton refinement reached
        ``||dS||_F <= 4 eps ||S||_F``), ``stable`` (``A - B K`` Hurwitz), ``residual`` (the scaled residual
        ``||F(S)||_F / max(||Q||_F, ||S||_F ||A||_F)`` of the returned ``S``, :func:`scaled_residual`;
        ``ok`` needs it ``<= residual_tolerance(dtype)``: 1e-10 float64, 1e-3 float32),
        ``sign_iterations``, ``newton_iterations``, ``sign_delta``.

    Returns:
      K: (m, n) gain (``A - B K`` Hurwitz).
      S: (n, n) stabilising CARE solution.
      E: (n,) complex closed-loop eigenvalues of ``A - B K`` (or None).
      info: only with ``return_info``.

    Failure cannot pass unnoticed:

    * concrete inputs (an eager call): ``ValueError`` when the solve did not converge, ``A - B K`` is not
      Hurwitz, ``S``/``K`` are not finite or the scaled residual exceeds the dtype's tolerance; the message
      gives the residual and the eigenvalues of ``A - B K``.
    * traced inputs (under ``jit``, ``vmap``, ``grad``): nothing can be raised, so a failed solve returns
      ``K``, ``S`` and ``E`` **filled with NaN** (per batch element under ``vmap``); any cost or trajectory
      computed from them is NaN. ``info["ok"]`` (with ``return_info=True``) gives the flag itself.

    Algorithm (no Schur/QZ decomposition, which JAX lacks on accelerators):

    1. start: the matrix sign function of the Hamiltonian ``[[A, -s G], [-Q / s, -A^T]]``,
       ``G = B R^{-1} B^T``, ``s = sqrt(||Q|| / ||G||)``, by the determinant-scaled Newton iteration; ``S``
       spans ``ker(sign(H) + I)`` (Byers 1987), read off by QR least squares.
    2. Newton-Kleinman steps ``(A - G S)^T dS + dS (A - G S) + F(S) = 0``, ``S += dS`` (Kleinman 1968), each
       Lyapunov equation solved by the sign function of ``[[Acl^T, F], [0, -Acl]]`` (``O(n^3)``), until
       ``||dS|| <= eps ||S||`` (at most 30 steps). The residual ``F(S)`` is evaluated in twice the working
       precision by error-free transformations (TwoSum / TwoProduct, Ogita-Rump-Oishi Dot2) and ``S`` is
       carried as an unevaluated sum of two floats: mixed-precision iterative refinement without a wider
       float type, so the result is limited by the CARE's conditioning times ``eps^2``, not ``eps``. ``K`` is
       formed from that ``S`` in the same twice precision, then rounded.
    3. checks: ``A - B K`` Hurwitz by the trace of its matrix sign (``= -n``), the residual of the rounded
       ``S`` against :func:`residual_tolerance`.

    Accuracy (``docs/lqr.md``; reference python-control / scipy in float64 on the same, for float32 the
    float32-rounded, data): float64: K relative error ~1e-14, scaled residual ~1e-16, also on the
    ill-conditioned family (n = 12, cond(S) >= 2.6e11) where scipy's residual is up to 1.4e-9.
    float32: K relative error median 2.5e-8, max 3.8e-8 on 50 random systems (n = 4..12, m = 1..3) and
    max 4.7e-8 on a 1000-system vmapped batch (n = 8, m = 2), i.e. float32 rounding of the exact gain. A
    float32 CARE with cond(S) >~ 1e8 (2 of the 50, none of the 1000, all of the ill-conditioned family) is
    beyond float32 and fails the refinement: it raises / returns NaN; enable ``jax_enable_x64`` for it.

    ``K`` and ``S`` are differentiable w.r.t. ``A, B, Q, R`` (implicit differentiation of the CARE,
    ``jax.custom_jvp``; ``jax.grad`` and ``jax.jvp`` both work, no iteration is differentiated).
    Concrete calls run one compiled program per shape/dtype (cached), so an eager call does not re-trace.
    """
    A, B, Q, R, concrete = _check_inputs(A, B, Q, R)
    if concrete:
        K, S, E, info = _lqr_jit(A, B, Q, R, bool(eigvals))
        if not bool(info["ok"]):
            raise ValueError(_failure_message("lqr", A, B, K, jax.device_get(info), A.dtype))
    else:
        K, S, E, info = _lqr_impl(A, B, Q, R, bool(eigvals))
        K, S, E = _poison(info["ok"], K, S, E)
    return (K, S, E, info) if return_info else (K, S, E)


def brunovsky(orders: Sequence[int], dtype: DTypeLike | None = None) -> tuple[Array, Array]:
    """Brunovsky controller form: block-diagonal integrator chains of the given orders.

    For ``orders = (r_1, ..., r_m)`` returns ``A_c (n, n)``, ``B_c (n, m)`` with ``n = sum r_i``;
    block ``i`` is the chain ``z_1' = z_2, ..., z_{r_i}' = v_i`` (state ordered chain by chain, each
    chain from the output up to its ``(r_i - 1)``-th derivative), as in the error coordinates (3.45)
    (orders 6, 6, 2, 2) and (4.27) (orders 4, 4, 2).
    """
    orders = [int(r) for r in orders]
    if not orders or any(r < 1 for r in orders):
        raise ValueError(f"orders = {orders} is invalid: orders must be a non-empty list of ints >= 1")
    dtype = jnp.result_type(float) if dtype is None else dtype
    n, m = sum(orders), len(orders)
    A = np.zeros((n, n))
    B = np.zeros((n, m))
    i0 = 0
    for j, r in enumerate(orders):
        for k in range(r - 1):
            A[i0 + k, i0 + k + 1] = 1.0
        B[i0 + r - 1, j] = 1.0
        i0 += r
    return jnp.asarray(A, dtype), jnp.asarray(B, dtype)


# ----------------------------------------------------------------------------------------------
# test problems: the families on which the accuracy quoted in :func:`lqr` is measured


def random_system(rng: np.random.Generator, n: int, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, Q, R)`` (NumPy, float64) of a random, generically controllable and often open-loop unstable
    system of order ``n`` with ``m`` inputs and positive definite weights, drawn from ``rng``."""
    A = rng.normal(size=(n, n))
    B = rng.normal(size=(n, m))
    M = rng.normal(size=(n, n))
    Q = M @ M.T / n + 0.01 * np.eye(n)
    N = rng.normal(size=(m, m))
    R = N @ N.T / m + 0.1 * np.eye(m)
    return A, B, Q, R


def ill_conditioned_system(
    seed: int, n: int = 12, m: int = 2, span: float = 2.5
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A :func:`random_system` (drawn with seed ``1000 + seed``) in coordinates ``x = T z`` with
    ``cond(T) = 10^(2 span)`` and random orthogonal factors, so no diagonal balancing undoes it: ``cond(S)``
    grows by about ``cond(T)^2`` (1e10 for ``span = 2.5``)."""
    rng = np.random.default_rng(1000 + seed)
    A, B, Q, R = random_system(rng, n, m)
    U = np.linalg.qr(rng.normal(size=(n, n)))[0]
    V = np.linalg.qr(rng.normal(size=(n, n)))[0]
    T = U @ np.diag(np.logspace(-span, span, n)) @ V.T
    Ti = np.linalg.inv(T)
    Qz = T.T @ Q @ T
    return Ti @ A @ T, Ti @ B, (Qz + Qz.T) / 2, R
