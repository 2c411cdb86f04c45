"""The Chapter 6 quadrotor: rigid body (6.23) and the simulator's discretisation (6.24).

State and input (frames of (6.23), navigation frame NED, body frame forward-right-down)::

    s = [p (3), eta (3), v (3), omega (3)]      (12,)
        p     position of the CoM in N [m]               S_P     = slice(0, 3)
        eta   ZYX Euler angles [phi, theta, psi] [rad]   S_ETA   = slice(3, 6)
        v     velocity in N [m/s]                        S_V     = slice(6, 9)
        omega angular velocity in B [rad/s]              S_OMEGA = slice(9, 12)
    u = [thrust, tau1, tau2, tau3]               (4,)  [N, N m, N m, N m]

Dynamics (6.23) with ``R = R_z(psi) R_y(theta) R_x(phi)`` (:mod:`jaxaero.models.rotations`)::

    p_dot = v,   m v_dot = m g n3 - u R n3,   eta_dot = W(eta) omega  (2.4),
    J omega_dot = -omega x J omega + tau.

The thesis writes the attitude as ``R_dot = R S(omega)`` (6.23c); the simulator (6.24) propagates the
Euler angles instead, so this module uses ``eta_dot = W(eta) omega`` with the W of (6.24e)/(2.4).

Discretisation (6.24), ``dt = 1 ms`` by default, with ``v_dot`` and ``omega_dot`` held constant over a
step (evaluated at the start of the step)::

    v+ = v + v_dot dt,                omega+ = omega + omega_dot dt,
    p+ = p + v dt + v_dot dt^2 / 2,   eta+   = eta + W(eta) omega dt + W(eta) omega_dot dt^2 / 2.

Every function here indexes the state along its *first* axis, so the same code steps one state
``(12,)`` or a state-major batch ``(12, B)`` (the fast layout for throughput: every component is a
contiguous row and XLA vectorises each line over B). ``jax.vmap`` over ``(B, 12)`` works as usual.

W(eta) is singular at ``cos(theta) = 0``; :func:`is_singular` flags states near it (the RL
environment terminates long before, at its tilt limit).
"""

from __future__ import annotations

import operator
from typing import Any

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike, DTypeLike

from jaxaero._pytree import check_arg, check_positive, check_shape, pytree_dataclass

__all__ = [
    "QuadParams",
    "dynamics",
    "step",
    "rollout",
    "rollout_state_major",
    "is_singular",
    "hover_input",
    "sincos_poly",
    "S_P",
    "S_ETA",
    "S_V",
    "S_OMEGA",
    "N_STATE",
    "N_INPUT",
]

S_P, S_ETA, S_V, S_OMEGA = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)
N_STATE, N_INPUT = 12, 4


@pytree_dataclass
class QuadParams:
    """Quadrotor rigid-body parameters (pytree; every field may be batched for vmap).

    Attributes:
      m: mass [kg], > 0.
      g: gravity [m/s^2], > 0.
      J: (3,) principal inertias ``diag(J1, J2, J3)`` [kg m^2], > 0.
    """

    m: Any = 0.5
    g: Any = 9.81
    J: Any = (0.0135, 0.0135, 0.024)

    def __post_init__(self) -> None:
        object.__setattr__(self, "J", jnp.asarray(self.J, dtype=jnp.result_type(float)))
        check_positive("QuadParams", "m", self.m)
        check_positive("QuadParams", "g", self.g)
        check_shape("QuadParams", "J", self.J, (3,))
        check_positive("QuadParams", "J", self.J)

    @classmethod
    def section_6_3_1(cls) -> "QuadParams":
        """The Section 6.3.1 preset: m = 0.5 kg, g = 9.81 m/s^2, J = diag(0.0135, 0.0135, 0.024) kg m^2."""
        return cls(m=0.5, g=9.81, J=(0.0135, 0.0135, 0.024))

    @property
    def hover_thrust(self) -> jax.Array:
        """The thrust ``m g`` [N] that holds a level hover."""
        return self.m * self.g


def sincos_poly(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(sin x, cos x)`` sharing one range reduction: a float32 throughput path.

    Cody-Waite reduction to ``r in [-pi, pi]``, then Taylor polynomials of ``sin(r/2)``, ``cos(r/2)``
    (degrees 11 and 12, truncation < 1e-7 on ``|r/2| <= pi/2``) and the double-angle formulas. In
    float32 the absolute error is < 5e-7 for ``|x| <= 1e3`` (about 4 ulp of 1, against 0.3e-7 for
    XLA's sin/cos) at a fifth of the cost of XLA's separate sin and cos on CPU. Not for float64
    (the truncation, ~1e-7, would dominate): :func:`step` uses it only when asked.
    """
    dt = x.dtype
    k = jnp.round(x * jnp.asarray(1.0 / (2.0 * 3.141592653589793), dt))
    c1 = jnp.asarray(6.28125, dt)  # 2 pi = c1 + c2, c1 exact in 9 bits so k * c1 is exact
    c2 = jnp.asarray(2.0 * 3.141592653589793 - 6.28125, dt)
    r = (x - k * c1) - k * c2
    h = 0.5 * r
    h2 = h * h
    sh = h * (1 + h2 * (-1 / 6 + h2 * (1 / 120 + h2 * (-1 / 5040 + h2 * (1 / 362880 + h2 * (-1 / 39916800))))))
    ch = 1 + h2 * (-0.5 + h2 * (1 / 24 + h2 * (-1 / 720 + h2 * (1 / 40320 + h2 * (-1 / 3628800 + h2 / 479001600)))))
    return 2 * sh * ch, (ch - sh) * (ch + sh)


def _sincos(x: jax.Array, fast_trig: bool) -> tuple[jax.Array, jax.Array]:
    return sincos_poly(x) if fast_trig else (jnp.sin(x), jnp.cos(x))


def _accels(
    s: jax.Array, u: jax.Array, params: QuadParams, fast_trig: bool = False
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
    """Common part of (6.23)/(6.24): sin/cos once, then v_dot, omega_dot, and W's entries.

    Returns ``(v_dot (3, ...), omega_dot (3, ...), sphi, cphi, ttheta, sec_theta)``.
    """
    phi, theta, psi = s[3], s[4], s[5]
    wx, wy, wz = s[9], s[10], s[11]
    sph, cph = _sincos(phi, fast_trig)
    sth, cth = _sincos(theta, fast_trig)
    sps, cps = _sincos(psi, fast_trig)
    dt_ = s.dtype
    m = jnp.asarray(params.m, dt_)
    g = jnp.asarray(params.g, dt_)
    J = jnp.asarray(params.J, dt_)
    J1, J2, J3 = J[0], J[1], J[2]
    a = u[0] / m  # thrust acceleration along -b3
    # R n3 = third column of R_z R_y R_x
    r13 = cps * sth * cph + sps * sph
    r23 = sps * sth * cph - cps * sph
    r33 = cth * cph
    v_dot = jnp.stack([-a * r13, -a * r23, g - a * r33])
    # J omega_dot = -omega x J omega + tau, J diagonal
    omega_dot = jnp.stack(
        [((J2 - J3) * wy * wz + u[1]) / J1, ((J3 - J1) * wz * wx + u[2]) / J2, ((J1 - J2) * wx * wy + u[3]) / J3]
    )
    sec = 1.0 / cth
    return v_dot, omega_dot, sph, cph, sth * sec, sec


def _W_times(w: jax.Array, sph: jax.Array, cph: jax.Array, tth: jax.Array, sec: jax.Array) -> jax.Array:
    """``W(eta) w`` of (2.4)/(6.24e) from precomputed sin/cos (w has shape (3, ...))."""
    t = sph * w[1] + cph * w[2]
    return jnp.stack([w[0] + tth * t, cph * w[1] - sph * w[2], sec * t])


def dynamics(s: jax.Array, u: jax.Array, params: QuadParams) -> jax.Array:
    """Continuous-time vector field of (6.23) with Euler-angle kinematics (2.4).

    Args:
      s: (12, ...) state ``[p, eta, v, omega]`` (see module docstring).
      u: (4, ...) input ``[thrust N, tau N m (3)]``.
      params: :class:`QuadParams`.

    Returns:
      ``s_dot`` with the shape of ``s``.
    """
    check_arg("quadrotor.dynamics", "s", s, 12, batch_last=True)
    check_arg("quadrotor.dynamics", "u", u, 4, batch_last=True)
    s = jnp.asarray(s)
    u = jnp.asarray(u, s.dtype)
    v_dot, omega_dot, sph, cph, tth, sec = _accels(s, u, params)
    eta_dot = _W_times(s[9:12], sph, cph, tth, sec)
    return jnp.concatenate([s[6:9], eta_dot, v_dot, omega_dot], axis=0)


def step(s: jax.Array, u: jax.Array, params: QuadParams, dt: ArrayLike = 1e-3, *, fast_trig: bool = False) -> jax.Array:
    """One step of the simulator's discretisation (6.24) (``v_dot``, ``omega_dot`` constant over dt).

    Args:
      s: (12, ...) state at t_k; u: (4, ...) input held on [t_k, t_k + dt); dt: step [s].
      fast_trig: use :func:`sincos_poly` (float32 throughput paths) instead of ``jnp.sin/cos``.

    Returns:
      (12, ...) state at t_k + dt.

    A concrete ``dt`` must be > 0 (``ValueError`` otherwise); a traced one is not checked.
    """
    check_arg("quadrotor.step", "s", s, 12, batch_last=True)
    check_arg("quadrotor.step", "u", u, 4, batch_last=True)
    check_positive("quadrotor.step", "dt", dt)  # trace-time only under jit (skips tracers)
    s = jnp.asarray(s)
    u = jnp.asarray(u, s.dtype)
    dt = jnp.asarray(dt, s.dtype)
    v_dot, omega_dot, sph, cph, tth, sec = _accels(s, u, params, fast_trig)
    w = s[9:12]
    # W(eta) (omega dt + omega_dot dt^2/2): one W product instead of two
    eta_inc = _W_times(w * dt + (0.5 * dt * dt) * omega_dot, sph, cph, tth, sec)
    p = s[0:3] + s[6:9] * dt + (0.5 * dt * dt) * v_dot
    return jnp.concatenate([p, s[3:6] + eta_inc, s[6:9] + v_dot * dt, w + omega_dot * dt], axis=0)


def rollout(s0: jax.Array, u: jax.Array, params: QuadParams, n_steps: int, dt: float = 1e-3) -> jax.Array:
    """Open-loop rollout of (6.24) with a constant input: ``(n_steps + 1, 12, ...)`` states (lax.scan).

    ``n_steps`` must be an int >= 0 and ``dt`` > 0 [s] (``ValueError``)."""
    n_steps = _static_int("n_steps", n_steps, 0, func="quadrotor.rollout")
    check_positive("quadrotor.rollout", "dt", dt)

    def body(s: jax.Array, _: Any) -> tuple[jax.Array, jax.Array]:
        sn = step(s, u, params, dt)
        return sn, sn

    _, xs = jax.lax.scan(body, s0, None, length=n_steps)
    return jnp.concatenate([jnp.asarray(s0)[None], xs], axis=0)


def _static_int(name: str, value: Any, lo: int, func: str = "quadrotor.rollout_state_major") -> int:
    """A static (Python/NumPy/concrete) integer argument of :func:`rollout` / :func:`rollout_state_major`,
    >= ``lo``."""
    try:
        iv = operator.index(value)
    except TypeError:
        iv = None
    if iv is None or isinstance(value, bool) or iv < lo:
        raise ValueError(f"{func}: {name} = {value!r} is invalid: {name} must be an int >= {lo}")
    return iv


def rollout_state_major(
    S: jax.Array,
    U: jax.Array,
    params: QuadParams,
    n_steps: int,
    dt: float = 1e-3,
    *,
    fuse: int = 10,
    fast_trig: bool | None = None,
) -> jax.Array:
    """Throughput path: advance a state-major batch ``S (12, B)`` by ``n_steps`` steps of (6.24).

    The input ``U (4, B)`` is held constant. ``fuse`` steps are unrolled per ``lax.scan`` iteration
    (one loop trip, one fused XLA kernel per iteration), so the loop overhead is paid
    ``n_steps / fuse`` times. ``fast_trig`` (default: True in float32, False otherwise) shares one
    polynomial range reduction between sin and cos (:func:`sincos_poly`). Returns the final state
    ``(12, B)`` only (no trajectory in memory).

    ``fuse`` must be an int >= 1 and ``n_steps`` an int >= 0, a multiple of ``fuse`` (``ValueError``).
    """
    S = jnp.asarray(S)
    if fast_trig is None:
        fast_trig = S.dtype == jnp.float32
    fuse = _static_int("fuse", fuse, 1)
    n_steps = _static_int("n_steps", n_steps, 0)
    check_positive("quadrotor.rollout_state_major", "dt", dt)
    if n_steps % fuse:
        raise ValueError(f"n_steps = {n_steps} is invalid: must be a multiple of fuse = {fuse}")

    def body(s: jax.Array, _: Any) -> tuple[jax.Array, None]:
        for _k in range(fuse):
            s = step(s, U, params, dt, fast_trig=fast_trig)
        return s, None

    S, _ = jax.lax.scan(body, S, None, length=n_steps // fuse)
    return S


def is_singular(s: jax.Array, tol: float = 1e-3) -> jax.Array:
    """True where ``|cos(theta)| < tol`` (W(eta) of (2.4) blows up) or the state is non-finite."""
    s = jnp.asarray(s)
    return (jnp.abs(jnp.cos(s[4])) < tol) | ~jnp.all(jnp.isfinite(s), axis=0)


def hover_input(params: QuadParams, dtype: DTypeLike | None = None) -> jax.Array:
    """The equilibrium input ``[m g, 0, 0, 0]`` (level hover, any position and yaw)."""
    dtype = dtype or jnp.result_type(float)
    return jnp.array([params.m * params.g, 0.0, 0.0, 0.0], dtype=dtype)
