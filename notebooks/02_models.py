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
# # Chapter 2: the models
#
# Chapter 2 derives the plants the later chapters control: the slung-load system (SLS) as a spherical
# pendulum under a quadrotor (2.1)-(2.17), the fully actuated tilted hexarotor (2.18)-(2.25) and the
# rotor aerodynamics of RotorS (2.26). Each is a pure function of state, input and a parameter pytree, so
# the checks below are one-liners: equilibria, the energy balance of the SLS, the rotor drag at hover
# and the rank of the hexarotor's allocation.

# %%
import os
import numpy as np
import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import matplotlib.pyplot as plt
from jaxaero.models import hexarotor as hx, rotors, sls

QUICK = os.environ.get("JAXAERO_QUICK", "0") == "1"

# %% [markdown]
# ## The slung-load system
#
# Full state (16,): `p_L`, the pendulum angles `(alpha, beta)`, `eta`, `v_L`, their rates and `omega`;
# input `[ubar, tau]`. The hover input holds `x = 0` in equilibrium.

# %%
p = sls.SLSParams.table_3_1()
x0 = jnp.zeros(16)
u_h = sls.hover_input(p)
print("hover input [N, N m]:", np.asarray(u_h))
print("max |x_dot| at hover:", float(jnp.max(jnp.abs(sls.full_dynamics(x0, u_h, p)))))

# %% [markdown]
# Energy balance: along any motion, the mechanical energy changes by the power of the thrust, the torque
# and the drag (`sls.power`). A swing of the load from 20 deg under hover thrust, integrated by RK4 at
# 1 ms, checks the derived equations of motion against this independent identity: the energy gained
# and the integrated power agree to the integrator's error.


# %%
def rk4(f, x, dt):
    k1 = f(x)
    k2 = f(x + dt / 2 * k1)
    k3 = f(x + dt / 2 * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


dt, T = 1e-3, (1.0 if QUICK else 5.0)
f = lambda x: sls.full_dynamics(x, u_h, p)
xs0 = x0.at[3].set(np.radians(20.0))


@jax.jit
def swing(x):
    def step(x, _):
        xn = rk4(f, x, dt)
        # trapezoidal power over the step, the same accuracy order as the comparison needs
        return xn, (xn, 0.5 * dt * (sls.power(x, u_h, p) + sls.power(xn, u_h, p)))

    return jax.lax.scan(step, x, None, length=int(round(T / dt)))


_, (xs, work) = swing(xs0)
E = jax.vmap(lambda x: sls.energy(x, p))(xs)
dE = np.asarray(E - sls.energy(xs0, p))
W = np.cumsum(np.asarray(work))
print(f"energy change {dE[-1]:.6f} J, integrated power {W[-1]:.6f} J, max mismatch {np.max(np.abs(dE - W)):.2e} J")

t = dt * np.arange(1, xs.shape[0] + 1)
fig, ax = plt.subplots(1, 2, figsize=(11, 3.5))
ax[0].plot(t, np.degrees(np.asarray(xs[:, 3:5])))
ax[0].legend(["alpha", "beta"])
ax[0].set_xlabel("t [s]")
ax[0].set_ylabel("pendulum angle [deg]")
ax[1].plot(t, dE, label="E(t) - E(0)")
ax[1].plot(t, W, "--", label="integrated power")
ax[1].set_xlabel("t [s]")
ax[1].set_ylabel("[J]")
ax[1].legend()
plt.tight_layout()

# %% [markdown]
# ## Rotor aerodynamics (2.26)
#
# Per-rotor thrust `C_T Omega^2`, drag `-Omega C_D v_perp` and rolling moment on the 3DR Iris of the
# SITL model (Section 2.3.3). At hover speed the drag of the four rotors acts like a lumped linear drag
# `D_eq = 4 Omega_h C_D` on the horizontal velocity, where Table 3.1 lumps `D = diag(0.49, 0.24, 0)`.

# %%
rp = rotors.RotorParams.iris()
Omega_h = float(np.sqrt(u_h[0] / (4 * rp.C_T)))  # four equal rotors carrying the Table 3.1 hover thrust
Om = jnp.full(4, Omega_h)
F, tau = rotors.rotor_wrench(Om, jnp.array([1.0, 0.0, 0.0]), jnp.zeros(3), jnp.eye(3), jnp.zeros(3), rp)
print(f"hover rotor speed {Omega_h:.1f} rad/s; at v = 1 m/s along b1: force {np.round(np.asarray(F), 4)} N")
print(f"lumped D_eq = 4 Omega_h C_D = {4 * Omega_h * float(rp.C_D):.4f} kg/s")

# %% [markdown]
# ## The tilted hexarotor (2.18)-(2.25)
#
# Six rotors tilted by `alpha_i = +-30 deg` (Table 5.1, Tarot 680): the allocation `A6` from the squared
# rotor speeds to the body wrench has full rank, so force and torque are commanded independently. The
# hover rotor speeds produce exactly the hover wrench.

# %%
hp = hx.HexarotorParams.tarot680()
A6 = hx.allocation_matrix(hp)
print(
    "rank A6 =",
    int(np.linalg.matrix_rank(np.asarray(A6))),
    "; condition number",
    f"{np.linalg.cond(np.asarray(A6)):.1f}",
)
Om_h = hx.hover_rotor_speeds(hp)
print("hover rotor speeds [rad/s]:", np.round(np.asarray(Om_h), 1))
w = hx.rotor_speeds_to_wrench(Om_h, hp)
print("their wrench - hover wrench:", float(jnp.max(jnp.abs(w - hx.hover_wrench(hp)))))
xh = hx.make_state()
print("max |x_dot| at hover:", float(jnp.max(jnp.abs(hx.dynamics(xh, hx.hover_wrench(hp), hp)))))

# %% [markdown]
# The MuJoCo MJX version of the SLS (`jaxaero.models.mjx`, the Gazebo bodies of Section 2.3.3) agrees
# with the analytic model to 5e-8 m over 5 s of random inputs with drag and wind off; that check is
# `tests/models/test_mjx.py`, and the [MJX validation page](../results/mjx.md) has the SITL runs on it.
