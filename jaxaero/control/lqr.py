"""Linear-quadratic regulator with a differentiable continuous-time algebraic Riccati solver, in pure JAX.

The QSF controllers of Chapters 3-4 reduce the tracking error to LTI Brunovsky chains
``z~' = (A_c - B_c K) z~`` ((3.48), (4.29)); their gains are LQR gains on those chains (Section 3.2:
``Q = blockdiag(Q_1, Q_2, Q_3, Q_4)``, ``R = 0.1 I_4``; Section 4.3.3). This module computes them on
any JAX backend, under ``jit`` and ``vmap``, and differentiably, so LQR weights can be tuned by gradient
through closed-loop rollouts (``jaxaero.studies.tuning``).

Conventions follow python-control / scipy:

* CARE: ``A^T S + S A - S B R^{-1} B^T S + Q = 0`` with ``S = S^T >= 0`` the stabilising solution.
* ``K = R^{-1} B^T S``, the control law is ``u = -K x`` and ``A - B K`` is Hurwitz.
  (The thesis writes ``A_c + B_c K`` Hurwitz in (4.29); the QSF API of issue 3 uses the LQR sign,
  ``v = y_d^(r) - K z~``, i.e. the python-control ``K`` returned here.)
* ``E`` are the closed-loop eigenvalues ``eig(A - B K)``.

Algorithms (no LAPACK Schur/QZ, which JAX lacks on accelerators):

* Forward solve: the matrix sign function of the Hamiltonian
  ``H = [[A, -B R^{-1} B^T], [-Q, -A^T]]`` by the scaled Newton iteration
  ``Z <- (Z / c + c Z^{-1}) / 2`` with determinant scaling ``c = |det Z|^{1/2n}``; the stabilising
  ``S`` spans ``ker(sign(H) + I)`` and is read off by least squares (Byers 1987; Gardiner & Laub 1986).
  The result is then polished by Newton-Kleinman steps (one Lyapunov solve each), which brings the
  Riccati residual to rounding level.
* Lyapunov solves ``A^T X + X A + C = 0`` (:func:`lyap`) by the Kronecker form
  ``(I (x) A^T + A^T (x) I) vec X = -vec C`` -- exact, transposable, ``O(n^6)`` flops; meant for the
  small systems of this library (n <= ~40; the SLS chains have n = 16).
* Derivatives: implicit differentiation of the Riccati equation (``jax.custom_jvp``). With
  ``A_cl = A - B K``, the tangent ``dS`` solves the Lyapunov equation
  ``A_cl^T dS + dS A_cl + dA^T S + S dA - S (dB R^{-1} B^T + B R^{-1} dB^T
  - B R^{-1} dR R^{-1} B^T) S + dQ = 0``.
  The tangent map is linear in the tangents with primal-only coefficients, so JAX transposes it for
  reverse mode: ``jax.grad`` works as well as ``jax.jvp``; no iteration is differentiated.

Failure is reported, never a silent NaN: on concrete inputs :func:`care` raises ``ValueError`` when
``(A, B)`` is not stabilisable / ``(Q, A)`` not detectable (Hamiltonian eigenvalues on the imaginary
axis) or the result does not stabilise; under ``jit`` use ``care(..., return_info=True)`` (or
``lqr(..., return_info=True)``) whose ``info["ok"]`` flag says whether the solution is valid.
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero._pytree import is_concrete

__all__ = ["lqr", "care", "lyap", "brunovsky", "care_residual"]

Array = jax.Array

_SIGN_MAX_ITER = 100
_NEWTON_STEPS = 2


# ----------------------------------------------------------------------------------------------
# input checks


def _check_inputs(A, B, Q, R):
    A, B, Q, R = (jnp.asarray(M) for M in (A, B, Q, R))
    dtype = jnp.result_type(A, B, Q, R, float)
    A, B, Q, R = (M.astype(dtype) for M in (A, B, Q, R))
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
    if is_concrete((Q, R)):
        Qn, Rn = np.asarray(Q), np.asarray(R)
        if not np.all(np.isfinite(Qn)) or np.max(np.abs(Qn - Qn.T)) > 1e-8 * max(1.0, np.max(np.abs(Qn))):
            raise ValueError("Q is invalid: Q must be finite and symmetric")
        if np.min(np.linalg.eigvalsh((Qn + Qn.T) / 2)) < -1e-10 * max(1.0, np.max(np.abs(Qn))):
            raise ValueError("Q is invalid: Q must be positive semidefinite")
        if not np.all(np.isfinite(Rn)) or np.max(np.abs(Rn - Rn.T)) > 1e-8 * max(1.0, np.max(np.abs(Rn))):
            raise ValueError("R is invalid: R must be finite and symmetric")
        if np.min(np.linalg.eigvalsh((Rn + Rn.T) / 2)) <= 0:
            raise ValueError("R is invalid: R must be positive definite")
    return A, B, Q, R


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


def lyap(A: Array, Q: Array) -> Array:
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
        raise ValueError("lyap: the solution is not finite: A must have no eigenvalues with lambda_i + "
                         "lambda_j = 0 (no zero or imaginary-axis eigenvalue pair) and A, Q must be finite")
    return X


# ----------------------------------------------------------------------------------------------
# Riccati


def care_residual(A, B, Q, R, S) -> Array:
    """The Riccati residual ``A^T S + S A - S B R^{-1} B^T S + Q`` (n, n)."""
    G = B @ jnp.linalg.solve(R, B.T)
    return A.T @ S + S @ A - S @ G @ S + Q


@jax.jit  # cached per shape/dtype, so eager calls do not re-trace the iteration
def _sign_solve(A, B, Q, R):
    """Stabilising CARE solution by the Hamiltonian matrix sign function, plus Newton-Kleinman polish.

    Returns ``(S, info)``; no input validation, no derivative rule.
    """
    n = A.shape[0]
    dtype = A.dtype
    G = B @ jnp.linalg.solve(R, B.T)
    G = (G + G.T) / 2
    Qs = (Q + Q.T) / 2
    H = jnp.block([[A, -G], [-Qs, -A.T]])
    eps = jnp.finfo(dtype).eps
    tol = 100 * eps * 2 * n

    def cond(state):
        Z, k, delta = state
        return (k < _SIGN_MAX_ITER) & (delta > tol)

    def body(state):
        Z, k, _ = state
        Zi = jnp.linalg.inv(Z)
        # determinant scaling (Byers): c = |det Z|^(1/N); computed from slogdet to avoid overflow
        _, logdet = jnp.linalg.slogdet(Z)
        c = jnp.exp(logdet / (2 * n))
        c = jnp.where(jnp.isfinite(c) & (c > 0), c, 1.0)
        # switch scaling off once near convergence so the iteration settles quadratically
        c = jnp.where(k < 20, c, 1.0)
        Zn = 0.5 * (Z / c + c * Zi)
        delta = jnp.linalg.norm(Zn - Z, 1) / jnp.maximum(jnp.linalg.norm(Zn, 1), eps)
        return Zn, k + 1, delta

    Z, iters, delta = jax.lax.while_loop(cond, body, (H, jnp.asarray(0), jnp.asarray(jnp.inf, dtype)))
    # one unscaled step more, for the last digits
    Z = 0.5 * (Z + jnp.linalg.inv(Z))
    W11, W12 = Z[:n, :n], Z[:n, n:]
    W21, W22 = Z[n:, :n], Z[n:, n:]
    eye = jnp.eye(n, dtype=dtype)
    # (sign(H) + I) [I; S] = 0  ->  [W12; W22 + I] S = -[W11 + I; W21]
    lhs = jnp.concatenate([W12, W22 + eye], axis=0)
    rhs = -jnp.concatenate([W11 + eye, W21], axis=0)
    S = jnp.linalg.lstsq(lhs, rhs)[0]
    S = (S + S.T) / 2

    # Newton-Kleinman polish: (A - G S_k)^T S_{k+1} + S_{k+1} (A - G S_k) + Q + S_k G S_k = 0
    def newton(S, _):
        Acl = A - G @ S
        Sn = _lyap_kron(Acl, Qs + S @ G @ S)
        Sn = (Sn + Sn.T) / 2
        # keep the sign-function result where a polishing step would not be finite
        Sn = jnp.where(jnp.all(jnp.isfinite(Sn)), Sn, S)
        return Sn, None

    S, _ = jax.lax.scan(newton, S, None, length=_NEWTON_STEPS)
    res = care_residual(A, B, Qs, R, S)
    scale = jnp.linalg.norm(Qs, 1) + jnp.linalg.norm(A, 1) * jnp.linalg.norm(S, 1) + \
        jnp.linalg.norm(S, 1) ** 2 * jnp.linalg.norm(G, 1) + eps
    rel_res = jnp.linalg.norm(res, 1) / scale
    # stabilising iff A - G S Hurwitz; check without a nonsymmetric eigensolver: the Lyapunov
    # equation Acl^T P + P Acl + I = 0 has a positive-definite solution iff Acl is Hurwitz
    Acl = A - G @ S
    P = _lyap_kron(Acl, eye)
    P = (P + P.T) / 2
    min_eig_P = jnp.min(jnp.linalg.eigvalsh(P))
    finite = jnp.all(jnp.isfinite(S))
    ok = finite & (rel_res < jnp.sqrt(eps)) & (min_eig_P > 0) & (iters < _SIGN_MAX_ITER)
    info = {"ok": ok, "iterations": iters, "residual": rel_res, "sign_delta": delta}
    return S, info


@jax.custom_jvp
def _care(A, B, Q, R):
    return _sign_solve(A, B, Q, R)


@_care.defjvp
def _care_jvp(primals, tangents):
    A, B, Q, R = primals
    dA, dB, dQ, dR = tangents
    S, info = _care(A, B, Q, R)
    Rinv_Bt = jnp.linalg.solve(R, B.T)          # R^{-1} B^T  (m, n)
    Acl = A - B @ (Rinv_Bt @ S)
    # d(B R^{-1} B^T) = dB R^{-1} B^T + B R^{-1} dB^T - B R^{-1} dR R^{-1} B^T
    dG = dB @ Rinv_Bt + Rinv_Bt.T @ dB.T - Rinv_Bt.T @ dR @ Rinv_Bt
    C = dA.T @ S + S @ dA - S @ dG @ S + dQ
    dS = _lyap_kron(Acl, C)
    dS = (dS + dS.T) / 2
    dinfo = jax.tree_util.tree_map(
        lambda v: jnp.zeros_like(v) if jnp.issubdtype(v.dtype, jnp.inexact)
        else np.zeros(v.shape, jax.dtypes.float0), info)
    return (S, info), (dS, dinfo)


def care(A, B, Q, R, *, return_info: bool = False):
    """Stabilising solution S of the continuous algebraic Riccati equation, differentiable.

    Solves ``A^T S + S A - S B R^{-1} B^T S + Q = 0`` (scipy's ``solve_continuous_are`` convention).

    Args:
      A: (n, n) state matrix.
      B: (n, m) input matrix.
      Q: (n, n) symmetric positive-semidefinite state weight, ``(Q, A)`` detectable.
      R: (m, m) symmetric positive-definite input weight.
      return_info: also return a dict with ``ok`` (bool: converged, small residual and ``A - B K``
        Hurwitz), ``iterations`` (sign-function steps), ``residual`` (relative Riccati residual).

    Returns:
      S (n, n), or ``(S, info)``. Differentiable w.r.t. all inputs (forward and reverse mode) by
      implicit differentiation; works under ``jit`` and ``vmap`` on any backend.

    Raises:
      ValueError: for bad shapes, non-symmetric / indefinite weights, and -- when the inputs are
        concrete -- when no stabilising solution was found (``(A, B)`` not stabilisable or
        ``(Q, A)`` not detectable).
    """
    A, B, Q, R = _check_inputs(A, B, Q, R)
    S, info = _care(A, B, Q, R)
    if is_concrete(info["ok"]) and not bool(info["ok"]):
        raise ValueError(
            "care: no stabilising solution (relative residual "
            f"{float(info['residual']):.3g}, {int(info['iterations'])} sign iterations): (A, B) must be "
            "stabilisable and (Q, A) detectable (no Hamiltonian eigenvalue on the imaginary axis)")
    return (S, info) if return_info else S


def lqr(A, B, Q, R, *, eigvals: bool = True, return_info: bool = False):
    """Continuous-time LQR gain, python-control convention: ``K, S, E = lqr(A, B, Q, R)``.

    Minimises ``int x^T Q x + u^T R u dt`` for ``x' = A x + B u`` with ``u = -K x``.

    Args:
      A: (n, n); B: (n, m); Q: (n, n) PSD; R: (m, m) PD.
      eigvals: compute ``E``. ``jnp.linalg.eigvals`` has no device kernel (on GPU JAX runs LAPACK on
        the host) and is not differentiable in general; pass ``False`` inside hot jitted/graded code to
        get ``E = None``.
      return_info: also return :func:`care`'s info dict (``K, S, E, info = lqr(..., return_info=True)``).

    Returns:
      K: (m, n) gain ``R^{-1} B^T S`` (``A - B K`` Hurwitz).
      S: (n, n) stabilising CARE solution (:func:`care`).
      E: (n,) complex closed-loop eigenvalues of ``A - B K`` (or None).
      info: only with ``return_info``: ``ok`` (bool), ``iterations``, ``residual`` (see :func:`care`).

    Failure: on concrete inputs a CARE without a stabilising solution raises ``ValueError`` (as
    :func:`care`). Under ``jit``/``vmap``/``grad`` nothing can be raised and the default 3-tuple carries
    no flag (``K`` may then be a non-stabilising gain): pass ``return_info=True`` and check
    ``info["ok"]``, exactly as with ``care(..., return_info=True)``.

    ``K`` and ``S`` are differentiable w.r.t. ``A, B, Q, R`` (implicit differentiation of the CARE).
    """
    A, B, Q, R = _check_inputs(A, B, Q, R)
    S, info = care(A, B, Q, R, return_info=True)
    K = jnp.linalg.solve(R, B.T @ S)
    E = jnp.linalg.eigvals(A - B @ K) if eigvals else None
    return (K, S, E, info) if return_info else (K, S, E)


def brunovsky(orders: Sequence[int], dtype=None) -> tuple[Array, Array]:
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
