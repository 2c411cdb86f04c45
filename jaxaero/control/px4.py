"""PX4-style attitude cascade (mc_att_control + mc_rate_control) and the quadrotor actuator chain.

This is the inner loop of the thesis's SITL and flight experiments (Chapter 4: "the built-in PX4 module
mc_att_control was used for the inner-loop"; PX4 v1.13.3, Section 2.3.2) and the actuator chain of
Section 2.3.3. It takes an attitude set point ``R_d`` (or ZYX Euler angles) and a normalised thrust set
point ``u_tilde`` in [0, 1] and returns the physical wrench ``[u_bar, tau]`` that the rigid-body plants
(:mod:`jaxaero.models.quadrotor`, :mod:`jaxaero.models.sls`) take.

Loops (as in PX4's ``AttitudeControl.cpp`` / ``RateControl.cpp``, v1.13)
----------------------------------------------------------------------
1. Attitude (P on the quaternion error, with reduced-attitude prioritisation of roll/pitch over yaw):
   ``qd_red`` = shortest rotation taking the current thrust axis to the desired one (applied to q),
   the yaw part of ``qd_red^-1 qd`` is scaled by ``MC_YAW_WEIGHT``, ``qe = q^-1 qd``,
   ``e = 2 sign(qe_w) qe_xyz``, ``rate_sp = P (.) e`` (with the yaw gain divided by the yaw weight, as
   PX4's ``setProportionalGain`` does), plus the yaw-rate feed-forward ``R^T n3 yawspeed_sp``, each
   axis clamped to ``MC_*RATE_MAX``.
2. Rates (PID): ``tau_tilde = K (.) (P (.) e_w - D (.) dw/dt) + I_int + FF (.) rate_sp`` with
   ``e_w = rate_sp - omega`` and ``I_int = sum(i_factor K (.) I (.) e_w dt)``: as PX4's
   ``MulticopterRateControl`` folds ``MC_*RATE_K`` into P, I and D (not FF), the integrator state already
   carries K and enters the torque once. The integrator uses PX4's ``i_factor = max(0, 1 - (e_w / 400 deg/s)^2)``,
   is clamped to ``MC_*R_INT_LIM`` and frozen in a direction the allocator reported as saturated
   (anti-windup, one cycle late as in PX4). The D term differentiates the measured rate (backward
   difference, first-order low-pass at ``d_cutoff_hz``; PX4 filters the gyro derivative the same way).
3. Allocation (normalised): ``Omega_tilde^2 = K_P [u_tilde, tau_tilde]`` (2.29) with PX4's sequential
   desaturation, airmode disabled (``ControlAllocationSequentialDesaturation``): mix roll/pitch/thrust;
   desaturate by *reducing* thrust only, then by scaling roll, then pitch; add yaw and desaturate with
   yaw (with 15 % headroom above the maximum), then reduce thrust again; finally clip to [0, 1].
4. Rotors (Section 2.3.3): ``Omega = C_Omega Omega_tilde`` (2.30), thrust and yaw moment (2.26a, d) and
   the wrench (2.28) ``[u_bar, tau] = C_T A Omega^2``. When nothing saturates, ``u_bar = S_1 u_tilde``,
   ``tau = S (.) tau_tilde`` with the scaling ``S = diag(C_T C_Omega^2 A K_P)`` of (2.31)
   (``[20, 1.8383, 1.8383, 0.9546]`` for the 3DR Iris), i.e. the chain reproduces the requested wrench
   (to ~1e-4 of full scale with the printed 4-digit K_P, whose ``A K_P`` is diagonal only to rounding;
   exactly with :meth:`QuadRotorChain.with_exact_mixer`).

Both loops run at the controller rate (PX4 runs the attitude loop at the estimator rate, 250 Hz, and
the rate loop faster; with ``control_dt = 4 ms`` both run at 250 Hz here). Default gains are the PX4
v1.13 parameter defaults (``MC_ROLL_P = MC_PITCH_P = 6.5``, ``MC_YAW_P = 2.8``, ``MC_YAW_WEIGHT = 0.4``,
``MC_ROLLRATE_P = MC_PITCHRATE_P = 0.15``, ``I = 0.2``, ``D = 0.003``, ``MC_YAWRATE_P = 0.2``, ``I = 0.1``,
rate limits 220/220/200 deg/s, integrator limits 0.3); they act on *normalised* torque, so their
physical meaning depends on the airframe's scaling ``S``.

Rotor chain. :class:`QuadRotorChain` uses :mod:`jaxaero.models.rotors` through its public functions
(``RotorParams``, ``K_P``, ``allocation_matrix``, ``clip_rotor_speeds``; spin signs [+1, +1, -1, -1] of
(2.28), which the printed (2.26d) contradicts); :meth:`QuadRotorChain.from_rotor_params` adapts other
rotor-parameter objects (e.g. the MJX plant's).

Quaternions are Hamilton ``[w, x, y, z]`` rotating body to navigation coordinates (PX4's convention).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxaero import sim
from jaxaero.control import cascade
from jaxaero._pytree import check_nonnegative, check_positive, check_shape, pytree_dataclass
from jaxaero.models import rotations as rot

__all__ = [
    "K_P_IRIS",
    "QuadRotorChain",
    "PX4Gains",
    "AttitudeSetpoint",
    "RateState",
    "quat_mul",
    "quat_conj",
    "quat_from_R",
    "R_from_quat",
    "quat_from_two_vectors",
    "attitude_rate_setpoint",
    "rate_control",
    "allocate",
    "desaturate",
    "attitude_loop",
    "px4_attitude_controller",
    "setpoint_from_force",
    "euler_setpoint",
]

# PX4 mixer of the 3DR Iris (2.29): one definition, in jaxaero.models.rotors
from jaxaero.models.rotors import K_P as K_P_IRIS  # noqa: E402


# quaternions: one implementation, in jaxaero.models.rotations (re-exported under PX4's names)
quat_mul = rot.quat_mul
quat_conj = rot.quat_conj
quat_from_R = rot.R_to_quat
R_from_quat = rot.quat_to_R
quat_from_two_vectors = rot.quat_from_two_vectors


def _canonical(q: jax.Array) -> jax.Array:
    return jnp.where(q[0] < 0, -q, q)


# ----------------------------------------------------------------------------------------------
# parameters


@pytree_dataclass
class QuadRotorChain:
    """Quadrotor actuator chain of Section 2.3.3: PX4 mixer ``K_P`` + the rotors of :mod:`jaxaero.models.rotors`.

    Attributes:
      rotor: ``jaxaero.models.rotors.RotorParams`` (default ``RotorParams.iris()``: C_T = 5e-6 N s^2,
        C_M = 0.05 m, C_Omega = 1000 rad/s, ell = [0.22, 0.13, 0.2, 0.13] m, spin [+1, +1, -1, -1]).
      K_P: (4, 4) PX4 mixer (default: the printed (2.29), ``rotors.K_P``).
    """

    rotor: Any = None
    K_P: Any = None

    def __post_init__(self) -> None:
        from jaxaero.models import rotors  # noqa: PLC0415

        if self.rotor is None:
            object.__setattr__(self, "rotor", rotors.RotorParams.iris())
        if self.K_P is None:
            object.__setattr__(self, "K_P", jnp.asarray(rotors.K_P, dtype=jnp.result_type(float)))
        check_shape("QuadRotorChain", "K_P", self.K_P, (4, 4))

    @classmethod
    def from_rotor_params(cls, rp: Any) -> "QuadRotorChain":
        """From any rotor-parameter object with ``C_T, C_M, C_Omega`` and ``ell`` (4,) or ``arm`` (4, 3)
        (e.g. ``jaxaero.models.mjx.plant.RotorParams``), and its ``K_P`` if it has one."""
        from jaxaero.models import rotors  # noqa: PLC0415

        if hasattr(rp, "ell"):
            ell = jnp.asarray(rp.ell)
        else:
            arm = jnp.asarray(rp.arm)
            # (2.28): the roll row [-l1, l3, l1, -l3] is -y_i, the pitch row [l2, -l4, l2, -l4] is x_i
            ell = jnp.abs(jnp.stack([arm[0, 1], arm[0, 0], arm[1, 1], arm[1, 0]]))
        kw: dict[str, Any] = dict(C_T=rp.C_T, C_M=rp.C_M, C_Omega=rp.C_Omega, ell=ell)
        if hasattr(rp, "spin"):
            kw["spin"] = rp.spin
        return cls(rotor=rotors.RotorParams.iris(**kw), K_P=getattr(rp, "K_P", None))

    def allocation(self) -> jax.Array:
        """The (4, 4) matrix of (2.28) (``rotors.allocation_matrix``): ``[u_bar, tau] = A Omega^2``."""
        from jaxaero.models import rotors  # noqa: PLC0415

        return rotors.allocation_matrix(self.rotor)

    def scaling(self) -> jax.Array:
        """``S = diag(C_Omega^2 A K_P)`` (4,) of (2.31): physical wrench per unit normalised command
        (``rotors.px4_scaling`` for the printed K_P; computed here so a custom K_P is honoured)."""
        return jnp.diag(self.rotor.C_Omega**2 * self.allocation() @ self.K_P)

    def wrench_from_normalized_speeds2(self, w2: jax.Array) -> jax.Array:
        """(2.30), (2.26), (2.28): ``Omega_tilde^2`` (4,) in [0, 1] -> ``[u_bar, tau]`` (4,) [N, N m].

        ``Omega = C_Omega sqrt(Omega_tilde^2)`` clipped to the motor limit (``rotors.clip_rotor_speeds``),
        then ``A Omega^2`` (the rotor wrench at zero air speed; rotor drag belongs to the plant).
        """
        from jaxaero.models import rotors  # noqa: PLC0415

        pos = w2 > 0
        Om = self.rotor.C_Omega * jnp.where(pos, jnp.sqrt(jnp.where(pos, w2, 1.0)), 0.0)
        Om, _ = rotors.clip_rotor_speeds(Om, self.rotor)
        return self.allocation() @ Om**2

    def with_exact_mixer(self) -> "QuadRotorChain":
        """The same chain with ``K_P = A^-1 diag(diag(A K_P))``: the printed 4-digit K_P of (2.29) makes
        ``A K_P`` diagonal only to ~1e-4 relative (cross-coupling of ~0.01 % of full scale between
        axes); this mixer makes (2.31) exact."""
        A = self.allocation()
        return QuadRotorChain(rotor=self.rotor, K_P=jnp.linalg.solve(A, jnp.diag(jnp.diag(A @ self.K_P))))

    def effectiveness(self) -> jax.Array:
        """``K_P^-1``: normalised ``[u_tilde, tau_tilde]`` produced by ``Omega_tilde^2``."""
        return jnp.linalg.inv(self.K_P)


@pytree_dataclass
class PX4Gains:
    """mc_att_control / mc_rate_control parameters (PX4 v1.13 defaults; (3,) per axis roll, pitch, yaw).

    Attributes:
      att_p: attitude P gains [1/s] (MC_ROLL_P, MC_PITCH_P, MC_YAW_P), >= 0.
      yaw_weight: MC_YAW_WEIGHT in [0, 1].
      rate_max: rate set-point limits [rad/s] (MC_*RATE_MAX), > 0.
      rate_p, rate_i, rate_d, rate_ff: rate PID gains (normalised torque per rad/s, ...), >= 0.
      rate_k: overall rate-loop gain MC_*RATE_K, > 0.
      int_lim: integrator limits (MC_*R_INT_LIM), >= 0.
      d_cutoff_hz: low-pass cutoff of the rate derivative [Hz], > 0.
    """

    att_p: Any = (6.5, 6.5, 2.8)
    yaw_weight: Any = 0.4
    rate_max: Any = tuple(np.radians([220.0, 220.0, 200.0]))
    rate_p: Any = (0.15, 0.15, 0.2)
    rate_i: Any = (0.2, 0.2, 0.1)
    rate_d: Any = (0.003, 0.003, 0.0)
    rate_ff: Any = (0.0, 0.0, 0.0)
    rate_k: Any = (1.0, 1.0, 1.0)
    int_lim: Any = (0.3, 0.3, 0.3)
    d_cutoff_hz: Any = 30.0

    def __post_init__(self) -> None:
        from jaxaero.control.geometric import _as_vec3, _numeric  # noqa: PLC0415

        vec = ("att_p", "rate_max", "rate_p", "rate_i", "rate_d", "rate_ff", "rate_k", "int_lim")
        for n in vec:
            object.__setattr__(self, n, _as_vec3(getattr(self, n)))
        if not all(_numeric(getattr(self, n)) for n in vec + ("yaw_weight", "d_cutoff_hz")):
            return  # traced or placeholder leaves (pytree unflattening re-runs __init__)
        for n in vec:
            check_shape("PX4Gains", n, getattr(self, n), (3,))
            (check_positive if n in ("rate_max", "rate_k") else check_nonnegative)("PX4Gains", n, getattr(self, n))
        check_nonnegative("PX4Gains", "yaw_weight", self.yaw_weight)
        if float(np.max(self.yaw_weight)) > 1.0:
            raise ValueError(f"PX4Gains.yaw_weight = {self.yaw_weight} is invalid: must be in [0, 1]")
        check_positive("PX4Gains", "d_cutoff_hz", self.d_cutoff_hz)


class AttitudeSetpoint(NamedTuple):
    """What the outer loop sends: attitude ``R`` (3, 3), normalised thrust in [0, 1], yaw-rate feed-forward."""

    R: jax.Array
    thrust: jax.Array
    yawspeed: Any = 0.0


class RateState(NamedTuple):
    """Rate-controller memory: integrator (3,), last rate (3,), filtered rate derivative (3,),
    saturation flags of the last allocation (positive (3,), negative (3,)), and a started flag."""

    integral: jax.Array
    last_rate: jax.Array
    rate_dot: jax.Array
    sat_pos: jax.Array
    sat_neg: jax.Array
    started: jax.Array


def euler_setpoint(eta_d: ArrayLike, thrust: ArrayLike, yawspeed: ArrayLike = 0.0) -> AttitudeSetpoint:
    """Set point from ZYX Euler angles ``eta_d`` (3,) [rad] and a normalised thrust."""
    return AttitudeSetpoint(rot.euler_to_R(jnp.asarray(eta_d)), jnp.asarray(thrust), yawspeed)


def setpoint_from_force(
    F: jax.Array, psi: ArrayLike, chain: QuadRotorChain, yawspeed: ArrayLike = 0.0
) -> AttitudeSetpoint:
    """Thrust vector -> attitude + thrust set point (how the thesis's Chapter 4 outer loop feeds PX4).

    ``F`` (3,) [N] is the force the rotors should produce in N (``-u_bar R n3``); the set point has
    thrust axis ``b3 = -F/|F|``, ZYX yaw ``psi`` and normalised thrust ``|F| / S_1`` (2.31). For
    ``|F| <= 1e-9`` N there is no thrust direction: ``b3 = n3`` (level at yaw psi, zero thrust), as PX4's
    ``ControlMath::bodyzToAttitude`` does for a zero thrust vector.
    """
    from jaxaero.control.geometric import frame_from_axis_yaw  # noqa: PLC0415

    n = jnp.linalg.norm(F)
    has_dir = n > 1e-9
    b3 = jnp.where(has_dir, -F / jnp.where(has_dir, n, 1.0), rot.E3.astype(jnp.result_type(F, float)))
    R, _ = frame_from_axis_yaw(b3, psi)
    return AttitudeSetpoint(R, n / chain.scaling()[0], yawspeed)


# ----------------------------------------------------------------------------------------------
# the loops


def attitude_rate_setpoint(R: jax.Array, sp: AttitudeSetpoint, gains: PX4Gains) -> jax.Array:
    """mc_att_control (PX4 ``AttitudeControl::update``): rate set point (3,) [rad/s] in B."""
    q = quat_from_R(R)
    qd = quat_from_R(sp.R)
    e_z = R[:, 2]
    e_z_d = sp.R[:, 2]
    qd_red = quat_from_two_vectors(e_z, e_z_d)
    full = (jnp.abs(qd_red[1]) > 1 - 1e-5) | (jnp.abs(qd_red[2]) > 1 - 1e-5)
    # reduced desired attitude in the world frame (roll/pitch first), or the full set point in the
    # corner case where the thrust has to flip
    qd_red = jnp.where(full, qd, quat_mul(qd_red, q))
    q_mix = _canonical(quat_mul(quat_conj(qd_red), qd))
    w = jnp.clip(gains.yaw_weight, 0.0, 1.0)
    # q_mix is a pure yaw rotation [cos(a/2), 0, 0, sin(a/2)] with cos(a/2) >= 0 (canonical). PX4 scales
    # its angle as [cos(w acos(q0)), 0, 0, sin(w asin(q3))]; with the half-angle a/2 = atan2(q3, q0) in
    # [-pi/2, pi/2] that is [cos(w a/2), 0, 0, sin(w a/2)], the same rotation, but differentiable at zero
    # yaw error, where d acos(q0)/dq0 is infinite (it made gradients through the cascade NaN).
    half = jnp.arctan2(q_mix[3], q_mix[0])
    zero = jnp.zeros_like(half)
    qd_w = quat_mul(qd_red, jnp.stack([jnp.cos(w * half), zero, zero, jnp.sin(w * half)]))
    qe = _canonical(quat_mul(quat_conj(q), qd_w))
    e = 2.0 * qe[1:]
    p = gains.att_p.at[2].set(jnp.where(w > 1e-4, gains.att_p[2] / jnp.where(w > 1e-4, w, 1.0), gains.att_p[2]))
    rate_sp = p * e + R.T[:, 2] * sp.yawspeed
    return jnp.clip(rate_sp, -gains.rate_max, gains.rate_max)


def rate_control(
    rate_sp: jax.Array, omega: jax.Array, rs: RateState, gains: PX4Gains, dt: ArrayLike
) -> tuple[jax.Array, RateState]:
    """mc_rate_control (PX4 ``RateControl::update``): normalised torque (3,) and the new :class:`RateState`.

    As in PX4, an integrator update that is not finite (a NaN/inf rate sample) is dropped per axis: the
    integrator keeps its previous value (the torque of that step is still non-finite)."""
    dt = jnp.asarray(dt, omega.dtype)
    raw = jnp.where(rs.started, (omega - rs.last_rate) / dt, jnp.zeros_like(omega))
    a = 1.0 - jnp.exp(-2 * jnp.pi * gains.d_cutoff_hz * dt)
    rate_dot = jnp.where(rs.started, rs.rate_dot + a * (raw - rs.rate_dot), jnp.zeros_like(omega))
    e = rate_sp - omega
    K = gains.rate_k
    # PX4: torque = (K P) e + rate_int - (K D) dw/dt + FF rate_sp, rate_int += i_factor (K I) e dt (K once)
    torque = K * (gains.rate_p * e - gains.rate_d * rate_dot) + rs.integral + gains.rate_ff * rate_sp
    # integrator: freeze in a saturated direction, PX4's i_factor, clamp
    e_i = jnp.where(rs.sat_pos, jnp.minimum(e, 0.0), e)
    e_i = jnp.where(rs.sat_neg, jnp.maximum(e_i, 0.0), e_i)
    i_factor = jnp.maximum(0.0, 1.0 - (e_i / np.radians(400.0)) ** 2)
    integ = rs.integral + i_factor * K * gains.rate_i * e_i * dt
    # PX4 stores the new value only where it is finite (``if (PX4_ISFINITE(rate_i))``): one NaN/inf rate
    # sample leaves the integrator as it was instead of poisoning it for good
    integ = jnp.where(jnp.isfinite(integ), jnp.clip(integ, -gains.int_lim, gains.int_lim), rs.integral)
    return torque, rs._replace(integral=integ, last_rate=omega, rate_dot=rate_dot, started=jnp.array(True))


def _desat_gain(vec: jax.Array, sp: jax.Array, lo: ArrayLike, hi: ArrayLike) -> jax.Array:
    """PX4 ``computeDesaturationGain``: k_min + k_max over the actuators outside [lo, hi]."""
    ok = jnp.abs(vec) > 1e-7
    safe = jnp.where(ok, vec, 1.0)
    k_lo = jnp.where(ok & (sp < lo), (lo - sp) / safe, 0.0)
    k_hi = jnp.where(ok & (sp > hi), (hi - sp) / safe, 0.0)
    ks = jnp.concatenate([k_lo, k_hi])
    return jnp.minimum(0.0, ks.min()) + jnp.maximum(0.0, ks.max())


def desaturate(sp: jax.Array, vec: jax.Array, lo: ArrayLike, hi: ArrayLike, *, only_reduce: bool = False) -> jax.Array:
    """PX4 ``desaturateActuators``: shift ``sp`` along ``vec`` to unsaturate (twice, the second half-way).

    ``only_reduce``: the shift may only be negative along ``vec`` (for the thrust column: never raise
    thrust to unsaturate; PX4's "airmode disabled").
    """
    k = _desat_gain(vec, sp, lo, hi)
    k = jnp.where(only_reduce & (k > 0), 0.0, k)
    sp = sp + k * vec
    k2 = 0.5 * _desat_gain(vec, sp, lo, hi)
    k2 = jnp.where(only_reduce & (k2 > 0), 0.0, k2)
    return sp + k2 * vec


def allocate(c: jax.Array, chain: QuadRotorChain) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
    """Normalised ``c = [u_tilde, tau_tilde (3)]`` -> ``Omega_tilde^2`` (4,) in [0, 1] with PX4's sequential
    desaturation (airmode disabled), and the normalised command actually produced, plus flags.

    Returns ``(w2, c_alloc, saturated (bool), sat_pos (3,), sat_neg (3,))``; ``sat_pos[i]`` means the
    produced torque on axis i is below the request (the rate integrator must not push further up).
    """
    M = chain.K_P
    lo, hi = 0.0, 1.0
    c_ny = c.at[3].set(0.0)
    sp = M @ c_ny
    sp = desaturate(sp, M[:, 0], lo, hi, only_reduce=True)
    sp = desaturate(sp, M[:, 1], lo, hi)
    sp = desaturate(sp, M[:, 2], lo, hi)
    # yaw, with 15 % headroom above the maximum, then thrust reduction only
    sp = sp + M[:, 3] * c[3]
    sp = desaturate(sp, M[:, 3], lo, hi + 0.15 * (hi - lo))
    sp = desaturate(sp, M[:, 0], lo, hi, only_reduce=True)
    w2 = jnp.clip(sp, lo, hi)
    c_alloc = chain.effectiveness() @ w2
    unalloc = c - c_alloc
    tol = 1e-6
    sat_pos = unalloc[1:] > tol
    sat_neg = unalloc[1:] < -tol
    saturated = jnp.any(jnp.abs(unalloc) > tol)
    return w2, c_alloc, saturated, sat_pos, sat_neg


def attitude_loop(
    *,
    gains: Optional[PX4Gains] = None,
    chain: Optional[QuadRotorChain] = None,
    dt: float = 4e-3,
    eta_slice: slice = slice(3, 6),
    omega_slice: slice = slice(9, 12),
) -> cascade.InnerLoop:
    """PX4 attitude + rate cascade and actuator chain as an :class:`jaxaero.control.cascade.InnerLoop`:
    the set point (an :class:`AttitudeSetpoint`) is an input of every update.

    Args:
      gains: :class:`PX4Gains` (PX4 v1.13 defaults); chain: :class:`QuadRotorChain` (3DR Iris).
      dt: the loop period [s] (it scales the integrator and the rate derivative).
      eta_slice, omega_slice: where the ZYX Euler angles and body rates sit in the measured state
        (defaults: the Chapter 6 quadrotor ``[p, eta, v, omega]``; the 16-state SLS uses 5:8 and 13:16).

    Returns:
      ``InnerLoop`` with state :class:`RateState`; ``update(t, y, sp, rs)`` returns the physical wrench
      ``u = [u_bar N, tau N m]`` produced by the saturated chain, and aux ``rate_sp (3,)``,
      ``command (4,)`` (requested normalised ``[u_tilde, tau_tilde]``), ``w2 (4,)`` (``Omega_tilde^2``),
      ``saturated`` (bool), ``singular`` (cos theta ~ 0, Euler measurement singular).
    """
    check_positive("attitude_loop", "dt", dt)  # dt = 0 makes the rate derivative inf/NaN
    gains = PX4Gains() if gains is None else gains
    chain = QuadRotorChain() if chain is None else chain

    def init(x0: jax.Array) -> RateState:
        z = jnp.zeros(3, x0.dtype)
        f = jnp.zeros(3, bool)
        return RateState(z, z, z, f, f, jnp.array(False))

    def update(
        t: Any, y: jax.Array, sp: AttitudeSetpoint, rs: RateState
    ) -> tuple[jax.Array, RateState, dict[str, jax.Array]]:
        eta = y[eta_slice]
        omega = y[omega_slice]
        R = rot.euler_to_R(eta)
        rate_sp = attitude_rate_setpoint(R, sp, gains)
        torque, rs = rate_control(rate_sp, omega, rs, gains, dt)
        c = jnp.concatenate([jnp.clip(jnp.asarray(sp.thrust, y.dtype), 0.0, 1.0)[None], jnp.clip(torque, -1.0, 1.0)])
        w2, _, saturated, sat_pos, sat_neg = allocate(c, chain)
        rs = rs._replace(sat_pos=sat_pos, sat_neg=sat_neg)
        u = chain.wrench_from_normalized_speeds2(w2).astype(y.dtype)
        aux = dict(rate_sp=rate_sp, command=c, w2=w2, saturated=saturated, singular=jnp.abs(jnp.cos(eta[1])) < 1e-6)
        return u, rs, aux

    return cascade.InnerLoop(init=init, update=update)


def px4_attitude_controller(
    setpoint: Callable[[Any, jax.Array], AttitudeSetpoint], **loop_options: Any
) -> sim.Controller:
    """:func:`attitude_loop` as a :class:`jaxaero.sim.Controller` tracking ``setpoint(t, y)`` (a fixed
    set point or a function of time). ``loop_options`` are the keyword arguments of :func:`attitude_loop`
    (``gains``, ``chain``, ``dt``, ``eta_slice``, ``omega_slice``). To feed it from an outer loop, compose
    the two with :func:`jaxaero.control.cascade.cascade` instead."""
    loop = attitude_loop(**loop_options)

    def update(t: Any, y: jax.Array, rs: RateState) -> tuple[Any, ...]:
        return loop.update(t, y, setpoint(t, y), rs)

    return sim.Controller(init=loop.init, update=update)
