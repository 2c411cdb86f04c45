"""Trace a JAX function and turn its jaxpr into the scalar DAG of :mod:`jaxaero.codegen._graph`.

:func:`trace_graph` traces the function at the example shapes, simplifies the jaxpr
(:func:`jaxaero.jaxpr.simplify_jaxpr`), and **scalarises** it: every array element becomes a node.
Structural primitives (slices, reshapes, broadcasts, transposes, concatenations, constant-index
gathers) only move nodes; a ``dot_general`` with a constant operand keeps only its non-zero products
(the builder folds ``x*0``). Nested ``jit`` and ``custom_jvp`` calls are inlined. Control flow
(``while``, ``scan``, ``cond``), data-dependent gathers/scatters and LAPACK calls raise
:class:`~jaxaero.codegen.CodegenError` naming the primitive.
"""

from __future__ import annotations

import types
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike, DTypeLike

from jaxaero.codegen._errors import CodegenError, TracedClosureError
from jaxaero.codegen._graph import Builder, Graph, LeafSpec, Node, const, is_sym
from jaxaero.jaxpr import ALIASES, BINARY, UNARY, simplify_jaxpr

__all__ = ["trace_graph", "scalarise", "Traced"]


def _obj(x: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    a = np.empty(np.shape(x) if shape is None else shape, dtype=object)
    a[...] = x if shape is None else np.broadcast_to(x, shape)
    return a


def _const_array(val: ArrayLike, dtype: DTypeLike) -> np.ndarray:
    arr = np.asarray(val, dtype=dtype)
    out = np.empty(arr.shape, dtype=object)
    for idx in np.ndindex(arr.shape):
        out[idx] = arr[idx]
    return out


def _elementwise(fn: Callable[..., Node], arrays: Sequence[np.ndarray], out_shape: tuple[int, ...]) -> np.ndarray:
    arrays = [np.broadcast_to(a, out_shape) for a in arrays]
    out = np.empty(out_shape, dtype=object)
    for idx in np.ndindex(out_shape):
        out[idx] = fn(*[a[idx] for a in arrays])
    return out


def _dot_general(B: Builder, a: np.ndarray, b: np.ndarray, dimension_numbers: Any, dtype: DTypeLike) -> np.ndarray:
    (lc, rc), (lb, rb) = dimension_numbers
    lf = [i for i in range(a.ndim) if i not in lc and i not in lb]
    rf = [i for i in range(b.ndim) if i not in rc and i not in rb]
    at = np.transpose(a, list(lb) + lf + list(lc))
    bt = np.transpose(b, list(rb) + list(rc) + rf)
    bshape = [a.shape[i] for i in lb]
    fa = [a.shape[i] for i in lf]
    fb = [b.shape[i] for i in rf]
    K = int(np.prod([a.shape[i] for i in lc])) if lc else 1
    nb, na_, nbb = int(np.prod(bshape)), int(np.prod(fa)), int(np.prod(fb))
    A3 = at.reshape(nb, na_, K)
    B3 = bt.reshape(nb, K, nbb)
    out = np.empty((nb, na_, nbb), dtype=object)
    zero: Node = const(0, dtype)
    for p in range(nb):
        for i in range(na_):
            for j in range(nbb):
                acc = zero
                for x, y in zip(A3[p, i], B3[p, :, j]):  # over k
                    acc = B.binary("add", acc, B.binary("mul", x, y, dtype), dtype)
                out[p, i, j] = acc
    return out.reshape(bshape + fa + fb)


def _reduce(B: Builder, x: np.ndarray, axes: Sequence[int], op: str, init: ArrayLike, dtype: DTypeLike) -> np.ndarray:
    axes = tuple(axes)
    keep = [i for i in range(x.ndim) if i not in axes]
    xt = np.transpose(x, keep + list(axes))
    out_shape = tuple(x.shape[i] for i in keep)
    n = int(np.prod([x.shape[i] for i in axes])) if axes else 1
    xt = xt.reshape(out_shape + (n,))
    out = np.empty(out_shape, dtype=object)
    for idx in np.ndindex(out_shape):
        acc: Node | None = None
        for v in xt[idx]:
            acc = v if acc is None else B.binary(op, acc, v, dtype)
        out[idx] = const(init, dtype) if acc is None else acc
    return out


_IDENTITY_PRIMS = {"stop_gradient", "copy", "copy_p", "optimization_barrier"}
_CALL_PRIMS = {
    "pjit": ("jaxpr", "call_jaxpr"),
    "jit": ("jaxpr", "call_jaxpr"),
    "closed_call": ("jaxpr", "call_jaxpr"),
    "core_call": ("jaxpr", "call_jaxpr"),
    "remat": ("jaxpr", "call_jaxpr"),
    "checkpoint": ("jaxpr", "call_jaxpr"),
    "custom_jvp_call": ("call_jaxpr",),
    "custom_vjp_call": ("call_jaxpr", "fun_jaxpr"),
    "custom_vjp_call_jaxpr": ("call_jaxpr", "fun_jaxpr"),
}
_REDUCTIONS = {
    "reduce_sum": ("add", 0),
    "reduce_max": ("max", -np.inf),
    "reduce_min": ("min", np.inf),
    "reduce_prod": ("mul", 1),
    "reduce_and": ("and", True),
    "reduce_or": ("or", False),
}


def _broadcast_in_dim(x: np.ndarray, p: Mapping[str, Any]) -> np.ndarray:
    ns = [1] * len(p["shape"])
    for i, d in enumerate(p["broadcast_dimensions"]):
        ns[d] = x.shape[i]
    return np.broadcast_to(x.reshape(ns), p["shape"]).copy()


def _slice(x: np.ndarray, p: Mapping[str, Any]) -> np.ndarray:
    st = p.get("strides") or (1,) * x.ndim
    return x[tuple(slice(a, b, s) for a, b, s in zip(p["start_indices"], p["limit_indices"], st))]


def _iota(p: Mapping[str, Any]) -> np.ndarray:
    r = np.arange(p["shape"][p["dimension"]], dtype=p["dtype"])
    ns = [1] * len(p["shape"])
    ns[p["dimension"]] = p["shape"][p["dimension"]]
    return _const_array(np.broadcast_to(r.reshape(ns), p["shape"]), p["dtype"])


def _pad(x: np.ndarray, pv: np.ndarray, p: Mapping[str, Any]) -> np.ndarray:
    lohi = p["padding_config"]
    if any(interior for (_, _, interior) in lohi) or any(lo < 0 or hi < 0 for (lo, hi, _) in lohi):
        raise CodegenError("pad with interior or negative padding is not supported")
    return np.pad(x, [(lo, hi) for (lo, hi, _) in lohi], constant_values=pv[()])


#: primitives that only move nodes: name -> f(operand node arrays, params) -> output node array
_STRUCTURAL = {
    "broadcast_in_dim": lambda ins, p: _broadcast_in_dim(ins[0], p),
    "reshape": lambda ins, p: ins[0].reshape(p["new_sizes"]),
    "squeeze": lambda ins, p: np.squeeze(ins[0], axis=tuple(p["dimensions"])),
    "expand_dims": lambda ins, p: np.expand_dims(ins[0], tuple(p["dimensions"])),
    "transpose": lambda ins, p: np.transpose(ins[0], p["permutation"]),
    "slice": lambda ins, p: _slice(ins[0], p),
    "concatenate": lambda ins, p: np.concatenate(ins, axis=p["dimension"]),
    "stack": lambda ins, p: np.stack(ins, axis=p["axis"]),  # jaxaero.control.lie's stacking primitive
    "rev": lambda ins, p: np.flip(ins[0], axis=tuple(p["dimensions"])),
    "iota": lambda ins, p: _iota(p),
    "pad": lambda ins, p: _pad(ins[0], ins[1], p),
}


def _constant_index_gather(eqn: Any, ins: Sequence[np.ndarray], dt: DTypeLike) -> np.ndarray:
    """``gather`` / ``dynamic_slice`` with constant indices: the primitive itself runs on the operand's
    flat positions (+1; 0 marks a filled out-of-bounds element), and its result picks the nodes."""
    pos = np.arange(1, ins[0].size + 1, dtype=np.int64).reshape(ins[0].shape)
    idx = [np.asarray(a.tolist(), dtype=v.aval.dtype) for a, v in zip(ins[1:], eqn.invars[1:])]
    kw = dict(eqn.params)
    if eqn.primitive.name == "gather" and kw.get("fill_value") is not None:
        kw["fill_value"] = 0
    with jax.ensure_compile_time_eval():
        sel = np.asarray(eqn.primitive.bind(jnp.asarray(pos), *[jnp.asarray(i) for i in idx], **kw))
    flat = ins[0].reshape(-1)
    fill = const(np.nan if np.dtype(dt).kind == "f" else 0, dt)
    out = np.empty(sel.shape, dtype=object)
    for j, k in np.ndenumerate(sel):
        out[j] = flat[k - 1] if k > 0 else fill
    return out


def _is_constant(a: np.ndarray) -> bool:
    return not any(is_sym(e) for e in np.asarray(a, dtype=object).reshape(-1))


def _arith(
    B: Builder, eqn: Any, ins: Sequence[np.ndarray], dt: DTypeLike, shp: tuple[int, ...]
) -> list[np.ndarray] | None:
    """Output node arrays of an arithmetic equation, or ``None`` if ``eqn`` is not arithmetic."""
    name, p = eqn.primitive.name, eqn.params
    if name in UNARY:
        return [_elementwise(lambda a: B.unary(name, a, dt), ins, shp)]
    if name in BINARY or name in ALIASES:
        op = ALIASES.get(name, name)
        return [_elementwise(lambda a, b: B.binary(op, a, b, dt), ins, shp)]
    if name == "integer_pow":
        return [_elementwise(lambda a: B.integer_pow(a, p["y"], dt), ins, shp)]
    if name == "convert_element_type":
        return [_elementwise(lambda a: B.convert(a, p["new_dtype"]), ins, shp)]
    if name == "select_n":
        return [_elementwise(lambda pr, *cs: B.select(pr, list(cs), dt), ins, shp)]
    if name == "clamp":
        return [_elementwise(lambda lo, x, hi: B.binary("min", B.binary("max", x, lo, dt), hi, dt), ins, shp)]
    if name == "dot_general":
        return [_dot_general(B, ins[0], ins[1], p["dimension_numbers"], dt)]
    if name in _REDUCTIONS:
        op, init = _REDUCTIONS[name]
        return [_reduce(B, ins[0], p["axes"], op, init, dt)]
    return None


def _equation(B: Builder, eqn: Any, ins: list[np.ndarray], core: types.ModuleType) -> list[np.ndarray]:
    """The output node arrays of one equation."""
    name, p = eqn.primitive.name, eqn.params
    oav = eqn.outvars[0].aval
    # an output without a dtype (a token) has None; only the arithmetic and the gathers read it
    dt: Any = getattr(oav, "dtype", None)
    shp: tuple[int, ...] = getattr(oav, "shape", ())
    sub = next((p[k] for k in _CALL_PRIMS.get(name, ()) if p.get(k) is not None), None)
    if sub is not None:
        inner = sub.jaxpr if isinstance(sub, core.ClosedJaxpr) else sub
        return scalarise(inner, sub.consts if isinstance(sub, core.ClosedJaxpr) else (), ins, B)
    if name in _IDENTITY_PRIMS:
        return list(ins)
    if name in _STRUCTURAL:
        return [_STRUCTURAL[name](ins, p)]
    if name in ("gather", "dynamic_slice") and all(_is_constant(a) for a in ins[1:]):
        return [_constant_index_gather(eqn, ins, dt)]
    outs = _arith(B, eqn, ins, dt, shp)
    if outs is None:
        raise CodegenError(
            f"primitive '{name}' is not supported by jaxaero.codegen "
            f"(supported: elementwise, select_n, dot_general, reductions, structural ops; "
            f"no control flow, gathers or LAPACK calls)"
        )
    return outs


def scalarise(jaxpr: Any, consts: Sequence[ArrayLike], args: Sequence[np.ndarray], B: Builder) -> list[np.ndarray]:
    """The output node arrays of ``jaxpr`` evaluated on the node arrays ``args`` (constants ``consts``)."""
    from jax._src import core  # noqa: PLC0415

    env: dict[Any, np.ndarray] = {}  # jaxpr variable -> its node array

    def read(a: Any) -> np.ndarray:
        if isinstance(a, core.Literal):
            # jax types a literal's aval as any abstract value; a literal's is always a ShapedArray
            return _const_array(a.val, a.aval.dtype)  # type: ignore[attr-defined]
        return env[a]

    for v, c in zip(jaxpr.constvars, consts):
        env[v] = _const_array(np.asarray(c), v.aval.dtype)
    for v, a in zip(jaxpr.invars, args):
        env[v] = a
    for eqn in jaxpr.eqns:
        outs = _equation(B, eqn, [read(a) for a in eqn.invars], core)
        for v, o in zip(eqn.outvars, outs):
            if not isinstance(v, core.DropVar):
                o = np.asarray(o, dtype=object) if isinstance(o, np.ndarray) else _obj(o)
                env[v] = o.reshape(v.aval.shape)
    return [read(a) for a in jaxpr.outvars]


class Traced(NamedTuple):
    """A traced and scalarised function (:func:`trace_graph`)."""

    graph: Graph  #: the scalar DAG
    outs: list[np.ndarray]  #: per output leaf, an object array of nodes/constants of its shape
    in_tree: Any  #: pytree of the positional arguments
    in_specs: list[LeafSpec]  #: per input leaf ``(shape, dtype name)``, explicit inputs then lifted ones
    out_tree: Any  #: pytree of the result
    out_specs: list[LeafSpec]  #: per output leaf ``(shape, dtype name)``
    flat_fun: Callable[..., tuple[Any, ...]]  #: flat inputs -> flat outputs, in JAX (for derivatives)
    lifted: list[Any]  #: closed-over tracers that became trailing inputs
    in_paths: list[tuple[Any, ...]]  #: per explicit input leaf, its pytree path
    out_paths: list[tuple[Any, ...]]  #: per output leaf, its pytree path


def _specs(flat_args: Sequence[Any]) -> list[jax.ShapeDtypeStruct]:
    return [
        jax.ShapeDtypeStruct(np.shape(a), np.dtype(a.dtype if hasattr(a, "dtype") else np.result_type(a)))
        for a in flat_args
    ]


def trace_graph(fun: Callable[..., Any], example_args: tuple[Any, ...], lift: bool = False) -> Traced:
    """Trace ``fun(*example_args)``, simplify and scalarise it (:class:`Traced`); with ``lift``,
    closed-over tracers become trailing inputs (``lifted``), else they raise :class:`TracedClosureError`."""
    from jax._src import core  # noqa: PLC0415

    path_leaves, in_tree = jax.tree_util.tree_flatten_with_path(example_args)
    in_paths = [pth for pth, _ in path_leaves]
    specs = _specs([leaf for _, leaf in path_leaves])
    box: dict[str, Any] = {}  # the result's pytree and paths, seen while tracing

    def flat_fun(*flat: jax.Array) -> tuple[Any, ...]:
        res = fun(*jax.tree_util.tree_unflatten(in_tree, list(flat)))
        pl, box["tree"] = jax.tree_util.tree_flatten_with_path(res)
        box["paths"] = [pth for pth, _ in pl]
        return tuple(leaf for _, leaf in pl)

    closed, out_shape = jax.make_jaxpr(flat_fun, return_shape=True)(*specs)
    out_leaves, out_tree, out_paths = list(out_shape), box["tree"], box["paths"]
    traced = [i for i, c in enumerate(closed.consts) if isinstance(c, jax.core.Tracer)]
    lifted = [closed.consts[i] for i in traced]
    if traced and not lift:
        raise TracedClosureError(
            "the function closes over traced values (e.g. parameters under jit/vmap/grad); "
            "C code needs them concrete: pass them as arguments or build the function "
            "from concrete values"
        )
    if traced:
        n_exp = len(specs)
        base_consts = list(closed.consts)
        cj = closed.jaxpr

        def flat_fun(*flat: jax.Array) -> tuple[Any, ...]:  # noqa: F811  (explicit inputs, then the lifted values) -> outputs
            cs = list(base_consts)
            for i, v in zip(traced, flat[n_exp:]):
                cs[i] = v
            return tuple(core.eval_jaxpr(cj, cs, *flat[:n_exp]))

        for i in traced:
            c = closed.consts[i]
            specs.append(jax.ShapeDtypeStruct(np.shape(c), np.dtype(c.dtype)))
        closed = jax.make_jaxpr(flat_fun)(*specs)
        if any(isinstance(c, jax.core.Tracer) for c in closed.consts):
            raise TracedClosureError("internal: traced constants remained after lifting")
    jaxpr, consts = simplify_jaxpr(closed, core)
    g = Graph()
    B = Builder(g)
    args: list[np.ndarray] = []
    for k, s in enumerate(specs):
        a = np.empty(s.shape, dtype=object)
        for j, idx in enumerate(np.ndindex(s.shape)):
            a[idx] = g.input(k, j, s.dtype)
        args.append(a)
    outs = scalarise(jaxpr, consts, args, B)
    in_specs = [(tuple(s.shape), np.dtype(s.dtype).name) for s in specs]
    out_specs = [(tuple(o.shape), np.dtype(o.dtype).name) for o in out_leaves]
    outs = [np.asarray(o, dtype=object).reshape(s) for o, (s, _) in zip(outs, out_specs)]
    return Traced(g, outs, in_tree, in_specs, out_tree, out_specs, flat_fun, lifted, in_paths, out_paths)
