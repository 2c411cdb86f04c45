"""The scalar expression DAG of :mod:`jaxaero.codegen`: hash-consed nodes with folding on construction.

Every array element of a traced function becomes a node (:class:`Graph`); identical nodes are one
(hash-consing: common sub-expressions merge), operations on constants are evaluated at once with the
NumPy functions of :data:`jaxaero.jaxpr.ELEMENTWISE`, and :class:`Builder` applies the identities
``x*0 -> 0``, ``x*1 -> x``, ``x+0 -> x``, ``0/x -> 0``, ``-(-x) -> x`` (the policy of
:mod:`jaxaero.jaxpr`: a zero Taylor coefficient times a singular value is zero).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeAlias, TypeGuard

import numpy as np
from jax.typing import ArrayLike, DTypeLike

from jaxaero.jaxpr import ELEMENTWISE

__all__ = ["Sym", "Node", "LeafSpec", "Graph", "Builder", "is_sym", "live_nodes", "const"]


class Sym:
    """A scalar node of the expression graph (index into ``Graph.ops``)."""

    __slots__ = ("i",)

    def __init__(self, i: int) -> None:
        self.i = i

    def __repr__(self) -> str:
        return f"t{self.i}"


#: a value of the graph: a node, or a NumPy scalar constant of its dtype
Node: TypeAlias = Sym | np.generic
#: ``(shape, dtype name)`` of one array leaf of a traced function's arguments or result
LeafSpec: TypeAlias = tuple[tuple[int, ...], str]


def is_sym(a: object) -> TypeGuard[Sym]:
    """Whether ``a`` is a graph node (otherwise it is a NumPy scalar constant)."""
    return isinstance(a, Sym)


_COMMUTATIVE = {"add", "mul", "max", "min", "and", "or", "eq", "ne"}


class Graph:
    """Hash-consed scalar DAG. Constants are NumPy scalars of their dtype; nodes are :class:`Sym`."""

    def __init__(self) -> None:
        self.ops: list[tuple[str, tuple[Any, ...], str]] = []  # (op, args, dtype name)
        self.memo: dict[tuple[Any, ...], Sym] = {}

    # -- node construction ---------------------------------------------------------------------
    def key(self, a: Node) -> tuple[str, Any] | tuple[str, str, bytes]:
        return ("s", a.i) if is_sym(a) else ("c", str(np.asarray(a).dtype), np.asarray(a).tobytes())

    def node(self, op: str, args: tuple[Any, ...], dtype: DTypeLike) -> Sym:
        dtype = np.dtype(dtype).name
        if op in _COMMUTATIVE and len(args) == 2:
            ka, kb = self.key(args[0]), self.key(args[1])
            if kb < ka:
                args = (args[1], args[0])
        key = (op, tuple(self.key(a) for a in args), dtype)
        hit = self.memo.get(key)
        if hit is not None:
            return hit
        s = Sym(len(self.ops))
        self.ops.append((op, args, dtype))
        self.memo[key] = s
        return s

    def input(self, k: int, j: int, dtype: DTypeLike) -> Sym:
        return self.node("in", (int(k), int(j)), dtype)

    def dtype_of(self, a: Node) -> np.dtype[Any]:
        return np.dtype(self.ops[a.i][2]) if is_sym(a) else np.asarray(a).dtype


def const(x: ArrayLike, dtype: DTypeLike) -> np.generic:
    """``x`` as a NumPy scalar of ``dtype`` (a constant of the graph)."""
    # NumPy's stubs type the index () of a 0-d array as an array; it is the scalar
    return np.asarray(x, dtype=dtype)[()]  # type: ignore[return-value]


def _is_const_val(a: Node, val: object) -> bool:
    return not is_sym(a) and bool(np.asarray(a) == val)


#: NumPy functions of the elementwise primitives, for constant folding (the table of jaxaero.jaxpr)
_FOLD = {name: e.numpy for name, e in ELEMENTWISE.items()}


class Builder:
    """Scalar operations with folding and the algebraic identities of the module docstring."""

    def __init__(self, g: Graph) -> None:
        self.g = g

    def unary(self, op: str, a: Node, dtype: DTypeLike) -> Node:
        if not isinstance(a, Sym):
            with np.errstate(all="ignore"):
                return const(_FOLD[op](np.asarray(a, dtype=self.g.dtype_of(a))), dtype)
        if op == "neg":
            o = self.g.ops[a.i]
            if o[0] == "neg":
                return o[1][0]
        if op == "square":
            return self.binary("mul", a, a, dtype)
        return self.g.node(op, (a,), dtype)

    def binary(self, op: str, a: Node, b: Node, dtype: DTypeLike) -> Node:
        if not is_sym(a) and not is_sym(b):
            with np.errstate(all="ignore"):
                return const(_FOLD[op](np.asarray(a), np.asarray(b)), dtype)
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
                return const(0, dtype)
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
                return const(0, dtype)
            if _is_const_val(b, 1):
                return a
        elif op in ("and", "or") and np.dtype(dtype).kind == "b":
            for x, y in ((a, b), (b, a)):
                if not is_sym(x):
                    if op == "and":
                        return y if bool(x) else const(False, dtype)
                    return const(True, dtype) if bool(x) else y
        return self.g.node(op, (a, b), dtype)

    def select(self, pred: Node, cases: Sequence[Node], dtype: DTypeLike) -> Node:
        if not isinstance(pred, Sym):
            return cases[int(pred)]
        if all(self.g.key(c) == self.g.key(cases[0]) for c in cases[1:]):
            return cases[0]
        if len(cases) != 2:
            out = cases[0]
            for k in range(1, len(cases)):
                is_k = self.binary("eq", pred, const(k, self.g.dtype_of(pred)), np.bool_)
                out = self.select(is_k, [out, cases[k]], dtype)
            return out
        if self.g.dtype_of(pred).kind != "b":
            pred = self.binary("ne", pred, const(0, self.g.dtype_of(pred)), np.bool_)
        return self.g.node("select", (pred, cases[0], cases[1]), dtype)

    def convert(self, a: Node, dtype: DTypeLike) -> Node:
        dtype = np.dtype(dtype)
        if not is_sym(a):
            return const(np.asarray(a).astype(dtype), dtype)
        if self.g.dtype_of(a) == dtype:
            return a
        return self.g.node("convert", (a,), dtype)

    def integer_pow(self, a: Node, y: int, dtype: DTypeLike) -> Node:
        if y == 0:
            return const(1, dtype)
        neg = y < 0
        y = abs(y)
        # exponentiation by squaring, as XLA expands integer_pow
        acc: Node | None = None
        base = a
        while y:
            if y & 1:
                acc = base if acc is None else self.binary("mul", acc, base, dtype)
            y >>= 1
            if y:
                base = self.binary("mul", base, base, dtype)
        assert acc is not None  # y != 0 has a set bit
        return self.binary("div", const(1, dtype), acc, dtype) if neg else acc


def live_nodes(g: Graph, outs: Sequence[np.ndarray]) -> np.ndarray:
    """Boolean mask of the graph nodes reachable from the output node arrays ``outs``."""
    live = np.zeros(len(g.ops), dtype=bool)
    stack = [a.i for arr in outs for a in np.asarray(arr, dtype=object).reshape(-1) if is_sym(a)]
    while stack:
        i = stack.pop()
        if live[i]:
            continue
        live[i] = True
        op, args, _ = g.ops[i]
        if op != "in":
            stack.extend(a.i for a in args if is_sym(a))
    return live
