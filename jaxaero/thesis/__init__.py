"""jaxaero.thesis: the reproduction layer -- the thesis's experiments as data and runners.

Zifei Jiang, *Nonlinear Control of Aerial Manipulators*, PhD thesis, University of Alberta. One module per
chapter or study: parameters, gains, scenarios, and the figure and table runners. It imports the library
(:mod:`jaxaero.models`, :mod:`jaxaero.control`, :mod:`jaxaero.sim`, :mod:`jaxaero.rl`,
:mod:`jaxaero.studies`); the library never imports it.

* :mod:`~jaxaero.thesis.ch3`, :mod:`~jaxaero.thesis.ch3_gc` -- Chapter 3: the full-system QSF and the
  geometric-control comparison; :mod:`~jaxaero.thesis.demo` -- the flagship ``jaxaero demo``;
* :mod:`~jaxaero.thesis.ch4` -- Chapter 4: the outer-loop QSF through the PX4-style attitude loop;
* :mod:`~jaxaero.thesis.ch5`, :mod:`~jaxaero.thesis.hexarotor_free` -- Chapter 5: I&I hybrid force-motion
  control of the manipulators and the tilted hexarotor;
* :mod:`~jaxaero.thesis.ch6`, :mod:`~jaxaero.thesis.ch6_study` -- Chapter 6: the PPO grid and figures;
* :mod:`~jaxaero.thesis.sitl` -- the MJX software-in-the-loop checks of Sections 2.3.3, 3.3 and 4.3.1;
* :mod:`~jaxaero.thesis.sls_studies`, :mod:`~jaxaero.thesis.sls_identification`,
  :mod:`~jaxaero.thesis.sls_breakdown`, :mod:`~jaxaero.thesis.compare` -- the slung-load Monte-Carlo,
  ROA, tuning and identification studies, and the controller comparisons.
"""
