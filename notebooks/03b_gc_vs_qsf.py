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
# # The baselines QSF is compared with (Section 3.2, Chapter 4, Chapter 6)
#
# 1. The three-loop geometric controller (GC) of Sreenath, Lee and Kumar (CDC 2013, reference [3]) for
#    the slung load, written in the thesis's NED frame (`jaxaero.control.geometric`), run on the full
#    16-state SLS of `jaxaero.models.sls` with Table 3.1 parameters. The rod mass (0.05 kg) and the rotor
#    drag (D, A, B) are in the plant and not in the GC (as in the thesis's comparison).
# 2. Lee-Leok-McClamroch SE(3) control of the Chapter 6 quadrotor.
# 3. The PX4-style attitude/rate cascade with the K_P mixer (2.29), PX4 desaturation and the 3DR Iris
#    rotor chain (2.28)-(2.31) (`jaxaero.control.px4`).
#
# Conversion from the paper's z-up frame: `N = diag(1, -1, -1)` maps z-up world / FLU body coordinates
# to NED / FRD; every formula of [3] keeps its form with `e3 -> -n3`, `R e3 -> -R n3`, `psi -> -psi`
# (details in the module docstring). The flatness feedforward (q_d and two derivatives, R_d, Omega_d,
# dOmega_d) is computed by `jax.experimental.jet` through the flatness map from `y_d(t)`.
#
# GC gains: the thesis tuned its GC "by trial and error to match the QSF transient" and prints no gains.
# Here the match is made by gradient descent through the rollout (`ch3_gc.tune_gc`) against the QSF's
# LTI error response; `ch3_gc.GC_TUNED` holds the result. A hand design with wide time-scale separation
# (`ch3_gc.GC_BANDWIDTH`) is shown alongside, because the thesis's conclusion depends on the tuning.
#
# `JAXAERO_QUICK=1` (the test suite) shortens every horizon and skips the QSF rows (whose QSFA build is
# slow on a small CPU; `03_sls_qsf` shows them): its numbers are a smoke test only.

# %%
import os
import numpy as np
import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import matplotlib.pyplot as plt

from jaxaero import sim, trajectories as tr
from jaxaero.control import geometric as G, px4
from jaxaero.models import quadrotor as quad
from jaxaero.thesis import ch3_gc as S

QUICK = os.environ.get("JAXAERO_QUICK", "0") == "1"
T_STAB = 3.0 if QUICK else 20.0
T_TRACK = 3.0 if QUICK else 40.0
p = S.sls_params()
print("plant: Table 3.1, m_C =", p.m_C, "kg, D =", p.D, "; quick =", QUICK)

# %% [markdown]
# ## GC gains (reported)
#
# `gc_gains(bw)` turns loop bandwidths/damping into the gains of [3] (linearised per-loop designs:
# load position `(m_Q + m_L) e'' = -k_x e - k_v e'`, cable `m_Q L e_q'' = -k_q e_q - k_w e_q'`, attitude
# `J e_R'' = -k_R e_R - k_W e_R'`).

# %%
names = ["w_x", "zeta_x", "w_z", "zeta_z", "w_q", "zeta_q", "w_R", "zeta_R"]
for label, bw in [("GC (fitted to QSF)", S.GC_TUNED), ("GC_sep (hand design)", S.GC_BANDWIDTH)]:
    g = S.gc_gains(bw, p)
    print(label, dict(zip(names, np.round(bw, 3))))
    for k in ("k_x", "k_v", "k_q", "k_w", "k_R", "k_W"):
        print(f"   {k} = {np.round(np.asarray(getattr(g, k)), 4)}")

# %% [markdown]
# ## GC vs QSF on the Section 3.2 studies (same plant, same references)
#
# `ch3_gc.gc_vs_qsf` rolls out every study with the GC (fitted), GC_sep (hand design) and, outside quick
# mode, QSF_0 / QSF_0_th / QSF_1 / QSF_2 (`jaxaero.thesis.ch3.section_3_2_runs`): Table 3.1 plant,
# same initial states, references and disturbance, RK4 at 2 ms and every controller at 4 ms (zero-order
# hold). Quick mode: GC rows only, 3 s horizons (a smoke test; the QSF figures are in `03_sls_qsf`).

# %%
rows = S.gc_vs_qsf(
    t_stab=T_STAB,
    t_track=T_TRACK,
    qsf_variants=() if QUICK else None,
    gc_labels=(("GC", None), ("GC_sep", S.GC_BANDWIDTH)),
)
from IPython.display import Markdown, display

display(Markdown(S.markdown_tables(rows)))


# %% [markdown]
# ## Stabilisation from two initial conditions (Fig. 3.1, 3.3)
#
# The QSF's error dynamics are LTI, so its closed-loop `p_L(t)` from rest is the response of the
# Section 3.2.1 LQR-closed Brunovsky chains (`ch3_gc.qsf_target_response`, dotted), whatever the initial
# condition. The GC's transient depends on it.


# %%
def traj_of(name, label):
    return next(r["traj"] for r in rows if r["study"] == name and r["variant"] == label)


labels = [l for l in dict.fromkeys(r["variant"] for r in rows)]
fig, axes = plt.subplots(2, 4, figsize=(15, 6), sharex=True)
for row, name in enumerate(["stab_222", "stab_m05"]):
    st = S.STUDIES[name]
    for lab in labels:
        tj = traj_of(name, lab)
        t = np.asarray(tj.t)
        x = np.asarray(tj.x)
        for i in range(3):
            axes[row, i].plot(t, x[:, i], label=lab)
        axes[row, 3].plot(t, x[:, 7], label=lab)
    yq = S.qsf_target_response(st.p_L0, t)
    for i in range(3):
        axes[row, i].plot(t, yq[:, i], "k:", label="QSF (LTI)")
        axes[row, i].set_ylabel(f"p_L{i + 1} [m] ({name})")
    axes[row, 3].set_ylabel("psi [rad]")
axes[0, 0].legend()
[a.set_xlabel("t [s]") for a in axes[1]]
plt.tight_layout()
plt.show()

# %% [markdown]
# The GC does not reach the setpoint exactly without disturbance: the unmodelled rod weight
# (0.05 kg * 9.81 = 0.49 N) leaves a vertical offset `0.49 / k_x3` (the GC of [3] has no integral
# action). The thesis reports a 0.8 m peak deviation of `p_L3` from `[-0.5, 1.5, 0]`; with either gain
# set here the vertical deviation stays below 0.1 m (the Chapter 3 results page has the investigation).

# %% [markdown]
# ## Constant disturbance and the figure-8 (Fig. 3.4, 3.6, 3.9)

# %%
fig, axes = plt.subplots(1, 3, figsize=(15, 4))
for ax, name in zip(axes, ["stab_222_dist", "fig8", "fig8_dist"]):
    st = S.STUDIES[name]
    for lab in labels:
        tj = traj_of(name, lab)
        yd = np.asarray(jax.vmap(st.reference)(tj.t))
        e = np.linalg.norm(np.asarray(tj.x[:, 0:3]) - yd[:, 0:3], axis=1)
        ax.semilogy(np.asarray(tj.t), e + 1e-6, label=lab)
    ax.set_title(name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|p_L - y_d| [m]")
    ax.legend()
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Lee SE(3) control of the Chapter 6 quadrotor
#
# Hover from `p(0) = [1, 1, 0]` on the discretisation (6.24), and a yawing figure-8 with the flatness
# feedforward (R_d, Omega_d, dOmega_d by `jet`).

# %%
P = quad.QuadParams.section_6_3_1()
m = G.QuadSE3Model.from_quad(P)
gains = G.SE3Gains.from_bandwidths(m)
plant = sim.DiscretePlant(lambda t, x, u, dt: quad.step(x, u, P, dt))
s0 = jnp.zeros(12).at[0:3].set(jnp.array([1.0, 1.0, 0.0]))
T = 2.0 if QUICK else 10.0
tj = jax.jit(lambda: sim.simulate(plant, G.se3_controller(m, gains, tr.setpoint([0.0, 0, 0, 0])), s0, T, 1e-3))()


def fig8q(t):
    w = jnp.pi / 8
    return jnp.stack([1.5 * jnp.sin(w * t), 0.75 * jnp.sin(2 * w * t), 0.5 * jnp.sin(w * t) - 1.0, 0.05 * t])


tj8 = jax.jit(lambda: sim.simulate(plant, G.se3_controller(m, gains, fig8q), jnp.zeros(12), 2 * T, 1e-3))()
e8 = np.asarray(tj8.x[:, 0:3]) - np.asarray(jax.vmap(fig8q)(tj8.t))[:, 0:3]
print(
    "SE(3) hover: final |p| =",
    float(np.linalg.norm(tj.x_final[0:3])),
    "m; figure-8 RMS error over the last half =",
    float(np.sqrt(np.mean(np.sum(e8[len(e8) // 2 :] ** 2, 1)))),
    "m",
)
fig, ax = plt.subplots(1, 2, figsize=(12, 3.5))
ax[0].plot(np.asarray(tj.t), np.asarray(tj.x[:, 0:3]))
ax[0].set_title("SE(3) hover from [1, 1, 0]")
ax[1].plot(np.asarray(tj8.t), e8)
ax[1].set_title("SE(3) figure-8 tracking error [m]")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## PX4 cascade + mixer: unsaturated and saturated
#
# With nothing saturated the chain reproduces the requested wrench (2.31) (to the rounding of the
# printed 4-digit K_P). A command beyond the rotors' range is desaturated the PX4 way (airmode
# disabled): thrust is only reduced, roll/pitch are kept, yaw is cut first.

# %%
chain = px4.QuadRotorChain()
print("S (2.31) =", np.round(np.asarray(chain.scaling()), 4))
for c in [jnp.array([0.5, 0.1, -0.05, 0.02]), jnp.array([0.9, 0.5, 0.0, 0.3]), jnp.array([0.1, 0.5, 0.0, 0.0])]:
    w2, ca, sat, sp_, sn_ = px4.allocate(c, chain)
    print(
        "request",
        np.asarray(c),
        "-> produced",
        np.round(np.asarray(ca), 4),
        "saturated",
        bool(sat),
        "Omega~^2",
        np.round(np.asarray(w2), 3),
    )
sp = px4.euler_setpoint(jnp.array([0.2, -0.15, 0.6]), P.m * P.g / chain.scaling()[0])
ctrl = px4.px4_attitude_controller(lambda t, y: sp, dt=4e-3)
tjp = jax.jit(lambda: sim.simulate(plant, ctrl, jnp.zeros(12), T, 1e-3, control_dt=4e-3))()
fig, ax = plt.subplots(1, 2, figsize=(12, 3.5))
ax[0].plot(np.asarray(tjp.t), np.degrees(np.asarray(tjp.x[:, 3:6])))
ax[0].set_title("PX4 cascade: attitude step [deg]")
ax[1].plot(np.asarray(tjp.t), np.asarray(tjp.aux["w2"]))
ax[1].set_title("Omega~^2 (clipped to [0, 1])")
plt.tight_layout()
plt.show()
print("saturated during", float(np.mean(np.asarray(tjp.aux["saturated"])) * T), "s of", T, "s")
