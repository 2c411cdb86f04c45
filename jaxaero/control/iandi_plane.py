"""I&I adaptive hybrid force-motion control of the hexarotor on an unknown plane (thesis Section 5.4): the
nominal law (5.109)-(5.113), the I&I law (5.114), (5.116)-(5.120) in a measurable form and the full
controller :func:`plane_controller`; the derivations are in the comment block before them. Part of
:mod:`jaxaero.control.iandi` (which re-exports these names).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxaero._pytree import check, check_nonnegative, check_positive, pytree_dataclass
from jaxaero.control.iandi_theory import manifold_error
from jaxaero.sim import Controller
from jaxaero.trajectories import derivatives

if TYPE_CHECKING:
    from jaxaero.control.se3 import SE3Gains
    from jaxaero.models.hexarotor import HexarotorParams

__all__ = [
    "PlaneContactGains",
    "plane_iandi_law",
    "plane_nominal_law",
    "plane_z",
    "PlaneControllerState",
    "plane_controller",
    "MODE_APPROACH",
    "MODE_CONTACT",
    "MODE_RETREAT",
    "S_HX",
    "S_FBODY",
    "S_FN",
    "N_HX_MEAS",
]

Array = jax.Array


# ----------------------------------------------------------------------------------------------
# 4. the hexarotor on an unknown plane (Section 5.4)
#
# Notation (thesis (5.96)-(5.108), NED): F = (R T_sum - m g n3) / m is the commanded specific force,
# v_E_dot = -F - n lambda_a on the plane, n = [1, A1, A2] and lambda_a = lambda / m_Q [m/s^2] with the
# thesis's lambda [N]. ``jaxaero.models.hexarotor`` reports lambda_a (its ``lam``); the laws here take
# lambda and lambda_d in newtons (the thesis's "lambda_d = 5 N": the contact force is n lambda, so the
# surface pushes with |n| lambda along its unit normal).
#
# Form of the adaptive law. (5.118) prints A1_hat_dot = gamma (v1 - q2d_ddot + A1 (lambda_d - lambda)),
# which needs the unknown A1. Because q2_ddot = -F2 - A1 lambda_a is fully determined by measured
# quantities, any measurable law gives a measurable z_dot; z enters only through products z * (measured):
# z1 lambda_a = theta1 lambda_a - A1 lambda_a = theta1 F_e1 - F_e2 with a 3-DoF sensor. Adding
# -gamma (theta1 F_e1 - F_e2) to the naive law gamma (v1 - q2d_ddot + theta1 lambda_d - F_e2) gives
#
#     A_i_hat_dot = gamma (v_i - q_(i+1)d_ddot + theta_i (lambda_d - lambda) / m),  theta_i = A_i_hat + beta_i,
#     beta_i = gamma e_(i+1)_dot   (5.116)-(5.117)
#
# i.e. (5.118)/(5.120) with the estimate theta_i in place of A_i, and then exactly
#     z_i_dot = -gamma (lambda / m) z_i                                        (5.119)/(5.121) with lambda
# for every lambda (including the transient), -> -gamma lambda_d z_i / m as lambda -> lambda_d. The law needs
# lambda only, which the 3-DoF sensor gives as lambda = -f_world[0] (n1 = 1). ``form="ratio"`` implements
# (5.119) literally, z_dot = -gamma lambda_d z / m, using A_i lambda_d = F_e(i+1) lambda_d / F_e1
# (3-DoF only, defined in contact; guarded for lambda -> 0).
#
# 1-DoF variant (our design; the thesis names it without equations). A normal-force sensor reads only
# f_n = |n| lambda. Plugging lambda_hat = f_n / |n_hat| into the law above gives
# z_dot = gamma (lambda/m) (A - rho theta), rho = |n| / |n_hat|, whose linearisation has the eigenvalue
# -gamma lambda / (m |n|^2) along A (11x slower for (5.126)): the scalar cannot separate "steeper plane"
# from "larger force". Parametrising by the unit normal instead, nu = n / |n| = [nu1, phi] with
# phi = A / |n| (2,), the contact acceleration is -(f_n / m) nu, linear in phi with a *measured* factor:
#     q_ddot = -F_real[1:] - (f_n / m) phi,   z = phi_hat - phi + gamma e_dot,
#     phi_hat_dot = -gamma (F_real[1:] + q_d_ddot + (f_n / m)(phi_hat + gamma e_dot))
# gives exactly z_dot = -gamma (f_n / m) z, the 3-DoF rate times |n|. The control (5.114) uses
# A_hat = phi_est / sqrt(1 - |phi_est|^2) (flagged ``singular`` if |phi_est| -> 1) and
# lambda_hat = f_n / |n_hat|.
#
# The attitude is held by the SE(3) loop (5.86)-(5.88) (``jaxaero.control.se3``); the contact moment
# r_e x f_body is fed forward from the force reading (3-DoF: measured; 1-DoF: -f_n R^T n_hat/|n_hat|).
# Wrench -> rotor speeds by ``hexarotor.allocate(..., mode="prioritized")``.


@pytree_dataclass
class PlaneContactGains:
    """Gains and switching thresholds of the hexarotor hybrid force-motion controller.

    Attributes:
      kp [1/s^2], kv [1/s]: motion gains of (5.112)-(5.113), > 0 (Table 5.2: 4, 4).
      gamma: I&I adaptation gain, > 0 (Table 5.2: 0.95); beta = gamma e_dot, so z decays at gamma lambda / m [1/s].
      lam_d: desired contact multiplier lambda_d [N], > 0 (the contact force is n lambda_d).
      f_on, f_off: hysteresis thresholds on the normal force [N], f_on > f_off >= 0: contact mode is
        entered when the (filtered) normal force exceeds f_on and left when it drops below f_off.
      tau_f: time constant [s] of the first-order filter of the normal force used for switching (so
        that sensor noise does not toggle the mode), > 0. The control law itself uses the raw reading.
      v_app: approach speed along the estimated normal in free motion [m/s], > 0.
      k_app: velocity gain of the approach [1/s], > 0.
      kp_free [1/s^2], kv_free [1/s]: position hold gains in free motion (retreat after lift-off), > 0.
      d_retreat: lift-off distance along the estimated normal [m], > 0.
    """

    kp: Any = 4.0
    kv: Any = 4.0
    gamma: Any = 0.95
    lam_d: Any = 5.0
    f_on: Any = 0.5
    f_off: Any = 0.2
    tau_f: Any = 0.02
    v_app: Any = 0.3
    k_app: Any = 4.0
    kp_free: Any = 4.0
    kv_free: Any = 4.0
    d_retreat: Any = 0.5

    def __post_init__(self) -> None:
        o = "PlaneContactGains"
        for n in ("kp", "kv", "gamma", "lam_d", "tau_f", "v_app", "k_app", "kp_free", "kv_free", "d_retreat"):
            check_positive(o, n, getattr(self, n))
        check_nonnegative(o, "f_off", self.f_off)
        check(
            o,
            "f_on",
            jnp.asarray(self.f_on) - jnp.asarray(self.f_off),
            lambda a: bool(np.all(a > 0)),
            "> f_off (hysteresis)",
        )

    @classmethod
    def table_5_2(cls, **kw: Any) -> "PlaneContactGains":
        """Table 5.2: kp = kv = 4, gamma = 0.95; lambda_d = 5 N (Section 5.5)."""
        return cls(**kw)


def plane_iandi_law(
    pE: Array,
    vE: Array,
    lam_meas: Array,
    A_hat: Array,
    ref_d: Array,
    gains: PlaneContactGains,
    m: Array,
    *,
    f_e: Array | None = None,
    form: str = "estimate",
    F_real: Array | None = None,
) -> tuple[Array, Array, Array]:
    """I&I adaptive hybrid force-motion law (5.114), (5.116)-(5.120) (form: see the notes above).

    Args:
      pE, vE: (3,) end-effector position/velocity in N [m, m/s].
      lam_meas: measured (3-DoF) or estimated (1-DoF) multiplier lambda [N].
      A_hat: (2,) estimates ``[A1_hat, A2_hat]``.
      ref_d: (2, 3) ``[[q2d, q2d_dot, q2d_ddot], [q3d, ...]]`` with ``q2 = p_E2``, ``q3 = p_E3``.
      m: robot mass [kg]; f_e: (3,) measured contact force on the robot in N (only for ``form="ratio"``).
      F_real: optional (3,) specific force actually realised (after rotor saturation). The law is
        written as ``A_hat_dot = -gamma (F_real[1:] + q_d_ddot + theta lambda / m)``, which equals the
        form above when ``F_real = F`` and keeps ``z_dot = -gamma lambda z / m`` exact under saturation
        (the command need not be realised; only the realised force enters q_ddot).
    Returns:
      ``(F (3,) [m/s^2], A_hat_dot (2,), theta (2,))`` with ``F`` the specific force of (5.96).
    """
    if form not in ("estimate", "ratio"):
        raise ValueError(f"form = {form!r} is invalid: must be 'estimate' or 'ratio'")
    q, qd = pE[1:], vE[1:]
    e, ed, qdd_d = ref_d[:, 0] - q, ref_d[:, 1] - qd, ref_d[:, 2]
    v = qdd_d + gains.kv * ed + gains.kp * e  # (5.112)-(5.113)
    beta = gains.gamma * ed  # (5.116)-(5.117)
    th = A_hat + beta
    lam_d = gains.lam_d / m
    F = jnp.stack([th @ v - lam_d, -v[0] - th[0] * lam_d, -v[1] - th[1] * lam_d])  # (5.114)
    if form == "estimate" and F_real is not None:
        A_hat_dot = -gains.gamma * (F_real[1:] + qdd_d + th * lam_meas / m)
    elif form == "estimate":
        A_hat_dot = gains.gamma * (v - qdd_d + th * (lam_d - lam_meas / m))
    else:
        if f_e is None:
            raise ValueError("form = 'ratio' needs f_e (the measured contact force on the robot)")
        # A_i (lambda_d - lambda) = F_e(i+1) (lambda_d / F_e1 - 1) with F_e = -f_e / m = n lambda / m
        Fe = -f_e / m
        ok = Fe[0] > 1e-6
        Fe1 = jnp.where(ok, Fe[0], 1.0)
        A_hat_dot = gains.gamma * (v - qdd_d + jnp.where(ok, Fe[1:] * (lam_d / Fe1 - 1.0), th * (lam_d - Fe[0])))
    return F, A_hat_dot, th


def plane_nominal_law(pE: Array, vE: Array, ref_d: Array, gains: PlaneContactGains, m: Array, A: Array) -> Array:
    """The nominal hybrid force-motion controller (5.109)-(5.113) with the plane known: F (3,) [m/s^2]."""
    q, qd = pE[1:], vE[1:]
    v = ref_d[:, 2] + gains.kv * (ref_d[:, 1] - qd) + gains.kp * (ref_d[:, 0] - q)
    lam_d = gains.lam_d / m
    return jnp.stack([A @ v - lam_d, -v[0] - A[0] * lam_d, -v[1] - A[1] * lam_d])


def plane_z(pE_dot_q: Array, A_hat: Array, A: Array, gains: PlaneContactGains, ref_dot: Array) -> Array:
    """``z = A_hat - A + gamma e_dot`` (5.116)-(5.117); ``pE_dot_q`` = ``[p_E2_dot, p_E3_dot]``, ``ref_dot`` their references."""
    return manifold_error(A_hat, A, gains.gamma * (ref_dot - pE_dot_q))


class PlaneControllerState(NamedTuple):
    """State of :func:`plane_controller`: ``est`` (2,) is ``A_hat`` in contact mode and ``theta`` in free
    motion (so that the estimate ``theta = A_hat + beta`` is continuous across switches); ``mode``:
    0 approach, 1 contact, 2 lift-off/retreat; ``p_hold`` (3,) the retreat point; ``f_filt`` the filtered
    normal force [N] that drives the switching."""

    est: Array
    mode: Array
    p_hold: Array
    f_filt: Array


MODE_APPROACH, MODE_CONTACT, MODE_RETREAT = 0, 1, 2

# layout of the measured state the plane controller expects (see jaxaero.thesis.ch5.hexarotor_plant)
S_HX = slice(0, 12)
S_FBODY = slice(12, 15)
S_FN = 15
N_HX_MEAS = 16


def plane_controller(
    params: HexarotorParams,
    se3_gains: SE3Gains,
    ref: Callable[[jax.Array], jax.Array],
    gains: PlaneContactGains,
    *,
    control_dt: float,
    A_hat0: ArrayLike | Sequence[float] = (0.0, 0.0),
    sensor: str = "3dof",
    mode0: int = MODE_APPROACH,
    t_lift: float | None = None,
    form: str = "estimate",
    alloc_mode: str = "prioritized",
    moment_ff: bool = True,
    adapt: bool = True,
    A_known: Array | None = None,
    output: str = "rotors",
    ee_velocity: str = "com",
) -> Controller:
    """Hybrid force-motion controller of the hexarotor on an unknown plane, as a :class:`Controller`.

    Measured state ``y`` (16,): the hexarotor state (12,), the body-frame 3-DoF force reading (3,) and
    the 1-DoF normal reading (1,) (:func:`jaxaero.thesis.ch5.hexarotor_plant`); ``sensor`` picks which
    reading the law uses (``"3dof"`` or ``"1dof"``). Output: rotor speeds Omega (6,) [rad/s].

    Modes (hysteresis on the normal force, no chattering): approach (guarded move along the estimated
    normal at ``v_app``) -> contact when ``f_n > f_on``; contact -> approach when ``f_n < f_off``;
    contact -> retreat at ``t >= t_lift`` (position hold ``d_retreat`` back along the estimated normal,
    terminal). The I&I law runs in contact mode only; the estimate is frozen in free motion.

    Args:
      params: :class:`jaxaero.models.hexarotor.HexarotorParams` (the robot's own model; the plane is unknown).
      se3_gains: :class:`jaxaero.control.se3.SE3Gains` for the attitude loop (5.86)-(5.88) (Table 5.2).
      ref: ``ref(t) -> [q2d, q3d, phi_d, theta_d, psi_d]`` (5,) [m, m, rad...].
      gains: :class:`PlaneContactGains`. control_dt: period [s] (Euler step of the estimate).
      A_hat0: initial ``[A1_hat, A2_hat]``. mode0: initial mode. t_lift: lift-off time [s] or None.
      form: law form (:func:`plane_iandi_law`). alloc_mode: ``hexarotor.allocate`` mode.
      moment_ff: feed the contact moment forward from the force reading.
      adapt: False freezes the estimates; with ``A_known`` (2,) the nominal law (5.109)-(5.113) is used.
      output: ``"rotors"`` (rotor speeds through the allocation, the default) or ``"wrench"`` (the body
        wrench itself, the thesis's idealised actuation without rotor limits).
      ee_velocity: ``"com"`` (default: ``v_E = v_Q`` as in (5.100)) or ``"rigid"``
        (``v_Q + R (omega x r_e)``); identical for the ``"thesis"`` end effector.

    ``aux``: ``A_hat``, ``theta``, ``mode``, ``lam`` (measured/estimated lambda [N]), ``e`` (2,),
    ``e_dot`` (2,), ``F`` (3,), ``saturated`` (any rotor at a limit), ``singular`` (Euler singularity).
    """
    from jaxaero.control import se3 as se3mod  # noqa: PLC0415
    from jaxaero.models import hexarotor as hx  # noqa: PLC0415
    from jaxaero.models import rotations as rot  # noqa: PLC0415

    if sensor not in ("3dof", "1dof"):
        raise ValueError(f"sensor = {sensor!r} is invalid: must be '3dof' or '1dof'")
    if sensor == "1dof" and form == "ratio":
        raise ValueError("form = 'ratio' needs the 3-DoF sensor (sensor = '3dof')")
    if ee_velocity not in ("com", "rigid"):
        raise ValueError(f"ee_velocity = {ee_velocity!r} is invalid: must be 'com' or 'rigid'")
    if output not in ("rotors", "wrench"):
        raise ValueError(f"output = {output!r} is invalid: must be 'rotors' or 'wrench'")
    if mode0 not in (MODE_APPROACH, MODE_CONTACT, MODE_RETREAT):
        raise ValueError(f"mode0 = {mode0!r} is invalid: must be 0 (approach), 1 (contact) or 2 (retreat)")
    check_positive("plane_controller", "control_dt", control_dt)
    se3c = se3mod.fully_actuated_se3(params, se3_gains)
    m = params.m

    one_dof = sensor == "1dof"

    def to_A(th: Array) -> tuple[Array, Array]:
        """Estimate in the law's parameters -> plane slopes A: identity (3-DoF) or phi / sqrt(1 - |phi|^2)."""
        if not one_dof:
            return th, jnp.asarray(False)
        r2 = th @ th
        bad = r2 > 1.0 - 1e-6
        return th / jnp.sqrt(1.0 - jnp.where(bad, 1.0 - 1e-6, r2)), bad

    def from_A(A: Array) -> Array:
        return A / jnp.sqrt(1.0 + A @ A) if one_dof else A

    def init(x0: Array) -> PlaneControllerState:
        return PlaneControllerState(
            est=from_A(jnp.asarray(A_hat0, dtype=x0.dtype)),
            mode=jnp.asarray(mode0, jnp.int32),
            p_hold=jnp.zeros(3, x0.dtype),
            f_filt=jnp.zeros((), x0.dtype),
        )

    def update(t: Array, y: Array, cs: PlaneControllerState) -> tuple[Array, PlaneControllerState, dict[str, Any]]:
        x = y[S_HX]
        f_body, f_n = y[S_FBODY], y[S_FN]
        R = rot.euler_to_R(x[hx.ETA])
        pE, vE_rigid = hx.end_effector(x, params)
        # v_E = v_Q as in (5.100): the rigid-body term R (omega x r_e) vanishes once the attitude is held,
        # and feeding it back closes a fast loop omega -> v_E -> F -> lambda -> contact moment -> omega
        # that oscillates at the control rate with the Table 5.2 gains (seen in simulation).
        vE = x[hx.V] if ee_velocity == "com" else vE_rigid
        rd = derivatives(ref, t, 2)  # (5, 3)
        ref_q = rd[:2]
        ed = ref_q[:, 1] - vE[1:]
        beta = gains.gamma * ed

        # --- mode switching (hysteresis on the filtered normal force) and estimate continuity
        lift = jnp.asarray(False) if t_lift is None else (t >= t_lift)
        mode = cs.mode
        th_P = jnp.where(mode == MODE_CONTACT, cs.est + beta, cs.est)  # estimate in the law's parameters
        theta, bad_est = to_A(th_P)  # ... and as plane slopes
        a_f = jnp.minimum(control_dt / gains.tau_f, 1.0)
        f_filt = cs.f_filt + a_f * (f_n - cs.f_filt)
        to_contact = (mode == MODE_APPROACH) & (f_filt > gains.f_on)
        to_free = (mode == MODE_CONTACT) & (f_filt < gains.f_off)
        to_retreat = (mode != MODE_RETREAT) & lift
        new_mode = jnp.where(
            to_retreat, MODE_RETREAT, jnp.where(to_contact, MODE_CONTACT, jnp.where(to_free, MODE_APPROACH, mode))
        )
        n_hat = jnp.concatenate([jnp.ones(1, x.dtype), theta])
        nu = n_hat / jnp.linalg.norm(n_hat)
        p_hold = jnp.where(to_retreat, pE - gains.d_retreat * nu, cs.p_hold)

        # --- contact force in N and lambda [N]
        if one_dof:
            lam = f_n / jnp.linalg.norm(n_hat)
            f_world = -f_n * nu
            f_body = R.T @ f_world
        else:
            f_world = R @ f_body
            lam = -f_world[0]

        # --- contact law (5.114) with theta = A_hat + beta
        if A_known is not None:
            F_c = plane_nominal_law(pE, vE, ref_q, gains, m, jnp.asarray(A_known, x.dtype))
        else:
            F_c, _, _ = plane_iandi_law(pE, vE, lam, theta - beta, ref_q, gains, m, f_e=f_world, form=form)
        # --- free motion: guarded approach along nu, or position hold (retreat)
        a_app = gains.k_app * (gains.v_app * nu - vE)
        a_hold = gains.kp_free * (p_hold - pE) - gains.kv_free * vE
        F_free = -jnp.where(new_mode == MODE_RETREAT, a_hold, a_app)
        F = jnp.where(new_mode == MODE_CONTACT, F_c, F_free)

        # --- wrench: translational part from F (5.96), attitude from the SE(3) loop, contact moment ff
        n3 = rot.E3.astype(x.dtype)
        T = R.T @ (m * (F + params.g * n3))
        z3 = jnp.zeros(3, x.dtype)
        R_d = rot.euler_to_R(rd[2:, 0])
        omega_d = rot.euler_rate_matrix_inv(rd[2:, 0]) @ rd[2:, 1]
        tau = se3c(x, x[hx.P], x[hx.V], z3, R_d, omega_d, z3)[3:]
        if moment_ff and params.ee_model == "rigid":  # the "thesis" end effector exerts no contact moment
            in_c = new_mode == MODE_CONTACT
            tau = tau - jnp.where(in_c, 1.0, 0.0) * jnp.cross(params.r_e, f_body)
        wrench = jnp.concatenate([T, tau])
        Omega, sat, _ = hx.allocate(wrench, params, alloc_mode)
        # the realised specific force (after saturation) drives the estimate (see plane_iandi_law)
        T_real = hx.rotor_speeds_to_wrench(Omega, params)[:3] if output == "rotors" else T
        F_real = (R @ T_real) / m - params.g * n3

        # --- adaptation in the law's parameters
        P_hat = th_P - beta  # A_hat (3-DoF) or phi_hat (1-DoF)
        if A_known is not None or not adapt:
            P_dot = jnp.zeros(2, x.dtype)
        elif one_dof:
            # unit-normal parameters phi = A / |n|: q_ddot = -F_real[1:] - (f_n / m) phi, so
            # phi_hat_dot = -gamma (F_real[1:] + q_d_ddot + (f_n / m) (phi_hat + beta)) gives z_dot = -gamma f_n z / m
            P_dot = -gains.gamma * (F_real[1:] + ref_q[:, 2] + (f_n / m) * th_P)
        else:
            _, P_dot, _ = plane_iandi_law(
                pE,
                vE,
                lam,
                P_hat,
                ref_q,
                gains,
                m,
                f_e=f_world,
                form=form,
                F_real=F_real if form == "estimate" else None,
            )

        # --- estimate update (Euler over control_dt); representation follows the new mode
        P_next = P_hat + control_dt * P_dot
        est_next = jnp.where(new_mode == MODE_CONTACT, jnp.where(mode == MODE_CONTACT, P_next, th_P - beta), th_P)
        aux = dict(
            A_hat=theta - beta,
            theta=theta,
            est=th_P,
            mode=new_mode,
            lam=lam,
            f_filt=f_filt,
            e=ref_q[:, 0] - pE[1:],
            e_dot=ed,
            F=F,
            F_real=F_real,
            pE=pE,
            saturated=jnp.any(sat),
            singular=hx.is_singular(x) | bad_est,
        )
        u = Omega if output == "rotors" else wrench
        return u, PlaneControllerState(est=est_next, mode=new_mode, p_hold=p_hold, f_filt=f_filt), aux

    return Controller(init=init, update=update)
