"""Controllers as pure functions: the QSFA and the slung-load QSF, LQR, the baselines, I&I, cascades.

Submodules:

* :mod:`~jaxaero.control.lie` -- Lie derivatives by nested ``jvp`` and by Taylor mode;
* :mod:`~jaxaero.control.qsfa` -- the generic Quasi-Static Feedback Algorithm (Section 3.1.1);
* :mod:`~jaxaero.control.qsf` -- the slung-load full-system and outer-loop QSF tracking controllers;
* :mod:`~jaxaero.control.lqr` -- ``K, S, E = lqr(A, B, Q, R)`` with a differentiable CARE (python-control's
  convention);
* :mod:`~jaxaero.control.geometric`, :mod:`~jaxaero.control.se3`, :mod:`~jaxaero.control.px4`,
  :mod:`~jaxaero.control.pd` -- the geometric, SE(3), PX4-style and PD baselines;
* :mod:`~jaxaero.control.iandi` -- immersion-and-invariance adaptive hybrid force-motion control (Chapter 5);
* :mod:`~jaxaero.control.cascade`, :mod:`~jaxaero.control.outer_loop` -- multi-rate cascades, and the
  Chapter 4 outer-loop QSF through the PX4 attitude loop.

The main classes and builders are re-exported here.
"""

from jaxaero.control.cascade import InnerLoop
from jaxaero.control.geometric import SE3Gains, SLSGCGains, SLSGCModel
from jaxaero.control.iandi import HybridGains, PlaneContactGains
from jaxaero.control.lqr import care, lyap
from jaxaero.control.pd import PDGains
from jaxaero.control.px4 import AttitudeSetpoint, PX4Gains, QuadRotorChain
from jaxaero.control.qsf import TrackingQSF, full_system_qsf, outer_loop_qsf
from jaxaero.control.qsfa import QSFAError, QuasiStaticFeedback

__all__ = [
    "InnerLoop",
    "SE3Gains",
    "SLSGCGains",
    "SLSGCModel",
    "HybridGains",
    "PlaneContactGains",
    "care",
    "lyap",
    "PDGains",
    "AttitudeSetpoint",
    "PX4Gains",
    "QuadRotorChain",
    "TrackingQSF",
    "full_system_qsf",
    "outer_loop_qsf",
    "QSFAError",
    "QuasiStaticFeedback",
]
