"""The I&I hybrid force-motion controller of Section 5.4 on the MJX hexarotor pushing on a plane."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero import sim

__all__ = ["hexarotor_push"]


def hexarotor_push(
    lam_d: float = 5.0,
    t_final: float = 4.0,
    dt: float = 0.002,
    actuation: str = "wrench",
    solref: tuple[float, float] = (0.005, 1.0),
) -> tuple[sim.Trajectory, dict]:
    """The I&I hybrid force-motion controller (:func:`jaxaero.control.iandi.plane_controller`, Section 5.4)
    on the MJX hexarotor pushing on the plane (5.126) with MuJoCo contact.

    The controller's state estimate is the MJX pose; its force sensor reads MuJoCo's constraint force on
    the robot (``MJXHexarotorPlant``: ``f_c`` in N), as a body-frame 3-DoF reading ``R^T f_c`` and the
    normal reading ``-f_c . n/|n|``. Tarot 680 with the rigid end effector, set point ``(p_E2, p_E3) =
    (1, 2)`` m with ``eta_d = (0.1, 0.2, 0.3)`` (Fig. 5.12-5.13), start on the plane at the origin.
    ``actuation``: ``"wrench"`` (the thesis's idealised actuation of Section 5.4) or ``"rotors"``
    (allocation to rotor speeds with the rotor limits and MJX motor lag).

    Returns ``(traj, info)``; ``info``: ``lam`` (N,) measured multiplier ``-f_c[0]`` [N] (the contact force
    is ``lam n``), ``f_c`` (N, 3), ``e`` (N, 2) tangential position error [m], ``plane``, ``params``.
    """
    from jaxaero.models.mjx import plant as P  # noqa: PLC0415
    from jaxaero.models.mjx.statemap import quat_to_R  # noqa: PLC0415
    from jaxaero.thesis import ch5  # noqa: PLC0415

    scn = ch5.hexarotor_stabilisation(
        ee_model="rigid", lam_d=lam_d, actuation="wrench" if actuation == "wrench" else "rotors", dt=dt
    )
    prm, plane = scn.info["params"], scn.info["plane"]
    hp = P.MJXHexarotorPlant(
        prm, plane, actuation="wrench" if actuation == "wrench" else "rotors", dt=dt, solref=solref
    )
    n = jnp.array([1.0, float(plane.A1), float(plane.A2)])
    nn = n / jnp.linalg.norm(n)
    inner = sim._as_controller(scn.controller)

    def measure(y):
        R = quat_to_R(y[3:7])
        f_c = y[19:22]
        return jnp.concatenate([hp.to_analytic(y), R.T @ f_c, (-(f_c @ nn))[None]])

    ctrl = sim.Controller(lambda x0: inner.init(measure(x0)), lambda t, y, cs: inner.update(t, measure(y), cs))
    x0 = hp.from_analytic(scn.x0[:12])
    traj = jax.jit(lambda x0: sim.simulate(hp.discrete, ctrl, x0, t_final, dt, control_dt=dt))(x0)
    f_c = np.asarray(traj.x[:, 19:22])
    pE = np.asarray(traj.aux["pE"])
    ref = np.asarray(jax.vmap(scn.info["ref"])(traj.t))
    return traj, dict(
        lam=-f_c[:, 0],
        f_c=f_c,
        e=ref[:, :2] - pE[:, 1:],
        plane=plane,
        params=prm,
        mode=np.asarray(traj.aux["mode"]),
        saturated=np.asarray(traj.aux["saturated"]),
    )
