"""The compiled function in a JAX process: :func:`c_function` and :class:`CFunction`.

The library (:func:`jaxaero.codegen._emit_c.library_source`, built by :mod:`jaxaero.codegen._build`) is
loaded with :mod:`ctypes`. It is called from NumPy (``.numpy``, ``.host``: no JAX dispatch) or from JAX:
on the CPU as an XLA FFI custom call (no Python in the loop), elsewhere through
:func:`jax.pure_callback` (``vmap_method="broadcast_all"``: a vmapped call is one batched C call), and
on a CUDA GPU as a Pallas kernel (:mod:`jaxaero.codegen._pallas`) or an nvcc-built kernel
(:mod:`jaxaero.codegen._cuda`); ``jax.lax.platform_dependent`` picks the branch for the platform the
call is lowered for. The call works under ``jit``, ``vmap`` and ``lax.scan``; its derivatives
(``jvp``, ``grad``) are those of the original JAX function (``jax.custom_jvp``), so gradient-based
tuning still differentiates the traced graph.
"""

from __future__ import annotations

import ctypes
import os
import time
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxaero.codegen import _build
from jaxaero.codegen._emit_c import PTYPE, library_source
from jaxaero.codegen._errors import CodegenError
from jaxaero.codegen._scalarise import Traced, trace_graph

__all__ = ["c_function", "CFunction", "PALLAS_MAX_OPS", "GPU_MODES"]

#: the largest scalar program that ``gpu="auto"`` runs as a Pallas kernel (see :func:`c_function`)
PALLAS_MAX_OPS = 3000
#: the values of :func:`c_function`'s ``gpu`` argument
GPU_MODES = ("auto", "pallas", "cuda", "callback", "interpret")
#: dtypes a library's arguments may have
_ARG_DTYPES = ("float64", "float32", "bool", "int32", "int64")

_REGISTERED: dict[str, ctypes.CDLL] = {}  # FFI target name -> loaded library (kept alive)
_GPU_PRESENT: bool | None = None


def _have_gpu() -> bool:
    """Whether JAX has a CUDA backend here (the GPU kernel branch is traced only then)."""
    global _GPU_PRESENT
    if _GPU_PRESENT is None:
        try:
            _GPU_PRESENT = len(jax.devices("cuda")) > 0
        except RuntimeError:  # no CUDA platform
            _GPU_PRESENT = False
    return _GPU_PRESENT


def _cuda_available() -> bool:
    """Whether ``gpu="cuda"`` can be built here: nvcc found and jaxlib's XLA FFI headers present."""
    from jaxaero.codegen import _cuda  # noqa: PLC0415

    return _cuda.nvcc() is not None and _build.ffi_include() is not None


class CFunction:
    """A traced JAX function compiled to C. Build with :func:`c_function`.

    Attributes: ``source`` (the C text), ``n_ops`` (scalar operations per call), ``path`` (shared
    library), ``ffi`` (called from jitted code as an XLA FFI custom call on the CPU, else through
    ``jax.pure_callback``), ``openmp`` (batch loop parallel), ``threads`` (OpenMP threads of batched
    calls), ``gpu`` (how jitted calls run on a CUDA GPU), ``compile_s`` (tracing, code generation and
    C compilation, s; C compilation alone is ``cc_s``, 0 when the library came from the cache).
    """

    def __init__(
        self,
        traced: Traced,
        source: str,
        n_ops: int,
        path: str,
        ffi: bool,
        openmp: bool,
        name: str,
        threads: int,
        gpu: str = "pallas",
        gpu_block: int = 128,
        gpu_fallback: bool = False,
    ) -> None:
        self._flat_fun = traced.flat_fun  # flat inputs (explicit, then lifted) -> flat outputs, in JAX
        self._lifted = tuple(traced.lifted)  # closed-over traced values passed as trailing inputs
        self._in_tree, self._in_specs = traced.in_tree, traced.in_specs
        self._out_tree, self._out_specs = traced.out_tree, traced.out_specs
        self.source, self.n_ops, self.path, self.ffi, self.openmp, self.name = (source, n_ops, path, ffi, openmp, name)
        self.threads = int(threads)
        self._graph = (traced.graph, traced.outs)  # the GPU kernel's program
        self.gpu, self.gpu_block = gpu, int(gpu_block)
        self._gpu_fn: Callable[..., tuple[jax.Array, ...]] | None = None  # built on first use
        self._lib = ctypes.CDLL(path)
        self._c = getattr(self._lib, name)
        self._c.restype = None
        self._c.argtypes = [ctypes.c_int64, ctypes.c_int] + [ctypes.c_void_p] * (
            len(self._in_specs) + len(self._out_specs)
        )
        self.compile_s = float("nan")
        self.cc_s = float("nan")
        self._target = self._register_ffi() if ffi else None
        self._cuda_target: str | None = None
        self.cuda_path: str | None = None
        self.nvcc_s = float("nan")
        if self.gpu == "cuda" and _have_gpu():
            try:
                self.build_cuda()
            except CodegenError as e:
                if not gpu_fallback:  # asked for by name: fail loudly
                    raise
                # chosen by gpu="auto": run the host C code instead, and say why
                warnings.warn(
                    f"{name}: the CUDA kernel could not be built, so jitted GPU calls run the C code "
                    f"on the host (gpu='callback'): {str(e).splitlines()[0][:300]}",
                    stacklevel=3,
                )
                self.gpu = "callback"
        self._jax = self._make_jax()

    def _register_ffi(self) -> str:
        getattr(self._lib, f"{self.name}_set_threads")(ctypes.c_int(self.threads))
        target = "jaxaero_" + os.path.basename(self.path)[3:-3]
        if target not in _REGISTERED:
            jax.ffi.register_ffi_target(
                target, jax.ffi.pycapsule(getattr(self._lib, f"{self.name}_ffi")), platform="cpu"
            )
            _REGISTERED[target] = self._lib
        return target

    def build_cuda(self, arch: str | None = None) -> str:
        """Compile the CUDA version (:mod:`jaxaero.codegen._cuda`) with nvcc for ``arch`` (default: the
        GPU JAX sees) and register it as this function's XLA FFI target on CUDA; returns the library path."""
        from jaxaero.codegen import _cuda  # noqa: PLC0415

        arch = arch or _cuda.gpu_arch() or "sm_90"
        inc = _build.ffi_include()
        if inc is None:
            raise CodegenError("jaxlib's XLA FFI headers were not found (jax.ffi.include_dir())")
        src = _cuda.cuda_source(self.source, self.name, self._in_specs, self._out_specs, PTYPE)
        try:
            path, self.nvcc_s = _cuda.build(src, arch, inc)
        except RuntimeError as e:
            raise CodegenError(str(e)) from None
        target = "jaxaero_cu_" + os.path.basename(path)[5:-3]
        if target not in _REGISTERED:
            lib = ctypes.CDLL(path)
            jax.ffi.register_ffi_target(
                target, jax.ffi.pycapsule(getattr(lib, f"{self.name}_cuda_ffi")), platform="CUDA"
            )
            _REGISTERED[target] = lib
        self.cuda_path, self._cuda_target = path, target
        return path

    # -- host evaluation -------------------------------------------------------------------------
    def _batch_shape(self, flat: Sequence[np.ndarray]) -> tuple[int, ...]:
        bs: tuple[int, ...] | None = None
        for a, (s, _) in zip(flat, self._in_specs):
            nb = a.ndim - len(s)
            if nb < 0 or tuple(a.shape[nb:]) != tuple(s):
                raise ValueError(
                    f"{self.name}: argument of shape {a.shape} does not end with the traced shape {tuple(s)}"
                )
            b = a.shape[:nb]
            bs = b if bs is None else np.broadcast_shapes(bs, b)
        return () if bs is None else tuple(bs)

    def host(self, *flat: ArrayLike) -> list[np.ndarray]:
        """Evaluate on flat NumPy arrays with optional common leading batch dimensions."""
        arrays = [np.asarray(a) for a in flat]
        bs = self._batch_shape(arrays)
        n = int(np.prod(bs)) if bs else 1
        ins = [
            np.ascontiguousarray(np.broadcast_to(a.astype(dt, copy=False), bs + tuple(s)))
            for a, (s, dt) in zip(arrays, self._in_specs)
        ]
        outs = [np.empty(bs + tuple(s), dtype=dt) for s, dt in self._out_specs]
        self._c(n, self.threads, *([a.ctypes.data for a in ins] + [o.ctypes.data for o in outs]))
        return outs

    def numpy(self, *args: Any) -> Any:
        """``fun(*args)`` on concrete arrays, evaluated by the C code without JAX dispatch."""
        flat = jax.tree_util.tree_leaves(args)
        return jax.tree_util.tree_unflatten(self._out_tree, self.host(*flat))

    # -- JAX evaluation ----------------------------------------------------------------------------
    def _branches(self, out_sds: tuple[jax.ShapeDtypeStruct, ...]) -> dict[str, Callable[..., tuple[Any, ...]]]:
        """``platform_dependent`` branches: the FFI call on the CPU, a kernel on CUDA (where built)."""
        branches: dict[str, Callable[..., tuple[Any, ...]]] = {}
        if self._target is not None:
            target = self._target
            branches["cpu"] = lambda *flat: tuple(jax.ffi.ffi_call(target, out_sds, vmap_method="broadcast_all")(*flat))
        if self._cuda_target is not None:  # nvcc-built kernel, XLA FFI on the GPU's stream
            cu_target = self._cuda_target
            branches["cuda"] = lambda *flat: tuple(
                jax.ffi.ffi_call(cu_target, out_sds, vmap_method="broadcast_all")(*flat)
            )
        elif self.gpu not in ("callback", "cuda") and _have_gpu():
            branches["cuda"] = self.gpu_call  # the same program as a Pallas kernel
        return branches

    def _make_jax(self) -> Callable[..., tuple[Any, ...]]:
        out_sds = tuple(jax.ShapeDtypeStruct(tuple(s), np.dtype(dt)) for s, dt in self._out_specs)
        flat_fun = self._flat_fun

        def by_callback(*flat: jax.Array) -> tuple[Any, ...]:
            return tuple(
                jax.pure_callback(lambda *a: tuple(self.host(*a)), out_sds, *flat, vmap_method="broadcast_all")
            )

        branches = self._branches(out_sds)
        if branches:

            def impl(*flat: jax.Array) -> tuple[Any, ...]:
                return jax.lax.platform_dependent(*flat, default=by_callback, **branches)
        else:
            impl = by_callback

        @jax.custom_jvp
        def call(*flat: jax.Array) -> tuple[Any, ...]:
            return impl(*flat)

        @call.defjvp
        def call_jvp(
            primals: tuple[jax.Array, ...], tangents: tuple[jax.Array, ...]
        ) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
            _, t_out = jax.jvp(flat_fun, primals, tangents)
            return call(*primals), t_out

        return call

    def gpu_call(self, *flat: jax.Array) -> tuple[jax.Array, ...]:
        """The flat function as a Pallas GPU kernel (:mod:`jaxaero.codegen._pallas`) on unbatched
        arguments; ``vmap`` of it is one kernel over the whole batch. Any platform where JAX can lower
        it (``gpu="interpret"`` runs the kernel interpreted, as the CPU tests do)."""
        if self._gpu_fn is None:
            from jaxaero.codegen import _pallas  # noqa: PLC0415

            g, outs = self._graph
            batched = _pallas.batched_kernel(
                g,
                outs,
                self._in_specs,
                self._out_specs,
                mode="pallas",
                block=self.gpu_block,
                interpret=self.gpu == "interpret",
            )
            self._gpu_fn = _pallas.vmappable(batched)
        return self._gpu_fn(*flat)

    def cuda_export(self, batch: int, of: str = "kernel") -> jax.export.Exported:
        """``jax.jit(jax.vmap(f))`` over a batch of ``batch``, exported for CUDA (:func:`jax.export.export`) on
        any machine (no GPU needed), to inspect (``.mlir_module()``) or serialise: ``f`` is the Pallas kernel
        :meth:`gpu_call` (``of="kernel"``) or the flat call as jitted code runs it on a CUDA GPU
        (``of="call"``: the nvcc kernel where built, else as ``gpu`` says). The kernels' custom calls, which
        ``jax.export`` refuses by default (no compatibility guarantee across versions), are allowed."""
        if of not in ("kernel", "call"):
            raise ValueError(f"of must be 'kernel' or 'call', got {of!r}")
        fn = self.gpu_call if of == "kernel" else self._jax
        allowed = ["__gpu$xla.gpu.triton"] + ([self._cuda_target] if self._cuda_target else [])
        specs = [jax.ShapeDtypeStruct((batch,) + tuple(s), np.dtype(d)) for s, d in self._in_specs]
        return jax.export.export(
            jax.jit(jax.vmap(fn)),
            platforms=["cuda"],
            disabled_checks=[jax.export.DisabledSafetyCheck.custom_call(t) for t in allowed],
        )(*specs)

    def __call__(self, *args: Any) -> Any:
        leaves = list(jax.tree_util.tree_leaves(args)) + list(self._lifted)
        if len(leaves) != len(self._in_specs):
            raise TypeError(
                f"{self.name}: expected {len(self._in_specs) - len(self._lifted)} array leaves, "
                f"got {len(leaves) - len(self._lifted)}"
            )
        flat = [jnp.asarray(a, dtype=dt) for a, (_, dt) in zip(leaves, self._in_specs)]
        out = self._jax(*flat)
        return jax.tree_util.tree_unflatten(self._out_tree, list(out))


def _check_options(name: str, gpu: str, gpu_block: int) -> None:
    if not name.isidentifier():
        raise ValueError(f"name must be a C identifier, got {name!r}")
    if gpu_block < 32 or gpu_block & (gpu_block - 1):
        raise ValueError(f"gpu_block must be a power of 2 >= 32, got {gpu_block}")
    if gpu not in GPU_MODES:
        raise ValueError(f"gpu must be one of {', '.join(repr(m) for m in GPU_MODES)}, got {gpu!r}")


def _resolve_gpu(gpu: str, n_ops: int) -> tuple[str, bool]:
    """``(mode, fallback)`` for ``gpu="auto"``: Pallas for short programs, nvcc's kernel for long ones
    where it can be built (falling back to the host C code if that build fails), else the host."""
    if gpu != "auto":
        return gpu, False
    if n_ops <= PALLAS_MAX_OPS:
        return "pallas", False
    if _have_gpu() and _cuda_available():
        return "cuda", True
    return "callback", False


def c_function(
    fun: Callable[..., Any],
    *example_args: Any,
    name: str = "jx_kernel",
    opt: str = "-O2",
    openmp: bool = True,
    threads: int | None = None,
    ffi: bool = True,
    lift_tracers: bool = False,
    gpu: str = "auto",
    gpu_block: int = 128,
    cc: str | None = None,
    cxx: str | None = None,
) -> CFunction:
    """Compile ``fun`` (traced at ``example_args``' shapes and dtypes) to C and load it (module docstring).

    Args:
      fun: a JAX function of array pytrees without control flow.
      *example_args: arrays or ``jax.ShapeDtypeStruct`` s fixing shapes and dtypes (the C code is
        specialised to them; call with extra leading batch dimensions to evaluate many at once).
      name: C symbol name (a C identifier).
      opt: optimisation flag passed to the compiler (``-O1`` compiles large graphs faster).
      openmp: parallelise the batch loop with OpenMP when the compiler supports it.
      threads: OpenMP threads for batched calls (default: ``os.cpu_count()``).
      ffi: build the XLA FFI handler (needs a C++ compiler and jaxlib's headers); ``False``, or when
        that build fails, jitted CPU calls go through ``jax.pure_callback`` (slower per call, same values).
      lift_tracers: values ``fun`` closes over that are tracers of an enclosing transformation (a
        parameter under ``vmap``, a gain under ``grad``) become extra trailing inputs of the C code,
        filled in by every call of the returned function, so the C code is generic over them and
        derivatives with respect to them are JAX's. The returned function then belongs to that trace
        (as inside ``sim.simulate(backend="c")``). Default: such closures raise
        :class:`TracedClosureError`.
      gpu: how jitted calls run on a CUDA GPU: ``"pallas"`` (the scalar program as one Pallas/Triton
        kernel, a lane per batch element), ``"cuda"`` (the C program as a CUDA kernel built by nvcc, an
        XLA FFI call on the GPU's stream), ``"callback"`` (the C code on the host, through
        ``pure_callback``), ``"interpret"`` (the Pallas kernel interpreted: any backend, for checks), or
        ``"auto"``: ``"pallas"`` for programs of at most :data:`PALLAS_MAX_OPS` scalar operations
        (Triton's compile time grows faster than linearly with the length of straight-line code);
        longer ones ``"cuda"`` where nvcc and jaxlib's FFI headers are found (if that build fails, a
        warning and ``"callback"``), else ``"callback"``.
      gpu_block: the most lanes (batch elements) per Pallas program, a power of 2 >= 32; smaller batches
        use fewer (:func:`jaxaero.codegen._pallas.pick_block`).
      cc, cxx: the C and C++ compilers (a name on the PATH or a path; default ``cc``/``gcc``/``clang``
        and ``c++``/``g++``/``clang++``, the first found).

    Raises:
      CodegenError: unsupported primitive or dtype, no C compiler, or compilation failure.
      TracedClosureError: ``fun`` closes over tracers and ``lift_tracers`` is off.
    """
    _check_options(name, gpu, gpu_block)
    t0 = time.perf_counter()
    tr = trace_graph(fun, example_args, lift_tracers)
    for _, dt in tr.in_specs + tr.out_specs:
        if dt not in _ARG_DTYPES:
            raise CodegenError(f"dtype {dt} is not supported ({', '.join(_ARG_DTYPES)})")
    src, n_ops = library_source(name, tr.graph, tr.outs, tr.in_specs, tr.out_specs)
    gpu, fallback = _resolve_gpu(gpu, n_ops)
    tr.graph.memo.clear()  # construction only; the GPU kernel keeps the node list
    nthreads = int(threads or os.cpu_count() or 1)

    def load(force: bool) -> tuple[CFunction, float]:
        built = _build.build_c(src, opt, openmp, ffi, cc, cxx, force=force)
        path, use_ffi, used_omp, cc_s = built
        cf = CFunction(
            tr, src, n_ops, path, use_ffi, used_omp, name, nthreads, gpu=gpu, gpu_block=gpu_block, gpu_fallback=fallback
        )
        return cf, cc_s

    try:
        cf, cc_s = load(force=False)
    except OSError:  # the cached library cannot be loaded: build it again
        cf, cc_s = load(force=True)
    cf.compile_s = time.perf_counter() - t0
    cf.cc_s = cc_s
    return cf
