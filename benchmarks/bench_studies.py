"""Monte-Carlo throughput: 20 s QSF_0 closed loops of the full SLS at 1 kHz, and multi-process scaling.

``mc_sls_rollouts_per_s``: rollouts per second of :func:`jaxaero.studies.montecarlo.montecarlo` on the
default device (float32, RK4 at 1 ms, controller at 1 kHz, random Table 3.1 perturbations), after
compilation; ``mc_sls_compile`` the first-chunk time minus the steady-state time (compile);
``mc_sls_10k_projected`` the projected wall time of 10,000 rollouts. Goals: 10,000 in <= 60 s on one
H100, <= 30 min on the 2-core CPU.

``mc_sls_cpu_scaling_<k>dev``: the same study on ``k`` forced host CPU devices
(``XLA_FLAGS=--xla_force_host_platform_device_count=k``, one subprocess per ``k``, ``shard_map`` over the
batch), rollouts/s. Skipped on GPU.

``mc_pm_<k>proc_rollouts_per_s``: a point-mass Monte-Carlo study (:mod:`jaxaero.studies.examples`, 5 s at
10 ms, LQR, noise) as a ``jax.distributed`` program of ``k`` local CPU processes (gloo collectives), the
processes launched side by side in one run for k = 1 (plain, no jax.distributed) and 2; steady-state
rollouts per second (after each process's first, compiling chunk); ``..._wall`` the whole call
(compile, chunks, exchange); ``mc_pm_2proc_efficiency`` = rate(2) / (2 rate(1)). The ``_1core`` rows
pin each process to one core (``sched_setaffinity``), the per-core scaling of the multi-process
machinery without XLA's threads sharing the cores. Skipped on GPU.
``--set mp_n=N`` / ``--set mp_chunk=C`` set the study size (default 4096 / 256).

Sizes: ``--quick`` runs 2 s horizons and small batches (smoke test);
``--set mc_batch=N`` overrides the batch (default 4096 on GPU, 32 on CPU),
``--set scaling_batch=N`` / ``--set scaling_t=T`` the scaling study's batch and horizon.
``--set mc_kind=GC`` measures the geometric controller instead (names get a ``_gc`` tag).
``--set mc_backend=c`` evaluates the QSF by generated C (``TrackingQSF.compiled``, CPU only;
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


def _measure(
    n_dev: int, batch: int, t_final: float, chunks: int = 2, kind: str = "QSF_0", backend: str = "xla"
) -> dict:
    """``jaxaero.thesis.sls_studies.measure_rate``: ``chunks + 1`` chunks of ``batch`` rollouts, float32; the
    first compiles, the rest are timed (wall and process CPU time)."""
    import jax.numpy as jnp

    from jaxaero.thesis import sls_studies as S

    m = S.measure_rate(
        kind,
        batch,
        t_final,
        1e-3,
        None,
        jnp.float32,
        chunks=chunks,
        devices=n_dev if n_dev > 1 else None,
        backend=backend,
    )
    # per-horizon rate (the 20 s scaling is applied by the callers)
    m["rollouts_per_s"] = m["rollouts_per_s_20s"] * 20.0 / t_final
    m["compile_s"] = m["compile_wall_s"]
    m["diverged"] = m["diverged_frac"]
    return m


KIND = option("mc_kind", "QSF_0")  # QSF_0 (the reference benchmark) or GC
BACKEND = option("mc_backend", "xla")


def bench_mc_sls():
    batch = 8 if QUICK else option("mc_batch", 4096 if on_gpu() else 32)
    t_final = 2.0 if QUICK else 20.0
    m = _measure(1, batch, t_final, kind=KIND, backend=BACKEND)
    rate = m["rollouts_per_s"] * t_final / 20.0  # express in 20 s rollouts
    tag = ("" if KIND == "QSF_0" else f"_{KIND.lower()}") + ("" if BACKEND == "xla" else f"_{BACKEND}")
    cpu_rate = m["rollouts_per_cpu_s_20s"]  # already in 20 s rollouts
    return [
        (f"mc_sls{tag}_rollouts_per_s", rate, "rollouts/s"),
        (f"mc_sls{tag}_rollouts_per_cpu_s", cpu_rate, "rollouts per process-CPU s"),
        (f"mc_sls{tag}_compile", m["compile_s"], "s"),
        (f"mc_sls{tag}_10k_projected", 1e4 / rate, "s"),
        (f"mc_sls{tag}_diverged_frac", m["diverged"], "fraction"),
    ]


def bench_mc_sls_cpu_scaling():
    if on_gpu():
        return []
    batch = 8 if QUICK else option("scaling_batch", 16)
    t_final = 1.0 if QUICK else option("scaling_t", 5.0)
    out = []
    for k in (1, 2, 4):
        env = dict(
            os.environ,
            XLA_FLAGS=f"--xla_force_host_platform_device_count={k}",
            JAX_PLATFORMS="cpu",
            PYTHONPATH=str(HERE.parent),
        )
        p = subprocess.run(
            [sys.executable, str(pathlib.Path(__file__)), "--worker", str(k), str(batch), str(t_final), KIND],
            env=env,
            capture_output=True,
            text=True,
            timeout=3600,
        )
        if p.returncode != 0:
            raise RuntimeError(p.stderr[-2000:])
        m = json.loads(p.stdout.strip().splitlines()[-1])
        tag = "" if KIND == "QSF_0" else f"_{KIND.lower()}"
        out.append(
            (f"mc_sls{tag}_cpu_scaling_{k}dev", m["rollouts_per_s"] * t_final / 20.0, "rollouts/s (20 s equiv.)")
        )
        out.append((f"mc_sls{tag}_cpu_scaling_{k}dev_chunk_wall", m["steady_chunk_wall_s"], "s"))
    return out


MP_WORKER = """
import json, sys, time
rank, nproc, port, n, chunk, pin = (int(a) for a in sys.argv[1:7])
if pin:
    import os
    os.sched_setaffinity(0, {rank % os.cpu_count()})     # one core per process
import jax
from jaxaero.studies import distributed as dist
if nproc > 1:
    dist.initialize(f"127.0.0.1:{port}", nproc, rank, initialization_timeout=300)
import jax.numpy as jnp
from jaxaero.studies import examples as ex, montecarlo as mc
K = ex.point_mass_lqr(jnp.zeros(4), jnp.log(0.1))
sc = ex.point_mass_scenario(K, t_final=5.0, dt=0.01, noise=True)
stamps = []
t0 = time.time()
r = mc.montecarlo(sc, ex.point_mass_sampler(noise_std=0.01), n, jax.random.PRNGKey(0), chunk=chunk,
                  progress=False, on_chunk=lambda c, m: stamps.append(time.time()))
print(json.dumps({"t0": t0, "t_end": time.time(), "stamps": stamps, "n": r.n,
                  "rmse_sum": float(jnp.sum(jnp.where(jnp.isfinite(r.metrics["rmse"]), r.metrics["rmse"], 0)))}))
dist.shutdown()
"""


def _run_mp(nproc: int, n: int, chunk: int, pin: bool = False) -> list[dict]:
    from jaxaero.studies import distributed as dist

    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(HERE.parent))
    procs = dist.launch_local(MP_WORKER, nproc, [str(n), str(chunk), str(int(pin))], env)
    res = []
    for p in procs:
        out, err = p.communicate(timeout=3600)
        if p.returncode != 0:
            raise RuntimeError(err[-2000:])
        res.append(json.loads(out.strip().splitlines()[-1]))
    return res


def bench_mc_multiprocess_cpu():
    """1 and 2 local processes of one Monte-Carlo study, side by side in this run (module docstring)."""
    if on_gpu():
        return []
    n = 512 if QUICK else option("mp_n", 4096)
    chunk = 64 if QUICK else option("mp_chunk", 256)
    rows, sums = [], {}
    # as launched (XLA's threads may use every core in each process), then pinned to one core per process
    for pin, tag in ((False, ""), (True, "_1core")):
        rates = {}
        for k in (1, 2):
            res = _run_mp(k, n, chunk, pin)
            # steady state: the chunks after each process's first (which compiles), over the span from the
            # earliest first-chunk end to the latest last-chunk end
            steady = sum(len(r["stamps"]) - 1 for r in res) * chunk
            span = max(r["stamps"][-1] for r in res) - min(r["stamps"][0] for r in res)
            rates[k] = steady / span
            wall = max(r["t_end"] for r in res) - min(r["t0"] for r in res)
            sums[(pin, k)] = res[0]["rmse_sum"]
            rows += [
                (f"mc_pm_{k}proc{tag}_rollouts_per_s", rates[k], "rollouts/s"),
                (f"mc_pm_{k}proc{tag}_wall", wall, "s"),
            ]
        rows.append((f"mc_pm_2proc{tag}_efficiency", rates[2] / (2 * rates[1]), "fraction of 2x one process"))
    rows.append(("mc_pm_2proc_same_result", float(len(set(sums.values())) == 1), "1 = identical summaries"))
    return rows


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        k, batch, t_final = int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
        print(json.dumps(_measure(k, batch, t_final, kind=sys.argv[5] if len(sys.argv) > 5 else "QSF_0")))

#: the anchors of BENCHMARKS.md's goal column
GOALS = {
    "mc_pm_2proc_efficiency": "1 = perfect scaling over 2 processes",
    "mc_pm_2proc_1core_efficiency": "1 = perfect scaling over 2 processes",
    "mc_sls_10k_projected": "10,000 rollouts <= 30 min on the 2-core CPU",
}
