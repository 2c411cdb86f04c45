"""The SITL scenarios as data: :class:`SITLScenario`, :data:`SCENARIOS`, their references, MJX plant and
initial state (see :mod:`jaxaero.thesis.sitl` for the choices behind them)."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Optional, Sequence

import jax
import jax.numpy as jnp

__all__ = [
    "SITLScenario",
    "SCENARIOS",
    "NOISE_STD",
    "P0_FEASIBLE",
    "P0_FAR",
    "scenario",
    "make_plant",
    "initial_state",
    "figure8_reference",
    "setpoint_reference",
]


def setpoint_reference(y: Sequence[float]) -> Callable:
    yv = jnp.asarray(y, jnp.result_type(float))
    return lambda t: yv + 0.0 * t


def figure8_reference() -> Callable:
    """The figure-8 (3.52) (``jaxaero.trajectories.figure8_sls``)."""
    from jaxaero.trajectories import figure8_sls  # noqa: PLC0415

    return figure8_sls


@dataclasses.dataclass(frozen=True)
class SITLScenario:
    """One SITL experiment (data only).

    Attributes:
      name, figure: identifiers; controller: ``"QSF_0" | "QSF_1" | "QSF_2" | "outer"``.
      p0: (3,) initial load position [m] (everything else at rest, hanging load, level, yaw 0),
        or ``None`` to start on the reference.
      reference: ``"setpoint"`` (with ``y_d``) or ``"figure8"`` (3.52).
      y_d: set point ``[p_L (3), psi]``.
      wind: (3,) wind velocity in N [m/s]; C_D, C_R: rotor drag / rolling-moment constants.
      t_final: horizon [s]; plant_dt: MJX step [s]; outer_dt: QSF period [s]; inner_dt: attitude-loop
        period [s] (outer controller only).
      noise_std: optional std of additive white Gaussian noise on the MJX state the controller sees, a
        scalar or (21,) (:data:`NOISE_STD`), resampled every control period; delay_steps: input delay in
        control periods (the input computed at period k is applied at period k + delay_steps).
      drag_design: the lumped drag the QSF compensates (QSF_0/QSF_1; QSF_2 designs without drag):
        ``"table_3_1"`` (the thesis' D, A, B) or ``"rotor_fit"`` (:func:`rotor_fit_design_params`: the
        lumped model that equals the per-rotor drag of the plant at hover; the default, see there).
      integral: QSF_0's integral design: ``"thesis"`` (the Section 3.2 LQR ``K`` with ``K_sigma = [2, 2,
        0.5, 0.5]``) or ``"lqr"`` (``K, K_sigma`` from one LQR on the chains augmented with the
        integrators, :func:`jaxaero.control.qsf.sls_full_lqr_integral_gain`) or ``"preset"`` (the thesis
        gains with the integrator state started at ``sigma(0) = P e(0)`` instead of 0, so the slow integral
        mode is not excited by the set-point step: :func:`integral_preset_ratios`).
      outer_q12: outer-loop LQR weight on the p_L1, p_L2 chains (:func:`jaxaero.control.qsf.sls_outer_lqr_gain`;
        10 = Section 4.3.3, fastest closed-loop pole 9.95 rad/s; 1 gives 3.0 rad/s).
    """

    name: str
    figure: str
    controller: str
    p0: Optional[tuple] = (1.0, -1.0, -9.0)
    reference: str = "setpoint"
    y_d: tuple = (0.0, 0.0, -10.0, 0.0)
    wind: tuple = (0.0, 0.0, 0.0)
    C_D: float = 0.000175
    C_R: float = 1e-6
    t_final: float = 10.0
    plant_dt: float = 0.002
    outer_dt: float = 0.02
    inner_dt: float = 0.004
    noise_std: Any = None
    delay_steps: int = 0
    drag_design: str = "rotor_fit"
    integral: str = "thesis"
    outer_q12: float = 10.0

    def ref(self) -> Callable:
        return figure8_reference() if self.reference == "figure8" else setpoint_reference(self.y_d)


#: feasible start of the set-point studies: 1 m off in n1 and n2, 0.2 m below the set point (see the
#: module docstring: from 1 m below, the first QSF_0 output asks 23.5 N of the 20 N the rotors give)
P0_FEASIBLE = (1.0, -1.0, -9.8)
#: a start 1 m off in every axis, where the first outputs saturate the rotors (kept to show the saturation)
P0_FAR = (1.0, -1.0, -9.0)

#: state-noise std on the 21-state MJX plant state (the controller's measurement): p_Q 1 cm, quaternion
#: components 2.5e-3 (about 5 mrad of attitude), rod joint angles 5 mrad, v_Q 2 cm/s, body rates 0.01 rad/s,
#: joint rates 0.02 rad/s, rotor speeds 0 (not measured by the QSF). White at the 50 Hz control rate;
#: roughly a motion-capture/EKF grade estimate (the thesis' SITL fed Gazebo's ground truth, no noise).
NOISE_STD = (0.01,) * 3 + (2.5e-3,) * 4 + (5e-3,) * 2 + (0.02,) * 3 + (0.01,) * 3 + (0.02,) * 2 + (0.0,) * 4

SCENARIOS = {
    s.name: s
    for s in [
        SITLScenario("stab_qsf0", "3.13-3.14", "QSF_0", p0=P0_FEASIBLE),
        SITLScenario("stab_qsf0_lqr", "3.13-3.14", "QSF_0", p0=P0_FEASIBLE, integral="lqr"),
        SITLScenario("stab_qsf1", "3.13-3.14", "QSF_1", p0=P0_FEASIBLE),
        SITLScenario("stab_qsf0_far", "3.13-3.14", "QSF_0", p0=P0_FAR),
        SITLScenario("stab_qsf0_table31", "3.13-3.14", "QSF_0", p0=P0_FEASIBLE, drag_design="table_3_1"),
        SITLScenario("wind_qsf0", "3.15", "QSF_0", p0=P0_FEASIBLE, wind=(0.0, 5.0, 0.0), t_final=30.0),
        SITLScenario(
            "wind_qsf0_lqr", "3.15", "QSF_0", p0=P0_FEASIBLE, wind=(0.0, 5.0, 0.0), t_final=30.0, integral="lqr"
        ),
        SITLScenario("wind_qsf1", "3.15", "QSF_1", p0=P0_FEASIBLE, wind=(0.0, 5.0, 0.0), t_final=30.0),
        SITLScenario("fig8_qsf0", "3.16-3.18", "QSF_0", p0=None, reference="figure8", t_final=32.0),
        SITLScenario("fig8_qsf0_lqr", "3.16-3.18", "QSF_0", p0=None, reference="figure8", t_final=32.0, integral="lqr"),
        SITLScenario(
            "fig8_qsf0_table31",
            "3.16-3.18",
            "QSF_0",
            p0=None,
            reference="figure8",
            t_final=32.0,
            drag_design="table_3_1",
        ),
        SITLScenario("fig8_qsf2", "3.19", "QSF_2", p0=None, reference="figure8", t_final=32.0),
        # robustness: the integrator preset, state noise and input delay, all with the thesis gains
        SITLScenario("stab_qsf0_preset", "3.13-3.14", "QSF_0", p0=P0_FEASIBLE, integral="preset"),
        SITLScenario(
            "wind_qsf0_preset", "3.15", "QSF_0", p0=P0_FEASIBLE, wind=(0.0, 5.0, 0.0), t_final=30.0, integral="preset"
        ),
        SITLScenario("stab_qsf0_noise", "3.13-3.14", "QSF_0", p0=P0_FEASIBLE, noise_std=NOISE_STD),
        SITLScenario(
            "fig8_qsf0_noise", "3.16-3.18", "QSF_0", p0=None, reference="figure8", t_final=32.0, noise_std=NOISE_STD
        ),
        SITLScenario("stab_qsf0_delay1", "3.13-3.14", "QSF_0", p0=P0_FEASIBLE, delay_steps=1),
        SITLScenario(
            "fig8_qsf0_delay1", "3.16-3.18", "QSF_0", p0=None, reference="figure8", t_final=32.0, delay_steps=1
        ),
        SITLScenario(
            "fig8_qsf0_delay2", "3.16-3.18", "QSF_0", p0=None, reference="figure8", t_final=32.0, delay_steps=2
        ),
        SITLScenario("outer_stab", "4.1-4.2", "outer", p0=P0_FEASIBLE, y_d=(0.0, 0.0, -10.0, 0.0)),
        SITLScenario("outer_stab_q1", "4.1-4.2", "outer", p0=P0_FEASIBLE, y_d=(0.0, 0.0, -10.0, 0.0), outer_q12=1.0),
    ]
}


def scenario(name: str, **changes: Any) -> SITLScenario:
    """A scenario of :data:`SCENARIOS` with fields replaced (e.g. a shorter ``t_final``)."""
    if name not in SCENARIOS:
        raise ValueError(f"scenario name = {name!r} is invalid: must be one of {sorted(SCENARIOS)}")
    return dataclasses.replace(SCENARIOS[name], **changes)


def make_plant(scn: SITLScenario) -> Any:
    """The MJX plant of a scenario: Gazebo bodies, Iris rotors with ``C_D``/``C_R``, PX4 actuation, wind."""
    from jaxaero.models.mjx import plant as P  # noqa: PLC0415

    from jaxaero.models import rotors  # noqa: PLC0415

    return P.MJXSLSPlant(
        P.SLSBodyParams.gazebo(),
        rotors.RotorParams.iris(C_D=scn.C_D, C_R=scn.C_R),
        actuation="px4",
        wind=jnp.asarray(scn.wind, float),
        dt=scn.plant_dt,
    )


def initial_state(scn: SITLScenario, plant: Any) -> jax.Array:
    """The MJX initial state of a scenario: level, load hanging at rest relative to the drone, rotors at
    hover speed; at ``p0`` at rest, or (``p0 = None``) on the reference with its velocity ``y_d'(0)``
    (for the figure-8 ``y_d''(0) = 0``, so a level hover moving at ``y_d'(0)`` is on the reference up to
    its jerk of 0.18 m/s^3, and the QSF starts without the 1.7 m/s velocity error a start at rest would give).
    """
    from jaxaero.trajectories import derivatives  # noqa: PLC0415

    xa0 = jnp.zeros(16)
    if scn.p0 is None:
        yd = derivatives(scn.ref(), 0.0, 1)
        xa0 = xa0.at[0:3].set(yd[:3, 0]).at[7].set(yd[3, 0]).at[8:11].set(yd[:3, 1])
    else:
        xa0 = xa0.at[0:3].set(jnp.asarray(scn.p0, float))
    return plant.from_analytic(xa0)
