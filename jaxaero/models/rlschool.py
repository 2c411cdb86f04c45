"""A voltage-driven quadrotor with DC motors, rotor inflow and drag (the simulator of the Chapter 6 training code).

The Chapter 6 policies were trained on PaddlePaddle RLSchool's quadrotor simulator, whose rigid body is
(6.23) and whose inputs are four motor *voltages*. This module is a pure-JAX form of that plant,
written from its published equations and constants; one call of :func:`substep` is one integration
step of ``h = precision = 1 ms``.

Frames: world frame ``W`` with z *up* (gravity ``-g e3``); body frame ``B`` with z along the thrust.
``R`` maps body to world coordinates. It is integrated as a general 3x3 matrix (never re-orthonormalised,
as in the simulator), so the world-to-body map is ``R^{-1}``, not ``R^T``.

State (:class:`RLSchoolState`): position ``p`` and velocity ``v`` in W [m, m/s], ``R`` (3, 3), body rate
``omega`` [rad/s], rotor speeds ``w_r`` (4,) [rad/s], and two outputs of the last step: the electrical
power ``power`` [W] and the propeller torque ``tau_prop`` (3,) [N m] (thrust moments and motor reaction).

One step with voltages ``U (4,)`` clipped to ``[U_min, U_max]`` (rotor i at ``r_i`` in B)::

    motor torque      M_i = (k_phi / R_a) (U_i - k_phi w_i)                  (back-EMF, armature resistance)
    power             P = sum_i |M_i U_i / k_phi|                            (current times voltage)
    rotor speed       w_i+ = w_i + h (M_i - M_m) / J_m                       (rotor inertia, friction torque)
    inflow            v1_i = e3 . (R^{-1} v + |r_i| (omega x r_i))
    thrust            T_i = c0 w_i+^2 + c1 w_i+ v1_i + c2 sign(v1_i) v1_i^2
    force (B)         F = sum_i T_i e3 + m R^{-1} (-g e3) - |v| D_f R^{-1} v
    torque (B)        tau = sum_i r_i x T_i e3 + [0, 0, -M_1 + M_2 - M_3 + M_4]
                            - |omega| D_m omega - (m R^{-1}(-g e3)) x r_cg
    translation       p+ = p + h v + h^2/2 R F/m,   v+ = v + h R F / m
    rotation          R+ = R + h R S(omega + h/2 J^{-1} tau),   omega+ = omega + h J^{-1} tau

(no gyroscopic ``omega x J omega`` term, and the ``|r_i|`` factor on the rate-induced inflow, both as in the
simulator). The simulator's failure bounds (:func:`failed`): ``|p| > range``, ``|v| > v_fail``,
``|omega| > omega_fail``.

Shapes: one vehicle per call; ``jax.vmap`` for batches. Units SI throughout.
"""

from __future__ import annotations

import json
import os
from typing import Any, Mapping

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import DTypeLike

from jaxaero._pytree import check, check_positive, check_shape, pytree_dataclass

__all__ = [
    "RLSchoolParams",
    "RLSchoolState",
    "substep",
    "advance",
    "failed",
    "at_rest",
    "observation",
    "euler_pitch_roll_yaw",
    "hover_voltage",
    "voltage_from_action",
    "N_OBS",
    "CONFIG",
]

# the simulator's published configuration (precision, mass, inertia, drag, motor and thrust constants,
# rotor positions, failure bounds, voltage range); RLSchoolParams.from_config reads this layout
CONFIG: dict = {
    "precision": 0.001,
    "quality": 0.5,
    "inertia": {"xx": 0.0135, "xy": 0.0, "xz": 0.0, "yy": 0.0135, "yz": 0.0, "zz": 0.024},
    "drag": {"m_xx": 0.074, "m_yy": 0.074, "m_zz": 0.0506, "f_xx": 0.12, "f_yy": 0.12, "f_zz": 0.10},
    "gravity_center": {"x": 0.0, "y": 0.0, "z": 0.0},
    "thrust": {"CT": [1.538e-5, -2.5e-4, 0.0], "Mm": 0.010, "Jm": 2.573e-4, "RA": 0.2010, "phi": 0.017242179827506},
    "propeller": [
        {"x": 0.18, "y": 0.18, "z": 0.0},
        {"x": -0.18, "y": 0.18, "z": 0.0},
        {"x": -0.18, "y": -0.18, "z": 0.0},
        {"x": 0.18, "y": -0.18, "z": 0.0},
    ],
    "fail": {"velocity": 100.0, "w": 1000.0, "range": 1000.0},
    "electric": {"min_voltage": 0.10, "max_voltage": 15.0},
}
N_OBS = 16


@pytree_dataclass
class RLSchoolParams:
    """Constants of the voltage-driven quadrotor (pytree; leaves may be batched for vmap).

    Attributes:
      m: mass [kg] (> 0); g: gravity [m/s^2] (> 0; the simulator uses 9.80).
      J: (3, 3) inertia in B [kg m^2], symmetric positive definite.
      drag_force: (3,) diagonal of D_f [N s^2/m^2] (>= 0); drag_moment: (3,) diagonal of D_m [N m s^2] (>= 0).
      ct: (3,) thrust coefficients ``c0`` [N s^2], ``c1`` [N s^2/m], ``c2`` [N s^2/m^2].
      k_phi: motor constant [V s/rad = N m/A] (> 0); r_a: armature resistance [Ohm] (> 0).
      m_m: friction torque of a motor [N m] (>= 0); j_m: rotor inertia [kg m^2] (> 0).
      rotors: (4, 3) rotor positions in B [m] (the thrust moment uses x, y).
      r_cg: (3,) centre of gravity in B [m].
      u_min, u_max: voltage range [V], ``0 <= u_min < u_max``.
      h: integration step [s] (> 0).
      fail_range, fail_velocity, fail_omega: failure bounds on |p| [m], |v| [m/s], |omega| [rad/s] (> 0).
    """

    m: Any = 0.5
    g: Any = 9.80
    J: Any = ((0.0135, 0.0, 0.0), (0.0, 0.0135, 0.0), (0.0, 0.0, 0.024))
    drag_force: Any = (0.12, 0.12, 0.10)
    drag_moment: Any = (0.074, 0.074, 0.0506)
    ct: Any = (1.538e-5, -2.5e-4, 0.0)
    k_phi: Any = 0.017242179827506
    r_a: Any = 0.2010
    m_m: Any = 0.010
    j_m: Any = 2.573e-4
    rotors: Any = ((0.18, 0.18, 0.0), (-0.18, 0.18, 0.0), (-0.18, -0.18, 0.0), (0.18, -0.18, 0.0))
    r_cg: Any = (0.0, 0.0, 0.0)
    u_min: Any = 0.10
    u_max: Any = 15.0
    h: Any = 0.001
    fail_range: Any = 1000.0
    fail_velocity: Any = 100.0
    fail_omega: Any = 1000.0

    def __post_init__(self) -> None:
        f = jnp.result_type(float)
        for name in ("J", "drag_force", "drag_moment", "ct", "rotors", "r_cg"):
            object.__setattr__(self, name, jnp.asarray(getattr(self, name), dtype=f))
        own = "RLSchoolParams"
        for name in ("m", "g", "k_phi", "r_a", "j_m", "h", "fail_range", "fail_velocity", "fail_omega"):
            check_positive(own, name, getattr(self, name))
        check(own, "m_m", self.m_m, lambda a: bool(np.all(a >= 0)), ">= 0 (finite)")
        check_shape(own, "J", self.J, (3, 3))
        check(
            own,
            "J",
            self.J,
            lambda a: bool(np.allclose(a, np.swapaxes(a, -1, -2)) and np.all(np.linalg.eigvalsh(a) > 0)),
            "a symmetric positive definite (3, 3) matrix",
        )
        for name, shape in (
            ("drag_force", (3,)),
            ("drag_moment", (3,)),
            ("ct", (3,)),
            ("rotors", (4, 3)),
            ("r_cg", (3,)),
        ):
            check_shape(own, name, getattr(self, name), shape)
        check(own, "drag_force", self.drag_force, lambda a: bool(np.all(a >= 0)), ">= 0 (finite)")
        check(own, "drag_moment", self.drag_moment, lambda a: bool(np.all(a >= 0)), ">= 0 (finite)")
        check(
            own,
            "ct",
            self.ct,
            lambda a: bool(np.all(a[..., 0] > 0)),
            "finite with ct[0] > 0 (thrust rises with rotor speed)",
        )
        check(own, "u_min", self.u_min, lambda a: bool(np.all(a >= 0)), ">= 0 (finite)")
        check(
            own,
            "u_max",
            (self.u_min, self.u_max),
            lambda a: bool(np.all(np.asarray(a[1]) > np.asarray(a[0]))),
            "> u_min",
        )

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any] | str | os.PathLike = CONFIG, g: float = 9.80) -> "RLSchoolParams":
        """Parameters from a configuration in the simulator's ``config.json`` layout (a dict or a file path).

        Raises ``ValueError`` naming the missing key when the layout is incomplete."""
        if not isinstance(cfg, Mapping):
            with open(cfg) as fh:
                cfg = json.load(fh)
        try:
            i, d, t = cfg["inertia"], cfg["drag"], cfg["thrust"]
            J = [[i["xx"], i["xy"], i["xz"]], [i["xy"], i["yy"], i["yz"]], [i["xz"], i["yz"], i["zz"]]]
            gc = cfg.get("gravity_center", {"x": 0.0, "y": 0.0, "z": 0.0})
            return cls(
                m=float(cfg["quality"]),
                g=g,
                J=np.asarray(J, float),
                drag_force=np.asarray([d["f_xx"], d["f_yy"], d["f_zz"]], float),
                drag_moment=np.asarray([d["m_xx"], d["m_yy"], d["m_zz"]], float),
                ct=np.asarray([float(c) for c in t["CT"]]),
                k_phi=float(t["phi"]),
                r_a=float(t["RA"]),
                m_m=float(t["Mm"]),
                j_m=float(t["Jm"]),
                rotors=np.asarray([[p["x"], p["y"], p["z"]] for p in cfg["propeller"]], float),
                r_cg=np.asarray([gc["x"], gc["y"], gc["z"]], float),
                u_min=float(cfg["electric"]["min_voltage"]),
                u_max=float(cfg["electric"]["max_voltage"]),
                h=float(cfg["precision"]),
                fail_range=float(cfg["fail"]["range"]),
                fail_velocity=float(cfg["fail"]["velocity"]),
                fail_omega=float(cfg["fail"]["w"]),
            )
        except KeyError as e:
            raise ValueError(
                f"RLSchoolParams.from_config: cfg lacks the key {e}; expected the simulator's "
                "config.json layout (precision, quality, inertia, drag, thrust, propeller, fail, "
                "electric)"
            ) from None


@pytree_dataclass
class RLSchoolState:
    """State of the voltage-driven quadrotor (see the module docstring); a pytree of arrays."""

    p: jax.Array  # (3,) position in W [m]
    v: jax.Array  # (3,) velocity in W [m/s]
    R: jax.Array  # (3, 3) body-to-world map
    omega: jax.Array  # (3,) body rate [rad/s]
    w_r: jax.Array  # (4,) rotor speeds [rad/s]
    power: jax.Array  # () electrical power of the last step [W]
    tau_prop: jax.Array  # (3,) propeller torque of the last step in B [N m]


def at_rest(dtype: DTypeLike | None = None) -> RLSchoolState:
    """The simulator's reset without noise: at the origin, level, at rest, rotors stopped."""
    dtype = dtype or jnp.result_type(float)
    z3 = jnp.zeros(3, dtype)
    return RLSchoolState(
        p=z3,
        v=z3,
        R=jnp.eye(3, dtype=dtype),
        omega=z3,
        w_r=jnp.zeros(4, dtype),
        power=jnp.zeros((), dtype),
        tau_prop=z3,
    )


def _inv3(A: jax.Array) -> jax.Array:
    """Inverse of a 3x3 matrix by the adjugate (the cofactor form: a handful of fused multiply-adds)."""
    a, b, c = A[0, 0], A[0, 1], A[0, 2]
    d, e, f = A[1, 0], A[1, 1], A[1, 2]
    g, h, i = A[2, 0], A[2, 1], A[2, 2]
    co = jnp.stack(
        [
            jnp.stack([e * i - f * h, c * h - b * i, b * f - c * e]),
            jnp.stack([f * g - d * i, a * i - c * g, c * d - a * f]),
            jnp.stack([d * h - e * g, b * g - a * h, a * e - b * d]),
        ]
    )
    det = a * co[0, 0] + b * co[1, 0] + c * co[2, 0]
    return co / det


def _skew(w: jax.Array) -> jax.Array:
    z = jnp.zeros_like(w[0])
    return jnp.stack([jnp.stack([z, -w[2], w[1]]), jnp.stack([w[2], z, -w[0]]), jnp.stack([-w[1], w[0], z])])


class _Cast:
    """Read-only view of the parameters cast to the state's dtype (float32 states stay float32)."""

    def __init__(self, params: RLSchoolParams, dtype: DTypeLike) -> None:
        self._p, self._d = params, dtype

    def __getattr__(self, name: str) -> jax.Array:
        return jnp.asarray(getattr(self._p, name), self._d)


def _mv(A: jax.Array, x: Any) -> jax.Array:
    """``A @ x`` for a 3x3 ``A`` as elementwise products and sums (fuses on the CPU, unlike a tiny dot)."""
    return jnp.sum(A * x[None, :], axis=1)


def _mm(A: jax.Array, B: jax.Array) -> jax.Array:
    """``A @ B`` for 3x3 matrices, elementwise (see :func:`_mv`)."""
    return jnp.sum(A[:, :, None] * B[None, :, :], axis=1)


def substep(x: RLSchoolState, U: jax.Array, params: RLSchoolParams) -> RLSchoolState:
    """One integration step of ``h`` seconds with motor voltages ``U (4,)`` [V] (clipped to the range).

    Implements the equations of the module docstring in their order: the rotor speeds, inflow and
    thrusts first, then forces and torques from the state at the start of the step, then the
    translation, rotation and rate updates.
    """
    dt_ = x.p.dtype
    P = _Cast(params, dt_)
    h = P.h
    U = jnp.clip(jnp.asarray(U, dt_), P.u_min, P.u_max)
    Rinv = _inv3(x.R)
    v_b = _mv(Rinv, x.v)
    # motors: back-EMF and armature resistance give the torque; rotor inertia integrates it
    M = P.k_phi / P.r_a * (U - P.k_phi * x.w_r)
    power = jnp.sum(jnp.abs(M / P.k_phi * U))
    w_new = x.w_r + h * (M - P.m_m) / P.j_m
    # inflow along the rotor axis: body velocity plus the rate-induced velocity at the rotor, whose z
    # component is (omega x r)_z = omega_x r_y - omega_y r_x (scaled by the arm |r_i|, as the simulator)
    rx, ry = P.rotors[:, 0], P.rotors[:, 1]
    arm = jnp.sqrt(jnp.sum(P.rotors**2, axis=1))
    v1 = v_b[2] + (x.omega[0] * ry - x.omega[1] * rx) * arm
    sgn = jnp.where(v1 > 0, 1.0, -1.0).astype(dt_)
    thrust = P.ct[0] * w_new * w_new + P.ct[1] * w_new * v1 + P.ct[2] * v1 * v1 * sgn
    # r_i x (0, 0, T_i) = (y_i T_i, -x_i T_i, 0), plus the reaction torques of the motors about z
    tau_prop = jnp.stack([jnp.sum(ry * thrust), -jnp.sum(rx * thrust), -M[0] + M[1] - M[2] + M[3]])
    f_grav = -(P.m * P.g) * Rinv[:, 2]
    f_drag = -jnp.sqrt(jnp.sum(x.v * x.v)) * (P.drag_force * v_b)
    t_drag = -jnp.sqrt(jnp.sum(x.omega * x.omega)) * (P.drag_moment * x.omega)
    c = P.r_cg
    t_grav = -jnp.stack(
        [f_grav[1] * c[2] - f_grav[2] * c[1], f_grav[2] * c[0] - f_grav[0] * c[2], f_grav[0] * c[1] - f_grav[1] * c[0]]
    )
    f_all = f_grav + f_drag + jnp.sum(thrust) * jnp.asarray([0.0, 0.0, 1.0], dt_)
    t_all = tau_prop + t_grav + t_drag
    acc = _mv(x.R, f_all / P.m)
    p = x.p + x.v * h + 0.5 * h * h * acc
    v = x.v + h * acc
    domega = _mv(_inv3(P.J), t_all)
    w_mid = x.omega + 0.5 * h * domega
    R = x.R + h * _mm(x.R, _skew(w_mid))
    omega = x.omega + h * domega
    return RLSchoolState(p=p, v=v, R=R, omega=omega, w_r=w_new, power=power, tau_prop=tau_prop)


def advance(
    x: RLSchoolState, U: jax.Array, params: RLSchoolParams, n_substeps: int = 10, unroll: int | bool = 1
) -> RLSchoolState:
    """``n_substeps`` steps of :func:`substep` with ``U`` held (one control period); ``lax.scan``."""
    if int(n_substeps) != n_substeps or n_substeps < 1:
        raise ValueError(f"rlschool.advance: n_substeps = {n_substeps!r} is invalid: must be an integer >= 1")
    return jax.lax.scan(lambda s, _: (substep(s, U, params), None), x, None, length=int(n_substeps), unroll=unroll)[0]


def failed(x: RLSchoolState, params: RLSchoolParams) -> jax.Array:
    """The simulator's failure bounds: ``|p| > fail_range``, ``|v| > fail_velocity``, ``|omega| > fail_omega``,
    or a non-finite state (True: the episode ends)."""
    bad = (jnp.linalg.norm(x.p) > params.fail_range) | (jnp.linalg.norm(x.v) > params.fail_velocity)
    bad |= jnp.linalg.norm(x.omega) > params.fail_omega
    fin = jnp.all(jnp.stack([jnp.all(jnp.isfinite(leaf)) for leaf in jax.tree_util.tree_leaves(x)]))
    return bad | ~fin


def euler_pitch_roll_yaw(R: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(pitch, roll, yaw)`` [rad] of a ZYX attitude ``R`` (body to world), as the simulator's sensors."""
    roll = jnp.arctan2(R[2, 1], R[2, 2])
    pitch = jnp.arctan2(-R[2, 0], jnp.sqrt(R[2, 1] ** 2 + R[2, 2] ** 2))
    yaw = jnp.arctan2(R[1, 0], R[0, 0])
    return pitch, roll, yaw


def observation(x: RLSchoolState, params: RLSchoolParams, z_offset: float = 5.0) -> jax.Array:
    """The simulator's 16 observations: body velocity (3), body position (3), accelerometer (3; the body
    acceleration term is zero in the simulator, so gravity in B), gyro (3), pitch, roll, yaw, and the
    altitude above ground ``p_z + z_offset`` [m]. Shape (16,)."""
    Rinv = _inv3(x.R)
    dt_ = x.p.dtype
    acc = Rinv @ jnp.stack([jnp.zeros((), dt_), jnp.zeros((), dt_), -jnp.asarray(params.g, dt_)])
    pitch, roll, yaw = euler_pitch_roll_yaw(x.R)
    return jnp.concatenate(
        [Rinv @ x.v, Rinv @ x.p, acc, x.omega, jnp.stack([pitch, roll, yaw]), (x.p[2] + z_offset)[None]]
    )


def hover_voltage(params: RLSchoolParams) -> jax.Array:
    """The voltage that holds a level hover at rest: rotor speed ``w* = sqrt(m g / (4 c0))``, and at steady
    speed the motor torque equals the friction torque, so ``U* = k_phi w* + R_a M_m / k_phi`` [V]."""
    w = jnp.sqrt(params.m * params.g / (4.0 * params.ct[0]))
    return params.k_phi * w + params.r_a * params.m_m / params.k_phi


def voltage_from_action(a: jax.Array, params: RLSchoolParams) -> jax.Array:
    """The linear map of an action in ``[-1, 1]^4`` onto ``[u_min, u_max]`` volts (clipped)."""
    a = jnp.clip(a, -1.0, 1.0)
    return params.u_min + (a + 1.0) * (0.5 * (params.u_max - params.u_min))
