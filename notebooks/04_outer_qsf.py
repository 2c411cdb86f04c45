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
# # Chapter 4: the outer-loop QSF with a PX4-style attitude loop
#
# `qsf.outer_loop_qsf` runs the QSFA on the 10-state outer-loop model (Table 4.1): rank `D^0 = 1` at hover,
# `v = (y3'', y1^(4), y2^(4))`. The QSF (50 Hz) commands the force `F` of (4.14a), mapped through (4.13)
# to attitude and thrust set points for the PX4 cascade (250 Hz) that flies the full 16-state SLS.

# %%
import os
import numpy as np
import jax

jax.config.update("jax_enable_x64", True)
import matplotlib.pyplot as plt
from jaxaero.control import qsf
from jaxaero.models import sls
from jaxaero.thesis import ch4

QUICK = os.environ.get("JAXAERO_QUICK", "0") == "1"
ctrl = qsf.outer_loop_qsf(sls.SLSParams.table_4_1(), qsf.sls_outer_lqr_gain())
print(ctrl.structure)

# %%
scn = ch4.stabilization(t_final=2.0 if QUICK else 15.0)
traj = ch4.run(scn)
m = ch4.metrics(scn, traj)
print({k: (np.round(v, 4) if isinstance(v, np.ndarray) else v) for k, v in m.items()})
t = np.asarray(traj.t)
x = np.asarray(traj.x)
fig, ax = plt.subplots(1, 2, figsize=(11, 3.5))
for k in range(3):
    ax[0].plot(t, x[:, k], label=f"p_L{k + 1}")
ax[0].set_xlabel("t [s]")
ax[0].set_ylabel("load position [m]")
ax[0].legend()
ax[1].plot(t, np.degrees(x[:, 5:8]))
ax[1].set_xlabel("t [s]")
ax[1].set_ylabel("attitude [deg]")
plt.tight_layout()

# %% [markdown]
# ## The figure-8 (4.30) (skipped in quick mode: a second compiled program)

# %%
if not QUICK:
    scn8 = ch4.tracking()
    tr8 = ch4.run(scn8)
    m8 = ch4.metrics(scn8, tr8)
    print({k: (np.round(v, 4) if isinstance(v, np.ndarray) else v) for k, v in m8.items()})
    t8 = np.asarray(tr8.t)
    e8 = np.asarray(tr8.x[:, 0:3]) - np.asarray(jax.vmap(scn8.reference)(tr8.t))
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.5))
    ax[0].plot(t8, e8)
    ax[0].set_xlabel("t [s]")
    ax[0].set_ylabel("p_L - y_d [m]")
    ax[0].legend(["1", "2", "3"])
    ax[1].plot(np.asarray(tr8.x[:, 0]), np.asarray(tr8.x[:, 1]))
    ax[1].set_xlabel("p_L1 [m]")
    ax[1].set_ylabel("p_L2 [m]")
    plt.tight_layout()

# %% [markdown]
# The simulated analogue of Fig. 4.6: the load's speed `|v_L|` against the speed the reference (4.30)
# asks for (0.41-0.86 m/s); the saturated cascade swings the load well above it.

# %%
if not QUICK:
    speed = np.linalg.norm(np.asarray(tr8.x[:, 8:11]), axis=1)
    speed_d = np.linalg.norm(np.asarray(jax.vmap(jax.jacfwd(scn8.reference))(tr8.t)), axis=1)
    print(
        f"|v_L|: mean {speed.mean():.2f} m/s, max {speed.max():.2f} m/s; reference {speed_d.min():.2f}-{speed_d.max():.2f} m/s"
    )
    plt.figure(figsize=(6, 3.5))
    plt.plot(t8, speed, label="|v_L| (simulated)")
    plt.plot(t8, speed_d, "--", label="|y_d'| (4.30)")
    plt.xlabel("t [s]")
    plt.ylabel("speed [m/s]")
    plt.legend()
    plt.tight_layout()
