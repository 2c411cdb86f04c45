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
# # Hexarotor free motion (Section 5.5, Fig. 5.10-5.11)
#
# The fully actuated tilted hexarotor (`jaxaero.models.hexarotor`, Tarot 680 of Table 5.1 with our
# documented rotor layout: alternating tilt alpha_i = +-30 deg) flies from `p_Q = 0, eta = 0` to the set
# point `p_Q = (1, 2, 3) m` (NED, so 3 m *down*), `eta = (0.1, 0.2, 0.3) rad` under the fully actuated
# SE(3) controller (5.85*)-(5.88) with the Table 5.2 gains (`jaxaero.control.se3`). The wrench goes through
# the 6x6 allocation with rotor-speed limits `[0, Omega_max]`, and the plant is driven by the rotor speeds.
#
# Deviations from the printed thesis (see the module docstrings): (5.85) has the feedforward/feedback signs
# flipped relative to the plant (5.83) and its own closed loop (5.89), we implement
# `T_sum = R^T (m g n3 - m a_d + K_p e_p + K_v e_v)`; the thrust moment of (2.22) uses the physical force
# `-R_P T_thrust`. Neither changes the set-point experiment below.

# %%
import os
import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np
import matplotlib.pyplot as plt

from jaxaero.models import hexarotor as hx
from jaxaero.thesis import hexarotor_free as hf

QUICK = os.environ.get("JAXAERO_QUICK", "0") == "1"
T_FINAL = 6.0 if QUICK else 15.0

# %% [markdown]
# ## The platform: allocation, hover, limits

# %%
sc = hf.fig_5_10(t_final=T_FINAL)
A6 = np.asarray(hx.allocation_matrix(sc.params))
print("rank A6 =", np.linalg.matrix_rank(A6), " cond =", round(float(np.linalg.cond(A6)), 2))
print(
    "hover rotor speed =",
    np.round(np.asarray(hx.hover_rotor_speeds(sc.params)), 1),
    "rad/s;",
    "Omega_max =",
    float(sc.params.Omega_max),
)

# %% [markdown]
# ## Closed loop, two saturation policies
#
# `prioritized` keeps the body-z thrust, then the moment, and shortens the x-y thrust until every rotor is
# feasible; `clip` clips each rotor's `Omega^2`. The initial set-point step asks for a 9 N m yaw moment and
# ~9 N of lateral thrust, more than the rotors can give, so both saturate for the first ~0.4 s.

# %%
runs = {}
for mode in ("prioritized", "clip"):
    s = hf.fig_5_10(t_final=T_FINAL, allocation=mode)
    tr = hf.run(s)
    runs[mode] = (s, tr, hf.metrics(s, tr))
keys = list(runs["prioritized"][2])
print(f"{'metric':>16s} " + " ".join(f"{m:>14s}" for m in runs))
for k in keys:
    print(f"{k:>16s} " + " ".join(f"{runs[m][2][k]:>14.6g}" for m in runs))

# %% [markdown]
# ## Fig. 5.10: configuration states

# %%
s, tr, _ = runs["prioritized"]
t, x = np.asarray(tr.t), np.asarray(tr.x)
fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
for i, lab in enumerate(["p1", "p2", "p3"]):
    ax[0].plot(t, x[:, i], label=lab)
    ax[0].axhline(float(s.p_d[i]), ls=":", c="k", lw=0.8)
for i, lab in enumerate(["phi", "theta", "psi"]):
    ax[1].plot(t, x[:, 3 + i], label=lab)
    ax[1].axhline(float(s.eta_d[i]), ls=":", c="k", lw=0.8)
ax[0].set_ylabel("p_Q [m] (NED)")
ax[1].set_ylabel("eta [rad]")
ax[1].set_xlabel("t [s]")
for a in ax:
    a.legend(loc="right")
    a.grid(alpha=0.3)
plt.tight_layout()

# %% [markdown]
# ## Fig. 5.11: control inputs (wrench) and rotor speeds

# %%
W = np.asarray(tr.aux["wrench"])
Wc = np.asarray(tr.aux["wrench_cmd"])
Om = np.asarray(tr.u)
fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
for i in range(3):
    ax[0].plot(t, W[:, i], label=f"T{i + 1}")
    ax[0].plot(t, Wc[:, i], ls="--", lw=0.8)
    ax[1].plot(t, W[:, 3 + i], label=f"tau{i + 1}")
    ax[1].plot(t, Wc[:, 3 + i], ls="--", lw=0.8)
for i in range(6):
    ax[2].plot(t, Om[:, i], label=f"rotor {i + 1}")
ax[2].axhline(float(s.params.Omega_max), c="k", ls=":")
ax[0].set_ylabel("T_sum [N]")
ax[1].set_ylabel("tau_sum [N m]")
ax[2].set_ylabel("Omega [rad/s]")
ax[1].set_ylim(-3, 3)
ax[2].set_xlabel("t [s] (dashed: commanded wrench, solid: realised)")
for a in ax:
    a.legend(loc="right", fontsize=7)
    a.grid(alpha=0.3)
plt.tight_layout()

# %% [markdown]
# ## Exponential convergence
#
# With no saturation the closed loop is (5.89)-(5.90): `m s^2 + k_v s + k_p = 0` gives
# `s = -0.8 +- 0.98 j` for the position and `J s^2 + K_w s + K_R = 0` gives `s = -1.2, -499` for the
# attitude, so `|e|` should decay like `exp(-0.8 t)`.

# %%
fig, ax = plt.subplots(figsize=(8, 4))
poles = np.roots([float(s.params.m), 4.0, 4.0])
for mode, (s_, tr_, m_) in runs.items():
    e = np.linalg.norm(np.concatenate([np.asarray(tr_.aux["e_p"]), np.asarray(tr_.aux["e_R"])], 1), axis=1)
    ax.semilogy(np.asarray(tr_.t), e, label=mode)
tt = np.asarray(tr.t)
ax.semilogy(tt, 5 * np.exp(poles.real.max() * tt), "k:", label=f"exp({poles.real.max():.2f} t)")
ax.set_xlabel("t [s]")
ax.set_ylabel("|[e_p, e_R]|")
ax.legend()
ax.grid(alpha=0.3)
print("position poles:", poles)

# %% [markdown]
# ## Aside: the end-effector contact model matters
#
# The same pushing wrench (rotor force `m lambda_d n` into the plane (5.126), `lambda_d = 5`) on the plane,
# with the thesis's end effector (offset fixed in N, no contact moment: (5.100), (5.105)) and with a rigid
# end effector 0.6 m ahead of the CoM (`ee_model="rigid"`, the moment `r_e x R^T f` acts on the body).

# %%
plane = hx.Plane.thesis_5_126()
n = plane.normal
for model in ("thesis", "rigid"):
    p = hx.HexarotorParams.tarot680(ee_model=model)
    x = hx.make_state(p=-np.asarray(p.r_e))  # p_E = 0, on the plane, level
    T = p.m * p.g * jnp.array([0.0, 0.0, 1.0]) - p.m * 5.0 * n
    xd, lam, c = hx.contact_dynamics(x, jnp.concatenate([T, jnp.zeros(3)]), p, plane)
    fs = hx.force_sensor(x, lam, p, plane)
    print(
        f"{model:>6s}: in contact {bool(c)}, lambda = {float(lam):.3f} m/s^2, |f| = {float(fs.f_normal):.2f} N, "
        f"omega_dot = {np.round(np.asarray(xd[9:12]), 2)} rad/s^2"
    )
