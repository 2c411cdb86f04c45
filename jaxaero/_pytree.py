"""Frozen pytree dataclasses for parameters, and validation helpers.

Every parameter set in jaxaero is a frozen dataclass registered as a JAX pytree, so it can be
passed through ``jit``, ``vmap`` (batches of parameters) and ``grad`` (identification). Concrete
values are validated at construction; traced values (inside ``jit``/``vmap``) are not, because their
values are unknown at trace time.

Construction and unflattening are separate: a user's ``Params(...)`` (or ``dataclasses.replace``) runs
``__post_init__`` and its checks, while JAX rebuilding an instance from its leaves (``tree_map``,
``vmap`` axis specs filled with ``None`` or placeholder objects, tracers) does not -- so a
``__post_init__`` can refuse a non-numeric leaf (``None``, a string) with the field's name instead of
having to tolerate placeholders.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, TypeVar, cast, dataclass_transform

import jax
import numpy as np

T = TypeVar("T")

__all__ = [
    "pytree_dataclass",
    "static_field",
    "is_concrete",
    "check",
    "check_positive",
    "check_nonnegative",
    "check_shape",
    "replace",
    "is_numeric",
    "check_numeric",
]


def static_field(default: Any = dataclasses.MISSING, **kw: Any) -> Any:
    """A dataclass field that is pytree metadata (hashable, not traced)."""
    md = dict(kw.pop("metadata", {}) or {})
    md["static"] = True
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=md, **kw)
    return dataclasses.field(default=default, metadata=md, **kw)


@dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field, static_field))
def pytree_dataclass(cls: type[T]) -> type[T]:
    """Make ``cls`` a frozen dataclass and register it as a pytree.

    Fields created with :func:`static_field` become metadata; all others are leaves.
    """
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cast(Any, cls))
    data = tuple(f.name for f in fields if not f.metadata.get("static", False))
    meta = tuple(f.name for f in fields if f.metadata.get("static", False))
    keys = tuple(jax.tree_util.GetAttrKey(n) for n in data)

    def flatten_with_keys(obj: Any) -> tuple[list[tuple[Any, Any]], tuple[Any, ...]]:
        return [(k, getattr(obj, n)) for k, n in zip(keys, data)], tuple(getattr(obj, n) for n in meta)

    def flatten(obj: Any) -> tuple[list[Any], tuple[Any, ...]]:
        return [getattr(obj, n) for n in data], tuple(getattr(obj, n) for n in meta)

    def unflatten(aux: tuple[Any, ...], children: Any) -> T:
        # JAX rebuilds instances from leaves that may be tracers, None or placeholder objects: bypass
        # __init__/__post_init__ (the checks belong to a user's construction, not to JAX's bookkeeping)
        obj = object.__new__(cls)
        for n, v in zip(data, children):
            object.__setattr__(obj, n, v)
        for n, v in zip(meta, aux):
            object.__setattr__(obj, n, v)
        return obj

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls


def replace(obj: T, **changes: Any) -> T:
    """``dataclasses.replace`` (re-runs validation)."""
    return cast(T, dataclasses.replace(cast(Any, obj), **changes))


def is_concrete(x: Any) -> bool:
    """True when every leaf of ``x`` has a concrete value (not a tracer)."""
    return not any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(x))


def is_numeric(value: Any) -> bool:
    """True for a real number or an array (or tracer) of booleans, integers or floats; False for
    ``None``, strings, objects and complex values."""
    if isinstance(value, jax.core.Tracer):
        return np.dtype(value.dtype).kind in "biuf"
    if value is None or isinstance(value, (str, bytes)):
        return False
    try:
        return np.asarray(value).dtype.kind in "biuf"
    except Exception:  # noqa: BLE001 - anything numpy cannot turn into an array is not a number
        return False


def check_numeric(owner: str, name: str, value: Any) -> None:
    """Raise ``ValueError`` naming ``owner.name`` if ``value`` is not a real number or array (``None``,
    a string, an object): such a leaf cannot be validated, differentiated or batched."""
    if not is_numeric(value):
        raise ValueError(
            f"{owner}.{name} = {value!r} is invalid: {name} must be a real number or array (got {type(value).__name__})"
        )


def check(owner: Any, name: str, value: Any, ok: Callable[[np.ndarray], bool], allowed: str) -> None:
    """Raise ``ValueError`` naming ``owner.name`` and the allowed range if ``ok(value)`` fails.

    Traced values are skipped (validation happens where the values are known); a non-numeric value
    (``None``, a string) is refused by name (:func:`check_numeric`).
    """
    check_numeric(owner, name, value)
    if not is_concrete(value):
        return
    arr = np.asarray(value)
    if not np.all(np.isfinite(arr)) or not ok(arr):
        raise ValueError(f"{owner}.{name} = {np.array2string(arr, precision=6)} is invalid: {name} must be {allowed}")


def check_positive(owner: str, name: str, value: Any) -> None:
    check(owner, name, value, lambda a: bool(np.all(a > 0)), "> 0 (finite)")


def check_nonnegative(owner: str, name: str, value: Any) -> None:
    check(owner, name, value, lambda a: bool(np.all(a >= 0)), ">= 0 (finite)")


def check_shape(owner: str, name: str, value: Any, shape: tuple[int, ...]) -> None:
    check_numeric(owner, name, value)
    if not is_concrete(value):
        return
    s = np.shape(value)
    # allow leading batch dims (e.g. params built for vmap)
    if len(s) < len(shape) or tuple(s[len(s) - len(shape) :]) != tuple(shape):
        raise ValueError(f"{owner}.{name} has shape {s}; expected {shape}")


def check_arg(func: str, name: str, value: Any, n: int, *, batch_last: bool = False) -> None:
    """Trace-time check of a model function's argument: its leading dimension must be ``n`` (shape ``(n,)``,
    or ``(n, ...)`` for the functions that take batches in the trailing axes, ``batch_last``). Shapes are
    static, so this works on tracers and costs nothing once compiled; ``None`` (an optional argument left
    out) passes."""
    if value is None:
        return
    s = tuple(np.shape(value))
    if len(s) >= 1 and s[0] == n and (batch_last or len(s) == 1):
        return
    alt = f" or ({n}, ...) with the batch last" if batch_last else ""
    hint = ""
    if len(s) > 1 and s[-1] == n:
        hint = (
            f" (batches go last: transpose to ({n}, B), or jax.vmap)"
            if batch_last
            else " (one sample per call: jax.vmap for a batch)"
        )
    raise ValueError(f"{func}: {name} has shape {s}; expected ({n},){alt}{hint}")
