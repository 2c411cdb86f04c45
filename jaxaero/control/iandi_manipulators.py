"""I&I adaptive hybrid force-motion control of the Section 5.2 manipulators: the planar Cartesian robot on a
line of unknown slope ((5.45), (5.49)/(5.53), (5.56)-(5.61)) and the 2-DoF arm in task space
(5.73)-(5.75). Part of :mod:`jaxaero.control.iandi` (which re-exports these names and notes where the
printed derivations slip).
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxaero._pytree import check, check_nonnegative, check_positive, pytree_dataclass
from jaxaero.control.iandi_theory import manifold_error
from jaxaero.models import manipulators as man
from jaxaero.sim import Controller
from jaxaero.trajectories import derivatives

__all__ = [
    "HybridGains",
    "cartesian_exact_law",
    "cartesian_lyapunov_law",
    "cartesian_iandi_beta",
    "cartesian_iandi_law",
    "cartesian_iandi_z",
    "cartesian_iandi_z_rate",
    "cartesian_iandi_ode",
    "cartesian_controller",
    "arm_iandi_law",
    "arm_controller",
]

Array = jax.Array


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

    kp: Any = 4.0
    kv: Any = 4.0
    kf: Any = 1.0
    gamma: Any = 1.0

    def __post_init__(self) -> None:
        check_positive("HybridGains", "kp", self.kp)
        check_positive("HybridGains", "kv", self.kv)
        check_nonnegative("HybridGains", "kf", self.kf)
        check("HybridGains", "gamma", self.gamma, lambda a: bool(np.all(a != 0)), "nonzero (finite)")


def _errors(q2: Array, q2dot: Array, ref_d: Array) -> tuple[Array, Array, Array]:
    """``(e2, e2_dot, q2d_ddot)`` from ``ref_d = [q2d, q2d_dot, q2d_ddot]``."""
    return ref_d[0] - q2, ref_d[1] - q2dot, ref_d[2]


def cartesian_exact_law(
    p: Array, v: Array, f1: ArrayLike, ref_d: Array, A: Array, fd: Array, gains: HybridGains
) -> Array:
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
    p: Array, v: Array, f1: ArrayLike, A_hat: Array, ref_d: Array, fd: Array, gains: HybridGains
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
    fd: ArrayLike,
    gains: HybridGains,
    *,
    control_dt: float,
    A_hat0: float = 0.8,
    A_true: ArrayLike | None = None,
    A_law: ArrayLike | None = None,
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
            assert A_true is not None  # refused above
            u = cartesian_exact_law(p, v, f1, ref_d, jnp.asarray(A_true), jnp.asarray(fd), gains)
            rate, th = 0.0 * A_hat, jnp.asarray(A_true, y.dtype)
        elif law == "lyapunov":
            A_l = None if A_law is None else jnp.asarray(A_law)
            u, rate = cartesian_lyapunov_law(p, v, f1, A_hat, ref_d, jnp.asarray(fd), gains, A_l)
            th = A_hat
        else:
            u, rate, beta = cartesian_iandi_law(p, v, f1, A_hat, ref_d, jnp.asarray(fd), gains)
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
    fd: ArrayLike,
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

    def update(t: ArrayLike, y: Array, A_hat: Array) -> tuple[Array, Array, dict[str, Array]]:
        ref_d = derivatives(ref, t, 2)[0]
        tau, rate, aux = arm_iandi_law(y, A_hat, ref_d, jnp.asarray(fd), gains, arm, force_compensation)
        return tau, A_hat + control_dt * rate, aux

    return Controller(init=init, update=update)
