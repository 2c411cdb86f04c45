"""Simplify and evaluate jaxprs: the trace-level optimiser used by the QSFA and the C code generator.

* :func:`compact` (:func:`simplify_jaxpr` on a ``ClosedJaxpr``): inline nested ``jit`` calls, fold
  constants, propagate zeros and ones, simplify slices/reshapes/concatenations, merge identical
  equations and drop dead ones; the result equals the original to rounding and is much smaller for
  Taylor-mode series (the QSFA's higher-order Lie derivatives);
* :func:`eval_jaxpr_numpy` / :func:`numpy_version`: evaluate a jaxpr with NumPy at a few concrete
  points without JAX dispatch;
* :func:`count_eqns`, :func:`eqn_histogram`: the size of a trace;
* :data:`ELEMENTWISE`: the table of elementwise primitives (NumPy, ``lax`` and C forms) that this
  module, :mod:`jaxaero.codegen`'s C emitter and its GPU kernel share.

Nothing here is specific to control: any JAX function of arrays can be compacted.
"""

from jaxaero.jaxpr._numpy import eval_jaxpr_numpy
from jaxaero.jaxpr._prims import ALIASES, BINARY, ELEMENTWISE, UNARY, Elementwise
from jaxaero.jaxpr._simplify import (
    Compacted,
    SimplifyWarning,
    compact,
    count_eqns,
    eqn_histogram,
    numpy_version,
    simplify_jaxpr,
)

__all__ = [
    "compact",
    "Compacted",
    "simplify_jaxpr",
    "SimplifyWarning",
    "eval_jaxpr_numpy",
    "numpy_version",
    "count_eqns",
    "eqn_histogram",
    "Elementwise",
    "ELEMENTWISE",
    "UNARY",
    "BINARY",
    "ALIASES",
]
