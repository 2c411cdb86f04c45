"""Generate C from a traced JAX function: run it in-process, on a GPU, or export it for a flight computer.

The thesis's controllers reached the vehicle through Maple -> Matlab Coder -> C++. Here the starting
point is what JAX traced, so the C is the controller the library computed; nothing is transcribed:

1. trace the function at example shapes and simplify the jaxpr (:mod:`jaxaero.jaxpr`);
2. scalarise it into a hash-consed DAG of scalar operations with constant folding
   (:mod:`jaxaero.codegen._scalarise`, :mod:`jaxaero.codegen._graph`);
3. emit one straight-line C function (:mod:`jaxaero.codegen._emit_c`), which is then either

   * compiled and loaded into the JAX process (:func:`c_function`, a :class:`CFunction`: an XLA FFI
     custom call on the CPU, ``pure_callback`` elsewhere, a Pallas or nvcc-built kernel on a CUDA
     GPU; cached on disk by :mod:`jaxaero.codegen._build`), or
   * written out as a dependency-free C99 source and header (:func:`export_c`; the ``jaxaero export``
     command for the library's controllers and trained policies).

Semantics: IEEE arithmetic in the traced dtype without floating-point contraction; ``max``/``min``
propagate NaN like XLA. Results equal XLA's to rounding (summation order inside contractions and the
libm differ): about 1e-15 relative on well-conditioned outputs, not bit for bit.

Supported: the elementwise arithmetic, comparison, logical and transcendental primitives, ``select_n``,
``clamp``, ``integer_pow``, ``dot_general``, the reductions, ``iota``, constant-index gathers and every
structural primitive; nested ``jit`` and ``custom_jvp`` calls are inlined. Control flow (``while``,
``scan``, ``cond``), data-dependent gathers/scatters and LAPACK calls are not: :class:`CodegenError`
names the primitive (for small linear solves write the elimination out, as
:func:`jaxaero.control.qsf.small_solve_det` does).
"""

from jaxaero.codegen._build import compiler_available
from jaxaero.codegen._errors import CodegenError, TracedClosureError
from jaxaero.codegen._graph import live_nodes
from jaxaero.codegen._runtime import GPU_MODES, PALLAS_MAX_OPS, CFunction, c_function
from jaxaero.codegen.export import ExportedC, export_c

__all__ = [
    "c_function",
    "CFunction",
    "export_c",
    "ExportedC",
    "CodegenError",
    "TracedClosureError",
    "compiler_available",
    "live_nodes",
    "PALLAS_MAX_OPS",
    "GPU_MODES",
]
