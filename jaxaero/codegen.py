"""Generate, compile and call C code for a traced JAX function: the thesis's "Matlab Coder" step, from autodiff.

Why: the full-SLS QSF is a graph of ~4 000 small array operations (Taylor-mode series of order 6,
many 4x4 and 16x16 contractions). XLA:CPU turns it into ~750 kernels, and per-kernel overhead and
small-array arithmetic bound it at ~400 us per call and ~3e4 calls per CPU-second (BENCHMARKS.md, "Full-SLS
QSF, session 4"). The thesis authors deployed their Maple-generated controller as Matlab-Coder C++
(3.7 us per call). :func:`c_function` does the same for *any* jaxpr without control flow, starting from
what JAX traced, so the controller is still the one the QSFA computed; nothing is transcribed:

1. trace ``fun`` at the example shapes, inline and simplify the jaxpr (:mod:`jaxaero.control._compact`);
2. **scalarise** it: every array element becomes a node of a scalar expression DAG, built with
   hash-consing (common sub-expressions merge), constant folding and the identities ``x*0 -> 0``,
   ``x*1 -> x``, ``x+0 -> x``, ``0/x -> 0``, ``-(-x) -> x`` (the same policy as ``_compact``: a zero
   Taylor coefficient times a singular value is zero). Structural primitives (slices, reshapes,
   broadcasts, transposes, concatenations) cost nothing; a ``dot_general`` with a constant operand keeps
   only its non-zero products. Only nodes reachable from the outputs are kept;
3. emit one straight-line C function for one call, and a batch loop around it (OpenMP over the batch
   when the compiler supports it), compile it with the system C compiler (``$CC``, default ``cc``)
   into a shared library cached by the hash of its source (``$JAXAERO_CACHE_DIR``, default
   ``~/.cache/jaxaero``; written atomically), and load it with :mod:`ctypes`;
4. call it from NumPy (``.numpy``: no JAX dispatch) or from JAX through :func:`jax.pure_callback`
   (``vmap_method="broadcast_all"``: a vmapped call is one batched C call), so it works under ``jit``,
   ``vmap``, ``lax.scan``; its derivatives (``jvp``, ``grad``) are those of the original JAX function
   (``jax.custom_jvp``), so gradient-based tuning still differentiates the traced graph.
5. on a CUDA GPU the same scalar program runs as one Pallas (Triton) kernel with a lane per batch
   element (:mod:`jaxaero._dag_kernel`; ``gpu=`` option): every thread evaluates the whole function with its
   intermediates in registers (or thread-local spills), reading the inputs once and writing the outputs once, and a ``vmap`` of the call (nested
   ones too) is a single kernel over the batch. Or (``gpu="cuda"``, :mod:`jaxaero._cuda_kernel`) the C
   program itself becomes a CUDA kernel built by nvcc and called as an XLA FFI custom call. (The C
   library is built too: `.numpy`, `.host` and other platforms use it.)

Semantics: IEEE arithmetic in the traced dtype (``double`` for float64, ``float`` for float32), with
``-ffp-contract=off`` (no fused multiply-add) so results do not depend on the machine's FMA units;
``max``/``min`` propagate NaN like XLA, ``sign`` keeps NaN and signed zeros. The result equals XLA's to
rounding: summation order inside contractions and the libm implementation of ``sin``/``cos``/... differ,
so agreement is ~1e-15 relative on well-conditioned outputs (tested), not bit for bit. Within one
machine and compiler, results are deterministic.

Supported: the elementwise arithmetic, comparison, logical and transcendental primitives, ``select_n``,
``clamp``, ``integer_pow``, ``dot_general``, the reductions, ``iota`` and every structural primitive;
nested ``jit`` and ``custom_jvp`` calls are inlined. Control flow (``while``, ``scan``, ``cond``),
gathers/scatters and LAPACK calls are not: :class:`CodegenError` names the primitive. (For small linear
solves write the elimination out, as :func:`jaxaero.control.qsf.small_solve_det` does.)
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import warnings
from typing import Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["c_function", "CFunction", "CodegenError", "TracedClosureError", "compiler_available"]


class CodegenError(RuntimeError):
    """The function cannot be turned into C (unsupported primitive, no compiler, compile failure)."""


class TracedClosureError(CodegenError, ValueError):
    """The function closes over traced values (it would have to be recompiled for every value)."""


# ----------------------------------------------------------------------------------------------
# scalar expression graph


class _Sym:
    """A scalar node of the expression graph (index into ``_Graph.ops``)."""

    __slots__ = ("i",)

    def __init__(self, i: int):
        self.i = i

    def __repr__(self):
        return f"t{self.i}"


def _is_sym(a) -> bool:
    return isinstance(a, _Sym)


_COMMUTATIVE = {"add", "mul", "max", "min", "and", "or", "eq", "ne"}


class _Graph:
    """Hash-consed scalar DAG. Constants are NumPy scalars of their dtype; nodes are :class:`_Sym`."""

    def __init__(self):
        self.ops: list = []          # (op, args tuple, dtype str)
        self.memo: dict = {}

    # -- node construction ---------------------------------------------------------------------
    def _key(self, a):
        return ("s", a.i) if _is_sym(a) else ("c", str(np.asarray(a).dtype), np.asarray(a).tobytes())

    def node(self, op: str, args: tuple, dtype) -> _Sym:
        dtype = np.dtype(dtype).name
        if op in _COMMUTATIVE and len(args) == 2:
            ka, kb = self._key(args[0]), self._key(args[1])
            if kb < ka:
                args = (args[1], args[0])
        key = (op, tuple(self._key(a) for a in args), dtype)
        hit = self.memo.get(key)
        if hit is not None:
            return hit
        s = _Sym(len(self.ops))
        self.ops.append((op, args, dtype))
        self.memo[key] = s
        return s

    def input(self, k: int, j: int, dtype) -> _Sym:
        return self.node("in", (int(k), int(j)), dtype)

    def dtype_of(self, a):
        return np.dtype(self.ops[a.i][2]) if _is_sym(a) else np.asarray(a).dtype


def _const(x, dtype):
    return np.asarray(x, dtype=dtype)[()]


def _is_const_val(a, val) -> bool:
    if _is_sym(a):
        return False
    try:
        return bool(np.asarray(a) == val)
    except Exception:
        return False


# numpy implementations used for constant folding: the rules of _compact's NumPy evaluator, plus cbrt/round
def _fold_tables():
    from jaxaero.control._compact import _NP_RULES  # noqa: PLC0415

    unary = ("neg", "sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh", "exp", "log", "log1p",
             "expm1", "sqrt", "rsqrt", "abs", "sign", "floor", "ceil", "not", "is_finite", "square", "logistic",
             "exp2")
    binary = ("add", "sub", "mul", "max", "min", "pow", "atan2", "rem", "and", "or", "eq", "ne", "lt", "le", "gt",
              "ge")
    fu = {k: _NP_RULES[k] for k in unary}
    fu.update(cbrt=np.cbrt, round=np.round)
    return fu, {k: _NP_RULES[k] for k in binary}


_FOLD_UNARY, _FOLD_BINARY = _fold_tables()


class _Builder:
    """Scalar operations with folding and the algebraic identities of the module docstring."""

    def __init__(self, g: _Graph):
        self.g = g

    def unary(self, op, a, dtype):
        if not _is_sym(a):
            with np.errstate(all="ignore"):
                if op == "not" and np.dtype(dtype).kind != "b":
                    return _const(np.invert(np.asarray(a)), dtype)
                return _const(_FOLD_UNARY[op](np.asarray(a, dtype=self.g.dtype_of(a))), dtype)
        if op == "neg":
            o = self.g.ops[a.i]
            if o[0] == "neg":
                return o[1][0]
        if op == "square":
            return self.binary("mul", a, a, dtype)
        return self.g.node(op, (a,), dtype)

    def binary(self, op, a, b, dtype):
        if not _is_sym(a) and not _is_sym(b):
            with np.errstate(all="ignore"):
                if op == "div":
                    ad = np.asarray(a)
                    if ad.dtype.kind in "iu":
                        return _const(np.trunc(np.true_divide(a, b)), dtype)
                    return _const(np.true_divide(a, b), dtype)
                return _const(_FOLD_BINARY[op](np.asarray(a), np.asarray(b)), dtype)
        isf = np.dtype(dtype).kind == "f"
        if op == "add":
            if _is_const_val(a, 0):
                return b
            if _is_const_val(b, 0):
                return a
        elif op == "sub":
            if _is_const_val(b, 0):
                return a
            if _is_const_val(a, 0) and isf:
                return self.unary("neg", b, dtype)
        elif op == "mul":
            if _is_const_val(a, 0) or _is_const_val(b, 0):
                return _const(0, dtype)
            if _is_const_val(a, 1):
                return b
            if _is_const_val(b, 1):
                return a
            if isf and _is_const_val(a, -1):
                return self.unary("neg", b, dtype)
            if isf and _is_const_val(b, -1):
                return self.unary("neg", a, dtype)
        elif op == "div":
            if _is_const_val(a, 0) and isf:
                return _const(0, dtype)
            if _is_const_val(b, 1):
                return a
        elif op in ("and", "or") and np.dtype(dtype).kind == "b":
            for x, y in ((a, b), (b, a)):
                if not _is_sym(x):
                    if op == "and":
                        return y if bool(x) else _const(False, dtype)
                    return _const(True, dtype) if bool(x) else y
        return self.g.node(op, (a, b), dtype)

    def select(self, pred, cases, dtype):
        if not _is_sym(pred):
            return cases[int(pred)]
        if all(self.g._key(c) == self.g._key(cases[0]) for c in cases[1:]):
            return cases[0]
        if len(cases) != 2:
            out = cases[0]
            for k in range(1, len(cases)):
                is_k = self.binary("eq", pred, _const(k, self.g.dtype_of(pred)), np.bool_)
                out = self.select(is_k, [out, cases[k]], dtype)
            return out
        if self.g.dtype_of(pred).kind != "b":
            pred = self.binary("ne", pred, _const(0, self.g.dtype_of(pred)), np.bool_)
        return self.g.node("select", (pred, cases[0], cases[1]), dtype)

    def convert(self, a, dtype):
        dtype = np.dtype(dtype)
        if not _is_sym(a):
            return _const(np.asarray(a).astype(dtype), dtype)
        if self.g.dtype_of(a) == dtype:
            return a
        return self.g.node("convert", (a,), dtype)

    def integer_pow(self, a, y, dtype):
        if y == 0:
            return _const(1, dtype)
        neg = y < 0
        y = abs(y)
        # exponentiation by squaring, as XLA expands integer_pow
        acc, base = None, a
        while y:
            if y & 1:
                acc = base if acc is None else self.binary("mul", acc, base, dtype)
            y >>= 1
            if y:
                base = self.binary("mul", base, base, dtype)
        return self.binary("div", _const(1, dtype), acc, dtype) if neg else acc


# ----------------------------------------------------------------------------------------------
# jaxpr -> scalar graph


def _obj(x, shape=None):
    a = np.empty(np.shape(x) if shape is None else shape, dtype=object)
    a[...] = x if shape is None else np.broadcast_to(x, shape)
    return a


def _const_array(val, dtype):
    arr = np.asarray(val, dtype=dtype)
    out = np.empty(arr.shape, dtype=object)
    for idx in np.ndindex(arr.shape):
        out[idx] = arr[idx]
    return out


def _elementwise(fn, arrays, out_shape):
    arrays = [np.broadcast_to(a, out_shape) for a in arrays]
    out = np.empty(out_shape, dtype=object)
    for idx in np.ndindex(out_shape):
        out[idx] = fn(*[a[idx] for a in arrays])
    return out


def _dot_general(B: _Builder, a, b, dimension_numbers, dtype):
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
    zero = _const(0, dtype)
    for p in range(nb):
        for i in range(na_):
            for j in range(nbb):
                acc = zero
                for k in range(K):
                    t = B.binary("mul", A3[p, i, k], B3[p, k, j], dtype)
                    acc = B.binary("add", acc, t, dtype)
                out[p, i, j] = acc
    return out.reshape(bshape + fa + fb)


def _reduce(B, x, axes, op, init, dtype):
    axes = tuple(axes)
    keep = [i for i in range(x.ndim) if i not in axes]
    xt = np.transpose(x, keep + list(axes))
    out_shape = tuple(x.shape[i] for i in keep)
    n = int(np.prod([x.shape[i] for i in axes])) if axes else 1
    xt = xt.reshape(out_shape + (n,))
    out = np.empty(out_shape, dtype=object)
    for idx in np.ndindex(out_shape):
        acc = None
        for k in range(n):
            v = xt[idx + (k,)]
            acc = v if acc is None else B.binary(op, acc, v, dtype)
        out[idx] = _const(init, dtype) if acc is None else acc
    return out


_UNARY_PRIMS = {"neg", "sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh", "exp", "log",
                "log1p", "expm1", "sqrt", "rsqrt", "abs", "sign", "floor", "ceil", "not", "is_finite",
                "square", "logistic", "exp2", "cbrt"}
_BINARY_PRIMS = {"add", "add_any", "sub", "mul", "div", "max", "min", "pow", "atan2", "rem", "and", "or",
                 "eq", "ne", "lt", "le", "gt", "ge"}
_IDENTITY_PRIMS = {"stop_gradient", "copy", "copy_p", "optimization_barrier"}


def _scalarise(jaxpr, consts, args, B: _Builder):
    from jax._src import core  # noqa: PLC0415

    env: dict = {}

    def read(a):
        if isinstance(a, core.Literal):
            return _const_array(a.val, a.aval.dtype)
        return env[a]

    for v, c in zip(jaxpr.constvars, consts):
        env[v] = _const_array(np.asarray(c), v.aval.dtype)
    for v, a in zip(jaxpr.invars, args):
        env[v] = a
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        ins = [read(a) for a in eqn.invars]
        p = eqn.params
        oav = eqn.outvars[0].aval
        dt = getattr(oav, "dtype", None)
        shp = getattr(oav, "shape", ())
        sub = None
        if name in ("pjit", "jit", "closed_call", "core_call", "remat", "checkpoint"):
            sub = p.get("jaxpr") or p.get("call_jaxpr")
        elif name == "custom_jvp_call":
            sub = p.get("call_jaxpr")
        elif name in ("custom_vjp_call", "custom_vjp_call_jaxpr"):
            sub = p.get("call_jaxpr") or p.get("fun_jaxpr")
        if sub is not None:
            inner = sub.jaxpr if isinstance(sub, core.ClosedJaxpr) else sub
            cs = sub.consts if isinstance(sub, core.ClosedJaxpr) else ()
            outs = _scalarise(inner, cs, ins, B)
        elif name in _UNARY_PRIMS:
            outs = [_elementwise(lambda a: B.unary(name, a, dt), ins, shp)]
        elif name in _BINARY_PRIMS:
            op = "add" if name == "add_any" else name
            outs = [_elementwise(lambda a, b: B.binary(op, a, b, dt), ins, shp)]
        elif name in _IDENTITY_PRIMS:
            outs = list(ins)
        elif name == "integer_pow":
            outs = [_elementwise(lambda a: B.integer_pow(a, p["y"], dt), ins, shp)]
        elif name == "convert_element_type":
            outs = [_elementwise(lambda a: B.convert(a, p["new_dtype"]), ins, shp)]
        elif name == "select_n":
            outs = [_elementwise(lambda pr, *cs: B.select(pr, list(cs), dt), ins, shp)]
        elif name == "clamp":
            lo, x, hi = ins

            def clamp(lo_, x_, hi_):
                return B.binary("min", B.binary("max", x_, lo_, dt), hi_, dt)
            outs = [_elementwise(clamp, [lo, x, hi], shp)]
        elif name == "dot_general":
            outs = [_dot_general(B, ins[0], ins[1], p["dimension_numbers"], dt)]
        elif name in ("reduce_sum", "reduce_max", "reduce_min", "reduce_prod", "reduce_and", "reduce_or"):
            op, init = {"reduce_sum": ("add", 0), "reduce_max": ("max", -np.inf), "reduce_min": ("min", np.inf),
                        "reduce_prod": ("mul", 1), "reduce_and": ("and", True), "reduce_or": ("or", False)}[name]
            outs = [_reduce(B, ins[0], p["axes"], op, init, dt)]
        elif name == "broadcast_in_dim":
            x = ins[0]
            ns = [1] * len(p["shape"])
            for i, d in enumerate(p["broadcast_dimensions"]):
                ns[d] = x.shape[i]
            outs = [np.broadcast_to(x.reshape(ns), p["shape"]).copy()]
        elif name == "reshape":
            outs = [ins[0].reshape(p["new_sizes"])]
        elif name == "squeeze":
            outs = [np.squeeze(ins[0], axis=tuple(p["dimensions"]))]
        elif name == "expand_dims":
            outs = [np.expand_dims(ins[0], tuple(p["dimensions"]))]
        elif name == "transpose":
            outs = [np.transpose(ins[0], p["permutation"])]
        elif name == "slice":
            st = p.get("strides") or (1,) * ins[0].ndim
            outs = [ins[0][tuple(slice(a, b, s) for a, b, s in zip(p["start_indices"], p["limit_indices"], st))]]
        elif name == "concatenate":
            outs = [np.concatenate(ins, axis=p["dimension"])]
        elif name == "stack":                         # jaxaero.control.lie's stacking primitive
            outs = [np.stack(ins, axis=p["axis"])]
        elif name == "rev":
            outs = [np.flip(ins[0], axis=tuple(p["dimensions"]))]
        elif name == "iota":
            r = np.arange(p["shape"][p["dimension"]], dtype=p["dtype"])
            ns = [1] * len(p["shape"])
            ns[p["dimension"]] = p["shape"][p["dimension"]]
            outs = [_const_array(np.broadcast_to(r.reshape(ns), p["shape"]), p["dtype"])]
        elif name in ("gather", "dynamic_slice") and all(
                not any(_is_sym(e) for e in np.asarray(a, dtype=object).reshape(-1)) for a in ins[1:]):
            # constant indices: run the primitive itself on the operand's flat positions (+1; 0 marks a
            # filled out-of-bounds element) and pick the elements it selects
            pos = np.arange(1, ins[0].size + 1, dtype=np.int64).reshape(ins[0].shape)
            idx = [np.asarray(a.tolist(), dtype=v.aval.dtype) for a, v in zip(ins[1:], eqn.invars[1:])]
            kw = dict(p)
            if name == "gather" and kw.get("fill_value") is not None:
                kw["fill_value"] = 0
            with jax.ensure_compile_time_eval():
                sel = np.asarray(eqn.primitive.bind(jnp.asarray(pos), *[jnp.asarray(i) for i in idx], **kw))
            flat = ins[0].reshape(-1)
            fill = _const(np.nan if np.dtype(dt).kind == "f" else 0, dt)
            out = np.empty(sel.shape, dtype=object)
            for j, k in np.ndenumerate(sel):
                out[j] = flat[k - 1] if k > 0 else fill
            outs = [out]
        elif name == "pad":
            x, pv = ins
            lohi = p["padding_config"]
            if any(interior for (_, _, interior) in lohi) or any(lo < 0 or hi < 0 for (lo, hi, _) in lohi):
                raise CodegenError("pad with interior or negative padding is not supported")
            outs = [np.pad(x, [(lo, hi) for (lo, hi, _) in lohi], constant_values=pv[()])]
        else:
            raise CodegenError(f"primitive '{name}' is not supported by jaxaero.codegen "
                               f"(supported: elementwise, select_n, dot_general, reductions, structural ops; "
                               f"no control flow, gathers or LAPACK calls)")
        for v, o in zip(eqn.outvars, outs):
            if not isinstance(v, core.DropVar):
                o = np.asarray(o, dtype=object) if isinstance(o, np.ndarray) else _obj(o)
                env[v] = o.reshape(v.aval.shape)
    return [read(a) for a in jaxpr.outvars]


# ----------------------------------------------------------------------------------------------
# C emission

_CTYPE = {"float64": "double", "float32": "float", "bool": "int", "int32": "int32_t", "int64": "int64_t",
          "uint32": "uint32_t", "uint8": "uint8_t", "int8": "int8_t", "int16": "int16_t"}
#: pointer element types of the arguments (NumPy's bool is one byte)
_PTYPE = dict(_CTYPE, bool="JX_BOOL")
_CT_NP = {"float64": ctypes.c_double, "float32": ctypes.c_float, "bool": ctypes.c_bool,
          "int32": ctypes.c_int32, "int64": ctypes.c_int64}

_FUN64 = {"sin": "sin", "cos": "cos", "tan": "tan", "asin": "asin", "acos": "acos", "atan": "atan",
          "sinh": "sinh", "cosh": "cosh", "tanh": "tanh", "exp": "exp", "log": "log", "log1p": "log1p",
          "expm1": "expm1", "sqrt": "sqrt", "abs": "fabs", "floor": "floor", "ceil": "ceil", "exp2": "exp2",
          "cbrt": "cbrt", "pow": "pow", "atan2": "atan2", "rem": "fmod"}


#: binary operations written infix in C (arithmetic in the node's type, comparisons giving 0/1)
_INFIX = {"add": "+", "sub": "-", "mul": "*", "div": "/", "eq": "==", "ne": "!=", "lt": "<", "le": "<=",
          "gt": ">", "ge": ">="}


def _lit(v, dtype: str) -> str:
    v = np.asarray(v)
    if dtype in ("float64", "float32"):
        f = float(v)
        if np.isnan(f):
            return "((%s)NAN)" % _CTYPE[dtype]
        if np.isinf(f):
            return "((%s)%sINFINITY)" % (_CTYPE[dtype], "-" if f < 0 else "")
        if dtype == "float32":
            return "(%sf)" % float(np.float32(f)).hex()
        return "(%s)" % f.hex()
    if dtype == "bool":
        return "1" if bool(v) else "0"
    return "((%s)%d)" % (_CTYPE.get(dtype, "int64_t"), int(v))


def live_nodes(g: _Graph, outs) -> np.ndarray:
    """Boolean mask of the graph nodes reachable from the output node arrays ``outs``."""
    live = np.zeros(len(g.ops), dtype=bool)
    stack = [a.i for arr in outs for a in np.asarray(arr, dtype=object).reshape(-1) if _is_sym(a)]
    while stack:
        i = stack.pop()
        if live[i]:
            continue
        live[i] = True
        op, args, _ = g.ops[i]
        if op != "in":
            stack.extend(a.i for a in args if _is_sym(a))
    return live


def _emit(g: _Graph, in_specs, out_arrays, out_specs, name: str) -> tuple[str, int]:
    live = live_nodes(g, out_arrays)

    def ref(a, dtype=None):
        if _is_sym(a):
            return f"t{a.i}"
        return _lit(a, dtype or np.asarray(a).dtype.name)

    lines = []
    n_ops = 0
    for i, (op, args, dt) in enumerate(g.ops):
        if not live[i]:
            continue
        ct = _CTYPE[dt]
        f32 = dt == "float32"

        def fn(nm):
            return _FUN64[nm] + ("f" if f32 else "")
        if op == "in":
            k, j = args
            expr = f"in{k}[{j}]"
        elif op == "convert":
            src = g.dtype_of(args[0]).name
            a = ref(args[0])
            if dt == "bool":
                expr = f"({a} != 0)"
            elif src in ("float64", "float32") and dt not in ("float64", "float32"):
                expr = f"(({ct})({a}))"
            else:
                expr = f"(({ct}){a})"
        elif op == "select":
            p_, c0, c1 = args
            expr = f"({ref(p_)} ? {ref(c1, dt)} : {ref(c0, dt)})"
        else:
            a = [ref(x, dt if op not in ("eq", "ne", "lt", "le", "gt", "ge", "and", "or", "not", "is_finite")
                     else g.dtype_of(x).name) for x in args]
            if op in _INFIX:
                expr = f"({a[0]} {_INFIX[op]} {a[1]})"
            elif op == "neg":
                expr = f"-{a[0]}"
            elif op in ("max", "min"):           # NaN-propagating, like XLA
                expr = f"(({a[0]} {'>' if op == 'max' else '<'} {a[1]} || {a[0]} != {a[0]}) ? {a[0]} : {a[1]})"
            elif op == "and":
                expr = f"({a[0]} && {a[1]})" if dt == "bool" else f"({a[0]} & {a[1]})"
            elif op == "or":
                expr = f"({a[0]} || {a[1]})" if dt == "bool" else f"({a[0]} | {a[1]})"
            elif op == "not":
                expr = f"(!{a[0]})" if dt == "bool" else f"(~{a[0]})"
            elif op == "is_finite":
                expr = f"(isfinite({a[0]}) != 0)"
            elif op == "sign":
                expr = f"({a[0]} > 0 ? ({ct})1 : ({a[0]} < 0 ? ({ct})-1 : {a[0]}))"
            elif op == "rsqrt":
                expr = f"({ct})1 / {fn('sqrt')}({a[0]})"
            elif op == "logistic":
                expr = f"({ct})1 / (({ct})1 + {fn('exp')}(-{a[0]}))"
            elif op == "rem" and dt not in ("float64", "float32"):
                expr = f"{a[0]} % {a[1]}"
            elif op in _FUN64:
                if dt not in ("float64", "float32"):
                    if op == "abs":
                        expr = f"({a[0]} < 0 ? -{a[0]} : {a[0]})"
                    else:
                        raise CodegenError(f"integer '{op}' is not supported")
                else:
                    expr = f"{fn(op)}({', '.join(a)})"
            else:
                raise CodegenError(f"internal: no C for node '{op}'")
        lines.append(f"  const {ct} t{i} = {expr};")
        n_ops += op != "in"
    # outputs
    for k, (arr, (shape, dt)) in enumerate(zip(out_arrays, out_specs)):
        for j, a in enumerate(arr.reshape(-1)):
            lines.append(f"  out{k}[{j}] = {ref(a, dt)};")

    in_decl = ", ".join(f"const {_PTYPE[dt]} *JX_RESTRICT in{k}" for k, (_, dt) in enumerate(in_specs))
    out_decl = ", ".join(f"{_PTYPE[dt]} *JX_RESTRICT out{k}" for k, (_, dt) in enumerate(out_specs))
    sig = ", ".join(x for x in (in_decl, out_decl) if x)
    in_sz = [int(np.prod(s)) for s, _ in in_specs]
    out_sz = [int(np.prod(s)) for s, _ in out_specs]
    batch_in = ", ".join(f"const {_PTYPE[dt]} *in{k}" for k, (_, dt) in enumerate(in_specs))
    batch_out = ", ".join(f"{_PTYPE[dt]} *out{k}" for k, (_, dt) in enumerate(out_specs))
    call = ", ".join([f"in{k} + b * {in_sz[k]}" for k in range(len(in_specs))] +
                     [f"out{k} + b * {out_sz[k]}" for k in range(len(out_specs))])
    nz = next((k for k, sz in enumerate(out_sz) if sz > 0), None)
    if nz is None:
        raise CodegenError("the function has no non-empty output")
    ffi_args = ", ".join([f"jxffi::AnyBuffer in{k}" for k in range(len(in_specs))] +
                         [f"jxffi::Result<jxffi::AnyBuffer> out{k}" for k in range(len(out_specs))])
    ffi_call = ", ".join([f"(const {_PTYPE[dt]} *)in{k}.untyped_data()" for k, (_, dt) in enumerate(in_specs)] +
                         [f"({_PTYPE[dt]} *)out{k}->untyped_data()" for k, (_, dt) in enumerate(out_specs)])
    ffi_bind = "".join(".Arg<jxffi::AnyBuffer>()" for _ in in_specs) + "".join(
        ".Ret<jxffi::AnyBuffer>()" for _ in out_specs)
    src = "\n".join([
        "/* generated by jaxaero.codegen from a traced JAX function; do not edit */",
        "#include <math.h>", "#include <stdint.h>",
        "#ifdef __cplusplus",
        "#define JX_RESTRICT __restrict__", "#define JX_BOOL bool", '#define JX_EXTERN extern "C"',
        "#else",
        "#define JX_RESTRICT restrict", "#define JX_BOOL _Bool", "#define JX_EXTERN",
        "#endif", "",
        f"static void {name}_one({sig}) {{",
        *lines,
        "}", "",
        f"JX_EXTERN void {name}(int64_t n, int nthreads{', ' if batch_in else ''}{batch_in}, {batch_out}) {{",
        "#ifdef _OPENMP",
        "  #pragma omp parallel for schedule(static) num_threads(nthreads) if(n >= 2 * nthreads && nthreads > 1)",
        "#endif",
        "  for (int64_t b = 0; b < n; ++b)",
        f"    {name}_one({call});",
        "}", "",
        f"JX_EXTERN int {name}_has_openmp(void) {{",
        "#ifdef _OPENMP", "  return 1;", "#else", "  return 0;", "#endif", "}", "",
        "#ifdef JX_FFI",
        "/* XLA FFI handler: the batched call as an XLA:CPU custom call (no Python in the loop) */",
        '#include "xla/ffi/api/ffi.h"',
        "namespace jxffi = xla::ffi;",
        "static int jx_threads = 1;",
        f"JX_EXTERN void {name}_set_threads(int t) {{ jx_threads = t; }}",
        f"static jxffi::Error {name}_ffi_impl({ffi_args}) {{",
        f"  const int64_t n = (int64_t)(out{nz}->element_count() / {out_sz[nz]});",
        f"  {name}(n, jx_threads, {ffi_call});",
        "  return jxffi::Error::Success();",
        "}",
        f"XLA_FFI_DEFINE_HANDLER_SYMBOL({name}_ffi, {name}_ffi_impl, jxffi::Ffi::Bind(){ffi_bind});",
        "#endif", ""])
    return src, n_ops


# ----------------------------------------------------------------------------------------------
# compilation

_LOCK = threading.Lock()
_BASE_FLAGS = ["-fPIC", "-shared", "-ffp-contract=off", "-fno-math-errno", "-march=native"]


def _compiler(cxx: bool = False) -> Optional[str]:
    if cxx:
        return shutil.which(os.environ.get("CXX", "c++")) or shutil.which("g++") or shutil.which("clang++")
    return shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc") or shutil.which("clang")


def compiler_available() -> bool:
    """True if a C compiler is on the PATH (``$CC``, ``cc``, ``gcc`` or ``clang``)."""
    return _compiler() is not None


def _cache_dir() -> str:
    """``$JAXAERO_CACHE_DIR/codegen`` (default ``~/.cache/jaxaero/codegen``); a private temporary
    directory if that cannot be created or written (a read-only home, say)."""
    d = os.environ.get("JAXAERO_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "jaxaero")
    d = os.path.join(d, "codegen")
    try:
        os.makedirs(d, exist_ok=True)
        if not os.access(d, os.W_OK):
            raise PermissionError(d)
    except OSError:
        d = os.path.join(tempfile.gettempdir(), f"jaxaero-codegen-{os.getuid() if hasattr(os, 'getuid') else 0}")
        os.makedirs(d, exist_ok=True)
    return d


def _ffi_include() -> Optional[str]:
    try:
        inc = jax.ffi.include_dir()
    except Exception:  # jax without jax.ffi
        return None
    return inc if os.path.exists(os.path.join(inc, "xla", "ffi", "api", "ffi.h")) else None


def _variants(opt: str, openmp: bool, ffi: bool = True):
    """Build attempts, best first: (compiler, flags, ffi, openmp)."""
    out = []
    inc = _ffi_include() if ffi else None
    cxx, cc = _compiler(True), _compiler(False)
    base = [opt] + _BASE_FLAGS
    for omp in ([True, False] if openmp else [False]):
        extra = ["-fopenmp"] if omp else []
        if cxx and inc:
            out.append((cxx, base + extra + ["-std=c++17", "-x", "c++", "-DJX_FFI", f"-I{inc}"], True, omp))
        if cc:
            out.append((cc, base + extra + ["-std=c99", "-x", "c"], False, omp))
    return out


def _host_id() -> str:
    """The CPU the library is built for (``-march=native``): a cache shared between different machines
    (a network home) must not hand one machine's instructions to another."""
    import platform  # noqa: PLC0415

    ident = platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith(("model name", "flags", "Features")):
                    ident += "|" + line.strip()
                if line.strip() == "":
                    break
    except OSError:
        ident += "|" + platform.processor()
    return ident


def _build(src: str, opt: str, openmp: bool, ffi: bool = True) -> tuple[str, bool, bool, float]:
    """``(path, ffi, openmp, cc seconds)`` of the shared library for ``src`` (cached, written atomically)."""
    import json  # noqa: PLC0415
    import time  # noqa: PLC0415

    variants = _variants(opt, openmp, ffi)
    if not variants:
        raise CodegenError("no C/C++ compiler found (set $CC / $CXX, or install gcc or clang)")
    tag = hashlib.sha256((src + "\0" + repr(variants) + "\0" + _host_id()).encode()).hexdigest()[:24]
    d = _cache_dir()
    so = os.path.join(d, f"jx_{tag}.so")
    meta = so + ".json"
    if os.path.exists(so) and os.path.exists(meta):
        with open(meta) as fh:
            m = json.load(fh)
        return so, m["ffi"], m["openmp"], 0.0
    errs = []
    with _LOCK, tempfile.TemporaryDirectory(dir=d) as tmp:
        c_path = os.path.join(tmp, "k.c")
        with open(c_path, "w") as fh:
            fh.write(src)
        so_tmp = os.path.join(tmp, "k.so")
        for comp, flags, ffi, omp in variants:
            t0 = time.perf_counter()
            r = subprocess.run([comp, *flags, c_path, "-o", so_tmp, "-lm"], capture_output=True, text=True)
            if r.returncode == 0:
                dt = time.perf_counter() - t0
                with open(meta + ".tmp", "w") as fh:
                    json.dump({"ffi": ffi, "openmp": omp, "compiler": comp, "flags": flags, "cc_s": dt}, fh)
                os.replace(so_tmp, so)                   # atomic: never a half-written library
                os.replace(meta + ".tmp", meta)
                return so, ffi, omp, dt
            errs.append(f"{comp} {' '.join(flags)}:\n{r.stderr[-1500:]}")
    raise CodegenError("C compilation failed:\n" + "\n".join(errs))


# ----------------------------------------------------------------------------------------------
# the callable

_REGISTERED: dict = {}


class CFunction:
    """A traced JAX function compiled to C (see the module docstring). Build with :func:`c_function`.

    Attributes: ``source`` (the C text), ``n_ops`` (scalar operations per call), ``path`` (shared
    library), ``ffi`` (called from jitted code as an XLA FFI custom call on the CPU, else through
    ``jax.pure_callback``), ``openmp`` (batch loop parallel), ``compile_s`` (tracing, code generation
    and C compilation, s; C compilation alone is ``cc_s``, 0 when the library came from the cache).
    """

    def __init__(self, flat_fun, in_tree, in_specs, out_tree, out_specs, source, n_ops, path, ffi, openmp, name,
                 threads, lifted=(), graph=None, gpu="pallas", gpu_block=128, gpu_stage_ops=None,
                 gpu_fallback=False):
        self._flat_fun = flat_fun              # flat inputs (explicit, then lifted) -> flat outputs, in JAX
        self._lifted = tuple(lifted)           # closed-over traced values passed as trailing inputs
        self._in_tree, self._in_specs = in_tree, in_specs
        self._out_tree, self._out_specs = out_tree, out_specs
        self.source, self.n_ops, self.path, self.ffi, self.openmp, self.name = (source, n_ops, path, ffi,
                                                                                 openmp, name)
        self.threads = int(threads)
        self._graph = graph                    # (scalar DAG, output nodes): the GPU kernel's program
        self.gpu = gpu
        self.gpu_block = int(gpu_block)
        self.gpu_stage_ops = gpu_stage_ops
        self._gpu_fn = None
        self._lib = ctypes.CDLL(path)
        self._c = getattr(self._lib, name)
        self._c.restype = None
        self._c.argtypes = ([ctypes.c_int64, ctypes.c_int] +
                            [ctypes.c_void_p] * (len(in_specs) + len(out_specs)))
        self.compile_s = float("nan")
        self.cc_s = float("nan")
        self._target = None
        if ffi:
            getattr(self._lib, f"{name}_set_threads")(ctypes.c_int(self.threads))
            self._target = "jaxaero_" + os.path.basename(path)[3:-3]
            if self._target not in _REGISTERED:
                jax.ffi.register_ffi_target(self._target, jax.ffi.pycapsule(getattr(self._lib, f"{name}_ffi")),
                                            platform="cpu")
                _REGISTERED[self._target] = self._lib      # keep the library loaded
        self._cuda_target = None
        self.cuda_path, self.nvcc_s = None, float("nan")
        if self.gpu == "cuda" and _have_gpu():
            try:
                self.build_cuda()
            except CodegenError as e:
                if not gpu_fallback:       # asked for by name: fail loudly
                    raise
                # chosen by gpu="auto": run the host C code instead, and say why
                warnings.warn(f"{name}: the CUDA kernel could not be built, so jitted GPU calls run the C code "
                              f"on the host (gpu='callback'): {str(e).splitlines()[0][:300]}", stacklevel=3)
                self.gpu = "callback"
        self._jax = self._make_jax()

    def build_cuda(self, arch: Optional[str] = None) -> str:
        """Compile the CUDA version (:mod:`jaxaero._cuda_kernel`) with nvcc for ``arch`` (default: the GPU
        JAX sees) and register it as this function's XLA FFI target on CUDA; returns the library path."""
        from jaxaero import _cuda_kernel  # noqa: PLC0415

        arch = arch or _cuda_kernel.gpu_arch() or "sm_90"
        inc = _ffi_include()
        if inc is None:
            raise CodegenError("jaxlib's XLA FFI headers were not found (jax.ffi.include_dir())")
        src = _cuda_kernel.cuda_source(self.source, self.name, self._in_specs, self._out_specs, _PTYPE)
        try:
            path, self.nvcc_s = _cuda_kernel.build(src, arch, _cache_dir(), inc)
        except RuntimeError as e:
            raise CodegenError(str(e)) from None
        target = "jaxaero_cu_" + os.path.basename(path)[5:-3]
        if target not in _REGISTERED:
            lib = ctypes.CDLL(path)
            jax.ffi.register_ffi_target(target, jax.ffi.pycapsule(getattr(lib, f"{self.name}_cuda_ffi")),
                                        platform="CUDA")
            _REGISTERED[target] = lib
        self.cuda_path, self._cuda_target = path, target
        return path

    # -- host evaluation -------------------------------------------------------------------------
    def _batch_shape(self, flat):
        bs = None
        for a, (s, _) in zip(flat, self._in_specs):
            nb = a.ndim - len(s)
            if nb < 0 or tuple(a.shape[nb:]) != tuple(s):
                raise ValueError(f"{self.name}: argument of shape {a.shape} does not end with the traced "
                                 f"shape {tuple(s)}")
            b = a.shape[:nb]
            bs = b if bs is None else np.broadcast_shapes(bs, b)
        return () if bs is None else tuple(bs)

    def host(self, *flat):
        """Evaluate on flat NumPy arrays with optional common leading batch dimensions."""
        flat = [np.asarray(a) for a in flat]
        bs = self._batch_shape(flat)
        n = int(np.prod(bs)) if bs else 1
        ins = [np.ascontiguousarray(np.broadcast_to(a.astype(dt, copy=False), bs + tuple(s)))
               for a, (s, dt) in zip(flat, self._in_specs)]
        outs = [np.empty(bs + tuple(s), dtype=dt) for s, dt in self._out_specs]
        self._c(n, self.threads, *([a.ctypes.data for a in ins] + [o.ctypes.data for o in outs]))
        return outs

    def numpy(self, *args):
        """``fun(*args)`` on concrete arrays, evaluated by the C code without JAX dispatch."""
        flat = jax.tree_util.tree_leaves(args)
        return jax.tree_util.tree_unflatten(self._out_tree, self.host(*flat))

    # -- JAX evaluation ----------------------------------------------------------------------------
    def _make_jax(self):
        out_sds = tuple(jax.ShapeDtypeStruct(tuple(s), np.dtype(dt)) for s, dt in self._out_specs)
        flat_fun = self._flat_fun

        def by_callback(*flat):
            return tuple(jax.pure_callback(lambda *a: tuple(self.host(*a)), out_sds, *flat,
                                           vmap_method="broadcast_all"))

        if self._target is not None:
            target = self._target

            def by_ffi(*flat):
                return tuple(jax.ffi.ffi_call(target, out_sds, vmap_method="broadcast_all")(*flat))

        else:
            by_ffi = None
        branches = {}
        if by_ffi is not None:
            branches["cpu"] = by_ffi                # the FFI target exists on the CPU only
        if self._cuda_target is not None:         # nvcc-built kernel, XLA FFI on the GPU's stream
            cu_target = self._cuda_target
            branches["cuda"] = lambda *flat: tuple(
                jax.ffi.ffi_call(cu_target, out_sds, vmap_method="broadcast_all")(*flat))
        elif self.gpu not in ("callback", "cuda") and self._graph is not None and _have_gpu():
            branches["cuda"] = self.gpu_call    # the same program as a Pallas kernel
        if branches:
            def impl(*flat):
                return jax.lax.platform_dependent(*flat, default=by_callback, **branches)
        else:
            impl = by_callback

        @jax.custom_jvp
        def call(*flat):
            return impl(*flat)

        @call.defjvp
        def call_jvp(primals, tangents):
            _, t_out = jax.jvp(flat_fun, primals, tangents)
            return call(*primals), t_out

        return call

    def gpu_call(self, *flat):
        """The flat function as a GPU kernel (``self.gpu``: "pallas" or "xla", see :mod:`jaxaero._dag_kernel`);
        unbatched arguments, and ``vmap`` of it is one kernel over the whole batch. Any platform where
        JAX can lower it (``interpret`` Pallas on the CPU is what the tests use)."""
        if self._gpu_fn is None:
            from jaxaero import _dag_kernel  # noqa: PLC0415

            if self._graph is None:
                raise CodegenError(f"{self.name}: no graph kept for a GPU kernel")
            g, outs = self._graph
            mode = self.gpu if self.gpu in ("pallas", "xla") else "pallas"
            interpret = self.gpu == "interpret"
            batched = _dag_kernel.batched_kernel(g, outs, self._in_specs, self._out_specs, mode=mode,
                                                 block=self.gpu_block, interpret=interpret,
                                                 stage_ops=self.gpu_stage_ops)
            self._gpu_fn = _dag_kernel.vmappable(batched)
        return self._gpu_fn(*flat)

    def __call__(self, *args):
        leaves = list(jax.tree_util.tree_leaves(args)) + list(self._lifted)
        if len(leaves) != len(self._in_specs):
            raise TypeError(f"{self.name}: expected {len(self._in_specs) - len(self._lifted)} array leaves, "
                            f"got {len(leaves) - len(self._lifted)}")
        flat = [jnp.asarray(a, dtype=dt) for a, (_, dt) in zip(leaves, self._in_specs)]
        out = self._jax(*flat)
        return jax.tree_util.tree_unflatten(self._out_tree, list(out))


_GPU_PRESENT = None

#: the largest scalar program that ``gpu="auto"`` runs as a Pallas kernel (see :func:`c_function`)
PALLAS_MAX_OPS = 3000


def _cuda_available() -> bool:
    """Whether ``gpu="cuda"`` can be built here: nvcc found and jaxlib's XLA FFI headers present."""
    from jaxaero import _cuda_kernel  # noqa: PLC0415

    return _cuda_kernel.nvcc() is not None and _ffi_include() is not None


def _have_gpu() -> bool:
    """Whether JAX has a CUDA backend here (the GPU kernel branch is traced only then)."""
    global _GPU_PRESENT
    if _GPU_PRESENT is None:
        try:
            _GPU_PRESENT = len(jax.devices("cuda")) > 0
        except Exception:  # noqa: BLE001  (no CUDA platform: RuntimeError in current jax)
            _GPU_PRESENT = False
    return _GPU_PRESENT


def _trace_graph(fun, example_args, lift: bool = False):
    """Trace and scalarise ``fun``. Returns ``(graph, outputs, in_tree, in_specs, out_tree, out_specs,
    flat_fun, lifted)``; with ``lift``, closed-over tracers become trailing inputs (``lifted``)."""
    from jax._src import core  # noqa: PLC0415

    from jaxaero.control._compact import simplify_jaxpr  # noqa: PLC0415

    flat_args, in_tree = jax.tree_util.tree_flatten(example_args)
    specs = [jax.ShapeDtypeStruct(np.shape(a), np.dtype(a.dtype if hasattr(a, "dtype") else np.result_type(a)))
             for a in flat_args]

    box: dict = {}

    def flat_fun(*flat):
        leaves, box["tree"] = jax.tree_util.tree_flatten(fun(*jax.tree_util.tree_unflatten(in_tree, list(flat))))
        return tuple(leaves)

    closed, out_shape = jax.make_jaxpr(flat_fun, return_shape=True)(*specs)
    out_leaves, out_tree = list(out_shape), box["tree"]
    traced = [i for i, c in enumerate(closed.consts) if isinstance(c, jax.core.Tracer)]
    lifted = [closed.consts[i] for i in traced]
    if traced and not lift:
        raise TracedClosureError("the function closes over traced values (e.g. parameters under jit/vmap/grad); "
                                 "C code needs them concrete: pass them as arguments or build the function "
                                 "from concrete values")
    if traced:
        n_exp = len(specs)
        base_consts = list(closed.consts)
        cj = closed.jaxpr

        def flat_fun(*flat):  # noqa: F811  (explicit inputs, then the lifted values) -> outputs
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
    g = _Graph()
    B = _Builder(g)
    args = []
    for k, s in enumerate(specs):
        a = np.empty(s.shape, dtype=object)
        for j, idx in enumerate(np.ndindex(s.shape)):
            a[idx] = g.input(k, j, s.dtype)
        args.append(a)
    outs = _scalarise(jaxpr, consts, args, B)
    in_specs = [(tuple(s.shape), np.dtype(s.dtype).name) for s in specs]
    out_specs = [(tuple(o.shape), np.dtype(o.dtype).name) for o in out_leaves]
    outs = [np.asarray(o, dtype=object).reshape(s) for o, (s, _) in zip(outs, out_specs)]
    return g, outs, in_tree, in_specs, out_tree, out_specs, flat_fun, lifted


def c_function(fun: Callable, *example_args, name: str = "jx_kernel", opt: str = "-O2", openmp: bool = True,
               threads: Optional[int] = None, ffi: bool = True, lift_tracers: bool = False,
               gpu: Optional[str] = None, gpu_block: Optional[int] = None,
               gpu_stage_ops: Optional[int] = None) -> CFunction:
    """Compile ``fun`` (traced at ``example_args``' shapes and dtypes) to C; see the module docstring.

    Args:
      fun: a JAX function of array pytrees without control flow.
      *example_args: arrays or ``jax.ShapeDtypeStruct`` s fixing shapes and dtypes (the C code is
        specialised to them; call with extra leading batch dimensions to evaluate many at once).
      name: C symbol name (a C identifier).
      opt: optimisation flag passed to the compiler (``-O1`` compiles large graphs faster).
      openmp: parallelise the batch loop with OpenMP when the compiler supports it.
      threads: OpenMP threads for batched calls (default: ``os.cpu_count()``).
      lift_tracers: values ``fun`` closes over that are tracers of an enclosing transformation (a
        parameter under ``vmap``, a gain under ``grad``) become extra trailing inputs of the C code,
        filled in by every call of the returned function, so the C code is generic over them and
        derivatives with respect to them are JAX's. The returned function then belongs to that trace
        (as inside ``sim.simulate(backend="c")``). Default: such closures raise
        :class:`TracedClosureError`.
      ffi: build the XLA FFI handler (needs a C++ compiler and jaxlib's headers); ``False``, or when
        that build fails, jitted calls go through ``jax.pure_callback`` (slower per call, same values).
      gpu: how jitted calls run on a CUDA GPU: ``"pallas"`` (the scalar program as one Pallas/Triton
        kernel, a lane per batch element, :mod:`jaxaero._dag_kernel`), ``"xla"`` (the same program as
        XLA row operations), ``"cuda"`` (the C program as a CUDA kernel built by nvcc, an XLA FFI call on
        the GPU's stream, :mod:`jaxaero._cuda_kernel`: on an H100, 8.9 s of nvcc for the full QSF, where
        Triton took over a minute, then 2.7e8 evaluations/s in float32 and 1.1e8 in float64, 14x XLA's
        evaluation of the same controller; BENCHMARKS.md, session 12), ``"callback"`` (the C code on the
        host, through ``pure_callback``), or
        ``"auto"`` (default, or ``$JAXAERO_GPU_KERNEL``): ``"pallas"`` for programs of at most
        :data:`PALLAS_MAX_OPS` scalar operations; longer ones ``"cuda"`` where nvcc and jaxlib's FFI
        headers are found (if that build fails, a warning and ``"callback"``), else ``"callback"``. Why
        the limit: Triton's compile time grows faster than linearly with the length of straight-line code
        (H200, jax 0.11.2: 2,000 operations compiled and ran in 23 s, at 2.6e8 evaluations/s; 8,000 did
        not finish compiling in ~100 s), so the 8,284-operation full-SLS QSF is not a Pallas kernel.
      gpu_block: the most lanes (batch elements) per Pallas program, a power of 2 >= 32; smaller batches
        use fewer (:func:`jaxaero._dag_kernel.pick_block`). Default ``$JAXAERO_GPU_BLOCK`` or 128.
      gpu_stage_ops: split a Pallas program longer than this into a sequence of kernels of at most this
        many operations (:func:`jaxaero._dag_kernel.stages`; values crossing a boundary go through
        device memory), to bound Triton's compile time. Default ``$JAXAERO_GPU_STAGE_OPS`` or None (one
        kernel). Not yet measured on a GPU, so ``"auto"`` does not use it.

    Raises:
      CodegenError: unsupported primitive, no C compiler, or compilation failure.
    """
    import time  # noqa: PLC0415

    if not name.isidentifier():
        raise ValueError(f"name must be a C identifier, got {name!r}")
    t0 = time.perf_counter()
    g, outs, in_tree, in_specs, out_tree, out_specs, flat_fun, lifted = _trace_graph(fun, example_args,
                                                                                      lift_tracers)
    for (_, dt) in in_specs + out_specs:
        if dt not in _CT_NP:
            raise CodegenError(f"dtype {dt} is not supported (float64, float32, bool, int32, int64)")
    gpu = gpu or os.environ.get("JAXAERO_GPU_KERNEL", "auto")
    gpu_block = int(gpu_block or os.environ.get("JAXAERO_GPU_BLOCK", 128))
    gpu_stage_ops = gpu_stage_ops or (int(os.environ["JAXAERO_GPU_STAGE_OPS"])
                                      if os.environ.get("JAXAERO_GPU_STAGE_OPS") else None)
    if gpu_stage_ops is not None and gpu_stage_ops < 1:
        raise ValueError(f"gpu_stage_ops must be >= 1, got {gpu_stage_ops}")
    if gpu_block < 32 or gpu_block & (gpu_block - 1):
        raise ValueError(f"gpu_block must be a power of 2 >= 32, got {gpu_block}")
    if gpu not in ("auto", "pallas", "cuda", "xla", "callback", "interpret"):
        raise ValueError(f"gpu must be 'auto', 'pallas', 'cuda', 'xla' or 'callback', got {gpu!r}")
    src, n_ops = _emit(g, in_specs, outs, out_specs, name)
    gpu_fallback = False
    if gpu == "auto":
        if n_ops <= PALLAS_MAX_OPS:
            gpu = "pallas"
        elif _have_gpu() and _cuda_available():
            gpu, gpu_fallback = "cuda", True        # falls back to "callback" if the nvcc build fails
        else:
            gpu = "callback"
    g.memo = None                              # construction only; the GPU kernel keeps the node list
    path, ffi, used_omp, cc_s = _build(src, opt, openmp, ffi)
    cf = CFunction(flat_fun, in_tree, in_specs, out_tree, out_specs, src, n_ops, path, ffi, used_omp, name,
                   int(threads or os.cpu_count() or 1), lifted, graph=(g, outs), gpu=gpu, gpu_block=gpu_block,
                   gpu_stage_ops=gpu_stage_ops, gpu_fallback=gpu_fallback)
    cf.compile_s = time.perf_counter() - t0
    cf.cc_s = cc_s
    return cf
