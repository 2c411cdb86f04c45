"""The Quasi-Static Feedback Algorithm (QSFA, Section 3.1.1) for any control-affine system.

Given JAX functions ``f(x) (n,)``, ``g(x) (n, m)`` and ``h(x) (m,)`` of ``xdot = f + g u``, ``y = h``,
:func:`qsfa` finds, by itself and numerically at a nominal point ``x0``:

* Step 0: the index vector ``r<0>`` (``L_g L_f^k h_i == 0`` near ``x0`` for ``k < r_i - 1``), the decoupling
  matrix ``D<0>`` (3.3), its rank ``s<0>``, and splits the rows into the first ``s<0>`` independent ones
  (``y~<0>``, assigned the auxiliary input ``v1``) and the dependent ones (``y^<0>``), (3.4)-(3.7).
* Step 1: the dependent outputs are differentiated further along the flow with ``u`` eliminated through
  (3.6) and the auxiliary-input chain ``v1, v1', ...`` entering as in (3.8): a derivative whose
  ``u``-coefficient lies in the row space of ``D~<0>`` is re-expressed through ``v1`` and differentiated
  again; the first order at which it becomes independent gives ``r<1>`` and ``D<1>`` (3.10)-(3.13),
  with rank ``s<1>``.
* It stops when ``s<0> + s<1> = m``, returning the quasi-static feedback ``u = Phi(x, v1, ..., v1^(K), v2)``
  through the final decoupling matrix ``D°`` of (3.18): ``v = a~(x, v1, ...) + D° u``.

If ``s<0> = m`` the system is statically input-output linearizable and the result is ordinary
input-output linearization ``u = D<0>^-1 (v - L_f^r h)``. If the dependent rows never become independent
(up to ``max_order``) or a third step would be needed, :class:`QSFAError` names the step and the rank seen.

How the derivatives are computed (exact, no symbolic algebra)
-------------------------------------------------------------
Eliminating ``u`` through the independent rows ``D~ u = v1 - a~`` is the same as substituting the
particular solution ``u*(x, v1) = D~^T (D~ D~^T)^-1 (v1 - a~(x))``: a dependent derivative's ``u``-coefficient
``c`` lies in the row space of ``D~`` exactly when ``c (I - D~^+ D~) = 0``, so ``c u = c u*`` for every
admissible ``u``. Every dependent derivative is therefore a Lie derivative along the extended field
``F(x, v1) = f(x) + g(x) u*(x, v1)`` with ``v1`` driven by its own chain. Those derivatives are the Taylor
coefficients of ``y(t) = h(x(t))`` for ``x' = F(x, v1(t))``, which Taylor mode (``jax.experimental.jet``)
propagates in one pass per order (:func:`jaxaero.control.lie.flow_taylor`); the last, ``u``-dependent
derivative is one forward-mode linearisation of that map along ``f``, the columns of ``g`` and the
shifted chain. This keeps the traced graph polynomial in the order (a nested-jvp of the same quantities
grows exponentially; see ``benchmarks/bench_qsf.py``).

The feedback itself does not differentiate ``F`` (whose ``u*`` carries ``a~``, ``D~`` and a matrix inverse
through every order): :meth:`QuasiStaticFeedback.series_u` solves the admissible input's Taylor
coefficients order by order from the step-0 rows and propagates only ``f``, ``g`` and ``L_f^(r-1) h`` (the
same derivatives where the feedback reads them; 2.2x fewer flops on the SLS). ``F`` and :meth:`series_w`
remain the definition, used by the linearised fallback and the tests.

Numerical rank: singular values above ``tol * max(1, sigma_max)`` count (``tol`` defaults to ``1e-9`` in
float64 and ``1e-4`` in float32). "Identically zero near x0" is decided at ``x0`` and at ``n_probe``
random points within ``probe_radius`` of it (and random auxiliary inputs), so a coefficient that
vanishes only at ``x0`` (as ``D<0>`` rows 1-2 of the SLS do at hover) is not mistaken for zero.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import jet
from jax.typing import ArrayLike

from jaxaero.control import lie
from jaxaero.jaxpr import compact, numpy_version

__all__ = ["qsfa", "QSFAError", "QSFAStructure", "QSFAStep", "QuasiStaticFeedback", "small_inv"]


class QSFAError(RuntimeError):
    """The QSFA could not finish: the message names the step and the rank it saw."""


@dataclasses.dataclass(frozen=True)
class QSFAStep:
    """One step of the algorithm.

    Attributes:
      index: step number k.
      outputs: output indices considered at this step.
      orders: r<k>: for step 0 the relative orders of all outputs; for step 1 the number of further
        derivatives of each dependent output ``y^<0>_j`` until ``u`` appears independently.
      rank: s<k>.
      independent: output indices whose rows were taken as new auxiliary inputs.
      dependent: output indices carried to the next step.
      D: the decoupling matrix of this step at the nominal point (rows in ``outputs`` order).
    """

    index: int
    outputs: tuple
    orders: tuple
    rank: int
    independent: tuple
    dependent: tuple
    D: np.ndarray


@dataclasses.dataclass(frozen=True)
class QSFAStructure:
    """What the QSFA found.

    Attributes:
      steps: the :class:`QSFAStep` s.
      v: the auxiliary inputs in order, as ``(output index, derivative order)`` pairs, e.g. for the
        SLS ``((2, 2), (3, 2), (0, 6), (1, 6))`` = ``(y3'', y4'', y1^(6), y2^(6))``.
      chain_order: ``K`` such that the feedback needs ``v1, v1', ..., v1^(K)``.
      D_final: the final decoupling matrix D° at the nominal point, rows in ``v`` order.
      tol: the numerical-rank tolerance used.
      notes: warnings (e.g. a coefficient that vanishes at x0 but not near it).
    """

    steps: tuple
    v: tuple
    chain_order: int
    D_final: np.ndarray
    tol: float
    notes: tuple = ()

    @property
    def r(self) -> tuple:
        return tuple(s.orders for s in self.steps)

    @property
    def s(self) -> tuple:
        return tuple(s.rank for s in self.steps)

    @property
    def static(self) -> bool:
        """True if the system is statically input-output linearizable (one step)."""
        return len(self.steps) == 1

    def __str__(self) -> str:
        names = [f"y{i + 1}" + ("''" if o == 2 else (f"^({o})" if o != 1 else "'")) for i, o in self.v]
        lines = ["QSFA structure:"]
        for st in self.steps:
            lines.append(
                f"  step {st.index}: r<{st.index}> = {list(st.orders)} over outputs "
                f"{[i + 1 for i in st.outputs]}, s<{st.index}> = {st.rank}, independent rows "
                f"{[i + 1 for i in st.independent]}"
            )
        lines.append(f"  v = ({', '.join(names)}); feedback needs v1 .. v1^({self.chain_order})")
        lines.append(f"  rank D° at x0 = {np.linalg.matrix_rank(self.D_final)} of {self.D_final.shape[0]}")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def small_inv(M: jax.Array) -> jax.Array:
    """Inverse of a small symmetric positive definite matrix by unrolled Gauss-Jordan (no pivoting).

    Written with elementary operations only so that Taylor mode (jet) can propagate through it
    (``jnp.linalg`` has no jet rules). Intended for the ``s x s`` Gram matrix ``D~ D~^T`` (s <= m).
    """
    n = M.shape[0]
    A = [M[i] for i in range(n)]  # rows as a Python list: no scatter (no jet rule)
    Inv = [jnp.eye(n, dtype=M.dtype)[i] for i in range(n)]
    for i in range(n):
        piv = A[i][i]
        A[i], Inv[i] = A[i] / piv, Inv[i] / piv
        for j in range(n):
            if j != i:
                fac = A[j][i]
                A[j], Inv[j] = A[j] - fac * A[i], Inv[j] - fac * Inv[i]
    return jnp.stack(Inv)


def _project_null(D: jax.Array, Gi: jax.Array, z: jax.Array) -> jax.Array:
    """``(I - D^T (D D^T)^-1 D) z`` with ``Gi = (D D^T)^-1``: the component of ``z`` in the null space of ``D``."""
    return z - D.T @ (Gi @ (D @ z))


def _rank(M: np.ndarray, tol: float) -> int:
    if M.size == 0:
        return 0
    sv = np.linalg.svd(np.asarray(M, dtype=np.float64), compute_uv=False)
    return int(np.sum(sv > tol * max(1.0, sv[0] if sv.size else 0.0)))


def _greedy_rows(rows: np.ndarray, base: np.ndarray, tol: float) -> list:
    """Indices of rows that, taken in order, each increase the rank of ``[base; chosen]``."""
    chosen = []
    cur = base.copy()
    r0 = _rank(cur, tol) if cur.size else 0
    for i, row in enumerate(rows):
        cand = np.vstack([cur, row[None]]) if cur.size else row[None]
        r = _rank(cand, tol)
        if r > r0:
            chosen.append(i)
            cur, r0 = cand, r
    return chosen


class QuasiStaticFeedback:
    """The feedback computed by :func:`qsfa` (do not construct directly).

    Call conventions (``s0 = s<0>``, ``s1 = s<1>``, ``K = structure.chain_order``):

    * ``V``: ``(s0, K + 1)``, ``V[:, k] = v1^(k)`` (derivatives of the step-0 auxiliary inputs),
    * ``v2``: ``(s1,)`` the step-1 auxiliary inputs,
    * ``feedback(x, V, v2) -> u (m,)``,
    * ``evaluate(x, V) -> (Y, a, D)``: output derivatives ``Y (m, order + 1)`` consistent with the
      QSF (``Y[i, k] = y_i^(k)`` for every order that does not involve ``u``), and ``v = a + D u``.
    For a static system ``V`` is ``(m, 1)`` and ``v2`` is empty.
    """

    def __init__(
        self,
        f: Callable[[jax.Array], jax.Array],
        g: Callable[[jax.Array], jax.Array],
        h: Callable[[jax.Array], jax.Array],
        structure: QSFAStructure,
        I0: Sequence[int],
        J0: Sequence[int],
        r0: Sequence[int],
        k1: Sequence[int],
        I1: Sequence[int],
        E: Optional[ArrayLike] = None,
        affine_exact: bool = True,
    ) -> None:
        self.f, self.g, self.h = f, g, h
        self.structure = structure
        self._I0, self._J0, self._r0, self._k1, self._I1 = list(I0), list(J0), list(r0), list(k1), list(I1)
        self.m = len(r0)
        self._cache: dict = {}
        #: (m, m - s0) orthonormal basis of the null space of D~<0>(x0); N(x) = P(x) E spans null D~(x)
        self._E = None if E is None else np.asarray(E)
        #: True: the dependent outputs' lower derivatives do not depend on the null-space input near x0
        #: (checked by the QSFA), so the final rows are read off exactly from w-perturbed series
        self.affine_exact = affine_exact
        # highest output derivative that does not involve u: y_i^(r_i - 1) for step-0 rows and
        # y_j^(r_j + k_j - 1) for the dependent rows (their next derivative is the u-dependent one)
        self.order = max(
            [r0[i] - 1 for i in range(len(r0))] + [r0[j] + k1[n] - 1 for n, j in enumerate(J0) if n < len(k1)] + [1]
        )

    # -- step 0 pieces (nested jvp: orders are small) ------------------------------------------
    def step0_terms(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``(a~ (s0,), D~ (s0, m))`` of the independent step-0 rows at ``x``."""
        a, D = [], []
        for i in self._I0:
            hi = lambda z, i=i: self.h(z)[i]
            a.append(lie.lie_derivative(hi, self.f, self._r0[i])(x))
            D.append(lie.LgLf(lambda z, hi=hi: jnp.atleast_1d(hi(z)), self.f, self.g, self._r0[i] - 1)(x)[0])
        return jnp.stack(a), jnp.stack(D)

    def particular_input(self, x: jax.Array, v1: jax.Array) -> jax.Array:
        """``u*(x, v1) = D~^T (D~ D~^T)^-1 (v1 - a~(x))``: the input component fixed by the step-0 rows."""
        a, D = self.step0_terms(x)
        return D.T @ (small_inv(D @ D.T) @ (v1 - a))

    def extended_field(self, x: jax.Array, v1: jax.Array) -> jax.Array:
        """``F(x, v1) = f(x) + g(x) u*(x, v1)``: the field along which dependent outputs are differentiated."""
        return self.f(x) + self.g(x) @ self.particular_input(x, v1)

    def null_basis(self, x: jax.Array) -> jax.Array:
        """``N(x) = (I - D~^+ D~)(x) E`` (m, m - s0): a smooth basis of the null space of ``D~<0>(x)`` near x0."""
        _, D = self.step0_terms(x)
        return _project_null(D, small_inv(D @ D.T), jnp.asarray(self._E, D.dtype))

    def field_w(self, x: jax.Array, vw: jax.Array) -> jax.Array:
        """``F_w(x, v1, w) = f(x) + g(x) (u*(x, v1) + N(x) w)`` with ``vw = [v1, w]``.

        Every admissible input (one satisfying the step-0 rows ``D~ u = v1 - a~``) is ``u* + N w``.
        """
        s0 = len(self._I0)
        v1, w = vw[:s0], vw[s0:]
        a, D = self.step0_terms(x)
        Gi = small_inv(D @ D.T)
        ustar = D.T @ (Gi @ (v1 - a))
        # project E w (a vector), not E: this field is differentiated six times by Taylor mode
        Nw = _project_null(D, Gi, jnp.asarray(self._E, D.dtype) @ w)
        return self.f(x) + self.g(x) @ (ustar + Nw)

    def series_w(self, x: jax.Array, V: jax.Array, w: jax.Array, order: int) -> jax.Array:
        """``Y (m, order + 1)``: output derivatives along ``x' = F_w(x, v1(t), w)`` with constant ``w``."""
        return self.series_w_fn(x, V, w, order)(x, V, w)

    def series_w_fn(self, x: jax.Array, V: jax.Array, w: jax.Array, order: int) -> Callable[..., jax.Array]:
        """The compacted function behind :meth:`series_w` for arguments shaped like ``(x, V, w)``."""
        vw = jax.ShapeDtypeStruct((V.shape[0] + w.shape[0],), jnp.result_type(V, w))  # shape only
        Fw = self._compacted("Fw", self.field_w, x, vw)
        hc = self._compacted("h", lambda z: jnp.atleast_1d(self.h(z)), x)

        def series(xx, VV, ww):
            zw = jnp.zeros_like(ww)
            Vs = [jnp.concatenate([VV[:, k], ww if k == 0 else zw]) for k in range(VV.shape[1])]
            if len(Vs) < order:  # the chain's missing higher derivatives are zero, w is constant
                Vs += [jnp.zeros_like(Vs[0])] * (order - len(Vs))
            xs = lie.flow_taylor(Fw, xx, order, Vs)
            return jnp.stack(lie.jet_along(hc, xs), axis=-1)

        return self._compacted(f"series_w{order}", series, x, V, w)

    def phi_terms(self, x: jax.Array) -> jax.Array:
        """``phi (s0,)``: ``phi_i = L_f^(r_i - 1) h_i`` for the independent step-0 rows, i.e. ``y_i^(r_i - 1)``
        (no input appears in it), so that ``y_i^(r_i) = d/dt phi_i(x(t))``."""
        return jnp.stack(
            [lie.lie_derivative(lambda z, i=i: self.h(z)[i], self.f, self._r0[i] - 1)(x) for i in self._I0]
        )

    def series_u(self, x: jax.Array, V: jax.Array, w: jax.Array, order: int) -> jax.Array:
        """``Y (m, order + 1)``: output derivatives along an admissible input solved order by order.

        Same role as :meth:`series_w` and the same values for every derivative that the feedback reads
        (see :meth:`series_u_fn`), at less than half the cost."""
        return self.series_u_fn(x, V, w, order)(x, V, w)

    def series_u_fn(self, x: jax.Array, V: jax.Array, w: jax.Array, order: int) -> Callable[..., jax.Array]:
        """The compacted function behind :meth:`series_u` for arguments shaped like ``(x, V, w)``.

        Instead of differentiating the closed-loop field ``F_w = f + g (u* + N w)`` -- whose ``u*`` holds
        the step-0 terms ``a~ = L_f^r h``, ``D~ = L_g L_f^(r-1) h`` and a matrix inverse, all carried through
        Taylor mode -- the input's Taylor coefficients are solved for one order at a time. With
        ``x(t) = sum X_k t^k / k!`` and ``u(t) = sum U_k t^k / k!`` on ``x' = f(x) + g(x) u``:

        * ``X_(k+1) = f^(k) + sum_(j=0..k) C(k, j) g^(j) U_(k-j)`` (derivatives of ``f(x(t))``, ``g(x(t))``
          by one jet each of the plain model functions),
        * the step-0 rows ``y_i^(r_i) = v1_i(t)`` read ``phi^(k+1) = v1^(k)`` with ``phi = L_f^(r-1) h_I``;
          ``phi^(k+1)`` is affine in ``U_k`` with the matrix ``D~(x)`` (``U_k`` enters ``X_(k+1)`` through
          ``g(x)``), so with ``q`` its value for ``U_k = 0``: ``U_k = D~^+ (v1^(k) - q) + [k = 0] N(x) w``.

        Every input series solved this way is admissible (the step-0 rows hold along it) and has null
        component ``w`` at ``t = 0``. The dependent outputs' derivatives up to their order ``rho_j`` depend
        only on ``x``, the chain and that ``w`` (below ``rho_j`` not on ``w`` at all: the premise the QSFA
        checks), so they equal :meth:`series_w` 's; higher derivatives of other rows depend on the input
        path and may differ. Measured on the SLS at order 6: 24.8k XLA flops against 55.4k for
        :meth:`series_w`, ``y_1^(6), y_2^(6)`` equal to 3e-15 relative.
        """
        fc = self._compacted("f", self.f, x)
        gc = self._compacted("g", self.g, x)
        hc = self._compacted("h", lambda z: jnp.atleast_1d(self.h(z)), x)
        phic = self._compacted("phi", self.phi_terms, x)

        def jet_k(F, X, k):
            """``F^(k)``: k-th derivative of ``F(x(t))`` given ``X = [x, x', ..., x^(>=k)]``."""
            if k == 0:
                return F(X[0])
            return jet.jet(F, (X[0],), (list(X[1 : k + 1]),))[1][k - 1]

        def series(xx, VV, ww):
            _, D = self.step0_terms(xx)
            Gi = small_inv(D @ D.T)
            Nw = _project_null(D, Gi, jnp.asarray(self._E, D.dtype) @ ww)
            Gs = [gc(xx)]
            X, U = [xx], []
            for k in range(order):
                if k >= 1:
                    Gs.append(jet_k(gc, X, k))
                xt = jet_k(fc, X, k)
                for j in range(1, k + 1):
                    xt = xt + math.comb(k, j) * (Gs[j] @ U[k - j])
                q = jet_k(phic, X + [xt], k + 1)
                vk = VV[:, k] if k < VV.shape[1] else jnp.zeros_like(VV[:, 0])
                uk = D.T @ (Gi @ (vk - q))
                if k == 0:
                    uk = uk + Nw
                U.append(uk)
                X.append(xt + Gs[0] @ uk)
            return jnp.stack(lie.jet_along(hc, X), axis=-1)

        return self._compacted(f"series_u{order}", series, x, V, w)

    def _compacted(self, name: str, fun: Callable, *args: Any) -> Callable:
        """``fun`` traced once per (name, shapes, dtypes), with CSE and DCE (:func:`compact`)."""
        specs = [jax.ShapeDtypeStruct(tuple(a.shape), jnp.dtype(a.dtype)) for a in args]
        key = (name,) + tuple((s.shape, s.dtype) for s in specs)
        if key not in self._cache:
            self._cache[key] = compact(fun, *specs)
        return self._cache[key]

    # -- the feedback -------------------------------------------------------------------------
    def output_series(self, x: jax.Array, V: jax.Array, order: Optional[int] = None) -> jax.Array:
        """``Y (m, order + 1)``: derivatives of ``h`` along ``x' = F(x, v1(t))`` with ``v1^(k)(0) = V[:, k]``."""
        order = self.order if order is None else order
        F = self._compacted("F", self.extended_field, x, V[:, 0])
        hc = self._compacted("h", lambda z: jnp.atleast_1d(self.h(z)), x)

        def series(xx, VV):
            Vs = [VV[:, k] for k in range(VV.shape[1])]
            xs = lie.flow_taylor(F, xx, order, Vs)
            return jnp.stack(lie.jet_along(hc, xs), axis=-1)

        return self._compacted(f"series{order}", series, x, V)(x, V)

    def evaluate(self, x: ArrayLike, V: ArrayLike) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Output derivatives and the affine map ``v = a + D° u`` at ``(x, V)``.

        Returns ``(Y, a, D)`` with ``Y (m, order + 1)``, ``a (m,)``, ``D (m, m)`` in ``structure.v`` order.
        """
        x, V = jnp.asarray(x), jnp.asarray(V)
        return self._compacted("evaluate", self._evaluate, x, V)(x, V)

    def lin_series(self, x: jax.Array, V: jax.Array, order: Optional[int] = None) -> tuple[jax.Array, jax.Array]:
        """``(Y, dY)``: the output series and its derivative along ``[(f, V'), (g_1, 0), ..., (g_m, 0)]``.

        ``dY[0, i, k]`` is the total time derivative of ``y_i^(k)`` along ``f`` and the auxiliary chain
        (the drift part of ``y_i^(k+1)``), ``dY[1 + j, i, k]`` the coefficient of ``u_j`` in ``y_i^(k+1)``.
        One linearisation of the Taylor-mode series, traced and compacted once per order.
        """
        order = self.order if order is None else order

        def fun(xx, VV):
            Vshift = jnp.concatenate([VV[:, 1:], jnp.zeros_like(VV[:, :1])], axis=1)
            Y, lin = jax.linearize(lambda a, b: self.output_series(a, b, order), xx, VV)
            tx = jnp.concatenate([self.f(xx)[None], self.g(xx).T], axis=0)  # (1 + m, n)
            tV = jnp.concatenate([Vshift[None], jnp.zeros((self.m,) + VV.shape, VV.dtype)], axis=0)
            return Y, jax.vmap(lin)(tx, tV)  # (1 + m, m, order + 1)

        return self._compacted(f"lin{order}", fun, x, V)(x, V)

    def _evaluate(self, x: jax.Array, V: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        if not self.structure.static and self.affine_exact and self._E is not None:
            return self._evaluate_affine(x, V)
        return self._evaluate_lin(x, V)

    def _evaluate_affine(self, x: jax.Array, V: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Exact affine read-off (the default when the QSFA verified its premise).

        With ``u = u*(x, v1) + N(x) w`` the step-0 rows hold for every ``w``; the dependent outputs'
        derivatives below their order ``rho_j = r_j + k_j`` do not depend on ``w`` (that is what the QSFA
        found: ``L_{gN} L_F^k y_j = 0`` for ``k < rho_j - 1`` near x0), so along the flow of ``F_w`` with
        constant ``w``, ``y_j^(rho_j) = c_j + (D N)_j w`` *exactly* (affine in ``w``). Evaluating the series at
        ``w = 0, e_1, ..., e_{m-s0}`` (one vmapped primal Taylor series) gives ``c`` and ``D N`` without
        any forward-mode tangent. With ``D_null = (D N) N^+`` (the final rows modulo the row space of ``D~``,
        same determinant as ``D°``) the result is again ``v = a + D u`` with ``a = [a~; c]``,
        ``D = [D~; D_null]``. Measured cost on the SLS: about a third of the linearised series.
        """
        a0, D0 = self.step0_terms(x)
        nw = self.m - len(self._I0)
        o = max(self._r0[j] + self._k1[n] for n, j in enumerate(self._J0))
        W = jnp.concatenate([jnp.zeros((1, nw), x.dtype), jnp.eye(nw, dtype=x.dtype)])
        Yw = jax.vmap(lambda w: self.series_u(x, V, w, o))(W)  # (1 + nw, m, o + 1)
        N = self.null_basis(x)
        Npinv = small_inv(N.T @ N) @ N.T
        rows_a, rows_D = [], []
        for n, j in enumerate(self._J0):
            if n in self._I1:
                oj = self._r0[j] + self._k1[n]
                c = Yw[0, j, oj]
                rows_a.append(c)
                rows_D.append((Yw[1:, j, oj] - c) @ Npinv)
        a = jnp.concatenate([a0, jnp.stack(rows_a)])
        D = jnp.concatenate([D0, jnp.stack(rows_D)], axis=0)
        return Yw[0, :, : self.order + 1], a, D

    def _evaluate_lin(self, x: jax.Array, V: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        a0, D0 = self.step0_terms(x)
        if self.structure.static:
            Y = jnp.stack(
                [
                    lie.lie_derivatives_jvp(lambda z, i=i: self.h(z)[i], self.f, x, self.order)[:, 0]
                    for i in range(self.m)
                ]
            )
            return Y, a0, D0
        Y, dY = self.lin_series(x, V)
        rows_a, rows_D = [], []
        for n, j in enumerate(self._J0):
            if n in self._I1:
                o = self._r0[j] + self._k1[n] - 1
                rows_a.append(dY[0, j, o])
                rows_D.append(dY[1:, j, o])
        a = jnp.concatenate([a0, jnp.stack(rows_a)])
        D = jnp.concatenate([D0, jnp.stack(rows_D)], axis=0)
        return Y, a, D

    def feedback(self, x: jax.Array, V: jax.Array, v2: Optional[ArrayLike] = None) -> jax.Array:
        """``u = D°^-1 (v - a~)`` for ``v = [V[:, 0], v2]``."""
        _, a, D = self.evaluate(x, V)
        if self.structure.static:
            return jnp.linalg.solve(D, V[:, 0] - a)
        if v2 is None:
            raise ValueError("QuasiStaticFeedback.feedback: v2 is None, but this system has step-1 inputs (pass v2)")
        return jnp.linalg.solve(D, jnp.concatenate([V[:, 0], jnp.atleast_1d(v2)]) - a)


def _check_step1_order(order: int, max_order: int, k1: Sequence[int], J0: Sequence[int], s0: int, at_x0: bool) -> None:
    """Raise :class:`QSFAError` naming the outputs still undecided (``k1[n] == 0``) once step 1 has run past
    ``max_order``; ``at_x0``: the decision from the linearised series at x0 (the second pass)."""
    if order <= max_order:
        return
    bad = [J0[n] + 1 for n, k in enumerate(k1) if not k]
    where = " at x0" if at_x0 else ""
    tail = "" if at_x0 else "; the system may not be flat with this output, or needs more steps"
    raise QSFAError(
        f"QSFA step 1: outputs {bad} never gain an input coefficient independent of "
        f"D~<0> (rank s<0> = {s0}){where} up to derivative order {max_order}{tail}"
    )


def qsfa(
    f: Callable,
    g: Callable,
    h: Callable,
    x0: ArrayLike,
    *,
    v0: Optional[Sequence[float]] = None,
    tol: Optional[float] = None,
    max_order: int = 8,
    n_probe: int = 4,
    probe_radius: float = 0.1,
    seed: int = 0,
    step1_test: str = "nominal",
) -> QuasiStaticFeedback:
    """Run the QSFA on ``xdot = f(x) + g(x) u``, ``y = h(x)`` about the nominal point ``x0``.

    Args:
      f, g, h: JAX functions ``(n,) -> (n,)``, ``(n,) -> (n, m)``, ``(n,) -> (m,)`` (square: m outputs).
      x0: nominal state (e.g. hover).
      v0: nominal value of the step-0 auxiliary inputs (default 0, i.e. an equilibrium).
      tol: numerical-rank tolerance (default 1e-9 in float64, 1e-4 in float32).
      max_order: give up if an output needs more than this many derivatives.
      n_probe, probe_radius, seed: random probe points used to decide "identically zero near x0".
      step1_test: ``"nominal"`` (default, as the thesis: ``s<k> = rank D<k>(x0)``) decides at step 1
        whether the input has appeared independently from the coefficient at ``x0``, and records a
        note when it vanishes only at ``x0``; ``"neighborhood"`` also counts the probe points (strict
        constant-rank reading). Step 0 always uses the neighbourhood (``r<0>`` is defined "about x0").

    Returns:
      :class:`QuasiStaticFeedback`; its ``structure`` reports ``r<k>``, ``s<k>`` and ``v``.

    Raises:
      QSFAError: naming the step and the rank it saw, when the algorithm cannot finish.
    """
    if step1_test not in ("nominal", "neighborhood"):
        raise ValueError(f"step1_test = {step1_test!r} is invalid: must be 'nominal' or 'neighborhood'")
    # Everything the algorithm decides is computed on concrete NumPy arrays: the traced functions are
    # compacted once and evaluated by NumPy (eager JAX would compile one XLA program per primitive:
    # about 100 of them, 3-10 s on a 2-core machine, for the SLS).
    x0 = np.asarray(x0)
    if x0.dtype.kind != "f":
        x0 = x0.astype(jnp.result_type(float))
    dtype = x0.dtype
    if tol is None:
        tol = 1e-9 if dtype == np.float64 else 1e-4
    G0 = np.asarray(numpy_version(g, x0)(x0))
    hv = lambda z: jnp.atleast_1d(h(z))
    y0 = np.asarray(numpy_version(hv, x0)(x0))
    n, m = G0.shape
    if y0.shape[0] != m:
        raise QSFAError(f"QSFA needs as many outputs as inputs: h has {y0.shape[0]} outputs, g has {m} inputs")
    rng = np.random.default_rng(seed)
    probes = [x0] + list(x0 + probe_radius * rng.standard_normal((n_probe, n)).astype(dtype))

    # ---- step 0: relative orders r<0> and D<0> ---------------------------------------------
    r0 = [0] * m  # relative orders are >= 1: 0 marks a row whose input has not appeared yet
    LgLf_at = {}  # k -> (probes, m, m) values of L_g L_f^k h
    for k in range(max_order):
        if all(r0):
            break
        Lk = numpy_version(compact(lie.LgLf(hv, f, g, k), x0), x0)
        vals = np.stack([np.asarray(Lk(np.asarray(pt))) for pt in probes])
        LgLf_at[k] = vals
        for i in range(m):
            if not r0[i]:
                scale = max(1.0, float(np.abs(vals[:, i]).max()))
                if np.abs(vals[:, i]).max() > tol * scale:
                    r0[i] = k + 1
    for i in range(m):
        if not r0[i]:
            raise QSFAError(
                f"QSFA step 0: the input never appears in y{i + 1} up to derivative order "
                f"{max_order} (L_g L_f^k h_{i + 1} = 0 near x0 for k < {max_order}); "
                f"rank 0 for this row"
            )
    Dp = np.stack([np.stack([LgLf_at[r0[i] - 1][p, i] for i in range(m)]) for p in range(len(probes))])
    D0 = Dp[0]
    s0 = _rank(D0, tol)
    I0 = _greedy_rows(D0, np.zeros((0, m)), tol)
    J0 = [i for i in range(m) if i not in I0]
    for p in range(1, len(probes)):  # constant rank near x0 (the algorithm's assumption)
        if _rank(Dp[p], tol) != s0:
            raise QSFAError(
                f"QSFA step 0: rank D<0> is {s0} at x0 but {_rank(Dp[p], tol)} at a point "
                f"within {probe_radius} of it; the rank is not constant about x0"
            )
    step0 = QSFAStep(0, tuple(range(m)), tuple(r0), s0, tuple(I0), tuple(J0), D0)
    if s0 == m:
        st = QSFAStructure((step0,), tuple((i, r0[i]) for i in I0), 0, D0[I0], tol, ())
        return QuasiStaticFeedback(f, g, h, st, I0, [], r0, [], [])
    if s0 == 0:
        raise QSFAError("QSFA step 0: rank D<0> = 0 at x0; no auxiliary input can be assigned")

    # ---- step 1: differentiate the dependent outputs along F(x, v1) ------------------------
    Bt = D0[I0]
    P_N = np.eye(m) - np.linalg.pinv(Bt) @ Bt
    E = np.linalg.svd(Bt)[2][s0:].T  # (m, m - s0) orthonormal basis of null D~<0>(x0)
    prelim = QuasiStaticFeedback(
        f, g, h, QSFAStructure((step0,), (), 0, D0, tol, ()), I0, J0, r0, [0] * len(J0), [], E=E
    )
    r_dep = max(r0[j] for j in J0)
    nw = m - s0
    V0 = np.zeros((s0, max_order + 2), dtype)
    if v0 is not None:
        V0[:, 0] = np.asarray(v0, dtype)
    Vprobe = [V0] + list(V0 + probe_radius * rng.standard_normal((n_probe, s0, max_order + 2)).astype(dtype))
    Wprobe = [np.zeros(nw, dtype)] + [np.eye(nw, dtype=dtype)[i] for i in range(nw)]

    def w_series(order):
        """``(probes, 1 + nw, m, order + 1)``: output series along admissible inputs with null component
        w = 0, e_1, ..., e_nw (:meth:`QuasiStaticFeedback.series_u`).

        The difference to w = 0 is, at the first order where it is non-zero, exactly the coefficient of
        the null-space input w (D N); below it, zero up to rounding. Evaluated by NumPy on the compacted
        trace that the feedback reuses (no XLA compile for a handful of points)."""
        nv = order - r_dep + 1  # v1 .. v1^(order - r_dep): the chain length the feedback will use
        fn = prelim.series_u_fn(probes[0], Vprobe[0][:, :nv], Wprobe[0], order)
        ev = getattr(fn, "numpy", None) or (lambda *a: np.asarray(fn(*a)))
        return np.stack(
            [
                np.stack([np.asarray(ev(np.asarray(pt), np.asarray(Vp[:, :nv]), w)) for w in Wprobe])
                for pt, Vp in zip(probes, Vprobe)
            ]
        )

    def coeff_rows_lin(order):
        """u-coefficients of y^(k+1) for k = 0..order along F, at every probe (linearised series; used
        only when the affine premise fails near x0): (probes, m, order+1, m)."""
        nv = order - r_dep + 2
        out = np.stack([np.asarray(prelim.lin_series(pt, Vp[:, :nv], order)[1][1:]) for pt, Vp in zip(probes, Vprobe)])
        return np.transpose(out, (0, 2, 3, 1))

    k1 = [0] * len(J0)  # the extra orders are >= 1: 0 marks a row not decided yet
    notes = []
    affine_exact = True
    order = min(max_order, r_dep + 4)
    D1rows = {}
    while not all(k1):
        _check_step1_order(order, max_order, k1, J0, s0, at_x0=False)
        Yw = w_series(order)
        dif = Yw[:, 1:] - Yw[:, :1]  # (probes, nw, m, order + 1)
        for n, j in enumerate(J0):
            if k1[n]:
                continue
            for kk in range(r0[j] + 1, order + 1):  # derivative y_j^(kk)
                scale = max(1.0, float(np.abs(Yw[:, :, j, kk]).max()))
                nz = [float(np.abs(dif[p, :, j, kk]).max()) > tol * scale for p in range(len(probes))]
                independent = nz[0] if step1_test == "nominal" else any(nz)
                if not nz[0] and any(nz[1:]):
                    affine_exact = False
                    if step1_test == "nominal":
                        notes.append(
                            f"y{j + 1}^({kk}): the input enters independently of D~<0> with a "
                            f"coefficient that vanishes at x0 but not near it (non-constant rank, "
                            f"e.g. rotor drag times velocity); as the thesis does, the decision is "
                            f"made at x0 and this term is neglected by the feedback"
                        )
                if independent:
                    k1[n] = kk - r0[j]
                    D1rows[n] = dif[0, :, j, kk] @ E.T  # D N (N = E at x0, N^+ = E^T)
                    break
        order += 2
    if not affine_exact and step1_test == "nominal":
        # the premise of the exact affine read-off fails near x0: take the x0 decisions and D<1> from
        # the linearised series, whose lower derivatives neglect the null input by construction
        k1 = [0] * len(J0)
        order = r_dep + 3
        while not all(k1):
            _check_step1_order(order, max_order, k1, J0, s0, at_x0=True)
            C = coeff_rows_lin(order)  # C[p, i, k] = coefficient of u in y_i^(k+1)
            for n, j in enumerate(J0):
                if k1[n]:
                    continue
                for kk in range(r0[j], order + 1):
                    scale = max(1.0, float(np.abs(C[0, j, kk]).max()))
                    if np.abs(C[0, j, kk] @ P_N).max() > tol * scale:
                        k1[n] = kk + 1 - r0[j]
                        D1rows[n] = C[0, j, kk] @ P_N
                        break
            order += 2
    D1 = np.stack([D1rows[n] for n in range(len(J0))])
    sel = _greedy_rows(D1, Bt, tol)
    s1 = len(sel)
    step1 = QSFAStep(
        1, tuple(J0), tuple(k1), s1, tuple(J0[i] for i in sel), tuple(J0[i] for i in range(len(J0)) if i not in sel), D1
    )
    if s0 + s1 < m:
        raise QSFAError(
            f"QSFA step 1: rank of [D~<0>; D<1>] is {s0 + s1} < m = {m}; a further step would "
            f"be needed (not implemented) or the system is not flat with this output"
        )
    K = max(k1[n] for n in sel)
    Dfinal = np.vstack([Bt, D1[sel]])
    v = tuple((i, r0[i]) for i in I0) + tuple((J0[n], r0[J0[n]] + k1[n]) for n in sel)
    st = QSFAStructure((step0, step1), v, K, Dfinal, tol, tuple(notes))
    out = QuasiStaticFeedback(f, g, h, st, I0, J0, r0, k1, sel, E=E, affine_exact=affine_exact)
    out._cache = prelim._cache  # the compacted traces do not depend on the structure fields
    return out
