"""Former home of the jaxpr simplifier, now :mod:`jaxaero.jaxpr`; these names are re-exported from there."""

from jaxaero.jaxpr import compact, count_eqns, eqn_histogram, eval_jaxpr_numpy, numpy_version, simplify_jaxpr

__all__ = ["compact", "count_eqns", "eqn_histogram", "eval_jaxpr_numpy", "numpy_version", "simplify_jaxpr"]
