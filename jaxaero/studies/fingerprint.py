"""What a study ran: stable fingerprints of its callables and parameters.

:func:`fingerprint` hashes a pytree of parameters, or a callable with the values it closes over, the same
way in every process and every run (never ``id()`` or ``hash()``); :func:`callable_name` names a function
for the record. :func:`jaxaero.studies.montecarlo.montecarlo` records both in a study's ``meta.json`` and
checks them on resume.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import types
from typing import Any, Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["fingerprint", "callable_name"]


def callable_name(fn: Any) -> str:
    """``module.qualname`` of a function (through ``functools.partial`` and ``jax.jit`` wrappers), else the
    type's; for the record in ``meta.json``."""
    while isinstance(fn, functools.partial) or (hasattr(fn, "__wrapped__") and not isinstance(fn, type)):
        fn = fn.func if isinstance(fn, functools.partial) else fn.__wrapped__
    target = fn if isinstance(fn, (types.FunctionType, types.BuiltinFunctionType, type)) else type(fn)
    return f"{getattr(target, '__module__', '?')}.{getattr(target, '__qualname__', type(target).__name__)}"


_PLAIN = (bool, int, float, complex, str, bytes, type(None))


def _tag(h: Any, tag: str) -> None:
    h.update(tag.encode("utf-8", "backslashreplace") + b"\0")


def _feed(h: Any, obj: Any, depth: int, seen: set) -> None:
    """Feed ``obj``'s identity into the hash ``h``: values of numbers, strings and arrays (bytes, dtype,
    shape), the code and closure values of functions, the fields of containers, dataclasses and pytrees,
    the public numeric attributes of other objects. Never ``id()`` or ``hash()`` (which change between
    processes), so the same study gives the same fingerprint in every process and every run."""
    if isinstance(obj, _PLAIN):
        _tag(h, f"{type(obj).__name__}:{obj!r}")
        return
    if isinstance(obj, jax.core.Tracer):
        _tag(h, f"tracer:{obj.dtype}:{obj.shape}")
        return
    if isinstance(obj, (np.ndarray, np.generic, jax.Array)):
        if isinstance(obj, jax.Array) and jnp.issubdtype(obj.dtype, jax.dtypes.prng_key):
            obj = jax.random.key_data(obj)
        a = np.ascontiguousarray(np.asarray(obj))
        _tag(h, f"array:{a.dtype.str}:{a.shape}")
        h.update(a.tobytes())
        return
    if depth <= 0:
        _tag(h, f"deep:{type(obj).__module__}.{type(obj).__qualname__}")
        return
    if id(obj) in seen:
        _tag(h, "cycle")
        return
    seen = seen | {id(obj)}
    if isinstance(obj, _CALLABLES) or hasattr(obj, "__wrapped__"):
        _feed_callable(h, obj, depth - 1, seen)
    elif isinstance(obj, (Mapping, list, tuple)) or dataclasses.is_dataclass(obj):
        _feed_container(h, obj, depth - 1, seen)
    else:
        _feed_object(h, obj, depth - 1, seen)


_CALLABLES = (
    types.ModuleType,
    functools.partial,
    types.MethodType,
    types.FunctionType,
    types.BuiltinFunctionType,
    type,
)


def _feed_callable(h: Any, obj: Any, d: int, seen: set) -> None:
    """A module by name; a partial, method or wrapper (``jax.jit``) by what it binds; a function by its
    code, defaults and closure values; a builtin or a class by name."""
    if isinstance(obj, types.ModuleType):
        _tag(h, f"module:{obj.__name__}")
    elif isinstance(obj, functools.partial):
        _tag(h, "partial")
        _feed(h, obj.func, d, seen)
        _feed(h, obj.args, d, seen)
        _feed(h, dict(obj.keywords), d, seen)
    elif isinstance(obj, types.MethodType):
        _tag(h, "method")
        _feed(h, obj.__func__, d, seen)
        _feed(h, obj.__self__, d, seen)
    elif isinstance(obj, types.FunctionType):
        _tag(h, f"function:{obj.__module__}.{obj.__qualname__}")
        _feed_code(h, obj.__code__, functools.partial(_tag, h))
        _feed(h, obj.__defaults__, d, seen)
        _feed(h, obj.__kwdefaults__, d, seen)
        for name, cell in zip(obj.__code__.co_freevars, obj.__closure__ or ()):
            _tag(h, f"free:{name}")
            try:
                _feed(h, cell.cell_contents, d, seen)
            except ValueError:  # an empty cell (a name assigned later)
                _tag(h, "empty")
    elif isinstance(obj, (types.BuiltinFunctionType, type)):
        _tag(h, f"named:{getattr(obj, '__module__', '?')}.{getattr(obj, '__qualname__', obj.__name__)}")
    else:  # jax.jit and other wrappers: what they wrap
        _tag(h, f"wrapper:{type(obj).__qualname__}")
        _feed(h, obj.__wrapped__, d, seen)


def _feed_container(h: Any, obj: Any, d: int, seen: set) -> None:
    """A mapping (keys in ``repr`` order), a list or tuple, or a dataclass (its fields), item by item."""
    if isinstance(obj, Mapping):
        _tag(h, f"mapping:{type(obj).__qualname__}:{len(obj)}")
        for k in sorted(obj, key=repr):
            _feed(h, k, d, seen)
            _feed(h, obj[k], d, seen)
    elif isinstance(obj, (list, tuple)):
        _tag(h, f"seq:{type(obj).__qualname__}:{len(obj)}")
        for v in obj:
            _feed(h, v, d, seen)
    else:
        _tag(h, f"dataclass:{type(obj).__module__}.{type(obj).__qualname__}")
        for f in dataclasses.fields(obj):
            _tag(h, f.name)
            _feed(h, getattr(obj, f.name, None), d, seen)


def _feed_object(h: Any, obj: Any, d: int, seen: set) -> None:
    """A registered pytree node by its leaves; any other object by its type and its public numbers,
    strings and arrays (gains, tolerances, names) -- not its methods, caches or private state, which
    change as it is used."""
    leaves = jax.tree_util.tree_leaves(obj)
    if not (len(leaves) == 1 and leaves[0] is obj):  # a registered pytree node
        _tag(h, f"pytree:{type(obj).__module__}.{type(obj).__qualname__}:{len(leaves)}")
        for v in leaves:
            _feed(h, v, d, seen)
        return
    _tag(h, f"object:{type(obj).__module__}.{type(obj).__qualname__}")
    attrs = getattr(obj, "__dict__", {})
    for name in sorted(attrs):
        v = attrs[name]
        if name.startswith("_"):
            continue
        if isinstance(v, _PLAIN + (np.ndarray, np.generic, jax.Array)) or (
            isinstance(v, (list, tuple)) and all(isinstance(x, _PLAIN) for x in v)
        ):
            _tag(h, f"attr:{name}")
            _feed(h, v, d, seen)


def _feed_code(h: Any, code: types.CodeType, w: Callable) -> None:
    h.update(code.co_code)
    w("names:" + ",".join(code.co_names))
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            _feed_code(h, c, w)
        elif isinstance(c, _PLAIN) or isinstance(c, (tuple, frozenset)):
            w(f"const:{c!r}")


def fingerprint(obj: Any, depth: int = 8) -> str:
    """A stable 16-hex-digit fingerprint of ``obj`` -- a pytree of parameters, or a callable with the
    values it closes over (a controller factory and its gains, a sampler and its bounds).

    Equal for equal values in every process and every run of the same code; different when an array
    leaf, a number, a closed-over gain or the function's code differs. ``depth`` bounds how far nested
    closures and containers are followed.
    """
    h = hashlib.sha256()
    _feed(h, obj, int(depth), set())
    return h.hexdigest()[:16]
