"""Generate notebooks/03_sls_qsf.ipynb and 04_outer_qsf.ipynb (committed without outputs).

Run: python notebooks/_make_03.py
"""

import pathlib

import nbformat as nbf

HERE = pathlib.Path(__file__).resolve().parent
md, code = nbf.v4.new_markdown_cell, nbf.v4.new_code_cell

nb3 = [
    md("""# Chapter 3: quasi-static feedback of the slung-load system, found by the QSFA

The controller is not transcribed: `qsf.full_system_qsf` hands the vector fields of the 16-state SLS
(`jaxaero.models.sls`, Table 3.1: rotor drag, rod mass) to the generic QSFA (`jaxaero.control.qsfa`),
which finds the structure and evaluates the feedback by Taylor-mode automatic differentiation.
`JAXAERO_QUICK=1` (the test suite) shortens the horizons to 3 s, leaves out QSF_2 and the LTI check
(so that one program is compiled); every number and figure below is computed here, nothing is loaded."""),
    code("""import os
import numpy as np
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import matplotlib.pyplot as plt
from IPython.display import Markdown, display
from jaxaero import trajectories as tr
from jaxaero.control import qsf
from jaxaero.models import sls
from jaxaero.thesis import ch3
QUICK = os.environ.get("JAXAERO_QUICK", "0") == "1"
p = sls.SLSParams.table_3_1()
ctrl = qsf.full_system_qsf(p, qsf.sls_full_lqr_gain())
print(ctrl.structure)"""),
    md("""## Exactness: the closed loop is the LTI system of (3.48)

The continuous-time closed loop (QSF evaluated in every RK4 stage, 1 ms) on the exact model against
`expm((A_c - B_c K) t) z~(0)`, from `p_L(0) = [2, 2, 2]` (skipped in quick mode; `tests/control/test_qsf.py`
checks it over 1 s)."""),
    code("""if not QUICK:
    T = 10.0
    scn = ch3.stabilization((2.0, 2.0, 2.0), t_final=T)
    ts, z, z_lti, err = ch3.lti_check(ctrl, scn, t_final=T, dt=1e-3, n_save=100)
    print(f"max |z~ - z~_LTI| over {T} s: {err:.2e}")
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.5))
    for k, lab in [(0, "p_L1"), (6, "p_L2"), (12, "p_L3"), (14, "psi")]:
        ax[0].plot(ts, z[:, k], label=lab); ax[0].plot(ts, z_lti[:, k], "k:", lw=1)
    ax[0].set_xlabel("t [s]"); ax[0].set_ylabel("output error"); ax[0].legend()
    ax[1].semilogy(ts, np.abs(z - z_lti).max(1) + 1e-18); ax[1].set_xlabel("t [s]"); ax[1].set_ylabel("|z~ - LTI|")
    plt.tight_layout(); plt.show()"""),
    md("""## The Section 3.2 studies (Fig. 3.1-3.11)

All five studies (stabilisation from `[2, 2, 2]` and `[-0.5, 1.5, 0]`, from `[2, 2, 2]` with
`f_e = [5, 5, 10] N`, `tau_e = [1, 0, 0] N m`, and the figure-8 (3.52) without and with that disturbance)
for QSF_0 (`K, K_sigma` from the augmented LQR), QSF_0_th (the thesis's `K_sigma` on the Section 3.2
`K`), QSF_1 and QSF_2, one `vmap` per design model. QSF every 10 ms (zero-order hold), RK4 at 2 ms."""),
    code("""T_S, T_T = (3.0, 3.0) if QUICK else (20.0, 40.0)
variants = ("QSF_0", "QSF_0_th", "QSF_1") if QUICK else ch3.TABLE_VARIANTS
runs = ch3.section_3_2_runs(control_dt=0.01, dt=2e-3, t_stab=T_S, t_track=T_T, variants=variants)
rows = [dict(ch3.metrics(r["study"], r["traj"]), study=r["study"].name, variant=r["variant"]) for r in runs]
for name in dict.fromkeys(r["study"] for r in rows):
    display(Markdown(f"**{name}**\\n\\n" + ch3.markdown_table(rows, name)))"""),
    code("""def plot_study(name, what="error", logy=False):
    sel = [r for r in runs if r["study"].name == name]
    fig, ax = plt.subplots(1, 5, figsize=(18, 3.2))
    labels = ["p_L1 [m]", "p_L2 [m]", "p_L3 [m]", "psi [rad]"]
    for r in sel:
        t = np.asarray(r["traj"].t)
        e = np.asarray(ch3.output_error(r["study"], r["traj"])) if what == "error" else \\
            np.asarray(jnp.concatenate([r["traj"].x[:, 0:3], r["traj"].x[:, 7:8]], 1))
        for k in range(4):
            (ax[k].semilogy(t, np.abs(e[:, k]) + 1e-9, label=r["variant"]) if logy else
             ax[k].plot(t, e[:, k], label=r["variant"]))
            ax[k].set_title(("|error| " if logy else ("error " if what == "error" else "")) + labels[k])
        ax[4].plot(t, np.asarray(r["traj"].u)[:, 0], label=r["variant"]); ax[4].set_title("thrust ubar [N]")
    for a in ax:
        a.set_xlabel("t [s]")
    ax[0].legend(); fig.suptitle(name); plt.tight_layout(); plt.show()

plot_study("stabilization from [2.0, 2.0, 2.0]", "state")       # Fig. 3.1-3.2
plot_study("stabilization from [-0.5, 1.5, 0.0]", "state")      # Fig. 3.3
plot_study("stabilization with constant disturbance", "state")  # Fig. 3.4-3.5
plot_study("figure-8 tracking", "error", logy=True)             # Fig. 3.6-3.8
plot_study("figure-8 tracking with disturbance", "error")       # Fig. 3.9-3.11"""),
    md("""## Why the disturbance transient is so large (and why QSF_0 diverges on the figure-8)

The QSF linearises the *undisturbed* model. The constant disturbance, above all the 1 N m roll torque on
`J_1 = 0.03 kg m^2`, enters the 6-chains of `p_L1, p_L2` as an (approximately constant) offset `d` of
`y^(6)`. Without integral action the steady offset is `d / K_1` (`K_1 = sqrt(100 / 0.1) = 31.6`); QSF_1's
measured offset therefore gives `d`, and the LTI response of QSF_0's augmented loop to a step `d` predicts
its transient. In the full run the offsets are about 60 m and 100-120 m, so `d ~ 2000` and `~3300-3900 m/s^6`:
the LTI loop needs some 20-35 m, 13-22 m/s and 15-25 m/s^2 of excursion to reject it. The nonlinear SLS
gets there with pitch beyond 60 deg; on the figure-8 the thrust then crosses zero (singularity (3.51c))
and the attitude runs away."""),
    code("""import scipy.linalg as sl, scipy.signal as ss
A = np.zeros((7, 7)); A[:5, 1:6] = np.eye(5); A[6, 0] = 1.0
B = np.zeros((7, 1)); B[5] = 1.0
K0, ks0 = qsf.sls_full_lqr_integral_gain()
Ka = np.hstack([K0[0, :6], ks0[:1]])[None]
t = np.linspace(0, 20, 2001)
_, _, xs = ss.lsim((A - B @ Ka, B, np.eye(7), np.zeros((7, 1))), np.ones_like(t), t)
K1 = qsf.sls_full_lqr_gain()[0, 0]
r1 = {r["variant"]: r for r in rows if r["study"] == "stabilization with constant disturbance"}
d = K1 * r1["QSF_1"]["steady"][:2]   # equivalent y^(6) disturbance from QSF_1's offset (short in quick mode)
print("K_1 =", round(float(K1), 2), "; equivalent y^(6) disturbance d (x, y) ~", np.round(d, 0), "m/s^6")
print("LTI response of QSF_0 per unit d: peak", round(float(np.abs(xs[:, 0]).max()), 4), "m at",
      t[np.abs(xs[:, 0]).argmax()], "s, peak velocity", round(float(np.abs(xs[:, 1]).max()), 4),
      ", peak acceleration", round(float(np.abs(xs[:, 2]).max()), 4))
print("=> predicted peak error (x, y):", np.round(np.abs(xs[:, 0]).max() * d, 1), "m")"""),
]

nb4 = [
    md("""# Chapter 4: the outer-loop QSF with a PX4-style attitude loop

`qsf.outer_loop_qsf` runs the QSFA on the 10-state outer-loop model (Table 4.1): rank `D^0 = 1` at hover,
`v = (y3'', y1^(4), y2^(4))`. The QSF (50 Hz) commands the force `F` of (4.14a), mapped through (4.13)
to attitude and thrust set points for the PX4 cascade (250 Hz) that flies the full 16-state SLS."""),
    code("""import os
import numpy as np
import jax
jax.config.update("jax_enable_x64", True)
import matplotlib.pyplot as plt
from jaxaero.control import qsf
from jaxaero.models import sls
from jaxaero.thesis import ch4
QUICK = os.environ.get("JAXAERO_QUICK", "0") == "1"
ctrl = qsf.outer_loop_qsf(sls.SLSParams.table_4_1(), qsf.sls_outer_lqr_gain())
print(ctrl.structure)"""),
    code("""scn = ch4.stabilization(t_final=2.0 if QUICK else 15.0)
traj = ch4.run(scn)
m = ch4.metrics(scn, traj)
print({k: (np.round(v, 4) if isinstance(v, np.ndarray) else v) for k, v in m.items()})
t = np.asarray(traj.t); x = np.asarray(traj.x)
fig, ax = plt.subplots(1, 2, figsize=(11, 3.5))
for k in range(3):
    ax[0].plot(t, x[:, k], label=f"p_L{k + 1}")
ax[0].set_xlabel("t [s]"); ax[0].set_ylabel("load position [m]"); ax[0].legend()
ax[1].plot(t, np.degrees(x[:, 5:8])); ax[1].set_xlabel("t [s]"); ax[1].set_ylabel("attitude [deg]")
plt.tight_layout()"""),
    md("""## The figure-8 (4.30) (skipped in quick mode: a second compiled program)"""),
    code("""if not QUICK:
    scn8 = ch4.tracking(t_final=3.0 if QUICK else None)
    tr8 = ch4.run(scn8)
    m8 = ch4.metrics(scn8, tr8)
    print({k: (np.round(v, 4) if isinstance(v, np.ndarray) else v) for k, v in m8.items()})
    t8 = np.asarray(tr8.t)
    e8 = np.asarray(tr8.x[:, 0:3]) - np.asarray(jax.vmap(scn8.reference)(tr8.t))
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.5))
    ax[0].plot(t8, e8); ax[0].set_xlabel("t [s]"); ax[0].set_ylabel("p_L - y_d [m]"); ax[0].legend(["1", "2", "3"])
    ax[1].plot(np.asarray(tr8.x[:, 0]), np.asarray(tr8.x[:, 1])); ax[1].set_xlabel("p_L1 [m]"); ax[1].set_ylabel("p_L2 [m]")
    plt.tight_layout()"""),
]

for name, cells in [("03_sls_qsf.ipynb", nb3), ("04_outer_qsf.ipynb", nb4)]:
    nb = nbf.v4.new_notebook()
    nb.cells = cells
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbf.write(nb, HERE / name)
    print("wrote", HERE / name)
