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
#     name: python3
# ---

# %% [markdown]
# # Immersion-and-invariance adaptive hybrid force-motion control (Chapter 5)
#
# An aerial manipulator pushes on a surface whose orientation it does not know and learns it while
# controlling force and motion. Everything here comes from `jaxaero.control.iandi` (laws),
# `jaxaero.models.manipulators` (the Chapter 5 example robots), `jaxaero.models.hexarotor` and
# `jaxaero.control.se3` (the platform and its attitude loop) and the scenarios in `jaxaero.thesis.ch5`.
#
# Forms used where the printed derivations slip (details in the module docstrings, each verified below
# and in `tests/control/test_iandi.py`):
#
# * (5.45b) `x2` -> `q2`.
# * (5.53) needs the unknown slope `A`; we use the estimate (certainty equivalence). The conclusion does
#   not change: `A_hat_dot` is proportional to `e2_dot`, so the estimate freezes with a steady-state error.
# * (5.61) needs the factor `f_d`: `A_hat_dot = gamma (-kp e2_dot^2 + r^2 + f_d (f_d - f1))`, which makes
#   (5.62) `z_dot = -gamma A (r^2 + f_d^2) z / (1 + A^2)` hold.
# * (5.75) `tau = J^T (Lambda F_n + eta)` gives `X_ddot = F_n + Lambda^-1 f`, not the form (5.37); we close an
#   inner loop on the measured tip force so that `X_ddot = F_n + f` (the thesis-literal law diverges, below).
# * (5.118) needs the unknown `A1`; the measurable form `A_hat_dot = gamma (v - q_d_ddot + theta (lambda_d - lambda) / m)`
#   with `theta = A_hat + beta` gives exactly `z_dot = -gamma (lambda / m) z` (-> (5.119) as lambda -> lambda_d).
#   We write it with the *realised* force after rotor saturation, so the z dynamics stay exact when the
#   rotors saturate.
# * 1-DoF (normal force) sensor, our design: estimate the unit normal's components `phi = A / |n|`; then
#   `z_dot = -gamma (f_n / m) z` exactly.
# * lambda is in newtons as in the thesis ("lambda_d = 5 N"), the contact force is `n lambda`, so the
#   equations of Section 5.4 carry `lambda / m_Q`.
#
# `JAXAERO_QUICK=1` (the test suite) shortens horizons and the batch: its numbers are a smoke test only.

# %%
import os
import time
import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np
import matplotlib.pyplot as plt

from jaxaero import sim
from jaxaero.control import iandi
from jaxaero.thesis import ch5

QUICK = os.environ.get("JAXAERO_QUICK", "0") == "1"
S = 0.3 if QUICK else 1.0  # horizon scale
N_BATCH = 16 if QUICK else 1000

# %% [markdown]
# ## 5.1 Preliminaries: the scalar example (5.18)-(5.25) and Theorem 5.1.2
#
# `u = -(2 + x1^8) x2` renders the manifold `x2 = 0` attractive without knowing theta; along the closed loop
# `V_dot` stays below the bound (5.25). For Theorem 5.1.2 we take the instance `iandi.thm512_example()`:
# `f = -x1`, `g = 1`, `V = x1^2 / 2`, `Phi = x1 x2 + x2^2 / 2 + sin x1`; the off-manifold coordinates obey
# `z_dot = -[gamma1 Phi; gamma2 W] (Phi z1 + theta2 W z2)` and `z1^2/(2 gamma1) + theta2 z2^2/(2 gamma2)` decreases.

# %%
fig, ax = plt.subplots(1, 2, figsize=(11, 4))
for x0 in [(1.2, 1.0), (-1.0, 1.5), (0.5, -2.0), (-1.3, -0.7)]:
    f = lambda t, x, u: iandi.scalar_example_dynamics(x, iandi.scalar_example_control(x), 2.0)
    ts, xs = sim.integrate(f, jnp.array(x0), lambda t: 0.0, 6.0, 1e-3)
    ax[0].plot(xs[:, 0], xs[:, 1])
ax[0].set_xlabel("x1")
ax[0].set_ylabel("x2")
ax[0].set_title("(5.18)-(5.24), theta = 2 (unknown to u)")
ax[0].grid(True)

sys_, g_, theta = iandi.thm512_example()
ts, xs = sim.integrate(
    iandi.thm512_closed_loop(theta, sys_, g_), jnp.array([1.0, -0.5, 0.0, 0.2]), lambda t: 0.0, 15.0, 1e-3
)
zs = jax.vmap(lambda s: iandi.thm512_z(s[:2], s[2:], theta, sys_, g_))(xs)
ax[1].plot(ts, xs[:, 0], label="x1")
ax[1].plot(ts, xs[:, 1], label="x2")
ax[1].plot(ts, zs[:, 0], "--", label="z1")
ax[1].plot(ts, zs[:, 1], "--", label="z2")
ax[1].set_xlabel("t [s]")
ax[1].legend()
ax[1].grid(True)
ax[1].set_title("Theorem 5.1.2 example")
plt.tight_layout()

# %% [markdown]
# ## 5.2 Planar Cartesian manipulator on a line of unknown slope (Fig. 5.1-5.8)
#
# `A = b = 1`, `p(0) = (-1, 0)`, set point `(-2, 1)`, `A_hat(0) = 0.8`, `kv = kp = 4`, `kf = 1`; the thesis
# gives neither `f_d` nor the I&I `gamma`: `f_d = 1 N`, `gamma = 1`. The Lyapunov law stops adapting when
# the motion stops and keeps the predicted steady state `kp e2 (1 + A A_hat) = -(A - A_hat) f_d`; the I&I law
# drives `e2`, `A_tilde`, `f_d - f1` to zero.

# %%
T52 = 10.0
runs52 = {law: ch5.run(ch5.section_5_2(law, t_final=T52)) for law in ("lyapunov", "iandi")}
fig, ax = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
for law, tr in runs52.items():
    t, a = np.asarray(tr.t), tr.aux
    ax[0, 0].plot(t, a["e2"], label=law)
    ax[0, 1].plot(t, a["e2_dot"], label=law)
    ax[1, 0].plot(t, 1.0 - np.asarray(a["f1"]), label=law)
    ax[1, 1].plot(t, 1.0 - np.asarray(a["A_hat"]), label=law)
for axx, title in zip(
    ax.flat,
    ["Fig. 5.1/5.5: e2 = q2d - q2", "Fig. 5.2/5.6: e2_dot", "Fig. 5.3/5.7: f_d - f1", "Fig. 5.4/5.8: A - A_hat"],
):
    axx.set_title(title)
    axx.grid(True)
    axx.legend()
ax[1, 0].set_ylim(-1, 1.2)
ax[1, 0].set_xlabel("t [s]")
ax[1, 1].set_xlabel("t [s]")
plt.tight_layout()
ly = runs52["lyapunov"].aux
A_hat_f = float(ly["A_hat"][-1])
print(
    f"Lyapunov: e2(T) = {float(ly['e2'][-1]):.5f}, predicted {-(1 - A_hat_f) / (4 * (1 + A_hat_f)):.5f}, "
    f"A_tilde(T) = {1 - A_hat_f:.4f}, f_d - f1 = {1 - float(ly['f1'][-1]):.4f}"
)
ii = runs52["iandi"].aux
print(
    f"I&I:      e2(T) = {float(ii['e2'][-1]):.2e}, A_tilde(T) = {1 - float(ii['A_hat'][-1]):.2e}, "
    f"f_d - f1 = {1 - float(ii['f1'][-1]):.2e}"
)

# %% [markdown]
# ## 5.2.3 The 2-DoF arm (Fig. 5.9)
#
# `a = 1`, `theta(0) = (pi/6, -pi/3)`, `X_e2d = 0.5`, `f_d = 10`, `a_hat(0) = 0.1`, `kv = kp = 4`,
# `gamma = 0.08`; unit masses and lengths (not given), the line through the initial tip position. With the
# force-compensated torque the arm behaves exactly like the planar example; the thesis-literal (5.75)
# does not (its contact force pushes the tip along the line).

# %%
arm = ch5.run(ch5.section_5_2_3(t_final=20.0 * S))
lit = ch5.run(ch5.section_5_2_3(t_final=6.0 * S, force_compensation=False))
fig, ax = plt.subplots(1, 3, figsize=(13, 3.5))
t = np.asarray(arm.t)
ax[0].plot(t, arm.aux["e2"])
ax[0].set_title("X_e2d - X_e2 [m]")
ax[1].plot(t, arm.aux["f1"])
ax[1].axhline(10, ls=":", c="k")
ax[1].set_title("f1 [N] (f_d = 10)")
ax[2].plot(t, 1 - np.asarray(arm.aux["A_hat"]))
ax[2].set_title("a - a_hat")
for a_ in ax:
    a_.grid(True)
    a_.set_xlabel("t [s]")
plt.suptitle("Fig. 5.9: 2-DoF arm, I&I")
plt.tight_layout()
print(
    f"final: e2 = {float(arm.aux['e2'][-1]):.2e}, f1 = {float(arm.aux['f1'][-1]):.6f}, a_hat = {float(arm.aux['A_hat'][-1]):.6f}, "
    f"inner-loop gain max = {float(jnp.max(arm.aux['inner_gain'])):.3f}"
)
print("thesis-literal (5.75): diverged =", bool(lit.diverged), " e2 =", float(lit.aux["e2"][-1]))

# %% [markdown]
# ## 5.5 Hexarotor on the unknown plane p_E1 + p_E2 + 3 p_E3 = 0 (Fig. 5.12-5.13)
#
# Tarot 680 (Table 5.1), Table 5.2 gains, `lambda_d = 5 N`, `p_E(0) = 0`, set point `p_E = (-7, 1, 2)`,
# `eta = (0.1, 0.2, 0.3)`, `A_hat(0) = (0, 0)` (no prior; the thesis does not give it). Attitude by the SE(3)
# loop, the end effector as in (5.100) (`ee_model="thesis"`), wrench-level actuation as in the thesis. The
# guarded approach detects the contact within milliseconds (the tip starts on the plane). Both force sensors.

# %%
T55 = 8.0 * S
stab = {sen: ch5.run(ch5.hexarotor_stabilisation(sensor=sen, t_final=T55)) for sen in ("3dof", "1dof")}
fig, ax = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
for sen, tr in stab.items():
    t, a = np.asarray(tr.t), tr.aux
    ls = "-" if sen == "3dof" else "--"
    for i, c in enumerate("rgb"):
        ax[0, 0].plot(t, np.asarray(a["pE"])[:, i], ls, c=c, label=f"p_E{i + 1} {sen}")
        ax[0, 1].plot(t, np.asarray(tr.x)[:, 3 + i], ls, c=c, label=f"eta{i + 1} {sen}")
    ax[1, 0].plot(t, np.asarray(a["theta"])[:, 0], ls, c="m", label=f"A1_hat {sen}")
    ax[1, 0].plot(t, np.asarray(a["theta"])[:, 1], ls, c="c", label=f"A2_hat {sen}")
    ax[1, 1].plot(t, a["lam"], ls, label=f"lambda {sen}")
ax[1, 1].axhline(5.0, ls=":", c="k")
ax[1, 1].set_ylim(0, 12)
for a_, tt in zip(ax.flat, ["p_E [m]", "eta [rad]", "A_hat (-> 1, 3)", "lambda [N] (-> 5)"]):
    a_.set_title(tt)
    a_.grid(True)
    a_.legend(fontsize=7)
plt.suptitle("Fig. 5.12: stabilisation on the unknown plane")
plt.tight_layout()
for sen, tr in stab.items():
    a = tr.aux
    k5 = min(len(tr.t) - 1, 5000)
    print(
        f"{sen}: at t = {float(tr.t[k5]):.1f} s  p_E = {np.round(np.asarray(a['pE'][k5]), 4)}, "
        f"A_hat = {np.round(np.asarray(a['theta'][k5]), 4)}, lambda = {float(a['lam'][k5]):.4f} N"
    )

# %%
tr = stab["3dof"]
w = np.asarray(tr.u)
t = np.asarray(tr.t)
fig, ax = plt.subplots(1, 2, figsize=(11, 3.5))
ax[0].plot(t, w[:, :3])
ax[0].set_title("T_sum [N] (body)")
ax[0].legend(["T1", "T2", "T3"])
ax[1].plot(t, w[:, 3:])
ax[1].set_title("tau_sum [N m]")
ax[1].legend(["tau1", "tau2", "tau3"])
for a_ in ax:
    a_.grid(True)
    a_.set_xlabel("t [s]")
plt.suptitle("Fig. 5.13: control inputs")
plt.tight_layout()
print(
    "fraction of time the wrench would saturate the Tarot 680 rotors (0 <= Omega <= 1000 rad/s):",
    float(jnp.mean(tr.aux["saturated"])),
)

# %% [markdown]
# *Rigid end effector.* With `ee_model="rigid"` (`p_E = p_Q + R r_e`, contact moment `r_e x f` fed
# forward from the sensor) the law, derived for `v_E = v_Q`, converges only approximately: a control-rate
# oscillation of lambda (std ~0.1-0.3 N at 1 ms, about half at 0.25 ms) biases the estimates
# (`A_hat` ~ (0.94, 2.83) after 5 s at 0.25 ms). The figures here use the thesis's end-effector model (5.100).

# %% [markdown]
# ### Can the rotors realise it?
#
# The thesis's wrench is not realisable through the allocation: holding `lambda = 5 N` on (5.126) needs the
# rotors to pull the robot *down* and sideways (`R T_sum = m g n3 - n lambda = (-5, -5, 9.5) N` at level
# attitude) beyond the lateral authority of the +-30 deg alternating tilt. At rotor level we therefore run
# the full sequence -- approach from 0.3 m in free motion, contact detection with hysteresis on the
# filtered normal force, stabilisation, lift-off at t = 10 s -- with `lambda_d = 2 N`, level attitude and a
# smooth set-point ramp (rotor speeds through `hexarotor.allocate(..., "prioritized")`).

# %%
lift = ch5.run(ch5.hexarotor_approach_lift(t_final=13.0 if not QUICK else 4.0))
a = lift.aux
t = np.asarray(lift.t)
q1 = np.asarray(a["pE"]) @ np.array([1.0, 1.0, 3.0])
fig, ax = plt.subplots(1, 4, figsize=(15, 3.3))
ax[0].plot(t, a["mode"])
ax[0].set_title("mode (0 approach, 1 contact, 2 retreat)")
ax[1].plot(t, q1 / np.sqrt(11))
ax[1].set_title("distance to plane [m] (<= 0 free side)")
ax[2].plot(t, a["lam"])
ax[2].axhline(2.0, ls=":", c="k")
ax[2].set_title("lambda [N]")
ax[3].plot(t, np.asarray(lift.u))
ax[3].set_title("rotor speeds [rad/s]")
for a_ in ax:
    a_.grid(True)
    a_.set_xlabel("t [s]")
plt.tight_layout()
m_ = np.asarray(a["mode"])
print(
    "mode switches at t =",
    t[1:][np.diff(m_) != 0],
    "; saturated fraction",
    float(jnp.mean(a["saturated"])),
    "; A_hat at lift-off",
    np.asarray(a["theta"][-1]),
)

# %% [markdown]
# ## Figure-8 on the plane (5.127)-(5.128) (Fig. 5.14-5.16)
#
# `p_E2d = 2 sin t`, `p_E3d = 2 sin t cos t` on (5.126), `lambda_d = 5 N`, level attitude reference.

# %%
f8 = ch5.run(ch5.hexarotor_figure8(t_final=15.0 * S))
a = f8.aux
t = np.asarray(f8.t)
pE = np.asarray(a["pE"])
ref = np.asarray(jax.vmap(ch5.figure8_5_127)(f8.t))
fig, ax = plt.subplots(1, 3, figsize=(14, 3.5))
ax[0].plot(t, np.asarray(a["e"]))
ax[0].set_title("e = q_d - q [m]")
ax[0].legend(["e2", "e3"])
ax[1].plot(t, np.asarray(a["theta"]) - np.array([1.0, 3.0]))
ax[1].set_title("A_hat - A")
ax[1].set_ylim(-3.5, 1)
ax[2].plot(t, a["lam"])
ax[2].axhline(5, ls=":", c="k")
ax[2].set_title("lambda [N]")
ax[2].set_ylim(0, 12)
for a_ in ax:
    a_.grid(True)
    a_.set_xlabel("t [s]")
plt.suptitle("Fig. 5.14: figure-8 tracking")
plt.tight_layout()
fig, ax = plt.subplots(1, 2, figsize=(11, 3.5))
ax[0].plot(t, np.asarray(f8.u)[:, :3])
ax[0].set_title("T_sum [N]")
ax[1].plot(t, np.asarray(f8.u)[:, 3:])
ax[1].set_title("tau_sum [N m]")
for a_ in ax:
    a_.grid(True)
plt.suptitle("Fig. 5.15: control inputs")
plt.tight_layout()

fig = plt.figure(figsize=(7, 6))
ax3 = fig.add_subplot(projection="3d")
yy, zz = np.meshgrid(np.linspace(-2.5, 2.5, 8), np.linspace(-1.5, 1.5, 8))
ax3.plot_surface(-yy - 3 * zz, yy, zz, alpha=0.15, color="gray")
ax3.plot(-ref[:, 0] - 3 * ref[:, 1], ref[:, 0], ref[:, 1], "g", label="desired")
ax3.plot(pE[:, 0], pE[:, 1], pE[:, 2], "r", lw=1, label="actual")
ax3.set_xlabel("p_E1 (N)")
ax3.set_ylabel("p_E2 (E)")
ax3.set_zlabel("p_E3 (D)")
ax3.invert_zaxis()
ax3.legend()
ax3.set_title("Fig. 5.16: figure-8 on the plane, 3-D view")
print("RMS tracking error over the last 5 s [m]:", np.sqrt(np.mean(np.asarray(a["e"])[-5000:] ** 2, axis=0)))

# %% [markdown]
# ## Robustness the thesis did not show
#
# A vmapped batch of random planes `A1 ~ U(-1, 1)`, `A2 ~ U(2, 4)`, `b ~ U(-1, 1)`, initial estimates
# `A + U(-1, 1)^2` and force-sensor noise `sigma ~ U(0, 0.5) N` on every reading (3-DoF law), each stabilised
# from `(0, 0)` to `(1, 2)` on its plane with `lambda_d = 5 N` over 6 s. Convergence time: the first time after
# which `|e|_inf < 1 cm` and `|A_hat - A|_inf < 0.05` hold to the end.

# %%
t0 = time.perf_counter()
out = jax.jit(lambda k: ch5.robustness_batch(k, N_BATCH, t_final=6.0 if not QUICK else 1.0, chunk=min(250, N_BATCH)))(
    jax.random.PRNGKey(0)
)
out = jax.tree_util.tree_map(np.asarray, out)
print(
    f"{N_BATCH} runs in {time.perf_counter() - t0:.1f} s (incl. compile); diverged: {int(out['diverged'].sum())}; "
    f"converged: {int(np.isfinite(out['t_conv']).sum())}"
)
fig, ax = plt.subplots(1, 4, figsize=(15, 3.3))
tc = out["t_conv"]
ax[0].hist(tc[np.isfinite(tc)], bins=30)
ax[0].set_title(f"convergence time [s] ({int(np.isfinite(tc).sum())}/{len(tc)} converged)")
ax[1].hist(np.log10(out["e_final"] + 1e-12), bins=30)
ax[1].set_title("log10 final |e|_inf [m]")
ax[2].hist(np.log10(out["A_err_final"] + 1e-12), bins=30)
ax[2].set_title("log10 final |A_hat - A|_inf")
ax[3].scatter(out["noise"], out["lam_err_final"], s=4)
ax[3].set_title("final |lambda - lambda_d| [N] vs noise sigma")
for a_ in ax:
    a_.grid(True)
plt.tight_layout()
for k in ("t_conv", "e_final", "A_err_final", "lam_err_final"):
    v = out[k][np.isfinite(out[k])]
    if v.size:
        print(f"{k:>14s}: median {np.median(v):.3g}, 90% {np.percentile(v, 90):.3g}, max {v.max():.3g}")
