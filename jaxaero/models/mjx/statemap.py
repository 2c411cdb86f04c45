"""State maps between the MJX slung-load state and the analytic coordinates of (2.14).

MJX (generalised) coordinates of the SLS MJCF model ``assets/sls_gazebo.xml`` (world frame = N, NED):

  ``qpos (9,) = [p_Q (3) m, quat (4) = [w, x, y, z] body->N, j1, j2 rad]``
  ``qvel (8,) = [v_Q (3) m/s in N, omega (3) rad/s in B, j1_dot, j2_dot rad/s]``

where ``j1, j2`` are the universal-joint angles of the rod relative to the drone body: the rod frame is
``R Rx(j1) Ry(j2)``, so the cable direction in B is ``q_B = pendulum_q(j1, j2)`` and in N ``q = R q_B``.

Analytic coordinates of (2.14) (``jaxaero.models.sls`` layout):

  ``x (16,) = [p_L (3), alpha, beta, eta (3), v_L (3), gamma_alpha, gamma_beta, omega (3)]``

with ``q = R_n1(alpha) R_n2(beta) n3 = pendulum_q(alpha, beta)`` (angles in N, Section 2.1),
``p_L = p_Q + L q`` (2.1), ``v_L = v_Q + L q_dot`` (2.2), ``gamma = [alpha_dot, beta_dot]`` and
``eta`` the ZYX Euler angles of R (2.4).

The pendulum-angle rates use that the two columns of ``dq/d(alpha, beta)`` are orthogonal with norms
``c_beta`` and 1, so ``alpha_dot = (dq/dalpha . q_dot) / c_beta^2`` and ``beta_dot = dq/dbeta . q_dot``.
Both maps are singular where ``c_beta = 0`` (analytic side), ``c_j2 = 0`` (joint side) or
``c_theta = 0`` (Euler angles); there they return a ``singular`` flag and finite values.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxaero.models import rotations as rot

__all__ = [
    "quat_to_R",
    "R_to_quat",
    "mjx_to_analytic",
    "analytic_to_mjx",
    "pendulum_q_jacobian",
    "SLS_NQ",
    "SLS_NV",
    "SING_TOL",
]

SLS_NQ = 9
SLS_NV = 8
SING_TOL = 1e-6


# quaternions: one implementation, in jaxaero.models.rotations
quat_to_R = rot.quat_to_R
R_to_quat = rot.R_to_quat


def pendulum_q_jacobian(a: jax.Array, b: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Columns ``dq/da, dq/db`` (each (3,)) of ``q = pendulum_q(a, b)``; orthogonal, norms ``c_b`` and 1."""
    sa, ca, sb, cb = jnp.sin(a), jnp.cos(a), jnp.sin(b), jnp.cos(b)
    dqa = jnp.stack([jnp.zeros_like(a), -ca * cb, -sa * cb])
    dqb = jnp.stack([cb, sa * sb, -ca * sb])
    return dqa, dqb


def _angles_of_q(q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(a, b)`` with ``pendulum_q(a, b) = q`` for a unit vector q (``|b| <= pi/2``)."""
    b = jnp.arcsin(jnp.clip(q[0], -1.0, 1.0))
    a = jnp.arctan2(-q[1], q[2])
    return a, b


def _rates_of_qdot(a: jax.Array, b: jax.Array, qdot: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(a_dot, b_dot)`` from ``q_dot`` (least squares, exact on the tangent plane); flags ``c_b ~ 0``."""
    dqa, dqb = pendulum_q_jacobian(a, b)
    cb2 = jnp.cos(b) ** 2
    sing = cb2 < SING_TOL
    a_dot = jnp.dot(dqa, qdot) / jnp.where(sing, 1.0, cb2)
    b_dot = jnp.dot(dqb, qdot)
    return a_dot, b_dot, sing


def mjx_to_analytic(qpos: jax.Array, qvel: jax.Array, L: float | jax.Array) -> tuple[jax.Array, jax.Array]:
    """MJX SLS state -> analytic 16-state of (2.14).

    Args:
      qpos: (9,) ``[p_Q, quat, j1, j2]``; qvel: (8,) ``[v_Q (N), omega (B), j1_dot, j2_dot]``.
      L: rod length [m] (drone CoM to load).

    Returns:
      ``(x (16,), singular)``; ``singular`` is True where ``c_beta``, ``c_theta`` or ``c_j2`` vanish.
    """
    pQ, quat, j = qpos[0:3], qpos[3:7], qpos[7:9]
    vQ, w, jd = qvel[0:3], qvel[3:6], qvel[6:8]
    R = quat_to_R(quat)
    eta = rot.R_to_euler(R)
    qB = rot.pendulum_q(j[0], j[1])
    dq1, dq2 = pendulum_q_jacobian(j[0], j[1])
    qBdot = dq1 * jd[0] + dq2 * jd[1]
    q = R @ qB
    qdot = R @ (jnp.cross(w, qB) + qBdot)
    a, b = _angles_of_q(q)
    ga, gb, sing_b = _rates_of_qdot(a, b, qdot)
    pL = pQ + L * q
    vL = vQ + L * qdot
    x = jnp.concatenate([pL, jnp.stack([a, b]), eta, vL, jnp.stack([ga, gb]), w])
    singular = sing_b | (jnp.cos(eta[1]) ** 2 < SING_TOL) | (jnp.cos(j[1]) ** 2 < SING_TOL)
    return x, singular


def analytic_to_mjx(x: jax.Array, L: float | jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Analytic 16-state of (2.14) -> MJX SLS ``(qpos (9,), qvel (8,), singular)``; inverse of :func:`mjx_to_analytic`."""
    pL, a, b, eta = x[0:3], x[3], x[4], x[5:8]
    vL, ga, gb, w = x[8:11], x[11], x[12], x[13:16]
    R = rot.euler_to_R(eta)
    quat = R_to_quat(R)
    q = rot.pendulum_q(a, b)
    dqa, dqb = pendulum_q_jacobian(a, b)
    qdot = dqa * ga + dqb * gb
    pQ = pL - L * q
    vQ = vL - L * qdot
    qB = R.T @ q
    j1, j2 = _angles_of_q(qB)
    qBdot = R.T @ qdot - jnp.cross(w, qB)
    j1d, j2d, sing_j = _rates_of_qdot(j1, j2, qBdot)
    qpos = jnp.concatenate([pQ, quat, jnp.stack([j1, j2])])
    qvel = jnp.concatenate([vQ, w, jnp.stack([j1d, j2d])])
    singular = sing_j | (jnp.cos(b) ** 2 < SING_TOL) | (jnp.cos(eta[1]) ** 2 < SING_TOL)
    return qpos, qvel, singular
