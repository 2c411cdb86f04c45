"""A NumPy interpreter for (simplified) jaxprs: fast evaluation at a handful of concrete points.

The QSFA decides its structure from a few evaluations at probe points. Evaluating a
10^4-equation jaxpr eagerly through JAX dispatches (and compiles) every primitive separately (about
0.2 ms each); NumPy on the same tiny arrays takes about 1-3 us per equation. The same IEEE operations
are performed (transcendental functions may differ in the last ulp between NumPy's and XLA's libm),
so decisions taken with a tolerance are unaffected. Primitives without a NumPy rule are bound through
JAX (correct, only slower).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
from jax.typing import DTypeLike

from jaxaero.jaxpr._prims import ALIASES, ELEMENTWISE

__all__ = ["NP_RULES", "NP_PARAMS", "eval_jaxpr_numpy", "apply_rule"]


def _label_free_axes(labels: list[str | None], letters: Iterator[str]) -> tuple[str, list[str]]:
    """``(subscripts, free)``: the einsum subscripts of an operand whose unlabelled (free) axes take the
    next letters, and those letters in axis order."""
    out, free = [], []
    for lab in labels:
        if lab is None:
            lab = next(letters)
            free.append(lab)
        out.append(lab)
    return "".join(out), free


def _np_dot_general(a: np.ndarray, b: np.ndarray, dimension_numbers: Any, **_: Any) -> np.ndarray:
    (lc, rc), (lb, rb) = dimension_numbers
    letters = iter("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ")
    # the einsum letter of every axis of a and b: batch, contracting, then free axes
    la: list[str | None] = [None] * a.ndim
    lbb: list[str | None] = [None] * b.ndim
    batch = []
    for i, j in zip(lb, rb):
        c = next(letters)
        la[i] = lbb[j] = c
        batch.append(c)
    for i, j in zip(lc, rc):
        c = next(letters)
        la[i] = lbb[j] = c
    sa, fa = _label_free_axes(la, letters)
    sb, fb = _label_free_axes(lbb, letters)
    spec = f"{sa},{sb}->{''.join(batch + fa + fb)}"
    return np.einsum(spec, a, b)


def _np_broadcast_in_dim(
    x: np.ndarray, shape: tuple[int, ...], broadcast_dimensions: Sequence[int], **_: Any
) -> np.ndarray:
    ns = [1] * len(shape)
    for i, d in enumerate(broadcast_dimensions):
        ns[d] = x.shape[i]
    return np.broadcast_to(np.reshape(x, ns), shape)


def _np_slice(
    x: np.ndarray,
    start_indices: Sequence[int],
    limit_indices: Sequence[int],
    strides: Sequence[int] | None = None,
    **_: Any,
) -> np.ndarray:
    st = strides or (1,) * x.ndim
    return x[tuple(slice(a, b, s) for a, b, s in zip(start_indices, limit_indices, st))]


def _np_iota(dtype: DTypeLike, shape: tuple[int, ...], dimension: int, **_: Any) -> np.ndarray:
    r = np.arange(shape[dimension], dtype=dtype)
    ns = [1] * len(shape)
    ns[dimension] = shape[dimension]
    return np.broadcast_to(r.reshape(ns), shape)


def _np_select_n(pred: np.ndarray, *cases: np.ndarray) -> np.ndarray:
    if pred.dtype == np.bool_:
        return np.where(pred, cases[1], cases[0]) if len(cases) == 2 else np.where(pred, cases[-1], cases[0])
    return np.choose(pred, cases)


def _identity(x: np.ndarray) -> np.ndarray:
    return x


#: primitive name -> NumPy function: the elementwise table, then the structural primitives
NP_RULES: dict[str, Callable[..., Any]] = {name: e.numpy for name, e in ELEMENTWISE.items()}
NP_RULES.update({alias: ELEMENTWISE[name].numpy for alias, name in ALIASES.items()})
NP_RULES.update(
    {
        "stop_gradient": _identity,
        "copy": _identity,
        "copy_p": _identity,
        "integer_pow": lambda x, y: np.power(x, y),
        "convert_element_type": lambda x, new_dtype, **_: np.asarray(x).astype(new_dtype),
        "broadcast_in_dim": _np_broadcast_in_dim,
        "reshape": lambda x, new_sizes, dimensions=None, **_: np.reshape(x, new_sizes),
        "squeeze": lambda x, dimensions: np.squeeze(x, axis=tuple(dimensions)),
        "expand_dims": lambda x, dimensions: np.expand_dims(x, tuple(dimensions)),
        "transpose": lambda x, permutation: np.transpose(x, permutation),
        "slice": _np_slice,
        "concatenate": lambda *xs, dimension: np.concatenate(xs, axis=dimension),
        "stack": lambda *xs, axis, **_: np.stack(xs, axis=axis),
        "dot_general": _np_dot_general,
        "reduce_sum": lambda x, axes, **_: np.sum(x, axis=tuple(axes)),
        "reduce_max": lambda x, axes, **_: np.max(x, axis=tuple(axes)),
        "reduce_min": lambda x, axes, **_: np.min(x, axis=tuple(axes)),
        "reduce_prod": lambda x, axes, **_: np.prod(x, axis=tuple(axes)),
        "select_n": _np_select_n,
        "iota": _np_iota,
        "clamp": lambda lo, x, hi: np.clip(x, lo, hi),
    }
)

#: rules whose keyword parameters are passed through (the others take positional operands only)
NP_PARAMS = frozenset(
    {
        "convert_element_type",
        "broadcast_in_dim",
        "reshape",
        "squeeze",
        "expand_dims",
        "transpose",
        "slice",
        "concatenate",
        "stack",
        "dot_general",
        "reduce_sum",
        "reduce_max",
        "reduce_min",
        "reduce_prod",
        "iota",
    }
)


def apply_rule(name: str, vals: Sequence[np.ndarray], params: dict[str, Any]) -> np.ndarray:
    """The NumPy rule of primitive ``name`` on operand arrays ``vals`` with the equation's ``params``."""
    rule = NP_RULES[name]
    if name == "integer_pow":
        return rule(*vals, params["y"])
    if name in NP_PARAMS:
        return rule(*vals, **params)
    return rule(*vals)


def eval_jaxpr_numpy(jaxpr: Any, consts: Sequence[Any], *args: Any) -> list[np.ndarray]:
    """Evaluate ``jaxpr`` (a ``core.Jaxpr``) on NumPy arrays; returns a list of NumPy arrays."""
    from jax._src import core  # noqa: PLC0415

    env: dict[Any, np.ndarray] = {}  # jaxpr variable -> its value

    def read(a: Any) -> np.ndarray:
        if isinstance(a, core.Literal):
            # jax types a literal's aval as any abstract value; a literal's is always a ShapedArray
            return np.asarray(a.val, dtype=a.aval.dtype)  # type: ignore[attr-defined]
        return env[a]

    for v, c in zip(jaxpr.constvars, consts):
        env[v] = np.asarray(c)
    for v, a in zip(jaxpr.invars, args):
        env[v] = np.asarray(a, dtype=v.aval.dtype)
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        vals = [read(a) for a in eqn.invars]
        sub = eqn.params.get("jaxpr", None) if name in ("pjit", "jit", "closed_call", "core_call") else None
        if sub is None and name == "custom_jvp_call":
            sub = eqn.params.get("call_jaxpr")
        if sub is not None:
            inner = sub.jaxpr if isinstance(sub, core.ClosedJaxpr) else sub
            cs = sub.consts if isinstance(sub, core.ClosedJaxpr) else ()
            outs = eval_jaxpr_numpy(inner, cs, *vals)
        elif name in NP_RULES:
            outs = [np.asarray(apply_rule(name, vals, eqn.params), dtype=eqn.outvars[0].aval.dtype)]
        else:
            import jax.numpy as jnp  # noqa: PLC0415

            res = eqn.primitive.bind(*[jnp.asarray(v) for v in vals], **eqn.params)
            outs = [np.asarray(r) for r in res] if eqn.primitive.multiple_results else [np.asarray(res)]
        for v, o in zip(eqn.outvars, outs):
            if not isinstance(v, core.DropVar):
                env[v] = o
    return [read(a) for a in jaxpr.outvars]
