"""Hexarotor free motion (Section 5.5, Fig. 5.10-5.11, Tables 5.1-5.2) as data plus a runner.

From ``p_Q = 0, eta = 0`` (at rest) to the set point ``p_Q = (1, 2, 3) m`` (NED: 3 m *below* the start),
``eta = (0.1, 0.2, 0.3) rad`` with the fully actuated SE(3) controller (5.85*)-(5.88) and the Table 5.2
gains. The controller's wrench goes through the 6x6 allocation with rotor-speed saturation
(``jaxaero.models.hexarotor.allocate``) and the plant is driven by the rotor speeds, so the rollout
shows what the rotors must do. With the default Tarot 680 layout (alpha0 = 30 deg) the initial step
asks for more lateral force and yaw moment than the rotors can give, so the allocation saturates at the
start; ``"prioritized"`` (default) keeps thrust and moment and shortens the lateral force.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from jaxaero import sim
from jaxaero.control import se3
from jaxaero.models import hexarotor as hx
from jaxaero.models import rotations as rot

__all__ = ["HexarotorFreeScenario", "fig_5_10", "make_controller", "run", "metrics"]


@dataclasses.dataclass(frozen=True)
class HexarotorFreeScenario:
    """The free-motion experiment: params, gains, initial state, set point, horizon and rates.

    Attributes:
      params: :class:`~jaxaero.models.hexarotor.HexarotorParams` (Table 5.1 + our rotor layout).
      gains: :class:`~jaxaero.control.se3.SE3Gains` (Table 5.2).
      x0: (12,) initial state.
      p_d: (3,) desired position [m] (N, NED). eta_d: (3,) desired ZYX Euler angles [rad].
      t_final: horizon [s]. dt: plant step [s] (RK4). control_dt: controller period [s].
      allocation: ``"prioritized"`` or ``"clip"`` (see ``hexarotor.allocate``).
    """

    params: Any
    gains: Any
    x0: Any
    p_d: Any
    eta_d: Any
    t_final: float = 15.0
    dt: float = 1e-3
    control_dt: float = 1e-3
    allocation: str = "prioritized"


def fig_5_10(**overrides: Any) -> HexarotorFreeScenario:
    """The scenario of Fig. 5.10-5.11 (Tables 5.1-5.2). Keyword overrides replace fields.

    The 1 kHz control rate is our choice (not stated in the thesis): the rate loop K_omega / J = 500 1/s
    needs a period well below 4 ms under a zero-order hold.
    """
    f = jnp.result_type(float)
    sc = HexarotorFreeScenario(
        params=hx.HexarotorParams.tarot680(),
        gains=se3.SE3Gains.table_5_2(),
        x0=hx.make_state(),
        p_d=jnp.array([1.0, 2.0, 3.0], f),
        eta_d=jnp.array([0.1, 0.2, 0.3], f),
    )
    return dataclasses.replace(sc, **overrides)


def make_controller(sc: HexarotorFreeScenario) -> sim.Controller:
    """SE(3) set-point controller + allocation as a :class:`jaxaero.sim.Controller`.

    Output: rotor speeds (6,) [rad/s]. ``aux``: ``wrench_cmd`` (6,), ``wrench`` (6,) realised,
    ``saturated`` (6,), ``scales`` (2,), ``e_p`` (3,), ``e_R`` (3,), ``singular`` ().
    """
    ctrl = se3.fully_actuated_se3(sc.params, sc.gains)
    R_d = rot.euler_to_R(sc.eta_d)

    def update(t: ArrayLike, x: jax.Array, cs: jax.Array) -> tuple[jax.Array, jax.Array, dict[str, Any]]:
        z = jnp.zeros(3, x.dtype)
        w_cmd = ctrl(x, sc.p_d.astype(x.dtype), z, z, R_d.astype(x.dtype), z, z)
        Omega, sat, scales = hx.allocate(w_cmd, sc.params, sc.allocation)
        err = se3.se3_errors(x, sc.p_d.astype(x.dtype), z, R_d.astype(x.dtype), z)
        aux = dict(
            wrench_cmd=w_cmd,
            wrench=hx.rotor_speeds_to_wrench(Omega, sc.params),
            saturated=sat,
            scales=scales,
            e_p=err.e_p,
            e_R=err.e_R,
            singular=hx.is_singular(x),
        )
        return Omega, cs, aux

    return sim.Controller(init=lambda x0: (), update=update)


def run(sc: HexarotorFreeScenario | None = None) -> sim.Trajectory:
    """Roll the scenario out with :func:`jaxaero.sim.simulate` (RK4 plant driven by rotor speeds)."""
    sc = fig_5_10() if sc is None else sc

    def plant(t: ArrayLike, x: jax.Array, Omega: jax.Array) -> jax.Array:
        return hx.rotor_dynamics(x, Omega, sc.params)

    return sim.simulate(plant, make_controller(sc), sc.x0, sc.t_final, sc.dt, control_dt=sc.control_dt)


def metrics(sc: HexarotorFreeScenario, traj: sim.Trajectory) -> dict:
    """Summary numbers: final errors, max rotor speed, time saturated, and fitted decay rate.

    ``decay_rate`` [1/s] is the least-squares slope of ``-log |e|`` (``|e| = ||[e_p, e_R]||``) through the
    local maxima of ``|e|`` after t = 1 s (the envelope of the underdamped position loop; (5.89) with
    Table 5.2 predicts 0.8 1/s), or through all samples after 1 s when there are fewer than 2 maxima.
    A positive, well-defined rate is the exponential convergence.
    """
    import numpy as np  # noqa: PLC0415

    t = np.asarray(traj.t)
    e = np.linalg.norm(np.concatenate([np.asarray(traj.aux["e_p"]), np.asarray(traj.aux["e_R"])], 1), axis=1)
    Om = np.asarray(traj.u)
    sat_any = np.asarray(traj.aux["saturated"]).any(axis=1)
    peaks = [i for i in range(1, len(e) - 1) if e[i] > e[i - 1] and e[i] >= e[i + 1] and t[i] > 1.0]
    idx = np.array(peaks) if len(peaks) >= 2 else np.nonzero(t > 1.0)[0]
    idx = idx[e[idx] > 0]
    rate = float(-np.polyfit(t[idx], np.log(e[idx]), 1)[0]) if len(idx) >= 2 else float("nan")
    xf = np.asarray(traj.x_final)
    R_d = np.asarray(rot.euler_to_R(sc.eta_d))
    R_f = np.asarray(rot.euler_to_R(jnp.asarray(xf[3:6])))
    return dict(
        final_pos_err=float(np.linalg.norm(xf[:3] - np.asarray(sc.p_d))),
        final_att_err=float(np.linalg.norm(0.5 * (R_d.T @ R_f - R_f.T @ R_d)[[2, 0, 1], [1, 2, 0]])),
        max_Omega=float(Om.max()),
        min_Omega=float(Om.min()),
        Omega_max=float(np.asarray(sc.params.Omega_max)),
        time_saturated=float(sat_any.sum() * sc.control_dt),
        last_saturated=float(t[sat_any].max()) if sat_any.any() else 0.0,
        decay_rate=rate,
        diverged=bool(np.asarray(traj.diverged)),
    )
