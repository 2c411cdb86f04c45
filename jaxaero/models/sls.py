"""Quadrotor slung-load system (SLS, Section 2.1): the full 16-state model and the 10-state outer loop.

Bodies and frames
-----------------
Navigation frame N is NED (``n3`` points down), the body frame B of the quadrotor is
forward-right-down, ``R = R_z(psi) R_y(theta) R_x(phi)`` (:mod:`jaxaero.models.rotations`).

* quadrotor: mass ``m_Q``, inertia ``J = diag(J1, J2, J3)`` about its CoM ``p_Q``;
* rod: thin uniform rod of length ``L`` and mass ``m_C`` (inertia ``m_C L^2 / 12`` about its midpoint,
  none about its axis) hinged at ``p_Q`` by a universal joint;
* load: point mass ``m_L`` at the rod end ``p_L = p_Q + L q``.

The cable direction is ``q = R_n1(alpha) R_n2(beta) n3 = [s_beta, -s_alpha c_beta, c_alpha c_beta]``
(angles in N). Because the rod has no axial inertia, the universal joint transmits no torque to the
quadrotor: the attitude dynamics couple to the pendulum only through the thrust direction.

Full state ``x`` (16,) (slices in :data:`FULL`)::

    p_L (3) [m] | alpha, beta [rad] | eta = [phi, theta, psi] [rad] | v_L (3) [m/s] |
    gamma_alpha, gamma_beta [rad/s] | omega (3) [rad/s, in B]

with ``alpha_dot = gamma_alpha``, ``beta_dot = gamma_beta``, ``eta_dot = W(eta) omega`` (2.4).
Input ``u = [ubar, tau1, tau2, tau3]`` (thrust [N], body torque [N m]).

Outer-loop state ``x`` (10,) (slices in :data:`OUTER`)::

    p_Q (3) | alpha, beta | v_Q (3) | gamma_alpha, gamma_beta

(the thesis's (4.11) lists ``eta`` in this state, but also says ``x`` is in R^10: the attitude is not part of
it). Outer input ``F`` (3,) [N], see below.

Forces and torques
------------------
Force on the quadrotor CoM (2.3b), (2.16a): ``F_Q = -ubar R n3 - R D R^T v_Q - f_e`` plus gravity.
Torque on the body (2.3d), (2.16b) (the printed (2.16b) drops ``-omega x J omega``)::

    J omega_dot = tau - tau_e - A R^T v_Q - B omega - omega x J omega.

Derivation (not a transcription of (2.14)/(4.12), which have slips)
------------------------------------------------------------------
Lagrangian of the translational subsystem in ``(p_L, alpha, beta)`` with ``p_Q = p_L - L q``, rod
midpoint ``p_C = p_L - L q / 2``::

    T = 1/2 m_L |v_L|^2 + 1/2 m_Q |v_Q|^2 + 1/2 m_C |v_C|^2 + 1/2 (m_C L^2 / 12) |q_dot|^2
      = 1/2 M |v_L|^2 - a v_L . q_dot + 1/2 b |q_dot|^2,
    V = -g n3 . (m_L p_L + m_Q p_Q + m_C p_C),

    M = m_Q + m_L + m_C,   a = L (m_Q + m_C / 2),   b = L^2 (m_Q + m_C / 3).

The generalised force of ``F_Q`` (acting at ``p_Q``) is ``[F_Q, -L Jq^T F_Q]`` with
``Jq = [dq/dalpha, dq/dbeta]`` (orthogonal columns, ``|dq/dalpha| = c_beta``, ``|dq/dbeta| = 1``). The
Euler-Lagrange equations are

    M v_L_dot - a q_ddot = M g n3 + F_Q,       Jq^T (b q_ddot - a v_L_dot + a g n3 + L F_Q) = 0,

and eliminating ``v_L_dot`` (gravity cancels in the second one) gives the closed form used here::

    q_ddot     = -|q_dot|^2 q - k_q (I - q q^T) F_Q,
    v_L_dot    = g n3 + F_Q / M + (a / M) q_ddot,
    v_Q_dot    = g n3 + F_Q / M - c q_ddot,                              (c = L - a / M)
    gamma_alpha_dot =  2 t_beta gamma_alpha gamma_beta + k_q (c_alpha F_2 + s_alpha F_3) / c_beta,
    gamma_beta_dot  = -s_beta c_beta gamma_alpha^2 - k_q (dq/dbeta) . F_Q,

with ``k_q = (m_L + m_C / 2) / (L Delta)``, ``Delta = m_Q m_L + m_C (m_Q + m_L) / 3 + m_C^2 / 12``.
For ``m_C = 0`` this is ``k_q = 1 / (L m_Q)``, ``a / M = L m_Q / (m_Q + m_L)`` (the ``M0`` that (2.14)
should carry, cf. (4.18)) and ``v_L_dot = g n3 + q q^T F_Q / M - L m_Q/(m_Q + m_L) |q_dot|^2 q``.
Slips found in the print (all settled by the MuJoCo comparison in tests/models/test_sls.py):

* (2.14): ``M0 = (2 m_Q + m_L) / (2 (m_Q + m_L + m_C))`` has ``m_L`` where the rod mass belongs; the
  drift coefficient is ``a / M = (2 m_Q + m_C) L / (2 M)`` (``m_Q / (m_Q + m_L)`` for ``m_C = 0``), and
  with ``m_C > 0`` the load rows of ``d_f`` are ``(1/M - k_v) I + k_v q q^T`` (``k_v = a k_q / M``), not
  ``q q^T / M``: the massive rod carries shear.
* (2.14): drag enters the printed drift as ``+d_f R D R^T v_Q`` and ``+d_tau (A R^T v_Q + B omega)``;
  both oppose motion, so here they enter with a minus (as in (2.3b), (2.3d)).
* (2.15): load rows (2, 2) and (3, 3) print ``-s_a c_a c_b^2`` and ``s_a^2 c_b^2``; ``q q^T`` has
  ``s_a^2 c_b^2`` and ``c_a^2 c_b^2``. The ``gamma_alpha`` row has the sign of its ``F_2`` entry
  flipped (a +y push on the quadrotor increases alpha): it is ``k_q [0, c_a, s_a] / c_b``.
* (2.15)/(2.17): the printed ``d_f`` is the map of a force ``+f_e`` while (2.16a) applies ``-f_e``;
  here ``d_f`` carries the sign of (2.16a) (``d_f = -B_F``) and ``d_tau = [0; -J^-1]``.
* (2.16b) prints ``J omega_dot = J omega + tau - ...``; here it follows (2.3d), with the gyroscopic term
  ``-omega x J omega``. (4.11) lists eta in a 10-state x and repeats the
  ``v_Q`` row; (4.12) repeats a row of ``g_bar``.
* Units: Table 3.1 gives D in 1/s (the per-unit-mass drag of [123]) but (2.3b) uses it as a force
  coefficient (``m_Q v_Q_dot = ... - R D R^T v_Q``, so kg/s). (2.3b) is implemented as printed: the
  force is ``-R D R^T v_Q`` with the numbers of the table.

Rod mass. A rigid rod with mass transmits shear, so the tension is *not* along ``q`` and the printed
(2.5b)/(4.14b) ``m_L v_L_dot = -T q + (m_L + m_C) g n3`` is not right for ``m_C > 0``. Rod plus load
are a rigid body with mass ``m_L + m_C``, first moment ``S = L (m_L + m_C / 2)`` and moment of inertia
``I = L^2 (m_L + m_C / 3)`` about the hinge and none about ``q``; it is dynamically equivalent to a point
load ``m_L' = S^2 / I`` at ``L' = I / S`` (its centre of oscillation ``p_O = p_Q + L' q``) plus a mass
``m_L + m_C - m_L'`` lumped into the quadrotor (:func:`equivalent_point_load`). For that point the
physically right outer-loop equations are (4.14) with these masses::

    m_Q' v_Q_dot = m_Q' g n3 - F + T q,   m_L' p_O_ddot = m_L' g n3 - T q,   m_Q' = m_Q + m_L + m_C - m_L',

so ``p_O`` (not ``p_L``) is the flat output of the outer loop when ``m_C > 0``; for ``m_C = 0`` both
coincide and (4.14) holds as printed (with ``m_L g n3``).

Outer-loop input (sign choice). The thesis is inconsistent about the sign of the outer input ((4.11)
vs (4.13) vs (4.14a)). Here ``m_Q v_Q_dot = m_Q g n3 - F + T q`` (4.14a), i.e.
``F = ubar R n3 + R D R^T v_Q`` (:func:`outer_force`), so ``F ~ (m_Q + m_L + m_C) g n3`` at hover, and
``F_Q = -F - f_e`` is the force on the quadrotor. The outer model is exact: it is the translational
part of the full model with the attitude replaced by ``F`` (no approximation).

Control-affine form and singularities
-------------------------------------
``xdot = f(x) + g(x) u + d_f(x) f_e + d_tau(x) tau_e`` (2.17). The translational accelerations are
affine in ``F_Q``: ``[v_L_dot; gamma_dot] = a(x) + B_F(x) F_Q`` with ``B_F`` (5, 3) in closed form, so
``g[:, 0] = -B_F R n3``, ``d_f = -B_F`` (exact columns, no autodiff inside ``f``/``g``); drag goes into
``f`` through ``B_F (-R D R^T v_Q)``. The fields are singular at ``c_beta = 0`` (pendulum angles) and
``c_theta = 0`` (Euler angles, ``W``). ``cos`` of a floating-point number is never exactly zero, so the
fields stay finite but grow without bound near these points; :func:`singular` flags them (use it
in controllers/rollouts; ``sim.simulate`` also flags diverging states).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike, DTypeLike

from jaxaero._pytree import check_arg
from jaxaero.models import rotations as rot
from jaxaero.models.sls_mujoco import MJ_P, from_mujoco_acc, reference_mjcf, to_mujoco
from jaxaero.models.sls_params import FULL, OUTER, SLSParams

__all__ = [
    "SLSParams",
    "FULL",
    "OUTER",
    "full_vector_fields",
    "disturbance_fields",
    "full_dynamics",
    "outer_vector_fields",
    "outer_dynamics",
    "full_to_outer",
    "outer_force",
    "attitude_thrust_from_force",
    "load_direction",
    "load_direction_rate",
    "quad_position",
    "quad_velocity",
    "energy",
    "outer_energy",
    "power",
    "singular",
    "singularity_margin",
    "hover_input",
    "hover_force",
    "full_system",
    "outer_system",
    "equivalent_point_load",
    "oscillation_center",
    "reference_mjcf",
    "to_mujoco",
    "from_mujoco_acc",
    "MJ_P",
]


class _Consts(NamedTuple):
    m_Q: jax.Array
    m_L: jax.Array
    m_C: jax.Array
    M: jax.Array  # total mass
    a: jax.Array  # L (m_Q + m_C / 2)
    c: jax.Array  # L - a / M = L (m_L + m_C / 2) / M
    kq: jax.Array  # (m_L + m_C / 2) / (L Delta)
    L: jax.Array
    g: jax.Array
    J: jax.Array
    D: jax.Array
    A: jax.Array
    B: jax.Array


def _consts(p: SLSParams, dtype: DTypeLike) -> _Consts:
    f = lambda v: jnp.asarray(v, dtype=dtype)  # noqa: E731
    m_Q, m_L, m_C, L = f(p.m_Q), f(p.m_L), f(p.m_C), f(p.L)
    M = m_Q + m_L + m_C
    a = L * (m_Q + m_C / 2)
    delta = m_Q * m_L + m_C * (m_Q + m_L) / 3 + m_C * m_C / 12
    kq = (m_L + m_C / 2) / (L * delta)
    c = L * (m_L + m_C / 2) / M
    return _Consts(m_Q, m_L, m_C, M, a, c, kq, L, f(p.g), f(p.J), f(p.D), f(p.A), f(p.B))


def _dtype(x: jax.Array) -> np.dtype[Any]:
    return jnp.result_type(x, float)


# ----------------------------------------------------------------------------------------------
# kinematics


class _Pend(NamedTuple):
    q: jax.Array  # (3,) cable direction
    qa: jax.Array  # (3,) dq/dalpha, |qa| = c_beta
    qb: jax.Array  # (3,) dq/dbeta, |qb| = 1
    sa: jax.Array
    ca: jax.Array
    sb: jax.Array
    cb: jax.Array


def _pend(alpha: jax.Array, beta: jax.Array) -> _Pend:
    sa, ca, sb, cb = jnp.sin(alpha), jnp.cos(alpha), jnp.sin(beta), jnp.cos(beta)
    z = jnp.zeros_like(sa)
    q = jnp.stack([sb, -sa * cb, ca * cb])
    qa = jnp.stack([z, -ca * cb, -sa * cb])
    qb = jnp.stack([cb, sa * sb, -ca * sb])
    return _Pend(q, qa, qb, sa, ca, sb, cb)


def load_direction(x: jax.Array) -> jax.Array:
    """Unit cable direction ``q`` (3,) from quadrotor to load, from ``x[alpha], x[beta]`` (full or outer)."""
    return rot.pendulum_q(x[3], x[4])


def load_direction_rate(x: jax.Array) -> jax.Array:
    """``q_dot`` (3,) from the angles and ``gamma_alpha, gamma_beta`` of a full state (16,)."""
    pd = _pend(x[FULL.alpha], x[FULL.beta])
    return pd.qa * x[FULL.g_alpha] + pd.qb * x[FULL.g_beta]


def quad_position(x: jax.Array, p: SLSParams) -> jax.Array:
    """Quadrotor CoM ``p_Q = p_L - L q`` (3,) [m] of a full state (16,)."""
    return x[FULL.p_L] - jnp.asarray(p.L, _dtype(x)) * load_direction(x)


def quad_velocity(x: jax.Array, p: SLSParams) -> jax.Array:
    """Quadrotor velocity ``v_Q = v_L - L q_dot`` (3,) [m/s] of a full state (16,)."""
    return x[FULL.v_L] - jnp.asarray(p.L, _dtype(x)) * load_direction_rate(x)


def full_to_outer(x: jax.Array, p: SLSParams) -> jax.Array:
    """Map a full state (16,) to the outer-loop state (10,): ``p_Q = p_L - L q``, ``v_Q = v_L - L q_dot``."""
    return jnp.concatenate([quad_position(x, p), x[FULL.angles], quad_velocity(x, p), x[FULL.gammas]])


def _outer_qdot(xo: jax.Array, pd: _Pend) -> jax.Array:
    return pd.qa * xo[OUTER.g_alpha] + pd.qb * xo[OUTER.g_beta]


# ----------------------------------------------------------------------------------------------
# translational / pendulum subsystem (shared by the full and the outer model)


def _accel_terms(
    pd: _Pend, ga: jax.Array, gb: jax.Array, c: _Consts
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
    """Force-free accelerations and the (5, 3) map of the quadrotor force F_Q.

    Returns ``(vL0 (3,), gam0 (2,), Bv (3, 3), Bg (2, 3), qdd0 (3,))`` with
    ``v_L_dot = vL0 + Bv F_Q``, ``gamma_dot = gam0 + Bg F_Q``; ``qdd0 = -|q_dot|^2 q``.
    """
    q = pd.q
    qd2 = (pd.cb * ga) ** 2 + gb**2
    qdd0 = -qd2 * q
    n3 = jnp.zeros_like(q).at[2].set(c.g)
    vL0 = n3 + (c.a / c.M) * qdd0
    tb = pd.sb / pd.cb
    gam0 = jnp.stack([2 * tb * ga * gb, -pd.sb * pd.cb * ga * ga])
    # q_ddot = qdd0 - kq (I - q q^T) F_Q  ->  v_L_dot = ... + [(1/M - kv) I + kv q q^T] F_Q
    kv = c.a * c.kq / c.M
    Bv = (1 / c.M - kv) * jnp.eye(3, dtype=q.dtype) + kv * jnp.outer(q, q)
    z = jnp.zeros_like(pd.sa)
    row_a = (c.kq / pd.cb) * jnp.stack([z, pd.ca, pd.sa])  # -kq qa / c_beta^2
    row_b = -c.kq * pd.qb
    Bg = jnp.stack([row_a, row_b])
    return vL0, gam0, Bv, Bg, qdd0


# ----------------------------------------------------------------------------------------------
# full model (2.14)-(2.17), derived


def full_vector_fields(x: jax.Array, p: SLSParams) -> tuple[jax.Array, jax.Array]:
    """Control-affine fields of the full SLS model: ``xdot = f(x) + g(x) u`` ((2.14), derived; see module doc).

    Args:
      x: (16,) full state (layout :data:`FULL`).
      p: :class:`SLSParams`; rotor drag ``D, A, B`` enters the drift ``f``.
    Returns:
      ``f`` (16,) and ``g`` (16, 4) for ``u = [ubar [N], tau (3,) [N m]]``. ``g[:, 0]`` is the exact
      response to the thrust ``-ubar R n3`` (closed form), ``g[13:16, 1:4] = J^-1``.
    """
    check_arg("sls.full_vector_fields", "x", x, 16)
    c = _consts(p, _dtype(x))
    x = jnp.asarray(x, _dtype(x))
    pd = _pend(x[FULL.alpha], x[FULL.beta])
    ga, gb = x[FULL.g_alpha], x[FULL.g_beta]
    eta, om = x[FULL.eta], x[FULL.omega]
    R = rot.euler_to_R(eta)
    W = rot.euler_rate_matrix(eta)
    qdot = pd.qa * ga + pd.qb * gb
    vQ = x[FULL.v_L] - c.L * qdot
    vL0, gam0, Bv, Bg, _ = _accel_terms(pd, ga, gb, c)
    vb = R.T @ vQ  # v_Q in B
    F_drag = -R @ (c.D * vb)  # -R D R^T v_Q
    Jinv = 1 / c.J
    tau_drift = -(c.A @ vb) - c.B @ om - jnp.cross(om, c.J * om)
    f = jnp.concatenate([x[FULL.v_L], x[FULL.gammas], W @ om, vL0 + Bv @ F_drag, gam0 + Bg @ F_drag, Jinv * tau_drift])
    r3 = R[:, 2]
    g_thrust = jnp.concatenate([jnp.zeros(8, x.dtype), -(Bv @ r3), -(Bg @ r3), jnp.zeros(3, x.dtype)])
    g_tau = jnp.concatenate([jnp.zeros((13, 3), x.dtype), jnp.diag(Jinv)])
    g = jnp.concatenate([g_thrust[:, None], g_tau], axis=1)
    return f, g


def disturbance_fields(x: jax.Array, p: SLSParams) -> tuple[jax.Array, jax.Array]:
    """Disturbance fields of (2.17): ``xdot = f + g u + d_f f_e + d_tau tau_e``.

    ``f_e`` (3,) [N, in N] is applied to the quadrotor CoM as ``-f_e`` (2.16a), ``tau_e`` (3,) [N m, in B]
    to its body as ``-tau_e`` (2.16b). Returns ``d_f`` (16, 3) and ``d_tau`` (16, 3) (``= -J^-1`` rows).
    (The printed (2.15) d_f is the map of ``+f_e``; here d_f carries the sign of (2.16a).)
    """
    check_arg("sls.disturbance_fields", "x", x, 16)
    c = _consts(p, _dtype(x))
    x = jnp.asarray(x, _dtype(x))
    pd = _pend(x[FULL.alpha], x[FULL.beta])
    _, _, Bv, Bg, _ = _accel_terms(pd, x[FULL.g_alpha], x[FULL.g_beta], c)
    d_f = jnp.concatenate([jnp.zeros((8, 3), x.dtype), -Bv, -Bg, jnp.zeros((3, 3), x.dtype)])
    d_tau = jnp.concatenate([jnp.zeros((13, 3), x.dtype), -jnp.diag(1 / c.J)])
    return d_f, d_tau


def _accels_direct(pd: _Pend, ga: jax.Array, gb: jax.Array, FQ: jax.Array, c: _Consts) -> tuple[jax.Array, jax.Array]:
    """``(q_ddot, gamma_dot)`` for the quadrotor force ``F_Q`` without forming (3, 3) matrices (fast path)."""
    q = pd.q
    qd2 = (pd.cb * ga) ** 2 + gb**2
    qF = q @ FQ
    qdd = -qd2 * q - c.kq * (FQ - qF * q)
    gad = (2 * ga * gb * pd.sb + c.kq * (pd.ca * FQ[1] + pd.sa * FQ[2])) / pd.cb
    gbd = -pd.sb * pd.cb * ga * ga - c.kq * (pd.qb @ FQ)
    return qdd, jnp.stack([gad, gbd])


def full_dynamics(
    x: jax.Array, u: jax.Array, p: SLSParams, f_e: jax.Array | None = None, tau_e: jax.Array | None = None
) -> jax.Array:
    """Full SLS dynamics ``xdot`` (16,) for input ``u = [ubar, tau]`` (4,) and disturbances (2.17).

    Same equations as :func:`full_vector_fields` (tests check ``f + g u == full_dynamics``), evaluated
    directly with vector operations (no (16, 4) ``g``, no (3, 3) maps): the cheap path for simulation.
    ``f_e`` (3,) [N] acts on the quadrotor as ``-f_e`` (2.16a), ``tau_e`` (3,) [N m] as ``-tau_e`` (2.16b).
    """
    for name, v, n in (("x", x, 16), ("u", u, 4), ("f_e", f_e, 3), ("tau_e", tau_e, 3)):
        check_arg("sls.full_dynamics", name, v, n)
    dt = jnp.result_type(x, u, float)
    c = _consts(p, dt)
    x = jnp.asarray(x, dt)
    u = jnp.asarray(u, dt)
    pd = _pend(x[FULL.alpha], x[FULL.beta])
    ga, gb = x[FULL.g_alpha], x[FULL.g_beta]
    eta, om = x[FULL.eta], x[FULL.omega]
    R = rot.euler_to_R(eta)
    W = rot.euler_rate_matrix(eta)
    vL = x[FULL.v_L]
    vQ = vL - c.L * (pd.qa * ga + pd.qb * gb)
    vb = R.T @ vQ
    FQ = -(R[:, 2] * u[0] + R @ (c.D * vb))
    tau = u[1:4] - c.A @ vb - c.B @ om - jnp.cross(om, c.J * om)
    if f_e is not None:
        FQ = FQ - jnp.asarray(f_e, dt)
    if tau_e is not None:
        tau = tau - jnp.asarray(tau_e, dt)
    qdd, gam_dot = _accels_direct(pd, ga, gb, FQ, c)
    n3g = jnp.array([0.0, 0.0, 1.0], dt) * c.g
    vL_dot = n3g + FQ / c.M + (c.a / c.M) * qdd
    return jnp.concatenate([vL, x[FULL.gammas], W @ om, vL_dot, gam_dot, tau / c.J])


# ----------------------------------------------------------------------------------------------
# outer-loop model (4.11), derived


def _outer_terms(xo: jax.Array, c: _Consts) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    pd = _pend(xo[OUTER.alpha], xo[OUTER.beta])
    ga, gb = xo[OUTER.g_alpha], xo[OUTER.g_beta]
    _, gam0, _, Bg, qdd0 = _accel_terms(pd, ga, gb, c)
    n3 = jnp.zeros_like(pd.q).at[2].set(c.g)
    # v_Q_dot = g n3 + F_Q / M - c q_ddot,  q_ddot = qdd0 - kq (I - q q^T) F_Q
    vQ0 = n3 - c.c * qdd0
    ck = c.c * c.kq
    BvQ = (1 / c.M + ck) * jnp.eye(3, dtype=pd.q.dtype) - ck * jnp.outer(pd.q, pd.q)
    return vQ0, gam0, BvQ, Bg


def outer_vector_fields(x: jax.Array, p: SLSParams) -> tuple[jax.Array, jax.Array]:
    """Control-affine fields of the outer-loop model (4.11): ``xdot = f(x) + g(x) F``.

    Args:
      x: (10,) outer state ``[p_Q, alpha, beta, v_Q, gamma_alpha, gamma_beta]`` (:data:`OUTER`).
      p: :class:`SLSParams` (drag is inside ``F``, so ``D, A, B`` are not used).
    Returns:
      ``f`` (10,), ``g`` (10, 3). Input ``F`` (3,) [N in N] with ``m_Q v_Q_dot = m_Q g n3 - F + T q``
      (4.14a), ``F = ubar R n3 + R D R^T v_Q`` (:func:`outer_force`), ``F ~ (m_Q + m_L + m_C) g n3`` at
      hover. Exact translational part of the full model, rod mass included (see module doc).
    """
    check_arg("sls.outer_vector_fields", "x", x, 10)
    c = _consts(p, _dtype(x))
    x = jnp.asarray(x, _dtype(x))
    vQ0, gam0, BvQ, Bg = _outer_terms(x, c)
    f = jnp.concatenate([x[OUTER.v_Q], x[OUTER.gammas], vQ0, gam0])
    g = jnp.concatenate([jnp.zeros((5, 3), x.dtype), -BvQ, -Bg])
    return f, g


def outer_dynamics(x: jax.Array, F: jax.Array, p: SLSParams, f_e: jax.Array | None = None) -> jax.Array:
    """Outer-loop dynamics ``xdot`` (10,) for the force input ``F`` (3,) [N] (force on the quadrotor
    ``-F - f_e``); same equations as :func:`outer_vector_fields`, evaluated directly (fast path)."""
    for name, v, n in (("x", x, 10), ("F", F, 3), ("f_e", f_e, 3)):
        check_arg("sls.outer_dynamics", name, v, n)
    dt = jnp.result_type(x, F, float)
    c = _consts(p, dt)
    x = jnp.asarray(x, dt)
    FQ = -jnp.asarray(F, dt)
    if f_e is not None:
        FQ = FQ - jnp.asarray(f_e, dt)
    pd = _pend(x[OUTER.alpha], x[OUTER.beta])
    qdd, gam_dot = _accels_direct(pd, x[OUTER.g_alpha], x[OUTER.g_beta], FQ, c)
    vQ_dot = jnp.array([0.0, 0.0, 1.0], dt) * c.g + FQ / c.M - c.c * qdd
    return jnp.concatenate([x[OUTER.v_Q], x[OUTER.gammas], vQ_dot, gam_dot])


def outer_force(x: jax.Array, ubar: jax.Array, p: SLSParams) -> jax.Array:
    """The outer input realised by thrust ``ubar`` [N] at the attitude of the full state ``x`` (16,):
    ``F = ubar R n3 + R D R^T v_Q`` (3,) [N] (the sign of (4.14a); (4.13) prints the negative)."""
    c = _consts(p, _dtype(x))
    R = rot.euler_to_R(x[FULL.eta])
    vQ = quad_velocity(x, p)
    return R[:, 2] * ubar + R @ (c.D * (R.T @ vQ))


def attitude_thrust_from_force(
    F: jax.Array, psi: ArrayLike, v_Q: jax.Array, p: SLSParams, iterations: int = 4
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Invert (4.13) for a given yaw: ``(phi, theta, ubar)`` with ``ubar R n3 + R D R^T v_Q = F``.

    With drag the relation is implicit in ``(phi, theta)``; it is solved by Newton's method on
    ``[r1 . (F - d_x v_Q), r2 . (F - d_y v_Q)] = 0`` (``r_i`` the body axes in N) started from the
    drag-free solution ``R n3 = F / |F|`` (``iterations`` steps, quadratic convergence for
    ``|D v_Q| << |F|``). Then ``ubar = r3 . F - d_z r3 . v_Q``. ``phi`` is in ``[-pi/2, pi/2]``;
    ``F = 0`` (free fall) has no attitude and gives NaN-free but arbitrary angles.

    Args:
      F: (3,) outer-loop force [N] (:func:`outer_force` convention). psi: yaw [rad].
      v_Q: (3,) quadrotor velocity [m/s]. p: :class:`SLSParams`.
    Returns:
      ``(phi, theta, ubar)`` [rad, rad, N].
    """
    dt = jnp.result_type(F, psi, v_Q, float)
    c = _consts(p, dt)
    F = jnp.asarray(F, dt)
    v_Q = jnp.asarray(v_Q, dt)
    psi = jnp.asarray(psi, dt)

    def angles_from_dir(d: jax.Array) -> jax.Array:
        # Rz(psi)^T R n3 = [c_phi s_theta, -s_phi, c_phi c_theta]
        dz = rot.rot_z(psi).T @ d
        n = jnp.sqrt(jnp.sum(dz * dz) + jnp.finfo(dt).tiny)
        dz = dz / n
        phi = jnp.arctan2(-dz[1], jnp.sqrt(dz[0] ** 2 + dz[2] ** 2))
        theta = jnp.arctan2(dz[0], dz[2])
        return jnp.stack([phi, theta])

    def resid(pt: jax.Array) -> jax.Array:
        R = rot.euler_to_R(jnp.stack([pt[0], pt[1], psi]))
        return jnp.stack([R[:, 0] @ (F - c.D[0] * v_Q), R[:, 1] @ (F - c.D[1] * v_Q)])

    pt = angles_from_dir(F)
    for _ in range(iterations):
        Jr = jax.jacfwd(resid)(pt)
        r = resid(pt)
        det = Jr[0, 0] * Jr[1, 1] - Jr[0, 1] * Jr[1, 0]
        det = jnp.where(jnp.abs(det) > jnp.finfo(dt).tiny, det, jnp.finfo(dt).tiny)
        step = jnp.stack([Jr[1, 1] * r[0] - Jr[0, 1] * r[1], -Jr[1, 0] * r[0] + Jr[0, 0] * r[1]]) / det
        pt = pt - step
    R = rot.euler_to_R(jnp.stack([pt[0], pt[1], psi]))
    ubar = R[:, 2] @ F - c.D[2] * (R[:, 2] @ v_Q)
    return pt[0], pt[1], ubar


def full_system(
    p: SLSParams,
) -> tuple[Callable[[Any], jax.Array], Callable[[Any], jax.Array], Callable[[Any], jax.Array]]:
    """``(f, g, h)`` callables of the full model for the QSFA: ``f(x) (16,)``, ``g(x) (16, 4)`` and the flat
    output ``h(x) = [p_L, psi]`` (4,) of (3.32)."""
    return (
        lambda x: full_vector_fields(x, p)[0],
        lambda x: full_vector_fields(x, p)[1],
        lambda x: jnp.concatenate([x[FULL.p_L], x[FULL.psi][None]]),
    )


def outer_system(
    p: SLSParams, output: str = "load"
) -> tuple[Callable[[Any], jax.Array], Callable[[Any], jax.Array], Callable[[Any], Any]]:
    """``(f, g, h)`` callables of the outer-loop model: ``f(x) (10,)``, ``g(x) (10, 3)``, ``h(x) (3,)``.

    ``output="load"``: ``h = p_L = p_Q + L q`` (4.17), the flat output for ``m_C = 0``; with a rod mass its
    decoupling matrix has full rank 3 instead of the rank 1 of (4.19). ``output="oscillation"``:
    ``h = p_Q + L' q`` (:func:`equivalent_point_load`), the flat output with rank-1 structure for any m_C.
    """
    if output not in ("load", "oscillation"):
        raise ValueError(f"output = {output!r} is invalid: must be 'load' or 'oscillation'")
    ell = p.L if output == "load" else equivalent_point_load(p)[2]
    return (
        lambda x: outer_vector_fields(x, p)[0],
        lambda x: outer_vector_fields(x, p)[1],
        lambda x: x[OUTER.p_Q] + jnp.asarray(ell, _dtype(x)) * load_direction(x),
    )


def hover_input(p: SLSParams) -> jax.Array:
    """The full-model input ``[(m_Q + m_L + m_C) g, 0, 0, 0]`` (4,) that holds x = 0 in equilibrium."""
    return jnp.stack([jnp.asarray((p.m_Q + p.m_L + p.m_C) * p.g, float), 0.0, 0.0, 0.0])


def hover_force(p: SLSParams) -> jax.Array:
    """The outer-loop input ``F = (m_Q + m_L + m_C) g n3`` (3,) [N] of hover."""
    return jnp.stack([0.0, 0.0, jnp.asarray((p.m_Q + p.m_L + p.m_C) * p.g, float)])


# ----------------------------------------------------------------------------------------------
# energy, power, singularities, equivalent point load


def energy(x: jax.Array, p: SLSParams) -> jax.Array:
    """Total mechanical energy [J] of a full state (16,): kinetic (load, quadrotor, rod translation and
    rotation, quadrotor rotation ``1/2 omega^T J omega``) plus potential ``-g n3 . sum(m_i p_i)`` (NED)."""
    c = _consts(p, _dtype(x))
    qdot = load_direction_rate(x)
    vL = x[FULL.v_L]
    vQ = vL - c.L * qdot
    vC = vL - c.L / 2 * qdot
    om = x[FULL.omega]
    kin = (
        c.m_L * vL @ vL + c.m_Q * vQ @ vQ + c.m_C * vC @ vC + c.m_C * c.L**2 / 12 * qdot @ qdot + om @ (c.J * om)
    ) / 2
    q = load_direction(x)
    zL = x[FULL.p_L][2]
    zQ = zL - c.L * q[2]
    zC = zL - c.L / 2 * q[2]
    return kin - c.g * (c.m_L * zL + c.m_Q * zQ + c.m_C * zC)


def outer_energy(x: jax.Array, p: SLSParams) -> jax.Array:
    """Translational + pendulum mechanical energy [J] of an outer state (10,) (no quadrotor rotation)."""
    c = _consts(p, _dtype(x))
    pd = _pend(x[OUTER.alpha], x[OUTER.beta])
    qdot = _outer_qdot(x, pd)
    vQ = x[OUTER.v_Q]
    vL, vC = vQ + c.L * qdot, vQ + c.L / 2 * qdot
    kin = (c.m_L * vL @ vL + c.m_Q * vQ @ vQ + c.m_C * vC @ vC + c.m_C * c.L**2 / 12 * qdot @ qdot) / 2
    zQ = x[OUTER.p_Q][2]
    return kin - c.g * (c.m_Q * zQ + c.m_L * (zQ + c.L * pd.q[2]) + c.m_C * (zQ + c.L / 2 * pd.q[2]))


def power(
    x: jax.Array, u: jax.Array, p: SLSParams, f_e: jax.Array | None = None, tau_e: jax.Array | None = None
) -> jax.Array:
    """Power [W] of the non-conservative forces: ``F_Q . v_Q + omega . (tau - tau_e - A R^T v_Q - B omega)``
    with ``F_Q = -ubar R n3 - R D R^T v_Q - f_e``; ``d energy / dt`` along :func:`full_dynamics` equals it."""
    dt = jnp.result_type(x, u, float)
    c = _consts(p, dt)
    R = rot.euler_to_R(x[FULL.eta])
    vQ = quad_velocity(x, p)
    vb = R.T @ vQ
    FQ = -R @ (u[0] * jnp.zeros(3, dt).at[2].set(1.0) + c.D * vb)
    om = x[FULL.omega]
    tau = u[1:4] - c.A @ vb - c.B @ om
    if f_e is not None:
        FQ = FQ - f_e
    if tau_e is not None:
        tau = tau - tau_e
    return FQ @ vQ + om @ tau


def singularity_margin(x: jax.Array) -> jax.Array:
    """``min(|cos beta|, |cos theta|)`` of a full state (16,) (or ``|cos beta|`` of an outer state (10,)):
    the fields are singular where it is 0 (parametrisations of q and of the attitude)."""
    cb = jnp.abs(jnp.cos(x[4]))
    if x.shape[-1] == FULL.n:
        return jnp.minimum(cb, jnp.abs(jnp.cos(x[FULL.theta])))
    return cb


def singular(x: jax.Array, tol: float = 1e-3) -> jax.Array:
    """True where :func:`singularity_margin` is below ``tol`` (the fields are huge or meaningless there)."""
    return singularity_margin(x) < tol


def equivalent_point_load(p: SLSParams) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(m_Q', m_L', L')``: the point-load SLS dynamically equivalent to quadrotor + massive rod + load.

    Rod + load about the hinge: mass ``m_L + m_C``, first moment ``S = L (m_L + m_C / 2)``, inertia
    ``I = L^2 (m_L + m_C / 3)``. Equivalent: a point load ``m_L' = S^2 / I`` at ``L' = I / S`` (the
    centre of oscillation) and ``m_Q' = m_Q + m_L + m_C - m_L'``. Equal to ``(m_Q, m_L, L)`` for m_C = 0.
    """
    S = p.L * (p.m_L + p.m_C / 2)
    I = p.L**2 * (p.m_L + p.m_C / 3)
    mL = S * S / I
    return p.m_Q + p.m_L + p.m_C - mL, mL, I / S


def oscillation_center(x: jax.Array, p: SLSParams) -> jax.Array:
    """Centre of oscillation ``p_O = p_Q + L' q`` (3,) of a full state: the flat output of the outer loop
    for ``m_C > 0`` (equals ``p_L`` when ``m_C = 0``). See :func:`equivalent_point_load`."""
    _, _, Le = equivalent_point_load(p)
    return quad_position(x, p) + jnp.asarray(Le, _dtype(x)) * load_direction(x)
