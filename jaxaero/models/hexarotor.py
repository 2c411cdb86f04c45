"""Fully actuated tilted-rotor hexarotor with an end effector and plane contact (Sections 2.2, 5.4).

State (12,) -- named slices below, never magic indices elsewhere::

    x = [p_Q (3), eta (3), v_Q (3), omega (3)]
    p_Q   CoM position in the navigation frame N (NED) [m]
    eta   ZYX Euler angles [phi, theta, psi] [rad] (``jaxaero.models.rotations``)
    v_Q   CoM velocity in N [m/s]
    omega body angular velocity in B (forward-right-down) [rad/s]

Input: the body wrench ``w = [T_sum (3), tau_sum (3)]`` of (2.21)-(2.22), or rotor speeds
``Omega (6,)`` [rad/s] through the 6x6 allocation ``w = A6 @ Omega**2``.

Sign convention of T_sum (thesis (2.21), (2.23)). ``T_sum`` is the sum of the rotor thrust vectors
``C_T Omega_i^2 z_Pi`` expressed in B, where ``z_Pi`` is the spin axis of rotor i, which points *down*
(along +z_B) for an untilted rotor. The force the rotors apply to the body is ``-R T_sum`` (N frame),
which is why (2.23) reads ``m_Q v_Q_dot = m_Q g n3 - R T_sum - f_e``. Hover is ``T_sum = [0, 0, m g]``.

Thesis slips fixed here (derived from physics):

* (2.22) prints the thrust moment as ``p_i x R_Pi T_thrust_i``; since the rotor *force* on the body is
  ``-R_Pi T_thrust_i`` (see (2.23)), its moment is ``p_i x (-R_Pi T_thrust_i)``. We implement the
  physical form (the printed one flips the sign of every thrust moment and disagrees with a multibody
  simulation; a controller using the same A6 would not notice).
* (2.24) prints ``J omega = ...``; it is ``J omega_dot = -omega x J omega + tau_sum - tau_e``.
* (2.25)/(5.100) write ``p_E = p_Q + ^B R_E r_e`` with ``^B R_E = I`` and then use ``v_E = v_Q``, i.e.
  the end-effector offset does not rotate with the body. A rigid end effector has
  ``p_E = p_Q + R r_e``, ``v_E = v_Q + R (omega x r_e)``, and a contact force at p_E exerts the moment
  ``r_e x R^T f`` on the body. ``HexarotorParams.ee_model`` selects ``"rigid"`` (default, physics) or
  ``"thesis"`` (offset fixed in N, no contact moment; reproduces (5.105) exactly).

External force / torque (2.23)-(2.24): ``f_e`` (N frame) and ``tau_e`` (B frame) enter with a minus sign
("the load the environment takes"), exactly as printed.

Contact with the plane ``x + A1 y + A2 z + b = 0`` (5.99) in N coordinates of p_E: with the unnormalised
normal ``n = [1, A1, A2]`` the thesis writes ``F_e = f_e / m_Q = n lambda`` (5.97), (5.105), so the surface
pushes on the robot with ``-m_Q lambda n`` (N frame) and ``lambda >= 0`` means pushing. ``lambda`` has
the thesis's units of m/s^2 (acceleration along the unnormalised n). The free side is
``q1 = n . p_E + b < 0`` (5.102). See :func:`contact_dynamics` and :func:`force_sensor`.

Tarot 680 preset: Table 5.1 gives only m_Q, J and r_e; the rotor geometry and coefficients are our choice,
documented in :meth:`HexarotorParams.tarot680`.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxaero._pytree import (
    check,
    check_arg,
    check_nonnegative,
    check_positive,
    check_shape,
    pytree_dataclass,
    static_field,
)
from jaxaero.models import rotations as rot

__all__ = [
    "HexarotorParams",
    "Plane",
    "ForceReading",
    "P",
    "ETA",
    "V",
    "OMEGA",
    "N_STATE",
    "rotor_frames",
    "allocation_matrix",
    "rotor_speeds_to_wrench",
    "wrench_to_rotor_speeds",
    "allocate",
    "hover_wrench",
    "hover_rotor_speeds",
    "dynamics",
    "rotor_dynamics",
    "end_effector",
    "end_effector_acceleration",
    "contact_dynamics",
    "force_sensor",
    "is_singular",
    "make_state",
]

# named slices of the state
P = slice(0, 3)
ETA = slice(3, 6)
V = slice(6, 9)
OMEGA = slice(9, 12)
N_STATE = 12

_EE_MODELS = ("rigid", "thesis")


@pytree_dataclass
class HexarotorParams:
    """Parameters of the tilted hexarotor (2.18)-(2.25), SI units.

    Attributes:
      m: mass m_Q [kg].
      J: (3, 3) inertia about the CoM in B [kg m^2] (symmetric positive definite).
      g: gravity [m/s^2].
      r_e: (3,) end-effector position [x_e, y_e, z_e] in B [m] (2.25).
      lam: (6,) arm azimuths lambda_i about z_B [rad] (2.19).
      alpha: (6,) rotor tilt about the arm axis x_Pi [rad] (2.20).
      beta: (6,) rotor tilt about y_Pi [rad] (2.20).
      L_x: (6,) arm lengths L_xi [m] (2.19).
      C_T: thrust coefficient [N s^2] (2.18): thrust = C_T Omega^2.
      C_D: drag-torque coefficient [N m s^2] (2.18): reaction torque = C_D Omega^2 about z_Pi.
      spin: (6,) reaction-torque signs (+1/-1); (2.18) uses ``(-1)^i``.
      Omega_max: rotor-speed limit [rad/s]; rotor speeds are clipped to [0, Omega_max].
      ee_model: ``"rigid"`` (p_E = p_Q + R r_e, contact moment included) or ``"thesis"``
        (p_E = p_Q + r_e, v_E = v_Q, no contact moment: (5.100)-(5.105) verbatim). Static.
    """

    m: jax.Array
    J: jax.Array
    g: jax.Array
    r_e: jax.Array
    lam: jax.Array
    alpha: jax.Array
    beta: jax.Array
    L_x: jax.Array
    C_T: jax.Array
    C_D: jax.Array
    spin: jax.Array
    Omega_max: jax.Array
    ee_model: str = static_field("rigid")

    def __post_init__(self) -> None:
        o = "HexarotorParams"
        check_positive(o, "m", self.m)
        check_shape(o, "J", self.J, (3, 3))
        check(
            o,
            "J",
            self.J,
            lambda a: bool(np.allclose(a, np.swapaxes(a, -1, -2)) and np.all(np.linalg.eigvalsh(a) > 0)),
            "symmetric positive definite",
        )
        check_positive(o, "g", self.g)
        check_shape(o, "r_e", self.r_e, (3,))
        for name in ("lam", "alpha", "beta", "L_x", "spin"):
            check_shape(o, name, getattr(self, name), (6,))
        check(o, "lam", self.lam, lambda a: True, "finite")
        check(o, "alpha", self.alpha, lambda a: bool(np.all(np.abs(a) < np.pi / 2)), "in (-pi/2, pi/2)")
        check(o, "beta", self.beta, lambda a: bool(np.all(np.abs(a) < np.pi / 2)), "in (-pi/2, pi/2)")
        check_positive(o, "L_x", self.L_x)
        check_positive(o, "C_T", self.C_T)
        check_nonnegative(o, "C_D", self.C_D)
        check(o, "spin", self.spin, lambda a: bool(np.all(np.abs(np.abs(a) - 1) < 1e-12)), "+1 or -1")
        check_positive(o, "Omega_max", self.Omega_max)
        if self.ee_model not in _EE_MODELS:
            raise ValueError(f"HexarotorParams.ee_model = {self.ee_model!r} is invalid: must be one of {_EE_MODELS}")

    @classmethod
    def tarot680(
        cls, alpha0: float = math.radians(30.0), ee_model: str = "rigid", **overrides: Any
    ) -> "HexarotorParams":
        """Tarot 680 UAM: Table 5.1 (m_Q, J, r_e) plus a documented fully actuated rotor layout.

        Table 5.1: m_Q = 2.5 kg, J = diag(0.05, 0.05, 0.08) kg m^2, r_e = [0.6, 0, 0] m, g = 9.81.
        Not in the thesis (our choices):

        * ``L_x = 0.34 m`` (the 680 mm motor-to-motor diameter of the Tarot 680 frame).
        * ``lambda_i = 30 deg + (i - 1) 60 deg`` ("X" layout: no arm under the end effector on x_B).
        * ``alpha_i = (-1)^(i+1) alpha0`` (alternating tilt about the arm, the standard fully actuated
          hexarotor of Rajappa et al., ICRA 2015), ``alpha0 = 30 deg`` by default, ``beta_i = 0``.
          With alternating tilt the tangential thrust components produce lateral force and a yaw moment
          (lever L_x sin(alpha0)), so A6 has full rank for any alpha0 != 0; 30 deg keeps the Table 5.2
          free-motion manoeuvre (Fig. 5.10-5.11) inside the rotor-speed limits (hover uses
          cos(30 deg) = 87 % of the thrust).
        * ``spin_i = (-1)^i`` as in (2.18). With this phase between tilt and spin the reaction torque
          opposes the tilt-induced yaw moment of each rotor (yaw lever 0.156 m instead of 0.17 m per N
          of thrust); passing ``alpha=-alpha`` gives the additive phase (0.184 m). Either is realisable.
        * ``C_T = 1.5e-5 N s^2``, ``C_D = 0.016 C_T`` (RotorS default moment constant 0.016 m):
          a 15-inch propeller, hover at ~560 rad/s with alpha0 = 30 deg.
        * ``Omega_max = 1000 rad/s`` (15 N per rotor, thrust-to-weight 3.7).
        """
        i = np.arange(1, 7)
        kw: dict[str, Any] = dict(
            m=2.5,
            J=np.diag([0.05, 0.05, 0.08]),
            g=9.81,
            r_e=np.array([0.6, 0.0, 0.0]),
            lam=np.radians(30.0 + 60.0 * (i - 1)),
            alpha=alpha0 * (-1.0) ** (i + 1),
            beta=np.zeros(6),
            L_x=np.full(6, 0.34),
            C_T=1.5e-5,
            C_D=0.016 * 1.5e-5,
            spin=(-1.0) ** i,
            Omega_max=1000.0,
            ee_model=ee_model,
        )
        kw.update(overrides)
        kw = {k: (v if k == "ee_model" else jnp.asarray(v, dtype=jnp.result_type(float))) for k, v in kw.items()}
        return cls(**kw)


@pytree_dataclass
class Plane:
    """The contact plane ``x + A1 y + A2 z + b = 0`` of (5.99) in N (NED) coordinates of p_E.

    Attributes: ``A1``, ``A2`` [-], ``b`` [m]. The unnormalised normal is ``n = [1, A1, A2]``; the free side
    is ``n . p + b < 0``.
    """

    A1: jax.Array
    A2: jax.Array
    b: jax.Array

    def __post_init__(self) -> None:
        for name in ("A1", "A2", "b"):
            check("Plane", name, getattr(self, name), lambda a: True, "finite")

    @property
    def normal(self) -> jax.Array:
        """Unnormalised normal ``n = [1, A1, A2]`` (3,)."""
        A1 = jnp.asarray(self.A1)
        return jnp.stack([jnp.ones_like(A1), A1, jnp.asarray(self.A2, A1.dtype)])

    @classmethod
    def thesis_5_126(cls) -> "Plane":
        """The plane (5.126): ``p_E1 + p_E2 + 3 p_E3 = 0`` (A1 = 1, A2 = 3, b = 0)."""
        return cls(A1=jnp.asarray(1.0), A2=jnp.asarray(3.0), b=jnp.asarray(0.0))


class ForceReading(NamedTuple):
    """Force-sensor readings at the end effector (force the surface applies to the robot).

    f_world: (3,) 3-DoF reading in N (NED) coordinates [N] (``-m_Q lambda n``).
    f_body: (3,) the same force in B coordinates [N] (what a body-mounted 3-DoF sensor reads).
    f_normal: () 1-DoF reading: magnitude along the unit normal, ``m_Q lambda |n|`` [N], >= 0.
    lam: () the thesis multiplier lambda of (5.105) [m/s^2].
    """

    f_world: jax.Array
    f_body: jax.Array
    f_normal: jax.Array
    lam: jax.Array


# ----------------------------------------------------------------------------------------------
# geometry and allocation (2.18)-(2.22)


def rotor_frames(params: HexarotorParams) -> tuple[jax.Array, jax.Array]:
    """Rotor frames: ``R_Pi^B = R_z(lambda_i) R_x(alpha_i) R_y(beta_i)`` (2.20), ``p_i = R_z(lambda_i) [L_xi, 0, 0]`` (2.19).

    Returns ``(R_P (6, 3, 3), p (6, 3) [m])``.
    """
    R_P = jax.vmap(lambda l, a, b: rot.rot_z(l) @ rot.rot_x(a) @ rot.rot_y(b))(params.lam, params.alpha, params.beta)
    z = jnp.zeros_like(params.L_x)
    p = jax.vmap(lambda l, Lx, zz: rot.rot_z(l) @ jnp.stack([Lx, zz, zz]))(params.lam, params.L_x, z)
    return R_P, p


def allocation_matrix(params: HexarotorParams) -> jax.Array:
    """The 6x6 allocation ``[T_sum; tau_sum] = A6 @ Omega**2`` of (2.21)-(2.22).

    Column i: ``[C_T z_i ; -C_T p_i x z_i + C_D spin_i z_i]`` with ``z_i = R_Pi^B e3`` (the physical
    thrust moment, see the module docstring for the sign of (2.22)).
    """
    R_P, p = rotor_frames(params)
    z = R_P[:, :, 2]  # (6, 3) spin axes in B
    top = params.C_T * z
    bottom = -params.C_T * jnp.cross(p, z) + params.C_D * params.spin[:, None] * z
    return jnp.concatenate([top, bottom], axis=1).T


def rotor_speeds_to_wrench(Omega: jax.Array, params: HexarotorParams) -> jax.Array:
    """Body wrench ``[T_sum (3) N, tau_sum (3) N m] = A6 Omega^2`` from rotor speeds Omega (6,) [rad/s]."""
    return allocation_matrix(params) @ (Omega * Omega)


def _safe_sqrt(a: jax.Array) -> jax.Array:
    pos = a > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, a, 1.0)), 0.0)


def _feasible_scale(a: jax.Array, d: jax.Array, w2max: jax.Array) -> jax.Array:
    """Largest s in [0, 1] with ``0 <= a + s d <= w2max`` elementwise, assuming ``a`` is feasible."""
    tiny = jnp.finfo(jnp.result_type(a)).tiny
    pos, neg = d > tiny, d < -tiny
    d_safe = jnp.where(pos | neg, d, 1.0)
    hi = jnp.where(pos, (w2max - a) / d_safe, jnp.where(neg, -a / d_safe, jnp.inf))
    return jnp.clip(jnp.min(hi), 0.0, 1.0)


def allocate(wrench: jax.Array, params: HexarotorParams, mode: str = "clip") -> tuple[jax.Array, jax.Array, jax.Array]:
    """Rotor speeds for a body wrench under the limits ``0 <= Omega <= Omega_max``, with diagnostics.

    Modes (what happens when the commanded wrench is infeasible):

    ``"clip"``
        ``Omega^2 = clip(A6^-1 w, 0, Omega_max^2)`` rotor by rotor. Exact when feasible; when not, the
        realised wrench ``A6 Omega^2`` differs from ``w`` in every component (moments appear).
    ``"prioritized"``
        Keep the body-z thrust ``T_3`` first, then the moment ``tau``, then the body x-y thrust
        ``T_1, T_2``: ``w = [0, 0, T_3, 0] + s_tau [0, 0, 0, tau] + s_xy [T_1, T_2, 0, 0]`` with the largest
        ``s_tau`` and then ``s_xy`` in [0, 1] that keep every rotor feasible (closed form: A6 is
        invertible, so each rotor gives one linear bound per scale). The realised wrench keeps its
        direction within each group (the x-y thrust is shortened, not rotated), so an SE(3) controller
        keeps its attitude and converges with a reduced lateral authority. A final clip handles a
        vertical thrust that is infeasible on its own.

    Args:
      wrench: (6,) ``[T_sum, tau_sum]`` in B [N, N m]. mode: ``"clip"`` or ``"prioritized"`` (static).
    Returns:
      ``(Omega (6,) [rad/s], saturated (6,) bool, scales (2,) = [s_tau, s_xy])``. ``saturated[i]`` is
      True where rotor i's raw command ``(A6^-1 w)_i`` lies outside ``[0, Omega_max^2]`` (so some
      scaling or clipping was needed) or is not finite (A6 singular, e.g. an untilted ``alpha = 0``
      layout: the rotor speeds returned then do not realise ``w``); ``scales`` are 1 for "clip".
    """
    # explicit inverse (once per params, shared by a vmapped batch) instead of per-env solves
    A6inv = jnp.linalg.inv(allocation_matrix(params))
    w2max = params.Omega_max**2
    raw = A6inv @ wrench
    saturated = ~((raw >= 0) & (raw <= w2max))  # NaN (singular A6) counts as not realisable
    one = jnp.ones((), raw.dtype)
    if mode == "clip":
        w2 = raw
        scales = jnp.stack([one, one])
    elif mode == "prioritized":
        z3 = jnp.zeros(3, wrench.dtype)
        base = A6inv @ jnp.concatenate([wrench[:3] * jnp.array([0.0, 0.0, 1.0], wrench.dtype), z3])
        d_tau = A6inv @ jnp.concatenate([z3, wrench[3:]])
        d_xy = A6inv @ jnp.concatenate([wrench[:3] * jnp.array([1.0, 1.0, 0.0], wrench.dtype), z3])
        base_ok = jnp.all((base >= 0) & (base <= w2max))
        s_tau = jnp.where(base_ok, _feasible_scale(base, d_tau, w2max), 0.0)
        a = base + s_tau * d_tau
        s_xy = jnp.where(base_ok, _feasible_scale(a, d_xy, w2max), 0.0)
        w2 = a + s_xy * d_xy
        scales = jnp.stack([s_tau, s_xy])
    else:
        raise ValueError(f"mode = {mode!r} is invalid: must be 'clip' or 'prioritized'")
    return _safe_sqrt(jnp.clip(w2, 0.0, w2max)), saturated, scales


def wrench_to_rotor_speeds(
    wrench: jax.Array, params: HexarotorParams, mode: str = "clip"
) -> tuple[jax.Array, jax.Array]:
    """Rotor speeds realising a body wrench: ``Omega = sqrt(A6^-1 w)`` within ``[0, Omega_max]``.

    Thin wrapper of :func:`allocate` (see there for the saturation policies ``"clip"`` (default) and
    ``"prioritized"``); call :func:`rotor_speeds_to_wrench` on the result for the realised wrench.

    Args:
      wrench: (6,) ``[T_sum, tau_sum]`` in B [N, N m].
    Returns:
      ``(Omega (6,) [rad/s], saturated (6,) bool)``.
    """
    Omega, saturated, _ = allocate(wrench, params, mode)
    return Omega, saturated


def hover_wrench(params: HexarotorParams, eta: jax.Array | None = None) -> jax.Array:
    """Wrench that balances gravity at attitude eta (default level): ``T_sum = R^T m g n3``, tau = 0."""
    eta = jnp.zeros(3, dtype=jnp.asarray(params.m).dtype) if eta is None else eta
    R = rot.euler_to_R(eta)
    return jnp.concatenate([R.T @ (params.m * params.g * rot.E3.astype(R.dtype)), jnp.zeros(3, R.dtype)])


def hover_rotor_speeds(params: HexarotorParams) -> jax.Array:
    """Rotor speeds (6,) [rad/s] of level hover (unsaturated for the presets)."""
    return wrench_to_rotor_speeds(hover_wrench(params), params)[0]


def make_state(
    p: ArrayLike | Sequence[float] = (0.0, 0.0, 0.0),
    eta: ArrayLike | Sequence[float] = (0.0, 0.0, 0.0),
    v: ArrayLike | Sequence[float] = (0.0, 0.0, 0.0),
    omega: ArrayLike | Sequence[float] = (0.0, 0.0, 0.0),
) -> jax.Array:
    """Assemble a state (12,) from its named parts."""
    return jnp.concatenate([jnp.asarray(a, dtype=jnp.result_type(float)) for a in (p, eta, v, omega)])


# ----------------------------------------------------------------------------------------------
# rigid body (2.23)-(2.24)


def is_singular(x: jax.Array, tol: float = 1e-6) -> jax.Array:
    """True where the ZYX Euler kinematics (2.4) is singular (``|cos theta| < tol``) or the state is
    non-finite (as :func:`jaxaero.models.quadrotor.is_singular`: a diverged state is flagged, not hidden
    by ``NaN < tol`` being False)."""
    x = jnp.asarray(x)
    return (jnp.abs(jnp.cos(x[ETA][1])) < tol) | ~jnp.all(jnp.isfinite(x), axis=0)


def _euler_rate(eta: jax.Array, omega: jax.Array, tol: float = 1e-6) -> jax.Array:
    # W(eta) with cos(theta) kept away from 0 so gradients and values stay finite; is_singular flags it.
    ct = jnp.cos(eta[1])
    ct_safe = jnp.where(jnp.abs(ct) < tol, jnp.where(ct >= 0, tol, -tol), ct)
    sp, cp, st = jnp.sin(eta[0]), jnp.cos(eta[0]), jnp.sin(eta[1])
    p, q, r = omega[0], omega[1], omega[2]
    return jnp.stack([p + (sp * q + cp * r) * st / ct_safe, cp * q - sp * r, (sp * q + cp * r) / ct_safe])


def _accelerations(
    x: jax.Array, wrench: jax.Array, params: HexarotorParams, f_e: jax.Array, tau_e: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array]:
    eta, _v, w = x[ETA], x[V], x[OMEGA]
    R = rot.euler_to_R(eta)
    T, tau = wrench[:3], wrench[3:]
    n3 = rot.E3.astype(x.dtype)
    v_dot = params.g * n3 - (R @ T + f_e) / params.m
    Jw = params.J @ w
    # J^-1 by an explicit inverse: with J shared across a vmapped batch it is computed once, whereas
    # a batched solve would factor J once per env, much slower on a CPU
    w_dot = jnp.linalg.inv(params.J) @ (-jnp.cross(w, Jw) + tau - tau_e)
    return R, v_dot, w_dot


def _zeros3(x: jax.Array) -> jax.Array:
    return jnp.zeros(3, dtype=x.dtype)


def dynamics(
    x: jax.Array,
    wrench_body: jax.Array,
    params: HexarotorParams,
    f_e: jax.Array | None = None,
    tau_e: jax.Array | None = None,
) -> jax.Array:
    """State derivative of the free hexarotor (2.23)-(2.24) (with the dot of (2.24) restored).

    ``p_dot = v``, ``eta_dot = W(eta) omega`` (2.4), ``m v_dot = m g n3 - R T_sum - f_e``,
    ``J omega_dot = -omega x J omega + tau_sum - tau_e``.

    Args:
      x: (12,) state ``[p_Q, eta, v_Q, omega]``.
      wrench_body: (6,) ``[T_sum (N), tau_sum (N m)]`` in B (thesis sign: hover T_sum = [0, 0, m g]).
      params: :class:`HexarotorParams`.
      f_e: (3,) external force in N [N] (default 0), entering with a minus sign as in (2.23).
      tau_e: (3,) external torque in B [N m] (default 0), minus sign as in (2.24).
    Returns:
      xdot (12,). At ``|cos theta| -> 0`` W is evaluated with cos(theta) clamped to 1e-6 (finite);
      use :func:`is_singular` to flag such states.
    """
    for name, v, n in (("x", x, 12), ("wrench_body", wrench_body, 6), ("f_e", f_e, 3), ("tau_e", tau_e, 3)):
        check_arg("hexarotor.dynamics", name, v, n)
    f_e = _zeros3(x) if f_e is None else f_e
    tau_e = _zeros3(x) if tau_e is None else tau_e
    _, v_dot, w_dot = _accelerations(x, wrench_body, params, f_e, tau_e)
    return jnp.concatenate([x[V], _euler_rate(x[ETA], x[OMEGA]), v_dot, w_dot])


def rotor_dynamics(
    x: jax.Array,
    Omega: jax.Array,
    params: HexarotorParams,
    f_e: jax.Array | None = None,
    tau_e: jax.Array | None = None,
) -> jax.Array:
    """:func:`dynamics` driven by rotor speeds Omega (6,) [rad/s], clipped to [0, Omega_max]."""
    check_arg("hexarotor.rotor_dynamics", "Omega", Omega, 6)
    Om = jnp.clip(Omega, 0.0, params.Omega_max)
    return dynamics(x, rotor_speeds_to_wrench(Om, params), params, f_e, tau_e)


# ----------------------------------------------------------------------------------------------
# end effector (2.25) and contact (5.99)-(5.108)


def end_effector(x: jax.Array, params: HexarotorParams) -> tuple[jax.Array, jax.Array]:
    """End-effector position and velocity in N: ``(p_E (3,) [m], v_E (3,) [m/s])``.

    ``"rigid"``: ``p_E = p_Q + R r_e``, ``v_E = v_Q + R (omega x r_e)`` (2.25 with the body rotation);
    ``"thesis"``: ``p_E = p_Q + r_e``, ``v_E = v_Q`` (5.100).
    """
    r_e = params.r_e
    if params.ee_model == "thesis":
        return x[P] + r_e, x[V]
    R = rot.euler_to_R(x[ETA])
    return x[P] + R @ r_e, x[V] + R @ jnp.cross(x[OMEGA], r_e)


def end_effector_acceleration(x: jax.Array, xdot: jax.Array, params: HexarotorParams) -> jax.Array:
    """End-effector acceleration (3,) in N given the state derivative ``xdot``.

    ``"rigid"``: ``a_E = v_Q_dot + R (omega_dot x r_e + omega x (omega x r_e))``; ``"thesis"``: ``v_Q_dot``.
    """
    if params.ee_model == "thesis":
        return xdot[V]
    R = rot.euler_to_R(x[ETA])
    w = x[OMEGA]
    r_e = params.r_e
    return xdot[V] + R @ (jnp.cross(xdot[OMEGA], r_e) + jnp.cross(w, jnp.cross(w, r_e)))


def _constraint(x: jax.Array, params: HexarotorParams, plane: Plane) -> tuple[jax.Array, jax.Array, jax.Array]:
    n = plane.normal.astype(x.dtype)
    pE, vE = end_effector(x, params)
    return n, n @ pE + plane.b, n @ vE


def contact_dynamics(
    x: jax.Array,
    wrench: jax.Array,
    params: HexarotorParams,
    plane: Plane,
    f_e: jax.Array | None = None,
    tau_e: jax.Array | None = None,
    *,
    kp: float = 400.0,
    kd: float = 40.0,
    tol: float = 1e-4,
    v_sep: float = 5e-3,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Dynamics with a unilateral contact between the end effector and the plane (5.99)-(5.108).

    The surface applies ``-m_Q lambda n`` (N frame) at p_E, i.e. (in the notation of (2.23)-(2.24))
    ``f_c = m_Q lambda n`` and, for the rigid end effector, ``tau_c = r_e x R^T f_c``. With the contact
    the constraint acceleration is affine in lambda, ``q1_ddot = c0 - c1 lambda`` where

    * ``c0 = n . a_E`` of the free motion (no contact force), and
    * ``c1 = |n|^2 + m_Q (r_e x R^T n)^T J^-1 (r_e x R^T n)`` (``c1 = |n|^2`` for ``"thesis"``),

    and lambda is chosen so that ``q1_ddot = -kd q1_dot - kp q1`` (Baumgarte stabilisation of the
    position-level constraint ``q1 = n . p_E + b = 0``; on the plane at rest it is exactly
    ``q1_ddot = 0``). For ``ee_model="thesis"`` and ``q1 = q1_dot = 0`` this is (5.105):
    ``lambda = -(F1 + A1 F2 + A2 F3) / (1 + A1^2 + A2^2)``.

    Contact is active when ``q1 >= -tol`` (on or pressed into the plane), ``q1_dot >= -v_sep``
    (not separating) and ``lambda >= 0`` (the surface pushes); otherwise free flight (lambda = 0),
    which also covers lift-off when the computed lambda would be negative (a surface cannot pull).
    Impacts are not modelled as velocity jumps: arriving with a normal velocity, the Baumgarte terms
    absorb it within ~ 2 / kd seconds (an inelastic, slightly compliant contact). Use ``dt <~ 1 / kd``.

    Args:
      x: (12,) state. wrench: (6,) body wrench ``[T_sum, tau_sum]``. params, plane: as named.
      f_e, tau_e: additional external force (N) / torque (B), default 0.
      kp [1/s^2], kd [1/s]: Baumgarte gains. tol [m], v_sep [m/s]: contact thresholds; they must
        exceed the constraint drift of the integrator's intermediate stages (RK4 stages leave the
        manifold by ~dt^2 * acceleration), else contact chatters inside a step.
    Returns:
      ``(xdot (12,), lam () [m/s^2], in_contact () bool)``.
    """
    f_e = _zeros3(x) if f_e is None else f_e
    tau_e = _zeros3(x) if tau_e is None else tau_e
    xdot_free = dynamics(x, wrench, params, f_e, tau_e)
    n, q1, qd1 = _constraint(x, params, plane)
    c0 = n @ end_effector_acceleration(x, xdot_free, params)
    if params.ee_model == "thesis":
        tau_unit = jnp.zeros(3, dtype=x.dtype)
    else:
        R = rot.euler_to_R(x[ETA])
        tau_unit = jnp.cross(params.r_e, R.T @ (params.m * n))  # tau_c per unit lambda
    # contact generalised force per unit lambda: f_c = m n, tau_c = tau_unit (both enter with a minus)
    dv = -n  # v_dot change per unit lambda
    dw = -jnp.linalg.inv(params.J) @ tau_unit  # omega_dot change per unit lambda
    dx = jnp.concatenate([jnp.zeros(6, x.dtype), dv, dw])
    c1 = -(n @ end_effector_acceleration(x, dx, params) - n @ end_effector_acceleration(x, jnp.zeros_like(dx), params))
    lam_c = (c0 + kd * qd1 + kp * q1) / c1
    in_contact = (q1 >= -tol) & (qd1 >= -v_sep) & (lam_c >= 0)
    lam = jnp.where(in_contact, lam_c, 0.0)
    xdot = xdot_free + lam * dx
    return xdot, lam, in_contact


def force_sensor(x: jax.Array, lam: jax.Array, params: HexarotorParams, plane: Plane) -> ForceReading:
    """3-DoF and 1-DoF force-sensor readings at the end effector for a contact multiplier ``lam``.

    The sensor reads the force the surface applies to the robot, ``f = -m_Q lam n``, in N (``f_world``)
    and in B (``f_body = R^T f``, a body-mounted 3-DoF sensor with ``^B R_E = I``); the 1-DoF sensor reads
    its magnitude along the unit normal, ``f_normal = m_Q lam |n|`` [N] (>= 0 while pushing).
    """
    n = plane.normal.astype(x.dtype)
    f_world = -params.m * lam * n
    R = rot.euler_to_R(x[ETA])
    return ForceReading(f_world=f_world, f_body=R.T @ f_world, f_normal=params.m * lam * jnp.linalg.norm(n), lam=lam)
