"""The errors of :mod:`jaxaero.codegen`."""

from __future__ import annotations

__all__ = ["CodegenError", "TracedClosureError"]


class CodegenError(RuntimeError):
    """The function cannot be turned into C (unsupported primitive, no compiler, compile failure)."""


class TracedClosureError(CodegenError, ValueError):
    """The function closes over traced values (it would have to be recompiled for every value)."""
