# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Studies: Monte-Carlo robustness, regions of attraction, gradient tuning
#
# `jaxaero.studies` turns a closed loop into distributions: a `Scenario` (plant, controller, initial
# state, reference, horizon, metrics) and a sampler over parameters, disturbances and initial states give
# thousands of vmapped rollouts, chunked for bounded memory, saved per chunk so an interrupted study
# resumes, and shardable over devices. Gains and LQR weights are tuned by gradient through the rollouts and
# through the differentiable CARE of `jaxaero.control.lqr`.
#
# The machinery is shown first on a small system (a planar point mass with drag, saturation and an LQR),
# then on the slung-load system with QSF_0/1/2 and the geometric controller. `JAXAERO_QUICK=1` (set by the
# test suite) shrinks batches and horizons.

# %%
import os
import tempfile
import time
import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np
import optax
import matplotlib.pyplot as plt

from jaxaero.studies import montecarlo as mc, roa, tuning, examples as ex

QUICK = os.environ.get("JAXAERO_QUICK", "0") == "1"
N_MC = 64 if QUICK else 2000

# %% [markdown]
# ## 1. Monte-Carlo on the point mass
#
# Mass and drag +-30 %, initial position uniform in a 4 m box, constant disturbance up to 0.5 N, LQR
# designed on the nominal model. Two gains: `R = 0.1` and `R = 1`.

# %%
samp = ex.point_mass_sampler()
key = jax.random.PRNGKey(0)
results = {}
for r in (0.1, 1.0):
    K = ex.point_mass_lqr(jnp.zeros(4), jnp.log(r))
    sc = ex.point_mass_scenario(K)
    t0 = time.perf_counter()
    results[f"LQR R={r}"] = mc.montecarlo(sc, samp, N_MC, key, chunk=512, progress=False)
    print(f"R={r}: {N_MC} rollouts in {time.perf_counter() - t0:.2f} s (incl. compile)")
print(mc.summary_table(results))
mc.plot_cdfs(results)
# %% [markdown]
# ### Interrupted and resumed
#
# Chunks are written atomically (`np.savez` to a temp file, then `os.replace`). Here the study is stopped
# after chunk 1 (an exception from the per-chunk hook stands in for a crash) and resumed: only the missing
# chunks are computed and the result equals the uninterrupted study.

# %%
sc = ex.point_mass_scenario(ex.point_mass_lqr(jnp.zeros(4), jnp.log(0.1)))
out = tempfile.mkdtemp()


def crash(k, m):
    if k == 1:
        raise KeyboardInterrupt


try:
    mc.montecarlo(sc, samp, N_MC, key, chunk=N_MC // 4, out=out, progress=False, on_chunk=crash)
except KeyboardInterrupt:
    print("interrupted; on disk:", sorted(os.listdir(out)))
res = mc.montecarlo(sc, samp, N_MC, key, chunk=N_MC // 4, out=out, progress=False)
ref = mc.montecarlo(sc, samp, N_MC, key, chunk=N_MC // 4, progress=False)
print(
    "chunks computed on resume:",
    res.computed_chunks,
    "| identical:",
    all(np.array_equal(res.metrics[k], ref.metrics[k]) for k in ref.metrics),
)

# %% [markdown]
# ## 2. Region of attraction
#
# A saturated PD on an inverted pendulum (`|u| <= 0.8 < 1`) has a bounded basin; the static torque balance
# `sin(theta) = u_max` (black line) bounds it at rest.

# %%
n = 15 if QUICK else 41
pts, axes = roa.grid([-1.6, -2.0], [1.6, 2.0], [n, n])
rp = roa.success_map(ex.pendulum_scenario(), {}, lambda p: p, pts, axes=axes, progress=False)
roa.plot_success_map(
    rp, labels=("theta0 [rad]", "theta_dot0 [rad/s]"), domain=lambda P: np.arcsin(0.8) - np.abs(P[:, 0])
)
# %% [markdown]
# ### 2b. The slung-load system: QSF_1 against the geometric controller
#
# `jaxaero roa --plane angles|position --backend c ...` maps success over 41 x 41
# initial conditions of the nominal plant (results and explanation on the studies results page). The
# QSF's region of attraction is bounded by the zero-thrust singularity (3.51c), long before the QSF domain
# of Section 3.1.4 (black square). `jaxaero.thesis.results.ensure("roa")` finds the maps in the user cache
# or runs those commands (minutes with the generated-C QSF); quick mode computes a 5 x 5 map of the
# geometric controller only, as a smoke test.

# %%
from jaxaero import io
from jaxaero.thesis import results as reproduced

roa_dir = reproduced.ensure("roa", quick=QUICK)
fig, axs = plt.subplots(2, 1, figsize=(9, 8))
for ax, plane in zip(axs, ("angles", "position")):
    ax.imshow(plt.imread(roa_dir / f"roa_{plane}.png"))
    ax.axis("off")
    res = io.read_json(roa_dir / f"roa_{plane}.json")
    print(
        plane,
        f"({res['num']} x {res['num']})",
        {k: f"{100 * v['success_rate']:.1f} %" for k, v in res["results"].items()},
    )

# %% [markdown]
# ## 3. Tuning LQR weights by gradient through rollouts and the CARE
#
# Cost: mean squared position error plus `0.02 |u|^2`, over training scenarios; parameters the log
# weights of `Q = diag(exp(q))`, `R = exp(r) I`. Gradients flow through `sim.simulate` and through the CARE
# by implicit differentiation. Evaluated on held-out scenarios.

# %%
scT = ex.point_mass_scenario(None, t_final=3.0, dt=0.03)
gains_fn = lambda th: {"K": ex.point_mass_lqr(th["log_q"], th["log_r"])}
cost = lambda s_, tj, s: tuning.tracking_cost(s_, tj, input_weight=0.02)
J = tuning.closed_loop_cost(scT, gains_fn, cost)
sampT = ex.point_mass_sampler(rel=0.3, w_max=0.3)
S_tr, k_tr = tuning.draw_samples(sampT, 16 if QUICK else 64, jax.random.PRNGKey(1))
S_te, k_te = tuning.draw_samples(sampT, 64 if QUICK else 1000, jax.random.PRNGKey(2))
th0 = {"log_q": jnp.zeros(4), "log_r": jnp.array(np.log(10.0))}
th, hist = tuning.optimize(J, th0, optimizer=optax.adam(0.1), steps=40 if QUICK else 150, args=(S_tr, k_tr))
e0 = tuning.evaluate(scT, gains_fn(th0), S_te, k_te, cost)
e1 = tuning.evaluate(scT, gains_fn(th), S_te, k_te, cost)
print(
    f"held-out cost: initial {e0['cost'].mean():.4f} -> tuned {e1['cost'].mean():.4f} "
    f"({100 * (1 - e1['cost'].mean() / e0['cost'].mean()):.1f} % lower; better on "
    f"{100 * np.mean(e1['cost'] < e0['cost']):.0f} % of held-out scenarios)"
)
print("tuned Q diag =", np.round(np.exp(np.asarray(th["log_q"])), 3), " R =", float(np.exp(th["log_r"])))
plt.figure(figsize=(4, 3))
plt.semilogy(hist)
plt.xlabel("Adam step")
plt.ylabel("training cost")
# %% [markdown]
# ## 4. Identifying mass and drag from a trajectory
#
# One-step RK4 prediction error, log-parameters, Adam.

# %%
from jaxaero import sim

dt = 0.02
ts = dt * np.arange(200)
u_fn = lambda t: jnp.stack([2.0 * jnp.sin(1.3 * t), 1.5 * jnp.cos(0.7 * t)])
_, xs = sim.integrate(
    lambda t, x, u: ex.point_mass_dynamics(x, u, 1.3, 0.7), jnp.array([0.5, -0.2, 0.0, 0.3]), u_fn, ts[-1], dt
)
us = jax.vmap(u_fn)(jnp.asarray(ts))
f = lambda th, x, u: ex.point_mass_dynamics(x, u, jnp.exp(th["log_m"]), jnp.exp(th["log_d"]))
thi, h = tuning.identify(
    f,
    {"log_m": jnp.array(0.0), "log_d": jnp.array(np.log(0.3))},
    ts,
    xs[:200],
    us,
    steps=300,
    optimizer=optax.adam(0.05),
)
print(f"mass {float(np.exp(thi['log_m'])):.4f} kg (true 1.3), drag {float(np.exp(thi['log_d'])):.4f} N s/m (true 0.7)")

# %% [markdown]
# ## 5. The slung-load system: QSF_0, QSF_1, QSF_2 and GC as distributions
#
# `jaxaero.thesis.sls_mc.run_study` (command line: `jaxaero mc --n 10000 --out DIR`)
# runs every controller on the *same* scenarios: Table 3.1 plant with masses +-20 %, `L` +-10 %, drag
# x0.5-1.5, constant disturbances up to `f_e = [5, 5, 10] N`, `tau_e` up to `[1, 0.2, 0.2] N m`, initial load
# offsets in a +-2 m box; controllers designed on nominal Table 3.1 (QSF_0's integral action from the
# augmented LQR, see `qsf_gains`). Chunks are saved under `DIR/<controller>/`, so an interrupted study
# resumes; `DIR/summary.md` holds the table, `DIR/cdf.png` the CDFs. Success: neither diverged nor
# singular and a steady-state error <= 0.1 m. Building a QSF (QSFA) and compiling its closed loop takes
# minutes on a small CPU, so quick mode runs a few short GC rollouts only; the 10,000-scenario numbers are
# on the studies results page.

# %%
from jaxaero.thesis import sls_mc

N_SLS, T_SLS = (8, 0.5) if QUICK else (256, 20.0)
study = sls_mc.run_study(
    tempfile.mkdtemp(),
    N_SLS,
    kinds=("GC",) if QUICK else sls_mc.CONTROLLERS,
    chunk=N_SLS // 2,
    t_final=T_SLS,
    dt=2e-3 if QUICK else 1e-3,
    progress=False,
)
if not QUICK:
    sls_mc.plot_study(study["results"])

# %% [markdown]
# ## 6. Gradient tuning of the outer-loop QSF against the thesis weights
#
# The 10-state outer-loop model (4.11) with the outer QSF at 50 Hz (Section 4.3.2): log LQR weights (10 + 1)
# tuned by Adam through the rollouts and the CARE on the cost `mean |p_L - p_d|^2 + 1e-3 mean |F - F_hover|^2`
# over training scenarios (masses +-20 %, `L` +-10 %, force disturbance, initial offsets in +-1 m), then
# thesis and tuned gains on held-out scenarios. The reverse-mode compile takes minutes on a CPU: quick
# mode only checks that the thesis weights reproduce the Section 4.3.3 gain.

# %%
from jaxaero.control import qsf
from jaxaero.thesis import sls_tuning

K_th = sls_tuning.outer_gain_from_log_weights(sls_tuning.outer_thesis_log_weights())
print("thesis weights -> Section 4.3.3 gain:", np.allclose(K_th, qsf.sls_outer_lqr_gain(), rtol=1e-8, atol=1e-10))
if not QUICK:
    res = sls_tuning.tune_outer_lqr_weights(n_train=16, n_test=256, t_final=4.0, steps=30)
    print(sls_tuning.compare_heldout(res))
    plt.figure(figsize=(4, 3))
    plt.plot(res["history"])
    plt.xlabel("Adam step")
    plt.ylabel("training cost")

# %% [markdown]
# ## 7. Masses and drag of the slung-load system from one trajectory
#
# A GC figure-8 closed loop of a plant with `m_Q = 1.75 kg`, `m_L = 0.2 kg` and drag x1.4 (Table 3.1:
# 1.6 kg, 0.16 kg, x1) is recorded; `identify_params` fits log `m_Q`, `m_L` and the
# drag scale to the one-step RK4 prediction error by L-BFGS, starting from Table 3.1 (full mode only).

# %%
if not QUICK:  # a GC closed loop and an L-BFGS fit: about a minute of CPU, skipped in quick mode
    from jaxaero.thesis import sls_identification

    idr = sls_identification.identify_demo(t_final=4.0, steps=40)
    for k in idr["truth"]:
        print(
            f"{k:5s} true {idr['truth'][k]:.4f}  prior {idr['prior'][k]:.4f}  estimate {idr['estimate'][k]:.4f}  "
            f"rel. error {100 * idr['rel_error'][k]:+.3f} %"
        )

# %% [markdown]
# ## 8. I&I over random planes and the PD / RL hover over initial states
#
# `jaxaero.thesis.compare`: the I&I plane-contact law over random planes, estimates and force-noise levels
# (`ch5.robustness_batch`), and the hover test of Section 6.3.3 from initial states with the thesis's
# spread scaled by 1, 2, 4. A trained policy is compared when `JAXAERO_RL_RUN` names a `jaxaero train` run
# (`jaxaero reproduce compare rl --run DIR`); otherwise the PD alone.

# %%
from jaxaero.thesis import compare

ii = compare.iandi_planes(16 if QUICK else 1000, t_final=0.5 if QUICK else 6.0)
print(
    f"I&I: {ii['n']} planes, converged {100 * ii['converged_rate']:.1f} %, diverged {ii['diverged']}, "
    f"{ii['wall_s']:.1f} s"
)
print(ii["summary"])
pol, env = None, None
if os.environ.get("JAXAERO_RL_RUN"):
    from jaxaero.rl import load_policy

    pol = load_policy(os.environ["JAXAERO_RL_RUN"])
    env = pol.config.env
hv = compare.rl_vs_pd(pol, env, n=16 if QUICK else 1000, scales=(1.0, 4.0) if QUICK else (1.0, 2.0, 4.0))
fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
compare.plot_cdfs({"I&I": ii["raw"]}, "e_final", ax=ax[0])
compare.plot_cdfs({f"{c} x{s:g}": hv[s][c] for s in hv for c in ("PD", "RL") if c in hv[s]}, "ss_pos_err", ax=ax[1])
for s in hv:
    print(f"spread x{s:g}:", {c: round(v["success_rate"], 3) for c, v in hv[s]["summary"].items()})
