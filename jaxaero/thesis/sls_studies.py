"""The slung-load studies of the thesis's Chapter 3 and 4 set-ups, in one namespace.

* :mod:`jaxaero.thesis.sls_mc` -- the Monte-Carlo study (QSF_0/1/2 and the GC over random plants,
  disturbances and initial states): ``jaxaero mc``;
* :mod:`jaxaero.thesis.sls_roa` -- regions of attraction: ``jaxaero roa``;
* :mod:`jaxaero.thesis.sls_tuning` -- gradient tuning of the LQR weights through rollouts: ``jaxaero tune``;
* :mod:`jaxaero.thesis.sls_identification` -- mass and drag identification: ``jaxaero identify``.
"""

from jaxaero.thesis.sls_identification import identify_demo, identify_params  # noqa: F401
from jaxaero.thesis.sls_mc import *  # noqa: F401,F403
from jaxaero.thesis.sls_mc import __all__ as _mc_all
from jaxaero.thesis.sls_mc import BACKENDS, INTEGRAL_DESIGNS, PERCENTILES  # noqa: F401
from jaxaero.thesis.sls_roa import *  # noqa: F401,F403
from jaxaero.thesis.sls_roa import __all__ as _roa_all
from jaxaero.thesis.sls_tuning import *  # noqa: F401,F403
from jaxaero.thesis.sls_tuning import __all__ as _tuning_all

__all__ = [*_mc_all, *_roa_all, *_tuning_all, "identify_params", "identify_demo"]
