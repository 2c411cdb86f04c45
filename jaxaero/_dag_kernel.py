"""The scalar DAG of :mod:`jaxaero.codegen` as a GPU kernel: one lane per batch element.

:func:`jaxaero.codegen.c_function` turns a traced function into a straight-line scalar program (the
full-SLS QSF: 8,284 operations). On the CPU it runs as C; on a GPU the same program is the body of a
Pallas kernel (Triton lowering): every scalar node becomes one vector operation over a block of batch
elements, so each GPU thread evaluates the whole controller for its element with the intermediates in
registers (spilled to thread-local memory where they do not fit), with one
read of the inputs and one write of the outputs. XLA's own graph for the same function is ~750 small
array kernels whose intermediates go through device memory (BENCHMARKS.md: 1.25e7 evaluations/s on an
H100); the straight-line kernel moves only the inputs and outputs.

Layout: the batched call transposes every input to *state-major* ``(size_k, N)`` (element ``j`` of
input ``k`` is row ``j``: a contiguous, coalesced load for a block of lanes), pads ``N`` to a multiple
of the block, and transposes the outputs back. Booleans travel as int32 (Triton has no i1 memory).

Two evaluators share the node-to-operation table :func:`_apply`:

* ``"pallas"`` (default on GPUs): one ``pallas_call`` per batched call, grid over blocks of lanes;
* ``"xla"``: the same row operations as an ordinary XLA graph on ``(N,)`` arrays (XLA fuses them);
  kept for comparison, and what ``interpret`` mode checks the table with on a CPU.

Semantics are the C code's (IEEE arithmetic in the traced dtype; ``max``/``min`` propagate NaN): the
Triton lowering uses libdevice for transcendental functions; results agree with XLA to rounding.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

__all__ = ["live_nodes", "row_evaluator", "batched_kernel", "vmappable"]


def live_nodes(g, outs) -> np.ndarray:
    """Boolean mask of the graph nodes reachable from the outputs (:func:`jaxaero.codegen.live_nodes`)."""
    from jaxaero.codegen import live_nodes as live  # noqa: PLC0415

    return live(g, outs)


_UNARY = {"neg": lax.neg, "sin": lax.sin, "cos": lax.cos, "tan": lax.tan, "asin": lax.asin, "acos": lax.acos,
          "atan": lax.atan, "sinh": lax.sinh, "cosh": lax.cosh, "tanh": lax.tanh, "exp": lax.exp, "log": lax.log,
          "log1p": lax.log1p, "expm1": lax.expm1, "sqrt": lax.sqrt, "rsqrt": lax.rsqrt, "abs": lax.abs,
          "floor": lax.floor, "ceil": lax.ceil, "exp2": lax.exp2, "cbrt": lax.cbrt, "sign": lax.sign,
          "is_finite": lax.is_finite}
_BINARY = {"add": lax.add, "sub": lax.sub, "mul": lax.mul, "div": lax.div, "max": lax.max, "min": lax.min,
           "pow": lax.pow, "atan2": lax.atan2, "rem": lax.rem, "eq": lax.eq, "ne": lax.ne, "lt": lax.lt,
           "le": lax.le, "gt": lax.gt, "ge": lax.ge}


def _apply(op: str, vals: list, dt, shape):
    """One DAG node on vectors: ``vals`` are arrays of ``shape`` or NumPy scalars (constants)."""
    def arr(v):  # constants become full vectors: Triton ops want equal shapes and dtypes
        return jnp.full(shape, v, dtype=v.dtype) if isinstance(v, (np.ndarray, np.generic)) else v

    if op == "convert":
        a = arr(vals[0])
        return (a != 0) if np.dtype(dt).kind == "b" else lax.convert_element_type(a, dt)
    if op == "select":
        p, c0, c1 = (arr(v) for v in vals)
        return lax.select(p, c1, c0)
    if op in ("and", "or", "not"):
        vs = [arr(v) for v in vals]
        if op == "not":
            return lax.bitwise_not(vs[0]) if vs[0].dtype != jnp.bool_ else jnp.logical_not(vs[0])
        return (lax.bitwise_and if op == "and" else lax.bitwise_or)(*vs)
    if op == "logistic":
        a = arr(vals[0])
        one = jnp.ones(shape, a.dtype)
        return one / (one + lax.exp(-a))
    vs = [arr(v) for v in vals]
    if op in _UNARY:
        return _UNARY[op](vs[0])
    if op in _BINARY:
        return _BINARY[op](vs[0], vs[1])
    raise NotImplementedError(f"no GPU kernel operation for DAG node '{op}'")


def row_evaluator(g, outs, out_specs) -> Callable:
    """``evaluate(rows, shape) -> out_rows``: the DAG on vectors of ``shape``. ``rows[k][j]`` is element
    ``j`` (C order) of input ``k``; the result lists, per output, its elements in C order."""
    from jaxaero.codegen import _is_sym  # noqa: PLC0415

    live = live_nodes(g, outs)
    order = [i for i in range(len(g.ops)) if live[i]]
    flat_outs = [list(np.asarray(o, dtype=object).reshape(-1)) for o in outs]

    def evaluate(rows: Sequence[Sequence], shape) -> list:
        v: dict = {}

        def get(a):
            return v[a.i] if _is_sym(a) else a

        for i in order:
            op, args, dt = g.ops[i]
            if op == "in":
                k, j = args
                v[i] = rows[k][j]
            else:
                v[i] = _apply(op, [get(a) for a in args], np.dtype(dt), shape)
        res = []
        for o, (_, dt) in zip(flat_outs, out_specs):
            res.append([jnp.full(shape, np.asarray(get(a)), dtype=dt) if not _is_sym(a)
                        else (get(a) if get(a).dtype == np.dtype(dt) else lax.convert_element_type(get(a), dt))
                        for a in o])
        return res

    return evaluate


def _mem_dtype(dt: str):
    return np.dtype("int32") if dt == "bool" else np.dtype(dt)


def _next_pow2(n: int) -> int:
    return 1 << max(0, (int(n) - 1).bit_length())


def _input_rows(flat, in_specs, n: int, npad: int):
    """``(keep, rows)``: the non-empty inputs, each as a state-major ``(size_k, npad)`` array in its memory
    dtype (booleans as int32), zero-padded to ``npad`` lanes."""
    keep, rows = [], []
    for k, (sh, dt) in enumerate(in_specs):
        sz = int(math.prod(sh))
        if sz == 0:
            continue
        a = flat[k].reshape(n, sz).astype(_mem_dtype(dt)).T
        keep.append(k)
        rows.append(jnp.pad(a, ((0, 0), (0, npad - n))) if npad > n else a)
    return keep, rows


def _triton_params(blk: int, interpret: bool) -> dict:
    """``pallas_call`` keyword arguments selecting the Triton lowering: one lane per thread."""
    if interpret:
        return {}
    from jax.experimental.pallas import triton as pltriton  # noqa: PLC0415

    return {"compiler_params": pltriton.CompilerParams(num_warps=max(1, blk // 32), num_stages=1)}


#: programs a batch should at least be split into before the block shrinks (2 per SM of an H100)
MIN_PROGRAMS = 264


def pick_block(n: int, block: int = 128) -> int:
    """Lanes per Pallas program for a batch of ``n``: ``block`` for large batches (throughput); halved
    down to 32 (one warp) while that leaves fewer than :data:`MIN_PROGRAMS` programs, so a batch of
    10,000 closed loops (a Monte-Carlo chunk) still spreads over every SM; small batches round up to
    a power of 2 of at least 16. One lane per thread: ``num_warps = block // 32``."""
    blk = block
    while blk > 32 and -(-n // blk) < MIN_PROGRAMS:
        blk //= 2
    return min(blk, max(16, _next_pow2(n)))


def stages(g, outs, stage_ops: int):
    """Split the live computed nodes, in program order, into consecutive stages of at most ``stage_ops``;
    returns ``(stages, exports)``: each stage's node ids, and the nodes of each stage that a later stage
    or an output reads (they cross a kernel boundary through device memory)."""
    from jaxaero.codegen import _is_sym  # noqa: PLC0415

    live = live_nodes(g, outs)
    comp = [i for i in range(len(g.ops)) if live[i] and g.ops[i][0] != "in"]
    st = [comp[a:a + stage_ops] for a in range(0, len(comp), stage_ops)]
    stage_of = {i: k for k, nodes in enumerate(st) for i in nodes}
    exports = [set() for _ in st]
    for k, nodes in enumerate(st):
        for i in nodes:
            for a in g.ops[i][1]:
                if _is_sym(a) and a.i in stage_of and stage_of[a.i] < k:
                    exports[stage_of[a.i]].add(a.i)
    for o in outs:
        for a in np.asarray(o, dtype=object).reshape(-1):
            if _is_sym(a) and a.i in stage_of:
                exports[stage_of[a.i]].add(a.i)
    return st, [sorted(e) for e in exports]


def batched_kernel(g, outs, in_specs, out_specs, mode: str = "pallas", block: int = 128,
                   interpret: bool = False, stage_ops: int | None = None) -> Callable:
    """``f(*flat)`` for inputs with one common leading batch axis ``N`` (shapes ``(N, *s_k)``): the DAG
    evaluated per lane, returning ``(N, *s_o)`` outputs. ``mode`` "pallas" or "xla" (module docstring);
    ``block``: the largest number of lanes per program (:func:`pick_block`). ``stage_ops``: with
    "pallas", programs longer than this become a sequence of kernels of at most ``stage_ops``
    operations each (:func:`stages`), because compile time grows faster than linearly with the length
    of one kernel; the values crossing a boundary go through device memory."""
    if mode not in ("pallas", "xla"):
        raise ValueError(f"mode must be 'pallas' or 'xla', got {mode!r}")
    if block < 1 or block & (block - 1):
        raise ValueError(f"block must be a power of 2, got {block}")
    if stage_ops is not None and mode == "pallas":
        n_comp = sum(1 for i, l in enumerate(live_nodes(g, outs)) if l and g.ops[i][0] != "in")
        if n_comp > stage_ops:
            return _staged_kernel(g, outs, in_specs, out_specs, block, interpret, stage_ops)
    evaluate = row_evaluator(g, outs, out_specs)
    in_sz = [int(math.prod(s)) for s, _ in in_specs]
    out_sz = [int(math.prod(s)) for s, _ in out_specs]

    def from_rows(r, n, s, dt):
        r = r[:, :n].T.reshape((n,) + tuple(s))
        return r.astype(dt) if r.dtype != np.dtype(dt) else r

    def f(*flat):
        n = int(flat[0].shape[0]) if flat else 1
        if mode == "xla":
            rows = []
            for a, sz, (_, dt) in zip(flat, in_sz, in_specs):
                r = a.reshape(n, sz).T
                rows.append([r[j] for j in range(sz)])
            res = evaluate(rows, (n,))
            return tuple(jnp.stack(rs, axis=0).T.reshape((n,) + tuple(s)) if rs else jnp.zeros((n,) + tuple(s), dt)
                         for rs, (s, dt) in zip(res, out_specs))
        from jax.experimental import pallas as pl  # noqa: PLC0415

        blk = pick_block(n, block)
        npad = -(-n // blk) * blk
        keep, ins = _input_rows(flat, in_specs, n, npad)
        okeep = [k for k, sz in enumerate(out_sz) if sz > 0]
        n_in = len(ins)

        def kernel(*refs):
            in_refs, out_refs = refs[:n_in], refs[n_in:]
            rows = [[] for _ in in_specs]
            for r, k in zip(in_refs, keep):
                dt = in_specs[k][1]
                for j in range(in_sz[k]):
                    x = r[j, :]
                    rows[k].append((x != 0) if dt == "bool" else x)
            res = evaluate(rows, (blk,))
            for r, k in zip(out_refs, okeep):
                mdt = _mem_dtype(out_specs[k][1])
                for j, val in enumerate(res[k]):
                    r[j, :] = val.astype(mdt) if val.dtype != mdt else val

        call = pl.pallas_call(
            kernel,
            out_shape=[jax.ShapeDtypeStruct((out_sz[k], npad), _mem_dtype(out_specs[k][1])) for k in okeep],
            grid=(npad // blk,),
            in_specs=[pl.BlockSpec((in_sz[k], blk), lambda i: (0, i)) for k in keep],
            out_specs=[pl.BlockSpec((out_sz[k], blk), lambda i: (0, i)) for k in okeep],
            interpret=interpret, name="jaxaero_dag", **_triton_params(blk, interpret))
        res = call(*ins)
        out, it = [], iter(res)
        for k, (s, dt) in enumerate(out_specs):
            out.append(from_rows(next(it), n, s, dt) if out_sz[k] > 0 else jnp.zeros((n,) + tuple(s), dt))
        return tuple(out)

    return f


def _staged_kernel(g, outs, in_specs, out_specs, block, interpret, stage_ops) -> Callable:
    from jaxaero.codegen import _is_sym  # noqa: PLC0415

    st, exports = stages(g, outs, stage_ops)
    flat_outs = [list(np.asarray(o, dtype=object).reshape(-1)) for o in outs]
    # each stage's exports grouped by memory dtype: (stage, dtype) -> node ids, one array each
    groups = []
    for k, ex in enumerate(exports):
        by = {}
        for i in ex:
            by.setdefault(_mem_dtype(g.ops[i][2]).name, []).append(i)
        groups.append(sorted(by.items()))
    where = {}                                     # node -> (index among carried arrays, row)
    carried = []                                   # (stage, dtype, nodes)
    for k, gr in enumerate(groups):
        for dt, nodes in gr:
            for r, i in enumerate(nodes):
                where[i] = (len(carried), r)
            carried.append((k, dt, nodes))

    def f(*flat):
        from jax.experimental import pallas as pl  # noqa: PLC0415

        n = int(flat[0].shape[0])
        blk = pick_block(n, block)
        npad = -(-n // blk) * blk
        keep, ins = _input_rows(flat, in_specs, n, npad)
        arrays = []                                # carried arrays computed so far, in `carried` order
        kw = _triton_params(blk, interpret)
        for k, nodes in enumerate(st):
            mine = [(c, dt, nd) for c, (kk, dt, nd) in enumerate(carried) if kk == k]
            n_in, n_prev = len(ins), len(arrays)

            def kernel(*refs, nodes=nodes, mine=mine, n_in=n_in, n_prev=n_prev):
                in_refs, prev_refs, out_refs = refs[:n_in], refs[n_in:n_in + n_prev], refs[n_in + n_prev:]
                v: dict = {}

                def get(a):
                    if not _is_sym(a):
                        return a
                    if a.i not in v:
                        op, args, dt = g.ops[a.i]
                        if op == "in":
                            kk, j = args
                            x = in_refs[keep.index(kk)][j, :]
                        else:                      # computed by an earlier stage
                            c, r = where[a.i]
                            x = prev_refs[c][r, :]
                        v[a.i] = (x != 0) if dt == "bool" else x
                    return v[a.i]

                for i in nodes:
                    op, args, dt = g.ops[i]
                    v[i] = _apply(op, [get(a) for a in args], np.dtype(dt), (blk,))
                for ref, (_, dt, nd) in zip(out_refs, mine):
                    for r, i in enumerate(nd):
                        val = v[i]
                        ref[r, :] = val.astype(dt) if val.dtype != np.dtype(dt) else val

            spec = lambda rows: pl.BlockSpec((rows, blk), lambda i: (0, i))  # noqa: E731
            call = pl.pallas_call(
                kernel,
                out_shape=[jax.ShapeDtypeStruct((len(nd), npad), np.dtype(dt)) for _, dt, nd in mine],
                grid=(npad // blk,),
                in_specs=[spec(a.shape[0]) for a in ins] + [spec(a.shape[0]) for a in arrays],
                out_specs=[spec(len(nd)) for _, _, nd in mine],
                interpret=interpret, name=f"jaxaero_dag_stage{k}", **kw)
            arrays += list(call(*ins, *arrays)) if mine else []
        # the outputs, assembled from the carried rows, the input rows and constants
        res = []
        for o, (sh, dt) in zip(flat_outs, out_specs):
            rows = []
            for a in o:
                if not _is_sym(a):
                    rows.append(jnp.full((n,), np.asarray(a), dtype=dt))
                    continue
                op, args, ndt = g.ops[a.i]
                if op == "in":
                    kk, j = args
                    x = ins[keep.index(kk)][j, :n]
                else:
                    c, r = where[a.i]
                    x = arrays[c][r, :n]
                x = (x != 0) if ndt == "bool" else x
                rows.append(x.astype(dt) if x.dtype != np.dtype(dt) else x)
            res.append(jnp.stack(rows, axis=1).reshape((n,) + tuple(sh)) if rows else jnp.zeros((n,) + tuple(sh), dt))
        return tuple(res)

    return f


def vmappable(batched: Callable, nb: int = 0) -> Callable:
    """``batched`` (one leading batch axis) as a function of unbatched arguments whose ``vmap`` is one
    batched call: a ``custom_vmap`` whose rule moves to ``nb + 1`` leading axes, so nested ``vmap`` s
    also end in a single kernel over the product of the batch sizes."""

    @jax.custom_batching.custom_vmap
    def f(*flat):
        lead = flat[0].shape[:nb] if flat else ()
        n = int(math.prod(lead))
        xs = [a.reshape((n,) + a.shape[nb:]) for a in flat]
        outs = batched(*xs)
        return tuple(o.reshape(tuple(lead) + o.shape[1:]) for o in outs)

    @f.def_vmap
    def rule(axis_size, in_batched, *flat):
        flat = [a if b else jnp.broadcast_to(a, (axis_size,) + a.shape) for a, b in zip(flat, in_batched)]
        outs = vmappable(batched, nb + 1)(*flat)
        return outs, tuple(True for _ in outs)

    return f
