"""QSF benchmarks: compile time, batched throughput, single-call latency, the 40 s closed loop.

``qsf_full_compile``          s: QSFA + trace + XLA compile of the full-system QSF (16-state SLS, Table 3.1)
``qsf_full_eval_latency``     s: one jitted call after compile (float64)
``qsf_full_eval_throughput``  evals/s: vmapped batch (float32)
``sls_track40_wall``          s: the 40 s figure-8 (3.52) closed loop, QSF at 1 kHz, RK4 at 1 kHz, after compile
``qsf_full_c_*``              the same controller evaluated by C generated from its trace
                              (``TrackingQSF.compiled``, jaxaero.codegen): ``_compile`` (s, trace + scalarise +
                              C compile, cold cache), ``_eval_latency`` (s, one jitted call: an XLA FFI
                              custom call), ``_host_latency`` (s, ``.numpy`` without JAX dispatch),
                              ``_eval_throughput`` (evals/s, float32 batch), ``_eval_throughput_f64``
``sls_track40_c_wall``        s: the 40 s closed loop with the C controller (RK4 plant in XLA)
``sls_track40_c_period_wall`` s: the same with ``sim.simulate(backend="c")`` (the whole control period in C)
``qsf_full_c_eval_time_1core_f64``  s per evaluation on one core (float64, host batch of 8192)
``qsf_full_gpu_*``            (GPU only) the same scalar program as a GPU kernel (nvcc CUDA, Pallas/Triton or XLA rows)
                              a lane per evaluation: ``_build`` (s, trace + scalarise + C (+ nvcc), cold cache),
                              ``_first_call`` (s, kernel compile + run), ``_eval_throughput`` (evals/s, float32,
                              best batch), ``_eval_throughput_f64``, ``_max_rel_err`` (against the XLA
                              controller, float64); ``--set gpu_mode=`` cuda (default) / pallas / callback
``lie_taylor_vs_jvp_order6``  ratio: trace size of nested jvp / Taylor mode for L_f^6 of the SLS (the measurement
                              behind using Taylor mode)
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np
from benchmarks._util import QUICK, block, on_gpu, option, timeit


def _x64():
    jax.config.update("jax_enable_x64", True)


@contextlib.contextmanager
def _cold_codegen_cache():
    """An empty ``$JAXAERO_CACHE_DIR`` for the block, so generated-code compile times are measured."""
    old = os.environ.get("JAXAERO_CACHE_DIR")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["JAXAERO_CACHE_DIR"] = tmp
        try:
            yield
        finally:
            if old is None:
                os.environ.pop("JAXAERO_CACHE_DIR", None)
            else:
                os.environ["JAXAERO_CACHE_DIR"] = old


def bench_qsf_full():
    _x64()
    from jaxaero.control import qsf
    from jaxaero.models import sls

    p = sls.SLSParams.table_3_1()
    K = qsf.sls_full_lqr_gain()
    c0 = time.process_time()
    t0 = time.perf_counter()
    ctrl = qsf.full_system_qsf(p, K)
    t_qsfa = time.perf_counter() - t0
    c_qsfa = time.process_time() - c0
    x = jnp.zeros(16) + 0.01
    yd = jnp.zeros((4, 7))
    fn = jax.jit(lambda x, yd: ctrl(x, yd))
    t1 = time.perf_counter()
    c1 = time.process_time()
    block(fn(x, yd))
    t_compile = time.perf_counter() - t1
    c_compile = time.process_time() - c1
    lat = timeit(fn, x, yd, repeat=5, number=20)
    out = [
        ("qsf_full_qsfa", t_qsfa, "s"),
        ("qsf_full_compile", t_qsfa + t_compile, "s"),
        ("qsf_full_compile_cpu_time", c_qsfa + c_compile, "s"),
        ("qsf_full_eval_latency", lat, "s"),
    ]
    # the batch that gives the best throughput: small on CPU (intermediates stay in cache), large on a
    # GPU (a thousand fusion kernels per call, so launch overhead needs a large batch to amortise)
    sizes = [256] if QUICK else ([1 << 14, 1 << 17, 1 << 20] if on_gpu() else [256, 1024, 4096])
    best = 0.0
    for B in sizes:
        X = jnp.zeros((B, 16), jnp.float32) + 0.01 * jax.random.normal(jax.random.PRNGKey(0), (B, 16), jnp.float32)
        Yd = jnp.zeros((B, 4, 7), jnp.float32)
        fb = jax.jit(jax.vmap(lambda x, yd: ctrl(x, yd)))
        t = timeit(fb, X, Yd, repeat=3)
        best = max(best, B / t)
    out.append(("qsf_full_eval_throughput", best, "evals/s"))
    return out


def bench_sls_track40():
    _x64()
    from jaxaero import sim
    from jaxaero.thesis import ch3

    T = 4.0 if QUICK else 40.0
    scn = ch3.tracking(False, t_final=T)
    ctrl = ch3.make_qsf(scn, "QSF_1")
    c = ctrl.controller(scn.reference, scn.control_dt)
    f = ch3.plant(scn)
    fn = jax.jit(lambda x0: sim.simulate(f, c, x0, T, scn.dt, control_dt=scn.control_dt).x_final)
    x0 = jnp.asarray(scn.x0)
    block(fn(x0))
    t = timeit(fn, x0, repeat=2)
    return [("sls_track40_wall" if not QUICK else "sls_track4_wall", t, "s")]


def bench_qsf_full_c():
    _x64()

    from jaxaero import codegen
    from jaxaero.control import qsf
    from jaxaero.models import sls

    if not codegen.compiler_available() or on_gpu():  # a CPU backend (on a GPU it would be a host callback)
        return []
    p = sls.SLSParams.table_3_1()
    ctrl = qsf.full_system_qsf(p, qsf.sls_full_lqr_gain())
    out = []
    with _cold_codegen_cache():  # the compile time is measured
        t0 = time.perf_counter()
        c64 = ctrl.compiled(jnp.float64)
        out.append(("qsf_full_c_compile", time.perf_counter() - t0, "s"))
        out.append(("qsf_full_c_ops", c64._cfun.n_ops, "scalar ops"))
        c32 = ctrl.compiled(jnp.float32)
    x = jnp.zeros(16) + 0.01
    yd = jnp.zeros((4, 7))
    fn = jax.jit(lambda x, yd: c64(x, yd))
    block(fn(x, yd))
    out.append(("qsf_full_c_eval_latency", timeit(fn, x, yd, repeat=5, number=50), "s"))
    xs, ys, ss = np.asarray(x), np.asarray(yd), np.zeros(4)
    host = c64._cfun.host
    out.append(("qsf_full_c_host_latency", timeit(lambda: host(xs, ys, ss), repeat=5, number=200), "s"))
    best32 = best64 = 0.0
    for B in [256] if QUICK else [1024, 8192, 65536]:
        for dt, cc in ((jnp.float32, c32), (jnp.float64, c64)):
            X = (0.01 * jax.random.normal(jax.random.PRNGKey(0), (B, 16))).astype(dt)
            Yd = jnp.zeros((B, 4, 7), dt)
            fb = jax.jit(jax.vmap(lambda x, yd, cc=cc: cc(x, yd)))
            r = B / timeit(fb, X, Yd, repeat=3)
            if dt == jnp.float32:
                best32 = max(best32, r)
            else:
                best64 = max(best64, r)
    out += [("qsf_full_c_eval_throughput", best32, "evals/s"), ("qsf_full_c_eval_throughput_f64", best64, "evals/s")]
    # one core, float64, host batch: the per-evaluation cost to compare with the thesis's C++ (3.7 us)
    B1 = 256 if QUICK else 8192
    X1 = np.asarray(0.01 * jax.random.normal(jax.random.PRNGKey(1), (B1, 16)))
    Y1, S1 = np.zeros((B1, 4, 7)), np.zeros((B1, 4))
    n_thr = c64._cfun.threads
    c64._cfun.threads = 1
    try:
        t1 = timeit(lambda: host(X1, Y1, S1), repeat=5)
    finally:
        c64._cfun.threads = n_thr
    out.append(("qsf_full_c_eval_time_1core_f64", t1 / B1, "s"))
    # the 40 s figure-8 closed loop with the C controller
    from jaxaero import sim
    from jaxaero.thesis import ch3

    T = 4.0 if QUICK else 40.0
    scn = ch3.tracking(False, t_final=T)
    cq = ch3.make_qsf(scn, "QSF_1").compiled()
    c = cq.controller(scn.reference, scn.control_dt)
    f = ch3.plant(scn)
    run = jax.jit(lambda x0: sim.simulate(f, c, x0, T, scn.dt, control_dt=scn.control_dt).x_final)
    x0 = jnp.asarray(scn.x0)
    block(run(x0))
    out.append(("sls_track40_c_wall" if not QUICK else "sls_track4_c_wall", timeit(run, x0, repeat=2), "s"))
    # the whole control period (reference derivatives, QSF, integral state, RK4 step) as one C call
    c2 = ch3.make_qsf(scn, "QSF_1").controller(scn.reference, scn.control_dt)
    run2 = jax.jit(lambda x0: sim.simulate(f, c2, x0, T, scn.dt, control_dt=scn.control_dt, backend="c").x_final)
    block(run2(x0))
    out.append(
        ("sls_track40_c_period_wall" if not QUICK else "sls_track4_c_period_wall", timeit(run2, x0, repeat=2), "s")
    )
    return out


def bench_qsf_full_gpu():
    """The generated scalar program as a GPU kernel (goal on one H100: >= 1e8 evals/s)."""
    _x64()

    from jaxaero.control import qsf
    from jaxaero.models import sls

    if not on_gpu():
        return []
    p = sls.SLSParams.table_3_1()
    ctrl = qsf.full_system_qsf(p, qsf.sls_full_lqr_gain())
    out = []
    # gpu="auto" would use the host C code (8k ops is too long for one Triton kernel).
    # --set gpu_mode=: "cuda" (default: nvcc kernel, XLA FFI), "pallas" (one Pallas/Triton kernel) or
    # "callback" (the host C code), as codegen.c_function's gpu argument
    mode = option("gpu_mode", "cuda")
    with _cold_codegen_cache():
        t0 = time.perf_counter()
        c32 = ctrl.compiled(jnp.float32, gpu=mode)
        out.append(("qsf_full_gpu_build", time.perf_counter() - t0, "s"))
        c64 = ctrl.compiled(jnp.float64, gpu=mode)
    print(
        f"# kernel: {c32._cfun.n_ops} scalar ops, mode {mode}, nvcc {c32._cfun.nvcc_s:.1f} s, "
        f"max block {c32._cfun.gpu_block}",
        flush=True,
    )

    def batch(B, dt, seed=0):
        k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
        X = (0.05 * jax.random.normal(k1, (B, 16))).astype(dt)
        Yd = (0.1 * jax.random.normal(k2, (B, 4, 7))).astype(dt)
        return X, Yd

    def rate(label, fn, X, Y):
        t1 = time.perf_counter()
        res = block(fn(X, Y))
        first = time.perf_counter() - t1
        r = X.shape[0] / timeit(fn, X, Y, repeat=3)
        print(f"# {label} B={X.shape[0]}: {r:.3g} evals/s (first call {first:.1f} s)", flush=True)
        return r, first, res

    # every distinct batch size is a new Triton compile, so few sizes; the batch of 2^20 is also the
    # agreement check against the XLA controller (float64 reference on the same inputs)
    big = 1 << 12 if QUICK else 1 << 20
    X32, Y32 = batch(big, jnp.float32)
    X64, Y64 = X32.astype(jnp.float64), Y32.astype(jnp.float64)
    k32 = jax.jit(jax.vmap(lambda x, yd: c32(x, yd)))
    k64 = jax.jit(jax.vmap(lambda x, yd: c64(x, yd)))
    r32, first32, u32 = rate("kernel f32", k32, X32, Y32)
    out += [("qsf_full_gpu_first_call", first32, "s")]
    best32 = r32
    if not QUICK:
        Xh, Yh = batch(1 << 22, jnp.float32, seed=1)
        best32 = max(best32, rate("kernel f32", k32, Xh, Yh)[0])
    out.append(("qsf_full_gpu_eval_throughput", best32, "evals/s"))
    r64, first64, u64 = rate("kernel f64", k64, X64, Y64)
    out += [("qsf_full_gpu_eval_throughput_f64", r64, "evals/s"), ("qsf_full_gpu_first_call_f64", first64, "s")]
    ref = block(jax.jit(jax.vmap(lambda x, yd: ctrl(x, yd)))(X64, Y64))
    scale = jnp.max(jnp.abs(ref))
    out += [
        ("qsf_full_gpu_max_rel_err", float(jnp.max(jnp.abs(u64 - ref)) / scale), "rel"),
        ("qsf_full_gpu_max_rel_err_f32", float(jnp.max(jnp.abs(u32 - ref)) / scale), "rel"),
        ("qsf_full_gpu_nonfinite", int(jnp.sum(~jnp.isfinite(u64)) + jnp.sum(~jnp.isfinite(u32))), "count"),
    ]
    print(f"# errors: {out[-3:]}", flush=True)
    # the XLA evaluation of the same controller, same process and card (side-by-side baseline)
    r_xla = rate("XLA vmapped controller f32", jax.jit(jax.vmap(lambda x, yd: ctrl(x, yd))), X32, Y32)[0]
    out += [
        ("qsf_full_gpu_xla_baseline_throughput", r_xla, "evals/s"),
        ("qsf_full_gpu_kernel_over_xla", best32 / r_xla, "ratio"),
    ]
    return out


def bench_lie_modes():
    _x64()
    from jaxaero.control import lie
    from jaxaero.jaxpr import count_eqns
    from jaxaero.models import sls

    p = sls.SLSParams.table_3_1()
    f = lambda x: sls.full_vector_fields(x, p)[0]
    h = lambda x: x[0:3]
    x = jnp.zeros(16) + 0.01
    K = 4 if QUICK else 6
    n_jvp = count_eqns(lambda x: lie.lie_derivative(h, f, K)(x), x)
    n_tay = count_eqns(lambda x: lie.lie_derivatives_taylor(h, f, x, K), x)
    return [
        (f"lie_order{K}_jvp_eqns", n_jvp, "eqns"),
        (f"lie_order{K}_taylor_eqns", n_tay, "eqns"),
        (f"lie_taylor_vs_jvp_order{K}", n_jvp / n_tay, "ratio"),
    ]
