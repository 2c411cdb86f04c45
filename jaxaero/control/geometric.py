"""Geometric controllers the QSF is compared with: the slung-load GC of [3] and the SE(3) quadrotor control.

1. :func:`sls_geometric_controller` -- the three-loop geometric controller of Sreenath, Lee and Kumar,
   "Geometric control and differential flatness of a quadrotor UAV with a cable-suspended load",
   CDC 2013 (reference [3] of the thesis, the "GC" of Section 3.2): load position -> cable direction
   -> quadrotor attitude, with the flatness-based feedforward (desired cable direction q_d and its
   first two derivatives, desired attitude R_d, angular velocity Omega_d and acceleration dOmega_d)
   computed by Taylor-mode autodiff (``jax.experimental.jet``) through the flatness map from the
   reference ``y_d(t) = (p_Ld(t), psi_d(t))`` -- nothing is differentiated by hand.
2. :func:`se3_controller` -- Lee, Leok and McClamroch, "Geometric tracking control of a quadrotor UAV
   on SE(3)", CDC 2010, for the Chapter 6 quadrotor ``s = [p, eta, v, omega]`` (6.23).

Frames (thesis, Section 2.1): navigation frame NED (n3 down), body frame forward-right-down, ZYX Euler
angles, ``q`` the unit vector from the quadrotor to the load, thrust ``u_bar >= 0`` along ``-b3``.

Conversion from the paper's z-up convention
-------------------------------------------
[3] writes the model with ``e3`` up, gravity ``-g e3``, thrust ``+f R e3`` and a body frame
forward-left-up. The map ``N = diag(1, -1, -1)`` (a proper rotation, pi about n1) takes z-up world and
FLU body coordinates to NED and FRD: ``x_ned = N x_zup``, ``R_ned = N R_zup N``, body vectors
(Omega, M) ``-> N (.)``, ``q_ned = N q_zup``, ``psi_ned = -psi_zup``, and ``N J N = J`` for the diagonal
inertia. Because ``N`` is a rotation, cross and dot products are preserved, so every formula of [3]
keeps its form with the substitutions ``e3 -> -n3`` (world) and ``R e3 -> -R n3`` (thrust axis):

* load position loop ``A = -k_x e_x - k_v e_v + (m_Q + m_L)(a_Ld - g n3) + m_Q L <dq, dq> q``,
  ``q_c = -A / |A|`` (hover: ``A = -(m_Q + m_L) g n3``, ``q_c = n3``: the load hangs below);
* cable loop ``e_q = S(q)^2 q_c``, ``e_dq = dq - (q_d x dq_d) x q``,
  ``F = (A.q) q + k_q e_q + k_w e_dq - m_Q L <q, q_d x dq_d> (q x dq) - m_Q L (q_d x ddq_d) x q``;
* thrust ``u_bar = F . (-R n3)``, commanded thrust axis ``b3_c = -F / |F|`` (b3 points down);
* attitude loop ``e_R = vee(R_c^T R - R^T R_c) / 2``, ``e_W = Omega - R^T R_c Omega_d``,
  ``tau = -k_R e_R - k_W e_W + Omega x J Omega - J (S(Omega) R^T R_c Omega_d - R^T R_c dOmega_d)``.

Lee-Leok-McClamroch (2010) already write ``m dv = m g e3 - f R e3`` with ``e3`` down, so the SE(3)
controller needs no conversion beyond naming ``e3 = n3``.

Forms implemented (and why)
---------------------------
* Feedforward as in [3]'s own implementation: ``q_c`` (the error term) comes from the feedback ``A``,
  while ``dq_d, ddq_d, Omega_d, dOmega_d`` come from the flatness map of the reference (they would need
  derivatives of the closed loop otherwise, which depend on the input being computed). The flatness
  map of the GC's own model (point-mass load, massless rod, no drag):
  ``T q = m_L (g n3 - a_L)``, ``q_d = Tq / |Tq|``, ``p_Q = p_L - L q_d``,
  ``u_bar b3 = Tq + m_Q (g n3 - a_Q)`` (b3 = R n3), ``R_d = R(b3, psi_d)``; ``Omega_d = vee(R_d^T dR_d)``,
  ``dOmega_d = vee(skew(R_d^T ddR_d))``. It needs ``y_d`` up to order 6.
* Yaw: the commanded frame is built so that its ZYX yaw is exactly ``psi_d``
  (``b1_c = h x b3_c / |h x b3_c|``, ``h = [-s_psi, c_psi, 0]``, ``b2_c = b3_c x b1_c``), because the
  thesis's yaw output is the ZYX Euler angle (the QSF tracks it). [3] and Lee 2010 project a heading
  vector ``b1_d = [c_psi, s_psi, 0]`` instead; the two differ by O(tilt^2) in yaw and coincide in hover.
* Rod mass ``m_C``, rotor drag (D, A, B) and the disturbances f_e, tau_e are *not* modelled by the GC
  (as in the thesis's comparison); they act only in the plant (``jaxaero.models.sls``).

Singular states are flagged in ``aux["singular"]`` (never a silent NaN): ``|A| ~ 0`` (no cable
direction), ``|F| ~ 0`` (no thrust axis), ``b3_c`` parallel to ``h`` (pitch +-90 deg), a degenerate
reference flatness map (``Tq ~ 0``, free-fall reference), ``cos(beta) ~ 0`` or ``cos(theta) ~ 0``
(the thesis's coordinates). Safe ``jnp.where`` branches keep values and gradients finite there.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import jet
from jax.typing import ArrayLike, DTypeLike

from jaxaero import sim
from jaxaero._pytree import check_arg, check_positive, check_shape, pytree_dataclass
from jaxaero.models import rotations as rot
from jaxaero.trajectories import Reference, derivatives

__all__ = [
    "SLSGCModel",
    "SLSGCGains",
    "SLSFlatRef",
    "QuadSE3Model",
    "SE3Gains",
    "QuadFlatRef",
    "frame_from_axis_yaw",
    "sls_flat_reference",
    "sls_gc_law",
    "sls_geometric_controller",
    "quad_flat_reference",
    "se3_law",
    "se3_controller",
    "sls_state_to_geometric",
]

_EPS = 1e-6

# full 16-state SLS layout of jaxaero.models.sls (documented there; repeated here only as slices so
# that this module does not need the model to import): x = [p_L, alpha, beta, eta, v_L, g_a, g_b, w]
_P_L, _AB, _ETA, _V_L, _GAB, _OMEGA = (
    slice(0, 3),
    slice(3, 5),
    slice(5, 8),
    slice(8, 11),
    slice(11, 13),
    slice(13, 16),
)


def _safe_norm(v: jax.Array, eps: float = _EPS) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(|v|, v / |v|, small)`` with the division guarded where ``|v| < eps`` (finite gradients)."""
    n2 = jnp.sum(v * v)
    small = n2 < eps * eps
    n = jnp.sqrt(jnp.where(small, 1.0, n2))
    n = jnp.where(small, 0.0, n)
    unit = v / jnp.where(small, 1.0, n)
    return n, unit, small


def _model_arrays(model: Any, dtype: DTypeLike, *names: str) -> tuple[jax.Array, ...]:
    """``model``'s fields ``names`` as arrays of ``dtype``, then the NED down axis ``n3 = e_3``."""
    return (*(jnp.asarray(getattr(model, k), dtype) for k in names), jnp.array([0.0, 0.0, 1.0], dtype))


def _vee_skew(M: jax.Array) -> jax.Array:
    """vee of the skew-symmetric part of a 3x3 matrix."""
    return rot.vee(0.5 * (M - M.T))


# ----------------------------------------------------------------------------------------------
# parameters


def _numeric(v: Any) -> bool:
    """True for concrete numbers/arrays (not tracers, None or the placeholders JAX unflattens with)."""
    if v is None or isinstance(v, jax.core.Tracer):
        return False
    try:
        return np.asarray(v).dtype.kind in "biuf"
    except Exception:  # noqa: BLE001
        return False


def _as_vec3(v: Any) -> Any:
    """A float array; a scalar is broadcast to (3,). Batched (..., 3) values and non-numeric pytree
    placeholders pass through unchanged (pytree unflattening re-runs ``__init__``)."""
    if not _numeric(v):
        return v
    a = jnp.asarray(v, dtype=jnp.result_type(float))
    return jnp.broadcast_to(a, (3,)) if a.ndim == 0 else a


def _all_numeric(obj: Any, names: Sequence[str]) -> bool:
    return all(_numeric(getattr(obj, n)) for n in names)


def _positive_vec3_fields(obj: Any, names: Sequence[str]) -> None:
    """``__post_init__`` of a gains dataclass: each field in ``names`` as a float (3,) (a scalar broadcast),
    checked positive with the class's name in the error; placeholders (pytree unflattening) pass through."""
    for name in names:
        object.__setattr__(obj, name, _as_vec3(getattr(obj, name)))
    if _all_numeric(obj, names):
        for name in names:
            check_shape(type(obj).__name__, name, getattr(obj, name), (3,))
            check_positive(type(obj).__name__, name, getattr(obj, name))


def _get(obj: Any, names: Sequence[str], owner: str) -> Any:
    for n in names:
        if hasattr(obj, n):
            return getattr(obj, n)
    raise ValueError(f"{owner}: parameter object {type(obj).__name__} has none of the fields {names}")


@pytree_dataclass
class SLSGCModel:
    """What the GC of [3] knows about the SLS: a quadrotor with a point-mass load on a massless rod.

    Attributes:
      m_Q: quadrotor mass [kg], > 0.
      m_L: load mass [kg], > 0.
      L: cable length [m], > 0.
      J: (3,) quadrotor principal inertias [kg m^2], > 0.
      g: gravity [m/s^2], > 0.
    """

    m_Q: Any = 1.6
    m_L: Any = 0.16
    L: Any = 1.0
    J: Any = (0.03, 0.03, 0.05)
    g: Any = 9.81

    def __post_init__(self) -> None:
        object.__setattr__(self, "J", _as_vec3(self.J))
        if not _all_numeric(self, ("m_Q", "m_L", "L", "g", "J")):
            return  # traced or placeholder leaves: validated where they are concrete
        for name in ("m_Q", "m_L", "L", "g"):
            check_positive("SLSGCModel", name, getattr(self, name))
        check_shape("SLSGCModel", "J", self.J, (3,))
        check_positive("SLSGCModel", "J", self.J)

    @classmethod
    def from_sls(cls, p: Any) -> "SLSGCModel":
        """The GC's model from full SLS parameters (``jaxaero.models.sls.SLSParams``).

        Keeps ``m_Q, m_L, L, J, g``; the rod mass and the drag matrices are deliberately dropped
        (unmodelled by [3], present in the plant).
        """
        J = jnp.asarray(_get(p, ("J",), "SLSGCModel.from_sls"))
        if J.ndim == 2:
            J = jnp.diagonal(J)
        return cls(
            m_Q=_get(p, ("m_Q", "mQ", "m"), "SLSGCModel.from_sls"),
            m_L=_get(p, ("m_L", "mL", "m_p"), "SLSGCModel.from_sls"),
            L=_get(p, ("L", "l"), "SLSGCModel.from_sls"),
            J=J,
            g=_get(p, ("g",), "SLSGCModel.from_sls"),
        )


@pytree_dataclass
class SLSGCGains:
    """Gains of the three loops of [3] (each (3,) diagonal, or a scalar broadcast to (3,)).

    Attributes:
      k_x, k_v: load position / velocity gains [N/m, N s/m], > 0.
      k_q, k_w: cable direction / cable rate gains [N, N s], > 0.
      k_R, k_W: attitude / body-rate gains [N m, N m s], > 0.
    """

    k_x: Any = (2.5, 2.5, 2.5)
    k_v: Any = (3.8, 3.8, 3.8)
    k_q: Any = (40.0, 40.0, 40.0)
    k_w: Any = (14.4, 14.4, 14.4)
    k_R: Any = (18.75, 18.75, 31.25)
    k_W: Any = (1.35, 1.35, 2.25)

    def __post_init__(self) -> None:
        _positive_vec3_fields(self, ("k_x", "k_v", "k_q", "k_w", "k_R", "k_W"))

    @classmethod
    def from_bandwidths(
        cls, model: SLSGCModel, w_x: ArrayLike = 1.2, w_q: ArrayLike = 5.0, w_R: ArrayLike = 25.0, zeta: ArrayLike = 0.9
    ) -> "SLSGCGains":
        """Gains that place each loop's linearised error dynamics at natural frequency ``w`` [rad/s].

        Load position: ``(m_Q + m_L) e'' = -k_x e - k_v e'``; cable: ``m_Q L e_q'' = -k_q e_q - k_w e_q'``;
        attitude: ``J e_R'' = -k_R e_R - k_W e_R'`` (per axis). Time-scale separation needs
        ``w_x << w_q << w_R``.
        """
        mt = model.m_Q + model.m_L
        mql = model.m_Q * model.L
        ones = jnp.ones(3)
        return cls(
            k_x=mt * w_x**2 * ones,
            k_v=2 * zeta * w_x * mt * ones,
            k_q=mql * w_q**2 * ones,
            k_w=2 * zeta * w_q * mql * ones,
            k_R=model.J * w_R**2,
            k_W=2 * zeta * w_R * model.J,
        )


# ----------------------------------------------------------------------------------------------
# shared geometry


def frame_from_axis_yaw(b3: jax.Array, psi: ArrayLike) -> tuple[jax.Array, jax.Array]:
    """Rotation ``R = [b1, b2, b3]`` with third column ``b3`` and ZYX yaw exactly ``psi``.

    ``b1 = h x b3 / |h x b3|`` with ``h = [-sin psi, cos psi, 0]`` (so ``R e1`` lies in the vertical
    plane of heading psi), ``b2 = b3 x b1``. Returns ``(R (3, 3), singular)``; singular when ``b3`` is
    parallel to ``h`` (pitch +-90 deg).
    """
    h = jnp.stack([-jnp.sin(psi), jnp.cos(psi), jnp.zeros_like(psi)])
    _, b1, small = _safe_norm(jnp.cross(h, b3))
    b2 = jnp.cross(b3, b1)
    return jnp.stack([b1, b2, b3], axis=1), small


def _attitude_law(
    R: jax.Array,
    Omega: jax.Array,
    Rc: jax.Array,
    Omega_d: jax.Array,
    dOmega_d: jax.Array,
    J: jax.Array,
    k_R: jax.Array,
    k_W: jax.Array,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Lee et al. attitude tracking moment (Lee 2010 eq. (16), [3] eq. (24)); returns (tau, e_R, e_W)."""
    e_R = 0.5 * rot.vee(Rc.T @ R - R.T @ Rc)
    RtRc = R.T @ Rc
    e_W = Omega - RtRc @ Omega_d
    tau = (
        -k_R * e_R - k_W * e_W + jnp.cross(Omega, J * Omega) - J * (rot.skew(Omega) @ RtRc @ Omega_d - RtRc @ dOmega_d)
    )
    return tau, e_R, e_W


def _omega_from_R_series(R0: jax.Array, R1: jax.Array, R2: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Omega = vee(R^T R'), dOmega = vee(skew(R^T R'')) from the Taylor derivatives of R(t)."""
    W = _vee_skew(R0.T @ R1)
    dW = _vee_skew(R0.T @ R2)
    return W, dW


# ----------------------------------------------------------------------------------------------
# SLS: flatness map of the GC model


class SLSFlatRef(NamedTuple):
    """Nominal SLS motion along a reference, from the flatness map of the GC model (NED, SI units).

    p_L, v_L, a_L: (3,) load position, velocity, acceleration. q, dq, ddq: (3,) cable direction and
    its first two time derivatives. R: (3, 3) quadrotor attitude; Omega, dOmega: (3,) body rate and
    its derivative. u: (4,) nominal input ``[u_bar, tau]``. psi: reference yaw [rad]. singular: bool (``|Tq| ~ 0`` or pitch 90).
    """

    p_L: jax.Array
    v_L: jax.Array
    a_L: jax.Array
    q: jax.Array
    dq: jax.Array
    ddq: jax.Array
    R: jax.Array
    Omega: jax.Array
    dOmega: jax.Array
    u: jax.Array
    psi: jax.Array
    singular: jax.Array


def _flat_attitude(
    R_of: Callable[..., jax.Array],
    primals: tuple[jax.Array, ...],
    series: tuple[list[jax.Array], ...],
    fb3: jax.Array,
    psi0: jax.Array,
    J: jax.Array,
) -> tuple[dict[str, jax.Array], jax.Array]:
    """Attitude, body rate, body acceleration and input along a flat reference.

    ``R_of(*primals)`` is the attitude (3.4) whose b3 is the thrust direction ``fb3 / |fb3|`` with yaw
    ``psi0``; its jet to second order (``series``: the first and second derivatives of the primals)
    gives ``R, R', R''`` and hence ``Omega, Omega'`` (``_omega_from_R_series``), and the input is
    ``u = [|fb3|, J Omega' + Omega x J Omega]`` (thrust [N], torques [N m]). Returns ``(fields, singular)``:
    the fields the flat references share, ``R (3, 3), Omega (3,), dOmega (3,), u (4,), psi`` (``= psi0``),
    and singular: ``|fb3|`` near 0 or the yaw frame degenerate.
    """
    R0, (R1, R2) = jet.jet(R_of, primals, series)
    f, b3, small_f = _safe_norm(fb3)
    _, sing_yaw = frame_from_axis_yaw(b3, psi0)
    W, dW = _omega_from_R_series(R0, R1, R2)
    tau = J * dW + jnp.cross(W, J * W)
    u = jnp.concatenate([f[None], tau])
    return dict(R=R0, Omega=W, dOmega=dW, u=u, psi=psi0), small_f | sing_yaw


def sls_flat_reference(model: SLSGCModel, Y: ArrayLike) -> SLSFlatRef:
    """Evaluate the flatness map of the GC model by Taylor mode (``jet``) from reference derivatives.

    Args:
      model: :class:`SLSGCModel`.
      Y: (4, 7) derivatives ``0..6`` of ``y_d = [p_Ld (3) m, psi_d rad]``
        (``jaxaero.trajectories.derivatives(ref, t, 6)``).

    The map (NED): ``Tq = m_L (g n3 - a_L)``, ``q = Tq/|Tq|``; ``a_Q = a_L - L q''``;
    ``u_bar b3 = Tq + m_Q (g n3 - a_Q)``, ``R = frame_from_axis_yaw(b3, psi)``. ``jet`` pushes the
    derivative series of ``a_L`` through ``q(.)`` (orders 1..4, so ``a_Q`` is known to order 2),
    then the series of ``(a_Q, a_L, psi)`` through ``(b3, R)(.)`` (orders 1..2).
    """
    Y = jnp.asarray(Y)
    dt_ = Y.dtype
    g, mL, mQ, L, J, n3 = _model_arrays(model, dt_, "g", "m_L", "m_Q", "L", "J")
    P = Y[:3]
    psi = Y[3]

    def q_of_a(a):
        return _safe_norm(mL * (g * n3 - a))[1]

    q0, qs = jet.jet(q_of_a, (P[:, 2],), ([P[:, 3], P[:, 4], P[:, 5], P[:, 6]],))
    singular_T = _safe_norm(mL * (g * n3 - P[:, 2]))[2]
    q1, q2, q3, q4 = qs
    aQ0, aQ1, aQ2 = P[:, 2] - L * q2, P[:, 3] - L * q3, P[:, 4] - L * q4

    def R_of(aQ, aL, ps):
        fb3 = mL * (g * n3 - aL) + mQ * (g * n3 - aQ)
        _, b3, _ = _safe_norm(fb3)
        R, _ = frame_from_axis_yaw(b3, ps)
        return R

    fb3 = mL * (g * n3 - P[:, 2]) + mQ * (g * n3 - aQ0)
    att, sing_att = _flat_attitude(
        R_of, (aQ0, P[:, 2], psi[0]), ([aQ1, aQ2], [P[:, 3], P[:, 4]], [psi[1], psi[2]]), fb3, psi[0], J
    )
    return SLSFlatRef(p_L=P[:, 0], v_L=P[:, 1], a_L=P[:, 2], q=q0, dq=q1, ddq=q2, **att, singular=singular_T | sing_att)


def sls_state_to_geometric(
    x: jax.Array,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
    """Geometric quantities of the full 16-state SLS state (layout of ``jaxaero.models.sls``).

    Returns ``(p_L, v_L, q, dq, R, Omega, singular)`` with ``q = pendulum_q(alpha, beta)``,
    ``dq = omega_L x q`` (2.6a), ``omega_L`` from (2.12), ``R = euler_to_R(eta)``; singular where
    ``|cos beta|`` or ``|cos theta|`` < 1e-6 (the thesis's coordinates; (2.14)).
    """
    alpha, beta = x[3], x[4]
    q = rot.pendulum_q(alpha, beta)
    wL = rot.pendulum_omega_map(alpha) @ x[_GAB]
    dq = jnp.cross(wL, q)
    R = rot.euler_to_R(x[_ETA])
    sing = (jnp.abs(jnp.cos(beta)) < 1e-6) | (jnp.abs(jnp.cos(x[6])) < 1e-6)
    return x[_P_L], x[_V_L], q, dq, R, x[_OMEGA], sing


def sls_gc_law(
    x: ArrayLike, ref: SLSFlatRef, model: SLSGCModel, gains: SLSGCGains
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """The GC of [3] (NED form, see module docstring) at one state.

    Args:
      x: (16,) full SLS state ``[p_L, alpha, beta, eta, v_L, gamma_alpha, gamma_beta, omega]``.
      ref: :class:`SLSFlatRef` at the current time.
      model: :class:`SLSGCModel`; gains: :class:`SLSGCGains`.

    Returns:
      ``(u (4,) [u_bar N, tau N m], aux)`` with aux keys ``e_x, e_v, e_q, e_dq, e_R, e_W`` (3,),
      ``q_c`` (3,), ``R_c`` (3, 3), ``singular`` (bool), ``thrust_negative`` (bool: ``F.(-R n3) < 0``,
      which the plant cannot realise; the input is returned as computed).
    """
    check_arg("geometric.sls_gc_law", "x", x, 16)
    x = jnp.asarray(x)
    dt_ = x.dtype
    g, mL, mQ, L, J, n3 = _model_arrays(model, dt_, "g", "m_L", "m_Q", "L", "J")
    p_L, v_L, q, dq, R, Omega, sing_x = sls_state_to_geometric(x)

    # load position loop
    e_x = p_L - ref.p_L
    e_v = v_L - ref.v_L
    A = -gains.k_x * e_x - gains.k_v * e_v + (mQ + mL) * (ref.a_L - g * n3) + mQ * L * jnp.dot(dq, dq) * q
    _, a_unit, small_A = _safe_norm(A)
    q_c = -a_unit

    # cable direction loop
    Sq = rot.skew(q)
    e_q = Sq @ (Sq @ q_c)
    wq_d = jnp.cross(ref.q, ref.dq)
    e_dq = dq - jnp.cross(wq_d, q)
    F_n = jnp.dot(A, q) * q
    F_pd = -gains.k_q * e_q - gains.k_w * e_dq
    F_ff = mQ * L * jnp.dot(q, wq_d) * jnp.cross(q, dq) + mQ * L * jnp.cross(jnp.cross(ref.q, ref.ddq), q)
    F = F_n - F_pd - F_ff

    # thrust and attitude loop
    b3 = R @ n3
    u_bar = -jnp.dot(F, b3)
    _, f_unit, small_F = _safe_norm(F)
    b3_c = -f_unit
    Rc, sing_yaw = frame_from_axis_yaw(b3_c, ref.psi)
    tau, e_R, e_W = _attitude_law(R, Omega, Rc, ref.Omega, ref.dOmega, J, gains.k_R, gains.k_W)
    u = jnp.concatenate([u_bar[None], tau])
    singular = sing_x | small_A | small_F | sing_yaw | ref.singular | ~jnp.all(jnp.isfinite(u))
    u = jnp.where(jnp.all(jnp.isfinite(u)), u, jnp.zeros_like(u))
    aux = dict(
        e_x=e_x,
        e_v=e_v,
        e_q=e_q,
        e_dq=e_dq,
        e_R=e_R,
        e_W=e_W,
        q_c=q_c,
        R_c=Rc,
        singular=singular,
        thrust_negative=u_bar < 0,
    )
    return u, aux


def sls_geometric_controller(model: SLSGCModel, gains: SLSGCGains, ref: Reference) -> sim.Controller:
    """The GC of [3] as a :class:`jaxaero.sim.Controller` for the full 16-state SLS plant.

    Args:
      model: what the GC knows (:class:`SLSGCModel`, e.g. ``SLSGCModel.from_sls(SLSParams.table_3_1())``).
      gains: :class:`SLSGCGains`.
      ref: reference ``ref(t) -> (4,)`` ``[p_Ld (3) m, psi_d rad]`` (NED; e.g.
        ``jaxaero.trajectories.figure8_sls``); its derivatives up to order 6 are taken by Taylor mode.

    Returns:
      ``Controller`` (stateless) whose ``update`` returns ``u = [u_bar, tau]`` and the aux dict of
      :func:`sls_gc_law` (``singular``, errors).
    """

    def update(t, y, cstate):
        Y = derivatives(ref, t, 6).astype(y.dtype)
        r = sls_flat_reference(model, Y)
        u, aux = sls_gc_law(y, r, model, gains)
        aux = dict(
            singular=aux["singular"],
            thrust_negative=aux["thrust_negative"],
            e_x=aux["e_x"],
            e_q=aux["e_q"],
            e_R=aux["e_R"],
        )
        return u, cstate, aux

    return sim.Controller(init=lambda x0: (), update=update)


# ----------------------------------------------------------------------------------------------
# quadrotor: Lee, Leok, McClamroch SE(3) tracking control


@pytree_dataclass
class QuadSE3Model:
    """What the SE(3) controller knows: quadrotor mass m [kg], inertias J (3,) [kg m^2], gravity g."""

    m: Any = 0.5
    J: Any = (0.0135, 0.0135, 0.024)
    g: Any = 9.81

    def __post_init__(self) -> None:
        object.__setattr__(self, "J", _as_vec3(self.J))
        if not _all_numeric(self, ("m", "J", "g")):
            return
        check_positive("QuadSE3Model", "m", self.m)
        check_positive("QuadSE3Model", "g", self.g)
        check_shape("QuadSE3Model", "J", self.J, (3,))
        check_positive("QuadSE3Model", "J", self.J)

    @classmethod
    def from_quad(cls, p: Any) -> "QuadSE3Model":
        """From ``jaxaero.models.quadrotor.QuadParams`` (fields m, J, g)."""
        return cls(
            m=_get(p, ("m",), "QuadSE3Model.from_quad"),
            J=_get(p, ("J",), "QuadSE3Model.from_quad"),
            g=_get(p, ("g",), "QuadSE3Model.from_quad"),
        )


@pytree_dataclass
class SE3Gains:
    """Lee 2010 gains, each (3,) diagonal or scalar: k_x [N/m], k_v [N s/m], k_R [N m], k_W [N m s], > 0."""

    k_x: Any = (2.0, 2.0, 2.0)
    k_v: Any = (1.4, 1.4, 1.4)
    k_R: Any = (5.4, 5.4, 9.6)
    k_W: Any = (0.486, 0.486, 0.864)

    def __post_init__(self) -> None:
        _positive_vec3_fields(self, ("k_x", "k_v", "k_R", "k_W"))

    @classmethod
    def from_bandwidths(
        cls, model: QuadSE3Model, w_x: ArrayLike = 2.0, w_R: ArrayLike = 20.0, zeta: ArrayLike = 0.9
    ) -> "SE3Gains":
        """Gains placing the linearised position / attitude loops at ``w_x`` / ``w_R`` rad/s, damping zeta."""
        ones = jnp.ones(3)
        return cls(
            k_x=model.m * w_x**2 * ones,
            k_v=2 * zeta * w_x * model.m * ones,
            k_R=model.J * w_R**2,
            k_W=2 * zeta * w_R * model.J,
        )


class QuadFlatRef(NamedTuple):
    """Nominal quadrotor motion from the flatness map ``(p, psi) -> (R, Omega, dOmega, u)``."""

    p: jax.Array
    v: jax.Array
    a: jax.Array
    R: jax.Array
    Omega: jax.Array
    dOmega: jax.Array
    u: jax.Array
    psi: jax.Array
    singular: jax.Array


def quad_flat_reference(model: QuadSE3Model, Y: ArrayLike) -> QuadFlatRef:
    """Quadrotor flatness map by ``jet``: ``u b3 = m (g n3 - a)``, ``R = frame_from_axis_yaw(b3, psi)``.

    Args:
      Y: (4, 5) derivatives ``0..4`` of ``[p_d (3) m, psi_d rad]`` (NED).
    """
    Y = jnp.asarray(Y)
    dt_ = Y.dtype
    g, m, J, n3 = _model_arrays(model, dt_, "g", "m", "J")
    P, psi = Y[:3], Y[3]

    def R_of(a, ps):
        _, b3, _ = _safe_norm(m * (g * n3 - a))
        return frame_from_axis_yaw(b3, ps)[0]

    att, singular = _flat_attitude(
        R_of, (P[:, 2], psi[0]), ([P[:, 3], P[:, 4]], [psi[1], psi[2]]), m * (g * n3 - P[:, 2]), psi[0], J
    )
    return QuadFlatRef(p=P[:, 0], v=P[:, 1], a=P[:, 2], **att, singular=singular)


def se3_law(
    s: ArrayLike, ref: QuadFlatRef, model: QuadSE3Model, gains: SE3Gains
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Lee-Leok-McClamroch SE(3) tracking law at one Chapter 6 state ``s = [p, eta, v, omega]`` (12,).

    ``F = -k_x e_x - k_v e_v - m g n3 + m a_d`` (the force ``-u R n3`` should produce), ``u = -F . R n3``,
    ``b3_c = -F/|F|``, ``R_c = frame_from_axis_yaw(b3_c, psi_d)``, moment as in Lee 2010 (16) with the
    flatness feedforward ``Omega_d, dOmega_d`` of :func:`quad_flat_reference` (Lee 2010 differentiates
    ``R_c`` along the closed loop; at zero error the two coincide).

    Returns ``(u (4,), aux)`` with ``e_x, e_v, e_R, e_W, singular``.
    """
    check_arg("geometric.se3_law", "s", s, 12)
    s = jnp.asarray(s)
    dt_ = s.dtype
    g, m, J, n3 = _model_arrays(model, dt_, "g", "m", "J")
    p, eta, v, Omega = s[0:3], s[3:6], s[6:9], s[9:12]
    R = rot.euler_to_R(eta)
    e_x, e_v = p - ref.p, v - ref.v
    F = -gains.k_x * e_x - gains.k_v * e_v - m * g * n3 + m * ref.a
    u_bar = -jnp.dot(F, R @ n3)
    _, f_unit, small_F = _safe_norm(F)
    Rc, sing_yaw = frame_from_axis_yaw(-f_unit, ref.psi)
    tau, e_R, e_W = _attitude_law(R, Omega, Rc, ref.Omega, ref.dOmega, J, gains.k_R, gains.k_W)
    u = jnp.concatenate([u_bar[None], tau])
    singular = small_F | sing_yaw | ref.singular | (jnp.abs(jnp.cos(eta[1])) < 1e-6) | ~jnp.all(jnp.isfinite(u))
    u = jnp.where(jnp.all(jnp.isfinite(u)), u, jnp.zeros_like(u))
    return u, dict(e_x=e_x, e_v=e_v, e_R=e_R, e_W=e_W, R_c=Rc, singular=singular)


def se3_controller(model: QuadSE3Model, gains: SE3Gains, ref: Reference) -> sim.Controller:
    """Lee 2010 SE(3) tracking control as a :class:`jaxaero.sim.Controller` for ``jaxaero.models.quadrotor``.

    Args:
      ref: ``ref(t) -> (4,)`` ``[p_d (3) m, psi_d rad]`` (NED); derivatives to order 4 by Taylor mode.
    """

    def update(t, y, cstate):
        r = quad_flat_reference(model, derivatives(ref, t, 4).astype(y.dtype))
        u, aux = se3_law(y, r, model, gains)
        return u, cstate, dict(singular=aux["singular"], e_x=aux["e_x"], e_R=aux["e_R"])

    return sim.Controller(init=lambda x0: (), update=update)
