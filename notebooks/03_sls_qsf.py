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
# # Chapter 3: quasi-static feedback of the slung-load system, found by the QSFA
#
# The controller is not transcribed: `qsf.full_system_qsf` hands the vector fields of the 16-state SLS
# (`jaxaero.models.sls`, Table 3.1: rotor drag, rod mass) to the generic QSFA (`jaxaero.control.qsfa`),
# which finds the structure and evaluates the feedback by Taylor-mode automatic differentiation.
# `JAXAERO_QUICK=1` (the test suite) shortens the horizons to 3 s, leaves out QSF_2 and the LTI check
# (so that one program is compiled); every number and figure below is computed here, nothing is loaded.

# %%
import os
import numpy as np
import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import matplotlib.pyplot as plt
from IPython.display import Markdown, display
from jaxaero.control import qsf
from jaxaero.models import sls
from jaxaero.thesis import ch3

QUICK = os.environ.get("JAXAERO_QUICK", "0") == "1"
p = sls.SLSParams.table_3_1()
ctrl = qsf.full_system_qsf(p, qsf.sls_full_lqr_gain())
print(ctrl.structure)

# %% [markdown]
# ## Exactness: the closed loop is the LTI system of (3.48)
#
# The continuous-time closed loop (QSF evaluated in every RK4 stage, 1 ms) on the exact model against
# `expm((A_c - B_c K) t) z~(0)`, from `p_L(0) = [2, 2, 2]` (skipped in quick mode; `tests/control/test_qsf.py`
# checks it over 1 s).

# %%
if not QUICK:
    T = 10.0
    scn = ch3.stabilization((2.0, 2.0, 2.0), t_final=T)
    ts, z, z_lti, err = ch3.lti_check(ctrl, scn, t_final=T, dt=1e-3, n_save=100)
    print(f"max |z~ - z~_LTI| over {T} s: {err:.2e}")
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.5))
    for k, lab in [(0, "p_L1"), (6, "p_L2"), (12, "p_L3"), (14, "psi")]:
        ax[0].plot(ts, z[:, k], label=lab)
        ax[0].plot(ts, z_lti[:, k], "k:", lw=1)
    ax[0].set_xlabel("t [s]")
    ax[0].set_ylabel("output error")
    ax[0].legend()
    ax[1].semilogy(ts, np.abs(z - z_lti).max(1) + 1e-18)
    ax[1].set_xlabel("t [s]")
    ax[1].set_ylabel("|z~ - LTI|")
    plt.tight_layout()
    plt.show()

# %% [markdown]
# ## The Section 3.2 studies (Fig. 3.1-3.11)
#
# All five studies (stabilisation from `[2, 2, 2]` and `[-0.5, 1.5, 0]`, from `[2, 2, 2]` with
# `f_e = [5, 5, 10] N`, `tau_e = [1, 0, 0] N m`, and the figure-8 (3.52) without and with that disturbance)
# for QSF_0 (`K, K_sigma` from the augmented LQR), QSF_0_th (the thesis's `K_sigma` on the Section 3.2
# `K`), QSF_1 and QSF_2, one `vmap` per design model. QSF every 10 ms (zero-order hold), RK4 at 2 ms.

# %%
T_S, T_T = (3.0, 3.0) if QUICK else (20.0, 40.0)
variants = ("QSF_0", "QSF_0_th", "QSF_1") if QUICK else ch3.TABLE_VARIANTS
runs = ch3.section_3_2_runs(control_dt=0.01, dt=2e-3, t_stab=T_S, t_track=T_T, variants=variants)
rows = [dict(ch3.metrics(r["study"], r["traj"]), study=r["study"].name, variant=r["variant"]) for r in runs]
for name in dict.fromkeys(r["study"] for r in rows):
    display(Markdown(f"**{name}**\n\n" + ch3.markdown_table(rows, name)))


# %%
def plot_study(name, what="error", logy=False):
    sel = [r for r in runs if r["study"].name == name]
    fig, ax = plt.subplots(1, 5, figsize=(18, 3.2))
    labels = ["p_L1 [m]", "p_L2 [m]", "p_L3 [m]", "psi [rad]"]
    for r in sel:
        t = np.asarray(r["traj"].t)
        e = (
            np.asarray(ch3.output_error(r["study"], r["traj"]))
            if what == "error"
            else np.asarray(jnp.concatenate([r["traj"].x[:, 0:3], r["traj"].x[:, 7:8]], 1))
        )
        for k in range(4):
            (
                ax[k].semilogy(t, np.abs(e[:, k]) + 1e-9, label=r["variant"])
                if logy
                else ax[k].plot(t, e[:, k], label=r["variant"])
            )
            ax[k].set_title(("|error| " if logy else ("error " if what == "error" else "")) + labels[k])
        ax[4].plot(t, np.asarray(r["traj"].u)[:, 0], label=r["variant"])
        ax[4].set_title("thrust ubar [N]")
    for a in ax:
        a.set_xlabel("t [s]")
    ax[0].legend()
    fig.suptitle(name)
    plt.tight_layout()
    plt.show()


plot_study("stabilization from [2.0, 2.0, 2.0]", "state")  # Fig. 3.1-3.2
plot_study("stabilization from [-0.5, 1.5, 0.0]", "state")  # Fig. 3.3
plot_study("stabilization with constant disturbance", "state")  # Fig. 3.4-3.5
plot_study("figure-8 tracking", "error", logy=True)  # Fig. 3.6-3.8
plot_study("figure-8 tracking with disturbance", "error")  # Fig. 3.9-3.11

# %% [markdown]
# ## Why the disturbance transient is so large (and why QSF_0 diverges on the figure-8)
#
# The QSF linearises the *undisturbed* model. The constant disturbance, above all the 1 N m roll torque on
# `J_1 = 0.03 kg m^2`, enters the 6-chains of `p_L1, p_L2` as an (approximately constant) offset `d` of
# `y^(6)`. Without integral action the steady offset is `d / K_1` (`K_1 = sqrt(100 / 0.1) = 31.6`); QSF_1's
# measured offset therefore gives `d`, and the LTI response of QSF_0's augmented loop to a step `d` predicts
# its transient. In the full run the offsets are about 60 m and 100-120 m, so `d ~ 2000` and `~3300-3900 m/s^6`:
# the LTI loop needs some 20-35 m, 13-22 m/s and 15-25 m/s^2 of excursion to reject it. The nonlinear SLS
# gets there with pitch beyond 60 deg; on the figure-8 the thrust then crosses zero (singularity (3.51c))
# and the attitude runs away.

# %%
import scipy.signal as ss

A = np.zeros((7, 7))
A[:5, 1:6] = np.eye(5)
A[6, 0] = 1.0
B = np.zeros((7, 1))
B[5] = 1.0
K0, ks0 = qsf.sls_full_lqr_integral_gain()
Ka = np.hstack([K0[0, :6], ks0[:1]])[None]
t = np.linspace(0, 20, 2001)
_, _, xs = ss.lsim((A - B @ Ka, B, np.eye(7), np.zeros((7, 1))), np.ones_like(t), t)
K1 = qsf.sls_full_lqr_gain()[0, 0]
r1 = {r["variant"]: r for r in rows if r["study"] == "stabilization with constant disturbance"}
d = K1 * r1["QSF_1"]["steady"][:2]  # equivalent y^(6) disturbance from QSF_1's offset (short in quick mode)
print("K_1 =", round(float(K1), 2), "; equivalent y^(6) disturbance d (x, y) ~", np.round(d, 0), "m/s^6")
print(
    "LTI response of QSF_0 per unit d: peak",
    round(float(np.abs(xs[:, 0]).max()), 4),
    "m at",
    t[np.abs(xs[:, 0]).argmax()],
    "s, peak velocity",
    round(float(np.abs(xs[:, 1]).max()), 4),
    ", peak acceleration",
    round(float(np.abs(xs[:, 2]).max()), 4),
)
print("=> predicted peak error (x, y):", np.round(np.abs(xs[:, 0]).max() * d, 1), "m")
