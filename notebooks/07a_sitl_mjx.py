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
# # 07a: High-fidelity validation on MuJoCo MJX (the SITL of Sections 2.3.3, 3.3, 4.3.1)
#
# The thesis checked its controllers in PX4-SITL with Gazebo: a multibody slung-load plant with drag at each
# rotor, wind, the PX4 mixer and rotor-speed limit, and controller sampling. Here the same chain runs in
# MuJoCo MJX (`jaxaero.models.mjx`), batched and jittable:
#
# 1. the MJCF model and the masses chosen (the printed rod mass "1.6 kg" is a typo),
# 2. agreement of MJX with the analytic full SLS model (2.14) with drag and wind off,
# 3. the analytic model's lumped drag against RotorS per-rotor drag,
# 4. the SITL studies (QSF on the MJX plant; full horizon only outside quick mode),
# 5. the hexarotor end effector pushing on a plane with MJX contact.
#
# `JAXAERO_QUICK=1` (set by the test suite) shortens horizons.

# %%
import os
import numpy as np
import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import matplotlib.pyplot as plt

from jaxaero import sim
from jaxaero.models import sls
from jaxaero.models.mjx import plant as P
from jaxaero.thesis import sitl

QUICK = os.environ.get("JAXAERO_QUICK", "0") == "1"
print("quick mode:", QUICK)

# %% [markdown]
# ## 1. The MJCF model
#
# World frame = navigation frame N (NED, gravity +z); drone body frame B = forward-right-down. A universal
# joint (hinge about b1, then about the rotated b2) at the drone CoM carries the rod; the load is welded to
# its end. The Gazebo bodies of Section 2.3.3 are: drone 1.6 kg (Table 3.1), rod 0.01 kg with
# diag(8.3e-4, 8.3e-4, 5e-5) kg m^2 (the printed "1.6 kg" is the drone mass: 8.3e-4 = m L^2/12 gives
# m = 0.01 kg for L = 1 m, the rod mass of the public SITL SDF), load 0.16 kg with 4e-3 kg m^2.

# %%
gz = P.load_sls_model(P.SLSBodyParams.gazebo())
import mujoco

for i in range(1, gz.nbody):
    print(
        f"{mujoco.mj_id2name(gz, mujoco.mjtObj.mjOBJ_BODY, i):14s} mass {gz.body_mass[i]:.3f} kg  "
        f"inertia {np.round(gz.body_inertia[i], 6)}  CoM {gz.body_ipos[i]}"
    )
print("nq, nv =", gz.nq, gz.nv, "| integrator RK4, dt =", gz.opt.timestep)

# %% [markdown]
# ## 2. Agreement with the analytic model (drag and wind off)
#
# MJX is built with the bodies (2.14) assumes (thin rod m_C = 0.05 kg, point load; Table 3.1) and driven by
# ideal wrench inputs `u = [u_bar, tau]`; the analytic model is integrated with RK4 at the same step.
# Both get the same random inputs, held at 50 Hz, for 5 s. Integrators: MuJoCo RK4 and `sim.rk4_step`,
# dt = 2 ms (the thrust acts through body-frame site actuators, so its direction is re-evaluated at every
# RK4 stage).

# %%
p = sls.SLSParams.table_3_1().without_drag()
dt, cdt = 0.002, 0.02
T = 1.0 if QUICK else 5.0
pl = P.MJXSLSPlant(P.SLSBodyParams.from_sls(p), actuation="wrench", dt=dt)
n = int(round(T / cdt))
U = sls.hover_input(p)[None] + jax.random.uniform(jax.random.PRNGKey(0), (n, 4), minval=-1, maxval=1) * jnp.array(
    [1.0, 0.01, 0.01, 0.005]
)
ctrl = lambda t, y: U[jnp.clip(jnp.round(t / cdt).astype(int), 0, n - 1)]
xa0 = jnp.zeros(16).at[3].set(0.2).at[4].set(-0.1).at[11].set(0.3)
tra = jax.jit(lambda: sim.simulate(lambda t, x, u: sls.full_dynamics(x, u, p), ctrl, xa0, T, dt, control_dt=cdt))()
trm = jax.jit(lambda: sim.simulate(pl.discrete, ctrl, pl.from_analytic(xa0), T, dt, control_dt=cdt))()
xm = jax.vmap(lambda x: pl.to_analytic(x)[0])(trm.x)
err = np.linalg.norm(np.asarray(xm[:, :3] - tra.x[:, :3]), axis=1)
print(
    f"max |p_L(MJX) - p_L(2.14)| over {T} s = {err.max():.3e} m; load travelled "
    f"{np.linalg.norm(np.asarray(tra.x[-1, :3] - xa0[:3])):.2f} m"
)
fig, ax = plt.subplots(1, 2, figsize=(10, 3))
ax[0].plot(tra.t, tra.x[:, :3])
ax[0].plot(tra.t, xm[:, :3], "k:")
ax[0].set_title("p_L: (2.14) vs MJX (dotted)")
ax[1].semilogy(tra.t, err + 1e-16)
ax[1].set_title("|p_L error| [m]")
ax[0].set_xlabel("t [s]")
ax[1].set_xlabel("t [s]")

# %% [markdown]
# The same inputs on the **Gazebo** bodies (rod 0.01 kg, load with inertia) show the model error that the
# controllers designed on Table 3.1 face in the SITL runs (skipped in quick mode: one more MJX compile):

# %%
if not QUICK:
    plg = P.MJXSLSPlant(P.SLSBodyParams.gazebo(), actuation="wrench", dt=dt)
    # same total weight: scale the thrust to the Gazebo mass so both hover
    scale = plg.total_mass() / float(p.m_Q + p.m_L + p.m_C)
    ctrl_g = lambda t, y: ctrl(t, y) * jnp.array([scale, 1.0, 1.0, 1.0])
    trg = jax.jit(lambda: sim.simulate(plg.discrete, ctrl_g, plg.from_analytic(xa0), T, dt, control_dt=cdt))()
    xg = jax.vmap(lambda x: plg.to_analytic(x)[0])(trg.x)
    print(
        f"max |p_L(Gazebo bodies) - p_L(2.14)| = {np.max(np.linalg.norm(np.asarray(xg[:, :3] - tra.x[:, :3]), axis=1)):.3e} m, "
        f"max |alpha, beta| difference = {np.max(np.abs(np.asarray(xg[:, 3:5] - tra.x[:, 3:5]))):.3e} rad"
    )

# %% [markdown]
# ## 3. Lumped drag (2.3b), (2.3d) against RotorS per-rotor drag (2.26b)-(2.26c)
#
# At hover all rotors spin at Omega_h; the per-rotor drag then acts like a lumped D_eq = 4 Omega_h C_D on both
# horizontal axes (C_D = 0.000175 of Section 3.3.1), while the analytic model uses D = diag(0.49, 0.24, 0)
# kg/s, a drag moment A R^T v and rotational damping B = diag(0.9, 0.9, 0.01) N m s. The Iris rotors lie in
# the CoM plane, so per-rotor drag gives no roll/pitch moment and no roll/pitch damping. This mismatch is
# the cause the thesis gives for the small steady-state errors in Fig. 3.16. The per-rotor model is
# `jaxaero.models.rotors.rotor_wrench`, the same function the MJX plant applies (rolling moment
# `-sigma_i Omega_i C_R v_perp`: physical sign, derived in `jaxaero.models.rotors`).

# %%
out = sitl.lumped_vs_per_rotor_drag()
print(f"Omega_hover = {out['Omega_hover']:.1f} rad/s,  D_eq = {out['D_eq']:.4f} kg/s,  D_lumped = {out['D_lumped']}")
print(f"{'case':18s} {'lumped':>30s} {'per-rotor':>30s}")
for k, v in out.items():
    if isinstance(v, tuple):
        print(f"{k:18s} {np.array2string(v[0], precision=4):>30s} {np.array2string(v[1], precision=4):>30s}")

# %% [markdown]
# ## 4. SITL studies in MJX
#
# Scenario data live in `jaxaero.thesis.sitl.SCENARIOS`; `sitl.run_all()` runs them all (QSF_0/QSF_1
# studies vmapped in one program, QSF_2 in a second, the outer-loop QSF with the PX4-style attitude loop at
# 50/250 Hz in a third) and `sitl.markdown_table` gives the table of the MJX results page. Building the
# full-system QSF and compiling it with the MJX plant takes minutes on a CPU however short the horizon,
# so the runs have no small version: in quick mode this notebook plots the trajectories that
# `jaxaero reproduce sitl --out DIR` saved in the user cache (`jaxaero.thesis.results.path("sitl")`) if
# they are there, and otherwise skips the plots; outside quick mode it runs the studies itself.
#
# Choices (see `jaxaero.thesis.sitl`): set-point runs start at rest 1 m off in n1, n2 and 0.2 m below
# the set point (from 1 m below, the QSF asks 23.5 N of the 20 N the rotors give: `stab_qsf0_far`); the
# figure-8 starts on the reference with its velocity; drag C_D = 0.000175, C_R = 1e-6 on in every run.

# %%
from jaxaero import io
from jaxaero.thesis import results as reproduced

saved = reproduced.path("sitl") / "sitl_runs.npz"
R = None
if not QUICK:
    res = sitl.run_all(save=None, progress=lambda s: None)
    print(sitl.markdown_table(res))
    R = res["arrays"]
if R is None and saved.exists():
    R = io.load_npz(saved, "SITL trajectories")
    print("plotting", saved)
if R is None:
    print("quick mode: no saved SITL runs; compute them with:", *reproduced.command("sitl"))


# %%
def err(name):
    return R[f"{name}/xa"][:, :3] - R[f"{name}/yd"][:, :3]


if R is not None:
    lab = ["n1", "n2", "n3"]
    fig, ax = plt.subplots(2, 3, figsize=(14, 6))
    t = R["stab_qsf0/t"]
    ax[0, 0].plot(t, err("stab_qsf0"), label=lab)
    ax[0, 0].plot(t, err("stab_qsf0_lqr"), ":")
    ax[0, 0].set_title("Fig. 3.13: QSF_0 p_L - y_d [m] (dotted: augmented-LQR integral)")
    ax[0, 0].legend()
    ax[0, 1].plot(t, np.rad2deg(R["stab_qsf0/xa"][:, 3:8]))
    ax[0, 1].set_title("alpha, beta, eta [deg]")
    ax[0, 2].plot(t, R["stab_qsf0/u"][:, 0])
    ax[0, 2].axhline(20.0, color="k", ls=":")
    ax[0, 2].set_title("Fig. 3.14: u_bar [N] (max 20 N)")
    ax[1, 0].plot(t, R["stab_qsf0/u"][:, 1:])
    ax[1, 0].set_title("tau [N m]")
    ax[1, 1].plot(t, R["stab_qsf0_far/u"][:, 0])
    ax[1, 1].axhline(20.0, color="k", ls=":")
    ax[1, 1].set_title("stab_qsf0_far (1 m below): u_bar [N]")
    ax[1, 2].plot(t, R["stab_qsf0/Omega"])
    ax[1, 2].set_title("rotor speeds [rad/s]")
    for a in ax.ravel():
        a.set_xlabel("t [s]")
    fig.tight_layout()

# %%
if R is not None:
    fig, ax = plt.subplots(1, 3, figsize=(14, 3.5))
    for name, ls in (("wind_qsf0", "-"), ("wind_qsf0_lqr", "-."), ("wind_qsf1", "--")):
        e = err(name)
        for i in range(3):
            ax[i].plot(R[f"{name}/t"], e[:, i], ls, label=name)
    for i in range(3):
        ax[i].set_title(f"Fig. 3.15: 5 m/s wind along n2, p_L{i + 1} - y_d{i + 1} [m]")
        ax[i].set_xlabel("t [s]")
    ax[1].legend()
    fig.tight_layout()

# %%
if R is not None:
    fig, ax = plt.subplots(1, 4, figsize=(16, 3.5))
    t = R["fig8_qsf0/t"]
    ax[0].plot(R["fig8_qsf0/yd"][:, 0], R["fig8_qsf0/yd"][:, 1], "k:", label="y_d")
    ax[0].plot(R["fig8_qsf0/xa"][:, 0], R["fig8_qsf0/xa"][:, 1], label="QSF_0")
    ax[0].legend()
    ax[0].set_title("figure-8 (n1, n2) [m]")
    ax[1].plot(t, err("fig8_qsf0"))
    ax[1].set_title("Fig. 3.16: QSF_0 p_L - y_d [m]")
    ax[2].plot(t, R["fig8_qsf0/u"][:, 0])
    ax[2].axhline(20.0, color="k", ls=":")
    ax[2].set_title("Fig. 3.18: u_bar [N]")
    ax[3].plot(t, np.linalg.norm(err("fig8_qsf0"), axis=1), label="QSF_0 (drag comp.)")
    ax[3].plot(t, np.linalg.norm(err("fig8_qsf2"), axis=1), label="QSF_2 (no drag comp.)")
    ax[3].legend()
    ax[3].set_title("Fig. 3.19: |p_L - y_d| [m]")
    for a in ax[1:]:
        a.set_xlabel("t [s]")
    fig.tight_layout()

# %%
if R is not None:
    fig, ax = plt.subplots(1, 3, figsize=(14, 3.5))
    t = R["outer_stab_q1/t"]
    ax[0].plot(t, err("outer_stab_q1"))
    ax[0].plot(R["outer_stab/t"], err("outer_stab")[:, 2], "k:", label="q12 = 10: n3")
    ax[0].set_title("Fig. 4.1: outer QSF (q12 = 1) + PX4 loop, p_L - y_d [m]")
    ax[0].legend()
    ax[1].plot(t, np.rad2deg(R["outer_stab_q1/xa"][:, 3:8]))
    ax[1].set_title("alpha, beta, eta [deg]")
    ax[2].plot(t, R["outer_stab_q1/u"][:, 0])
    ax[2].plot(R["outer_stab/t"], R["outer_stab/u"][:, 0], "k:", lw=0.8)
    ax[2].set_title("Fig. 4.2: u_bar [N] (dotted: q12 = 10)")
    for a in ax:
        a.set_xlabel("t [s]")
    fig.tight_layout()
    # lumped drag (what QSF_0 compensates) against the per-rotor drag MJX applied, along the figure-8
    fig, ax = plt.subplots(1, 2, figsize=(10, 3))
    for i, a in enumerate(ax):
        a.plot(R["fig8_qsf0/t"], R["drag/F_rotor"][:, i], label="per-rotor (MJX)")
        a.plot(R["fig8_qsf0/t"], R["drag/F_lumped"][:, i], "--", label="lumped, Table 3.1")
        a.plot(R["fig8_qsf0/t"], R["drag/F_lumped_fit"][:, i], ":", label="lumped, rotor fit")
        a.set_title(f"drag force along n{i + 1} [N]")
        a.set_xlabel("t [s]")
    ax[0].legend()
    fig.tight_layout()

# %% [markdown]
# ## 5. The I&I hexarotor pushing on a plane (MJX contact)
#
# The hybrid force-motion controller of Section 5.4 (`jaxaero.control.iandi.plane_controller`) runs on the
# MJX hexarotor (Tarot 680, rigid end effector) against the plane (5.126) `x + y + 3z = 0`; its force sensor
# reads MuJoCo's constraint force on the robot. The measured contact multiplier `lambda = -f_c,1` (the force
# is `lambda n`) is compared with `lambda_d` (idealised wrench actuation, as Section 5.4 assumes). In quick
# mode the saved run is plotted (the controller compile takes about a minute on a CPU).

# %%
if not QUICK:
    trh, inf = sitl.hexarotor_push(lam_d=5.0, t_final=4.0, actuation="wrench")
    tp, lam, ep = np.asarray(trh.t), inf["lam"], inf["e"]
elif R is not None:
    tp, lam, ep = R["push_wrench/t"], R["push_wrench/lam"], R["push_wrench/e"]
else:
    tp = None
if tp is not None:
    last = tp >= tp[-1] - 1.0
    print(
        f"lambda_d = 5 N: measured lambda over the last 1 s = {lam[last].mean():.3f} N (std {lam[last].std():.3f}); "
        f"tangential error {np.abs(ep[last]).mean(axis=0)} m"
    )
    fig, ax = plt.subplots(1, 2, figsize=(10, 3))
    ax[0].plot(tp, lam)
    ax[0].axhline(5.0, color="k", ls=":")
    ax[0].set_title("lambda (MJX contact) [N]")
    ax[1].plot(tp, ep)
    ax[1].set_title("tangential error p_E2,3 [m]")
    for a in ax:
        a.set_xlabel("t [s]")
