"""References as JAX functions of time, with their time derivatives by automatic differentiation.

A reference is any function ``ref(t) -> y`` (shape ``(m,)``). :func:`derivatives` returns
``Y (m, order + 1)`` with ``Y[:, k] = d^k y / dt^k`` at ``t`` by Taylor-mode propagation
(``jax.experimental.jet``), one pass for all orders, exact to rounding.

Thesis references: :func:`figure8_sls` (3.52), :func:`figure8_outer` (4.30); Chapter 5 and 6
references live next to their scenarios and use the same machinery.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
from jax.experimental import jet
from jax.typing import ArrayLike

__all__ = ["derivatives", "derivatives_jvp", "setpoint", "figure8_sls", "figure8_outer", "smooth_step", "Reference"]

Reference = Callable[[jax.Array], jax.Array]


def derivatives(ref: Reference, t: ArrayLike, order: int) -> jax.Array:
    """Derivatives ``0..order`` of ``ref`` at ``t`` by Taylor mode; returns ``(m, order + 1)``."""
    t = jnp.asarray(t, dtype=jnp.result_type(float))
    y0 = jnp.atleast_1d(ref(t))
    if order == 0:
        return y0[:, None]
    series = [jnp.ones_like(t)] + [jnp.zeros_like(t)] * (order - 1)
    p, s = jet.jet(lambda tt: jnp.atleast_1d(ref(tt)), (t,), (series,))
    cols = [p] + list(s)
    return jnp.stack([jnp.broadcast_to(c, y0.shape) for c in cols], axis=-1)


def _time_derivative(f: Reference) -> Reference:
    """``t -> df/dt (t)`` by one forward-mode product."""
    return lambda tt: jax.jvp(f, (tt,), (jnp.ones_like(tt),))[1]


def derivatives_jvp(ref: Reference, t: ArrayLike, order: int) -> jax.Array:
    """Same as :func:`derivatives` by nested forward-mode differentiation (reference implementation)."""
    t = jnp.asarray(t, dtype=jnp.result_type(float))
    fs: list[Reference] = [lambda tt: jnp.atleast_1d(ref(tt))]
    for _ in range(order):
        fs.append(_time_derivative(fs[-1]))
    return jnp.stack([f(t) for f in fs], axis=-1)


def setpoint(y: ArrayLike | Sequence[float]) -> Reference:
    """A constant reference."""
    y = jnp.asarray(y, dtype=jnp.result_type(float))
    return lambda t: y + 0.0 * t


def figure8_sls(t: ArrayLike) -> jax.Array:
    """The figure-8 of (3.52): ``[3 sin(pi t/8), 1.5 sin(pi t/4), 0.5 sin(pi t/8) - 9, 0.02 t]``.

    Units m, m, m, rad; NED, so ``y3 = -9`` is 9 m above the origin.
    """
    w = jnp.pi / 8
    return jnp.stack([3.0 * jnp.sin(w * t), 1.5 * jnp.sin(2 * w * t), 0.5 * jnp.sin(w * t) - 9.0, 0.02 * t])


def figure8_outer(t: ArrayLike) -> jax.Array:
    """The figure-8 of (4.30): ``[1.5 sin(pi t/8), 0.75 sin(pi t/4), 0.5 sin(pi t/8) - 0.6]`` m."""
    w = jnp.pi / 8
    return jnp.stack([1.5 * jnp.sin(w * t), 0.75 * jnp.sin(2 * w * t), 0.5 * jnp.sin(w * t) - 0.6])


def smooth_step(t: ArrayLike, t0: float, t1: float) -> jax.Array:
    """A C-infinity step from 0 at ``t <= t0`` to 1 at ``t >= t1`` (for blending references in)."""
    s = jnp.clip((t - t0) / (t1 - t0), 0.0, 1.0)

    def bump(z: jax.Array) -> jax.Array:
        zs = jnp.where(z > 0, z, 1.0)
        return jnp.where(z > 0, jnp.exp(-1.0 / zs), 0.0)

    a, b = bump(s), bump(1.0 - s)
    return a / (a + b)


def factorials(n: int) -> list[float]:
    return [float(math.factorial(k)) for k in range(n + 1)]
