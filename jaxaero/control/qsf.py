"""Quasi-static feedback (QSF) tracking controllers (Sections 3.1.3, 4.2), computed by the generic QSFA.

The controllers here are *not* transcribed: :func:`full_system_qsf` and :func:`outer_loop_qsf` hand the
SLS vector fields (``jaxaero.models.sls``) and the flat output to :func:`jaxaero.control.qsfa.qsfa`, which
finds the structure (for the full SLS ``r<0> = [2,2,2,2], s<0> = 2, r<1> = [4,4]``,
``v = (y3'', y4'', y1^(6), y2^(6))``; for the outer loop ``s<0> = 1``, ``v = (y3'', y1^(4), y2^(4))``) and
evaluates the feedback by Taylor-mode automatic differentiation.

Tracking (3.45)-(3.50), (4.27)-(4.29)
-------------------------------------
Error coordinates ``z~`` stack, for each output ``y_i`` in index order, ``y_i^(k) - y_di^(k)`` for
``k = 0..rho_i - 1`` where ``rho_i`` is the total order at which ``v_i`` is assigned (6,6,2,2 for the full
SLS: (3.45); 4,4,2 for the outer loop: (4.27)). With ``v = y_d^(rho) - K z~ - K_sigma sigma`` and
``sigma_dot = C z~`` (the position errors, (3.47)), the closed loop is the LTI system
``z~' = (A_c - B_c K) z~ - B_c K_sigma sigma`` (the thesis writes ``A_c + B_c K`` with the opposite sign of
``K``; we use the LQR convention ``u = -K z`` so that ``jaxaero.control.lqr.lqr`` gains plug in directly,
and ``K_sigma > 0`` is stabilising with this sign). The derivatives ``v1', v1'', ...`` needed by the
quasi-static law are taken from the linear error dynamics of the step-0 chains, as in (3.50):
``zeta' = M zeta`` with ``zeta = [z~ of y3, y4; sigma_3, sigma_4]``, ``v1^(k) = y_d^(2+k) - [K, K_sigma] M^k zeta``.
So ``v1`` may depend only on the step-0 chains: the rows of ``K`` for step-0 outputs must vanish on the
other chains' columns (checked).

Drag compensation: ``drag=False`` designs the controller on the model with ``D = A = B = 0`` (QSF_2 and the
"without drag" variants); the plant keeps its drag. ``QSF_0 = (integral, drag)``, ``QSF_1 = (drag)``,
``QSF_2 = ()``.

Singular points (Section 3.1.4) are flagged, never NaN: the model's parameterisation singularities
(``c_beta = 0``, ``c_theta = 0``, and for the outer loop ``c_alpha = 0``) are tested before evaluation and
the evaluation point replaced by the nominal one there (so values and gradients stay finite); a
near-singular final decoupling matrix (``|det D°|`` below ``singular_tol`` times its hover value: (3.51b)
pendulum perpendicular to the thrust, (3.51c) zero thrust, (3.51d) load in free fall) or a non-finite
result sets ``singular`` and returns the hover input.
"""

from __future__ import annotations

import dataclasses
from types import ModuleType
from typing import Any, Callable, Optional, Sequence, TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike, DTypeLike

from jaxaero import sim
from jaxaero.control.qsfa import QuasiStaticFeedback, qsfa

if TYPE_CHECKING:
    from jaxaero.control.qsfa import QSFAStructure
    from jaxaero.models.sls import SLSParams


__all__ = [
    "TrackingQSF",
    "small_solve_det",
    "full_system_qsf",
    "outer_loop_qsf",
    "brunovsky",
    "sls_full_lqr_gain",
    "sls_full_lqr_integral_gain",
    "sls_full_time_scaled_gain",
    "sls_outer_lqr_gain",
    "QSFInfo",
]


def brunovsky(orders: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Brunovsky form ``(A_c, B_c)`` of the error chains as *numpy* arrays (structure data, concrete
    under jit; :func:`jaxaero.control.lqr.brunovsky` builds the same matrices as JAX arrays)."""
    n = int(sum(orders))
    A = np.zeros((n, n))
    B = np.zeros((n, len(orders)))
    o = 0
    for j, r in enumerate(orders):
        A[o : o + r - 1, o + 1 : o + r] = np.eye(r - 1)
        B[o + r - 1, j] = 1.0
        o += r
    return A, B


@dataclasses.dataclass(frozen=True)
class QSFInfo:
    """Diagnostics of one QSF evaluation (a pytree of arrays when returned from traced code)."""

    u: Any
    z: Any
    v: Any
    singular: Any


jax.tree_util.register_dataclass(QSFInfo, data_fields=["u", "z", "v", "singular"], meta_fields=[])


class TrackingQSF:
    """A QSF output-tracking controller built on a :class:`~jaxaero.control.qsfa.QuasiStaticFeedback`.

    ``ctrl(x, yd, sigma=None) -> u``: ``x (n,)``, ``yd (m, rho_max + 1)`` derivatives ``0..rho_max`` of the
    reference (``rho_max`` = 6 for the full SLS, 4 for the outer loop), ``sigma (m,)`` the integral states.
    ``ctrl.info(x, yd, sigma)`` returns :class:`QSFInfo`. ``ctrl.controller(reference, control_dt)``
    returns a :class:`jaxaero.sim.Controller` that integrates ``sigma`` and evaluates the reference
    derivatives by Taylor mode.
    """

    def __init__(
        self,
        qs: QuasiStaticFeedback,
        K: ArrayLike,
        K_sigma: ArrayLike | None = None,
        *,
        domain: Optional[Callable[[jax.Array], jax.Array]] = None,
        x_nominal: ArrayLike | None = None,
        u_nominal: ArrayLike | None = None,
        singular_tol: float = 1e-6,
        name: str = "QSF",
    ) -> None:
        self.qs = qs
        st = qs.structure
        self.name = name
        m = qs.m
        self.m = m
        self.rho = [0] * m
        for i, o in st.v:
            self.rho[i] = o
        self.nz = int(sum(self.rho))
        self._offs = np.concatenate([[0], np.cumsum(self.rho)]).astype(int)
        K = jnp.asarray(K)
        if K.shape != (m, self.nz):
            raise ValueError(
                f"K has shape {K.shape}; expected ({m}, {self.nz}) (rows = outputs, columns = "
                f"z~ with chain lengths {self.rho})"
            )
        self.K = K
        self.K_sigma = None if K_sigma is None else jnp.broadcast_to(jnp.asarray(K_sigma, K.dtype), (m,))
        self._I0 = [i for (i, o) in st.v[: st.steps[0].rank]]
        self._J = [i for (i, o) in st.v[st.steps[0].rank :]]
        self._cols0 = np.concatenate([np.arange(self._offs[i], self._offs[i + 1]) for i in self._I0])
        other = np.setdiff1d(np.arange(self.nz), self._cols0)
        if other.size and _is_concrete(K):
            blk = np.asarray(K)[np.ix_(self._I0, other)]
            if np.any(np.abs(blk) > 1e-9 * max(1.0, float(np.abs(np.asarray(K)).max()))):
                raise ValueError(
                    f"K[{self._I0}, {list(other)}] must be zero: the step-0 auxiliary inputs "
                    f"(3.50) may depend only on their own error chains"
                )
        self.domain = domain
        self.x_nominal = jnp.zeros(0) if x_nominal is None else jnp.asarray(x_nominal)
        self.singular_tol = singular_tol
        self.A_c, self.B_c = brunovsky(self.rho)
        self.C = np.zeros((m, self.nz))
        for i in range(m):
            self.C[i, self._offs[i]] = 1.0
        self.u_nominal = u_nominal
        Dn = st.D_final
        self._det_nominal = float(abs(np.linalg.det(Dn))) if Dn.shape[0] == Dn.shape[1] else 1.0
        # the C evaluation of info() and the dtype it was generated for (set by compiled())
        self._cfun: Optional[Callable[..., QSFInfo]] = None
        self._cdtype: Any = None

    # -------------------------------------------------------------------------------------------
    @property
    def structure(self) -> QSFAStructure:
        return self.qs.structure

    @property
    def ref_order(self) -> int:
        """Highest reference derivative the law needs: ``yd`` has shape ``(m, ref_order + 1)``."""
        return int(max(max(self.rho), max(self.rho[i] for i in self._I0) + self.structure.chain_order))

    def closed_loop_matrix(self) -> jax.Array | np.ndarray:
        """LTI error dynamics ``[z~; sigma]' = A_cl [z~; sigma]`` (without integral: ``A_c - B_c K``)."""
        K = np.asarray(self.K)
        A = self.A_c - self.B_c @ K
        if self.K_sigma is None:
            return A
        Ks = np.diag(np.asarray(self.K_sigma))
        top = np.hstack([A, -self.B_c @ Ks])
        bot = np.hstack([self.C, np.zeros((self.m, self.m))])
        return np.vstack([top, bot])

    def _chain_matrix(self) -> tuple[jax.Array, jax.Array]:
        """``(M, Kbar)`` of the step-0 chains' closed loop: ``zeta' = M zeta``, ``v1 - yd^(r) = -Kbar zeta``."""
        I0 = self._I0
        cols = self._cols0
        A0, B0 = self.A_c[np.ix_(cols, cols)], self.B_c[np.ix_(cols, I0)]
        K0 = self.K[jnp.ix_(jnp.asarray(I0), jnp.asarray(cols))]
        if self.K_sigma is None:
            return A0 - B0 @ K0, K0
        s = len(I0)
        C0 = self.C[np.ix_(I0, cols)]
        Ks = jnp.diag(self.K_sigma[jnp.asarray(I0)])
        top = jnp.hstack([A0 - B0 @ K0, -B0 @ Ks])
        bot = jnp.hstack([jnp.asarray(C0), jnp.zeros((s, s))])
        return jnp.vstack([top, bot]), jnp.hstack([K0, Ks])

    def _safe_point(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        if self.domain is None:
            return x, jnp.array(False)
        ok = self.domain(x)
        xs = jnp.where(ok, x, self.x_nominal.astype(x.dtype)) if self.x_nominal.size else x
        return xs, ~ok

    def info(self, x: jax.Array, yd: jax.Array, sigma: jax.Array | None = None) -> QSFInfo:
        """Evaluate the controller with diagnostics (see :class:`QSFInfo`)."""
        qs, st = self.qs, self.qs.structure
        x = jnp.asarray(x)
        yd = jnp.asarray(yd, x.dtype)
        if sigma is None:
            sigma = jnp.zeros(self.m, x.dtype)
        self._check_shapes(x, yd, jnp.shape(sigma))
        cf = self._cfun
        if cf is not None and x.dtype == self._cdtype:
            return cf(x, yd, jnp.asarray(sigma, x.dtype))
        xe, out_of_domain = self._safe_point(x)
        Kfull = self.K.astype(x.dtype)
        # step-0 chains depend on x only: y_i^(k) = L_f^k h_i for k < r_i
        I0 = self._I0
        Kc = st.chain_order
        M, Kbar = self._chain_matrix()
        y0 = []  # (len(I0), r_i) for the step-0 outputs
        for i in I0:
            hi = lambda z, i=i: self.qs.h(z)[i]
            ys = [hi(xe)]
            fun = hi
            for _ in range(self.rho[i] - 1):
                prev = fun
                fun = lambda z, prev=prev: jax.jvp(prev, (z,), (self.qs.f(z),))[1]
                ys.append(fun(xe))
            y0.append(jnp.stack(ys))
        z0 = jnp.concatenate([y0[n] - yd[i, : self.rho[i]] for n, i in enumerate(I0)])
        zeta = z0 if self.K_sigma is None else jnp.concatenate([z0, sigma[jnp.asarray(I0)]])
        ydr0 = jnp.stack([yd[i, self.rho[i] : self.rho[i] + Kc + 1] for i in I0])  # (s0, Kc+1)
        Vcols = []
        zk = zeta
        for k in range(Kc + 1):
            Vcols.append(ydr0[:, k] - Kbar.astype(x.dtype) @ zk)
            zk = M.astype(x.dtype) @ zk
        V = jnp.stack(Vcols, axis=1)
        if st.static:
            Y, a, D = qs.evaluate(xe, V[:, :1])
        else:
            Y, a, D = qs.evaluate(xe, V)
        # error coordinates of every output from the (QSF-consistent) output derivatives
        zs = []
        for i in range(self.m):
            if i in I0:
                zs.append(y0[I0.index(i)] - yd[i, : self.rho[i]])
            else:
                zs.append(Y[i, : self.rho[i]] - yd[i, : self.rho[i]])
        z = jnp.concatenate(zs)
        ks = jnp.zeros(self.m, x.dtype) if self.K_sigma is None else self.K_sigma.astype(x.dtype)
        v_out = jnp.stack([yd[i, self.rho[i]] for i in range(self.m)]) - Kfull @ z - ks * sigma
        v = jnp.stack([v_out[i] for (i, o) in st.v])
        _, det = small_solve_det(D, v - a)
        bad_D = ~(jnp.abs(det) > self.singular_tol * self._det_nominal)
        Dsafe = jnp.where(bad_D, jnp.eye(self.m, dtype=x.dtype), D)
        u, _ = small_solve_det(Dsafe, v - a)
        singular = out_of_domain | bad_D | ~jnp.all(jnp.isfinite(u))
        u_nom = jnp.zeros_like(u) if self.u_nominal is None else jnp.asarray(self.u_nominal, x.dtype)
        u = jnp.where(singular, u_nom, jnp.where(jnp.isfinite(u), u, 0.0))
        return QSFInfo(u=u, z=z, v=v, singular=singular)

    def __call__(self, x: jax.Array, yd: jax.Array, sigma: jax.Array | None = None) -> jax.Array:
        return self.info(x, yd, sigma).u

    def _check_shapes(self, x: jax.Array, yd: jax.Array, sigma_shape: tuple[int, ...]) -> None:
        """Trace-time shape checks (static shapes: no cost in the compiled program). ``yd`` may carry more
        derivative columns than the law needs; the extra ones are not read."""
        n = int(self.x_nominal.size)
        batch = " (one state per call: jax.vmap the controller for a batch)"
        if x.ndim != 1 or (n and x.shape[0] != n):
            raise ValueError(f"x has shape {x.shape}; expected ({n or 'n'},){batch if x.ndim > 1 else ''}")
        need = self.ref_order + 1
        if yd.ndim != 2 or yd.shape[0] != self.m or yd.shape[1] < need:
            raise ValueError(
                f"yd has shape {yd.shape}; expected ({self.m}, {need}): derivatives 0..{need - 1} "
                f"of the {self.m} outputs{batch if yd.ndim > 2 else ''}"
            )
        if tuple(sigma_shape) != (self.m,):
            raise ValueError(f"sigma has shape {tuple(sigma_shape)}; expected ({self.m},) (one integrator per output)")

    def compiled(
        self, dtype: DTypeLike | None = None, *, n_state: Optional[int] = None, **codegen_kw: Any
    ) -> "TrackingQSF":
        """This controller with :meth:`info` evaluated by C code generated from its own trace.

        :func:`jaxaero.codegen.c_function` scalarises the traced :meth:`info` (the QSFA's Taylor-mode
        feedback, the tracking law, the singularity tests), folds and de-duplicates it (8 284 scalar
        operations for the full SLS) and compiles it. Values agree with the XLA evaluation to rounding
        (~1e-14 relative, tested); ``jit``, ``vmap``, ``lax.scan`` and :meth:`controller` work unchanged
        (on the CPU the call is one XLA FFI custom call); ``jvp``/``grad`` differentiate the original
        JAX graph. Calls whose ``x`` has another dtype than ``dtype`` (default: JAX's default float)
        use the XLA evaluation. ``K`` and ``K_sigma`` are baked in: a traced gain (tuning) needs the
        uncompiled controller. ``n_state``: the state dimension when no ``x_nominal`` was given.
        """
        import copy  # noqa: PLC0415

        from jaxaero import codegen  # noqa: PLC0415

        if not (_is_concrete(self.K) and (self.K_sigma is None or _is_concrete(self.K_sigma))):
            raise ValueError("compiled() needs concrete K and K_sigma (a traced gain cannot be baked into C)")
        dt = np.dtype(jnp.result_type(float) if dtype is None else dtype)
        n = int(self.x_nominal.size) if self.x_nominal.size else n_state
        if not n:
            raise ValueError("n_state (the state dimension) is required when the controller has no x_nominal")
        spec = (
            jax.ShapeDtypeStruct((n,), dt),
            jax.ShapeDtypeStruct((self.m, self.ref_order + 1), dt),
            jax.ShapeDtypeStruct((self.m,), dt),
        )
        plain = copy.copy(self)
        plain._cfun = None
        cf = codegen.c_function(lambda x, yd, s: plain.info(x, yd, s), *spec, name="jaxaero_qsf", **codegen_kw)
        new = copy.copy(plain)
        new._cfun, new._cdtype = cf, dt
        return new

    # -------------------------------------------------------------------------------------------
    def controller(
        self,
        reference: Callable[[jax.Array], jax.Array],
        control_dt: float,
        *,
        state_map: Optional[Callable[[jax.Array], jax.Array]] = None,
        output_map: Optional[Callable[[jax.Array, jax.Array, Any], Any]] = None,
    ) -> sim.Controller:
        """A :class:`jaxaero.sim.Controller` tracking ``reference(t) -> (m,)``.

        Integral states ``sigma`` (if ``K_sigma`` is set) are integrated with forward Euler at the
        control rate. ``state_map`` maps the plant state to the controller's (e.g. full -> outer
        loop); ``output_map(u, x_plant, t)`` maps the QSF output to the plant input.
        Diagnostics ``aux = QSFInfo``.
        """
        from jaxaero.trajectories import derivatives  # noqa: PLC0415

        order = self.ref_order

        def init(x0: jax.Array) -> jax.Array:
            return jnp.zeros(self.m, jnp.asarray(x0).dtype)

        def update(t: ArrayLike, y: jax.Array, sigma: jax.Array) -> tuple[Any, jax.Array, QSFInfo]:
            xc = y if state_map is None else state_map(y)
            yd = derivatives(reference, t, order).astype(xc.dtype)
            inf = self.info(xc, yd, sigma if self.K_sigma is not None else None)
            pos_err = jnp.stack([inf.z[self._offs[i]] for i in range(self.m)])
            sigma_new = sigma + control_dt * pos_err if self.K_sigma is not None else sigma
            u = inf.u if output_map is None else output_map(inf.u, y, t)
            return u, sigma_new, inf

        return sim.Controller(init=init, update=update)


#: largest system :func:`small_solve_det` unrolls; larger ones go to LAPACK (``jnp.linalg``)
SMALL_SOLVE_MAX = 6


def small_solve_det(A: jax.Array, b: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(x, det A)`` with ``A x = b``, by Gaussian elimination with partial pivoting unrolled for ``n <= 6``.

    The same algorithm as LAPACK's ``getrf``/``getrs`` behind ``jnp.linalg.solve``/``det`` (the pivot of
    column ``k`` is the first row of largest ``|a_ik|``, ``i >= k``; ``det`` is the product of the
    pivots times the permutation's sign), so it agrees with them to rounding, but written with
    elementwise operations and selects only: a handful of fused XLA kernels instead of two LAPACK calls,
    and a graph :mod:`jaxaero.codegen` can turn into C. The row exchanges are pairwise
    compare-and-swaps (a swap whenever a later row has a strictly larger entry), which leaves the pivot
    row LAPACK would pick; the order of the remaining rows differs, which changes nothing but ties.
    A zero pivot gives ``inf``/``NaN`` in ``x`` and ``det = 0``; callers test ``det`` (as
    :meth:`TrackingQSF.info` does). For ``n > SMALL_SOLVE_MAX`` it calls ``jnp.linalg``.
    """
    n = A.shape[0]
    if n > SMALL_SOLVE_MAX:
        return jnp.linalg.solve(A, b), jnp.linalg.det(A)
    rows = [jnp.concatenate([A[i], b[i : i + 1]]) for i in range(n)]  # augmented rows [A_i, b_i]
    sign = jnp.ones((), A.dtype)
    pivots = []
    for k in range(n):
        for i in range(k + 1, n):
            swap = jnp.abs(rows[i][k]) > jnp.abs(rows[k][k])
            rows[k], rows[i] = jnp.where(swap, rows[i], rows[k]), jnp.where(swap, rows[k], rows[i])
            sign = jnp.where(swap, -sign, sign)
        piv = rows[k][k]
        pivots.append(piv)
        for i in range(k + 1, n):
            rows[i] = rows[i] - (rows[i][k] / piv) * rows[k]
    x: dict[int, jax.Array] = {}  # back substitution fills it from the last row up
    for k in reversed(range(n)):
        acc = rows[k][n]
        for j in range(k + 1, n):
            acc = acc - rows[k][j] * x[j]
        x[k] = acc / pivots[k]
    det = sign
    for piv in pivots:
        det = det * piv
    return jnp.stack([x[k] for k in range(n)]), det


def _is_concrete(x: Any) -> bool:
    return not isinstance(x, jax.core.Tracer)


# ------------------------------------------------------------------------------------------------
# the SLS controllers


def _sls() -> ModuleType:
    from jaxaero.models import sls  # noqa: PLC0415

    return sls


def _design_params(params: SLSParams, drag: bool) -> SLSParams:
    if drag:
        return params
    # numpy zeros: the design model stays concrete inside jit, so the cached QSFA structure is found
    return dataclasses.replace(params, D=np.zeros(3), A=np.zeros((3, 3)), B=np.zeros((3, 3)))


_STRUCTURE_CACHE: dict = {}


def _cached_qsfa(
    key: Optional[tuple[str, str, tuple[Any, ...]]],
    f: Callable[..., Any],
    g: Callable[..., Any],
    h: Callable[..., Any],
    x0: jax.Array,
) -> QuasiStaticFeedback:
    """The QSFA result depends on the model's structure, not on ``K``: cache it per model/params."""
    if key is not None and key in _STRUCTURE_CACHE:
        return _STRUCTURE_CACHE[key]
    qs = qsfa(f, g, h, x0)
    if key is not None:
        _STRUCTURE_CACHE[key] = qs
    return qs


def _params_key(kind: str, params: SLSParams) -> Optional[tuple[str, str, tuple[Any, ...]]]:
    try:
        leaves = [np.asarray(l).tobytes() for l in jax.tree_util.tree_leaves(params)]
        return (kind, type(params).__name__, tuple(leaves))
    except Exception:
        return None


def _check_gains(builder: str, K: ArrayLike, K_sigma: ArrayLike | None, shape: tuple[int, int]) -> None:
    """Refuse a gain that cannot give a controller: the wrong shape, or NaN/inf entries (a NaN gain
    would make every call return the nominal input flagged singular). Traced gains (tuning under
    ``grad``) are checked for shape only."""
    from jaxaero._pytree import check, check_numeric  # noqa: PLC0415

    check_numeric(builder, "K", K)
    if tuple(np.shape(K)) != tuple(shape):
        raise ValueError(f"{builder}: K has shape {tuple(np.shape(K))}; expected {shape}")
    check(builder, "K", K, lambda a: True, f"a finite {shape} matrix")
    if K_sigma is not None:
        check_numeric(builder, "K_sigma", K_sigma)
        if np.size(K_sigma) not in (1, shape[0]):
            raise ValueError(
                f"{builder}: K_sigma has shape {tuple(np.shape(K_sigma))}; expected ({shape[0]},) or a scalar"
            )
        check(builder, "K_sigma", K_sigma, lambda a: True, "finite")


def full_system_qsf(
    params: SLSParams, K: ArrayLike, K_sigma: ArrayLike | None = None, *, drag: bool = True, singular_tol: float = 1e-6
) -> TrackingQSF:
    """QSF of the full 16-state SLS (3.46)-(3.48) from the QSFA.

    Args:
      params: ``jaxaero.models.sls.SLSParams`` (the design model).
      K: (4, 16) gain; rows ``p_L1, p_L2, p_L3, psi``; columns the ``z~`` of (3.45)
        (``y1..y1^(5), y2..y2^(5), y3, y3', y4, y4'``); ``A_c - B_c K`` Hurwitz.
      K_sigma: optional (4,) integral gains (3.47) (e.g. ``[2, 2, 0.5, 0.5]``); ``sigma_dot = [z1, z7, z13, z15]``.
      drag: compensate rotor drag (design on the model with ``D, A, B``); ``False`` designs with them zero.

    Returns:
      :class:`TrackingQSF`: ``u = ctrl(x, yd[, sigma])`` with ``x (16,)``, ``yd (4, 7)``, ``u = [ubar, tau]``.

    The tracked output is ``[p_L, psi]`` for a point load; with rod mass ``m_C > 0`` it is the centre of
    oscillation shifted to coincide with ``p_L`` at hover (see the comment in the code), the only choice
    for which the QSFA finds the structure of Section 3.1.2 with the physically right rod model.

    ``ValueError`` for a ``K`` not of shape (4, 16) or with NaN/inf entries, or a non-finite ``K_sigma``.
    """
    _check_gains("full_system_qsf", K, K_sigma, (4, 16))
    sls = _sls()
    p = _design_params(params, drag)
    f = lambda x: sls.full_vector_fields(x, p)[0]
    g = lambda x: sls.full_vector_fields(x, p)[1]
    L = sls.FULL

    # Flat output. For a point load (m_C = 0) it is y = [p_L, psi] (3.32). A rigid rod with mass transmits
    # shear, and then p_L is not a flat output with the structure of Section 3.1.2 (the torque enters
    # p_L^(4)); the flat output is the centre of oscillation p_O = p_Q + L' q of the equivalent point
    # pendulum (jaxaero.models.sls.equivalent_point_load). We use p_O + (L - L') n3, which equals p_L at
    # hover and for m_C = 0 and differs from it by (L - L') (q - n3) in a swing (about 4 mm per 10 deg for
    # Table 3.1).
    _, _, Lp = sls.equivalent_point_load(p)

    def h(x: jax.Array) -> jax.Array:
        q = sls.load_direction(x)
        y = x[L.p_L] - (p.L - Lp) * (q - jnp.array([0.0, 0.0, 1.0], q.dtype))
        return jnp.concatenate([y, x[L.eta][2:3]])

    dtype = jnp.result_type(float)
    x0 = jnp.zeros(16, dtype)
    qs = _cached_qsfa(_params_key("full", p), f, g, h, x0)
    mass = p.m_Q + p.m_L + p.m_C
    u_nom = jnp.array([mass * p.g, 0.0, 0.0, 0.0], dtype)

    def domain(x: jax.Array) -> jax.Array:
        c_b, c_t = jnp.cos(x[L.beta]), jnp.cos(x[L.eta][1])
        return (jnp.abs(c_b) > 1e-3) & (jnp.abs(c_t) > 1e-3)

    return TrackingQSF(
        qs, K, K_sigma, domain=domain, x_nominal=x0, u_nominal=u_nom, singular_tol=singular_tol, name="full-system QSF"
    )


def outer_loop_qsf(
    params: SLSParams, K: ArrayLike, K_sigma: ArrayLike | None = None, *, drag: bool = True, singular_tol: float = 1e-6
) -> TrackingQSF:
    """Outer-loop QSF of the 10-state SLS model (4.24)-(4.29) from the QSFA.

    Args:
      params: ``SLSParams`` (e.g. ``SLSParams.table_4_1()``).
      K: (3, 10) gain, columns the ``z~`` of (4.27) (``y1..y1^(3), y2..y2^(3), y3, y3'``).
      K_sigma: optional (3,) integral gains.
      drag: kept for symmetry; the outer-loop input ``F`` already contains the drag force (4.13), which
        :func:`jaxaero.models.sls.attitude_thrust_from_force` compensates when mapping ``F`` to thrust.

    Returns:
      :class:`TrackingQSF`: ``F = ctrl(x, yd)`` with ``x (10,)`` outer state, ``yd (3, 5)``, ``F (3,)``.

    ``ValueError`` for a ``K`` not of shape (3, 10) or with NaN/inf entries, or a non-finite ``K_sigma``.
    """
    _check_gains("outer_loop_qsf", K, K_sigma, (3, 10))
    sls = _sls()
    p = params
    f = lambda x: sls.outer_vector_fields(x, p)[0]
    g = lambda x: sls.outer_vector_fields(x, p)[1]
    O = sls.OUTER

    _, _, Lp = sls.equivalent_point_load(p)

    def h(x: jax.Array) -> jax.Array:
        # the load position for m_C = 0; with a massive rod the flat output is the centre of oscillation
        # (see full_system_qsf), shifted to coincide with p_L at hover
        from jaxaero.models.rotations import pendulum_q  # noqa: PLC0415

        q = pendulum_q(x[O.alpha], x[O.beta])
        return x[O.p_Q] + Lp * q + (p.L - Lp) * jnp.array([0.0, 0.0, 1.0], q.dtype)

    dtype = jnp.result_type(float)
    x0 = jnp.zeros(10, dtype)
    qs = _cached_qsfa(_params_key("outer", p), f, g, h, x0)
    mass = p.m_Q + p.m_L + p.m_C
    F_nom = jnp.array([0.0, 0.0, mass * p.g], dtype)

    def domain(x: jax.Array) -> jax.Array:
        return (jnp.abs(jnp.cos(x[O.alpha])) > 1e-3) & (jnp.abs(jnp.cos(x[O.beta])) > 1e-3)

    return TrackingQSF(
        qs, K, K_sigma, domain=domain, x_nominal=x0, u_nominal=F_nom, singular_tol=singular_tol, name="outer-loop QSF"
    )


def _lqr(A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike) -> np.ndarray:
    """The LQR gain of a QSF builder; refuses (``ValueError``) a solve that failed rather than build a
    controller on it (``lqr`` raises on a failed concrete solve; a traced one would carry a NaN gain)."""
    from jaxaero.control.lqr import lqr  # noqa: PLC0415

    K_lqr, _, _, info = lqr(
        jnp.asarray(A), jnp.asarray(B), jnp.asarray(Q), jnp.asarray(R), eigvals=False, return_info=True
    )
    K = np.asarray(K_lqr)
    if not (bool(info["ok"]) and np.all(np.isfinite(K))):
        raise ValueError(
            f"QSF gain: the LQR solve failed (scaled residual {float(info['residual']):.3g}, "
            f"stable={bool(info['stable'])}): K is not a stabilising gain"
        )
    return K


def sls_full_lqr_gain(
    q_pos: Sequence[float] = (100.0, 100.0, 100.0, 1.0, 1.0, 1.0), q34: Sequence[float] = (1.0, 1.0), r: float = 0.1
) -> np.ndarray:
    """The Section 3.2 LQR gain: ``Q = blockdiag(Q1, Q2, Q3, Q4)``, ``Q1 = Q2 = diag(100,100,100,1,1,1)``,
    ``Q3 = Q4 = I2``, ``R = 0.1 I4`` on the Brunovsky chains (6, 6, 2, 2); returns ``K (4, 16)``."""
    A, B = brunovsky([6, 6, 2, 2])
    Q = np.diag(list(q_pos) * 2 + list(q34) * 2)
    return _block_diagonal(_lqr(A, B, Q, r * np.eye(4)), [6, 6, 2, 2])


def _block_diagonal(K: ArrayLike, orders: Sequence[int]) -> np.ndarray:
    """Zero the entries of a chain-wise gain outside each chain's own block (LQR on decoupled chains with
    block-diagonal weights is block diagonal; the solver leaves rounding noise there)."""
    K = np.array(K, dtype=float)
    offs = np.concatenate([[0], np.cumsum(orders)]).astype(int)
    mask = np.zeros_like(K, dtype=bool)
    for i in range(len(orders)):
        mask[i, offs[i] : offs[i + 1]] = True
    K[~mask] = 0.0
    return K


def sls_full_lqr_integral_gain(
    q_sigma: Sequence[float] = (100.0, 100.0, 10.0, 10.0),
    q_pos: Sequence[float] = (100.0, 100.0, 100.0, 1.0, 1.0, 1.0),
    q34: Sequence[float] = (1.0, 1.0),
    r: float = 0.1,
) -> tuple[np.ndarray, np.ndarray]:
    """``(K (4, 16), K_sigma (4,))`` from one LQR on the chains augmented with the integrators (3.47).

    The thesis's tracking gains ``K_sigma = [500, 500, 30, 30]`` added to the Section 3.2 LQR gain give an
    unstable closed loop with either sign of ``K_sigma`` (largest real part +0.83 resp. +1.98;
    ``tests/control/test_qsf.py``), so the integral action for tracking is designed here together with
    ``K`` on ``[z~; sigma]' = [[A_c, 0], [C, 0]] [z~; sigma] + [B_c; 0] v`` with
    ``Q = blockdiag(Q_z, diag(q_sigma))``; stabilising by construction.
    """
    A, B = brunovsky([6, 6, 2, 2])
    C = np.zeros((4, 16))
    for i, o in enumerate([0, 6, 12, 14]):
        C[i, o] = 1.0
    Aa = np.block([[A, np.zeros((16, 4))], [C, np.zeros((4, 4))]])
    Ba = np.vstack([B, np.zeros((4, 4))])
    Q = np.diag(list(q_pos) * 2 + list(q34) * 2 + list(q_sigma))
    Ka = _lqr(Aa, Ba, Q, r * np.eye(4))
    Ks = Ka[:, 16:]
    Ka = np.hstack([_block_diagonal(Ka[:, :16], [6, 6, 2, 2]), Ks])
    if np.abs(Ks - np.diag(np.diag(Ks))).max() > 1e-8 * max(1.0, np.abs(Ks).max()):
        raise ValueError("augmented LQR gave a non-diagonal K_sigma; use diagonal weights")
    return Ka[:, :16], np.diag(Ks).copy()


def sls_full_time_scaled_gain(
    scale: float = 2.0,
    K_sigma: ArrayLike | None = None,
    q_pos: Sequence[float] = (100.0, 100.0, 100.0, 1.0, 1.0, 1.0),
    q34: Sequence[float] = (1.0, 1.0),
    r: float = 0.1,
    chains: Sequence[int] = (0, 1),
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """The Section 3.2 LQR design with the closed-loop poles of the ``chains`` (default the p_L1, p_L2
    6-chains) multiplied by ``scale``: ``K_ij -> scale^(rho_i - j) K_ij`` (``j = 0..rho_i - 1`` the
    derivative order of the column) and ``K_sigma_i -> scale^(rho_i + 1) K_sigma_i``.

    This is the same error dynamics run ``scale`` times faster (time scaling), so the pole pattern, the
    damping and the integral pole's place relative to the others are those of the printed design. It is
    itself an LQR gain: for a chain ``y^(n) = v`` the weights ``(q_j, r)`` on ``y^(j)`` and ``v`` give the
    scaled gain with ``q_j scale^(2 (n - j))`` and the same ``r`` (checked in
    ``tests/scenarios/test_ch3_disturbance.py``); for ``scale = 2`` and the printed ``Q_1``:
    ``diag(409600, 102400, 25600, 64, 16, 4)``, ``R = 0.1``.

    Args:
      scale: > 0, the factor on the poles of ``chains``.
      K_sigma: optional (4,) integral gains of the *unscaled* design (e.g. the printed ``[2, 2, 0.5, 0.5]``);
        the entries of ``chains`` are scaled with the chain.
      q_pos, q34, r: the unscaled LQR weights (:func:`sls_full_lqr_gain`).
      chains: indices (0 p_L1, 1 p_L2, 2 p_L3, 3 psi) of the chains to scale.

    Returns:
      ``K`` (4, 16), or ``(K, K_sigma)`` (4,) when ``K_sigma`` is given.
    """
    if not scale > 0:
        raise ValueError(f"scale = {scale!r} is invalid: must be > 0")
    orders = [6, 6, 2, 2]
    offs = np.concatenate([[0], np.cumsum(orders)]).astype(int)
    K = np.array(sls_full_lqr_gain(q_pos, q34, r), dtype=float)
    Ks = None if K_sigma is None else np.array(np.broadcast_to(np.asarray(K_sigma, float), (4,)))
    for i in chains:
        n = orders[i]
        K[i, offs[i] : offs[i + 1]] *= scale ** (n - np.arange(n))
        if Ks is not None:
            Ks[i] *= scale ** (n + 1)
    return K if Ks is None else (K, Ks)


def sls_outer_lqr_gain(q12: float = 10.0, q3: float = 1.0, r: float = 0.1) -> np.ndarray:
    """The Section 4.3.3 LQR gain: ``Q = blockdiag(10 I4, 10 I4, I2)``, ``R = 0.1 I3`` on chains (4, 4, 2)."""
    A, B = brunovsky([4, 4, 2])
    Q = np.diag([q12] * 8 + [q3] * 2)
    return _block_diagonal(_lqr(A, B, Q, r * np.eye(3)), [4, 4, 2])
