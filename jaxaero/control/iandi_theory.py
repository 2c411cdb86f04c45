"""I&I preliminaries (thesis Section 5.1): the scalar example (5.18)-(5.25), the manifold error (5.11) and the
adaptive law of Theorem 5.1.2 (5.30)-(5.36). Part of :mod:`jaxaero.control.iandi` (which re-exports these
names and notes where the printed derivations slip).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxaero._pytree import check, check_positive, pytree_dataclass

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
    "thm512_example",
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

    k: Any = 1.0
    eps: Any = 1.0
    gamma1: Any = 1.0
    gamma2: Any = 1.0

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


def thm512_example() -> tuple[Thm512System, Thm512Gains, Array]:
    """An instance of the class of Theorem 5.1.2 (the thesis states the theorem without one), for
    demonstrations and checks: ``f = -x1`` (``V = x1^2 / 2``, so ``dV f = -x1^2 <= 0``), ``g = 1``,
    ``Phi = x1 x2 + x2^2 / 2 + sin x1``; gains ``k = 2, eps = 1, gamma1 = 0.7, gamma2 = 0.4``; the unknown
    parameters ``theta = [0.8, 1.6]``. Returns ``(system, gains, theta)``."""
    system = Thm512System(
        f=lambda x1: -x1,
        g=lambda x1: 1.0 + 0.0 * x1,
        Phi=lambda x1, x2: x1 * x2 + 0.5 * x2**2 + jnp.sin(x1),
        dV=lambda x1: x1,
    )
    return system, Thm512Gains(k=2.0, eps=1.0, gamma1=0.7, gamma2=0.4), jnp.array([0.8, 1.6])
