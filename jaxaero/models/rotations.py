"""Rotations and attitude kinematics shared by every model (thesis conventions).

Frames: navigation frame NED (n3 down); body frame forward-right-down. ZYX Euler angles
``eta = [phi, theta, psi]`` with ``R = R_z(psi) R_y(theta) R_x(phi)`` mapping body to navigation
coordinates, ``eta_dot = W(eta) omega`` (2.4). The pendulum direction is
``q = R_n1(alpha) R_n2(beta) n3 = [s_beta, -s_alpha c_beta, c_alpha c_beta]`` (Section 2.1).

Quaternions are Hamilton ``[w, x, y, z]`` rotating body to navigation coordinates (the convention of
PX4 and of MuJoCo's free joints). :func:`R_to_quat` and :func:`quat_to_R` accept NumPy arrays too and
then compute in NumPy (float64), for the MuJoCo reference models.
"""

from __future__ import annotations

from typing import Any, TypeVar

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "skew",
    "vee",
    "rot_x",
    "rot_y",
    "rot_z",
    "euler_to_R",
    "R_to_euler",
    "euler_rate_matrix",
    "euler_rate_matrix_inv",
    "pendulum_q",
    "pendulum_omega_map",
    "E3",
    "quat_mul",
    "quat_conj",
    "quat_to_R",
    "R_to_quat",
    "quat_from_two_vectors",
]

E3 = jnp.array([0.0, 0.0, 1.0])


def skew(w: jax.Array) -> jax.Array:
    """S(w) with S(w) x = w x x, the skew operator of (2.3c)."""
    w1, w2, w3 = w[0], w[1], w[2]
    z = jnp.zeros_like(w1)
    return jnp.stack([jnp.stack([z, -w3, w2]), jnp.stack([w3, z, -w1]), jnp.stack([-w2, w1, z])])


def vee(S: jax.Array) -> jax.Array:
    """Inverse of :func:`skew`: the vector of a skew-symmetric matrix."""
    return jnp.stack([S[2, 1], S[0, 2], S[1, 0]])


def rot_x(a: jax.Array) -> jax.Array:
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([o, z, z]), jnp.stack([z, c, -s]), jnp.stack([z, s, c])])


def rot_y(a: jax.Array) -> jax.Array:
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, z, s]), jnp.stack([z, o, z]), jnp.stack([-s, z, c])])


def rot_z(a: jax.Array) -> jax.Array:
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, -s, z]), jnp.stack([s, c, z]), jnp.stack([z, z, o])])


def euler_to_R(eta: jax.Array) -> jax.Array:
    """Body-to-navigation rotation ``R = R_z(psi) R_y(theta) R_x(phi)`` for ZYX Euler angles."""
    return rot_z(eta[2]) @ rot_y(eta[1]) @ rot_x(eta[0])


def R_to_euler(R: jax.Array) -> jax.Array:
    """ZYX Euler angles of a rotation matrix (``|theta| < pi/2``)."""
    phi = jnp.arctan2(R[2, 1], R[2, 2])
    theta = -jnp.arcsin(jnp.clip(R[2, 0], -1.0, 1.0))
    psi = jnp.arctan2(R[1, 0], R[0, 0])
    return jnp.stack([phi, theta, psi])


def euler_rate_matrix(eta: jax.Array) -> jax.Array:
    """W(eta) of (2.4): ``eta_dot = W(eta) omega`` with omega in the body frame. Singular at c_theta = 0."""
    # tan written as sin/cos: Taylor mode (jax.experimental.jet) has no rule for tan
    sp, cp = jnp.sin(eta[0]), jnp.cos(eta[0])
    st, ct = jnp.sin(eta[1]), jnp.cos(eta[1])
    tt = st / ct
    o, z = jnp.ones_like(sp), jnp.zeros_like(sp)
    return jnp.stack([jnp.stack([o, sp * tt, cp * tt]), jnp.stack([z, cp, -sp]), jnp.stack([z, sp / ct, cp / ct])])


def euler_rate_matrix_inv(eta: jax.Array) -> jax.Array:
    """W(eta)^-1: ``omega = W^-1 eta_dot`` (defined everywhere)."""
    sp, cp = jnp.sin(eta[0]), jnp.cos(eta[0])
    st, ct = jnp.sin(eta[1]), jnp.cos(eta[1])
    o, z = jnp.ones_like(sp), jnp.zeros_like(sp)
    return jnp.stack([jnp.stack([o, z, -st]), jnp.stack([z, cp, sp * ct]), jnp.stack([z, -sp, cp * ct])])


def pendulum_q(alpha: jax.Array, beta: jax.Array) -> jax.Array:
    """Unit cable direction ``q = [s_beta, -s_alpha c_beta, c_alpha c_beta]`` (from quadrotor to load)."""
    return jnp.stack([jnp.sin(beta), -jnp.sin(alpha) * jnp.cos(beta), jnp.cos(alpha) * jnp.cos(beta)])


def pendulum_omega_map(alpha: jax.Array) -> jax.Array:
    """The matrix of (2.12): ``omega_L = [e1, (0, c_alpha, s_alpha)] @ [gamma_alpha, gamma_beta]``."""
    z, o = jnp.zeros_like(alpha), jnp.ones_like(alpha)
    return jnp.stack([jnp.stack([o, z]), jnp.stack([z, jnp.cos(alpha)]), jnp.stack([z, jnp.sin(alpha)])])


# ----------------------------------------------------------------------------------------------
# quaternions (Hamilton, [w, x, y, z], body -> navigation)


# the quaternion functions compute in the array library of their argument: NumPy in, NumPy out
_Arr = TypeVar("_Arr", jax.Array, np.ndarray)


def _xp(a: jax.Array | np.ndarray) -> Any:
    return np if isinstance(a, np.ndarray) else jnp


def quat_mul(a: _Arr, b: _Arr) -> _Arr:
    """Hamilton product ``a b`` of two quaternions (4,)."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    return _xp(a).stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_conj(q: _Arr) -> _Arr:
    """Conjugate (the inverse of a unit quaternion)."""
    return q * _xp(q).array([1.0, -1.0, -1.0, -1.0], q.dtype)


def quat_to_R(q: _Arr) -> _Arr:
    """Rotation matrix (3, 3) of a quaternion ``[w, x, y, z]``, normalised first (simulators keep it
    unit only up to round-off)."""
    xp = _xp(q)
    n = xp.sqrt(xp.sum(q**2))
    w, x, y, z = q / xp.where(n > 0, n, 1.0)
    return xp.stack(
        [
            xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
            xp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
            xp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
        ]
    )


def R_to_quat(R: _Arr) -> _Arr:
    """Unit quaternion ``[w, x, y, z]`` with ``w >= 0`` of a rotation matrix (Shepperd's method).

    All four branches are evaluated on safe (positive) arguments and the best-conditioned one (largest
    of ``tr R`` and the diagonal) is selected, so the result and its gradient stay finite for every
    rotation.
    """
    xp = _xp(R)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    s0 = 2.0 * xp.sqrt(xp.maximum(1.0 + tr, 1e-12))
    s1 = 2.0 * xp.sqrt(xp.maximum(1.0 + R[0, 0] - R[1, 1] - R[2, 2], 1e-12))
    s2 = 2.0 * xp.sqrt(xp.maximum(1.0 - R[0, 0] + R[1, 1] - R[2, 2], 1e-12))
    s3 = 2.0 * xp.sqrt(xp.maximum(1.0 - R[0, 0] - R[1, 1] + R[2, 2], 1e-12))
    cands = xp.stack(
        [
            xp.stack([0.25 * s0, (R[2, 1] - R[1, 2]) / s0, (R[0, 2] - R[2, 0]) / s0, (R[1, 0] - R[0, 1]) / s0]),
            xp.stack([(R[2, 1] - R[1, 2]) / s1, 0.25 * s1, (R[0, 1] + R[1, 0]) / s1, (R[0, 2] + R[2, 0]) / s1]),
            xp.stack([(R[0, 2] - R[2, 0]) / s2, (R[0, 1] + R[1, 0]) / s2, 0.25 * s2, (R[1, 2] + R[2, 1]) / s2]),
            xp.stack([(R[1, 0] - R[0, 1]) / s3, (R[0, 2] + R[2, 0]) / s3, (R[1, 2] + R[2, 1]) / s3, 0.25 * s3]),
        ]
    )
    q = cands[xp.argmax(xp.stack([tr, R[0, 0], R[1, 1], R[2, 2]]))]
    q = q * xp.where(q[0] < 0, -1.0, 1.0)
    return q / xp.sqrt(xp.sum(q**2))


def quat_from_two_vectors(src: jax.Array, dst: jax.Array, eps: float = 1e-5) -> jax.Array:
    """Shortest-arc unit quaternion rotating ``src`` onto ``dst`` (PX4's ``Quatf(src, dst)``; for
    opposite vectors a half turn about an axis orthogonal to ``src``)."""
    cr = jnp.cross(src, dst)
    d = jnp.dot(src, dst)
    anti = (jnp.linalg.norm(cr) < eps) & (d < 0)
    a = jnp.abs(src)
    # PX4 picks the axis of src's smallest component to build an orthogonal rotation axis
    e = jnp.eye(3, dtype=src.dtype)
    axis = jnp.where(a[0] < a[1], jnp.where(a[0] < a[2], e[0], e[2]), jnp.where(a[1] < a[2], e[1], e[2]))
    cr = jnp.where(anti, jnp.cross(src, axis), cr)
    w = jnp.where(anti, 0.0, d + jnp.sqrt(jnp.dot(src, src) * jnp.dot(dst, dst)))
    q = jnp.concatenate([w[None], cr])
    return q / jnp.linalg.norm(q)
