"""Evaluation tasks of the Chapter 6 quadrotor: the hover test and the figure-8 of Section 6.3.3.

* Hover test ("stabilize [0, 0, 0] from p(0) = [1, 1, 0]"): ``HOVER_N = 100`` initial states,
  independent uniforms ``p = [1, 1, 0] + U(+-0.2 m)^3``, ``eta = U(+-0.05 rad)^3``,
  ``v = U(+-0.1 m/s)^3``, ``omega = U(+-0.05 rad/s)^3`` drawn with ``PRNGKey(HOVER_SEED)``;
  ``HOVER_T = 10 s`` closed loop; success = never leaves the flight volume of the env and ends with
  ``|p| < 0.2 m``, ``|v| < 0.1 m/s`` and tilt ``max(|phi|, |theta|) < 5 deg``.
* Tight hover (:func:`tight_hover`): over the same starts, the median final ``|p|`` below
  ``TIGHT_MEDIAN_POS = 5 cm``, every start's final ``|p|`` below ``SUCCESS_POS``, ``|v|`` below
  ``SUCCESS_SPEED`` and tilt below ``SUCCESS_TILT``, and no start leaving the flight volume.
* Figure-8: ``p_r(t) = [1.5 sin(2t) + 1, 0.75 sin(4t), -4 + 2 sin(2t)]`` m (NED), from
  ``p(0) = p_r(0)`` at rest, ``FIG8_T = 2 pi`` s (two periods of the slow axis).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike, DTypeLike

__all__ = [
    "HOVER_N",
    "HOVER_T",
    "HOVER_SEED",
    "HOVER_SPREAD",
    "hover_initial_states",
    "hover_success",
    "figure8",
    "FIG8_T",
    "figure8_initial_state",
    "SUCCESS_POS",
    "SUCCESS_SPEED",
    "SUCCESS_TILT",
    "TIGHT_MEDIAN_POS",
    "tight_hover",
]

HOVER_N = 100
HOVER_T = 10.0
HOVER_SEED = 2026
# half-widths of the uniform spread around s = [1, 1, 0, 0...]: p [m], eta [rad], v [m/s], omega [rad/s]
HOVER_SPREAD = (0.2, 0.2, 0.2, 0.05, 0.05, 0.05, 0.1, 0.1, 0.1, 0.05, 0.05, 0.05)
SUCCESS_POS = 0.2  # m
SUCCESS_SPEED = 0.1  # m/s
SUCCESS_TILT = 5.0 * jnp.pi / 180.0  # rad
TIGHT_MEDIAN_POS = 0.05  # m, the tight hover's bound on the median final position error


def hover_initial_states(n: int = HOVER_N, seed: int = HOVER_SEED, dtype: DTypeLike = jnp.float32) -> jax.Array:
    """The documented hover-test initial states ``(n, 12)`` around ``p(0) = [1, 1, 0]``."""
    z = jax.random.uniform(jax.random.PRNGKey(seed), (n, 12), dtype, -1.0, 1.0)
    center = jnp.zeros(12, dtype).at[0:3].set(jnp.array([1.0, 1.0, 0.0], dtype))
    return center + jnp.asarray(HOVER_SPREAD, dtype) * z


def hover_success(s_final: jax.Array, left_volume: jax.Array) -> jax.Array:
    """Success flags ``(n,)`` from the final states ``(n, 12)`` and ``left_volume (n,)``."""
    pos = jnp.linalg.norm(s_final[:, 0:3], axis=-1)
    speed = jnp.linalg.norm(s_final[:, 6:9], axis=-1)
    tilt = jnp.max(jnp.abs(s_final[:, 3:5]), axis=-1)
    return (~left_volume) & (pos < SUCCESS_POS) & (speed < SUCCESS_SPEED) & (tilt < SUCCESS_TILT)


def tight_hover(s_final: ArrayLike, left_volume: ArrayLike) -> dict[str, jax.Array]:
    """The tight-hover criterion over the start set, from the final states.

    Args:
      s_final: ``(n, 12)`` final states ``[p, eta, v, omega]`` (m, rad, m/s, rad/s) of the n starts.
      left_volume: ``(n,)`` bool, the start left the flight volume during the test.

    Returns a dict of scalar arrays: ``median_pos_err`` and ``max_pos_err`` [m] (final ``|p|``),
    ``max_speed`` [m/s] (final ``|v|``), ``max_tilt`` [rad] (final ``max(|phi|, |theta|)``),
    ``n_outside`` (starts ending with ``|p| >= SUCCESS_POS``), ``n_left`` (starts that left the
    volume), and ``passed``: ``median_pos_err < TIGHT_MEDIAN_POS``, ``max_pos_err < SUCCESS_POS``,
    ``max_speed < SUCCESS_SPEED``, ``max_tilt < SUCCESS_TILT`` and ``n_left == 0``. Pure and jittable.
    """
    s_final, left_volume = jnp.asarray(s_final), jnp.asarray(left_volume)
    if s_final.ndim != 2 or s_final.shape[-1] != 12 or s_final.shape[0] < 1:
        raise ValueError(f"s_final has shape {s_final.shape}; expected (n, 12) with n >= 1 final states")
    if left_volume.shape != s_final.shape[:1]:
        raise ValueError(f"left_volume has shape {left_volume.shape}; expected ({s_final.shape[0]},), one per start")
    pos = jnp.linalg.norm(s_final[:, 0:3], axis=-1)
    speed = jnp.linalg.norm(s_final[:, 6:9], axis=-1)
    tilt = jnp.max(jnp.abs(s_final[:, 3:5]), axis=-1)
    left = left_volume.astype(bool)
    out = {
        "median_pos_err": jnp.median(pos),
        "max_pos_err": jnp.max(pos),
        "max_speed": jnp.max(speed),
        "max_tilt": jnp.max(tilt),
        "n_outside": jnp.sum(pos >= SUCCESS_POS),
        "n_left": jnp.sum(left),
    }
    out["passed"] = (
        (out["median_pos_err"] < TIGHT_MEDIAN_POS)
        & (out["max_pos_err"] < SUCCESS_POS)
        & (out["max_speed"] < SUCCESS_SPEED)
        & (out["max_tilt"] < SUCCESS_TILT)
        & (out["n_left"] == 0)
    )
    return out


def figure8(t: jax.Array | float) -> jax.Array:
    """Section 6.3.3: ``p_r = [1.5 sin(2t) + 1, 0.75 sin(4t), -4 + 2 sin(2t)]`` m (NED)."""
    return jnp.stack([1.5 * jnp.sin(2 * t) + 1.0, 0.75 * jnp.sin(4 * t), -4.0 + 2.0 * jnp.sin(2 * t)])


FIG8_T = 2.0 * 3.141592653589793


def figure8_initial_state(dtype: DTypeLike = jnp.float32) -> jax.Array:
    """At rest on the reference at t = 0: ``p = [1, 0, -4]``."""
    return jnp.zeros(12, dtype).at[0:3].set(figure8(jnp.asarray(0.0, dtype)))
