"""Lumped drag (2.3b), (2.3d) against RotorS per-rotor drag (2.26b)-(2.26c): at hover and along a
trajectory of the MJX plant."""

from __future__ import annotations

from typing import Any, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["lumped_vs_per_rotor_drag", "drag_along_trajectory"]


def lumped_vs_per_rotor_drag(
    speeds: Sequence[float] = (1.0, 2.0, 5.0), params: Any = None, rotors: Any = None, m_total: Optional[float] = None
) -> dict:
    """Drag wrench on the drone: lumped model (2.3b), (2.3d) against RotorS per-rotor drag (2.26b)-(2.26c).

    For level hover (all rotors at the hover speed) and steady horizontal air velocity ``v`` along
    b1 and b2 (relative to the air), and for body rates about each axis, return a dict of
    ``name -> (lumped (3,), per_rotor (3,))`` forces [N] / torques [N m].

    Closed forms at equal rotor speeds Omega_h (rotor plane through the CoM, ``sum l_i = 0``):
    per-rotor drag force ``-4 Omega_h C_D (I - b3 b3^T) v_A`` (an equivalent D_eq = 4 Omega_h C_D on
    both horizontal axes, against the lumped D = diag(0.49, 0.24, 0) kg/s); no drag moment from
    translation (lumped: ``-A R^T v``); roll/pitch rates give no drag (lumped ``B`` = 0.9 N m s), a yaw
    rate gives ``-Omega_h C_D sum |l_i|^2 r`` (lumped ``B_33`` = 0.01).
    """
    from jaxaero.models import rotors as RM  # noqa: PLC0415
    from jaxaero.models import sls  # noqa: PLC0415

    p = sls.SLSParams.table_3_1() if params is None else params
    rp = RM.RotorParams.iris(C_D=0.000175, C_R=1e-6) if rotors is None else rotors
    M = float(p.m_Q + p.m_L + p.m_C) if m_total is None else m_total
    Om = jnp.full(4, np.sqrt(M * float(p.g) / (4 * float(rp.C_T))))
    D, A, B = jnp.asarray(p.D), jnp.asarray(p.A), jnp.asarray(p.B)
    out = {"Omega_hover": float(Om[0]), "D_eq": 4 * float(Om[0]) * float(rp.C_D), "D_lumped": np.asarray(D)}
    R, z3 = jnp.eye(3), jnp.zeros(3)
    F0, tau0 = RM.rotor_wrench(Om, z3, z3, R, z3, rp)  # thrust and rotor torques only
    for s in speeds:
        for ax, name in ((0, "b1"), (1, "b2")):
            v = jnp.zeros(3).at[ax].set(s)
            F, tau = RM.rotor_wrench(Om, v, z3, R, z3, rp)
            out[f"force_v{name}={s}"] = (np.asarray(-D * v), np.asarray(F - F0))
            out[f"torque_v{name}={s}"] = (np.asarray(-A @ v), np.asarray(tau - tau0))
    for ax, name in ((0, "p"), (1, "q"), (2, "r")):
        w = jnp.zeros(3).at[ax].set(1.0)
        _, tau = RM.rotor_wrench(Om, z3, w, R, z3, rp)
        out[f"torque_{name}=1"] = (np.asarray(-B @ w), np.asarray(tau - tau0))
    return out


def drag_along_trajectory(plant: Any, xs: jax.Array, params: Any = None) -> dict:
    """Per-rotor drag (what the MJX plant applies) against the lumped drag (what the QSF compensates),
    along a trajectory of plant states ``xs (N, 21)``.

    Per-rotor: (2.26b)-(2.26c) with each rotor's speed from the plant state and its air velocity with
    the plant's wind (time-invariant wind assumed here). Lumped: ``-R D R^T v_Q`` and
    ``-A R^T v_Q - B omega`` of (2.3b), (2.3d) with the design model's ``D, A, B`` (default Table 3.1).

    Returns a dict of ``(N, 3)`` arrays: ``F_rotor``, ``F_lumped`` (N frame, [N]), ``tau_rotor``,
    ``tau_lumped`` (B frame, [N m]).
    """
    from jaxaero.models import rotors as RM  # noqa: PLC0415
    from jaxaero.models import sls  # noqa: PLC0415
    from jaxaero.models.mjx.statemap import quat_to_R  # noqa: PLC0415

    p = sls.SLSParams.table_3_1() if params is None else params
    rp = plant.rotors
    D, A, B = jnp.asarray(p.D), jnp.asarray(p.A), jnp.asarray(p.B)
    vW = jnp.asarray(plant.wind(0.0))
    arm = RM.arm_positions(rp)

    def one(x):
        qpos, qvel, Om = plant.split(x)
        R = quat_to_R(qpos[3:7])
        vQ, w = qvel[0:3], qvel[3:6]
        parts = RM.rotor_forces(Om, RM.rotor_air_velocity(R, vQ, w, vW.astype(x.dtype), rp), rp)
        F_rot = R @ jnp.sum(parts["drag"], axis=0)
        tau_rot = jnp.sum(jnp.cross(arm, parts["drag"]) + parts["rolling"], axis=0)
        vb = R.T @ (vQ - vW)
        return dict(F_rotor=F_rot, F_lumped=-R @ (D * vb), tau_rotor=tau_rot, tau_lumped=-A @ vb - B @ w)

    return jax.vmap(one)(jnp.asarray(xs))
