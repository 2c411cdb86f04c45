"""The one table of elementwise primitives shared by the simplifier, the C emitter and the GPU kernels.

Each entry says, for one JAX primitive that acts on scalars elementwise: how many operands it takes,
how NumPy evaluates it (constant folding in :mod:`jaxaero.jaxpr` and in the scalar DAG of
:mod:`jaxaero.codegen`, and the NumPy interpreter :func:`jaxaero.jaxpr.eval_jaxpr_numpy`), which
``jax.lax`` function evaluates it on vectors (the GPU kernel of :mod:`jaxaero.codegen`), and how C
writes it: an infix operator, a ``<math.h>`` function (the ``float`` variant has the suffix ``f``), or
``None`` where the emitter writes the expression itself (NaN-propagating ``max``/``min``, ``sign``,
``rsqrt``, ``logistic``, the logical operations).

A primitive missing here is not elementwise for these three consumers: the structural primitives
(slices, reshapes, broadcasts, ``dot_general``, reductions) each have their own rule.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
from jax import lax

__all__ = ["Elementwise", "ELEMENTWISE", "UNARY", "BINARY", "ALIASES"]


@dataclasses.dataclass(frozen=True)
class Elementwise:
    """One elementwise primitive: ``name``, ``arity`` (1 or 2), its NumPy and ``lax`` functions, and its
    C form (``c_infix`` an operator, or ``c_fn`` a ``<math.h>`` function for floating types)."""

    name: str
    arity: int
    numpy: Callable[..., np.ndarray]
    lax: Callable[..., Any] | None = None
    c_infix: str | None = None
    c_fn: str | None = None


def _np_div(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``lax.div``: true division for floats, division rounding toward zero for integers."""
    if np.result_type(a, b).kind in "iu":
        return (np.trunc(np.true_divide(a, b))).astype(np.result_type(a, b))
    return np.true_divide(a, b)


def _np_rsqrt(x: np.ndarray) -> np.ndarray:
    return 1.0 / np.sqrt(x)


def _np_logistic(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def _same_named(names: str) -> list[Elementwise]:
    """Unary entries whose NumPy, ``lax`` and ``<math.h>`` functions all have the primitive's name."""
    return [Elementwise(n, 1, getattr(np, n), getattr(lax, n), c_fn=n) for n in names.split()]


_E = Elementwise
_TABLE = [
    # arithmetic
    _E("neg", 1, np.negative, lax.neg),
    _E("add", 2, np.add, lax.add, c_infix="+"),
    _E("sub", 2, np.subtract, lax.sub, c_infix="-"),
    _E("mul", 2, np.multiply, lax.mul, c_infix="*"),
    _E("div", 2, _np_div, lax.div, c_infix="/"),
    _E("max", 2, np.maximum, lax.max),
    _E("min", 2, np.minimum, lax.min),
    _E("pow", 2, np.power, lax.pow, c_fn="pow"),
    _E("rem", 2, np.fmod, lax.rem, c_fn="fmod"),
    _E("abs", 1, np.abs, lax.abs, c_fn="fabs"),
    _E("sign", 1, np.sign, lax.sign),
    _E("square", 1, np.square, lax.square),
    # rounding and transcendental; NumPy names the inverse trigonometric functions arc...
    *_same_named("floor ceil sin cos tan sinh cosh tanh exp exp2 expm1 log log1p sqrt cbrt"),
    _E("asin", 1, np.arcsin, lax.asin, c_fn="asin"),
    _E("acos", 1, np.arccos, lax.acos, c_fn="acos"),
    _E("atan", 1, np.arctan, lax.atan, c_fn="atan"),
    _E("atan2", 2, np.arctan2, lax.atan2, c_fn="atan2"),
    _E("rsqrt", 1, _np_rsqrt, lax.rsqrt),
    _E("logistic", 1, _np_logistic, lax.logistic),
    # comparisons (boolean results)
    _E("eq", 2, np.equal, lax.eq, c_infix="=="),
    _E("ne", 2, np.not_equal, lax.ne, c_infix="!="),
    _E("lt", 2, np.less, lax.lt, c_infix="<"),
    _E("le", 2, np.less_equal, lax.le, c_infix="<="),
    _E("gt", 2, np.greater, lax.gt, c_infix=">"),
    _E("ge", 2, np.greater_equal, lax.ge, c_infix=">="),
    _E("is_finite", 1, np.isfinite, lax.is_finite),
    # logical on booleans, bitwise on integers (as lax.and_/or_/not_)
    _E("and", 2, np.bitwise_and, lax.bitwise_and),
    _E("or", 2, np.bitwise_or, lax.bitwise_or),
    _E("not", 1, np.invert, lax.bitwise_not),
]

#: name -> :class:`Elementwise`
ELEMENTWISE: dict[str, Elementwise] = {e.name: e for e in _TABLE}
#: names of the unary / binary entries
UNARY = frozenset(n for n, e in ELEMENTWISE.items() if e.arity == 1)
BINARY = frozenset(n for n, e in ELEMENTWISE.items() if e.arity == 2)
#: primitives that are another entry under a second name (``add_any``: the sum of tangents)
ALIASES = {"add_any": "add"}
