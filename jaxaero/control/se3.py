"""SE(3) geometric control of the fully actuated hexarotor (5.85)-(5.88).

The underactuated Lee-Leok-McClamroch quadrotor controller lives in ``jaxaero.control.geometric``;
this module is the fully actuated form, which commands the full body wrench
``[T_sum, tau_sum]`` of the hexarotor model (``jaxaero.models.hexarotor``):

    T_sum   = R^T (m g n3 - m a_d + K_p e_p + K_v e_v)                                  (5.85*)
    tau_sum = omega x J omega - K_R e_R - K_w e_w - J (omega x R^T R_d w_d - R^T R_d w_d_dot)   (5.86)
    e_R     = 1/2 (R_d^T R - R^T R_d)^vee                                              (5.87)
    e_w     = omega - R^T R_d w_d                                                      (5.88)

with ``e_p = p - p_d``, ``e_v = v - v_d`` (N frame, NED).

Which form and why: (5.85) is printed ``T_sum = R^T (m v_d_dot + m g n3 - K_p e_p - K_v e_v)``. With the
plant (5.83) ``m v_dot = m g n3 - R T_sum - f_e`` that gives ``m v_dot = -m v_d_dot + K_p e_p + K_v e_v``,
which is unstable for ``e_p = p - p_d`` and has the wrong feedforward sign for ``e_p = p_d - p``.
The closed loop the thesis states, (5.89) ``m e_v_dot + K_p e_p + K_v e_v = 0``, follows from the
form (5.85*) above, which we implement. For a set point (``a_d = 0``) and ``e_p = p_d - p`` the two
coincide, so Fig. 5.10-5.11 are unaffected. (5.86)-(5.88) are used as printed; with (5.84) they give
(5.90)-(5.91) ``J e_w_dot + K_w e_w + K_R e_R = 0`` (checked in tests/control/test_se3.py).

Gains are force/torque gains (K_p [N/m], K_v [N s/m], K_R [N m], K_w [N m s]) exactly as in (5.85)-(5.86);
Table 5.2: k_p = k_v = 4, K_R = diag(30, 30, 30), K_w = diag(25, 25, 25).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxaero._pytree import check, check_arg, check_shape, pytree_dataclass
from jaxaero.models import hexarotor as hx
from jaxaero.models import rotations as rot

__all__ = ["SE3Gains", "SE3Errors", "se3_errors", "fully_actuated_se3", "pose_reference", "tracking_controller"]


def _spd(a: np.ndarray) -> bool:
    a = np.asarray(a)
    return bool(np.allclose(a, np.swapaxes(a, -1, -2)) and np.all(np.linalg.eigvalsh(a) > 0))


@pytree_dataclass
class SE3Gains:
    """Gains of (5.85)-(5.86): each (3, 3) symmetric positive definite.

    K_p [N/m], K_v [N s/m] (position, velocity); K_R [N m], K_omega [N m s] (attitude, rate).
    """

    K_p: jax.Array
    K_v: jax.Array
    K_R: jax.Array
    K_omega: jax.Array

    def __post_init__(self) -> None:
        for name in ("K_p", "K_v", "K_R", "K_omega"):
            check_shape("SE3Gains", name, getattr(self, name), (3, 3))
            check("SE3Gains", name, getattr(self, name), _spd, "symmetric positive definite")

    @classmethod
    def table_5_2(cls) -> "SE3Gains":
        """Table 5.2: k_p = 4, k_v = 4 (times I3), K_R = diag(30, 30, 30), K_omega = diag(25, 25, 25)."""
        f = jnp.result_type(float)
        return cls(
            K_p=4.0 * jnp.eye(3, dtype=f),
            K_v=4.0 * jnp.eye(3, dtype=f),
            K_R=30.0 * jnp.eye(3, dtype=f),
            K_omega=25.0 * jnp.eye(3, dtype=f),
        )


class SE3Errors(NamedTuple):
    """Tracking errors of (5.85)-(5.88): e_p, e_v (N frame) [m, m/s]; e_R (5.87), e_omega (5.88) (B)."""

    e_p: jax.Array
    e_v: jax.Array
    e_R: jax.Array
    e_omega: jax.Array


def se3_errors(x: jax.Array, p_d: jax.Array, v_d: jax.Array, R_d: jax.Array, omega_d: jax.Array) -> SE3Errors:
    """Errors ``e_p = p - p_d``, ``e_v = v - v_d``, ``e_R`` (5.87), ``e_omega`` (5.88) for a state x (12,)."""
    R = rot.euler_to_R(x[hx.ETA])
    e_R = 0.5 * rot.vee(R_d.T @ R - R.T @ R_d)
    e_w = x[hx.OMEGA] - R.T @ R_d @ omega_d
    return SE3Errors(x[hx.P] - p_d, x[hx.V] - v_d, e_R, e_w)


def fully_actuated_se3(params: hx.HexarotorParams, gains: SE3Gains) -> Callable:
    """The fully actuated SE(3) controller (5.85*)-(5.88) (see the module docstring for the form).

    Returns ``controller(x, p_d, v_d, a_d, R_d, omega_d, omega_d_dot) -> wrench (6,)`` where
    x (12,) is the hexarotor state, ``p_d, v_d, a_d`` (3,) the desired position/velocity/acceleration
    in N [m, m/s, m/s^2], ``R_d`` (3, 3) the desired attitude (body to N), ``omega_d, omega_d_dot`` (3,)
    the desired body rates [rad/s, rad/s^2], and the output is the body wrench ``[T_sum, tau_sum]``
    [N, N m] of ``jaxaero.models.hexarotor`` (hover: ``[0, 0, m g, 0, 0, 0]``).
    """

    def controller(
        x: jax.Array,
        p_d: jax.Array,
        v_d: jax.Array,
        a_d: jax.Array,
        R_d: jax.Array,
        omega_d: jax.Array,
        omega_d_dot: jax.Array,
    ) -> jax.Array:
        check_arg("fully_actuated_se3 controller", "x", x, 12)
        for name, v in (("p_d", p_d), ("v_d", v_d), ("a_d", a_d), ("omega_d", omega_d), ("omega_d_dot", omega_d_dot)):
            check_arg("fully_actuated_se3 controller", name, v, 3)
        if jnp.shape(R_d) != (3, 3):
            raise ValueError(f"fully_actuated_se3 controller: R_d has shape {jnp.shape(R_d)}; expected (3, 3)")
        R = rot.euler_to_R(x[hx.ETA])
        w = x[hx.OMEGA]
        e = se3_errors(x, p_d, v_d, R_d, omega_d)
        n3 = rot.E3.astype(x.dtype)
        T = R.T @ (params.m * params.g * n3 - params.m * a_d + gains.K_p @ e.e_p + gains.K_v @ e.e_v)
        J = params.J
        RtRd = R.T @ R_d
        tau = (
            jnp.cross(w, J @ w)
            - gains.K_R @ e.e_R
            - gains.K_omega @ e.e_omega
            - J @ (jnp.cross(w, RtRd @ omega_d) - RtRd @ omega_d_dot)
        )
        return jnp.concatenate([T, tau])

    return controller


def pose_reference(
    ref: Callable, t: ArrayLike
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
    """Desired ``(p_d, v_d, a_d, R_d, omega_d, omega_d_dot)`` at t from a pose reference.

    ``ref(t) -> [p_d (3) m, eta_d (3) rad]`` (ZYX Euler). Derivatives by forward-mode autodiff:
    ``R_d = R(eta_d)``, ``omega_d = W(eta_d)^-1 eta_d_dot`` (2.4), ``omega_d_dot`` its time derivative.
    """
    t = jnp.asarray(t, dtype=jnp.result_type(float))
    one = jnp.ones_like(t)

    def d1(f: Callable[..., Any]) -> Callable[[Any], Any]:
        return lambda tt: jax.jvp(f, (tt,), (one,))[1]

    y, yd, ydd = ref(t), d1(ref)(t), d1(d1(ref))(t)

    def omega_of(tt: jax.Array) -> jax.Array:
        return rot.euler_rate_matrix_inv(ref(tt)[3:]) @ d1(ref)(tt)[3:]

    omega_d, omega_d_dot = jax.jvp(omega_of, (t,), (one,))
    return y[:3], yd[:3], ydd[:3], rot.euler_to_R(y[3:]), omega_d, omega_d_dot


def tracking_controller(params: hx.HexarotorParams, gains: SE3Gains, ref: Callable) -> Callable:
    """``c(t, x) -> wrench (6,)``: :func:`fully_actuated_se3` following ``ref(t) -> [p_d, eta_d]`` (6,)."""
    ctrl = fully_actuated_se3(params, gains)

    def c(t: ArrayLike, x: jax.Array) -> jax.Array:
        return ctrl(x, *pose_reference(ref, t))

    return c
