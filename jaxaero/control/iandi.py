"""Immersion-and-invariance (I&I) adaptive hybrid force-motion control (thesis Chapter 5).

Pieces, each a pure function (and :class:`jaxaero.sim.Controller` factories around them):

1. I&I preliminaries (Section 5.1)
   - the scalar example (5.18)-(5.25): :func:`scalar_example_dynamics`, :func:`scalar_example_control`,
     :func:`scalar_example_lyapunov`;
   - the manifold error ``z = theta_hat - theta + beta(x)`` (5.11): :func:`manifold_error`;
   - the adaptive law of Theorem 5.1.2 (5.30)-(5.36) for any ``f, g, Phi, dV/dx1``:
     :class:`Thm512System`, :func:`thm512_beta`, :func:`thm512_control`, :func:`thm512_update`,
     :func:`thm512_z`, :func:`thm512_z_dot`.
2. The planar Cartesian manipulator on a line of unknown slope (Section 5.2): the exact hybrid
   controller (5.45), the Lyapunov adaptive controller (5.49)/(5.53) and the I&I adaptive controller
   (5.56)-(5.61); :func:`cartesian_exact_law`, :func:`cartesian_lyapunov_law`, :func:`cartesian_iandi_law`.
3. The 2-DoF arm (Section 5.2.3): the I&I law in task space (5.73)-(5.75), :func:`arm_iandi_law`.
4. The hexarotor on an unknown plane (Section 5.4): the nominal law (5.109)-(5.113)
   :func:`plane_nominal_law`, the I&I law (5.114), (5.116)-(5.120) in a measurable form
   :func:`plane_iandi_law`, and the full controller :func:`plane_controller` (3-DoF or 1-DoF force
   sensor, SE(3) attitude loop, allocation to rotor speeds, guarded approach, hysteresis switching,
   lift-off) with :class:`PlaneContactGains`; derivations in the comment block before them.

Forms implemented where the printed derivations slip (each verified by simulation in
``tests/control/test_iandi.py``):

- (5.45b) uses ``x2`` for ``q2``; implemented with ``q2``.
- Theorem 5.1.2: with ``x2_dot = theta2 u + Phi theta1`` the law (5.33) multiplies by
  ``theta2_hat + beta2``, so ``theta2_hat`` estimates ``1 / theta2`` (not ``theta2``); ``z`` is formed
  accordingly. The off-manifold dynamics are then
  ``z_dot = -[gamma1 Phi; gamma2 W] (Phi z1 + theta2 W z2)`` with ``W = k x2 + eps V' g + Phi theta1_tilde``
  where ``theta1_tilde = theta1_hat + beta1``, and ``z1^2/(2 gamma1) + theta2 z2^2/(2 gamma2)`` is
  non-increasing.
- (5.53) (Lyapunov law) contains the unknown slope ``A``; implemented with the estimate ``A_hat`` in its
  place (certainty equivalence; ``A_law`` overrides it). Either way ``A_hat_dot`` is proportional to
  ``e2_dot``, so the estimate freezes when the motion stops and the steady state satisfies
  ``kp e2 (1 + A A_hat) = -A_tilde s`` with ``s = kf (f_d - f1) + f1`` (= ``f_d`` for ``kf = 1``).
- (5.61) prints ``gamma (-kp q2_dot^2 + v^2 + (f_d - f1))``; the cancellation in (5.62) needs
  ``f_d (f_d - f1)``, which is what is implemented. Then, for a set point,
  ``z_dot = -gamma A (r^2 + f_d^2) z / (1 + A^2)`` with ``r = kp e2 + kv e2_dot``: the estimate
  converges for ``gamma A > 0`` (the sign of the slope must be known).
- Sign conventions: the thesis's ``v = kp q2 + kv q2_dot`` of (5.58) (error coordinates ``q2 -> q2 - q2d``)
  equals ``-r`` here; the laws are written with ``e2 = q2d - q2`` as in (5.45).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxaero._pytree import check, check_nonnegative, check_positive, pytree_dataclass
from jaxaero.models import manipulators as man
from jaxaero.sim import Controller
from jaxaero.trajectories import derivatives

__all__ = [
    "scalar_example_dynamics",
    "scalar_example_control",
    "scalar_example_lyapunov",
    "scalar_example_vdot_bound",
    "manifold_error",
    "Thm512System",
    "Thm512Gains",
    "thm512_beta",
    "thm512_control",
    "thm512_update",
    "thm512_z",
    "thm512_z_dot",
    "thm512_closed_loop",
    "HybridGains",
    "cartesian_exact_law",
    "cartesian_lyapunov_law",
    "cartesian_iandi_law",
    "cartesian_iandi_beta",
    "cartesian_iandi_z",
    "cartesian_iandi_z_rate",
    "cartesian_iandi_ode",
    "cartesian_controller",
    "arm_iandi_law",
    "arm_controller",
    "PlaneContactGains",
    "plane_iandi_law",
    "plane_nominal_law",
    "plane_z",
    "PlaneControllerState",
    "plane_controller",
    "MODE_APPROACH",
    "MODE_CONTACT",
    "MODE_RETREAT",
]

Array = jax.Array


# ----------------------------------------------------------------------------------------------
# 1. preliminaries: the scalar example (5.18)-(5.25)


def scalar_example_dynamics(x: Array, u: Array, theta: Array) -> Array:
    """The example (5.18)-(5.19): ``x1_dot = -x1 + theta x1^3 x2``, ``x2_dot = u``; returns (2,)."""
    return jnp.stack([-x[0] + theta * x[0] ** 3 * x[1], u])


def scalar_example_control(x: Array) -> Array:
    """The I&I control (5.24) ``u = -(2 + x1^8) x2``: it does not use theta (the manifold is ``x2 = 0``)."""
    return -(2.0 + x[0] ** 8) * x[1]


def scalar_example_lyapunov(x: Array, theta: Array) -> Array:
    """``V = (x1^2 + theta^2 x2^2) / 2`` of Section 5.1."""
    return 0.5 * (x[0] ** 2 + theta**2 * x[1] ** 2)


def scalar_example_vdot_bound(x: Array, theta: Array) -> Array:
    """The right-hand side of (5.25): ``-3/4 x1^2 - theta^2 x2^2 (2 + x1^8 - x1^6)`` (an upper bound of V_dot)."""
    return -0.75 * x[0] ** 2 - theta**2 * x[1] ** 2 * (2.0 + x[0] ** 8 - x[0] ** 6)


def manifold_error(theta_hat: Array, theta: Array, beta: Array) -> Array:
    """The off-manifold coordinate (5.11) ``z = theta_hat - theta + beta(x)``."""
    return theta_hat - theta + beta


# ----------------------------------------------------------------------------------------------
# Theorem 5.1.2 (5.30)-(5.36)


class Thm512System(NamedTuple):
    """The system class of Theorem 5.1.2 (5.30)-(5.31), given by callables of scalars.

    ``x1_dot = f(x1) + g(x1) x2``, ``x2_dot = theta2 u + Phi(x1, x2) theta1``; ``dV(x1)`` is
    ``dV/dx1`` of a positive function with ``dV f <= 0`` (5.36).
    """

    f: Callable
    g: Callable
    Phi: Callable
    dV: Callable


@pytree_dataclass
class Thm512Gains:
    """Gains ``k, eps, gamma1, gamma2 > 0`` of (5.32)-(5.35); ``n_quad`` Gauss-Legendre nodes for the integrals."""

    k: Array = 1.0
    eps: Array = 1.0
    gamma1: Array = 1.0
    gamma2: Array = 1.0

    def __post_init__(self) -> None:
        for n in ("k", "eps", "gamma1", "gamma2"):
            check_positive("Thm512Gains", n, getattr(self, n))


_GL_X, _GL_W = np.polynomial.legendre.leggauss(12)


def _int0(h: Callable, x2: Array) -> Array:
    """``int_0^x2 h(chi) d chi`` by 12-node Gauss-Legendre (exact for polynomials of degree <= 23)."""
    chis = 0.5 * x2 * (jnp.asarray(_GL_X) + 1.0)
    vals = jax.vmap(h)(chis)
    return 0.5 * x2 * jnp.sum(jnp.asarray(_GL_W) * vals)


def thm512_beta(x: Array, theta_hat: Array, sys: Thm512System, gains: Thm512Gains) -> Array:
    """``beta = [beta1, beta2]`` of (5.34)-(5.35) at ``x = [x1, x2]`` with ``theta_hat = [th1, th2]``.

    ``beta1 = gamma1 int_0^x2 Phi(x1, chi)``,
    ``beta2 = gamma2 (k x2^2 / 2 + eps V'(x1) g(x1) x2) + gamma2 int_0^x2 Phi(x1, chi) (th1 + beta1(x1, chi))``.
    """
    x1, x2 = x[0], x[1]
    b1 = lambda chi: gains.gamma1 * _int0(lambda c: sys.Phi(x1, c), chi)
    beta1 = b1(x2)
    beta2 = gains.gamma2 * (gains.k * x2**2 / 2 + gains.eps * sys.dV(x1) * sys.g(x1) * x2) + gains.gamma2 * _int0(
        lambda c: sys.Phi(x1, c) * (theta_hat[0] + b1(c)), x2
    )
    return jnp.stack([beta1, beta2])


def thm512_control(x: Array, theta_hat: Array, sys: Thm512System, gains: Thm512Gains) -> Array:
    """The control (5.33) ``u = -(th2 + beta2) (k x2 + eps V' g + Phi (th1 + beta1))``."""
    beta = thm512_beta(x, theta_hat, sys, gains)
    w = gains.k * x[1] + gains.eps * sys.dV(x[0]) * sys.g(x[0])
    return -(theta_hat[1] + beta[1]) * (w + sys.Phi(x[0], x[1]) * (theta_hat[0] + beta[0]))


def thm512_update(x: Array, theta_hat: Array, sys: Thm512System, gains: Thm512Gains) -> Array:
    """The update law (5.32), with the Jacobians of beta by autodiff; returns ``theta_hat_dot`` (2,)."""
    dbdx = jax.jacfwd(lambda xx: thm512_beta(xx, theta_hat, sys, gains))(x)
    dbdt = jax.jacfwd(lambda th: thm512_beta(x, th, sys, gains))(theta_hat)
    w = gains.k * x[1] + gains.eps * sys.dV(x[0]) * sys.g(x[0])
    rhs = dbdx[:, 0] * (sys.f(x[0]) + sys.g(x[0]) * x[1]) + dbdx[:, 1] * (-w)
    return -jnp.linalg.solve(jnp.eye(2, dtype=dbdt.dtype) + dbdt, rhs)


def thm512_z(x: Array, theta_hat: Array, theta: Array, sys: Thm512System, gains: Thm512Gains) -> Array:
    """Manifold error for Theorem 5.1.2: ``z = theta_hat - [theta1, 1/theta2] + beta`` (see module notes).

    ``theta`` is the true (user-given) parameter; a concrete ``theta2 = 0`` raises ``ValueError``.
    """
    check(
        "thm512_z",
        "theta",
        theta,
        lambda a: bool(np.all(a[..., 1] != 0)),
        "[theta1, theta2] with theta2 != 0 (finite): z uses 1/theta2",
    )
    beta = thm512_beta(x, theta_hat, sys, gains)
    return manifold_error(theta_hat, jnp.stack([theta[0], 1.0 / theta[1]]), beta)


def thm512_z_dot(x: Array, theta_hat: Array, theta: Array, sys: Thm512System, gains: Thm512Gains) -> Array:
    """Predicted off-manifold dynamics ``z_dot = -[gamma1 Phi; gamma2 W] (Phi z1 + theta2 W z2)``."""
    z = thm512_z(x, theta_hat, theta, sys, gains)
    beta = thm512_beta(x, theta_hat, sys, gains)
    Phi = sys.Phi(x[0], x[1])
    W = gains.k * x[1] + gains.eps * sys.dV(x[0]) * sys.g(x[0]) + Phi * (theta_hat[0] + beta[0])
    s = Phi * z[0] + theta[1] * W * z[1]
    return -jnp.stack([gains.gamma1 * Phi, gains.gamma2 * W]) * s


def thm512_closed_loop(
    theta: Array, sys: Thm512System, gains: Thm512Gains
) -> Callable[[ArrayLike, Array, Array | None], Array]:
    """The closed loop (5.30)-(5.33) as ``f(t, xa, u) -> xa_dot`` for ``xa = [x1, x2, th1_hat, th2_hat]``."""

    def f(t: ArrayLike, xa: Array, u: Array | None = None) -> Array:
        x, th = xa[:2], xa[2:]
        uu = thm512_control(x, th, sys, gains)
        x1d = sys.f(x[0]) + sys.g(x[0]) * x[1]
        x2d = theta[1] * uu + sys.Phi(x[0], x[1]) * theta[0]
        return jnp.concatenate([jnp.stack([x1d, x2d]), thm512_update(x, th, sys, gains)])

    return f


# ----------------------------------------------------------------------------------------------
# 2. planar Cartesian manipulator on a line (Section 5.2)


@pytree_dataclass
class HybridGains:
    """Gains of the hybrid force-motion laws of Section 5.2 (pytree, batchable).

    Attributes:
      kp, kv: position and velocity gains of the target dynamics ``e_ddot + kv e_dot + kp e = 0``, > 0.
      kf: force gain of (5.45)/(5.49), >= 0.
      gamma: adaptation gain, finite and nonzero; I&I convergence needs ``gamma * A > 0`` (the sign of
        the slope known).
    """

    kp: Array = 4.0
    kv: Array = 4.0
    kf: Array = 1.0
    gamma: Array = 1.0

    def __post_init__(self) -> None:
        check_positive("HybridGains", "kp", self.kp)
        check_positive("HybridGains", "kv", self.kv)
        check_nonnegative("HybridGains", "kf", self.kf)
        check("HybridGains", "gamma", self.gamma, lambda a: bool(np.all(a != 0)), "nonzero (finite)")


def _errors(q2: Array, q2dot: Array, ref_d: Array) -> tuple[Array, Array, Array]:
    """``(e2, e2_dot, q2d_ddot)`` from ``ref_d = [q2d, q2d_dot, q2d_ddot]``."""
    return ref_d[0] - q2, ref_d[1] - q2dot, ref_d[2]


def cartesian_exact_law(p: Array, v: Array, f1: Array, ref_d: Array, A: Array, fd: Array, gains: HybridGains) -> Array:
    """The exact hybrid force-motion controller (5.45) (``x2`` of (5.45b) read as ``q2``).

    Args:
      p, v: (2,) position and velocity; f1: measured contact force component [N];
      ref_d: (3,) ``[q2d, q2d_dot, q2d_ddot]``; A: the (known) slope; fd: desired ``f1`` [N].
    Returns:
      u (2,) [N]. Closed loop: ``e2_ddot + kv e2_dot + kp e2 = 0`` and ``f1 -> fd`` (5.46)-(5.47).
    """
    e2, e2d, q2dd = _errors(p[1], v[1], ref_d)
    w = q2dd + gains.kv * e2d + gains.kp * e2
    s = gains.kf * (fd - f1) + f1
    return jnp.stack([-A * w - s, w - A * s])


def cartesian_lyapunov_law(
    p: Array, v: Array, f1: Array, A_hat: Array, ref_d: Array, fd: Array, gains: HybridGains, A_law: Array | None = None
) -> tuple[Array, Array]:
    """The Lyapunov-based adaptive controller (5.49) and update law (5.53).

    ``u1 = -A_hat w - s``, ``u2 = w - A_hat s`` with ``w = q2d_ddot + kv e2_dot + kp e2``,
    ``s = kf (fd - f1) + f1``, and ``A_hat_dot = e2_dot (A_law w - s)`` where (5.53) prints the unknown
    ``A`` for ``A_law``; ``A_law = None`` uses ``A_hat`` (the implementable certainty-equivalence form).

    Returns:
      ``(u (2,), A_hat_dot)``.
    """
    e2, e2d, q2dd = _errors(p[1], v[1], ref_d)
    w = q2dd + gains.kv * e2d + gains.kp * e2
    s = gains.kf * (fd - f1) + f1
    a_law = A_hat if A_law is None else A_law
    return jnp.stack([-A_hat * w - s, w - A_hat * s]), e2d * (a_law * w - s)


def cartesian_iandi_beta(e2: Array, e2d: Array, gains: HybridGains) -> Array:
    """(5.56) ``beta = gamma (kp e2 e2_dot + kv e2_dot^2 / 2)`` (even in the error, so ``q2`` or ``e2`` alike)."""
    return gains.gamma * (gains.kp * e2 * e2d + 0.5 * gains.kv * e2d**2)


def cartesian_iandi_law(
    p: Array, v: Array, f1: Array, A_hat: Array, ref_d: Array, fd: Array, gains: HybridGains
) -> tuple[Array, Array, Array]:
    """The I&I adaptive hybrid force-motion controller (5.56)-(5.61).

    ``theta = A_hat + beta``; ``u1 = -theta w - fd``, ``u2 = w - theta fd`` ((5.59)-(5.60) with
    ``v = -w``) and ``A_hat_dot = gamma (-kp e2_dot^2 + r^2 + fd (fd - f1))``, ``r = kp e2 + kv e2_dot``
    ((5.61) with the factor ``fd`` the cancellation in (5.62) requires).

    Returns:
      ``(u (2,), A_hat_dot, beta)``.
    """
    e2, e2d, q2dd = _errors(p[1], v[1], ref_d)
    r = gains.kp * e2 + gains.kv * e2d
    w = q2dd + r
    beta = cartesian_iandi_beta(e2, e2d, gains)
    th = A_hat + beta
    u = jnp.stack([-th * w - fd, w - th * fd])
    A_hat_dot = gains.gamma * (-gains.kp * e2d**2 + r**2 + fd * (fd - f1))
    return u, A_hat_dot, beta


def cartesian_iandi_z(x: Array, A_hat: Array, A: Array, ref_d: Array, gains: HybridGains) -> Array:
    """``z = A_hat - A + beta`` for the planar plant state ``x`` (6,)."""
    e2, e2d, _ = _errors(x[1], x[3], ref_d)
    return manifold_error(A_hat, A, cartesian_iandi_beta(e2, e2d, gains))


def cartesian_iandi_z_rate(x: Array, A: Array, ref_d: Array, fd: Array, gains: HybridGains) -> Array:
    """Predicted rate ``z_dot / z = -gamma A (r^2 + fd^2) / (1 + A^2)`` (set point, (5.62) corrected)."""
    e2, e2d, _ = _errors(x[1], x[3], ref_d)
    r = gains.kp * e2 + gains.kv * e2d
    return -gains.gamma * A * (r**2 + fd**2) / (1.0 + A**2)


def cartesian_iandi_ode(
    params: man.CartesianLineParams, ref: Callable, fd: Array, gains: HybridGains
) -> Callable[[ArrayLike, Array, Array | None], Array]:
    """Continuous-time I&I closed loop with an ideal (instantaneous) force sensor.

    Returns ``f(t, xa, u=None) -> xa_dot`` for ``xa = [p (2), v (2), A_hat]``; the law's ``u`` does not
    depend on ``f1``, so ``f1 = lambda(u)`` (5.41) closes the loop without an algebraic loop. For
    verification of the z dynamics to integration accuracy.
    """

    def f(t: ArrayLike, xa: Array, u: Array | None = None) -> Array:
        p, v, A_hat = xa[0:2], xa[2:4], xa[4]
        ref_d = derivatives(ref, t, 2)[0]
        u_ctrl, _, _ = cartesian_iandi_law(p, v, 0.0, A_hat, ref_d, fd, gains)
        lam, fc = man.cartesian_contact(u_ctrl, params)
        _, A_hat_dot, _ = cartesian_iandi_law(p, v, lam, A_hat, ref_d, fd, gains)
        return jnp.concatenate([v, u_ctrl + fc, A_hat_dot[None]])

    return f


def cartesian_controller(
    law: str,
    ref: Callable,
    fd: Array,
    gains: HybridGains,
    *,
    control_dt: float,
    A_hat0: float = 0.8,
    A_true: Array | None = None,
    A_law: Array | None = None,
) -> Controller:
    """A :class:`~jaxaero.sim.Controller` for the planar plant (state ``[p, v, f]`` of
    :mod:`jaxaero.models.manipulators`).

    Args:
      law: ``"exact"`` (5.45, needs ``A_true``), ``"lyapunov"`` (5.49)/(5.53) or ``"iandi"`` (5.56)-(5.61).
      ref: ``ref(t) -> (1,)`` desired ``q2d`` [m] (derivatives by Taylor mode).
      fd: desired ``f1`` [N]; gains: :class:`HybridGains`; control_dt: controller period [s] (the
        estimate is integrated by forward Euler over it).
      A_hat0: initial estimate; A_true: the slope for ``"exact"``; A_law: see :func:`cartesian_lyapunov_law`.

    The controller state is ``A_hat``; ``aux`` holds ``A_hat``, ``theta`` (= ``A_hat + beta`` for I&I),
    ``e2``, ``e2_dot`` and the measured ``f1``.
    """
    if law not in ("exact", "lyapunov", "iandi"):
        raise ValueError(f"law = {law!r} is invalid: must be 'exact', 'lyapunov' or 'iandi'")
    if law == "exact" and A_true is None:
        raise ValueError("law = 'exact' needs A_true (the known slope)")
    check_positive("cartesian_controller", "control_dt", control_dt)

    def init(x0: Array) -> Array:
        return jnp.asarray(A_hat0, dtype=x0.dtype)

    def update(t: ArrayLike, y: Array, A_hat: Array) -> tuple[Array, Array, dict[str, Array]]:
        p, v, f1 = y[man.S_P], y[man.S_V], y[man.S_F][0]
        ref_d = derivatives(ref, t, 2)[0]
        if law == "exact":
            u = cartesian_exact_law(p, v, f1, ref_d, A_true, fd, gains)
            rate, th = 0.0 * A_hat, jnp.asarray(A_true, y.dtype)
        elif law == "lyapunov":
            u, rate = cartesian_lyapunov_law(p, v, f1, A_hat, ref_d, fd, gains, A_law)
            th = A_hat
        else:
            u, rate, beta = cartesian_iandi_law(p, v, f1, A_hat, ref_d, fd, gains)
            th = A_hat + beta
        aux = dict(A_hat=A_hat, theta=th, e2=ref_d[0] - p[1], e2_dot=ref_d[1] - v[1], f1=f1)
        return u, A_hat + control_dt * rate, aux

    return Controller(init=init, update=update)


# ----------------------------------------------------------------------------------------------
# 3. the 2-DoF arm (Section 5.2.3)


def arm_iandi_law(
    x: Array,
    A_hat: Array,
    ref_d: Array,
    fd: Array,
    gains: HybridGains,
    arm: man.ArmParams,
    force_compensation: bool = True,
) -> tuple[Array, Array, dict[str, Array]]:
    """I&I hybrid force-motion control of the 2-DoF arm in task space (5.73)-(5.75).

    The planar law :func:`cartesian_iandi_law` is applied to the tip (``p = X_e``, ``v = V``,
    ``f1`` = the first component of the measured tip force) and gives ``F_n`` (5.74). The torque is
    (5.75) ``tau = J^T (Lambda F_n + eta)`` when ``force_compensation`` is False. That form gives
    ``X_e_ddot = F_n + Lambda^-1 f`` where the planar analysis needs ``F_n + f``: the two agree only
    for ``Lambda = I`` (the step from (5.69) to (5.73) treats ``Lambda^-1 F_tip`` as the constraint
    force), otherwise the contact force pushes the tip along the line and neither ``e2`` nor ``f1 - fd``
    vanish. With ``force_compensation`` (default) the measured tip force ``f_m`` closes an inner loop
    ``tau = J^T (Lambda (F_n + f_m) + eta - f_m)``, giving ``X_e_ddot = F_n + f_m + Lambda^-1 (f - f_m)``,
    the planar form once ``f_m = f``. With ``f_m`` sampled one step late the inner loop iterates
    ``lambda_k = (1 - |n|^2 / c) lambda_(k-1) + const``, ``c = n^T Lambda^-1 n``: it contracts when
    ``0 < |n|^2 / c < 2``; ``aux["inner_gain"]`` reports ``|1 - |n_hat|^2 / c_hat|`` with the estimated normal.

    Arm masses and lengths are known (``arm.a``, ``arm.b`` are *not* used). Returns
    ``(tau (2,), A_hat_dot, aux)``.
    """
    th, thd, fm = x[man.S_TH], x[man.S_THD], x[man.S_FT]
    Lam, eta, J, smin = man.arm_task_space(th, thd, arm)
    p = man.arm_fk(th, arm)
    v = J @ thd
    Fn, A_hat_dot, beta = cartesian_iandi_law(p, v, fm[0], A_hat, ref_d, fd, gains)
    if force_compensation:
        F = Lam @ (Fn + fm) + eta - fm
    else:
        F = Lam @ Fn + eta
    tau = J.T @ F
    n_hat = jnp.stack([jnp.ones_like(A_hat), A_hat + beta])
    c_hat = n_hat @ jnp.linalg.solve(Lam, n_hat)
    aux = dict(
        A_hat=A_hat,
        theta=A_hat + beta,
        e2=ref_d[0] - p[1],
        e2_dot=ref_d[1] - v[1],
        f1=fm[0],
        sigma_min_J=smin,
        singular=smin < 1e-3,
        inner_gain=jnp.abs(1.0 - n_hat @ n_hat / c_hat),
    )
    return tau, A_hat_dot, aux


def arm_controller(
    arm: man.ArmParams,
    ref: Callable,
    fd: Array,
    gains: HybridGains,
    *,
    control_dt: float,
    A_hat0: float = 0.1,
    force_compensation: bool = True,
) -> Controller:
    """A :class:`~jaxaero.sim.Controller` running :func:`arm_iandi_law` (state ``A_hat``, Euler-integrated)."""
    check_positive("arm_controller", "control_dt", control_dt)

    def init(x0: Array) -> Array:
        return jnp.asarray(A_hat0, dtype=x0.dtype)

    def update(t: ArrayLike, y: Array, A_hat: Array) -> tuple[Array, Array, Array]:
        ref_d = derivatives(ref, t, 2)[0]
        tau, rate, aux = arm_iandi_law(y, A_hat, ref_d, fd, gains, arm, force_compensation)
        return tau, A_hat + control_dt * rate, aux

    return Controller(init=init, update=update)


# ----------------------------------------------------------------------------------------------
# 4. the hexarotor on an unknown plane (Section 5.4)
#
# Notation (thesis (5.96)-(5.108), NED): F = (R T_sum - m g n3) / m is the commanded specific force,
# v_E_dot = -F - n lambda_a on the plane, n = [1, A1, A2] and lambda_a = lambda / m_Q [m/s^2] with the
# thesis's lambda [N]. ``jaxaero.models.hexarotor`` reports lambda_a (its ``lam``); the laws here take
# lambda and lambda_d in newtons (the thesis's "lambda_d = 5 N": the contact force is n lambda, so the
# surface pushes with |n| lambda along its unit normal).
#
# Form of the adaptive law. (5.118) prints A1_hat_dot = gamma (v1 - q2d_ddot + A1 (lambda_d - lambda)),
# which needs the unknown A1. Because q2_ddot = -F2 - A1 lambda_a is fully determined by measured
# quantities, any measurable law gives a measurable z_dot; z enters only through products z * (measured):
# z1 lambda_a = theta1 lambda_a - A1 lambda_a = theta1 F_e1 - F_e2 with a 3-DoF sensor. Adding
# -gamma (theta1 F_e1 - F_e2) to the naive law gamma (v1 - q2d_ddot + theta1 lambda_d - F_e2) gives
#
#     A_i_hat_dot = gamma (v_i - q_(i+1)d_ddot + theta_i (lambda_d - lambda) / m),  theta_i = A_i_hat + beta_i,
#     beta_i = gamma e_(i+1)_dot   (5.116)-(5.117)
#
# i.e. (5.118)/(5.120) with the estimate theta_i in place of A_i, and then exactly
#     z_i_dot = -gamma (lambda / m) z_i                                        (5.119)/(5.121) with lambda
# for every lambda (including the transient), -> -gamma lambda_d z_i / m as lambda -> lambda_d. The law needs
# lambda only, which the 3-DoF sensor gives as lambda = -f_world[0] (n1 = 1). ``form="ratio"`` implements
# (5.119) literally, z_dot = -gamma lambda_d z / m, using A_i lambda_d = F_e(i+1) lambda_d / F_e1
# (3-DoF only, defined in contact; guarded for lambda -> 0).
#
# 1-DoF variant (our design; the thesis names it without equations). A normal-force sensor reads only
# f_n = |n| lambda. Plugging lambda_hat = f_n / |n_hat| into the law above gives
# z_dot = gamma (lambda/m) (A - rho theta), rho = |n| / |n_hat|, whose linearisation has the eigenvalue
# -gamma lambda / (m |n|^2) along A (11x slower for (5.126)): the scalar cannot separate "steeper plane"
# from "larger force". Parametrising by the unit normal instead, nu = n / |n| = [nu1, phi] with
# phi = A / |n| (2,), the contact acceleration is -(f_n / m) nu, linear in phi with a *measured* factor:
#     q_ddot = -F_real[1:] - (f_n / m) phi,   z = phi_hat - phi + gamma e_dot,
#     phi_hat_dot = -gamma (F_real[1:] + q_d_ddot + (f_n / m)(phi_hat + gamma e_dot))
# gives exactly z_dot = -gamma (f_n / m) z, the 3-DoF rate times |n|. The control (5.114) uses
# A_hat = phi_est / sqrt(1 - |phi_est|^2) (flagged ``singular`` if |phi_est| -> 1) and
# lambda_hat = f_n / |n_hat|.
#
# The attitude is held by the SE(3) loop (5.86)-(5.88) (``jaxaero.control.se3``); the contact moment
# r_e x f_body is fed forward from the force reading (3-DoF: measured; 1-DoF: -f_n R^T n_hat/|n_hat|).
# Wrench -> rotor speeds by ``hexarotor.allocate(..., mode="prioritized")``.


@pytree_dataclass
class PlaneContactGains:
    """Gains and switching thresholds of the hexarotor hybrid force-motion controller.

    Attributes:
      kp [1/s^2], kv [1/s]: motion gains of (5.112)-(5.113), > 0 (Table 5.2: 4, 4).
      gamma: I&I adaptation gain, > 0 (Table 5.2: 0.95); beta = gamma e_dot, so z decays at gamma lambda / m [1/s].
      lam_d: desired contact multiplier lambda_d [N], > 0 (the contact force is n lambda_d).
      f_on, f_off: hysteresis thresholds on the normal force [N], f_on > f_off >= 0: contact mode is
        entered when the (filtered) normal force exceeds f_on and left when it drops below f_off.
      tau_f: time constant [s] of the first-order filter of the normal force used for switching (so
        that sensor noise does not toggle the mode), > 0. The control law itself uses the raw reading.
      v_app: approach speed along the estimated normal in free motion [m/s], > 0.
      k_app: velocity gain of the approach [1/s], > 0.
      kp_free [1/s^2], kv_free [1/s]: position hold gains in free motion (retreat after lift-off), > 0.
      d_retreat: lift-off distance along the estimated normal [m], > 0.
    """

    kp: Array = 4.0
    kv: Array = 4.0
    gamma: Array = 0.95
    lam_d: Array = 5.0
    f_on: Array = 0.5
    f_off: Array = 0.2
    tau_f: Array = 0.02
    v_app: Array = 0.3
    k_app: Array = 4.0
    kp_free: Array = 4.0
    kv_free: Array = 4.0
    d_retreat: Array = 0.5

    def __post_init__(self) -> None:
        o = "PlaneContactGains"
        for n in ("kp", "kv", "gamma", "lam_d", "tau_f", "v_app", "k_app", "kp_free", "kv_free", "d_retreat"):
            check_positive(o, n, getattr(self, n))
        check_nonnegative(o, "f_off", self.f_off)
        check(
            o,
            "f_on",
            jnp.asarray(self.f_on) - jnp.asarray(self.f_off),
            lambda a: bool(np.all(a > 0)),
            "> f_off (hysteresis)",
        )

    @classmethod
    def table_5_2(cls, **kw: Any) -> "PlaneContactGains":
        """Table 5.2: kp = kv = 4, gamma = 0.95; lambda_d = 5 N (Section 5.5)."""
        return cls(**kw)


def plane_iandi_law(
    pE: Array,
    vE: Array,
    lam_meas: Array,
    A_hat: Array,
    ref_d: Array,
    gains: PlaneContactGains,
    m: Array,
    *,
    f_e: Array | None = None,
    form: str = "estimate",
    F_real: Array | None = None,
) -> tuple[Array, Array, Array]:
    """I&I adaptive hybrid force-motion law (5.114), (5.116)-(5.120) (form: see the notes above).

    Args:
      pE, vE: (3,) end-effector position/velocity in N [m, m/s].
      lam_meas: measured (3-DoF) or estimated (1-DoF) multiplier lambda [N].
      A_hat: (2,) estimates ``[A1_hat, A2_hat]``.
      ref_d: (2, 3) ``[[q2d, q2d_dot, q2d_ddot], [q3d, ...]]`` with ``q2 = p_E2``, ``q3 = p_E3``.
      m: robot mass [kg]; f_e: (3,) measured contact force on the robot in N (only for ``form="ratio"``).
      F_real: optional (3,) specific force actually realised (after rotor saturation). The law is
        written as ``A_hat_dot = -gamma (F_real[1:] + q_d_ddot + theta lambda / m)``, which equals the
        form above when ``F_real = F`` and keeps ``z_dot = -gamma lambda z / m`` exact under saturation
        (the command need not be realised; only the realised force enters q_ddot).
    Returns:
      ``(F (3,) [m/s^2], A_hat_dot (2,), theta (2,))`` with ``F`` the specific force of (5.96).
    """
    if form not in ("estimate", "ratio"):
        raise ValueError(f"form = {form!r} is invalid: must be 'estimate' or 'ratio'")
    q, qd = pE[1:], vE[1:]
    e, ed, qdd_d = ref_d[:, 0] - q, ref_d[:, 1] - qd, ref_d[:, 2]
    v = qdd_d + gains.kv * ed + gains.kp * e  # (5.112)-(5.113)
    beta = gains.gamma * ed  # (5.116)-(5.117)
    th = A_hat + beta
    lam_d = gains.lam_d / m
    F = jnp.stack([th @ v - lam_d, -v[0] - th[0] * lam_d, -v[1] - th[1] * lam_d])  # (5.114)
    if form == "estimate" and F_real is not None:
        A_hat_dot = -gains.gamma * (F_real[1:] + qdd_d + th * lam_meas / m)
    elif form == "estimate":
        A_hat_dot = gains.gamma * (v - qdd_d + th * (lam_d - lam_meas / m))
    else:
        # A_i (lambda_d - lambda) = F_e(i+1) (lambda_d / F_e1 - 1) with F_e = -f_e / m = n lambda / m
        Fe = -f_e / m
        ok = Fe[0] > 1e-6
        Fe1 = jnp.where(ok, Fe[0], 1.0)
        A_hat_dot = gains.gamma * (v - qdd_d + jnp.where(ok, Fe[1:] * (lam_d / Fe1 - 1.0), th * (lam_d - Fe[0])))
    return F, A_hat_dot, th


def plane_nominal_law(pE: Array, vE: Array, ref_d: Array, gains: PlaneContactGains, m: Array, A: Array) -> Array:
    """The nominal hybrid force-motion controller (5.109)-(5.113) with the plane known: F (3,) [m/s^2]."""
    q, qd = pE[1:], vE[1:]
    v = ref_d[:, 2] + gains.kv * (ref_d[:, 1] - qd) + gains.kp * (ref_d[:, 0] - q)
    lam_d = gains.lam_d / m
    return jnp.stack([A @ v - lam_d, -v[0] - A[0] * lam_d, -v[1] - A[1] * lam_d])


def plane_z(pE_dot_q: Array, A_hat: Array, A: Array, gains: PlaneContactGains, ref_dot: Array) -> Array:
    """``z = A_hat - A + gamma e_dot`` (5.116)-(5.117); ``pE_dot_q`` = ``[p_E2_dot, p_E3_dot]``, ``ref_dot`` their references."""
    return manifold_error(A_hat, A, gains.gamma * (ref_dot - pE_dot_q))


class PlaneControllerState(NamedTuple):
    """State of :func:`plane_controller`: ``est`` (2,) is ``A_hat`` in contact mode and ``theta`` in free
    motion (so that the estimate ``theta = A_hat + beta`` is continuous across switches); ``mode``:
    0 approach, 1 contact, 2 lift-off/retreat; ``p_hold`` (3,) the retreat point; ``f_filt`` the filtered
    normal force [N] that drives the switching."""

    est: Array
    mode: Array
    p_hold: Array
    f_filt: Array


MODE_APPROACH, MODE_CONTACT, MODE_RETREAT = 0, 1, 2

# layout of the measured state the plane controller expects (see jaxaero.thesis.ch5.hexarotor_plant)
S_HX = slice(0, 12)
S_FBODY = slice(12, 15)
S_FN = 15
N_HX_MEAS = 16


def plane_controller(
    params: man.CartesianLineParams,
    se3_gains: Array,
    ref: Callable,
    gains: PlaneContactGains,
    *,
    control_dt: float,
    A_hat0: float = (0.0, 0.0),
    sensor: str = "3dof",
    mode0: int = MODE_APPROACH,
    t_lift: Array | None = None,
    form: str = "estimate",
    alloc_mode: str = "prioritized",
    moment_ff: bool = True,
    adapt: bool = True,
    A_known: Array | None = None,
    output: str = "rotors",
    ee_velocity: str = "com",
) -> Controller:
    """Hybrid force-motion controller of the hexarotor on an unknown plane, as a :class:`Controller`.

    Measured state ``y`` (16,): the hexarotor state (12,), the body-frame 3-DoF force reading (3,) and
    the 1-DoF normal reading (1,) (:func:`jaxaero.thesis.ch5.hexarotor_plant`); ``sensor`` picks which
    reading the law uses (``"3dof"`` or ``"1dof"``). Output: rotor speeds Omega (6,) [rad/s].

    Modes (hysteresis on the normal force, no chattering): approach (guarded move along the estimated
    normal at ``v_app``) -> contact when ``f_n > f_on``; contact -> approach when ``f_n < f_off``;
    contact -> retreat at ``t >= t_lift`` (position hold ``d_retreat`` back along the estimated normal,
    terminal). The I&I law runs in contact mode only; the estimate is frozen in free motion.

    Args:
      params: :class:`jaxaero.models.hexarotor.HexarotorParams` (the robot's own model; the plane is unknown).
      se3_gains: :class:`jaxaero.control.se3.SE3Gains` for the attitude loop (5.86)-(5.88) (Table 5.2).
      ref: ``ref(t) -> [q2d, q3d, phi_d, theta_d, psi_d]`` (5,) [m, m, rad...].
      gains: :class:`PlaneContactGains`. control_dt: period [s] (Euler step of the estimate).
      A_hat0: initial ``[A1_hat, A2_hat]``. mode0: initial mode. t_lift: lift-off time [s] or None.
      form: law form (:func:`plane_iandi_law`). alloc_mode: ``hexarotor.allocate`` mode.
      moment_ff: feed the contact moment forward from the force reading.
      adapt: False freezes the estimates; with ``A_known`` (2,) the nominal law (5.109)-(5.113) is used.
      output: ``"rotors"`` (rotor speeds through the allocation, the default) or ``"wrench"`` (the body
        wrench itself, the thesis's idealised actuation without rotor limits).
      ee_velocity: ``"com"`` (default: ``v_E = v_Q`` as in (5.100)) or ``"rigid"``
        (``v_Q + R (omega x r_e)``); identical for the ``"thesis"`` end effector.

    ``aux``: ``A_hat``, ``theta``, ``mode``, ``lam`` (measured/estimated lambda [N]), ``e`` (2,),
    ``e_dot`` (2,), ``F`` (3,), ``saturated`` (any rotor at a limit), ``singular`` (Euler singularity).
    """
    from jaxaero.control import se3 as se3mod  # noqa: PLC0415
    from jaxaero.models import hexarotor as hx  # noqa: PLC0415
    from jaxaero.models import rotations as rot  # noqa: PLC0415

    if sensor not in ("3dof", "1dof"):
        raise ValueError(f"sensor = {sensor!r} is invalid: must be '3dof' or '1dof'")
    if sensor == "1dof" and form == "ratio":
        raise ValueError("form = 'ratio' needs the 3-DoF sensor (sensor = '3dof')")
    if ee_velocity not in ("com", "rigid"):
        raise ValueError(f"ee_velocity = {ee_velocity!r} is invalid: must be 'com' or 'rigid'")
    if output not in ("rotors", "wrench"):
        raise ValueError(f"output = {output!r} is invalid: must be 'rotors' or 'wrench'")
    if mode0 not in (MODE_APPROACH, MODE_CONTACT, MODE_RETREAT):
        raise ValueError(f"mode0 = {mode0!r} is invalid: must be 0 (approach), 1 (contact) or 2 (retreat)")
    check_positive("plane_controller", "control_dt", control_dt)
    se3c = se3mod.fully_actuated_se3(params, se3_gains)
    m = params.m

    one_dof = sensor == "1dof"

    def to_A(th: Array) -> tuple[Array, Array]:
        """Estimate in the law's parameters -> plane slopes A: identity (3-DoF) or phi / sqrt(1 - |phi|^2)."""
        if not one_dof:
            return th, jnp.asarray(False)
        r2 = th @ th
        bad = r2 > 1.0 - 1e-6
        return th / jnp.sqrt(1.0 - jnp.where(bad, 1.0 - 1e-6, r2)), bad

    def from_A(A: Array) -> Array:
        return A / jnp.sqrt(1.0 + A @ A) if one_dof else A

    def init(x0: Array) -> PlaneControllerState:
        return PlaneControllerState(
            est=from_A(jnp.asarray(A_hat0, dtype=x0.dtype)),
            mode=jnp.asarray(mode0, jnp.int32),
            p_hold=jnp.zeros(3, x0.dtype),
            f_filt=jnp.zeros((), x0.dtype),
        )

    def update(t: ArrayLike, y: Array, cs: PlaneControllerState) -> tuple[Array, PlaneControllerState, dict[str, Any]]:
        x = y[S_HX]
        f_body, f_n = y[S_FBODY], y[S_FN]
        R = rot.euler_to_R(x[hx.ETA])
        pE, vE_rigid = hx.end_effector(x, params)
        # v_E = v_Q as in (5.100): the rigid-body term R (omega x r_e) vanishes once the attitude is held,
        # and feeding it back closes a fast loop omega -> v_E -> F -> lambda -> contact moment -> omega
        # that oscillates at the control rate with the Table 5.2 gains (seen in simulation).
        vE = x[hx.V] if ee_velocity == "com" else vE_rigid
        rd = derivatives(ref, t, 2)  # (5, 3)
        ref_q = rd[:2]
        ed = ref_q[:, 1] - vE[1:]
        beta = gains.gamma * ed

        # --- mode switching (hysteresis on the filtered normal force) and estimate continuity
        lift = jnp.asarray(False) if t_lift is None else (t >= t_lift)
        mode = cs.mode
        th_P = jnp.where(mode == MODE_CONTACT, cs.est + beta, cs.est)  # estimate in the law's parameters
        theta, bad_est = to_A(th_P)  # ... and as plane slopes
        a_f = jnp.minimum(control_dt / gains.tau_f, 1.0)
        f_filt = cs.f_filt + a_f * (f_n - cs.f_filt)
        to_contact = (mode == MODE_APPROACH) & (f_filt > gains.f_on)
        to_free = (mode == MODE_CONTACT) & (f_filt < gains.f_off)
        to_retreat = (mode != MODE_RETREAT) & lift
        new_mode = jnp.where(
            to_retreat, MODE_RETREAT, jnp.where(to_contact, MODE_CONTACT, jnp.where(to_free, MODE_APPROACH, mode))
        )
        n_hat = jnp.concatenate([jnp.ones(1, x.dtype), theta])
        nu = n_hat / jnp.linalg.norm(n_hat)
        p_hold = jnp.where(to_retreat, pE - gains.d_retreat * nu, cs.p_hold)

        # --- contact force in N and lambda [N]
        if one_dof:
            lam = f_n / jnp.linalg.norm(n_hat)
            f_world = -f_n * nu
            f_body = R.T @ f_world
        else:
            f_world = R @ f_body
            lam = -f_world[0]

        # --- contact law (5.114) with theta = A_hat + beta
        if A_known is not None:
            F_c = plane_nominal_law(pE, vE, ref_q, gains, m, jnp.asarray(A_known, x.dtype))
        else:
            F_c, _, _ = plane_iandi_law(pE, vE, lam, theta - beta, ref_q, gains, m, f_e=f_world, form=form)
        # --- free motion: guarded approach along nu, or position hold (retreat)
        a_app = gains.k_app * (gains.v_app * nu - vE)
        a_hold = gains.kp_free * (p_hold - pE) - gains.kv_free * vE
        F_free = -jnp.where(new_mode == MODE_RETREAT, a_hold, a_app)
        F = jnp.where(new_mode == MODE_CONTACT, F_c, F_free)

        # --- wrench: translational part from F (5.96), attitude from the SE(3) loop, contact moment ff
        n3 = rot.E3.astype(x.dtype)
        T = R.T @ (m * (F + params.g * n3))
        z3 = jnp.zeros(3, x.dtype)
        R_d = rot.euler_to_R(rd[2:, 0])
        omega_d = rot.euler_rate_matrix_inv(rd[2:, 0]) @ rd[2:, 1]
        tau = se3c(x, x[hx.P], x[hx.V], z3, R_d, omega_d, z3)[3:]
        if moment_ff and params.ee_model == "rigid":  # the "thesis" end effector exerts no contact moment
            in_c = new_mode == MODE_CONTACT
            tau = tau - jnp.where(in_c, 1.0, 0.0) * jnp.cross(params.r_e, f_body)
        wrench = jnp.concatenate([T, tau])
        Omega, sat, _ = hx.allocate(wrench, params, alloc_mode)
        # the realised specific force (after saturation) drives the estimate (see plane_iandi_law)
        T_real = hx.rotor_speeds_to_wrench(Omega, params)[:3] if output == "rotors" else T
        F_real = (R @ T_real) / m - params.g * n3

        # --- adaptation in the law's parameters
        P_hat = th_P - beta  # A_hat (3-DoF) or phi_hat (1-DoF)
        if A_known is not None or not adapt:
            P_dot = jnp.zeros(2, x.dtype)
        elif one_dof:
            # unit-normal parameters phi = A / |n|: q_ddot = -F_real[1:] - (f_n / m) phi, so
            # phi_hat_dot = -gamma (F_real[1:] + q_d_ddot + (f_n / m) (phi_hat + beta)) gives z_dot = -gamma f_n z / m
            P_dot = -gains.gamma * (F_real[1:] + ref_q[:, 2] + (f_n / m) * th_P)
        else:
            _, P_dot, _ = plane_iandi_law(
                pE,
                vE,
                lam,
                P_hat,
                ref_q,
                gains,
                m,
                f_e=f_world,
                form=form,
                F_real=F_real if form == "estimate" else None,
            )

        # --- estimate update (Euler over control_dt); representation follows the new mode
        P_next = P_hat + control_dt * P_dot
        est_next = jnp.where(new_mode == MODE_CONTACT, jnp.where(mode == MODE_CONTACT, P_next, th_P - beta), th_P)
        aux = dict(
            A_hat=theta - beta,
            theta=theta,
            est=th_P,
            mode=new_mode,
            lam=lam,
            f_filt=f_filt,
            e=ref_q[:, 0] - pE[1:],
            e_dot=ed,
            F=F,
            F_real=F_real,
            pE=pE,
            saturated=jnp.any(sat),
            singular=hx.is_singular(x) | bad_est,
        )
        u = Omega if output == "rotors" else wrench
        return u, PlaneControllerState(est=est_next, mode=new_mode, p_hold=p_hold, f_filt=f_filt), aux

    return Controller(init=init, update=update)
