"""Helpers shared by the benchmark modules: timing, the device, and the run's options.

``benchmarks/run.py`` sets :data:`QUICK` (``--quick``: small sizes, a smoke run) and :data:`OPTIONS`
(``--set NAME=VALUE``) before it loads the ``bench_*.py`` modules; a module reads a size with
:func:`option`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import jax

QUICK = False
OPTIONS: dict[str, str] = {}


def option(name: str, default: Any) -> Any:
    """The value of ``--set name=VALUE`` converted to ``type(default)``, or ``default``."""
    if name not in OPTIONS:
        return default
    raw = OPTIONS[name]
    try:
        return type(default)(raw) if default is not None else raw
    except ValueError:
        raise ValueError(f"--set {name}={raw!r} is invalid: must be a {type(default).__name__}") from None


def block(x: Any) -> Any:
    return jax.block_until_ready(x)


def timeit(fn: Callable[..., Any], *args: Any, repeat: int = 5, number: int = 1) -> float:
    """Best wall time [s] of ``number`` calls of ``fn(*args)`` over ``repeat`` trials (after one warm-up)."""
    block(fn(*args))
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            out = fn(*args)
        block(out)
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def on_gpu() -> bool:
    return jax.default_backend() == "gpu"
