"""XLA compile options for jaxaero's own large programs (the Monte-Carlo rollouts of the studies).

:func:`jit` is ``jax.jit`` with XLA:CPU's legacy fusion emitters (``xla_cpu_use_fusion_emitters =
False``) when the default backend is the CPU. On the studies' rollout programs (a QSF evaluated in
every step of a 20 000-step scan, vmapped over scenarios) this halves the compile time and keeps or
improves the run time (BENCHMARKS.md, ``mc_sls_compile``): about half the compile wall time for the QSF
rollouts, a third less for the geometric controller, the same rollouts per CPU-second
(and the same diverged/singular fractions). The option changes code generation only, so results agree
with the default options to floating-point rounding; within one configuration runs are deterministic
(same seed, same bits).

It is an XLA debug option: if a later XLA rejects it, :func:`jit` falls back to plain ``jax.jit`` once
(with a warning) and continues. ``jit(fun, fast=False)`` is plain ``jax.jit``.
"""

from __future__ import annotations

import warnings
from typing import Any, Callable

import jax

__all__ = ["jit", "CPU_COMPILER_OPTIONS"]

#: per-executable options applied by :func:`jit` on the CPU backend
CPU_COMPILER_OPTIONS: dict = {"xla_cpu_use_fusion_emitters": False}


def _wanted() -> bool:
    try:
        return jax.default_backend() == "cpu"
    except RuntimeError:  # no backend could be initialised: let jax.jit report it
        return False


def _is_option_error(err: Exception) -> bool:
    msg = str(err)
    return any(k in msg for k in CPU_COMPILER_OPTIONS) or "compiler_options" in msg or "DebugOptions" in msg


def jit(fun: Callable, *, fast: bool = True, **jit_kwargs: Any) -> Callable:
    """``jax.jit(fun, **jit_kwargs)`` with :data:`CPU_COMPILER_OPTIONS` on the CPU backend.

    Same call signature and results (to rounding) as ``jax.jit(fun)``; see the module docstring for
    why and the fallback.
    """
    plain = jax.jit(fun, **jit_kwargs)
    if not fast or not _wanted():
        return plain
    tuned = jax.jit(fun, compiler_options=dict(CPU_COMPILER_OPTIONS), **jit_kwargs)
    state = {"ok": True}

    def call(*args: Any, **kwargs: Any) -> Any:
        if state["ok"]:
            try:
                return tuned(*args, **kwargs)
            except Exception as err:  # only an unsupported option is swallowed
                if not _is_option_error(err):
                    raise
                state["ok"] = False
                warnings.warn(
                    f"jaxaero: XLA rejected {CPU_COMPILER_OPTIONS} ({err}); using jax.jit's default options",
                    RuntimeWarning,
                    stacklevel=2,
                )
        return plain(*args, **kwargs)

    # a function object takes attributes at run time, which mypy does not model on a def
    wrapper: Any = call
    wrapper.compiler_options = dict(CPU_COMPILER_OPTIONS)
    wrapper.__wrapped__ = fun
    return wrapper
