"""The SITL studies of Sections 3.3 and 4.3.1 as data, run on the MJX multibody plant.

The thesis validated its controllers in PX4-SITL/Gazebo: a multibody SLS (Section 2.3.3) with RotorS
per-rotor drag, wind, the PX4 mixer and rotor-speed limit, controller sampling (offboard QSF at 50 Hz,
PX4 attitude loop at 250 Hz) with zero-order hold. Here the same chain runs in MuJoCo MJX
(:class:`jaxaero.models.mjx.plant.MJXSLSPlant`); controllers are designed on the analytic model
(Table 3.1) and see the MJX state through the state map, so the plant/model mismatch (rod and load
inertia, per-rotor against lumped drag, mixer rounding, motor lag, sampling) is what they must tolerate.

Scenarios (:data:`SCENARIOS`; NED, so ``p_3 = -10`` is 10 m up). Set-point studies start at rest at
``P0_FEASIBLE = [1, -1, -9.8]`` (load hanging, level, rotors at hover speed), the figure-8 on the
reference with its velocity; reference ``y_d = [0, 0, -10, 0]`` or the figure-8 (3.52).

=========================  ==================================================  ===========
name                       controller                                          figure
=========================  ==================================================  ===========
``stab_qsf0``              QSF_0, K_sigma = [2, 2, 0.5, 0.5] (``_lqr``: augmented LQR)  3.13-3.14
``stab_qsf1``              QSF_1                                               3.13-3.14
``stab_qsf0_far``          QSF_0 from [1, -1, -9] (saturates)                  3.13-3.14
``wind_qsf0/_lqr, qsf1``   as above, 5 m/s wind along n2                       3.15
``fig8_qsf0/_lqr``         QSF_0 on the figure-8                               3.16-3.18
``fig8_qsf2``              QSF_2 (no drag compensation, no integral)           3.19
``*_table31``              QSF_0 designed on Table 3.1's lumped D, A, B        (diverges)
``outer_stab(_q1)``        outer-loop QSF at 50 Hz + PX4 attitude loop 250 Hz  4.1-4.2
                           (``_q1``: outer LQR weight q12 = 1 instead of 10)
``*_preset``               QSF_0 with the integrator preset (thesis gains)     3.13-3.15
``*_noise``                QSF_0 with state noise :data:`NOISE_STD`            3.13-3.18
``*_delay1/2``             QSF_0 with 1 / 2 control periods of input delay     3.13-3.18
=========================  ==================================================  ===========

Choices the thesis leaves open, and why:

* Start. The thesis starts the QSF at t = 55 s / 138 s from "a position away from the set point" that
  PX4's position controller reached, and says the inputs stay unsaturated (Fig. 3.14). The Gazebo Iris
  has ``4 C_T C_Omega^2 = 20 N`` of thrust for 17.4 N of weight; 1 m below the set point the first
  QSF_0 output asks 23.5 N (the z chain's LQR gain asks 3.2 m/s^2 up), so the rotors saturate and the
  exact-linearising QSF loses its premise (``stab_qsf0_far``). 0.2 m below asks 18.9 N (972 rad/s of
  1000) and the horizontal 1 m offsets add almost nothing at t = 0, so we start there.
* Figure-8: ``y_d''(0) = 0``, so a level hover moving at ``y_d'(0)`` is on the reference up to its
  jerk (a start at rest would be 1.7 m/s off).
* Drag design. Table 3.1's lumped model has ``B = diag(0.9, 0.9, 0.01)`` N m s of roll/pitch damping;
  per-rotor RotorS drag of rotors in the CoM plane has none, so a QSF that cancels ``-B omega`` adds
  ``+B omega`` (``B_11 / J_1 = 30 1/s``) and the runs designed on Table 3.1 diverge within a second
  (``*_table31``). The default design (``drag_design="rotor_fit"``) is the lumped model fitted to the
  plant's per-rotor drag at hover (:func:`rotor_fit_design_params`).
* Design masses: Table 3.1 with the rod mass lumped into the drone (:func:`_design_params`, 1.81 kg in
  all) against the Gazebo bodies (1.77 kg): a 0.39 N thrust surplus that only integral action removes.
* Rates: full QSF at 50 Hz (offboard); outer-loop QSF at 50 Hz with the PX4 attitude loop
  (:func:`jaxaero.control.px4.px4_attitude_controller`) at 250 Hz; MJX RK4 at 2 ms; drag C_D =
  0.000175 and C_R = 1e-6 on in every scenario (Gazebo's rotors always have drag).

Results: ``jaxaero reproduce sitl`` (:func:`run_all`, :func:`markdown_table`) and
``jaxaero reproduce sitl --robustness`` (:func:`run_robustness`: preset, noise, delay); the
tables and their discussion are in ``docs/results/mjx.md``.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero import sim
from jaxaero.thesis.constants import check_variant

__all__ = [
    "SITLScenario",
    "SCENARIOS",
    "scenario",
    "make_plant",
    "full_qsf_controller",
    "outer_qsf_controller",
    "run",
    "run_full_batch",
    "metrics",
    "hexarotor_push",
    "settling_time",
    "initial_state",
    "lumped_vs_per_rotor_drag",
    "drag_along_trajectory",
    "figure8_reference",
    "setpoint_reference",
    "P0_FEASIBLE",
    "P0_FAR",
]


def setpoint_reference(y):
    y = jnp.asarray(y, jnp.result_type(float))
    return lambda t: y + 0.0 * t


def figure8_reference():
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
#: the start of the previous session's runs (1 m off in every axis), kept to show the saturation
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


def scenario(name: str, **changes) -> SITLScenario:
    """A scenario of :data:`SCENARIOS` with fields replaced (e.g. a shorter ``t_final``)."""
    if name not in SCENARIOS:
        raise ValueError(f"scenario name = {name!r} is invalid: must be one of {sorted(SCENARIOS)}")
    return dataclasses.replace(SCENARIOS[name], **changes)


def make_plant(scn: SITLScenario):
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


# ----------------------------------------------------------------------------------------------
# controllers


def _design_params():
    """The design model of the QSFs: Table 3.1 with the rod mass lumped into the drone (m_C = 0).

    With ``m_C > 0`` the load position p_L is not a flat output (see ``jaxaero.models.sls``: the
    centre of oscillation is), and the QSFA finds other structures; the thesis designs on p_L, i.e.
    on the point-load model. So ``m_Q = 1.6 + 0.05 kg``, ``m_C = 0``: the total mass (hover thrust)
    is unchanged, the pendulum inertia differs from the Gazebo plant, which is model error the QSF
    must tolerate, as in the thesis' SITL.
    """
    import dataclasses  # noqa: PLC0415

    from jaxaero.models import sls  # noqa: PLC0415

    t = sls.SLSParams.table_3_1()
    return dataclasses.replace(t, m_Q=float(t.m_Q) + float(t.m_C), m_C=0.0)


def rotor_fit_design_params(rotors=None, params=None):
    """The design model of :func:`_design_params` with the lumped drag (2.3b), (2.3d) replaced by the one
    that equals RotorS per-rotor drag at hover (all rotors at Omega_h, rotor plane through the CoM):
    ``D = 4 Omega_h C_D [1, 1, 0]`` kg/s, ``A = 0`` (no drag moment from translation),
    ``B = diag(0, 0, Omega_h C_D sum |l_i|^2)`` (no roll/pitch damping; yaw-rate drag only).

    Table 3.1's ``B = diag(0.9, 0.9, 0.01)`` N m s has no counterpart in the per-rotor model, and a QSF
    that cancels it adds ``+B omega`` to a plant without that damping (``B_11 / J_1 = 30 1/s``): the
    SITL runs designed on Table 3.1 diverge within 1 s (docs/results/mjx.md).
    """
    import dataclasses  # noqa: PLC0415

    from jaxaero.models import rotors as RM  # noqa: PLC0415

    p = _design_params() if params is None else params
    rp = RM.RotorParams.iris() if rotors is None else rotors
    M = float(p.m_Q + p.m_L + p.m_C)
    Om = np.sqrt(M * float(p.g) / (4 * float(rp.C_T)))
    arm = np.asarray(RM.arm_positions(rp))
    d = 4 * Om * float(rp.C_D)
    b3 = Om * float(rp.C_D) * float(np.sum(arm[:, 0] ** 2 + arm[:, 1] ** 2))
    return dataclasses.replace(p, D=np.array([d, d, 0.0]), A=np.zeros((3, 3)), B=np.diag([0.0, 0.0, b3]))


def _full_gain(ctrl):
    """The Section 3.2 LQR gain on the QSF's chains (Q = 100 on the first three, 1 on the rest, R = 0.1)."""
    from jaxaero.control import qsf  # noqa: PLC0415

    if list(ctrl.rho) == [6, 6, 2, 2]:
        return qsf.sls_full_lqr_gain()
    A, B = qsf.brunovsky(ctrl.rho)
    q = []
    for r in ctrl.rho:
        q += [100.0 if (r > 2 and k < 3) else 1.0 for k in range(r)]
    return qsf._lqr(A, B, np.diag(q), 0.1 * np.eye(len(ctrl.rho)))


def full_qsf_controller(variant: str, reference: Callable, control_dt: float, params=None):
    """QSF_0 (integral + drag), QSF_1 (drag) or QSF_2 (neither) of Section 3.2, on the analytic 16-state.

    Gains: the Section 3.2 LQR ``K`` and ``K_sigma = [2, 2, 0.5, 0.5]``; design model Table 3.1.
    """
    from jaxaero.control import qsf  # noqa: PLC0415

    check_variant(variant)
    p = _design_params() if params is None else params
    drag = variant != "QSF_2"
    Ks = jnp.array(K_SIGMA_QSF0) if variant == "QSF_0" else None
    try:
        ctrl = qsf.full_system_qsf(p, qsf.sls_full_lqr_gain(), Ks, drag=drag)
    except ValueError:
        # the QSFA found chain lengths other than (6, 6, 2, 2): redo the Section 3.2 LQR on them
        # (the QSFA result is cached per parameter set, so these rebuilds are cheap)
        tmp = None
        for nz in (12, 14, 10, 16, 8):
            try:
                tmp = qsf.full_system_qsf(p, np.zeros((4, nz)), None, drag=drag)
                break
            except ValueError:
                continue
        if tmp is None:
            raise
        ctrl = qsf.full_system_qsf(p, _full_gain(tmp), Ks, drag=drag)
    return ctrl, ctrl.controller(reference, control_dt)


def outer_qsf_controller(reference: Callable, plant, outer_dt: float, inner_dt: float, params=None, gains=None, K=None):
    """Outer-loop QSF (4.24)-(4.29) at ``outer_dt`` + PX4 attitude loop at ``inner_dt``, on the MJX state.

    :func:`jaxaero.control.outer_loop.outer_qsf_px4` with ``measure = plant.to_analytic``: the outer QSF
    sees ``full_to_outer(to_analytic(y))`` and returns the force ``F``, which (4.13) solved for the
    attitude (``thrust="implicit"``, ``psi_d = 0``) turns into an attitude set point held between outer
    updates; the PX4 v1.13 mc_att_control + mc_rate_control loop (``gains`` a
    :class:`jaxaero.control.px4.PX4Gains`) with the plant's rotor chain tracks it. Design model:
    :func:`_design_params` (``params`` overrides). ``K``: the outer LQR gain (default
    :func:`jaxaero.control.qsf.sls_outer_lqr_gain`, Section 4.3.3). Returns ``(outer QSF, controller)``.
    """
    from jaxaero.control import outer_loop, px4, qsf  # noqa: PLC0415

    p = _design_params() if params is None else params
    K = qsf.sls_outer_lqr_gain() if K is None else K
    oq = qsf.outer_loop_qsf(p, K)
    ref3 = lambda t: reference(t)[:3]  # noqa: E731
    chain = px4.QuadRotorChain.from_rotor_params(plant.rotors)
    ctrl = outer_loop.outer_qsf_px4(
        oq,
        ref3,
        params=p,
        outer_dt=outer_dt,
        inner_dt=inner_dt,
        gains=gains,
        chain=chain,
        thrust="implicit",
        measure=lambda y: plant.to_analytic(y)[0],
    )
    return oq, ctrl


# ----------------------------------------------------------------------------------------------
# running and metrics


def initial_state(scn: SITLScenario, plant):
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


def run(scn: SITLScenario, key=None):
    """Run a scenario on MJX. Returns ``(traj, xa, info)``: the :class:`jaxaero.sim.Trajectory` (21-state),
    the analytic 16-states ``xa (N, 16)`` and a dict with the plant, reference and controller object."""
    plant = make_plant(scn)
    x0 = initial_state(scn, plant)
    ref = scn.ref()
    if scn.controller == "outer":
        from jaxaero.control import qsf  # noqa: PLC0415

        ctrl_obj, c = outer_qsf_controller(
            ref, plant, scn.outer_dt, scn.inner_dt, K=qsf.sls_outer_lqr_gain(q12=scn.outer_q12)
        )
        cdt = scn.inner_dt
    else:
        ctrl_obj, c0 = full_qsf_controller(scn.controller, ref, scn.outer_dt)
        c = plant.analytic_controller(c0)
        cdt = scn.outer_dt
    noise = None if scn.noise_std is None else scn.noise_std
    key = jax.random.PRNGKey(0) if key is None else key
    fn = jax.jit(
        lambda x0: sim.simulate(
            plant.discrete,
            c,
            x0,
            scn.t_final,
            scn.plant_dt,
            control_dt=cdt,
            noise_std=noise,
            key=key,
            delay_steps=scn.delay_steps,
            u0=jnp.zeros(4).at[0].set(plant.total_mass() * 9.81),
        )
    )
    traj = fn(x0)
    xa = jax.vmap(lambda x: plant.to_analytic(x)[0])(traj.x)
    return traj, xa, dict(plant=plant, reference=ref, controller=ctrl_obj)


from jaxaero.thesis.constants import K_SIGMA_STAB as K_SIGMA_QSF0  # noqa: E402


def _chain_closed_loop(k, ks):
    """Closed loop of one error chain ``y^(r) = -k z~ - ks sigma``, ``sigma' = z~_1``: the (r+1, r+1)
    matrix on ``[z~ (r), sigma]`` (the block of :meth:`jaxaero.control.qsf.TrackingQSF.closed_loop_matrix`)."""
    k = np.asarray(k, float)
    r = k.size
    A = np.zeros((r + 1, r + 1))
    A[: r - 1, 1:r] = np.eye(r - 1)
    A[r - 1, :r] = -k
    A[r - 1, r] = -float(ks)
    A[r, 0] = 1.0
    return A


def integral_preset_ratios(K=None, K_sigma=K_SIGMA_QSF0, orders=(6, 6, 2, 2)):
    """``P (4,)``: the integrator preset ``sigma_i(0) = P_i e_i(0)`` that leaves the slowest mode of each
    integral-augmented error chain unexcited by a start at rest with position error ``e(0)``.

    With ``sigma(0) = 0`` and no disturbance, ``sigma`` returns to 0, so ``int_0^inf e dt = 0``: the error
    must change sign and undo the area it built on the way in (about ``e(0) K_2 / K_1 = 2.9 s`` times
    ``e(0)`` for the Section 3.2 gain), and with ``K_sigma = [2, 2, 0.5, 0.5]`` it does so through the
    slowest closed-loop pole (-0.080 rad/s on the p_L1/p_L2 chains). The preset sets ``sigma(0)`` so that
    the left eigenvector ``w`` of that pole is orthogonal to the initial state (``w . [z~(0), sigma(0)] =
    0`` with ``z~(0) = [e(0), 0, ..., 0]`` at rest): the response is then made of the fast modes only.
    A disturbance still drives ``sigma`` at the integral's own rate. ``K`` default: Section 3.2 LQR gain.
    """
    import scipy.linalg  # noqa: PLC0415

    from jaxaero.control import qsf  # noqa: PLC0415

    K = np.asarray(qsf.sls_full_lqr_gain() if K is None else K, float)
    offs = np.concatenate([[0], np.cumsum(orders)]).astype(int)
    P = np.zeros(len(orders))
    for i, r in enumerate(orders):
        if float(K_sigma[i]) == 0.0:
            continue
        A = _chain_closed_loop(K[i, offs[i] : offs[i] + r], K_sigma[i])
        ev, W = scipy.linalg.eig(A, left=True, right=False)
        j = int(np.argmin(np.abs(ev.real)))
        if abs(ev[j].imag) > 1e-9:
            raise ValueError(f"chain {i}: the slowest mode is oscillatory ({ev[j]}); no real preset")
        w = W[:, j].real
        P[i] = -w[0] / w[-1]
    return P


def _delayed(ctrl: sim.Controller, delay, n_max: int, u0) -> sim.Controller:
    """``ctrl`` with its output delayed by ``delay`` control periods (traced, ``0 <= delay <= n_max``;
    the same as :func:`jaxaero.sim.simulate`'s ``delay_steps``, but as data so delays can be vmapped)."""

    def init(x0):
        return ctrl.init(x0), jnp.broadcast_to(jnp.asarray(u0, jnp.asarray(x0).dtype), (n_max, jnp.size(u0)))

    def update(t, y, cs):
        ics, buf = cs
        u, ics, aux = ctrl.update(t, y, ics)
        full = jnp.concatenate([u[None], buf], axis=0)  # full[d] = output of d periods ago
        return full[delay], (ics, full[:-1]), aux

    return sim.Controller(init, update)


def run_full_batch(scns, key=None):
    """Run full-QSF scenarios that share a design model in one compiled, vmapped program.

    QSF_0 and QSF_1 share the design model with drag (QSF_1 = QSF_0 with ``K_sigma = 0``, exactly: the
    integral states are integrated but multiplied by 0), and differ from each other, and across
    scenarios, only in data: initial state, ``K_sigma``, the integrator's initial value (``"preset"``),
    wind, reference (``ref(t) = s figure8(t) + (1 - s) y_d`` with ``s`` in {0, 1}), state-noise std and
    input delay (a delay buffer as long as the batch's largest delay). QSF_2 (drag-free design) needs a
    batch of its own. All scenarios of a batch must share ``t_final``, the rates and the rotor constants.
    All share the noise key, so noisy scenarios see the same noise sequence.

    Returns a list of ``(traj, xa, info)`` as :func:`run`.
    """
    from jaxaero.control import qsf  # noqa: PLC0415
    from jaxaero.trajectories import figure8_sls  # noqa: PLC0415

    s0 = scns[0]
    design = s0.controller != "QSF_2"
    for s in scns:
        if s.controller not in ("QSF_0", "QSF_1", "QSF_2") or (s.controller != "QSF_2") != design:
            raise ValueError(f"scenario {s.name!r}: a batch needs one design model (QSF_0/QSF_1 or QSF_2)")
        if (s.t_final, s.plant_dt, s.outer_dt, s.C_D, s.C_R, s.drag_design) != (
            s0.t_final,
            s0.plant_dt,
            s0.outer_dt,
            s0.C_D,
            s0.C_R,
            s0.drag_design,
        ):
            raise ValueError(
                f"scenario {s.name!r}: t_final, rates, rotor constants and drag design must match the batch's"
            )
        if s.integral not in ("thesis", "lqr", "preset"):
            raise ValueError(
                f"scenario {s.name!r}: integral = {s.integral!r} is invalid: must be 'thesis', 'lqr' or 'preset'"
            )
    p = _design_params() if s0.drag_design == "table_3_1" else rotor_fit_design_params(make_plant(s0).rotors)
    K = jnp.asarray(qsf.sls_full_lqr_gain())
    K_lqr, Ks_lqr = (jnp.asarray(a) for a in qsf.sls_full_lqr_integral_gain())
    P_preset = integral_preset_ratios(np.asarray(K), K_SIGMA_QSF0)
    qsf.full_system_qsf(p, K, jnp.zeros(4), drag=design)  # concrete QSFA run (cached) before tracing
    plant = make_plant(s0)
    X0 = jnp.stack([initial_state(s, plant) for s in scns])

    def gains(s):
        if s.controller == "QSF_0" and s.integral == "lqr":
            return K_lqr, Ks_lqr
        return K, jnp.asarray(K_SIGMA_QSF0 if s.controller == "QSF_0" else (0.0,) * 4, float)

    def sigma0(s):
        # preset from the initial position error at rest (z~(0) = [e(0), 0, ...]; see integral_preset_ratios)
        if s.controller != "QSF_0" or s.integral != "preset" or s.p0 is None:
            return np.zeros(4)
        e0 = np.concatenate([np.asarray(s.p0, float) - np.asarray(s.y_d[:3], float), [0.0]])
        return P_preset * e0

    KK = jnp.stack([gains(s)[0] for s in scns])
    KS = jnp.stack([gains(s)[1] for s in scns])
    SG0 = jnp.asarray(np.stack([sigma0(s) for s in scns]))
    W = jnp.stack([jnp.asarray(s.wind, float) for s in scns])
    S8 = jnp.asarray([1.0 if s.reference == "figure8" else 0.0 for s in scns])
    YD = jnp.stack([jnp.asarray(s.y_d, float) for s in scns])
    any_noise = any(s.noise_std is not None for s in scns)
    NS = jnp.stack(
        [jnp.broadcast_to(jnp.asarray(0.0 if s.noise_std is None else s.noise_std, float), (plant.nx,)) for s in scns]
    )
    n_delay = max(int(s.delay_steps) for s in scns)
    DL = jnp.asarray([int(s.delay_steps) for s in scns])
    u0 = jnp.zeros(4).at[0].set(plant.total_mass() * 9.81)
    key = jax.random.PRNGKey(0) if key is None else key

    def one(x0, Kv, ks, sg0, w, s8, yd, ns, dl):
        ctrl = qsf.full_system_qsf(p, Kv, ks, drag=design)
        ref = lambda t: s8 * figure8_sls(t) + (1.0 - s8) * yd  # noqa: E731
        pl = plant.with_wind(w)
        c_qsf = pl.analytic_controller(ctrl.controller(ref, s0.outer_dt))
        c = sim.Controller(lambda x0_: jnp.asarray(sg0, jnp.asarray(x0_).dtype) + c_qsf.init(x0_), c_qsf.update)
        if n_delay > 0:
            c = _delayed(c, dl, n_delay, u0)
        return sim.simulate(
            pl.discrete,
            c,
            x0,
            s0.t_final,
            s0.plant_dt,
            control_dt=s0.outer_dt,
            noise_std=ns if any_noise else None,
            key=key,
            u0=u0,
        )

    trajs = jax.jit(jax.vmap(one))(X0, KK, KS, SG0, W, S8, YD, NS, DL)
    out = []
    for i, s in enumerate(scns):
        tr = jax.tree_util.tree_map(lambda a: a[i], trajs)
        xa = jax.vmap(lambda x: plant.to_analytic(x)[0])(tr.x)
        out.append((tr, xa, dict(plant=plant.with_wind(jnp.asarray(s.wind, float)), reference=s.ref(), scenario=s)))
    return out


def metrics(scn: SITLScenario, traj, xa, plant, t_steady: float = 5.0, tol: float = 0.05, lost: float = 50.0) -> dict:
    """Metrics of one SITL run (load position ``p_L`` against the reference).

    ``steady`` (3,): mean error over the last ``t_steady`` s [m]; ``steady_max``: max norm there;
    ``settle``: first time after which ``|e| < tol`` [s]; ``overshoot``: largest excursion past the set
    point against the initial error's sign, over the axes that start more than 0.1 m away [m];
    ``peak_rotor``: largest rotor speed [rad/s] (control-rate samples); ``sat_frac``: fraction of control
    periods in which the PX4 output clip [0, 1] was active on some rotor; ``u_max``: largest ``u_bar``;
    ``diverged`` (the rollout's flag, or ``|e| > lost`` m at some sample: the vehicle is lost),
    ``singular`` (the QSF's or the state map's flag at any sample).
    """
    from jaxaero.models.mjx import plant as P  # noqa: PLC0415

    t = np.asarray(traj.t)
    yd = np.asarray(jax.vmap(scn.ref())(traj.t))
    e = np.asarray(xa[:, :3]) - yd[:, :3]
    en = np.linalg.norm(e, axis=1)
    last = t >= t[-1] - t_steady
    sat = np.asarray(jax.vmap(lambda u: P.px4_mix(u, plant.rotors)[1])(traj.u))
    over = 0.0
    if scn.reference == "setpoint":
        for i in range(3):
            if abs(e[0, i]) > 0.1:
                over = max(over, float(np.max(-np.sign(e[0, i]) * e[:, i])))
    aux = traj.aux
    sing = False
    if isinstance(aux, dict):
        if "map_singular" in aux:
            sing |= bool(np.any(np.asarray(aux["map_singular"])))
        inner = aux.get("inner")
        if inner is not None and hasattr(inner, "singular"):
            sing |= bool(np.any(np.asarray(inner.singular)))
    return dict(
        name=scn.name,
        figure=scn.figure,
        controller=scn.controller,
        steady=e[last].mean(axis=0),
        steady_max=float(en[last].max()),
        psi_steady=float(np.mean(np.asarray(xa[last, 7]) - yd[last, 3])),
        settle=settling_time(t, en, tol),
        overshoot=over,
        peak_rotor=float(np.max(np.asarray(traj.x[:, 17:21]))),
        sat_frac=float(np.mean(sat)),
        u_max=float(np.max(np.asarray(traj.u[:, 0]))),
        diverged=bool(traj.diverged) or bool(np.max(en) > lost),
        singular=sing,
    )


def hexarotor_push(
    lam_d: float = 5.0, t_final: float = 4.0, dt: float = 0.002, actuation: str = "wrench", solref=(0.005, 1.0)
):
    """The I&I hybrid force-motion controller (:func:`jaxaero.control.iandi.plane_controller`, Section 5.4)
    on the MJX hexarotor pushing on the plane (5.126) with MuJoCo contact.

    The controller's state estimate is the MJX pose; its force sensor reads MuJoCo's constraint force on
    the robot (``MJXHexarotorPlant``: ``f_c`` in N), as a body-frame 3-DoF reading ``R^T f_c`` and the
    normal reading ``-f_c . n/|n|``. Tarot 680 with the rigid end effector, set point ``(p_E2, p_E3) =
    (1, 2)`` m with ``eta_d = (0.1, 0.2, 0.3)`` (Fig. 5.12-5.13), start on the plane at the origin.
    ``actuation``: ``"wrench"`` (the thesis's idealised actuation of Section 5.4) or ``"rotors"``
    (allocation to rotor speeds with the rotor limits and MJX motor lag).

    Returns ``(traj, info)``; ``info``: ``lam`` (N,) measured multiplier ``-f_c[0]`` [N] (the contact force
    is ``lam n``), ``f_c`` (N, 3), ``e`` (N, 2) tangential position error [m], ``plane``, ``params``.
    """
    from jaxaero.models.mjx import plant as P  # noqa: PLC0415
    from jaxaero.models.mjx.statemap import quat_to_R  # noqa: PLC0415
    from jaxaero.thesis import ch5  # noqa: PLC0415

    scn = ch5.hexarotor_stabilisation(
        ee_model="rigid", lam_d=lam_d, actuation="wrench" if actuation == "wrench" else "rotors", dt=dt
    )
    prm, plane = scn.info["params"], scn.info["plane"]
    hp = P.MJXHexarotorPlant(
        prm, plane, actuation="wrench" if actuation == "wrench" else "rotors", dt=dt, solref=solref
    )
    n = jnp.array([1.0, float(plane.A1), float(plane.A2)])
    nn = n / jnp.linalg.norm(n)
    inner = sim._as_controller(scn.controller)

    def measure(y):
        R = quat_to_R(y[3:7])
        f_c = y[19:22]
        return jnp.concatenate([hp.to_analytic(y), R.T @ f_c, (-(f_c @ nn))[None]])

    ctrl = sim.Controller(lambda x0: inner.init(measure(x0)), lambda t, y, cs: inner.update(t, measure(y), cs))
    x0 = hp.from_analytic(scn.x0[:12])
    traj = jax.jit(lambda x0: sim.simulate(hp.discrete, ctrl, x0, t_final, dt, control_dt=dt))(x0)
    f_c = np.asarray(traj.x[:, 19:22])
    pE = np.asarray(traj.aux["pE"])
    ref = np.asarray(jax.vmap(scn.info["ref"])(traj.t))
    return traj, dict(
        lam=-f_c[:, 0],
        f_c=f_c,
        e=ref[:, :2] - pE[:, 1:],
        plane=plane,
        params=prm,
        mode=np.asarray(traj.aux["mode"]),
        saturated=np.asarray(traj.aux["saturated"]),
    )


def settling_time(t, err, tol: float):
    """First time after which ``|err|`` (N,) stays below ``tol`` (``inf`` if never)."""
    t, err = np.asarray(t), np.abs(np.asarray(err))
    bad = np.nonzero(err > tol)[0]
    if bad.size == 0:
        return float(t[0])
    if bad[-1] == len(t) - 1:
        return float("inf")
    return float(t[bad[-1] + 1])


# ----------------------------------------------------------------------------------------------
# lumped vs per-rotor drag


def lumped_vs_per_rotor_drag(speeds=(1.0, 2.0, 5.0), params=None, rotors=None, m_total: Optional[float] = None):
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


def drag_along_trajectory(plant, xs, params=None):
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


# ----------------------------------------------------------------------------------------------
# all studies -> the table of docs/results/mjx.md


def _fmt(v, nd=3):
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(f"{float(a):+.{nd}f}" for a in np.asarray(v).ravel()) + "]"
    if isinstance(v, bool):
        return str(v)
    return f"{float(v):.{nd}g}"


def run_all(
    t_full: float = 32.0,
    t_outer: float = 15.0,
    t_push: float = 4.0,
    t_table31: float = 6.0,
    save: Optional[str] = None,
    progress=print,
) -> dict:
    """Every SITL study on MJX (CPU-sized: batch of 5 + 3 single programs), as table rows.

    Groups (one compiled program each): the QSF_0/QSF_1 design with the rotor-fit drag (stabilisation,
    wind and figure-8 with both integral designs, and the far start; ``t_full`` s), the QSF_2 design
    (fig8_qsf2), the QSF_0 design on Table 3.1's drag (stab and figure-8, ``t_table31`` s: they
    diverge), the outer-loop QSF with the PX4 attitude loop (outer_stab, ``t_outer`` s), and the I&I
    hexarotor push (``t_push`` s; wrench and rotor actuation). Also the lumped-vs-per-rotor drag along the QSF_0 figure-8. ``save``: an ``.npz`` path
    for the trajectories (for plotting).
    """
    import time  # noqa: PLC0415

    rows, arrays = [], {}
    # I&I hexarotor on the plane
    push = []
    for act, lam_d in (("wrench", 5.0), ("rotors", 2.0)):
        t0 = time.time()
        progress(f"hexarotor push ({act}, lambda_d = {lam_d} N, {t_push:g} s) ...")
        tr, inf = hexarotor_push(lam_d=lam_d, t_final=t_push, actuation=act)
        t = np.asarray(tr.t)
        last = t >= t[-1] - 1.0
        lam = inf["lam"]
        r = dict(
            actuation=act,
            lam_d=lam_d,
            lam_mean=float(lam[last].mean()),
            lam_err=float(lam[last].mean() - lam_d),
            lam_ripple=float(lam[last].std()),
            f_norm=float(np.linalg.norm(inf["f_c"][last], axis=1).mean()),
            f_norm_d=lam_d * float(np.linalg.norm([1.0, float(inf["plane"].A1), float(inf["plane"].A2)])),
            e_final=np.abs(inf["e"][last]).mean(axis=0),
            contact_frac=float(np.mean(inf["mode"][last] == 1)),
            sat_frac=float(np.mean(inf["saturated"])),
            diverged=bool(tr.diverged),
        )
        push.append(r)
        progress(
            f"  done in {time.time() - t0:.0f} s: "
            + " ".join(f"{k}={_fmt(v) if not isinstance(v, str) else v}" for k, v in r.items())
        )
        arrays[f"push_{act}/t"], arrays[f"push_{act}/lam"], arrays[f"push_{act}/e"] = t, lam, inf["e"]
    groups = [
        [
            scenario(n, t_final=t_full)
            for n in (
                "stab_qsf0",
                "stab_qsf0_lqr",
                "stab_qsf1",
                "stab_qsf0_far",
                "wind_qsf0",
                "wind_qsf0_lqr",
                "wind_qsf1",
                "fig8_qsf0",
                "fig8_qsf0_lqr",
            )
        ],
        [scenario("fig8_qsf2", t_final=t_full)],
        [scenario(n, t_final=t_table31) for n in ("stab_qsf0_table31", "fig8_qsf0_table31")],
    ]
    results = {}
    for g in groups:
        t0 = time.time()
        progress(f"batch {[s.name for s in g]} ({g[0].t_final:g} s) ...")
        for s, (tr, xa, info) in zip(g, run_full_batch(g)):
            results[s.name] = (tr, xa, info)
        progress(f"  done in {time.time() - t0:.0f} s")
    for name in ("outer_stab", "outer_stab_q1"):
        t0 = time.time()
        s = scenario(name, t_final=t_outer)
        progress(f"{name} ({t_outer:g} s) ...")
        tr, xa, info = run(s)
        info["scenario"] = s
        results[s.name] = (tr, xa, info)
        progress(f"  done in {time.time() - t0:.0f} s")
    for name, (tr, xa, info) in results.items():
        m = metrics(info["scenario"], tr, xa, info["plant"])
        rows.append(m)
        progress("  " + " ".join(f"{k}={_fmt(v) if not isinstance(v, str) else v}" for k, v in m.items()))
        arrays[f"{name}/t"], arrays[f"{name}/xa"], arrays[f"{name}/u"] = (
            np.asarray(tr.t),
            np.asarray(xa),
            np.asarray(tr.u),
        )
        arrays[f"{name}/Omega"] = np.asarray(tr.x[:, 17:21])
        arrays[f"{name}/yd"] = np.asarray(jax.vmap(info["reference"])(tr.t))
    # lumped vs per-rotor drag along the QSF_0 figure-8 (what the plant applied vs what the QSF compensated)
    tr, xa, info = results["fig8_qsf0"]
    drag = {}
    for dname, dp in (("table_3_1", None), ("rotor_fit", rotor_fit_design_params(info["plant"].rotors))):
        d = drag_along_trajectory(info["plant"], tr.x, dp)
        dF = np.asarray(d["F_rotor"] - d["F_lumped"])
        drag[dname] = dict(
            F_rotor_rms=np.sqrt(np.mean(np.asarray(d["F_rotor"]) ** 2, axis=0)),
            F_lumped_rms=np.sqrt(np.mean(np.asarray(d["F_lumped"]) ** 2, axis=0)),
            dF_rms=np.sqrt(np.mean(dF**2, axis=0)),
            dF_max=np.max(np.abs(dF), axis=0),
            tau_rotor_rms=np.sqrt(np.mean(np.asarray(d["tau_rotor"]) ** 2, axis=0)),
            tau_lumped_rms=np.sqrt(np.mean(np.asarray(d["tau_lumped"]) ** 2, axis=0)),
        )
        progress(
            f"drag along fig8_qsf0, lumped = {dname}: " + " ".join(f"{k}={_fmt(v)}" for k, v in drag[dname].items())
        )
        for k, v in d.items():
            arrays[f"drag/{k}" if dname == "table_3_1" else f"drag/{k}_fit"] = np.asarray(v)
    if save:
        np.savez(save, **arrays)
    return dict(rows=rows, drag=drag, push=push, static_drag=lumped_vs_per_rotor_drag(), arrays=arrays)


def lti_checks(progress=print) -> dict:
    """The LTI numbers behind docs/results/mjx.md's the MJX page's diagnosis (numpy, a few seconds).

    * set-point transient of the integral-augmented p_L1 and p_L3 chains (Section 3.2 K) from rest,
      against ``K_sigma`` (thesis 2 / 0.5, a sweep, the augmented LQR of
      :func:`jaxaero.control.qsf.sls_full_lqr_integral_gain` over ``q_sigma``) and with the preset;
    * the p_L2 chain with Table 3.1's roll damping ``B_11 / J_1`` added as positive rate feedback;
    * the QSF_1 steady offset per newton of constant horizontal force on the drone (hover linearisation).
    """
    import scipy.linalg  # noqa: PLC0415

    from jaxaero.control import qsf  # noqa: PLC0415

    K = qsf.sls_full_lqr_gain()
    kx, kz = K[0, :6], K[2, 12:14]
    dt, T = 0.01, 60.0
    ts = np.arange(0.0, T, dt)

    def resp(k, ks, e0, s0=0.0):
        A = _chain_closed_loop(k, ks)
        Phi = scipy.linalg.expm(A * dt)
        x = np.zeros(len(k) + 1)
        x[0], x[-1] = e0, s0
        out = np.empty(ts.size)
        for i in range(ts.size):
            out[i] = x[0]
            x = Phi @ x
        return out

    def settle(en, tol=0.05):
        bad = np.nonzero(np.abs(en) > tol)[0]
        return float(ts[min(bad[-1] + 1, ts.size - 1)]) if bad.size else 0.0

    at = lambda e: [float(e[int(round(t / dt))]) for t in (5.0, 10.0, 20.0)]  # noqa: E731
    out = {}
    P = integral_preset_ratios(K)
    out["preset_P"] = P
    for name, ks, s0 in (("thesis", 2.0, 0.0), ("none", 0.0, 0.0), ("preset", 2.0, P[0])):
        e = resp(kx, ks, 1.0, s0)
        out[f"x_{name}"] = dict(e_at=at(e), settle=settle(e), overshoot=float(-e.min()))
    out["x_ks_sweep"] = {}
    for ks in (0.5, 1.0, 2.0, 5.0, 10.0):
        e = resp(kx, ks, 1.0)
        out["x_ks_sweep"][ks] = dict(
            settle=settle(e),
            overshoot=float(-e.min()),
            slowest=float(np.max(np.linalg.eigvals(_chain_closed_loop(kx, ks)).real)),
        )
    out["x_lqr_sweep"] = {}
    for q in (0.1, 1.0, 10.0, 100.0):
        Ka, Ksa = qsf.sls_full_lqr_integral_gain(q_sigma=(q, q, 10.0, 10.0))
        e = resp(Ka[0, :6], Ksa[0], 1.0)
        out["x_lqr_sweep"][q] = dict(K_sigma=float(Ksa[0]), settle=settle(e), overshoot=float(-e.min()))
    for name, ksx, ksz, px, pz in (("thesis", 2.0, 0.5, 0.0, 0.0), ("preset", 2.0, 0.5, P[0], P[2])):
        ex, ez = resp(kx, ksx, 1.0, px * 1.0), resp(kz, ksz, -0.2, pz * -0.2)
        en = np.sqrt(2 * ex**2 + ez**2)
        out[f"start_{name}"] = dict(e_at=at(en), settle=settle(en))
    # Table 3.1's B on the p_L2 chain: y^(6) = v + b (y^(5) + a y^(3)), b = B_11 / J_1, a = g M / (L m_Q)
    dp = _design_params()
    M, mQ, g, L = float(dp.m_Q + dp.m_L), float(dp.m_Q), float(dp.g), float(dp.L)
    a, b = g * M / (L * mQ), 0.9 / 0.03
    c = np.r_[1.0, kx[::-1]]
    c[1] -= b
    c[3] -= b * a
    out["table31_B_poles"] = np.sort_complex(np.roots(c))
    out["m_per_N"] = (kx[4] - a) * g / (L * mQ * kx[0])
    for k, v in out.items():
        progress(f"{k}: {v}")
    return out


#: the robustness batch (one compiled program): references, integrator preset, state noise, input delay
ROBUSTNESS = (
    "stab_qsf0",
    "stab_qsf0_preset",
    "stab_qsf0_noise",
    "stab_qsf0_delay1",
    "wind_qsf0_preset",
    "fig8_qsf0",
    "fig8_qsf0_noise",
    "fig8_qsf0_delay1",
    "fig8_qsf0_delay2",
)


def run_robustness(t_full: float = 32.0, save: Optional[str] = None, progress=print) -> dict:
    """The QSF_0 robustness batch (:data:`ROBUSTNESS`, ``t_full`` s, one vmapped program):
    the thesis-gain QSF_0 with the integrator preset, with state noise :data:`NOISE_STD` and with 1-2
    control periods (20-40 ms) of input delay, next to the nominal ``stab_qsf0`` / ``fig8_qsf0``.
    Returns ``dict(rows=[metrics...], arrays=...)`` (``save``: an ``.npz`` of the trajectories)."""
    import time  # noqa: PLC0415

    g = [scenario(n, t_final=t_full) for n in ROBUSTNESS]
    t0 = time.time()
    progress(f"batch {[s.name for s in g]} ({t_full:g} s) ...")
    res = run_full_batch(g)
    progress(f"  done in {time.time() - t0:.0f} s")
    rows, arrays = [], {}
    for s, (tr, xa, info) in zip(g, res):
        m = metrics(s, tr, xa, info["plant"])
        t = np.asarray(tr.t)
        en = np.linalg.norm(np.asarray(xa[:, :3]) - np.asarray(jax.vmap(s.ref())(tr.t))[:, :3], axis=1)
        m["e_at"] = {tt: float(en[np.searchsorted(t, tt)]) for tt in (5.0, 10.0, 20.0) if tt < t[-1]}
        m["rms_last"] = float(np.sqrt(np.mean(en[t >= t[-1] - 5.0] ** 2)))
        rows.append(m)
        progress("  " + " ".join(f"{k}={_fmt(v) if not isinstance(v, (str, dict)) else v}" for k, v in m.items()))
        arrays[f"{s.name}/t"], arrays[f"{s.name}/xa"], arrays[f"{s.name}/u"] = t, np.asarray(xa), np.asarray(tr.u)
        arrays[f"{s.name}/yd"] = np.asarray(jax.vmap(s.ref())(tr.t))
    if save:
        np.savez(save, **arrays)
    return dict(rows=rows, arrays=arrays)


#: state-vector slices of the 21-state MJX plant state, per noise channel (:func:`noise_delay_diagnostic`)
NOISE_CHANNELS = {
    "pos": [0, 1, 2],
    "att": [3, 4, 5, 6],
    "joint": [7, 8],
    "vel": [9, 10, 11],
    "rate": [12, 13, 14],
    "jrate": [15, 16],
}


def noise_delay_diagnostic(t_full: float = 32.0, delays=(5, 10), progress=print) -> list:
    """Which noise channel of :data:`NOISE_STD` drives the ``stab_qsf0`` error (one channel at a time),
    and longer input delays (``delays`` control periods on ``stab_qsf0`` and ``fig8_qsf0``); one batch.
    Returns the metrics rows (with ``rms_last`` and ``u_std_last``: std of ``u`` over the last 5 s)."""
    N = np.asarray(NOISE_STD)
    g = []
    for k, idx in NOISE_CHANNELS.items():
        m = np.zeros(N.size)
        m[idx] = N[idx]
        g.append(dataclasses.replace(scenario("stab_qsf0", t_final=t_full), name=f"stab_noise_{k}", noise_std=tuple(m)))
    for base in ("stab_qsf0", "fig8_qsf0"):
        g += [
            dataclasses.replace(scenario(base, t_final=t_full), name=f"{base}_delay{d}", delay_steps=d) for d in delays
        ]
    rows = []
    for s, (tr, xa, info) in zip(g, run_full_batch(g)):
        m = metrics(s, tr, xa, info["plant"])
        t = np.asarray(tr.t)
        last = t >= t[-1] - 5.0
        en = np.linalg.norm(np.asarray(xa[:, :3]) - np.asarray(jax.vmap(s.ref())(tr.t))[:, :3], axis=1)
        m["rms_last"] = float(np.sqrt(np.mean(en[last] ** 2)))
        m["u_std_last"] = np.asarray(tr.u)[last].std(axis=0)
        rows.append(m)
        progress(
            f"{s.name}: steady {_fmt(m['steady'])} max/rms last 5 s {m['steady_max']:.3f}/{m['rms_last']:.3f} "
            f"settle {m['settle']:.2f} sat {100 * m['sat_frac']:.1f}% std u last 5 s {_fmt(m['u_std_last'], 4)} "
            f"diverged {m['diverged']}"
        )
    return rows


def robustness_table(res: dict) -> str:
    """:func:`run_robustness` as a markdown table."""
    out = [
        "| study | noise | delay [periods] | integral | steady-state error p_L [m] (mean, last 5 s) | "
        "max / RMS |e| last 5 s [m] | |e| at 5 / 10 / 20 s [m] | settling (5 cm) [s] | overshoot [m] | "
        "peak rotor [rad/s] | saturated [%] | diverged |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in res["rows"]:
        s = SCENARIOS[m["name"]]
        ea = " / ".join(f"{v:.3f}" for v in m["e_at"].values())
        out.append(
            f"| {m['name']} | {'yes' if s.noise_std is not None else '-'} | {s.delay_steps} | {s.integral} | "
            f"{_fmt(m['steady'])} | {m['steady_max']:.3f} / {m['rms_last']:.3f} | {ea} | {m['settle']:.2f} | "
            f"{m['overshoot']:.3f} | {m['peak_rotor']:.0f} | {100 * m['sat_frac']:.1f} | {m['diverged']} |"
        )
    return "\n".join(out)


def markdown_table(res: dict) -> str:
    """The results of :func:`run_all` as markdown tables."""
    out = [
        "| study | fig. | ctrl | steady-state error p_L [m] (mean, last 5 s) | max |e| last 5 s [m] | "
        "settling (5 cm) [s] | overshoot [m] | peak rotor [rad/s] | saturated [%] | max u_bar [N] | diverged |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in res["rows"]:
        out.append(
            f"| {m['name']} | {m['figure']} | {m['controller']} | {_fmt(m['steady'])} | "
            f"{m['steady_max']:.3f} | {m['settle']:.2f} | {m['overshoot']:.3f} | {m['peak_rotor']:.0f} | "
            f"{100 * m['sat_frac']:.1f} | {m['u_max']:.2f} | {m['diverged']} |"
        )
    out += [
        "",
        "| hexarotor push | lambda_d [N] | measured lambda [N] (mean, last 1 s) | error [N] | ripple (std) [N] | "
        "|f_c| [N] (wanted) | tangential error [m] | in contact [%] | rotor saturated [%] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["push"]:
        out.append(
            f"| {r['actuation']} | {r['lam_d']:g} | {r['lam_mean']:.3f} | {r['lam_err']:+.3f} | "
            f"{r['lam_ripple']:.3f} | {r['f_norm']:.2f} ({r['f_norm_d']:.2f}) | {_fmt(r['e_final'])} | "
            f"{100 * r['contact_frac']:.0f} | {100 * r['sat_frac']:.1f} |"
        )
    out += ["", "| drag along fig8_qsf0 | lumped model | n1 / b1 | n2 / b2 | n3 / b3 |", "|---|---|---|---|---|"]
    for dname, d in res["drag"].items():
        for k in ("F_rotor_rms", "F_lumped_rms", "dF_rms", "dF_max"):
            out.append(f"| {k} [N] (N frame) | {dname} | " + " | ".join(f"{float(v):.4f}" for v in d[k]) + " |")
        for k in ("tau_rotor_rms", "tau_lumped_rms"):
            out.append(f"| {k} [N m] (B frame) | {dname} | " + " | ".join(f"{float(v):.4f}" for v in d[k]) + " |")
    s = res["static_drag"]
    out += [
        "",
        f"Hover (Omega_h = {s['Omega_hover']:.1f} rad/s, Table 3.1 masses): per-rotor drag acts as "
        f"D_eq = 4 Omega_h C_D = {s['D_eq']:.4f} kg/s on b1 and b2; Table 3.1 has D = {np.asarray(s['D_lumped'])}.",
        "",
        "| steady case | lumped (Table 3.1) | per-rotor (RotorS) |",
        "|---|---|---|",
    ]
    for k, v in s.items():
        if isinstance(v, tuple):
            out.append(f"| {k} | {_fmt(v[0], 4)} | {_fmt(v[1], 4)} |")
    return "\n".join(out)


def compact_runs(src: str, dst: str, hz: float = 10.0):
    """Copy the ``.npz`` of :func:`run_all` to ``dst`` at ``hz`` samples per second in float32 (for the
    notebook's plots)."""
    d = dict(np.load(src))
    out = {}
    for k, v in d.items():
        group = k.split("/")[0]
        t = d.get("fig8_qsf0/t") if group == "drag" else d.get(group + "/t")
        if t is not None and v.shape[:1] == t.shape and t.size > 1:
            step = max(1, int(round(1.0 / (hz * float(t[1] - t[0])))))
            v = v[::step]
        out[k] = v.astype(np.float32) if v.dtype.kind == "f" else v
    np.savez_compressed(dst, **out)
