"""The exported full-system QSF (``jaxaero.codegen.export_c``, ``jaxaero export qsf-full``) on one CPU core.

``export_qsf_full_ops``                  scalar operations per evaluation of the exported function
``export_qsf_full_cc``                   s: ``cc -std=c99 -O2`` of the exported source (cold)
``export_qsf_full_time_1core_f64``       s per evaluation, double, one core: a C driver calls the exported
                                         function on 2,000 different near-hover states (a control loop's
                                         pattern: one call per period), best of 5 passes
``export_qsf_full_time_1core_f32``       the same with ``--dtype float32``
``export_qsf_full_time_1core_f64_native`` the float64 source compiled with ``-O2 -march=native -fno-math-errno``
                                         (the flags of the in-process library: inlined ``sqrt``, the host's
                                         vector instructions)
``export_qsf_full_inprocess_time_1core_f64`` s per evaluation of the in-process library of the same function
                                         (``jaxaero.codegen.c_function``, the same C), host batch, one thread
``export_qsf_full_vs_authors_cpp_f64``   ratio: ``_time_1core_f64`` / 3.7e-6 s, the authors' Matlab Coder C++
                                         evaluation of the same controller (thesis Section 3.3: 3.7 us per call)
``export_qsf_full_xla_latency_f64``      s: one jitted call of the same controller through XLA (jaxaero's
                                         default path), after compile
``export_qsf_full_xla_time_f64``         s per evaluation through XLA in a vmapped batch of 1,024 (all cores)
"""

from __future__ import annotations

import pathlib
import shutil
import subprocess
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks._util import QUICK, block, timeit

#: the authors' C++ (Maple -> Matlab Coder) per-evaluation time of the full-system QSF [s]
AUTHORS_CPP_S = 3.7e-6

_DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "NAME.h"
#define NS NSAMPLES
static T xs[NS][16], yds[NS][28], ss[NS][4];
int main(void) {
  T u[4], sn[4], sg[1];
  double best = 1e30, sink = 0.0;
  unsigned s = 12345u;
  for (int i = 0; i < NS; ++i) {
    for (int j = 0; j < 16; ++j) { s = s * 1103515245u + 12345u; xs[i][j] = (T)(0.02 * ((double)(s >> 8) / 16777216.0 - 0.5)); }
    for (int j = 0; j < 28; ++j) yds[i][j] = (T)0;
    for (int j = 0; j < 4; ++j) ss[i][j] = (T)0;
  }
  for (int pass = 0; pass < 5; ++pass) {
    struct timespec a, b;
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (int i = 0; i < NS; ++i) { NAME(xs[i], yds[i], ss[i], sn, sg, u); sink += (double)u[0]; }
    clock_gettime(CLOCK_MONOTONIC, &b);
    double t = (double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec);
    if (t < best) best = t;
  }
  printf("%.9e %g\n", best / NS, sink);
  return 0;
}
"""


def _c_time(ex, cc: str, n: int, flags: tuple = ()) -> tuple[float, float]:
    """``(cc seconds, seconds per evaluation)`` of the exported function under the C driver (one core),
    the source compiled with ``-std=c99 -O2`` and ``flags``."""
    d = pathlib.Path(ex.source).parent
    drv = d / "driver.c"
    drv.write_text(
        _DRIVER.replace("NAME", ex.name)
        .replace("NSAMPLES", str(n))
        .replace("static T", f"static {ex.ctype}")
        .replace("  T ", f"  {ex.ctype} ")
        .replace("(T)", f"({ex.ctype})")
    )
    t0 = time.perf_counter()
    subprocess.run([cc, "-std=c99", "-O2", *flags, "-c", str(ex.source), "-o", str(d / "f.o")], check=True)
    cc_s = time.perf_counter() - t0
    subprocess.run([cc, "-std=c99", "-O2", f"-I{d}", str(drv), str(d / "f.o"), "-lm", "-o", str(d / "drv")], check=True)
    # one core: taskset where available (the driver is single-threaded either way)
    cmd = [str(d / "drv")]
    if shutil.which("taskset"):
        cmd = ["taskset", "-c", "0"] + cmd
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.split()
    return cc_s, float(out[0])


def bench_export_qsf_full():
    jax.config.update("jax_enable_x64", True)
    from jaxaero import export_cli as cli
    from jaxaero.codegen.export import export_c

    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        return []
    import argparse

    args = argparse.Namespace(kind="qsf-full", params=None, no_drag=False, control_dt=0.001, run=None)
    fn, ex_args, names, desc = cli.build(args)
    n = 200 if QUICK else 2000
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        t = {}
        for dtype in ("float64", "float32"):
            ex = export_c(
                fn,
                *ex_args,
                name="qsf_full",
                out_dir=pathlib.Path(tmp) / dtype,
                dtype=dtype,
                description=desc,
                arg_names=names,
            )
            cc_s, t[dtype] = _c_time(ex, cc, n)
            if dtype == "float64":
                out += [("export_qsf_full_ops", ex.n_ops, "scalar ops"), ("export_qsf_full_cc", cc_s, "s")]
                _, t["native"] = _c_time(ex, cc, n, ("-march=native", "-fno-math-errno"))
    out += [
        ("export_qsf_full_time_1core_f64", t["float64"], "s"),
        ("export_qsf_full_time_1core_f32", t["float32"], "s"),
        ("export_qsf_full_time_1core_f64_native", t["native"], "s"),
        ("export_qsf_full_vs_authors_cpp_f64", t["float64"] / AUTHORS_CPP_S, "ratio"),
    ]
    # the in-process library of the same function (the same C text), one thread
    from jaxaero import codegen

    lib = codegen.c_function(fn, *ex_args, name="qsf_full_lib", threads=1)
    X1 = np.asarray(0.01 * jax.random.normal(jax.random.PRNGKey(1), (n, 16)))
    Y1, S1 = np.zeros((n, 4, 7)), np.zeros((n, 4))
    out.append(("export_qsf_full_inprocess_time_1core_f64", timeit(lambda: lib.host(X1, Y1, S1), repeat=5) / n, "s"))
    # jaxaero's XLA path for the same function, side by side
    x, yd, s = ex_args
    one = jax.jit(fn)
    block(one(x, yd, s))
    out.append(("export_qsf_full_xla_latency_f64", timeit(one, x, yd, s, repeat=5, number=20), "s"))
    B = 256 if QUICK else 1024
    X = 0.01 * jax.random.normal(jax.random.PRNGKey(0), (B, 16))
    batch = jax.jit(jax.vmap(fn))
    out.append(
        ("export_qsf_full_xla_time_f64", timeit(batch, X, jnp.zeros((B, 4, 7)), jnp.zeros((B, 4)), repeat=3) / B, "s")
    )
    return out


#: the anchors of BENCHMARKS.md's goal column
GOALS = {
    "export_qsf_full_time_1core_f64": "authors' Matlab-Coder C++: 3.7 us",
    "export_qsf_full_time_1core_f32": "authors' Matlab-Coder C++: 3.7 us",
    "export_qsf_full_vs_authors_cpp_f64": "<= 1 (as fast as the authors' C++)",
    "export_qsf_full_xla_time_f64": "the XLA path, side by side",
}
