"""The Chapter 5 explanatory manipulators: a planar Cartesian robot on a line and a 2-DoF arm on a line.

Both plants carry their own *force sensor* in the state: the last entries of the state are the contact
force measured over the previous plant step (what a wrist force sensor sampled at the plant rate reports).
This keeps the closed loops free of algebraic loops (the constraint force depends on the input, and the
hybrid force-motion laws feed the measured force back) and matches a sampled implementation.

Planar Cartesian manipulator on a line (5.37)-(5.43)
----------------------------------------------------
Unit point mass (the thesis's ``p_ddot = u + f``) constrained to the line ``p1 + A p2 + b = 0``
(normal ``n = [1, A]``; the thesis writes ``p1 + A p2 = 0`` in (5.37) and adds ``b`` in (5.42))::

    x = [p (2), v (2), f (2)]      (6,)   S_P = slice(0, 2), S_V = slice(2, 4), S_F = slice(4, 6)
        p  position [m],  v velocity [m/s],  f = [f1, f2] = n lambda, the last contact force [N]
    u = [u1, u2]                   (2,)   [N]

    p_ddot = u + n lambda,   lambda = -(u1 + A u2) / (1 + A^2)              (5.37)-(5.41)

The acceleration is constant over a step with a held input, so :func:`cartesian_step` integrates
exactly (no integration error, the constraint stays satisfied to rounding).

2-DoF arm on a line (5.68), (5.76)-(5.82)
-----------------------------------------
Two links with point masses ``m1, m2`` at the link ends, joint angles from the ``X_e1`` axis,
gravity along ``-X_e2``::

    x = [theta (2), theta_dot (2), f_tip (2)]   (6,)   S_TH, S_THD, S_FT
    u = tau (2,) joint torques [N m]

    M(theta) theta_ddot + C(theta, theta_dot) theta_dot + G(theta) = tau + J^T n lambda        (5.68)

with the end effector ``X_e = [L1 c1 + L2 c12, L1 s1 + L2 s12]`` (printed as ``X_e_dot`` in (5.81), a
slip), the Jacobian (5.80), the line ``X_e1 + a X_e2 + b = 0`` with normal ``n = [1, a]`` and
``tau_e = J^T n lambda`` (5.79). The tip force ``f_tip = n lambda`` [N] is the task-space contact force.

Forms used (derived from the Lagrangian ``T - U`` and checked against it in the tests):

- (5.76) M and (5.77) C as printed.
- (5.78) prints ``G1 = m2 g (L1 c1 + L2 c12)``; the potential ``U = m1 g L1 s1 + m2 g (L1 s1 + L2 s12)``
  gives ``G1 = (m1 + m2) g L1 c1 + m2 g L2 c12``: the printed form drops the first link's mass.
- The multiplier solves the acceleration-level constraint ``n . X_e_ddot = 0``::

      lambda = -n . (J M^-1 (tau - C theta_dot - G) + J_dot theta_dot) / (n^T J M^-1 J^T n).

The thesis gives no masses or lengths; :meth:`ArmParams.section_5_2_3` uses ``m1 = m2 = 1 kg``,
``L1 = L2 = 1 m``, ``g = 9.81`` and puts the line through the initial configuration.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxaero._pytree import check, check_positive, pytree_dataclass

__all__ = [
    "CartesianLineParams",
    "cartesian_contact",
    "cartesian_accel",
    "cartesian_step",
    "cartesian_to_q",
    "q_to_cartesian",
    "cartesian_constraint",
    "cartesian_state",
    "ArmParams",
    "arm_fk",
    "arm_jacobian",
    "arm_jacobian_dot",
    "arm_mass_matrix",
    "arm_coriolis",
    "arm_gravity",
    "arm_task_space",
    "arm_contact",
    "arm_accel",
    "arm_step",
    "arm_constraint",
    "arm_tip_velocity",
    "arm_ik",
    "arm_state",
    "arm_energy",
    "S_P",
    "S_V",
    "S_F",
    "S_TH",
    "S_THD",
    "S_FT",
]

S_P, S_V, S_F = slice(0, 2), slice(2, 4), slice(4, 6)
S_TH, S_THD, S_FT = slice(0, 2), slice(2, 4), slice(4, 6)


def _check_finite(owner: Any, name: str, value: Any) -> None:
    check(owner, name, value, lambda a: True, "finite")


# ----------------------------------------------------------------------------------------------
# planar Cartesian manipulator (5.37)-(5.43)


@pytree_dataclass
class CartesianLineParams:
    """The line ``p1 + A p2 + b = 0`` of the planar Cartesian example (pytree, batchable).

    Attributes:
      A: slope parameter (the normal is ``[1, A]``), finite [-].
      b: offset, finite [m].
    """

    A: Any = 1.0
    b: Any = 1.0

    def __post_init__(self) -> None:
        _check_finite("CartesianLineParams", "A", self.A)
        _check_finite("CartesianLineParams", "b", self.b)

    @classmethod
    def section_5_2(cls) -> "CartesianLineParams":
        """The Section 5.2 line: ``A = b = 1``."""
        return cls(A=1.0, b=1.0)


def cartesian_contact(u: jax.Array, params: CartesianLineParams) -> tuple[jax.Array, jax.Array]:
    """Constraint multiplier and force (5.39)-(5.41).

    Args:
      u: (2,) input [N].
    Returns:
      ``(lam, f)``: lambda [N] and the contact force ``f = [lambda, A lambda]`` (2,) [N].
    """
    A = params.A
    lam = -(u[0] + A * u[1]) / (1.0 + A**2)
    return lam, jnp.stack([lam, A * lam])


def cartesian_accel(u: jax.Array, params: CartesianLineParams) -> jax.Array:
    """Constrained acceleration ``p_ddot = u + f`` (5.37)-(5.38), (2,) [m/s^2]."""
    _, f = cartesian_contact(u, params)
    return u + f


def cartesian_step(t: ArrayLike, x: jax.Array, u: jax.Array, dt: float, params: CartesianLineParams) -> jax.Array:
    """Exact one-step map of the constrained point mass with a held input.

    Args:
      x: (6,) state ``[p, v, f]``; u: (2,) input; dt: step [s].
    Returns:
      (6,) next state; ``f`` is the contact force during the step (the sensor reading).
    """
    del t
    _, f = cartesian_contact(u, params)
    a = u + f
    p, v = x[S_P], x[S_V]
    return jnp.concatenate([p + v * dt + 0.5 * a * dt**2, v + a * dt, f])


def cartesian_constraint(x: jax.Array, params: CartesianLineParams) -> tuple[jax.Array, jax.Array]:
    """Constraint residuals ``(p1 + A p2 + b, v1 + A v2)`` (both 0 on the line)."""
    return (x[0] + params.A * x[1] + params.b, x[2] + params.A * x[3])


def cartesian_to_q(p: jax.Array, params: CartesianLineParams) -> jax.Array:
    """The coordinates (5.42): ``q = [p1 + A p2 + b, p2]``."""
    return jnp.stack([p[0] + params.A * p[1] + params.b, p[1]])


def q_to_cartesian(q: jax.Array, params: CartesianLineParams) -> jax.Array:
    """The inverse transformation (5.43): ``p = [q1 - A q2 - b, q2]``."""
    return jnp.stack([q[0] - params.A * q[1] - params.b, q[1]])


def cartesian_state(p2: ArrayLike, v2: ArrayLike, params: CartesianLineParams) -> jax.Array:
    """A state ``(6,)`` on the line with ``p2``, ``v2`` given and zero force reading."""
    p2 = jnp.asarray(p2, dtype=jnp.result_type(float))
    v2 = jnp.asarray(v2, dtype=p2.dtype)
    p = q_to_cartesian(jnp.stack([0.0 * p2, p2]), params)
    return jnp.concatenate([p, jnp.stack([-params.A * v2, v2]), jnp.zeros(2, p2.dtype)])


# ----------------------------------------------------------------------------------------------
# 2-DoF arm (5.68)-(5.82)


@pytree_dataclass
class ArmParams:
    """2-DoF planar arm with point masses at the link ends, on the line ``X_e1 + a X_e2 + b = 0``.

    Attributes:
      m1, m2: link masses [kg], > 0.
      L1, L2: link lengths [m], > 0.
      g: gravity [m/s^2], >= 0 (along ``-X_e2``).
      a: line parameter (normal ``[1, a]``), finite.
      b: line offset [m], finite.
    """

    m1: Any = 1.0
    m2: Any = 1.0
    L1: Any = 1.0
    L2: Any = 1.0
    g: Any = 9.81
    a: Any = 1.0
    b: Any = -math.sqrt(3.0)

    def __post_init__(self) -> None:
        for name in ("m1", "m2", "L1", "L2"):
            check_positive("ArmParams", name, getattr(self, name))
        check("ArmParams", "g", self.g, lambda v: bool(np.all(v >= 0)), ">= 0 (finite)")
        _check_finite("ArmParams", "a", self.a)
        _check_finite("ArmParams", "b", self.b)

    @classmethod
    def section_5_2_3(
        cls, a: float = 1.0, theta0: ArrayLike | Sequence[float] = (math.pi / 6, -math.pi / 3)
    ) -> "ArmParams":
        """Section 5.2.3: ``a = 1``; ``m = L = 1`` (not given in the thesis); line through ``theta0``."""
        p = cls(a=a, b=0.0)
        xe = arm_fk(jnp.asarray(theta0, dtype=jnp.result_type(float)), p)
        return cls(a=a, b=float(-(xe[0] + a * xe[1])))


def arm_fk(th: jax.Array, p: ArmParams) -> jax.Array:
    """End-effector position ``X_e`` (2,) [m] ((5.81) with the printed dot removed)."""
    t12 = th[0] + th[1]
    return jnp.stack([p.L1 * jnp.cos(th[0]) + p.L2 * jnp.cos(t12), p.L1 * jnp.sin(th[0]) + p.L2 * jnp.sin(t12)])


def arm_jacobian(th: jax.Array, p: ArmParams) -> jax.Array:
    """Jacobian ``J = d X_e / d theta`` (5.80), (2, 2)."""
    s1, c1 = jnp.sin(th[0]), jnp.cos(th[0])
    s12, c12 = jnp.sin(th[0] + th[1]), jnp.cos(th[0] + th[1])
    return jnp.array([[-s1 * p.L1 - s12 * p.L2, -s12 * p.L2], [c1 * p.L1 + c12 * p.L2, c12 * p.L2]])


def arm_jacobian_dot(th: jax.Array, thd: jax.Array, p: ArmParams) -> jax.Array:
    """Time derivative ``J_dot`` (2, 2) along ``theta_dot``."""
    return jax.jvp(lambda q: arm_jacobian(q, p), (th,), (thd,))[1]


def arm_mass_matrix(th: jax.Array, p: ArmParams) -> jax.Array:
    """Inertia matrix M(theta) (5.76), (2, 2) [kg m^2]."""
    c2 = jnp.cos(th[1])
    m12 = p.m2 * (p.L2**2 + p.L1 * p.L2 * c2)
    return jnp.array([[p.m1 * p.L1**2 + p.m2 * (p.L1**2 + 2 * p.L1 * p.L2 * c2 + p.L2**2), m12], [m12, p.m2 * p.L2**2]])


def arm_coriolis(th: jax.Array, thd: jax.Array, p: ArmParams) -> jax.Array:
    """Coriolis/centrifugal matrix C(theta, theta_dot) (5.77), (2, 2)."""
    h = p.m2 * p.L1 * p.L2 * jnp.sin(th[1])
    return jnp.array([[-h * thd[1], -h * (thd[0] + thd[1])], [h * thd[0], 0.0 * h]])


def arm_gravity(th: jax.Array, p: ArmParams) -> jax.Array:
    """Gravity torque G(theta) (2,) [N m]: (5.78) corrected to ``G1 = (m1 + m2) g L1 c1 + m2 g L2 c12``."""
    c1, c12 = jnp.cos(th[0]), jnp.cos(th[0] + th[1])
    return jnp.stack([(p.m1 + p.m2) * p.g * p.L1 * c1 + p.m2 * p.g * p.L2 * c12, p.m2 * p.g * p.L2 * c12])


def arm_energy(x: jax.Array, p: ArmParams) -> jax.Array:
    """Kinetic plus potential energy [J] (for checks: conserved with zero torque and no contact work)."""
    th, thd = x[S_TH], x[S_THD]
    T = 0.5 * thd @ arm_mass_matrix(th, p) @ thd
    U = p.m1 * p.g * p.L1 * jnp.sin(th[0]) + p.m2 * p.g * (p.L1 * jnp.sin(th[0]) + p.L2 * jnp.sin(th[0] + th[1]))
    return T + U


def arm_task_space(th: jax.Array, thd: jax.Array, p: ArmParams) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Task-space terms (5.70)-(5.71): ``(Lambda (2, 2), eta (2,), J (2, 2), sigma_min(J))``.

    ``Lambda = J^-T M J^-1`` and ``eta = J^-T (C theta_dot + G) - Lambda J_dot theta_dot``. J is singular
    at ``sin(theta2) = 0`` (stretched or folded arm); the smallest singular value is returned so that
    callers can flag it (``|det J| = L1 L2 |sin theta2|``).
    """
    J = arm_jacobian(th, p)
    det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
    sing = jnp.abs(det) < 1e-9
    det_s = jnp.where(sing, 1e-9, det)
    Jinv = jnp.array([[J[1, 1], -J[0, 1]], [-J[1, 0], J[0, 0]]]) / det_s
    M = arm_mass_matrix(th, p)
    Lam = Jinv.T @ M @ Jinv
    eta = Jinv.T @ (arm_coriolis(th, thd, p) @ thd + arm_gravity(th, p)) - Lam @ arm_jacobian_dot(th, thd, p) @ thd
    smin = jnp.linalg.svd(J, compute_uv=False)[-1]
    return Lam, eta, J, smin


def arm_contact(th: jax.Array, thd: jax.Array, tau: jax.Array, p: ArmParams) -> tuple[jax.Array, jax.Array]:
    """Constraint multiplier lambda [N] and tip force ``n lambda`` (2,) [N] for torques ``tau``."""
    n = jnp.stack([jnp.ones_like(p.a), p.a])
    M = arm_mass_matrix(th, p)
    J = arm_jacobian(th, p)
    rhs = tau - arm_coriolis(th, thd, p) @ thd - arm_gravity(th, p)
    JMinv = J @ jnp.linalg.solve(M, jnp.eye(2, dtype=M.dtype))
    num = n @ (JMinv @ rhs + arm_jacobian_dot(th, thd, p) @ thd)
    den = n @ JMinv @ J.T @ n
    lam = -num / den
    return lam, n * lam


def arm_accel(th: jax.Array, thd: jax.Array, tau: jax.Array, p: ArmParams) -> tuple[jax.Array, jax.Array]:
    """Joint accelerations (2,) on the line and the tip force (2,): ``(theta_ddot, n lambda)``."""
    lam, ft = arm_contact(th, thd, tau, p)
    J = arm_jacobian(th, p)
    rhs = tau + J.T @ ft - arm_coriolis(th, thd, p) @ thd - arm_gravity(th, p)
    return jnp.linalg.solve(arm_mass_matrix(th, p), rhs), ft


def arm_step(t: ArrayLike, x: jax.Array, u: jax.Array, dt: float, p: ArmParams) -> jax.Array:
    """One RK4 step of the constrained arm with held torques ``u`` (2,); the tip-force reading is the force
    at the end of the step."""
    del t

    def f(z: jax.Array) -> jax.Array:
        acc, _ = arm_accel(z[:2], z[2:], u, p)
        return jnp.concatenate([z[2:], acc])

    z = x[:4]
    k1 = f(z)
    k2 = f(z + dt / 2 * k1)
    k3 = f(z + dt / 2 * k2)
    k4 = f(z + dt * k3)
    zn = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    _, ft = arm_contact(zn[:2], zn[2:], u, p)
    return jnp.concatenate([zn, ft])


def arm_tip_velocity(x: jax.Array, p: ArmParams) -> jax.Array:
    """End-effector velocity ``V = J theta_dot`` (5.82), (2,) [m/s]."""
    return arm_jacobian(x[S_TH], p) @ x[S_THD]


def arm_constraint(x: jax.Array, p: ArmParams) -> tuple[jax.Array, jax.Array]:
    """Constraint residuals ``(n . X_e + b, n . V)`` (both 0 on the line)."""
    xe, ve = arm_fk(x[S_TH], p), arm_tip_velocity(x, p)
    return (xe[0] + p.a * xe[1] + p.b, ve[0] + p.a * ve[1])


def arm_ik(xe: jax.Array, p: ArmParams, elbow: float = -1.0) -> jax.Array:
    """Inverse kinematics (2,) for the tip ``xe``; ``elbow = -1`` picks ``theta2 < 0`` (the Section 5.2.3 branch).

    Raises ValueError (concrete inputs) when ``xe`` is out of reach.
    """
    r2 = xe[0] ** 2 + xe[1] ** 2
    c2 = (r2 - p.L1**2 - p.L2**2) / (2 * p.L1 * p.L2)
    check("arm_ik", "xe", c2, lambda v: bool(abs(v) <= 1.0), "within reach: |X_e| in [|L1 - L2|, L1 + L2]")
    t2 = elbow * jnp.arccos(jnp.clip(c2, -1.0, 1.0))
    t1 = jnp.arctan2(xe[1], xe[0]) - jnp.arctan2(p.L2 * jnp.sin(t2), p.L1 + p.L2 * jnp.cos(t2))
    return jnp.stack([t1, t2])


def arm_state(
    theta: ArrayLike | Sequence[float], p: ArmParams, theta_dot: ArrayLike | Sequence[float] = (0.0, 0.0)
) -> jax.Array:
    """A state (6,) from joint angles and rates with zero tip-force reading."""
    th = jnp.asarray(theta, dtype=jnp.result_type(float))
    return jnp.concatenate([th, jnp.asarray(theta_dot, dtype=th.dtype), jnp.zeros(2, th.dtype)])
