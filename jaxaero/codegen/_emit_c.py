"""C text for the scalar DAG: one generator for the in-process library and the exported source.

:func:`function_text` writes one straight-line C function for one evaluation: a ``const`` local per
live node, in graph order, then the stores to the outputs. It is the whole computation, and both
users wrap the same text:

* :func:`library_source` (the shared library that :func:`jaxaero.codegen.c_function` builds and
  loads into the JAX process): the function as ``static <name>_one``, a batch loop around it (OpenMP
  over the batch when the compiler supports it) and, under ``JX_FFI``, the XLA FFI handler;
* :mod:`jaxaero.codegen.export` (the dependency-free C99 file for a flight computer): the function
  itself, external, with one pointer per input and output leaf.

Semantics: IEEE arithmetic in the traced dtype (``double`` for float64, ``float`` for float32; the
``float`` variants of the ``<math.h>`` functions); ``max``/``min`` propagate NaN like XLA, ``sign``
keeps NaN and signed zeros; booleans are ``int`` 0/1. Compiled without floating-point contraction
(ISO C modes and ``-ffp-contract=off``), results equal XLA's to rounding.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from jaxaero.codegen._errors import CodegenError
from jaxaero.codegen._graph import Graph, LeafSpec, Node, Sym, live_nodes
from jaxaero.jaxpr import ELEMENTWISE

__all__ = ["CTYPE", "PTYPE", "function_text", "library_source"]

#: C type of a node of each dtype
CTYPE = {
    "float64": "double",
    "float32": "float",
    "bool": "int",
    "int32": "int32_t",
    "int64": "int64_t",
    "uint32": "uint32_t",
    "uint8": "uint8_t",
    "int8": "int8_t",
    "int16": "int16_t",
}
#: pointer element types of the library's arguments (NumPy's bool is one byte)
PTYPE = dict(CTYPE, bool="JX_BOOL")

_FLOATS = ("float64", "float32")
#: operations whose operands keep their own dtype (comparisons and logic); the others are in the node's
_OWN_TYPED = {"eq", "ne", "lt", "le", "gt", "ge", "and", "or", "not", "is_finite"}


def _lit(c: np.generic, dtype: str) -> str:
    """A C literal of the constant ``c`` in ``dtype``: exact hexadecimal floats, NaN and infinities by macro."""
    v = np.asarray(c)
    if dtype in _FLOATS:
        f = float(v)
        if np.isnan(f):
            return "((%s)NAN)" % CTYPE[dtype]
        if np.isinf(f):
            return "((%s)%sINFINITY)" % (CTYPE[dtype], "-" if f < 0 else "")
        if dtype == "float32":
            return "(%sf)" % float(np.float32(f)).hex()
        return "(%s)" % f.hex()
    if dtype == "bool":
        return "1" if bool(v) else "0"
    return "((%s)%d)" % (CTYPE.get(dtype, "int64_t"), int(v))


def _ref(a: Node, dtype: str | None = None) -> str:
    return f"t{a.i}" if isinstance(a, Sym) else _lit(a, dtype or np.asarray(a).dtype.name)


def _special(op: str, a: Sequence[str], dt: str, ct: str, fn: Callable[[str], str]) -> str:
    """C for the operations the table leaves to the emitter (``c_infix`` and ``c_fn`` both unset)."""
    if op == "neg":
        return f"-{a[0]}"
    if op in ("max", "min"):  # NaN-propagating, like XLA
        return f"(({a[0]} {'>' if op == 'max' else '<'} {a[1]} || {a[0]} != {a[0]}) ? {a[0]} : {a[1]})"
    if op in ("and", "or"):
        c = ("&&" if op == "and" else "||") if dt == "bool" else ("&" if op == "and" else "|")
        return f"({a[0]} {c} {a[1]})"
    if op == "not":
        return f"(!{a[0]})" if dt == "bool" else f"(~{a[0]})"
    if op == "is_finite":
        return f"(isfinite({a[0]}) != 0)"
    if op == "sign":
        return f"({a[0]} > 0 ? ({ct})1 : ({a[0]} < 0 ? ({ct})-1 : {a[0]}))"
    if op == "rsqrt":
        return f"({ct})1 / {fn('sqrt')}({a[0]})"
    if op == "logistic":
        return f"({ct})1 / (({ct})1 + {fn('exp')}(-{a[0]}))"
    raise CodegenError(f"internal: no C for node '{op}'")


def _expr(g: Graph, op: str, args: tuple[Any, ...], dt: str, in_names: Sequence[str]) -> str:
    """The C expression of one node (``in_names``: the input pointers)."""
    ct = CTYPE[dt]

    def fn(nm: str) -> str:  # the <math.h> function of the node's type
        return nm + ("f" if dt == "float32" else "")

    if op == "in":
        k, j = args
        return f"{in_names[k]}[{j}]"
    if op == "convert":
        src, x = g.dtype_of(args[0]).name, _ref(args[0])
        if dt == "bool":
            return f"({x} != 0)"
        return f"(({ct})({x}))" if src in _FLOATS and dt not in _FLOATS else f"(({ct}){x})"
    if op == "select":
        p_, c0, c1 = args
        return f"({_ref(p_)} ? {_ref(c1, dt)} : {_ref(c0, dt)})"
    a = [_ref(x, g.dtype_of(x).name if op in _OWN_TYPED else dt) for x in args]
    e = ELEMENTWISE.get(op)
    if e is not None and e.c_infix is not None:
        return f"({a[0]} {e.c_infix} {a[1]})"
    if op == "rem" and dt not in _FLOATS:
        return f"{a[0]} % {a[1]}"
    if e is not None and e.c_fn is not None:
        if dt in _FLOATS:
            return f"{fn(e.c_fn)}({', '.join(a)})"
        if op == "abs":
            return f"({a[0]} < 0 ? -{a[0]} : {a[0]})"
        raise CodegenError(f"integer '{op}' is not supported")
    return _special(op, a, dt, ct, fn)


def function_text(
    name: str,
    g: Graph,
    outs: Sequence[np.ndarray],
    in_specs: Sequence[LeafSpec],
    out_specs: Sequence[LeafSpec],
    *,
    static: bool,
    restrict: str = "restrict",
    ptype: Mapping[str, str] | None = None,
    in_names: Sequence[str] | None = None,
    out_names: Sequence[str] | None = None,
) -> tuple[str, int]:
    """``(text, n_ops)``: C function ``name(in0, ..., out0, ...)`` evaluating the graph once.

    ``in_specs``/``out_specs`` are ``(shape, dtype)`` per leaf (flattened row-major); ``ptype`` maps a
    dtype to the pointer element type (default :data:`CTYPE`); ``in_names``/``out_names`` name the
    pointers (default ``in<k>``, ``out<k>``). ``static`` makes the function internal; ``restrict`` is
    the qualifier the pointers carry. ``n_ops`` counts the computed nodes.
    """
    ptype = CTYPE if ptype is None else ptype
    in_names = in_names or [f"in{k}" for k in range(len(in_specs))]
    out_names = out_names or [f"out{k}" for k in range(len(out_specs))]
    live = live_nodes(g, outs)
    read = {g.ops[i][1][0] for i in range(len(g.ops)) if live[i] and g.ops[i][0] == "in"}
    lines = [f"  (void){nm};" for k, nm in enumerate(in_names) if k not in read]  # unused: no warning
    n_ops = 0
    for i, (op, args, dt) in enumerate(g.ops):
        if live[i]:
            lines.append(f"  const {CTYPE[dt]} t{i} = {_expr(g, op, args, dt, in_names)};")
            n_ops += op != "in"
    for nm, arr, (_, dt) in zip(out_names, outs, out_specs):
        for j, a in enumerate(np.asarray(arr, dtype=object).reshape(-1)):
            lines.append(f"  {nm}[{j}] = {_ref(a, dt)};")
    decl = [f"const {ptype[dt]} *{restrict} {nm}" for nm, (_, dt) in zip(in_names, in_specs)] + [
        f"{ptype[dt]} *{restrict} {nm}" for nm, (_, dt) in zip(out_names, out_specs)
    ]
    head = f"{'static ' if static else ''}void {name}({', '.join(decl) or 'void'}) {{"
    return "\n".join([head, *lines, "}"]), n_ops


#: the head of the in-process library: its includes and the C/C++ spellings of restrict, bool and extern
_LIBRARY_PRELUDE = [
    "/* generated by jaxaero.codegen from a traced JAX function; do not edit */",
    "#include <math.h>",
    "#include <stdint.h>",
    "#ifdef __cplusplus",
    "#define JX_RESTRICT __restrict__",
    "#define JX_BOOL bool",
    '#define JX_EXTERN extern "C"',
    "#else",
    "#define JX_RESTRICT restrict",
    "#define JX_BOOL _Bool",
    "#define JX_EXTERN",
    "#endif",
    "",
]


def _sizes(specs: Sequence[LeafSpec]) -> list[int]:
    return [int(np.prod(s)) for s, _ in specs]


def _batch_loop(name: str, in_specs: Sequence[LeafSpec], out_specs: Sequence[LeafSpec]) -> list[str]:
    """The entry point ``<name>(n, nthreads, in..., out...)``: ``<name>_one`` per batch element, OpenMP
    over the batch where compiled with it, and ``<name>_has_openmp``."""
    in_sz, out_sz = _sizes(in_specs), _sizes(out_specs)
    batch = ", ".join(
        [f"const {PTYPE[dt]} *in{k}" for k, (_, dt) in enumerate(in_specs)]
        + [f"{PTYPE[dt]} *out{k}" for k, (_, dt) in enumerate(out_specs)]
    )
    call = ", ".join(
        [f"in{k} + b * {in_sz[k]}" for k in range(len(in_specs))]
        + [f"out{k} + b * {out_sz[k]}" for k in range(len(out_specs))]
    )
    return [
        f"JX_EXTERN void {name}(int64_t n, int nthreads, {batch}) {{",
        "#ifdef _OPENMP",
        "  #pragma omp parallel for schedule(static) num_threads(nthreads) if(n >= 2 * nthreads && nthreads > 1)",
        "#endif",
        "  for (int64_t b = 0; b < n; ++b)",
        f"    {name}_one({call});",
        "  (void)nthreads;",
        "}",
        "",
        f"JX_EXTERN int {name}_has_openmp(void) {{",
        "#ifdef _OPENMP",
        "  return 1;",
        "#else",
        "  return 0;",
        "#endif",
        "}",
        "",
    ]


def _ffi_handler(name: str, in_specs: Sequence[LeafSpec], out_specs: Sequence[LeafSpec], nz: int) -> list[str]:
    """Under ``JX_FFI``, the XLA FFI handler ``<name>_ffi`` of the batched call (the batch size read from
    the non-empty output ``nz``) and ``<name>_set_threads``."""
    ffi_args = ", ".join(
        [f"jxffi::AnyBuffer in{k}" for k in range(len(in_specs))]
        + [f"jxffi::Result<jxffi::AnyBuffer> out{k}" for k in range(len(out_specs))]
    )
    ffi_call = ", ".join(
        [f"(const {PTYPE[dt]} *)in{k}.untyped_data()" for k, (_, dt) in enumerate(in_specs)]
        + [f"({PTYPE[dt]} *)out{k}->untyped_data()" for k, (_, dt) in enumerate(out_specs)]
    )
    ffi_bind = "".join(".Arg<jxffi::AnyBuffer>()" for _ in in_specs) + "".join(
        ".Ret<jxffi::AnyBuffer>()" for _ in out_specs
    )
    return [
        "#ifdef JX_FFI",
        "/* XLA FFI handler: the batched call as an XLA:CPU custom call (no Python in the loop) */",
        '#include "xla/ffi/api/ffi.h"',
        "namespace jxffi = xla::ffi;",
        "static int jx_threads = 1;",
        f"JX_EXTERN void {name}_set_threads(int t) {{ jx_threads = t; }}",
        f"static jxffi::Error {name}_ffi_impl({ffi_args}) {{",
        f"  const int64_t n = (int64_t)(out{nz}->element_count() / {_sizes(out_specs)[nz]});",
        f"  {name}(n, jx_threads, {ffi_call});",
        "  return jxffi::Error::Success();",
        "}",
        f"XLA_FFI_DEFINE_HANDLER_SYMBOL({name}_ffi, {name}_ffi_impl, jxffi::Ffi::Bind(){ffi_bind});",
        "#endif",
        "",
    ]


def library_source(
    name: str, g: Graph, outs: Sequence[np.ndarray], in_specs: Sequence[LeafSpec], out_specs: Sequence[LeafSpec]
) -> tuple[str, int]:
    """``(source, n_ops)`` of the in-process library: ``<name>_one`` (:func:`function_text`), the batch
    entry point ``<name>(n, nthreads, in..., out...)``, ``<name>_has_openmp`` and, compiled as C++ with
    ``JX_FFI``, the XLA FFI handler ``<name>_ffi`` (``<name>_set_threads`` sets its thread count)."""
    one, n_ops = function_text(
        f"{name}_one", g, outs, in_specs, out_specs, static=True, restrict="JX_RESTRICT", ptype=PTYPE
    )
    nz = next((k for k, sz in enumerate(_sizes(out_specs)) if sz > 0), None)
    if nz is None:
        raise CodegenError("the function has no non-empty output")
    lines = [
        *_LIBRARY_PRELUDE,
        one,
        "",
        *_batch_loop(name, in_specs, out_specs),
        *_ffi_handler(name, in_specs, out_specs, nz),
    ]
    return "\n".join(lines), n_ops
