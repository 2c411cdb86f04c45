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

This uses JAX's internal jaxpr API; on any failure it returns ``fun`` unchanged (correct, only slower).
"""

from __future__ import annotations

from typing import Callable

import jax
import numpy as np

__all__ = ["compact", "count_eqns", "eqn_histogram", "eval_jaxpr_numpy", "numpy_version"]

#: largest constant (number of elements) that constant folding materialises
_FOLD_LIMIT = 1 << 16

#: dot_general with (output size x contraction size) up to this becomes mul + reduce_sum (unfuse_dots)
_SMALL_DOT = 64

#: primitives never evaluated at compaction time (randomness state, effects, sub-computations)
_NO_FOLD = {"rng_bit_generator", "random_bits", "random_seed", "random_wrap", "random_unwrap",
            "custom_jvp_call", "custom_vjp_call", "custom_vjp_call_jaxpr", "while", "cond", "scan",
            "pjit", "jit", "closed_call", "core_call", "remat", "checkpoint", "custom_lin",
            "debug_callback", "pure_callback", "io_callback"}


def count_eqns(fun: Callable, *args) -> int:
    """Number of top-level equations in the jaxpr of ``fun(*args)``."""
    return len(jax.make_jaxpr(fun)(*args).jaxpr.eqns)


def eqn_histogram(fun: Callable, *args, top: int = 20) -> list:
    """``[(primitive name, count), ...]`` of the top-level jaxpr of ``fun(*args)``, most frequent first."""
    from collections import Counter  # noqa: PLC0415

    c = Counter(e.primitive.name for e in jax.make_jaxpr(fun)(*args).jaxpr.eqns)
    return c.most_common(top)


# ----------------------------------------------------------------------------------------------
# helpers


def _fresh(core, aval):
    try:
        return core.Var(aval)
    except TypeError:  # older signature Var(suffix, aval)
        return core.Var("", aval)


def _hashable(p):
    if isinstance(p, (list, tuple)):
        return tuple(_hashable(q) for q in p)
    if isinstance(p, dict):
        return tuple(sorted((k, _hashable(v)) for k, v in p.items()))
    if isinstance(p, np.ndarray):
        return ("nd", p.dtype.str, p.shape, p.tobytes())
    hash(p)
    return p


def _has_subjaxpr(params, core) -> bool:
    for p in params.values():
        if isinstance(p, (core.Jaxpr, core.ClosedJaxpr)):
            return True
        if isinstance(p, (list, tuple)) and any(isinstance(q, (core.Jaxpr, core.ClosedJaxpr)) for q in p):
            return True
    return False


class _Consts:
    """Interned constants: one :class:`Literal` per distinct (dtype, shape, bytes) value."""

    def __init__(self, core):
        self.core = core
        self.table: dict = {}
        self.info: dict = {}  # id(Literal) -> (key, is_zero, is_one)

    def literal(self, val, aval):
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
            except Exception:
                z = o = False
            self.info[id(lit)] = (("c", len(self.table)), z, o)
        return lit

    def adopt(self, lit):
        """Intern a literal found in a traced jaxpr (scalars from weak-typed Python numbers)."""
        if id(lit) in self.info:
            return lit
        try:
            aval = lit.aval
            if not hasattr(aval, "shape") or not hasattr(aval, "dtype"):
                return lit
            return self.literal(lit.val, aval)
        except Exception:
            return lit

    def key(self, a):
        inf = self.info.get(id(a))
        return inf[0] if inf is not None else ("lit-id", id(a))

    def is_zero(self, a):
        inf = self.info.get(id(a))
        return inf is not None and inf[1]

    def is_one(self, a):
        inf = self.info.get(id(a))
        return inf is not None and inf[2]


def _same_type(a, aval) -> bool:
    """``a`` can stand in for a value of type ``aval`` (same shape and dtype)."""
    return tuple(a.aval.shape) == tuple(aval.shape) and a.aval.dtype == aval.dtype


# ----------------------------------------------------------------------------------------------
# the forward pass


class _Simplifier:
    def __init__(self, core):
        self.core = core
        self.consts = _Consts(core)
        self.subst: dict = {}
        self.seen: dict = {}
        self.defn: dict = {}  # new Var -> the emitted equation defining it
        self.eqns: list = []
        self.n_folded = 0
        self.unfuse_dots = False

    # atoms -----------------------------------------------------------------------------------
    def is_lit(self, a):
        return isinstance(a, self.core.Literal)

    def read(self, v):
        if self.is_lit(v):
            return self.consts.adopt(v)
        return self.subst.get(v, v)

    def getdef(self, a):
        return None if self.is_lit(a) else self.defn.get(a)

    def bind_out(self, ov, atom):
        if not isinstance(ov, self.core.DropVar):
            self.subst[ov] = atom

    def zero(self, aval):
        return self.consts.literal(np.zeros(aval.shape, aval.dtype), aval)

    # constant folding --------------------------------------------------------------------------
    def try_fold(self, eqn, invars) -> bool:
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
        if name in _NP_RULES and not eqn.primitive.multiple_results:
            # NumPy evaluates the constant (an eager JAX bind compiles one XLA program per primitive and
            # shape: about 40 ms each, over a hundred of them per QSF build)
            try:
                vals = [np.asarray(a.val, dtype=a.aval.dtype) for a in invars]
                rule = _NP_RULES[name]
                if name == "integer_pow":
                    o = rule(*vals, eqn.params["y"])
                elif name in _NP_PARAMS:
                    o = rule(*vals, **eqn.params)
                else:
                    o = rule(*vals)
                o = np.asarray(o, dtype=avals[0].dtype)
                if o.shape == tuple(avals[0].shape):
                    outs = [o]
            except Exception:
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
    def rewrite(self, eqn, invars):
        """Return an atom equal to the (single) output, a replacement equation, or ``None``."""
        name = eqn.primitive.name
        out = eqn.outvars[0].aval
        C = self.consts
        z = [C.is_zero(a) for a in invars]
        o = [C.is_one(a) for a in invars]

        def keep(a):
            return a if _same_type(a, out) else None

        if name == "mul":
            if z[0] or z[1]:
                return self.zero(out)
            if o[1]:
                return keep(invars[0])
            if o[0]:
                return keep(invars[1])
        elif name in ("add", "add_any"):
            if z[1]:
                return keep(invars[0])
            if z[0]:
                return keep(invars[1])
        elif name == "sub":
            if z[1]:
                return keep(invars[0])
            if z[0] and _same_type(invars[1], out):
                return ("eqn", eqn.replace(primitive=jax.lax.neg_p, params={}, invars=[invars[1]]))
        elif name == "div":
            if z[0]:
                return self.zero(out)
            if o[1]:
                return keep(invars[0])
        elif name == "neg":
            d = self.getdef(invars[0])
            if d is not None and d.primitive.name == "neg":
                return keep(d.invars[0])
        elif name == "dot_general":
            if z[0] or z[1]:
                return self.zero(out)
        elif name == "integer_pow":
            if eqn.params.get("y") == 1:
                return keep(invars[0])
        elif name == "select_n":
            pred, cases = invars[0], invars[1:]
            if all(c is cases[0] for c in cases[1:]):
                return keep(cases[0])
            if self.is_lit(pred):
                pv = np.asarray(pred.val)
                if pv.size and np.all(pv == pv.flat[0]):
                    return keep(cases[int(pv.flat[0])])
            if all(C.is_zero(c) for c in cases):
                return self.zero(out)
        elif name in ("convert_element_type", "copy", "copy_p", "reduce_precision"):
            if not self.is_lit(invars[0]) and _same_type(invars[0], out) and (
                    name != "convert_element_type"
                    or getattr(invars[0].aval, "weak_type", False) == getattr(out, "weak_type", False)):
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
                return keep(invars[0])
        elif name == "broadcast_in_dim":
            a = invars[0]
            if (len(invars) == 1 and _same_type(a, out)
                    and tuple(eqn.params.get("broadcast_dimensions", ())) == tuple(range(len(out.shape)))):
                return a
        elif name == "slice":
            return self.rewrite_slice(eqn, invars[0], out)
        elif name == "concatenate":
            return self.rewrite_concat(eqn, invars, out)
        return None

    def rewrite_slice(self, eqn, a, out):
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
            return ("eqn", eqn.replace(invars=[d.invars[0]],
                                       params=dict(p, start_indices=tuple(new_start),
                                                   limit_indices=tuple(new_limit))))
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
                    return ("eqn", eqn.replace(invars=[piece],
                                               params=dict(p, start_indices=tuple(ns), limit_indices=tuple(nl))))
                off += n
        return None

    def rewrite_concat(self, eqn, invars, out):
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

    def emit_small_dot(self, eqn, invars) -> bool:
        """Replace a small ``dot_general`` by ``mul`` + ``reduce_sum`` (XLA CPU fuses those, not dots)."""
        (lc, rc), (lb, rb) = eqn.params["dimension_numbers"]
        a, b = invars
        out = eqn.outvars[0].aval
        csize = int(np.prod([a.aval.shape[i] for i in lc])) if lc else 1
        if int(np.prod(out.shape)) * csize > _SMALL_DOT or eqn.params.get("preferred_element_type") not in (
                None, out.dtype) or a.aval.dtype != out.dtype or b.aval.dtype != out.dtype:
            return False
        import jax.numpy as jnp  # noqa: PLC0415

        def as_mul(x, y):
            la = [i for i in range(x.ndim) if i not in lc and i not in lb]
            ra = [i for i in range(y.ndim) if i not in rc and i not in rb]
            xt = jnp.transpose(x, list(lb) + la + list(lc))
            yt = jnp.transpose(y, list(rb) + ra + list(rc))
            B = xt.shape[:len(lb)]
            nb, nl, nr = int(np.prod(B)), int(np.prod([x.shape[i] for i in la])), int(np.prod([y.shape[i] for i in ra]))
            xt = xt.reshape(nb, nl, 1, csize)
            yt = yt.reshape(nb, 1, nr, csize)
            return jnp.sum(xt * yt, axis=-1).reshape(out.shape)

        closed = jax.make_jaxpr(as_mul)(jax.ShapeDtypeStruct(a.aval.shape, a.aval.dtype),
                                        jax.ShapeDtypeStruct(b.aval.shape, b.aval.dtype))
        inner = closed.jaxpr
        if inner.constvars:
            return False
        for iv, v in zip(inner.invars, invars):
            self.subst[iv] = v
        for e in inner.eqns:
            self.emit(e, [self.read(v) for v in e.invars])
        self.bind_out(eqn.outvars[0], self.read(inner.outvars[0]))
        return True

    # emission ---------------------------------------------------------------------------------
    def emit(self, eqn, invars):
        core = self.core
        prim = eqn.primitive
        if (prim.name in ("pjit", "jit") and "jaxpr" in eqn.params
                and not getattr(eqn.params["jaxpr"], "consts", ())):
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
        if prim.name == "dot_general" and self.unfuse_dots and self.emit_small_dot(eqn, invars):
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
                key = (prim, tuple(self.consts.key(v) if self.is_lit(v) else ("var", id(v))
                                   for v in invars), params)
                hash(key)
            except Exception:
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


def keep_atom(a, aval):
    return a if _same_type(a, aval) else None


def _dce(eqns, outvars, core):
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


def simplify_jaxpr(closed, core=None, unfuse_dots: bool = False):
    """``(jaxpr, consts)``: ``closed`` (a ``ClosedJaxpr``) inlined, folded, simplified, CSE'd and DCE'd.

    The returned jaxpr may have :class:`Literal` outputs (constant results); evaluate it with
    ``jax.core.eval_jaxpr``-style interpreters that read literals (``jax._src.core.eval_jaxpr`` does).
    """
    if core is None:
        from jax._src import core  # noqa: PLC0415
    jaxpr = closed.jaxpr
    s = _Simplifier(core)
    s.unfuse_dots = unfuse_dots
    # small closed-over constants become foldable literals; large ones stay constvars
    keep_cv, keep_c = [], []
    for cv, c in zip(jaxpr.constvars, closed.consts):
        try:
            arr = np.asarray(c)
            ok = arr.size <= _FOLD_LIMIT and arr.dtype.kind in "biufc"
        except Exception:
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


def compact(fun: Callable, *example_args, fold: bool = True, unfuse_dots: bool = False) -> Callable:
    """An equivalent of ``fun`` for arguments shaped like ``example_args``, with a smaller trace.

    Args:
      fun: a JAX-traceable function of (flat or pytree) array arguments.
      *example_args: arrays or ``jax.ShapeDtypeStruct`` s fixing the argument shapes and dtypes.
      fold: apply constant folding and the algebraic/structural rewrites (default); ``False`` only
        inlines, CSEs and DCEs (the pre-folding behaviour, kept for comparison).

    Returns:
      a function with the same call signature and output pytree (float64-rounding identical results;
      see the module docstring for the one ``0 * inf`` difference), or ``fun`` itself if JAX's internal
      jaxpr API is not as expected. The returned function has ``.numpy(*args)``, the same computation
      evaluated by NumPy (:func:`eval_jaxpr_numpy`; fast for a few concrete points), and ``.jaxpr``.
    """
    try:
        from jax._src import core  # noqa: PLC0415

        closed, out_shape = jax.make_jaxpr(fun, return_shape=True)(*example_args)
        out_tree = jax.tree_util.tree_structure(out_shape)
        if fold:
            jaxpr3, consts = simplify_jaxpr(closed, core, unfuse_dots=unfuse_dots)
        else:
            jaxpr3, consts = _inline_cse_only(closed, core)

        def fun2(*args):
            flat = jax.tree_util.tree_leaves(args)
            out = core.eval_jaxpr(jaxpr3, consts, *flat)
            out = [jax.numpy.asarray(o) if isinstance(o, np.ndarray) or np.isscalar(o) else o for o in out]
            return jax.tree_util.tree_unflatten(out_tree, out)

        def numpy_fun(*args):
            """The same computation on concrete NumPy arrays (no JAX dispatch; see eval_jaxpr_numpy)."""
            flat = [np.asarray(a) for a in jax.tree_util.tree_leaves(args)]
            return jax.tree_util.tree_unflatten(out_tree, eval_jaxpr_numpy(jaxpr3, consts, *flat))

        fun2.numpy = numpy_fun
        fun2.jaxpr = jaxpr3
        return fun2
    except Exception:  # internal API changed: fall back to the original (correct, just slower)
        return fun


def _inline_cse_only(closed, core):
    s = _Simplifier(core)
    s.try_fold = lambda eqn, invars: False
    s.rewrite = lambda eqn, invars: None
    jaxpr = closed.jaxpr
    for eqn in jaxpr.eqns:
        s.emit(eqn, [s.read(v) for v in eqn.invars])
    outvars = [s.read(v) for v in jaxpr.outvars]
    eqns = _dce(s.eqns, outvars, core)
    return jaxpr.replace(eqns=eqns, outvars=outvars), list(closed.consts)


# ----------------------------------------------------------------------------------------------
# a NumPy interpreter for (compacted) jaxprs
#
# The QSFA decides its structure from a handful of evaluations at probe points. Evaluating a
# 10^4-equation jaxpr eagerly through JAX dispatches (and compiles) every primitive separately
# (about 0.2 ms each); NumPy on the same tiny arrays takes about 1-3 us per equation. The same IEEE
# operations are performed (transcendental functions may differ in the last ulp between NumPy's and
# XLA's libm), so decisions taken with a tolerance are unaffected. Primitives without a NumPy rule are
# bound through JAX (correct, only slower).


def _np_dot_general(a, b, dimension_numbers, **_):
    (lc, rc), (lb, rb) = dimension_numbers
    letters = iter("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ")
    la = [None] * a.ndim
    lbb = [None] * b.ndim
    batch = []
    for i, j in zip(lb, rb):
        c = next(letters)
        la[i] = lbb[j] = c
        batch.append(c)
    for i, j in zip(lc, rc):
        c = next(letters)
        la[i] = lbb[j] = c
    fa = []
    for i in range(a.ndim):
        if la[i] is None:
            la[i] = next(letters)
            fa.append(la[i])
    fb = []
    for j in range(b.ndim):
        if lbb[j] is None:
            lbb[j] = next(letters)
            fb.append(lbb[j])
    spec = f"{''.join(la)},{''.join(lbb)}->{''.join(batch + fa + fb)}"
    return np.einsum(spec, a, b)


def _np_broadcast_in_dim(x, shape, broadcast_dimensions, **_):
    ns = [1] * len(shape)
    for i, d in enumerate(broadcast_dimensions):
        ns[d] = x.shape[i]
    return np.broadcast_to(np.reshape(x, ns), shape)


def _np_slice(x, start_indices, limit_indices, strides=None, **_):
    st = strides or (1,) * x.ndim
    return x[tuple(slice(a, b, s) for a, b, s in zip(start_indices, limit_indices, st))]


def _np_iota(dtype, shape, dimension, **_):
    r = np.arange(shape[dimension], dtype=dtype)
    ns = [1] * len(shape)
    ns[dimension] = shape[dimension]
    return np.broadcast_to(r.reshape(ns), shape)


def _np_select_n(pred, *cases):
    if pred.dtype == np.bool_:
        return np.where(pred, cases[1], cases[0]) if len(cases) == 2 else np.where(pred, cases[-1], cases[0])
    return np.choose(pred, cases)


def _np_div(a, b):
    if np.result_type(a, b).kind in "iu":
        return (np.trunc(np.true_divide(a, b))).astype(np.result_type(a, b))
    return np.true_divide(a, b)


_NP_RULES = {
    "add": np.add, "add_any": np.add, "sub": np.subtract, "mul": np.multiply, "div": _np_div,
    "max": np.maximum, "min": np.minimum, "pow": np.power, "atan2": np.arctan2, "rem": np.fmod,
    "and": np.logical_and, "or": np.logical_or, "eq": np.equal, "ne": np.not_equal, "lt": np.less,
    "le": np.less_equal, "gt": np.greater, "ge": np.greater_equal,
    "neg": np.negative, "sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin,
    "acos": np.arccos, "atan": np.arctan, "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh,
    "exp": np.exp, "log": np.log, "log1p": np.log1p, "expm1": np.expm1, "sqrt": np.sqrt,
    "rsqrt": lambda x: 1.0 / np.sqrt(x), "abs": np.abs, "sign": np.sign, "floor": np.floor,
    "ceil": np.ceil, "not": np.logical_not, "is_finite": np.isfinite, "square": np.square,
    "logistic": lambda x: 1.0 / (1.0 + np.exp(-x)), "exp2": np.exp2, "stop_gradient": lambda x: x,
    "copy": lambda x: x, "copy_p": lambda x: x,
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

# rules whose keyword parameters are passed through (the others take positional operands only)
_NP_PARAMS = {"integer_pow", "convert_element_type", "broadcast_in_dim", "reshape", "squeeze", "expand_dims",
              "transpose", "slice", "concatenate", "stack", "dot_general", "reduce_sum", "reduce_max",
              "reduce_min", "reduce_prod", "iota"}


def eval_jaxpr_numpy(jaxpr, consts, *args):
    """Evaluate ``jaxpr`` (a ``core.Jaxpr``) on NumPy arrays; returns a list of NumPy arrays."""
    from jax._src import core  # noqa: PLC0415

    env: dict = {}

    def read(a):
        if isinstance(a, core.Literal):
            return np.asarray(a.val, dtype=a.aval.dtype)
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
        elif name in _NP_RULES:
            rule = _NP_RULES[name]
            if name in _NP_PARAMS:
                outs = rule(*vals, **eqn.params)
            elif name == "integer_pow":
                outs = rule(*vals, eqn.params["y"])
            else:
                outs = rule(*vals)
            outs = [np.asarray(outs, dtype=eqn.outvars[0].aval.dtype)]
        else:
            import jax.numpy as jnp  # noqa: PLC0415

            res = eqn.primitive.bind(*[jnp.asarray(v) for v in vals], **eqn.params)
            outs = [np.asarray(r) for r in res] if eqn.primitive.multiple_results else [np.asarray(res)]
        for v, o in zip(eqn.outvars, outs):
            if not isinstance(v, core.DropVar):
                env[v] = o
    return [read(a) for a in jaxpr.outvars]


def numpy_version(fun: Callable, *example_args) -> Callable:
    """``fun`` for concrete arguments shaped like ``example_args``, evaluated by NumPy.

    The compacted trace's ``.numpy`` if available; otherwise (compaction fell back) ``fun`` itself with
    its outputs converted to NumPy.
    """
    c = fun if hasattr(fun, "numpy") else compact(fun, *example_args)
    if hasattr(c, "numpy"):
        return c.numpy
    return lambda *a: jax.tree_util.tree_map(np.asarray, fun(*a))
