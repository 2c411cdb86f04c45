"""Export a JAX function as a dependency-free C99 source and header, for a flight computer.

:func:`export_c` traces ``fn`` at example arguments, scalarises it (the same DAG and the same C text as
:func:`jaxaero.codegen.c_function`, :func:`jaxaero.codegen._emit_c.function_text`) and writes

* ``{name}.h``: the prototype ``void {name}(const T *in..., T *out...)`` and a comment documenting
  every argument (name, shape, order), the source (jaxaero version, a description of the model,
  parameters and gains) and the operation count;
* ``{name}.c``: one straight-line function. Plain C99 (``cc -std=c99 -O2 -Wall -Wextra -Werror
  -pedantic``), ``<math.h>`` only (link with ``-lm``), no allocation, no global or static state:
  reentrant and safe to call from any thread or interrupt context with its own buffers.

``T`` is ``double`` (``dtype="float64"``) or ``float``: every input leaf is converted to it at trace time,
and every output (booleans and integers included, as 0/1 or the integer value) is returned in it.
One pointer per leaf of the positional arguments in ``jax.tree_util`` flatten order, then one per
leaf of the result; each points to the leaf's elements in row-major (C) order. Constants the function
closes over (parameters, gains, network weights) are baked into the source as exact hexadecimal
literals. State a controller carries from one call to the next (integrators, filters, adaptive
estimates) must be an explicit argument and result of ``fn``: the caller owns it.

Compile without floating-point contraction (the default of GCC and Clang in ISO C mode, ``-std=c99``;
``-ffp-contract=off`` otherwise) to get XLA's values to rounding.
"""

from __future__ import annotations

import dataclasses
import inspect
import keyword
import os
import pathlib
import re
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero import io as jio
from jaxaero.codegen._emit_c import CTYPE, function_text
from jaxaero.codegen._graph import LeafSpec
from jaxaero.codegen._scalarise import Traced, trace_graph

__all__ = ["export_c", "ExportedC", "Argument", "example_main", "STRICT_CFLAGS"]

#: the flags the exported source is written for (and tested with)
STRICT_CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic")
_DTYPES = ("float64", "float32")
_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline int long "
    "register restrict return short signed sizeof static struct switch typedef union unsigned void volatile "
    "while _Bool _Complex _Imaginary".split()
)


@dataclasses.dataclass(frozen=True)
class Argument:
    """One pointer argument of an exported function: its C ``name``, the leaf's ``shape``, and ``path``,
    the leaf's place in the argument or result pytree (``jax.tree_util.keystr``)."""

    name: str
    shape: tuple[int, ...]
    path: str

    @property
    def size(self) -> int:
        """Number of elements the pointer addresses."""
        return int(np.prod(self.shape)) if self.shape else 1


@dataclasses.dataclass(frozen=True)
class ExportedC:
    """What :func:`export_c` wrote: ``header`` and ``source`` paths (iterating gives these two), the C
    function ``name``, its ``ctype`` (``double``/``float``), ``n_ops`` scalar operations per call, and the
    ``inputs``/``outputs`` (:class:`Argument`, in call order)."""

    header: pathlib.Path
    source: pathlib.Path
    name: str
    ctype: str
    n_ops: int
    inputs: tuple[Argument, ...]
    outputs: tuple[Argument, ...]

    def __iter__(self) -> Iterator[pathlib.Path]:
        return iter((self.header, self.source))


def _ident(text: str) -> str:
    s = re.sub(r"[^0-9A-Za-z_]+", "_", text).strip("_")
    return s if s else "a"


def _path_suffix(path: Sequence[Any]) -> str:
    """``_p_0`` for the path ``['p'][0]``: the pytree keys as identifier parts."""
    parts = []
    for k in path:
        for attr in ("key", "name", "idx"):
            if hasattr(k, attr):
                parts.append(_ident(str(getattr(k, attr))))
                break
    return "_".join(parts)


def _unique(names: Sequence[str], taken: set[str]) -> list[str]:
    """Valid, distinct C identifiers (no keyword, no clash with the temporaries ``t<i>`` or ``taken``)."""
    out = []
    for nm in names:
        nm = _ident(nm)
        if nm[0].isdigit() or nm in _C_KEYWORDS or keyword.iskeyword(nm) or re.fullmatch(r"t\d+", nm):
            nm = "a_" + nm
        base, i = nm, 2
        while nm in taken:
            nm, i = f"{base}_{i}", i + 1
        taken.add(nm)
        out.append(nm)
    return out


def _positional_names(fn: Callable[..., Any], n: int, arg_names: Sequence[str] | None) -> list[str]:
    if arg_names is not None:
        if len(arg_names) != n:
            raise ValueError(f"arg_names has {len(arg_names)} names; expected one per positional argument ({n})")
        return list(arg_names)
    try:
        params = [
            p
            for p in inspect.signature(fn).parameters.values()
            if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
        ]
    except (TypeError, ValueError):  # a builtin or a callable without a signature
        params = []
    names = [p.name for p in params[:n]]
    return names + [f"in{i}" for i in range(len(names), n)]


def _arguments(
    heads: Sequence[str],
    rests: Sequence[str],
    paths: Sequence[tuple[Any, ...]],
    specs: Sequence[LeafSpec],
    taken: set[str],
) -> tuple[Argument, ...]:
    raw = [h if not r else (f"{h}_{r}" if h else r) for h, r in zip(heads, rests)]
    names = _unique(raw, taken)
    return tuple(
        Argument(nm, tuple(s), jax.tree_util.keystr(tuple(pth))) for nm, pth, (s, _) in zip(names, paths, specs)
    )


def _comment(text: str) -> list[str]:
    """Lines of ``text`` as C comment lines (a ``*/`` inside cannot end the comment)."""
    return [(" * " + ln.replace("*/", "* /")).rstrip() for ln in text.splitlines()]


def _header_text(ex: ExportedC, description: str, version: str) -> str:
    guard = f"{ex.name.upper()}_H"
    w = max([len(a.name) for a in ex.inputs + ex.outputs] + [4])

    def rows(args: Sequence[Argument]) -> list[str]:
        return [
            f" *   {a.name:<{w}}  [{']['.join(str(d) for d in a.shape) or '1'}]  {a.size:>5} {ex.ctype}"
            f"{'' if a.size == 1 else 's'}  {a.path}"
            for a in args
        ]

    params = ", ".join(
        [f"const {ex.ctype} *{a.name}" for a in ex.inputs] + [f"{ex.ctype} *{a.name}" for a in ex.outputs]
    )
    lines = [f"/* {ex.name}.h: generated by jaxaero {version} (jaxaero.codegen.export_c); do not edit.", " *"]
    if description:
        lines += _comment(description) + [" *"]
    lines += [
        f" * void {ex.name}(inputs..., outputs...): one evaluation, {ex.n_ops} scalar operations.",
        " * Plain C99 with <math.h> (link with -lm); no allocation, no global or static state: reentrant.",
        " * Every argument points to a contiguous array in row-major (C) order; inputs are read only,",
        " * outputs are written in full. Inputs and outputs must not overlap.",
        " *",
        " * Inputs, in call order (name  [shape]  elements  pytree path):",
        *rows(ex.inputs),
        " *",
        " * Outputs, in call order:",
        *rows(ex.outputs),
        " */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        "#ifdef __cplusplus",
        'extern "C" {',
        "#endif",
        "",
        f"#define {ex.name.upper()}_N_OPS {ex.n_ops}",
        *[f"#define {ex.name.upper()}_{a.name.upper()}_SIZE {a.size}" for a in ex.inputs + ex.outputs],
        "",
        f"void {ex.name}({params});",
        "",
        "#ifdef __cplusplus",
        "}",
        "#endif",
        "",
        f"#endif /* {guard} */",
        "",
    ]
    return "\n".join(lines)


def _check_export(name: str, dtype: str) -> None:
    if not isinstance(name, str) or not name.isidentifier() or name in _C_KEYWORDS:
        raise ValueError(f"name must be a C identifier, got {name!r}")
    if dtype not in _DTYPES:
        raise ValueError(f"dtype must be 'float64' or 'float32', got {dtype!r}")
    if dtype == "float64" and jax.dtypes.canonicalize_dtype(np.float64) != np.float64:
        raise ValueError(
            "dtype='float64' needs 64-bit JAX: jax.config.update('jax_enable_x64', True) first "
            "(or export with dtype='float32')"
        )


def _c_arguments(
    tr: Traced, positional: Sequence[str], out_name: str, taken: set[str]
) -> tuple[tuple[Argument, ...], tuple[Argument, ...]]:
    """``(inputs, outputs)``: an input leaf is named by its positional argument and its keys; a dict (or
    dataclass) result by its keys; a single array or a tuple by ``out_name``."""
    inputs = _arguments(
        [positional[p[0].idx] for p in tr.in_paths],
        [_path_suffix(p[1:]) for p in tr.in_paths],
        tr.in_paths,
        tr.in_specs,
        taken,
    )
    named = [bool(p) and not hasattr(p[0], "idx") for p in tr.out_paths]
    outputs = _arguments(
        ["" if nm else out_name for nm in named],
        [_path_suffix(p) for p in tr.out_paths],
        tr.out_paths,
        tr.out_specs,
        taken,
    )
    return inputs, outputs


def _source_text(ex: ExportedC, body: str, version: str) -> str:
    return "\n".join(
        [
            f"/* {ex.name}.c: generated by jaxaero {version} (jaxaero.codegen.export_c); do not edit.",
            f" * See {ex.name}.h for the arguments. Straight-line code: t<i> are the intermediate values. */",
            f'#include "{ex.name}.h"',
            "",
            "#include <math.h>",
            "#include <stdint.h>",
            "",
            body,
            "",
        ]
    )


def export_c(
    fn: Callable[..., Any],
    *example_args: Any,
    name: str,
    out_dir: os.PathLike[str] | str,
    dtype: str = "float64",
    description: str = "",
    arg_names: Sequence[str] | None = None,
    out_name: str = "out",
) -> ExportedC:
    """Write ``out_dir/{name}.h`` and ``out_dir/{name}.c``: ``fn`` as a dependency-free C99 function.

    Args:
      fn: a JAX function of array pytrees without control flow (as for :func:`jaxaero.codegen.c_function`).
      *example_args: arrays or ``jax.ShapeDtypeStruct`` s fixing the shapes (their dtypes are replaced
        by ``dtype``).
      name: the C function name (a C identifier); also the file names.
      out_dir: directory for the two files (created if missing).
      dtype: ``"float64"`` (``double``) or ``"float32"`` (``float``).
      description: text for the header comment: what the function is (model, parameters, gains).
      arg_names: C names of the positional arguments (default: ``fn``'s parameter names); a pytree
        argument's leaves get the name plus their keys (``state_p``, ``state_v``).
      out_name: C name of a single-array result (a dict result uses its keys, a tuple ``out_0``, ...).

    Returns:
      :class:`ExportedC` (``header, source = export_c(...)`` unpacks the two paths).

    Raises:
      ValueError: bad ``name`` or ``dtype`` (``"float64"`` needs ``jax_enable_x64``).
      CodegenError: a function that cannot be C (the message names the primitive).
      TracedClosureError: ``fn`` closes over traced values.
    """
    from jaxaero._version import __version__  # noqa: PLC0415

    _check_export(name, dtype)
    dt = np.dtype(dtype)
    specs = jax.tree_util.tree_map(lambda a: jax.ShapeDtypeStruct(np.shape(a), dt), example_args)

    def in_dtype(*args: Any) -> Any:
        return jax.tree_util.tree_map(lambda o: jnp.asarray(o).astype(dt), fn(*args))

    tr = trace_graph(in_dtype, specs)
    positional = _positional_names(fn, len(example_args), arg_names)
    inputs, outputs = _c_arguments(tr, positional, out_name, taken={name})
    body, n_ops = function_text(
        name,
        tr.graph,
        tr.outs,
        tr.in_specs,
        tr.out_specs,
        static=False,
        in_names=[a.name for a in inputs],
        out_names=[a.name for a in outputs],
    )
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ex = ExportedC(out_dir / f"{name}.h", out_dir / f"{name}.c", name, CTYPE[dtype], n_ops, inputs, outputs)
    jio.write_text(ex.header, _header_text(ex, description, __version__))
    jio.write_text(ex.source, _source_text(ex, body, __version__))
    return ex


def _initialiser(values: np.ndarray, ctype: str) -> str:
    lits = [float(v).hex() + ("f" if ctype == "float" else "") for v in np.asarray(values, np.float64).reshape(-1)]
    return ", ".join(lits)


def example_main(ex: ExportedC, *example_args: Any) -> str:
    """C text of a program that calls the exported function once on ``example_args`` (the values the
    export was traced at, or any of the same shapes) and prints every output element."""
    leaves = jax.tree_util.tree_leaves(example_args)
    if len(leaves) != len(ex.inputs):
        raise ValueError(f"example_args have {len(leaves)} leaves; {ex.name} takes {len(ex.inputs)} inputs")
    lines = [
        f"/* example_main.c: calls {ex.name} once (generated by jaxaero.codegen.export); build with",
        f" *   cc -std=c99 -O2 -Wall -Wextra -pedantic example_main.c {ex.name}.c -lm -o example */",
        "#include <stdio.h>",
        "",
        f'#include "{ex.name}.h"',
        "",
        "int main(void) {",
    ]
    for a, v in zip(ex.inputs, leaves):
        v = np.asarray(v)
        if v.shape != a.shape:
            raise ValueError(f"example input {a.name} has shape {v.shape}; expected {a.shape}")
        lines.append(f"  const {ex.ctype} {a.name}[{a.size}] = {{{_initialiser(v, ex.ctype)}}};")
    for a in ex.outputs:
        lines.append(f"  {ex.ctype} {a.name}[{a.size}];")
    lines.append(f"  {ex.name}({', '.join([a.name for a in ex.inputs] + [a.name for a in ex.outputs])});")
    for a in ex.outputs:
        lines += [
            f"  for (int i = 0; i < {a.size}; ++i)",
            f'    printf("{a.name}[%d] = %.17g\\n", i, (double){a.name}[i]);',
        ]
    lines += ["  return 0;", "}", ""]
    return "\n".join(lines)
