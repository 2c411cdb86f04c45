"""The slung-load outer loop through a PX4-style attitude loop (Chapter 4, Section 4.3.1).

The outer-loop QSF (4.24)-(4.29) on the 10-state model returns the force ``F`` of (4.14a) that the
quadrotor should apply; (4.13), ``u_bar R n3 + R D R^T v_Q = F`` (rotor drag compensated), turns it
into a thrust vector, and :func:`jaxaero.control.px4.setpoint_from_force` into an attitude and
normalised-thrust set point for :func:`jaxaero.control.px4.attitude_loop`.
:func:`outer_qsf_px4` composes the two with :func:`jaxaero.control.cascade.cascade`: one controller
for the full 16-state plant (or, with ``measure``, for any plant whose state maps to it).

Two readings of (4.13) are offered, since the attitude ``R`` appears on both sides:

* ``thrust="current"``: ``R`` is the measured attitude at every inner period, the outer force is held
  between outer updates (the thesis's implementation: the drag term uses the current attitude);
* ``thrust="implicit"``: (4.13) is solved for the attitude at each outer update by Newton's method
  (:func:`jaxaero.models.sls.attitude_thrust_from_force`, yaw ``psi_d``), and the attitude set point
  is held.
"""

from __future__ import annotations

from typing import Callable, Optional, TYPE_CHECKING

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from jaxaero import sim
from jaxaero.control import cascade, px4
from jaxaero.models import rotations as rot
from jaxaero.models import sls

if TYPE_CHECKING:
    from jaxaero.control.px4 import AttitudeSetpoint
    from jaxaero.control.qsf import TrackingQSF


__all__ = ["force_setpoint_map", "implicit_force_setpoint", "outer_qsf_px4", "THRUST_MAPS"]

THRUST_MAPS = ("current", "implicit")


def force_setpoint_map(
    params: sls.SLSParams, chain: px4.QuadRotorChain, psi_d: float = 0.0, p_meas: Optional[sls.SLSParams] = None
) -> Callable[[ArrayLike, jax.Array, jax.Array], AttitudeSetpoint]:
    """``(t, y, F) -> AttitudeSetpoint`` by (4.13) at the attitude of the 16-state ``y``.

    ``D`` is the design model's lumped rotor drag (``params``); the quadrotor velocity ``v_Q`` is read
    from ``y`` with ``p_meas`` (default ``params``; a study passes the sample's true cable length).
    """
    pm = params if p_meas is None else p_meas
    D = jnp.asarray(params.D)

    def setpoint(t: ArrayLike, y: jax.Array, F: jax.Array) -> AttitudeSetpoint:
        R = rot.euler_to_R(y[5:8])
        vQ = sls.quad_velocity(y, pm)
        thrust_vec = F - R @ (D.astype(y.dtype) * (R.T @ vQ))  # (4.13): u_bar R n3 = F - R D R^T v_Q
        return px4.setpoint_from_force(-thrust_vec, psi_d, chain)

    return setpoint


def implicit_force_setpoint(
    params: sls.SLSParams, chain: px4.QuadRotorChain, psi_d: float = 0.0
) -> Callable[[jax.Array, jax.Array, ArrayLike], AttitudeSetpoint]:
    """``(F, y, t) -> AttitudeSetpoint`` solving (4.13) for the attitude (an ``output_map`` of
    :meth:`jaxaero.control.qsf.TrackingQSF.controller`)."""

    def setpoint(F: jax.Array, y: jax.Array, t: ArrayLike) -> AttitudeSetpoint:
        vQ = sls.quad_velocity(y, params)
        phi, theta, ub = sls.attitude_thrust_from_force(F, psi_d, vQ, params)
        return px4.euler_setpoint(jnp.stack([phi, theta, jnp.full_like(phi, psi_d)]), ub / chain.scaling()[0])

    return setpoint


def outer_qsf_px4(
    outer_qsf: TrackingQSF,
    reference: Callable[[jax.Array], jax.Array],
    *,
    params: sls.SLSParams,
    p_meas: Optional[sls.SLSParams] = None,
    outer_dt: float = 0.02,
    inner_dt: float = 0.004,
    psi_d: float = 0.0,
    gains: Optional[px4.PX4Gains] = None,
    chain: Optional[px4.QuadRotorChain] = None,
    thrust: str = "current",
    measure: Optional[Callable[[jax.Array], jax.Array]] = None,
) -> sim.Controller:
    """The Chapter 4 cascade: ``outer_qsf`` at ``outer_dt`` -> (4.13) -> PX4 attitude loop at ``inner_dt``.

    Args:
      outer_qsf: a :class:`jaxaero.control.qsf.TrackingQSF` of the outer-loop model
        (:func:`jaxaero.control.qsf.outer_loop_qsf`) designed on ``params``.
      reference: ``t -> p_L,d (3,)`` [m].
      params: the design model (its rotor drag ``D`` is compensated); ``p_meas``: the model used to map
        the measured 16-state to the 10-state outer state (default ``params``).
      outer_dt, inner_dt: 50 Hz and 250 Hz by default (Section 4.3.2).
      psi_d: the yaw set point [rad]. gains, chain: the PX4 loop's (defaults: PX4 v1.13, 3DR Iris).
      thrust: ``"current"`` or ``"implicit"`` (see the module docstring).
      measure: optional map from the plant's state to the analytic 16-state (e.g. the MJX plant's
        ``to_analytic``).

    Returns:
      A ``sim.Controller`` to simulate with ``control_dt = inner_dt``; ``aux`` holds the PX4 loop's
      diagnostics, ``setpoint`` (the held outer output: the force ``F`` (3,) for ``"current"``, the
      attitude set point for ``"implicit"``) and ``singular``.
    """
    if thrust not in THRUST_MAPS:
        raise ValueError(f"thrust = {thrust!r} is invalid: must be one of {THRUST_MAPS}")
    cascade.rate_ratio(outer_dt, inner_dt)
    pm = params if p_meas is None else p_meas
    chain = px4.QuadRotorChain() if chain is None else chain
    to_outer = lambda y: sls.full_to_outer(y, pm)  # noqa: E731
    inner = px4.attitude_loop(gains=gains, chain=chain, dt=inner_dt, eta_slice=slice(5, 8), omega_slice=slice(13, 16))
    if thrust == "current":
        outer = outer_qsf.controller(reference, outer_dt, state_map=to_outer)
        inner = cascade.with_setpoint_map(inner, force_setpoint_map(params, chain, psi_d, pm))
    else:
        outer = outer_qsf.controller(
            reference, outer_dt, state_map=to_outer, output_map=implicit_force_setpoint(params, chain, psi_d)
        )
    return cascade.cascade(outer, inner, outer_dt=outer_dt, inner_dt=inner_dt, measure=measure)
