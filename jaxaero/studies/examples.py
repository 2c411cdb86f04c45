"""A small test system for the studies machinery: a planar point mass (double integrator) with drag.

Plant (per axis, 2 axes)::

    p' = v,    m v' = sat(u) - d v + w,

with mass ``m`` [kg], linear drag ``d`` [N s/m], constant disturbance ``w`` [N] and input saturation
``|u_j| <= u_max`` [N]. State ``x = [p (2), v (2)]``, input ``u`` (2,) force [N]. The controller is the
LQR state feedback ``u = -K (x - x_d)`` designed on the nominal model ``(m_nom, d = 0)`` with
:func:`jaxaero.control.lqr.lqr`, tracking the set point ``x_d = 0``. Small enough to compile in seconds,
rich enough (saturation, model mismatch, disturbance, noise) that gradient tuning of ``Q, R`` and
identification of ``m, d`` are non-trivial.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from jaxaero.control.lqr import lqr
from typing import Any, Callable, Mapping, Sequence

from jaxaero.studies.montecarlo import Scenario, independent, scaled, uniform

__all__ = [
    "point_mass_dynamics",
    "point_mass_scenario",
    "point_mass_sampler",
    "point_mass_lqr",
    "pendulum_scenario",
    "NOMINAL",
]

NOMINAL = {"mass": 1.0, "drag": 0.5}
U_MAX = 4.0


def point_mass_dynamics(
    x: jax.Array, u: jax.Array, mass: ArrayLike, drag: ArrayLike, w: ArrayLike = 0.0, u_max: float = U_MAX
) -> jax.Array:
    """``xdot`` (4,) of the planar point mass; ``u`` (2,) [N] is saturated at ``u_max``."""
    _p, v = x[:2], x[2:]
    us = u_max * jnp.tanh(u / u_max)  # smooth saturation keeps rollouts differentiable
    return jnp.concatenate([v, (us - drag * v + w) / mass])


def point_mass_lqr(log_q: jax.Array, log_r: jax.Array, mass: ArrayLike = NOMINAL["mass"]) -> jax.Array:
    """LQR gain (2, 4) on the nominal double integrator for weights ``Q = diag(exp(log_q))`` (4,),
    ``R = exp(log_r) I_2`` (log weights keep them positive under gradient descent)."""
    A = jnp.block([[jnp.zeros((2, 2)), jnp.eye(2)], [jnp.zeros((2, 2)), jnp.zeros((2, 2))]])
    B = jnp.concatenate([jnp.zeros((2, 2)), jnp.eye(2) / mass], axis=0)
    return lqr(A, B, jnp.diag(jnp.exp(log_q)), jnp.exp(log_r) * jnp.eye(2), eigvals=False)[0]


def point_mass_scenario(
    K: jax.Array | None = None, t_final: float = 5.0, dt: float = 0.01, noise: bool = False
) -> Scenario:
    """The point-mass set-point scenario; ``K`` (2, 4) fixed gain, or None: ``sample["K"]`` is used."""

    def plant(s: Mapping[str, jax.Array]) -> Callable[[Any, Any, Any], jax.Array]:
        return lambda t, x, u: point_mass_dynamics(x, u, s["mass"], s["drag"], s["w"])

    def controller(s: Mapping[str, jax.Array]) -> Callable[[Any, Any], Any]:
        Kc = s["K"] if K is None else K
        return lambda t, y: -Kc @ y

    return Scenario(
        name="point_mass",
        plant=plant,
        controller=controller,
        x0=lambda s: s["x0"],
        reference=lambda t: jnp.zeros(2) + 0.0 * t,
        output=lambda x: x[:2],
        t_final=t_final,
        dt=dt,
        noise_std=(lambda s: s["noise"]) if noise else None,
        settle_tol=0.2,
    )


def point_mass_sampler(
    rel: float = 0.3, x0_box: float = 2.0, w_max: float = 0.5, noise_std: float = 0.0
) -> Callable[[jax.Array], dict[str, jax.Array]]:
    """Mass and drag ``nominal * (1 + U[-rel, rel])``, ``p(0)`` uniform in a box, rest, disturbance
    uniform in ``[-w_max, w_max]^2``."""
    x0u = uniform(jnp.array([-x0_box, -x0_box, 0.0, 0.0]), jnp.array([x0_box, x0_box, 0.0, 0.0]))
    return independent(
        mass=scaled(NOMINAL["mass"], rel),
        drag=scaled(NOMINAL["drag"], rel),
        x0=x0u,
        w=uniform(-w_max * jnp.ones(2), w_max * jnp.ones(2)),
        noise=jnp.full(4, noise_std),
    )


def pendulum_scenario(
    gains: Sequence[float] = (3.0, 1.5), u_max: float = 0.8, t_final: float = 8.0, dt: float = 0.02
) -> Scenario:
    """Inverted pendulum ``theta'' = sin(theta) - 0.1 theta' + sat(u)`` (units: g/l = 1, 1/s^2) with
    saturated PD ``u = -k_p theta - k_d theta'``, ``|u| <= u_max < 1``: the upright equilibrium has a
    bounded region of attraction (beyond it the pendulum falls to the hanging position), a test case
    for :mod:`jaxaero.studies.roa`. State ``[theta, theta']``; output ``theta`` (target 0)."""
    kp, kd = gains

    def f(t: ArrayLike, x: jax.Array, u: jax.Array) -> jax.Array:
        us = jnp.clip(u[0], -u_max, u_max)
        return jnp.stack([x[1], jnp.sin(x[0]) - 0.1 * x[1] + us])

    return Scenario(
        name="pendulum",
        plant=lambda s: f,
        controller=lambda s: lambda t, y: jnp.stack([-kp * y[0] - kd * y[1]]),
        x0=lambda s: s["x0"],
        reference=lambda t: jnp.zeros(1) + 0.0 * t,
        output=lambda x: x[:1],
        t_final=t_final,
        dt=dt,
        settle_tol=0.05,
    )
