"""Monte-Carlo throughput: 20 s QSF_0 closed loops of the full SLS at 1 kHz (issue 8).

``mc_sls_rollouts_per_s``: rollouts per second of :func:`jaxaero.studies.montecarlo.montecarlo` on the
default device (float32, RK4 at 1 ms, controller at 1 kHz, random Table 3.1 perturbations), after
compilation; ``mc_sls_compile`` the first-chunk time minus the steady-state time (compile);
``mc_sls_10k_projected`` the projected wall time of 10,000 rollouts. Goals: 10,000 in <= 60 s on one
H100, <= 30 min on the 2-core CPU.

``mc_sls_cpu_scaling_<k>dev``: the same study on ``k`` forced host CPU devices
(``XLA_FLAGS=--xla_force_host_platform_device_count=k``, one subprocess per ``k``, ``shard_map`` over the
batch), rollouts/s. Skipped on GPU.

Sizes: ``--quick`` runs 2 s horizons and small batches (smoke test);
``JAXAERO_BENCH_MC_BATCH`` overrides the batch (default 4096 on GPU, 32 on CPU),
``JAXAERO_BENCH_SCALING_BATCH`` / ``JAXAERO_BENCH_SCALING_T`` the scaling study's batch and horizon.
``JAXAERO_BENCH_MC_KIND=GC`` measures the geometric controller instead (names get a ``_gc`` tag).
``JAXAERO_BENCH_MC_BACKEND=c`` evaluates the QSF by generated C (``TrackingQSF.compiled``, CPU only;
names get a ``_c`` tag): ``python benchmarks/run.py bench_mc_sls`` with and without it compares the two.
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from benchmarks._util import QUICK, on_gpu, option  # noqa: E402


def _measure(n_dev: int, batch: int, t_final: float, chunks: int = 2, kind: str = "QSF_0",
             backend: str = "xla") -> dict:
    """``jaxaero.thesis.sls_studies.measure_rate``: ``chunks + 1`` chunks of ``batch`` rollouts, float32; the
    first compiles, the rest are timed (wall and process CPU time)."""
    import jax.numpy as jnp

    from jaxaero.thesis import sls_studies as S

    m = S.measure_rate(kind, batch, t_final, 1e-3, None, jnp.float32, chunks=chunks,
                       devices=n_dev if n_dev > 1 else None, backend=backend)
    # per-horizon rate (the 20 s scaling is applied by the callers)
    m["rollouts_per_s"] = m["rollouts_per_s_20s"] * 20.0 / t_final
    m["compile_s"] = m["compile_wall_s"]
    m["diverged"] = m["diverged_frac"]
    return m


KIND = option("mc_kind", "QSF_0")   # QSF_0 (the benchmark) or GC
BACKEND = option("mc_backend", "xla")


def bench_mc_sls():
    batch = 8 if QUICK else option("mc_batch", 4096 if on_gpu() else 32)
    t_final = 2.0 if QUICK else 20.0
    m = _measure(1, batch, t_final, kind=KIND, backend=BACKEND)
    rate = m["rollouts_per_s"] * t_final / 20.0     # express in 20 s rollouts
    tag = ("" if KIND == "QSF_0" else f"_{KIND.lower()}") + ("" if BACKEND == "xla" else f"_{BACKEND}")
    cpu_rate = m["rollouts_per_cpu_s_20s"]        # already in 20 s rollouts
    return [(f"mc_sls{tag}_rollouts_per_s", rate, "rollouts/s"),
            (f"mc_sls{tag}_rollouts_per_cpu_s", cpu_rate, "rollouts per process-CPU s"),
            (f"mc_sls{tag}_compile", m["compile_s"], "s"),
            (f"mc_sls{tag}_10k_projected", 1e4 / rate, "s"),
            (f"mc_sls{tag}_diverged_frac", m["diverged"], "fraction")]


def bench_mc_sls_cpu_scaling():
    if on_gpu():
        return []
    batch = 8 if QUICK else option("scaling_batch", 16)
    t_final = 1.0 if QUICK else option("scaling_t", 5.0)
    out = []
    for k in (1, 2, 4):
        env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={k}", JAX_PLATFORMS="cpu",
                   PYTHONPATH=str(HERE.parent))
        p = subprocess.run([sys.executable, str(pathlib.Path(__file__)), "--worker", str(k), str(batch), str(t_final),
                            KIND],
                           env=env, capture_output=True, text=True, timeout=3600)
        if p.returncode != 0:
            raise RuntimeError(p.stderr[-2000:])
        m = json.loads(p.stdout.strip().splitlines()[-1])
        tag = "" if KIND == "QSF_0" else f"_{KIND.lower()}"
        out.append((f"mc_sls{tag}_cpu_scaling_{k}dev", m["rollouts_per_s"] * t_final / 20.0,
                    "rollouts/s (20 s equiv.)"))
        out.append((f"mc_sls{tag}_cpu_scaling_{k}dev_chunk_wall", m["steady_chunk_wall_s"], "s"))
    return out


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        k, batch, t_final = int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
        print(json.dumps(_measure(k, batch, t_final, kind=sys.argv[5] if len(sys.argv) > 5 else "QSF_0")))
