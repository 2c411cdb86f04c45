"""Immersion-and-invariance (I&I) adaptive hybrid force-motion control (thesis Chapter 5).

This module gathers the names of three modules, one per part of the chapter. Pieces, each a pure function
(and :class:`jaxaero.sim.Controller` factories around them):

1. I&I preliminaries (Section 5.1; :mod:`jaxaero.control.iandi_theory`)
   - the scalar example (5.18)-(5.25): :func:`scalar_example_dynamics`, :func:`scalar_example_control`,
     :func:`scalar_example_lyapunov`;
   - the manifold error ``z = theta_hat - theta + beta(x)`` (5.11): :func:`manifold_error`;
   - the adaptive law of Theorem 5.1.2 (5.30)-(5.36) for any ``f, g, Phi, dV/dx1``:
     :class:`Thm512System`, :func:`thm512_beta`, :func:`thm512_control`, :func:`thm512_update`,
     :func:`thm512_z`, :func:`thm512_z_dot`, and an instance of the class, :func:`thm512_example`.
2. The planar Cartesian manipulator on a line of unknown slope (Section 5.2;
   :mod:`jaxaero.control.iandi_manipulators`): the exact hybrid controller (5.45), the Lyapunov adaptive
   controller (5.49)/(5.53) and the I&I adaptive controller (5.56)-(5.61); :func:`cartesian_exact_law`,
   :func:`cartesian_lyapunov_law`, :func:`cartesian_iandi_law`.
3. The 2-DoF arm (Section 5.2.3, the same module): the I&I law in task space (5.73)-(5.75),
   :func:`arm_iandi_law`.
4. The hexarotor on an unknown plane (Section 5.4; :mod:`jaxaero.control.iandi_plane`): the nominal law
   (5.109)-(5.113) :func:`plane_nominal_law`, the I&I law (5.114), (5.116)-(5.120) in a measurable form
   :func:`plane_iandi_law`, and the full controller :func:`plane_controller` (3-DoF or 1-DoF force
   sensor, SE(3) attitude loop, allocation to rotor speeds, guarded approach, hysteresis switching,
   lift-off) with :class:`PlaneContactGains`; derivations in the comment block before them.

Forms implemented where the printed derivations slip (each verified by simulation in
``tests/control/test_iandi.py``):

- (5.45b) uses ``x2`` for ``q2``; implemented with ``q2``.
- Theorem 5.1.2: with ``x2_dot = theta2 u + Phi theta1`` the law (5.33) multiplies by
  ``theta2_hat + beta2``, so ``theta2_hat`` estimates ``1 / theta2`` (not ``theta2``); ``z`` is formed
  accordingly. The off-manifold dynamics are then
  ``z_dot = -[gamma1 Phi; gamma2 W] (Phi z1 + theta2 W z2)`` with ``W = k x2 + eps V' g + Phi theta1_tilde``
  where ``theta1_tilde = theta1_hat + beta1``, and ``z1^2/(2 gamma1) + theta2 z2^2/(2 gamma2)`` is
  non-increasing.
- (5.53) (Lyapunov law) contains the unknown slope ``A``; implemented with the estimate ``A_hat`` in its
  place (certainty equivalence; ``A_law`` overrides it). Either way ``A_hat_dot`` is proportional to
  ``e2_dot``, so the estimate freezes when the motion stops and the steady state satisfies
  ``kp e2 (1 + A A_hat) = -A_tilde s`` with ``s = kf (f_d - f1) + f1`` (= ``f_d`` for ``kf = 1``).
- (5.61) prints ``gamma (-kp q2_dot^2 + v^2 + (f_d - f1))``; the cancellation in (5.62) needs
  ``f_d (f_d - f1)``, which is what is implemented. Then, for a set point,
  ``z_dot = -gamma A (r^2 + f_d^2) z / (1 + A^2)`` with ``r = kp e2 + kv e2_dot``: the estimate
  converges for ``gamma A > 0`` (the sign of the slope must be known).
- Sign conventions: the thesis's ``v = kp q2 + kv q2_dot`` of (5.58) (error coordinates ``q2 -> q2 - q2d``)
  equals ``-r`` here; the laws are written with ``e2 = q2d - q2`` as in (5.45).
"""

from __future__ import annotations

from jaxaero.control import iandi_manipulators, iandi_plane, iandi_theory
from jaxaero.control.iandi_manipulators import *  # noqa: F403 - this module gathers the three modules' names
from jaxaero.control.iandi_plane import *  # noqa: F403
from jaxaero.control.iandi_theory import *  # noqa: F403

__all__ = [*iandi_theory.__all__, *iandi_manipulators.__all__, *iandi_plane.__all__]
