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

# one module per job; this module keeps every name importable from one place
from jaxaero.thesis import sitl_scenarios, sitl_control, sitl_run, sitl_push, sitl_drag, sitl_studies, sitl_tables
from jaxaero.thesis.sitl_scenarios import *  # noqa: F403
from jaxaero.thesis.sitl_control import *  # noqa: F403
from jaxaero.thesis.sitl_run import *  # noqa: F403
from jaxaero.thesis.sitl_push import *  # noqa: F403
from jaxaero.thesis.sitl_drag import *  # noqa: F403
from jaxaero.thesis.sitl_studies import *  # noqa: F403
from jaxaero.thesis.sitl_tables import *  # noqa: F403
from jaxaero.thesis.sitl_control import _chain_closed_loop, _delayed, _design_params  # noqa: F401

__all__ = [
    *sitl_scenarios.__all__,
    *sitl_control.__all__,
    *sitl_run.__all__,
    *sitl_push.__all__,
    *sitl_drag.__all__,
    *sitl_studies.__all__,
    *sitl_tables.__all__,
]
