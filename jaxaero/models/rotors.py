"""Rotor-level actuation of the 3DR Iris quadrotor: thrust, torque, RotorS drag, PX4 mixer (Section 2.3.3).

Body frame B is forward-right-down (NED navigation frame N), rotors numbered as in PX4's quad-x and
(2.28)/(2.29): 1 front-right, 2 back-left, 3 front-left, 4 back-right. With the arm lengths
``ell = [l1, l2, l3, l4]`` (3DR Iris: [0.22, 0.13, 0.2, 0.13] m) the hub positions in B are::

    r_1 = ( l2,  l1, 0)   r_2 = (-l4, -l3, 0)   r_3 = ( l2, -l1, 0)   r_4 = (-l4,  l3, 0)

which is exactly what the roll row ``[-l1, l3, l1, -l3]`` (= -r_y) and pitch row ``[l2, -l4, l2, -l4]``
(= r_x) of (2.28) say for a thrust ``-C_T Omega^2 b3`` acting at r_i.

Per rotor (2.26), in B (``b3 = e3``):

* thrust ``u_i = -C_T Omega_i^2 b3`` (2.26a),
* RotorS drag ``F_Di = -Omega_i C_D (I - b3 b3^T) v_Ai`` (2.26b),
* rolling moment ``M_Ri = -sigma_i Omega_i C_R (I - b3 b3^T) v_Ai`` (2.26c, sign: see below),
* rotor (reaction) torque ``tau_i = sigma_i C_M C_T Omega_i^2 b3`` (2.26d, sign: see below),

with the air velocity of the hub ``v_Ai = R^T (v_Q - v_W) + omega x r_i`` (2.27, frame-consistent form).

Inconsistencies found in the thesis text, and the forms used:

* Spin signs. (2.26d) prints ``tau_i = (-1)^i C_M u_i``, i.e. yaw signs ``[+1, -1, +1, -1]`` for rotors
  1..4, but (2.28) has the yaw row ``C_M [1, 1, -1, -1]`` and the PX4 mixer (2.29) the yaw column
  ``[0.9091, 1, -0.9091, -1]``; (2.28) and (2.29) agree with each other (``A K_P`` is diagonal, see
  :func:`px4_scaling`) and with PX4 quad-x (rotors 1, 2 spin counter-clockwise seen from above, whose
  reaction torque is a positive NED yaw). We use ``sigma = [+1, +1, -1, -1]``; ``(-1)^i`` would only be
  right for a numbering that alternates around the frame.
* (2.27) adds the body-frame ``omega x l_i`` inside ``R^T(...)``; we use ``R^T (v_Q - v_W) + omega x r_i``.
* (2.26c) prints ``+Omega C_R (I - b3 b3^T) v_A`` with no spin dependence. We use
  ``M_Ri = -sigma_i Omega_i C_R (I - b3 b3^T) v_Ai``, from the physics and the thesis' own SITL:

  - Physics (advancing-blade lift asymmetry). Take a rotor turning counter-clockwise seen from above
    (sigma = +1) and a hub moving forward through the air, ``v_A = +v b1``. The blade on the right
    (+b2) moves at ``omega_rotor x r = (-Omega b3) x (+b2) = +Omega b1``, i.e. it advances into the
    air, sees more dynamic pressure and lifts more; more lift on the right rolls the body left, a moment
    along ``-b1`` = along ``-v_A``. Likewise ``v_A = +v b2`` makes the rear blade (-b1) advance, lifting the
    tail (nose down), a moment along ``-b2``. So ``M_R = -C_R Omega v_A_perp`` for sigma = +1, and the moment flips
    with the spin: ``-sigma_i``. (The result is frame independent: the sign of sigma is defined physically,
    counter-clockwise from above, and ``v_A`` is a true vector, so ENU/FLU and NED/FRD give the same law.)
  - The thesis' SITL motor plugin (ANCL/SLS_PX4_SITL ``src/gazebo_motor_model.cpp``, as in PX4's
    sitl_gazebo) applies ``rolling_moment = -|omega| turning_direction C_R v_perp`` in the world frame with
    ``turning_direction = +1`` for ``ccw`` rotors (RotorS ``turning_direction::CCW = 1``), and the Iris
    SDF's rotors 0, 1 (our 1, 2) are ``ccw``: the same ``-sigma_i``. (The original ethz-asl RotorS omits
    ``turning_direction``, which gives every rotor the ``ccw`` sign.)

  Size: ``C_R Omega |v_A| = 1e-6 * 660 * 5 = 3.3e-3 N m`` per rotor in a 5 m/s wind; for the Iris
  (two rotors of each spin) the four cancel at equal speeds, so the net moment is ``C_R`` times the
  speed differences. The plant in :mod:`jaxaero.models.mjx.plant` uses these functions.
* RotorS applies the drag force at the rotor link, so it also has a moment ``r_i x F_Di`` about the CoM;
  included. Hub height (0.023 m on the Iris) is neglected as in (2.28).

PX4 chain (2.29)-(2.31): ``[u_tilde, tau_tilde] = [u_bar / S1, tau / S2..S4]``,
``Omega_tilde^2 = K_P [u_tilde, tau_tilde]`` clipped to [0, 1] (PX4 output range), ``Omega = C_Omega
Omega_tilde`` (2.30), then the motor limit ``[0, Omega_max]``. ``S = diag(C_T C_Omega^2 A K_P)``.
With the printed 4-digit K_P this gives S = [20, 1.83834, 1.83846, 0.95455]; the thesis prints
S3 = 1.8383 (it equals S2 only to 4 significant digits, ``4 * 0.13 * 0.7071 * 5 = 1.83846``).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero._pytree import check, check_nonnegative, check_positive, check_shape, pytree_dataclass

__all__ = [
    "RotorParams",
    "K_P",
    "arm_positions",
    "allocation_matrix",
    "allocation_inverse",
    "wrench_to_omega_sq",
    "rotor_thrust_torque",
    "rotor_air_velocity",
    "rotor_forces",
    "rotor_wrench",
    "px4_scaling",
    "px4_normalize",
    "px4_mix",
    "clip_rotor_speeds",
    "motor_step",
    "motor_derivative",
]

#: PX4 normalised mixer of the 3DR Iris (2.29): ``[Omega_tilde_i^2] = K_P [u_tilde, tau_tilde]``.
K_P = np.array(
    [
        [1.0, -0.4377, 0.7071, 0.9091],
        [1.0, 0.4377, -0.7071, 1.0],
        [1.0, 0.4377, 0.7071, -0.9091],
        [1.0, -0.4377, -0.7071, -1.0],
    ]
)


@pytree_dataclass
class RotorParams:
    """Rotor parameters of the 3DR Iris in PX4-SITL/RotorS (Section 2.3.3), SI units.

    Attributes:
      C_T: thrust constant [N s^2] (2.26a); thesis 5e-6.
      C_M: rotor torque constant [m] (2.26d): torque = C_M * thrust; thesis 0.05.
      C_D: RotorS rotor-drag constant [N s / m] (2.26b); thesis 0.000175 (the Iris SDF
        ``rotorDragCoefficient``).
      C_R: RotorS rolling-moment constant [N s] (2.26c); 1e-6 = RotorS default
        ``kDefaultRollingMomentCoefficient`` and the Iris SDF ``rollingMomentCoefficient``.
      ell: (4,) arm lengths ``[l1, l2, l3, l4]`` [m] of (2.28); Iris [0.22, 0.13, 0.2, 0.13].
      C_Omega: PX4-to-Gazebo rotor-speed scale [rad/s] (2.30); 1000.
      Omega_max: motor speed limit [rad/s]; 1100 = Iris SDF ``maxRotVelocity`` (the PX4 output clip at
        ``Omega_tilde = 1`` already limits commands to C_Omega = 1000).
      tau_m: first-order motor time constant [s]; 0 disables the lag (RotorS Iris: 0.0125 up, 0.025 down).
      spin: (4,) reaction-torque signs sigma (see the module docstring); [+1, +1, -1, -1].
    """

    C_T: jax.Array
    C_M: jax.Array
    C_D: jax.Array
    C_R: jax.Array
    ell: jax.Array
    C_Omega: jax.Array
    Omega_max: jax.Array
    tau_m: jax.Array
    spin: jax.Array

    def __post_init__(self) -> None:
        o = "RotorParams"
        check_positive(o, "C_T", self.C_T)
        check_positive(o, "C_M", self.C_M)
        check_nonnegative(o, "C_D", self.C_D)
        check_nonnegative(o, "C_R", self.C_R)
        check_shape(o, "ell", self.ell, (4,))
        check_positive(o, "ell", self.ell)
        check_positive(o, "C_Omega", self.C_Omega)
        check_positive(o, "Omega_max", self.Omega_max)
        check_nonnegative(o, "tau_m", self.tau_m)
        check_shape(o, "spin", self.spin, (4,))
        check(o, "spin", self.spin, lambda a: bool(np.all(np.abs(np.abs(a) - 1) < 1e-12)), "+1 or -1")

    @classmethod
    def iris(cls, **overrides: Any) -> "RotorParams":
        """3DR Iris of Section 2.3.3 (C_T = 5e-6, C_M = 0.05, C_D = 0.000175, C_R = 1e-6, C_Omega = 1000)."""
        kw = dict(
            C_T=5e-6,
            C_M=0.05,
            C_D=0.000175,
            C_R=1e-6,
            ell=[0.22, 0.13, 0.2, 0.13],
            C_Omega=1000.0,
            Omega_max=1100.0,
            tau_m=0.0,
            spin=[1.0, 1.0, -1.0, -1.0],
        )
        kw.update(overrides)
        return cls(**{k: jnp.asarray(v, dtype=jnp.result_type(float)) for k, v in kw.items()})


def arm_positions(params: RotorParams) -> jax.Array:
    """Rotor hub positions r_i (4, 3) in B [m] implied by (2.28) (see the module docstring)."""
    l1, l2, l3, l4 = params.ell[0], params.ell[1], params.ell[2], params.ell[3]
    z = jnp.zeros_like(l1)
    return jnp.stack(
        [jnp.stack([l2, l1, z]), jnp.stack([-l4, -l3, z]), jnp.stack([l2, -l1, z]), jnp.stack([-l4, l3, z])]
    )


def allocation_matrix(params: RotorParams) -> jax.Array:
    """The (4, 4) matrix of (2.28): ``[u_bar, tau] = A @ Omega^2`` (N, N m)."""
    l1, l2, l3, l4 = params.ell[0], params.ell[1], params.ell[2], params.ell[3]
    o = jnp.ones_like(l1)
    s = params.spin
    return params.C_T * jnp.stack(
        [jnp.stack([o, o, o, o]), jnp.stack([-l1, l3, l1, -l3]), jnp.stack([l2, -l4, l2, -l4]), params.C_M * s]
    )


def allocation_inverse(params: RotorParams) -> jax.Array:
    """``A^-1`` (4, 4): ``Omega^2 = A^-1 [u_bar, tau]``."""
    return jnp.linalg.inv(allocation_matrix(params))


def wrench_to_omega_sq(ubar: jax.Array, tau: jax.Array, params: RotorParams) -> jax.Array:
    """Squared rotor speeds (4,) [rad^2/s^2] producing thrust ubar [N] and torque tau (3,) [N m] by (2.28)."""
    return jnp.linalg.solve(allocation_matrix(params), jnp.concatenate([jnp.atleast_1d(ubar), tau]))


def rotor_thrust_torque(Omega: jax.Array, params: RotorParams) -> tuple[jax.Array, jax.Array]:
    """Per-rotor thrust (2.26a) and reaction torque (2.26d) in B: ``(u (4, 3) [N], tau (4, 3) [N m])``."""
    e3 = jnp.array([0.0, 0.0, 1.0], dtype=jnp.result_type(Omega, float))
    T = params.C_T * Omega**2
    return -T[:, None] * e3, (params.spin * params.C_M * T)[:, None] * e3


def rotor_air_velocity(
    R: jax.Array, v_Q: jax.Array, omega: jax.Array, v_wind: jax.Array, params: RotorParams
) -> jax.Array:
    """Air velocity of each rotor hub in B (2.27), frame-consistent: ``R^T (v_Q - v_W) + omega x r_i`` (4, 3)."""
    return (R.T @ (v_Q - v_wind))[None, :] + jnp.cross(omega[None, :], arm_positions(params))


def rotor_forces(Omega: jax.Array, v_A: jax.Array, params: RotorParams) -> dict:
    """Per-rotor terms of (2.26) in B given hub air velocities v_A (4, 3) [m/s].

    Returns a dict of (4, 3) arrays: ``thrust`` (2.26a), ``drag`` (2.26b), ``rolling`` (2.26c),
    ``torque`` (2.26d).
    """
    thrust, torque = rotor_thrust_torque(Omega, params)
    v_perp = v_A.at[:, 2].set(0.0)  # (I - b3 b3^T) v_A with b3 = e3 in B
    drag = -(params.C_D * Omega)[:, None] * v_perp
    rolling = -(params.spin * params.C_R * Omega)[:, None] * v_perp
    return dict(thrust=thrust, drag=drag, rolling=rolling, torque=torque)


def rotor_wrench(
    Omega: jax.Array, v_Q: jax.Array, omega: jax.Array, R: jax.Array, v_wind: jax.Array, params: RotorParams
) -> tuple[jax.Array, jax.Array]:
    """Total rotor force and torque on the body, in B, from the 4 rotor speeds (2.26)-(2.27).

    Args:
      Omega: (4,) rotor speeds [rad/s] (>= 0). v_Q: (3,) CoM velocity in N [m/s]. omega: (3,) body rate
      [rad/s]. R: (3, 3) body-to-N rotation. v_wind: (3,) wind velocity in N [m/s]. params: RotorParams.
    Returns:
      ``(force_body (3,) [N], torque_body (3,) [N m])`` about the CoM:
      ``F = sum(u_i + F_Di)``, ``tau = sum(r_i x (u_i + F_Di) + tau_i + M_Ri)``. At zero air speed,
      ``F = [0, 0, -u_bar]`` and ``tau`` is (2.28).
    """
    f = rotor_forces(Omega, rotor_air_velocity(R, v_Q, omega, v_wind, params), params)
    F_i = f["thrust"] + f["drag"]
    tau = jnp.cross(arm_positions(params), F_i) + f["torque"] + f["rolling"]
    return jnp.sum(F_i, axis=0), jnp.sum(tau, axis=0)


def px4_scaling(params: RotorParams) -> jax.Array:
    """Scaling S (4,) of (2.31): the diagonal of ``C_T C_Omega^2 A K_P`` (computed, not hard-coded).

    ``A K_P`` is diagonal for the Iris (off-diagonal terms vanish up to the 4-digit rounding of K_P), so
    dividing ``[u_bar, tau]`` by S makes the Gazebo wrench equal the requested one.
    """
    A = allocation_matrix(params)
    return jnp.diag(params.C_Omega**2 * A @ jnp.asarray(K_P, A.dtype))  # A = C_T [...] of (2.28)


def px4_normalize(ubar: jax.Array, tau: jax.Array, params: RotorParams) -> jax.Array:
    """QSF output -> PX4 normalised input ``[u_bar / S1, tau_1 / S2, tau_2 / S3, tau_3 / S4]`` (4,)."""
    return jnp.concatenate([jnp.atleast_1d(ubar), tau]) / px4_scaling(params)


def _safe_sqrt(a: jax.Array) -> jax.Array:
    pos = a > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, a, 1.0)), 0.0)


def clip_rotor_speeds(Omega: jax.Array, params: RotorParams) -> tuple[jax.Array, jax.Array]:
    """Clip rotor speeds to ``[0, Omega_max]``; returns ``(Omega (4,), saturated (4,) bool)``."""
    sat = (Omega < 0) | (Omega > params.Omega_max)
    return jnp.clip(Omega, 0.0, params.Omega_max), sat


def px4_mix(
    ubar: jax.Array, tau: jax.Array, params: RotorParams, return_saturated: bool = False
) -> tuple[jax.Array, jax.Array] | jax.Array:
    """The whole chain QSF output -> normalised -> PX4 mixer -> C_Omega scaling -> rotor speeds (4,) [rad/s].

    ``Omega_tilde^2 = clip(K_P px4_normalize(ubar, tau), 0, 1)``, ``Omega = min(C_Omega sqrt(.), Omega_max)``.
    With ``return_saturated=True`` (static) returns ``(Omega, saturated (4,) bool)``, True where the PX4
    output clip [0, 1] or the motor limit was active for that rotor.
    """
    w2 = jnp.asarray(K_P, jnp.result_type(ubar, float)) @ px4_normalize(ubar, tau, params)
    sat_px4 = (w2 < 0.0) | (w2 > 1.0)
    Omega, sat_motor = clip_rotor_speeds(params.C_Omega * _safe_sqrt(jnp.clip(w2, 0.0, 1.0)), params)
    if return_saturated:
        return Omega, sat_px4 | sat_motor
    return Omega


def motor_step(Omega: jax.Array, Omega_cmd: jax.Array, dt: float, params: RotorParams) -> jax.Array:
    """First-order motor lag over one step dt [s], exact for a held command (zero-order hold).

    ``Omega_next = Omega_cmd + exp(-dt / tau_m) (Omega - Omega_cmd)``; ``tau_m = 0`` returns ``Omega_cmd``.
    The result is clipped to ``[0, Omega_max]``; ``params`` supplies ``tau_m`` [s] and ``Omega_max`` [rad/s].
    """
    tau = params.tau_m
    pos = tau > 0
    a = jnp.where(pos, jnp.exp(-dt / jnp.where(pos, tau, 1.0)), 0.0)
    return jnp.clip(Omega_cmd + a * (Omega - Omega_cmd), 0.0, params.Omega_max)


def motor_derivative(Omega: jax.Array, Omega_cmd: jax.Array, params: RotorParams) -> jax.Array:
    """Continuous-time lag ``Omega_dot = (Omega_cmd - Omega) / tau_m`` (needs tau_m > 0), for ODE plants."""
    tau = params.tau_m
    pos = tau > 0
    return jnp.where(pos, (Omega_cmd - Omega) / jnp.where(pos, tau, 1.0), 0.0)
