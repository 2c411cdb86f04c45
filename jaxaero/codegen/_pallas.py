"""The scalar DAG of :mod:`jaxaero.codegen` as a GPU kernel: one lane per batch element.

:func:`jaxaero.codegen.c_function` turns a traced function into a straight-line scalar program. On the
CPU it runs as C; on a GPU the same program is the body of a Pallas kernel (Triton lowering): every
scalar node becomes one vector operation over a block of batch elements, so each GPU thread evaluates
the whole function for its element with the intermediates in registers (spilled to thread-local
memory where they do not fit), with one read of the inputs and one write of the outputs, where XLA's
own graph of the same function is many small array kernels whose intermediates go through device
memory.

Layout: the batched call transposes every input to *state-major* ``(size_k, N)`` (element ``j`` of
input ``k`` is row ``j``: a contiguous, coalesced load for a block of lanes), pads ``N`` to a multiple
of the block, and transposes the outputs back. Booleans travel as int32 (Triton has no i1 memory).

Two evaluators share the node-to-operation table :func:`_apply` (the ``lax`` functions of
:data:`jaxaero.jaxpr.ELEMENTWISE`):

* ``"pallas"``: one ``pallas_call`` per batched call, grid over blocks of lanes (``interpret=True``
  runs it on any backend);
* ``"xla"``: the same row operations as an ordinary XLA graph on ``(N,)`` arrays, which checks the
  program on a CPU where interpreting a long Pallas kernel would be slow.

Semantics are the C code's (IEEE arithmetic in the traced dtype; ``max``/``min`` propagate NaN): the
Triton lowering uses libdevice for transcendental functions; results agree with XLA to rounding.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, TypeAlias

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxaero.codegen._graph import Graph, LeafSpec, Node, is_sym, live_nodes
from jaxaero.jaxpr import ELEMENTWISE

__all__ = ["row_evaluator", "batched_kernel", "vmappable", "pick_block", "MIN_PROGRAMS"]


def _apply(op: str, vals: Sequence[Any], dt: np.dtype[Any], shape: tuple[int, ...]) -> jax.Array:
    """One DAG node on vectors: ``vals`` are arrays of ``shape`` or NumPy scalars (constants)."""

    def arr(v: Any) -> jax.Array:  # constants become full vectors: Triton ops want equal shapes and dtypes
        return jnp.full(shape, np.asarray(v), dtype=v.dtype) if isinstance(v, (np.ndarray, np.generic)) else v

    if op == "convert":
        a = arr(vals[0])
        return (a != 0) if np.dtype(dt).kind == "b" else lax.convert_element_type(a, dt)
    if op == "select":
        p, c0, c1 = (arr(v) for v in vals)
        return lax.select(p, c1, c0)
    if op == "logistic":  # written out: Triton lowers exp and division, not logistic
        a = arr(vals[0])
        one = jnp.ones(shape, a.dtype)
        return one / (one + lax.exp(-a))
    e = ELEMENTWISE.get(op)
    if e is None or e.lax is None:
        raise NotImplementedError(f"no GPU kernel operation for DAG node '{op}'")
    return e.lax(*[arr(v) for v in vals])


#: ``evaluate(rows, shape) -> out_rows`` of :func:`row_evaluator`
RowEvaluator: TypeAlias = Callable[[Sequence[Sequence[jax.Array]], tuple[int, ...]], list[list[jax.Array]]]


def row_evaluator(g: Graph, outs: Sequence[np.ndarray], out_specs: Sequence[LeafSpec]) -> RowEvaluator:
    """``evaluate(rows, shape) -> out_rows``: the DAG on vectors of ``shape``. ``rows[k][j]`` is element
    ``j`` (C order) of input ``k``; the result lists, per output, its elements in C order."""
    live = live_nodes(g, outs)
    order = [i for i in range(len(g.ops)) if live[i]]
    flat_outs = [list(np.asarray(o, dtype=object).reshape(-1)) for o in outs]

    def evaluate(rows: Sequence[Sequence[jax.Array]], shape: tuple[int, ...]) -> list[list[jax.Array]]:
        v: dict[int, jax.Array] = {}  # node -> its vector

        def get(a: Node) -> Any:  # a node's vector, or the constant
            return v[a.i] if is_sym(a) else a

        for i in order:
            op, args, dt = g.ops[i]
            if op == "in":
                k, j = args
                v[i] = rows[k][j]
            else:
                v[i] = _apply(op, [get(a) for a in args], np.dtype(dt), shape)
        res = []
        for o, (_, dt) in zip(flat_outs, out_specs):
            res.append(
                [
                    jnp.full(shape, np.asarray(get(a)), dtype=dt)
                    if not is_sym(a)
                    else (get(a) if get(a).dtype == np.dtype(dt) else lax.convert_element_type(get(a), dt))
                    for a in o
                ]
            )
        return res

    return evaluate


def _mem_dtype(dt: str) -> np.dtype[Any]:
    return np.dtype("int32") if dt == "bool" else np.dtype(dt)


def _next_pow2(n: int) -> int:
    return 1 << max(0, (int(n) - 1).bit_length())


def _input_rows(
    flat: Sequence[jax.Array], in_specs: Sequence[LeafSpec], n: int, npad: int
) -> tuple[list[int], list[jax.Array]]:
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


def _triton_params(blk: int, interpret: bool) -> dict[str, Any]:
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


def batched_kernel(
    g: Graph,
    outs: Sequence[np.ndarray],
    in_specs: Sequence[LeafSpec],
    out_specs: Sequence[LeafSpec],
    mode: str = "pallas",
    block: int = 128,
    interpret: bool = False,
) -> Callable[..., tuple[jax.Array, ...]]:
    """``f(*flat)`` for inputs with one common leading batch axis ``N`` (shapes ``(N, *s_k)``): the DAG
    evaluated per lane, returning ``(N, *s_o)`` outputs. ``mode`` "pallas" or "xla" (module docstring);
    ``block``: the largest number of lanes per program (:func:`pick_block`)."""
    if mode not in ("pallas", "xla"):
        raise ValueError(f"mode must be 'pallas' or 'xla', got {mode!r}")
    if block < 1 or block & (block - 1):
        raise ValueError(f"block must be a power of 2, got {block}")
    evaluate = row_evaluator(g, outs, out_specs)
    in_sz = [int(math.prod(s)) for s, _ in in_specs]
    out_sz = [int(math.prod(s)) for s, _ in out_specs]

    def from_rows(r: jax.Array, n: int, s: tuple[int, ...], dt: str) -> jax.Array:
        r = r[:, :n].T.reshape((n,) + tuple(s))
        return r.astype(dt) if r.dtype != np.dtype(dt) else r

    def f(*flat: jax.Array) -> tuple[jax.Array, ...]:
        n = int(flat[0].shape[0]) if flat else 1
        if mode == "xla":
            rows: list[list[jax.Array]] = []
            for a, sz, (_, dt) in zip(flat, in_sz, in_specs):
                r = a.reshape(n, sz).T
                rows.append([r[j] for j in range(sz)])
            res = evaluate(rows, (n,))
            return tuple(
                jnp.stack(rs, axis=0).T.reshape((n,) + tuple(s)) if rs else jnp.zeros((n,) + tuple(s), dt)
                for rs, (s, dt) in zip(res, out_specs)
            )
        from jax.experimental import pallas as pl  # noqa: PLC0415

        blk = pick_block(n, block)
        npad = -(-n // blk) * blk
        keep, ins = _input_rows(flat, in_specs, n, npad)
        okeep = [k for k, sz in enumerate(out_sz) if sz > 0]
        n_in = len(ins)

        def kernel(*refs: Any) -> None:  # Pallas refs: the input blocks, then the output blocks
            in_refs, out_refs = refs[:n_in], refs[n_in:]
            rows: list[list[jax.Array]] = [[] for _ in in_specs]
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
            interpret=interpret,
            name="jaxaero_dag",
            **_triton_params(blk, interpret),
        )
        res = call(*ins)
        out, it = [], iter(res)
        for k, (s, dt) in enumerate(out_specs):
            out.append(from_rows(next(it), n, s, dt) if out_sz[k] > 0 else jnp.zeros((n,) + tuple(s), dt))
        return tuple(out)

    return f


def vmappable(batched: Callable[..., tuple[jax.Array, ...]], nb: int = 0) -> Callable[..., tuple[jax.Array, ...]]:
    """``batched`` (one leading batch axis) as a function of unbatched arguments whose ``vmap`` is one
    batched call: a ``custom_vmap`` whose rule moves to ``nb + 1`` leading axes, so nested ``vmap`` s
    also end in a single kernel over the product of the batch sizes."""

    @jax.custom_batching.custom_vmap
    def f(*flat: jax.Array) -> tuple[jax.Array, ...]:
        lead = flat[0].shape[:nb] if flat else ()
        n = int(math.prod(lead))
        xs = [a.reshape((n,) + a.shape[nb:]) for a in flat]
        outs = batched(*xs)
        return tuple(o.reshape(tuple(lead) + o.shape[1:]) for o in outs)

    @f.def_vmap
    def rule(
        axis_size: int, in_batched: Sequence[bool], *flat: jax.Array
    ) -> tuple[tuple[jax.Array, ...], tuple[bool, ...]]:
        xs = [a if b else jnp.broadcast_to(a, (axis_size,) + a.shape) for a, b in zip(flat, in_batched)]
        outs = vmappable(batched, nb + 1)(*xs)
        return outs, tuple(True for _ in outs)

    return f
