"""Shrink a traced function before higher-order differentiation: inline, fold, simplify, CSE and DCE.

Taylor mode multiplies the size of a graph by roughly ``K^2`` at order ``K``, and nested derivative
constructions (``L_f^2 h``, ``L_g L_f h``, ``f`` and ``g`` evaluated separately) repeat the same
sub-expressions many times. Taylor mode also multiplies by series terms that are identically zero (the
explicit zero coefficients of the auxiliary chain, ``jnp.zeros`` tangents, constant parameters), and
``jax.linearize`` / ``vmap`` add packing and unpacking (``concatenate`` then ``slice``) that hides which
rows are used. JAX traces do not simplify any of this (XLA does, but only after the expensive tracing,
differentiation and lowering). :func:`compact` traces ``fun`` once and, in one forward pass over its
jaxpr,

* inlines nested ``jit`` calls,
* folds equations whose inputs are all constants (evaluated at compaction time, outputs up to
  ``_FOLD_LIMIT`` elements),
* propagates zeros and ones: ``x * 0 -> 0``, ``x * 1 -> x``, ``x + 0 -> x``, ``x - 0 -> x``,
  ``0 - x -> -x``, ``0 / x -> 0``, ``x / 1 -> x``, ``dot_general`` with a zero operand ``-> 0``,
  ``select_n`` with a constant predicate or identical cases, ``integer_pow(x, 1) -> x``,
  ``-(-x) -> x``; zeros through the structural primitives follow from constant folding,
* simplifies structure so that dead rows become visible: ``slice(concatenate(...))`` inside one piece
  ``-> slice(piece)``, ``slice(slice(x)) -> slice(x)``, ``reshape(reshape(x)) -> reshape(x)``,
  identity ``slice``/``reshape``/``transpose``/``broadcast_in_dim``/``convert_element_type``/``squeeze``
  ``-> x``, ``concatenate`` of the adjacent slices of one array that cover it ``-> the array``,
* merges identical equations (common-sub-expression elimination) and drops unused ones (dead-code
  elimination),

and returns an equivalent function that evaluates the smaller jaxpr.

Exactness: every rewrite is an algebraic identity in IEEE arithmetic for finite operands, so the
result equals the original to float64 rounding (in practice bit for bit, except that folded constants
are computed once in numpy/XLA instead of inside the graph). The one deliberate difference: ``x * 0``
and ``0 / x`` fold to ``0`` even where ``x`` is ``inf``/``NaN`` (a zero Taylor coefficient times a
singular value), so a singular state shows up through the non-zero terms only; callers that must flag
singular points check their own denominators (as ``jaxaero.control.qsf`` does).

This uses JAX's internal jaxpr API (``jax._src.core``). If simplifying a traced function fails (a
primitive or parameter layout the rewrites do not know), :func:`compact` warns once per function and
error, naming both (:class:`SimplifyWarning`), and returns the traced function unsimplified: correct,
only slower. Errors of the function itself (it does not trace) are raised.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from types import ModuleType
from typing import Any, TypeAlias

import jax
import numpy as np

from jaxaero.jaxpr._numpy import NP_RULES, apply_rule, eval_jaxpr_numpy

__all__ = ["compact", "Compacted", "simplify_jaxpr", "count_eqns", "eqn_histogram", "numpy_version", "SimplifyWarning"]

#: an operand of a jaxpr equation: a ``Var`` or a ``Literal`` of ``jax._src.core`` (JAX's internal module is
#: passed in as ``core``, so these are not typed more closely)
Atom: TypeAlias = Any
#: what :meth:`_Simplifier.rewrite` returns: an atom equal to the output, ``("eqn", replacement)``, or None
Rewrite: TypeAlias = "Atom | tuple[str, Any] | None"


class SimplifyWarning(RuntimeWarning):
    """The simplifier could not rewrite a traced function; it runs unsimplified (same values, slower)."""


#: largest constant (number of elements) that constant folding materialises
_FOLD_LIMIT = 1 << 16

#: primitives never evaluated at compaction time (randomness state, effects, sub-computations)
_NO_FOLD = {
    "rng_bit_generator",
    "random_bits",
    "random_seed",
    "random_wrap",
    "random_unwrap",
    "custom_jvp_call",
    "custom_vjp_call",
    "custom_vjp_call_jaxpr",
    "while",
    "cond",
    "scan",
    "pjit",
    "jit",
    "closed_call",
    "core_call",
    "remat",
    "checkpoint",
    "custom_lin",
    "debug_callback",
    "pure_callback",
    "io_callback",
}


def count_eqns(fun: Callable[..., Any], *args: Any) -> int:
    """Number of top-level equations in the jaxpr of ``fun(*args)``."""
    return len(jax.make_jaxpr(fun)(*args).jaxpr.eqns)


def eqn_histogram(fun: Callable[..., Any], *args: Any, top: int = 20) -> list[tuple[str, int]]:
    """``[(primitive name, count), ...]`` of the top-level jaxpr of ``fun(*args)``, most frequent first."""
    from collections import Counter  # noqa: PLC0415

    c = Counter(e.primitive.name for e in jax.make_jaxpr(fun)(*args).jaxpr.eqns)
    return c.most_common(top)


# ----------------------------------------------------------------------------------------------
# helpers


def _fresh(core: ModuleType, aval: Any) -> Any:
    try:
        return core.Var(aval)
    except TypeError:  # older signature Var(suffix, aval)
        return core.Var("", aval)


def _hashable(p: Any) -> Any:
    if isinstance(p, (list, tuple)):
        return tuple(_hashable(q) for q in p)
    if isinstance(p, dict):
        return tuple(sorted((k, _hashable(v)) for k, v in p.items()))
    if isinstance(p, np.ndarray):
        return ("nd", p.dtype.str, p.shape, p.tobytes())
    hash(p)
    return p


def _has_subjaxpr(params: Mapping[str, Any], core: ModuleType) -> bool:
    for p in params.values():
        if isinstance(p, (core.Jaxpr, core.ClosedJaxpr)):
            return True
        if isinstance(p, (list, tuple)) and any(isinstance(q, (core.Jaxpr, core.ClosedJaxpr)) for q in p):
            return True
    return False


class _Consts:
    """Interned constants: one :class:`Literal` per distinct (dtype, shape, bytes) value."""

    def __init__(self, core: ModuleType) -> None:
        self.core = core
        self.table: dict[tuple[Any, ...], Atom] = {}  # (dtype, shape, weak type, bytes) -> Literal
        self.info: dict[int, tuple[tuple[str, int], bool, bool]] = {}  # id(Literal) -> (key, is_zero, is_one)

    def literal(self, val: Any, aval: Any) -> Atom:
        val = np.asarray(val, dtype=aval.dtype)
        if val.shape != tuple(aval.shape):
            val = np.broadcast_to(val, aval.shape)
        key = (val.dtype.str, val.shape, bool(getattr(aval, "weak_type", False)), val.tobytes())
        lit = self.table.get(key)
        if lit is None:
            if val.ndim == 0:
                lit = self.core.Literal(val[()], aval)
            else:
                val = np.ascontiguousarray(val)
                val.flags.writeable = False
                lit = self.core.Literal(val, aval)
            self.table[key] = lit
            try:
                z = bool(np.all(val == 0)) and val.dtype != np.bool_
                o = bool(np.all(val == 1)) and val.dtype != np.bool_
            except (TypeError, ValueError):  # a dtype without numeric comparison (PRNG keys)
                z = o = False
            self.info[id(lit)] = (("c", len(self.table)), z, o)
        return lit

    def adopt(self, lit: Atom) -> Atom:
        """Intern a literal found in a traced jaxpr (scalars from weak-typed Python numbers)."""
        if id(lit) in self.info:
            return lit
        try:
            aval = lit.aval
            if not hasattr(aval, "shape") or not hasattr(aval, "dtype"):
                return lit
            return self.literal(lit.val, aval)
        except (TypeError, ValueError):  # not representable as a NumPy array (an extended dtype)
            return lit

    def key(self, a: Atom) -> tuple[str, int]:
        inf = self.info.get(id(a))
        return inf[0] if inf is not None else ("lit-id", id(a))

    def is_zero(self, a: Atom) -> bool:
        inf = self.info.get(id(a))
        return inf is not None and inf[1]

    def is_one(self, a: Atom) -> bool:
        inf = self.info.get(id(a))
        return inf is not None and inf[2]


def _same_type(a: Atom, aval: Any) -> bool:
    """``a`` can stand in for a value of type ``aval`` (same shape and dtype)."""
    return tuple(a.aval.shape) == tuple(aval.shape) and a.aval.dtype == aval.dtype


# ----------------------------------------------------------------------------------------------
# the forward pass

#: primitives whose rewrites are algebraic identities (:meth:`_Simplifier.rewrite_algebraic`)
_ALGEBRAIC = frozenset({"mul", "add", "add_any", "sub", "div", "neg", "dot_general", "integer_pow", "select_n"})


class _Simplifier:
    def __init__(self, core: ModuleType) -> None:
        self.core = core
        self.consts = _Consts(core)
        self.subst: dict[Atom, Atom] = {}  # traced Var -> the atom that replaces it
        self.seen: dict[tuple[Any, ...], list[Atom]] = {}  # equation key -> its outputs (CSE)
        self.defn: dict[Atom, Any] = {}  # new Var -> the emitted equation defining it
        self.eqns: list[Any] = []
        self.n_folded = 0

    # atoms -----------------------------------------------------------------------------------
    def is_lit(self, a: Atom) -> bool:
        return isinstance(a, self.core.Literal)

    def read(self, v: Atom) -> Atom:
        if self.is_lit(v):
            return self.consts.adopt(v)
        return self.subst.get(v, v)

    def getdef(self, a: Atom) -> Any | None:
        return None if self.is_lit(a) else self.defn.get(a)

    def bind_out(self, ov: Atom, atom: Atom) -> None:
        if not isinstance(ov, self.core.DropVar):
            self.subst[ov] = atom

    def zero(self, aval: Any) -> Atom:
        return self.consts.literal(np.zeros(aval.shape, aval.dtype), aval)

    # constant folding --------------------------------------------------------------------------
    def try_fold(self, eqn: Any, invars: Sequence[Atom]) -> bool:
        core = self.core
        if eqn.effects or eqn.primitive.name in _NO_FOLD or _has_subjaxpr(eqn.params, core):
            return False
        if not all(self.is_lit(a) for a in invars):
            return False
        avals = [ov.aval for ov in eqn.outvars]
        if not all(hasattr(av, "shape") and hasattr(av, "dtype") for av in avals):
            return False
        if any(int(np.prod(av.shape)) > _FOLD_LIMIT for av in avals):
            return False
        name = eqn.primitive.name
        outs = None
        if name in NP_RULES and not eqn.primitive.multiple_results:
            # NumPy evaluates the constant (an eager JAX bind compiles one XLA program per primitive and
            # shape, tens of milliseconds each, and a QSF build has hundreds of them); where NumPy
            # cannot (a parameter it does not take, an extended dtype), JAX binds it below
            try:
                vals = [np.asarray(a.val, dtype=a.aval.dtype) for a in invars]
                o = np.asarray(apply_rule(name, vals, eqn.params), dtype=avals[0].dtype)
                if o.shape == tuple(avals[0].shape):
                    outs = [o]
            except (TypeError, ValueError):
                outs = None
        if outs is None:
            with jax.ensure_compile_time_eval():
                params = eqn.primitive.get_bind_params(eqn.params)
                out = eqn.primitive.bind(*[a.val for a in invars], **params)
            outs = out if eqn.primitive.multiple_results else [out]
        lits = [self.consts.literal(np.asarray(o), av) for o, av in zip(outs, avals)]
        for ov, lit in zip(eqn.outvars, lits):
            self.bind_out(ov, lit)
        self.n_folded += 1
        return True

    # algebraic and structural rewrites ------------------------------------------------------------
    def rewrite(self, eqn: Any, invars: Sequence[Atom]) -> Rewrite:
        """Return an atom equal to the (single) output, a replacement equation, or ``None``."""
        name = eqn.primitive.name
        out = eqn.outvars[0].aval
        if name in _ALGEBRAIC:
            return self.rewrite_algebraic(eqn, invars, out)
        if name == "slice":
            return self.rewrite_slice(eqn, invars[0], out)
        if name == "concatenate":
            return self.rewrite_concat(eqn, invars, out)
        return self.rewrite_identity(eqn, invars, out)

    def rewrite_algebraic(self, eqn: Any, invars: Sequence[Atom], out: Any) -> Rewrite:
        """The zeros and ones of the module docstring, ``-(-x)`` and the constant or trivial ``select_n``."""
        name = eqn.primitive.name
        C = self.consts
        z = [C.is_zero(a) for a in invars]
        o = [C.is_one(a) for a in invars]
        if name == "mul":
            if z[0] or z[1]:
                return self.zero(out)
            if o[1]:
                return keep_atom(invars[0], out)
            if o[0]:
                return keep_atom(invars[1], out)
        elif name in ("add", "add_any"):
            if z[1]:
                return keep_atom(invars[0], out)
            if z[0]:
                return keep_atom(invars[1], out)
        elif name == "sub":
            if z[1]:
                return keep_atom(invars[0], out)
            if z[0] and _same_type(invars[1], out):
                return ("eqn", eqn.replace(primitive=jax.lax.neg_p, params={}, invars=[invars[1]]))
        elif name == "div":
            if z[0]:
                return self.zero(out)
            if o[1]:
                return keep_atom(invars[0], out)
        elif name == "neg":
            d = self.getdef(invars[0])
            if d is not None and d.primitive.name == "neg":
                return keep_atom(d.invars[0], out)
        elif name == "dot_general":
            if z[0] or z[1]:
                return self.zero(out)
        elif name == "integer_pow":
            if eqn.params.get("y") == 1:
                return keep_atom(invars[0], out)
        elif name == "select_n":
            pred, cases = invars[0], invars[1:]
            if all(c is cases[0] for c in cases[1:]):
                return keep_atom(cases[0], out)
            if self.is_lit(pred):
                pv = np.asarray(pred.val)
                if pv.size and np.all(pv == pv.flat[0]):
                    return keep_atom(cases[int(pv.flat[0])], out)
            if all(C.is_zero(c) for c in cases):
                return self.zero(out)
        return None

    def rewrite_identity(self, eqn: Any, invars: Sequence[Atom], out: Any) -> Rewrite:
        """Identity ``convert_element_type``/copies/``reshape``/``squeeze``/``transpose``/``broadcast_in_dim``
        ``-> x``, and ``reshape(reshape(x)) -> reshape(x)``."""
        name = eqn.primitive.name
        if name in ("convert_element_type", "copy", "copy_p", "reduce_precision"):
            if (
                not self.is_lit(invars[0])
                and _same_type(invars[0], out)
                and (
                    name != "convert_element_type"
                    or getattr(invars[0].aval, "weak_type", False) == getattr(out, "weak_type", False)
                )
            ):
                return invars[0]
        elif name == "reshape":
            a = invars[0]
            if eqn.params.get("dimensions") is None:
                if _same_type(a, out):
                    return a
                d = self.getdef(a)
                if d is not None and d.primitive.name == "reshape" and d.params.get("dimensions") is None:
                    src = d.invars[0]
                    if _same_type(src, out):
                        return src
                    return ("eqn", eqn.replace(invars=[src]))
        elif name == "squeeze":
            if not eqn.params.get("dimensions") and _same_type(invars[0], out):
                return invars[0]
        elif name == "transpose":
            perm = tuple(eqn.params.get("permutation", ()))
            if perm == tuple(range(len(perm))):
                return keep_atom(invars[0], out)
        elif name == "broadcast_in_dim":
            a = invars[0]
            if (
                len(invars) == 1
                and _same_type(a, out)
                and tuple(eqn.params.get("broadcast_dimensions", ())) == tuple(range(len(out.shape)))
            ):
                return a
        return None

    def rewrite_slice(self, eqn: Any, a: Atom, out: Any) -> Rewrite:
        p = eqn.params
        if p.get("strides") not in (None, ()) and any(s != 1 for s in p["strides"]):
            return None
        start, limit = list(p["start_indices"]), list(p["limit_indices"])
        if _same_type(a, out) and all(s == 0 for s in start):
            return a
        d = self.getdef(a)
        if d is None:
            return None
        if d.primitive.name == "slice":
            q = d.params
            if q.get("strides") not in (None, ()) and any(s != 1 for s in q["strides"]):
                return None
            s0 = list(q["start_indices"])
            new_start = [s + t for s, t in zip(start, s0)]
            new_limit = [lim + t for lim, t in zip(limit, s0)]
            return (
                "eqn",
                eqn.replace(
                    invars=[d.invars[0]], params=dict(p, start_indices=tuple(new_start), limit_indices=tuple(new_limit))
                ),
            )
        if d.primitive.name == "concatenate":
            ax = d.params["dimension"]
            off = 0
            for piece in d.invars:
                n = piece.aval.shape[ax]
                if start[ax] >= off and limit[ax] <= off + n:
                    ns, nl = list(start), list(limit)
                    ns[ax] -= off
                    nl[ax] -= off
                    if all(s == 0 for s in ns) and tuple(nl) == tuple(piece.aval.shape):
                        return keep_atom(piece, out)
                    if self.is_lit(piece):
                        return None  # constant folding handles literal pieces
                    return (
                        "eqn",
                        eqn.replace(invars=[piece], params=dict(p, start_indices=tuple(ns), limit_indices=tuple(nl))),
                    )
                off += n
        return None

    def rewrite_concat(self, eqn: Any, invars: Sequence[Atom], out: Any) -> Atom | None:
        if len(invars) == 1:
            return invars[0] if _same_type(invars[0], out) else None
        ax = eqn.params["dimension"]
        src, pos = None, 0
        for a in invars:
            d = self.getdef(a)
            if d is None or d.primitive.name != "slice":
                return None
            q = d.params
            if q.get("strides") not in (None, ()) and any(s != 1 for s in q["strides"]):
                return None
            base = d.invars[0]
            if src is None:
                src = base
            elif base is not src:
                return None
            shp = src.aval.shape
            for k in range(len(shp)):
                if k == ax:
                    if q["start_indices"][k] != pos:
                        return None
                    pos = q["limit_indices"][k]
                elif q["start_indices"][k] != 0 or q["limit_indices"][k] != shp[k]:
                    return None
        if src is not None and pos == src.aval.shape[ax] and _same_type(src, out):
            return src
        return None

    # emission ---------------------------------------------------------------------------------
    def emit(self, eqn: Any, invars: Sequence[Atom]) -> None:
        core = self.core
        prim = eqn.primitive
        if prim.name in ("pjit", "jit") and "jaxpr" in eqn.params and not getattr(eqn.params["jaxpr"], "consts", ()):
            inner = eqn.params["jaxpr"].jaxpr
            for iv, a in zip(inner.invars, invars):
                self.subst[iv] = a
            for e in inner.eqns:
                self.emit(e, [self.read(v) for v in e.invars])
            for ov, iv in zip(eqn.outvars, inner.outvars):
                self.bind_out(ov, self.read(iv))
            return
        if self.try_fold(eqn, invars):
            return
        if not eqn.effects and len(eqn.outvars) == 1 and not prim.multiple_results:
            r = self.rewrite(eqn, invars)
            if r is not None:
                if isinstance(r, tuple):  # a replacement equation: emit it instead (may simplify further)
                    new = r[1]
                    self.emit(new, list(new.invars))
                    # the replacement keeps eqn.outvars, so subst[eqn.outvars[0]] is now set
                    return
                self.bind_out(eqn.outvars[0], r)
                self.n_folded += 1
                return
        key = None
        if not eqn.effects:
            try:
                params = tuple(sorted((k, _hashable(p)) for k, p in eqn.params.items()))
                key = (prim, tuple(self.consts.key(v) if self.is_lit(v) else ("var", id(v)) for v in invars), params)
                hash(key)
            except TypeError:  # an unhashable parameter: this equation is not merged with others
                key = None
        if key is not None and key in self.seen:
            for ov, prev in zip(eqn.outvars, self.seen[key]):
                self.bind_out(ov, prev)
            return
        # fresh output variables: an inlined jaxpr may be inlined more than once (same Var objects)
        outs = []
        for ov in eqn.outvars:
            if isinstance(ov, core.DropVar):
                outs.append(ov)
            else:
                nv = _fresh(core, ov.aval)
                self.subst[ov] = nv
                outs.append(nv)
        new = eqn.replace(invars=list(invars), outvars=outs)
        self.eqns.append(new)
        for nv in outs:
            if not isinstance(nv, core.DropVar):
                self.defn[nv] = new
        if key is not None:
            self.seen[key] = list(outs)


def keep_atom(a: Atom, aval: Any) -> Atom | None:
    return a if _same_type(a, aval) else None


def _dce(eqns: Sequence[Any], outvars: Iterable[Atom], core: ModuleType) -> list[Any]:
    """Drop equations none of whose outputs is used (equations with effects are kept)."""
    live = {id(v) for v in outvars if isinstance(v, core.Var)}
    kept = []
    for e in reversed(eqns):
        if e.effects or any(id(v) in live for v in e.outvars if not isinstance(v, core.DropVar)):
            kept.append(e)
            for v in e.invars:
                if isinstance(v, core.Var):
                    live.add(id(v))
    kept.reverse()
    return kept


def simplify_jaxpr(closed: Any, core: ModuleType | None = None) -> tuple[Any, list[Any]]:
    """``(jaxpr, consts)``: ``closed`` (a ``ClosedJaxpr``) inlined, folded, simplified, CSE'd and DCE'd.

    The returned jaxpr may have :class:`Literal` outputs (constant results); evaluate it with
    ``jax.core.eval_jaxpr``-style interpreters that read literals (``jax._src.core.eval_jaxpr`` does).
    """
    if core is None:
        from jax._src import core as jax_core  # noqa: PLC0415

        core = jax_core
    jaxpr = closed.jaxpr
    s = _Simplifier(core)
    # small closed-over constants become foldable literals; large ones stay constvars
    keep_cv, keep_c = [], []
    for cv, c in zip(jaxpr.constvars, closed.consts):
        try:
            arr = np.asarray(c)
            ok = arr.size <= _FOLD_LIMIT and arr.dtype.kind in "biufc"
        except (TypeError, ValueError):  # not a NumPy array (a tracer, an extended dtype)
            ok = False
        if ok:
            s.subst[cv] = s.consts.literal(arr, cv.aval)
        else:
            keep_cv.append(cv)
            keep_c.append(c)
    for eqn in jaxpr.eqns:
        s.emit(eqn, [s.read(v) for v in eqn.invars])
    outvars = [s.read(v) for v in jaxpr.outvars]
    eqns = _dce(s.eqns, outvars, core)
    return jaxpr.replace(constvars=keep_cv, eqns=eqns, outvars=outvars), keep_c


#: failures of the rewrites (a primitive or parameter layout they do not expect) that :func:`compact`
#: reports with a warning; anything else is raised
_SIMPLIFY_ERRORS = (TypeError, ValueError, KeyError, IndexError, AttributeError, NotImplementedError)
_WARNED: set[tuple[str, str, str]] = set()


def _warn_once(fun: Callable[..., Any], err: BaseException) -> None:
    name = getattr(fun, "__qualname__", None) or getattr(fun, "__name__", None) or repr(fun)
    key = (name, type(err).__name__, str(err)[:200])
    if key in _WARNED:
        return
    _WARNED.add(key)
    warnings.warn(
        f"jaxaero.jaxpr.compact: simplifying {name} failed ({type(err).__name__}: {err}); "
        f"it runs unsimplified (same values, slower)",
        SimplifyWarning,
        stacklevel=3,
    )


class Compacted:
    """The function :func:`compact` returns: the simplified ``jaxpr`` (its closed-over values ``consts``)
    evaluated by JAX when called, or by NumPy with :meth:`numpy`, on the flattened arguments; the result
    has the original's pytree ``out_tree``."""

    def __init__(self, jaxpr: Any, consts: list[Any], out_tree: Any) -> None:
        self.jaxpr, self.consts, self.out_tree = jaxpr, consts, out_tree

    def __call__(self, *args: Any) -> Any:
        from jax._src import core  # noqa: PLC0415

        flat = jax.tree_util.tree_leaves(args)
        out = core.eval_jaxpr(self.jaxpr, self.consts, *flat)
        out = [jax.numpy.asarray(o) if isinstance(o, np.ndarray) or np.isscalar(o) else o for o in out]
        return jax.tree_util.tree_unflatten(self.out_tree, out)

    def numpy(self, *args: Any) -> Any:
        """The same computation on concrete NumPy arrays (no JAX dispatch; see eval_jaxpr_numpy)."""
        flat = [np.asarray(a) for a in jax.tree_util.tree_leaves(args)]
        return jax.tree_util.tree_unflatten(self.out_tree, eval_jaxpr_numpy(self.jaxpr, self.consts, *flat))


def compact(fun: Callable[..., Any], *example_args: Any) -> Compacted:
    """An equivalent of ``fun`` for arguments shaped like ``example_args``, with a smaller trace.

    Args:
      fun: a JAX-traceable function of (flat or pytree) array arguments.
      *example_args: arrays or ``jax.ShapeDtypeStruct`` s fixing the argument shapes and dtypes.

    Returns:
      a function (:class:`Compacted`) with the same call signature and output pytree (float64-rounding
      identical results; see the module docstring for the one ``0 * inf`` difference). It has
      ``.numpy(*args)``, the same computation evaluated by NumPy (:func:`eval_jaxpr_numpy`; fast for a few
      concrete points), and ``.jaxpr``. If the rewrites fail, a :class:`SimplifyWarning` (once) and the
      unsimplified trace.
    """
    from jax._src import core  # noqa: PLC0415

    closed, out_shape = jax.make_jaxpr(fun, return_shape=True)(*example_args)
    out_tree = jax.tree_util.tree_structure(out_shape)
    try:
        jaxpr, consts = simplify_jaxpr(closed, core)
    except _SIMPLIFY_ERRORS as err:
        _warn_once(fun, err)
        jaxpr, consts = closed.jaxpr, list(closed.consts)
    return Compacted(jaxpr, consts, out_tree)


def numpy_version(fun: Callable[..., Any], *example_args: Any) -> Callable[..., Any]:
    """``fun`` for concrete arguments shaped like ``example_args``, evaluated by NumPy: the compacted
    trace's ``.numpy`` (``fun``'s own if it is already compacted)."""
    own: Callable[..., Any] | None = getattr(fun, "numpy", None)
    return own if own is not None else compact(fun, *example_args).numpy
