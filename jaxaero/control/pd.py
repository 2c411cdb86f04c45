"""The hand-tuned inner-outer PD controller (6.29) of Chapter 6 (the RL baseline).

Outer loop (position -> roll/pitch set points) and inner loop (attitude -> torque), altitude by PD
on thrust, yaw by P on torque::

    phi_r   =  k1p_o e2 + k1d_o de2/dt          e = p_r - p  (horizontal error in the heading frame)
    theta_r = -(k2p_o e1 + k2d_o de1/dt)
    tau1 = k1p_i (phi_r - phi) + k1d_i d/dt (phi_r - phi)
    tau2 = k2p_i (theta_r - theta) + k2d_i d/dt (theta_r - theta)
    tau3 = -k3p psi
    u    = m g - k_hp e3 - k_hd de3/dt

Thesis gains: ``k_p^o = k_p^i = 0.07``, ``k_d^o = k_d^i = 0.09``, ``k3p = 0.1``, ``k_hp = 2``,
``k_hd = 8`` (:meth:`PDGains.thesis`).

Deviations from the printed (6.29), all forced by the NED/ZYX model (6.23) the thesis simulates
(verify: ``jaxaero.models.quadrotor``, small angles and ``psi = 0`` give ``v1_dot = -g theta``,
``v2_dot = g phi``, ``v3_dot = g - u/m``):

* (6.29) sets ``phi_r`` from the p1 error and ``theta_r`` from the p2 error. Roll moves the vehicle
  along n2 and pitch along -n1, so the printed pairing cannot regulate p; here roll tracks e2 and
  pitch tracks -e1 (same gains, as they are symmetric). Horizontal errors are rotated by ``-psi``
  into the heading frame (identical to the thesis at psi = 0, and makes the law yaw-equivariant).
* (6.29) prints ``u = k_hp e3 + k_hd de3/dt``. With n3 down a positive e3 (vehicle above the
  reference) needs *less* thrust, and without the hover thrust the loop settles ``m g / k_hp =
  2.45 m`` off; here ``u = m g - k_hp e3 - k_hd de3/dt`` (gravity feedforward, sign for NED).
* Derivatives: ``de/dt = v_r - v`` exactly (``v_r`` from the reference by autodiff);
  ``d phi/dt`` from ``eta_dot = W(eta) omega`` (2.4); ``d phi_r/dt`` by a backward difference over
  one control period (the set point depends on the unmeasured acceleration), zero on the first call.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from jaxaero._pytree import check_nonnegative, check_positive, pytree_dataclass
from jaxaero.models.quadrotor import QuadParams, is_singular
from jaxaero.models.rotations import euler_rate_matrix
from jaxaero.sim import Controller

__all__ = ["PDGains", "pd_law", "pd_controller"]


@pytree_dataclass
class PDGains:
    """Gains of (6.29) (all >= 0). Outer [rad/m, rad s/m], inner [N m/rad, N m s/rad], height [N/m, N s/m]."""

    k1p_o: Any = 0.07
    k1d_o: Any = 0.09
    k2p_o: Any = 0.07
    k2d_o: Any = 0.09
    k1p_i: Any = 0.07
    k1d_i: Any = 0.09
    k2p_i: Any = 0.07
    k2d_i: Any = 0.09
    k3p: Any = 0.1
    k_hp: Any = 2.0
    k_hd: Any = 8.0

    def __post_init__(self) -> None:
        for f in ("k1p_o", "k1d_o", "k2p_o", "k2d_o", "k1p_i", "k1d_i", "k2p_i", "k2d_i", "k3p", "k_hp", "k_hd"):
            check_nonnegative("PDGains", f, getattr(self, f))

    @classmethod
    def thesis(cls) -> "PDGains":
        """The gains printed after (6.29)."""
        return cls()


def _setpoints(
    gains: PDGains, s: jax.Array, p_r: jax.Array, v_r: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    e = p_r - s[0:3]
    de = v_r - s[6:9]
    c, sn = jnp.cos(s[5]), jnp.sin(s[5])
    # horizontal errors in the heading frame (rotate by -psi)
    e1, e2 = c * e[0] + sn * e[1], -sn * e[0] + c * e[1]
    d1, d2 = c * de[0] + sn * de[1], -sn * de[0] + c * de[1]
    phi_r = gains.k1p_o * e2 + gains.k1d_o * d2
    theta_r = -(gains.k2p_o * e1 + gains.k2d_o * d1)
    return phi_r, theta_r, e[2], de[2]


def pd_law(
    gains: PDGains,
    params: QuadParams,
    s: jax.Array,
    p_r: jax.Array,
    v_r: jax.Array,
    att_r_rate: tuple[ArrayLike, ArrayLike] = (0.0, 0.0),
) -> tuple[jax.Array, tuple[jax.Array, jax.Array]]:
    """The law (6.29) (corrected as in the module docstring) at one instant.

    Args:
      s: (12,) state ``[p, eta, v, omega]``; p_r, v_r: (3,) reference position and velocity (NED).
      att_r_rate: ``(d phi_r/dt, d theta_r/dt)`` [rad/s], e.g. from a backward difference.

    Returns:
      ``(u (4,) [N, N m], (phi_r, theta_r))``.
    """
    phi_r, theta_r, e3, de3 = _setpoints(gains, s, p_r, v_r)
    eta_dot = euler_rate_matrix(s[3:6]) @ s[9:12]
    tau1 = gains.k1p_i * (phi_r - s[3]) + gains.k1d_i * (att_r_rate[0] - eta_dot[0])
    tau2 = gains.k2p_i * (theta_r - s[4]) + gains.k2d_i * (att_r_rate[1] - eta_dot[1])
    tau3 = -gains.k3p * s[5]
    u = params.m * params.g - gains.k_hp * e3 - gains.k_hd * de3
    return jnp.stack([u, tau1, tau2, tau3]).astype(s.dtype), (phi_r, theta_r)


def pd_controller(
    gains: PDGains, params: QuadParams, ref: Callable[[jax.Array], jax.Array], control_dt: float
) -> Controller:
    """(6.29) as a :class:`jaxaero.sim.Controller` for ``sim.simulate``.

    Args:
      ref: ``p_r(t) -> (3,)`` reference position [m] (NED); its velocity is taken by ``jax.jvp``.
      control_dt: the period [s] the controller is called with (for the set-point differences).

    The controller state is ``(phi_r, theta_r, started)`` of the previous call. ``aux`` records the
    set points and ``singular``: the Euler kinematics W(eta) of (2.4), which the law uses for
    ``d phi/dt``, is singular (``|cos theta| < 1e-3``, :func:`jaxaero.models.quadrotor.is_singular`) or the
    state is not finite; the torque is meaningless there.
    """
    check_positive("pd_controller", "control_dt", control_dt)  # the set-point rate divides by it

    def init(x0: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        z = jnp.zeros((), x0.dtype)
        return (z, z, jnp.array(False))

    def update(
        t: ArrayLike, y: jax.Array, cs: tuple[jax.Array, jax.Array, jax.Array]
    ) -> tuple[jax.Array, tuple[jax.Array, jax.Array, jax.Array], dict[str, jax.Array]]:
        t = jnp.asarray(t, y.dtype)
        p_r, v_r = jax.jvp(ref, (t,), (jnp.ones_like(t),))
        phi_r, theta_r, _, _ = _setpoints(gains, y, p_r, v_r)
        rate = jnp.where(cs[2], jnp.stack([phi_r - cs[0], theta_r - cs[1]]) / control_dt, 0.0)
        u, _ = pd_law(gains, params, y, p_r, v_r, (rate[0], rate[1]))
        aux = {"phi_r": phi_r, "theta_r": theta_r, "singular": is_singular(y)}
        return u, (phi_r, theta_r, jnp.array(True)), aux

    return Controller(init=init, update=update)
