"""Chapter 4 experiments as data: the outer-loop QSF flying the full 16-state SLS through a PX4-style
attitude loop.

The outer-loop QSF (4.24)-(4.29), computed by the QSFA on the 10-state model, runs at 50 Hz and returns
the force ``F`` of (4.14a); (4.13) maps it to a thrust vector (rotor drag at the current attitude
compensated) which :func:`jaxaero.control.px4.setpoint_from_force` turns into an attitude + thrust set
point for the PX4 attitude/rate cascade (:func:`jaxaero.control.px4.px4_attitude_controller`) at 250 Hz,
whose saturated actuator chain produces ``[ubar, tau]`` for the plant (Section 4.3.1). Gains: LQR with
``Q = blockdiag(10 I4, 10 I4, I2)``, ``R = 0.1 I3`` (Section 4.3.3), no integral action (as in the thesis).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Callable, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxaero import sim, trajectories

if TYPE_CHECKING:
    from jaxaero.control.px4 import PX4Gains
    from jaxaero.models.sls import SLSParams
    from jaxaero.sim import Controller


__all__ = ["OuterScenario", "stabilization", "tracking", "make_controller", "run", "metrics"]


@dataclasses.dataclass(frozen=True)
class OuterScenario:
    """A closed-loop experiment of Section 4.3: initial state, reference, horizon and the three rates."""

    name: str
    x0: Any
    reference: Callable
    t_final: float
    outer_dt: float = 0.02  # 50 Hz QSF (Section 4.3.2)
    inner_dt: float = 0.004  # 250 Hz attitude loop
    dt: float = 1e-3  # plant RK4 step
    psi_d: float = 0.0
    params: Any = None  # SLSParams (default Table 4.1)

    def plant_params(self) -> SLSParams:
        """The plant's :class:`~jaxaero.models.sls.SLSParams` (``params``, default Table 4.1)."""
        from jaxaero.models import sls  # noqa: PLC0415

        return sls.SLSParams.table_4_1() if self.params is None else self.params


def stabilization(
    p_L0: Sequence[float] = (1.0, 0.5, -0.6),
    setpoint: Sequence[float] = (0.0, 0.0, -0.3),
    t_final: Optional[float] = None,
) -> OuterScenario:
    """Set-point stabilisation (Fig. 4.1, 4.4): from rest at ``p_L0`` to ``setpoint``."""
    T = 15.0 if t_final is None else t_final
    x0 = jnp.zeros(16).at[0:3].set(jnp.asarray(p_L0, float))
    return OuterScenario("outer-loop stabilization", x0, trajectories.setpoint(setpoint), T)


def tracking(t_final: Optional[float] = None) -> OuterScenario:
    """The figure-8 (4.30) from rest at ``y_d(0)``."""
    T = 32.0 if t_final is None else t_final
    x0 = jnp.zeros(16).at[0:3].set(trajectories.figure8_outer(0.0))
    return OuterScenario("outer-loop figure-8 (4.30)", x0, trajectories.figure8_outer, T)


def make_controller(scn: OuterScenario, K: ArrayLike | None = None, gains: PX4Gains | None = None) -> Controller:
    """The multi-rate outer QSF + PX4 cascade (:func:`jaxaero.control.outer_loop.outer_qsf_px4`) as one
    :class:`jaxaero.sim.Controller` at ``inner_dt``."""
    from jaxaero.control import outer_loop, qsf  # noqa: PLC0415

    p = scn.plant_params()
    K = qsf.sls_outer_lqr_gain() if K is None else K
    return outer_loop.outer_qsf_px4(
        qsf.outer_loop_qsf(p, K),
        scn.reference,
        params=p,
        outer_dt=scn.outer_dt,
        inner_dt=scn.inner_dt,
        psi_d=scn.psi_d,
        gains=gains,
    )


def plant(scn: OuterScenario) -> Callable[[Any, Any, Any], jax.Array]:
    """Continuous-time plant ``f(t, x, u)``: the full 16-state SLS of the scenario, no disturbance."""
    from jaxaero.models import sls  # noqa: PLC0415

    p = scn.plant_params()
    return lambda t, x, u: sls.full_dynamics(x, u, p)


def run(scn: OuterScenario, K: ArrayLike | None = None) -> sim.Trajectory:
    """Roll out the outer QSF + PX4 cascade on the scenario (RK4 at ``dt``, the cascade every ``inner_dt``)."""
    ctrl = make_controller(scn, K)
    f = plant(scn)
    fn = lambda x0: sim.simulate(f, ctrl, x0, scn.t_final, scn.dt, control_dt=scn.inner_dt)
    return jax.jit(fn)(jnp.asarray(scn.x0))


def metrics(scn: OuterScenario, traj: sim.Trajectory, settle_fraction: float = 0.25) -> dict[str, Any]:
    """Peak / steady-state / RMS error of the load position, per axis."""
    e = np.asarray(traj.x[:, 0:3] - jax.vmap(scn.reference)(traj.t))
    tail = e[int((1 - settle_fraction) * e.shape[0]) :]
    return dict(
        peak=np.abs(e).max(0),
        steady=np.abs(tail).mean(0),
        rmse=np.sqrt((e**2).mean(0)),
        saturated_fraction=float(np.mean(np.asarray(traj.aux["saturated"]))),
        singular=bool(np.any(np.asarray(traj.aux["singular"]))),
        diverged=bool(traj.diverged),
    )
