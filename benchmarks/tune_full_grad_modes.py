"""Compile time, peak memory and step time of the full-SLS QSF_1 tuning gradient, one differentiation mode per
process (issue 8; docs/results/studies.md section 3):

    python -u benchmarks/tune_full_grad_modes.py MODE [QSF_1]     # MODE: fwd jvp1 jacfwd fwdgrad rev rev_remat

Env: T (horizon, 2 s), DT (RK4, 2e-3), CDT (control, 1e-2), N (scenarios, 4), W (diag | tied weights),
LIMIT_GB (exit when the resident memory passes it, 8)."""
import os, sys, time, threading, resource
LIMIT_GB = float(os.environ.get("LIMIT_GB", "8"))
def watchdog():
    while True:
        rss = int(open("/proc/self/statm").read().split()[1]) * 4096 / 2**30
        if rss > LIMIT_GB:
            print(f"WATCHDOG: rss {rss:.2f} GB > {LIMIT_GB} GB, exiting", flush=True); os._exit(3)
        time.sleep(0.5)
threading.Thread(target=watchdog, daemon=True).start()
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
from jaxaero.thesis import sls_studies as S, tuning
mode = sys.argv[1]; kind = sys.argv[2] if len(sys.argv) > 2 else "QSF_1"
T = float(os.environ.get("T", "2")); dt = float(os.environ.get("DT", "2e-3")); cdt = float(os.environ.get("CDT", "1e-2"))
n = int(os.environ.get("N", "4"))
def peak(): return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
t0 = time.perf_counter()
sc = S.sls_scenario(kind, t_final=T, dt=dt, control_dt=cdt, K="sample")
print("scenario build", time.perf_counter() - t0, "s; peak GB", peak(), flush=True)
J = tuning.closed_loop_cost(sc, lambda th: {"K": S.lqr_gain_from_log_weights(th)}, remat=mode.endswith("remat"))
Sm, keys = tuning.draw_samples(S.sls_sampler(), n, jax.random.PRNGKey(0))
th = S.thesis_log_weights(os.environ.get("W", "diag"))
if mode == "fwd":
    f = J
elif mode == "jvp1":
    d = jax.tree_util.tree_map(jnp.ones_like, th)
    f = lambda th, s, k: jax.jvp(lambda t: J(t, s, k), (th,), (d,))
elif mode == "jacfwd":
    f = lambda th, s, k: (J(th, s, k), jax.jacfwd(J)(th, s, k))
elif mode in ("rev", "rev_remat"):
    f = tuning.value_and_grad(J, "reverse")
elif mode == "fwdgrad":
    f = tuning.value_and_grad(J, "forward")
else:
    raise SystemExit(mode)
t0 = time.perf_counter(); c0 = time.process_time()
lo = jax.jit(f).lower(th, Sm, keys)
t1 = time.perf_counter(); c1 = time.process_time()
c = lo.compile()
t2 = time.perf_counter(); c2 = time.process_time()
print(f"{mode} {kind}: lower {t1-t0:.1f} s ({c1-c0:.1f} CPU-s), compile {t2-t1:.1f} s ({c2-c1:.1f} CPU-s), peak GB {peak():.2f}", flush=True)
out = c(th, Sm, keys); jax.block_until_ready(out)
t3 = time.perf_counter()
c3 = time.process_time()
out = c(th, Sm, keys); jax.block_until_ready(out)
t4 = time.perf_counter(); c4 = time.process_time()
print(f"{mode}: first run {t3-t2:.2f} s, second run {t4-t3:.2f} s ({c4-c3:.2f} CPU-s), peak GB {peak():.2f}", flush=True)
print(jax.tree_util.tree_map(lambda a: np.asarray(a).round(6).tolist(), out))
