"""jaxaero.studies: Monte-Carlo robustness, regions of attraction, gradient tuning and identification,
generic over models and controllers, sharded over devices.

Submodules (import them explicitly; nothing heavy is imported here):

* :mod:`jaxaero.studies.montecarlo` -- :class:`~jaxaero.studies.montecarlo.Scenario`, samplers,
  :func:`~jaxaero.studies.montecarlo.montecarlo` (chunked, resumable), summary tables and figures
  (from :mod:`~jaxaero.studies.scenario`, :mod:`~jaxaero.studies.samplers`, :mod:`~jaxaero.studies.results`,
  :mod:`~jaxaero.studies.fingerprint` and :mod:`~jaxaero.studies.store`, the study directory);
* :mod:`jaxaero.studies.roa` -- region-of-attraction success maps;
* :mod:`jaxaero.studies.tuning` -- gradient-based tuning of gains / LQR weights and parameter
  identification with optax;
* :mod:`jaxaero.studies.sharding` -- the batch axis over a device mesh (shard_map);
* :mod:`jaxaero.studies.breakdown` -- which Monte-Carlo samples fail: binned rates, AUCs, a logistic fit and a
  tree on the sampled parameters;
* :mod:`jaxaero.studies.examples` -- a small point-mass system to exercise the machinery.

The thesis's own studies (the slung-load Monte-Carlo, ROA maps, LQR-weight tuning and identification)
are data and runners in the reproduction layer, :mod:`jaxaero.thesis`.
"""
