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
# # Quadrotor hover by PPO (Chapter 6)
#
# The 12-state quadrotor (6.23) stepped by (6.24) at 1 ms (`jaxaero.models.quadrotor`), the Brax-API
# environment with the rewards r_a, r_b, r_c (6.25)-(6.28) (`jaxaero.rl.envs`), and PPO of Section 6.2
# (`jaxaero.rl.ppo`): `make_train(config)` returns a pure `train(key, hparams)`, so all seeds of a reward
# train in one `jax.vmap`. Figures: training curves over 6 seeds (Fig. 6.5), the Table 6.1 sets
# (Fig. 6.6), the hover test per reward (Figs. 6.7-6.10) and the figure-8 against the PD (6.29)
# (Fig. 6.11). `JAXAERO_QUICK=1` (the test suite) shrinks every run to a smoke test: its numbers mean
# nothing; the full run uses the `fast` preset.

# %%
import os
import time
import jax
import jax.numpy as jnp
import numpy as np
import matplotlib.pyplot as plt

from jaxaero.rl import ppo, evaluate
from jaxaero.thesis import ch6

QUICK = os.environ.get("JAXAERO_QUICK", "0") == "1"
PRESET = "tiny" if QUICK else "fast"
SEEDS = 2 if QUICK else 6
OVER = {"num_iterations": 2} if QUICK else {}
HOVER_N = 10 if QUICK else ch6.HOVER_N

# %% [markdown]
# ## The reproduced study (Figs. 6.5-6.11 from a full run)
#
# `jaxaero reproduce ch6 --out DIR --parts rewards fig8 table61 figures` (CPU, fast preset, 600
# iterations, 6 seeds per setting; the JSON files carry the date, command, load and timings) writes the
# study; `jaxaero.thesis.results.ensure("ch6")` finds it in the user cache or runs that command (its
# duration is on the Chapter 6 results page). The study has no small version, so in quick mode the cells below draw it only if it is already
# in the cache; the sections after them retrain live (in quick mode as a smoke test). Input oscillation:
# the RMS change of the torque between control periods over the whole 10 s hover test (`incr_rms_tau`,
# `jaxaero.rl.evaluate.input_oscillation`), for the deterministic and the stochastic policy; the
# figure-8 clip is chosen on seeds 10..15 and reported on seeds 20..25.

# %%
from jaxaero import io
from jaxaero.thesis import results as reproduced

STUDY = reproduced.path("ch6") if QUICK else reproduced.ensure("ch6")
study = {p.stem: io.read_json(p) for p in sorted(STUDY.glob("*.json"))} if STUDY.exists() else {}
if not study:
    print("no Chapter 6 study in", STUDY, "- compute it with:", *reproduced.command("ch6"))
print("study parts:", {k: (v["date_utc"], round(v["wall_s"]), v["iterations"]) for k, v in study.items()})
if "rewards" in study:
    r = study["rewards"]
    print(
        f"{'':>4s} {'hover success':>22s} {'ss |p| m':>9s} {'incr_rms_tau det':>22s} {'incr_rms_tau stoch':>22s} "
        f"{'... common noise':>22s}"
    )
    for rew, rows in r["rewards"].items():
        col = lambda mode, k: np.array([x[mode][k] for x in rows])
        rng = lambda a: f"{np.median(a):.2e} [{a.min():.1e},{a.max():.1e}]"
        print(
            f"{rew:>4s} {np.median(col('det', 'success_rate')):22.2f} {np.median(col('det', 'ss_pos_err')):9.3f} "
            f"{rng(col('det', 'incr_rms_tau')):>22s} {rng(col('stoch', 'incr_rms_tau')):>22s} "
            f"{rng(col('stoch_common', 'incr_rms_tau')) if 'stoch_common' in rows[0] else '':>22s}"
        )
    print(" PD", r["pd"]["success_rate"], round(r["pd"]["ss_pos_err"], 3), f"{r['pd']['incr_rms_tau']:.2e}")
    fig, ax = plt.subplots(1, 2, figsize=(13, 4))
    for rew, v in r["v_avg"].items():
        v = np.asarray(v)
        it = np.arange(1, v.shape[1] + 1)
        ax[0].plot(it, v.mean(0), label=rew)
        ax[0].fill_between(it, v.min(0), v.max(0), alpha=0.2)
    ax[0].set_title("Fig. 6.5 (reproduced study): V_avg, mean and range over 6 seeds")
    ax[0].legend()
    if "table61" in study:
        for i, v in enumerate(study["table61"]["v_avg"]):
            v = np.asarray(v)
            ax[1].plot(np.arange(1, v.shape[1] + 1), v.mean(0), label=f"set {i + 1}")
        ax[1].set_title("Fig. 6.6 (reproduced study): r_c, Table 6.1 sets, mean over 6 seeds")
        ax[1].legend()
    for a in ax:
        a.set_xlabel("iteration")
        a.set_ylabel("V_avg")
        a.grid(True)
if "fig8" in study:
    f8 = study["fig8"]
    print(
        "figure-8: clip (vel, pos) chosen on seeds",
        f8["select_seeds"],
        "=",
        f8["chosen"],
        "| test seeds",
        f8["test_seeds"],
        "RMSE chosen",
        np.round(f8["test_rmse_chosen"], 2),
        "unclipped",
        np.round(f8["test_rmse_unclipped"], 2),
        "| PD",
        round(f8["pd_rmse"], 3),
    )

# %% [markdown]
# ## Training: 6 seeds per reward in one program (Fig. 6.5)

# %%
# the three rewards x SEEDS seeds as ONE vmapped program: the reward enters as traced weights
# (r = r_a - w_p |p| - w_tau |tau|, equal to r_a, r_b, r_c bit for bit: tests/rl/test_thesis_rewards.py)
from jaxaero.rl.envs import REWARD_WEIGHTS, QuadrotorEnv

REWS = ("ra", "rb", "rc")
cfg0 = ppo.preset(PRESET, "rc", **OVER)
W = jnp.asarray([REWARD_WEIGHTS[r] for r in REWS for _ in range(SEEDS)], jnp.float32)
keys = jax.vmap(jax.random.PRNGKey)(jnp.tile(jnp.arange(SEEDS), len(REWS)))
train_all = jax.jit(jax.vmap(lambda k, w: ppo.make_train(cfg0, QuadrotorEnv(cfg0.env, reward_weights=(w[0], w[1])))(k)))
t0 = time.perf_counter()
out_all = jax.block_until_ready(train_all(keys, W))
print(
    f"{len(REWS)} rewards x {SEEDS} seeds x {cfg0.num_iterations} iterations in {time.perf_counter() - t0:.1f} s "
    f"({len(REWS) * SEEDS * cfg0.num_iterations * cfg0.steps_per_iteration / 1e6:.1f} M env steps)"
)
results = {
    rew: (
        ppo.preset(PRESET, rew, **OVER),
        jax.tree_util.tree_map(lambda a, i=i: a[i * SEEDS : (i + 1) * SEEDS], out_all),
    )
    for i, rew in enumerate(REWS)
}

fig, ax = plt.subplots(figsize=(7, 4))
for rew, (cfg, out) in results.items():
    v = np.asarray(out["metrics"]["v_avg"])
    it = np.arange(1, v.shape[1] + 1)
    ax.plot(it, v.mean(0), label=rew)
    ax.fill_between(it, v.min(0), v.max(0), alpha=0.2)
ax.set_xlabel("iteration")
ax.set_ylabel("V_avg (return per episode)")
ax.legend()
ax.grid(True)
ax.set_title("Fig. 6.5: training progress, mean and range over seeds")
# %% [markdown]
# ## Hover test per reward (Figs. 6.7-6.10)
#
# 100 documented initial states around p(0) = [1, 1, 0] (`jaxaero.thesis.ch6`), 10 s closed loop with
# the deterministic policy of seed 0; success = never leaves the volume and ends with |p| < 0.2 m,
# |v| < 0.1 m/s, tilt < 5 deg. Steady-state error: mean |p| over the last 2 s; input oscillation:
# half the peak-to-peak over the last 2 s. The PD (6.29) with the thesis gains is the reference.

# %%
s0s = ch6.hover_initial_states(HOVER_N)
hover = {}
for rew, (cfg, out) in results.items():
    params = jax.tree_util.tree_map(lambda x: x[0], out["runner_state"].params)
    pol = evaluate.make_policy(params, cfg.env)
    hover[rew] = evaluate.hover_test(lambda t, y, pol=pol: pol(y), cfg.env, s0s)
pd_hover, pd_fig8 = evaluate.pd_baseline(cfg.env)
hover["PD"] = evaluate.hover_test(pd_hover, cfg.env, s0s, control_dt=cfg.env.dt)
print(f"{'':>4s} {'success':>8s} {'ss |p| m':>9s} {'osc u N':>8s} {'osc tau N m':>30s}")
for k, r in hover.items():
    s = evaluate.summarize_hover(r)
    print(
        f"{k:>4s} {s['success_rate']:8.2f} {s['ss_pos_err_median']:9.3f} {s['osc_amp_u_N']:8.4f} "
        f"{np.array2string(np.array(s['osc_amp_tau_Nm']), precision=5):>30s}"
    )
# the oscillation metric of the Chapter 6 results page, every seed in one program (deterministic policy)
for rew, (cfg, out) in list(results.items())[-1:] if QUICK else results.items():  # quick: r_c only
    m = jax.jit(jax.vmap(lambda p: evaluate.hover_metrics(p, cfg.env, s0s)))(out["runner_state"].params)
    print(rew, "incr_rms_tau per seed [N m]:", np.array2string(np.asarray(m["incr_rms_tau"]), precision=6))

# %%
fig, ax = plt.subplots(2, 4, figsize=(15, 6), sharex=True)
for j, (k, r) in enumerate(hover.items()):
    t, x, u = np.asarray(r["t"]), np.asarray(r["x"][0]), np.asarray(r["u"][0])
    ax[0, j].plot(t, x[:, 0:3])
    ax[0, j].set_title(f"{k}: position [m]")
    ax[1, j].plot(t, u[:, 1:4])
    ax[1, j].set_title(f"{k}: torque [N m]")
    ax[1, j].set_xlabel("t [s]")
fig.tight_layout()

# %% [markdown]
# ## Figure-8 of Section 6.3.3: r_c policy against the PD (Fig. 6.11)
#
# The policy sees the state relative to the reference (the thesis feeds the networks the state only),
# with the position/velocity error clipped per axis as chosen on the selection seeds 10..15 of the
# reproduced study (`fig8.json`; the hover policy was trained at low speeds, the figure-8 moves at up to
# 4 m/s); the unclipped RMSE is printed too.

# %%
cfg, out = results["rc"]
params = jax.tree_util.tree_map(lambda x: x[0], out["runner_state"].params)
vel_clip, pos_clip = study["fig8"]["chosen"] if "fig8" in study else (evaluate.TRACK_VEL_ERR_CLIP, float("inf"))
track = jax.jit(lambda p, v, q: evaluate.tracking_rmse(p, cfg.env, v, q))
rmse, err, _ = track(params, vel_clip, pos_clip)
tr_rl = {"t": np.arange(err.shape[0]) * cfg.env.dt * cfg.env.action_repeat, "err": err, "rmse": float(rmse)}
tr_pd = evaluate.tracking("controller", pd_fig8, cfg.env, control_dt=cfg.env.dt)
print(
    "clip (vel, pos) =",
    (vel_clip, pos_clip),
    "; unclipped relative state: RMSE",
    float(track(params, np.inf, np.inf)[0]),
    "m",
)
fig, ax = plt.subplots(figsize=(8, 4))
ax.plot(np.asarray(tr_pd["t"]), np.asarray(tr_pd["err"]), label=f"PD (6.29): RMSE {tr_pd['rmse']:.3f} m")
ax.plot(np.asarray(tr_rl["t"]), np.asarray(tr_rl["err"]), label=f"PPO r_c: RMSE {tr_rl['rmse']:.3f} m")
ax.set_xlabel("t [s]")
ax.set_ylabel("|p - p_r| [m]")
ax.legend()
ax.grid(True)
# %% [markdown]
# ## Table 6.1 hyperparameter sets for r_c (Fig. 6.6)
#
# The five sets the thesis found successful, 6 seeds each, all in one vmapped program (the full
# 27 x 6 grid is `jaxaero.rl.grid.run_grid`, benchmark `ppo_grid_wall`).

# %%
from jaxaero.rl.grid import grid_hparams

cfg = ppo.preset(PRESET, "rc", **OVER)
hp = grid_hparams(cfg, ch6.TABLE_6_1)
hp_b = jax.tree_util.tree_map(lambda x: jnp.repeat(x, SEEDS), hp)
keys = jax.vmap(jax.random.PRNGKey)(jnp.tile(jnp.arange(SEEDS), len(ch6.TABLE_6_1)))
out = jax.jit(jax.vmap(ppo.make_train(cfg)))(keys, hp_b)
v = np.asarray(out["metrics"]["v_avg"]).reshape(len(ch6.TABLE_6_1), SEEDS, -1)
fig, ax = plt.subplots(figsize=(7, 4))
for i, h in enumerate(ch6.TABLE_6_1):
    ax.plot(v[i].mean(0), label=f"set {i + 1}: {h}")
ax.set_xlabel("iteration")
ax.set_ylabel("V_avg")
ax.legend(fontsize=7)
ax.grid(True)
