"""MJX plants: the multibody SLS with per-rotor RotorS aerodynamics, wind, motor lag and the PX4 mixer.

This is the high-fidelity plant of the thesis' PX4-SITL/Gazebo studies (Sections 2.3.3, 3.3, 4.3.1),
rebuilt on MuJoCo MJX so it runs batched (vmap) and on GPU. The multibody dynamics come from MuJoCo
(no differential equation like (2.14) is written here); the rotors are force/torque models applied to
the drone body each plant step.

Plant state (flat, for :func:`jaxaero.sim.simulate` through :class:`jaxaero.sim.DiscretePlant`)::

    x = [qpos (9), qvel (8), Omega (4)]        (21,)

with ``qpos``/``qvel`` as in :mod:`jaxaero.models.mjx.statemap` (world frame = N, NED) and ``Omega``
the four rotor speeds [rad/s]. Plant input ``u = [u_bar, tau] (4,)`` in N and N m, what the QSF and
the PX4 attitude loop output. Two actuation modes (static):

``"wrench"``
    ideal actuators: ``-u_bar b3`` and ``tau`` act on the drone body exactly (the assumption of (2.14)).
    Used for the agreement test against the analytic model.
``"px4"``
    the SITL chain: scaling ``[u_bar/S1, tau/S2..S4]`` (2.31) -> PX4 mixer ``K_P`` (2.29) ->
    ``Omega_tilde^2`` clipped to [0, 1] -> ``Omega_cmd = C_Omega Omega_tilde`` (2.30) -> first-order
    motor lag (RotorS time constants up/down) -> per-rotor thrust, rotor torque, RotorS drag and
    rolling moment (2.26) from each rotor's air velocity with wind (2.27).

Rotor model. The per-rotor terms are :func:`jaxaero.models.rotors.rotor_wrench` (thrust (2.26a),
RotorS drag (2.26b), rolling moment (2.26c), rotor torque (2.26d) from each hub's air velocity (2.27)
with wind) and the PX4 chain is :func:`jaxaero.models.rotors.px4_mix`; the forms used where the thesis
text has slips (spin signs of (2.26d), the frames of (2.27), the spin sign of the rolling moment) are
derived and documented there once. Only the motor filter lives here, because RotorS uses different
time constants for spinning up and down (:func:`motor_lag`). Rotors are massless (no gyroscopic or
blade-flapping terms), as in the analytic model. Not modelled from the thesis' SITL motor plugin
(ANCL/SLS_PX4_SITL ``gazebo_motor_model.cpp``): its linear thrust reduction with axial air speed,
``1 - |v_axial| / (25 m/s)`` (a 1 % thrust loss per 0.25 m/s of climb or sink rate).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any, Callable, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

import mujoco
from mujoco import mjx

from jaxaero import sim
from jaxaero._pytree import check_nonnegative, check_positive, check_shape, pytree_dataclass
from jaxaero.models.mjx import statemap

if TYPE_CHECKING:
    from jaxaero.models.hexarotor import HexarotorParams, Plane

__all__ = [
    "ASSETS",
    "RotorParams",
    "SLSBodyParams",
    "MJXSLSPlant",
    "MJXHexarotorPlant",
    "px4_scaling",
    "px4_mix",
    "motor_lag",
    "load_sls_model",
    "load_hexarotor_model",
]

ASSETS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "assets")

# the rotor model (2.26)-(2.31) has one definition, in jaxaero.models.rotors; re-exported for convenience
from jaxaero.models import rotors as rotor_model  # noqa: E402
from jaxaero.models.rotors import RotorParams, px4_scaling  # noqa: E402


@pytree_dataclass
class SLSBodyParams:
    """Masses and inertias of the three SLS bodies (drone, rod, load) as written into the MJCF model.

    Attributes:
      m_Q: drone mass [kg]; J: (3,) drone principal inertia [kg m^2] (body axes FRD).
      m_C: rod mass [kg]; J_C: (3,) rod inertia about its CoM [kg m^2] in rod axes (third = axial).
      m_L: load mass [kg]; J_Lc: (3,) load inertia about its centre [kg m^2].
      L: rod length = distance drone CoM -> load centre [m]; the rod CoM is at L/2.
    """

    m_Q: Any = 1.6
    J: Any = (0.03, 0.03, 0.05)
    m_C: Any = 0.01
    J_C: Any = (8.3e-4, 8.3e-4, 5e-5)
    m_L: Any = 0.16
    J_Lc: Any = (4e-3, 4e-3, 4e-3)
    L: Any = 1.0

    def __post_init__(self) -> None:
        for f in ("m_Q", "J", "m_C", "m_L", "L"):
            check_positive("SLSBodyParams", f, getattr(self, f))
        for f in ("J_C", "J_Lc"):
            check_nonnegative("SLSBodyParams", f, getattr(self, f))
        for f in ("J", "J_C", "J_Lc"):
            check_shape("SLSBodyParams", f, getattr(self, f), (3,))

    @classmethod
    def gazebo(cls) -> "SLSBodyParams":
        """The Gazebo SITL model of Section 2.3.3 (rod 0.01 kg: the printed 1.6 kg is a typo, see package doc)."""
        return cls()

    @classmethod
    def analytic(
        cls,
        m_Q: float = 1.6,
        J: Sequence[float] | np.ndarray = (0.03, 0.03, 0.05),
        m_C: float = 0.05,
        m_L: float = 0.16,
        L: float = 1.0,
        eps: float = 1e-9,
    ) -> "SLSBodyParams":
        """The bodies the analytic model (2.14) assumes: thin rod ``J_C = diag(m_C L^2/12, m_C L^2/12, 0)``
        and a point-mass load (Section 2.1); defaults are Table 3.1 (m = m_Q, m_p = m_L, m_c = m_C).

        MuJoCo needs strictly positive inertias, so the zero entries become ``eps`` (their effect on the
        trajectories is below 1e-6 m over 5 s, see tests/models/test_mjx.py).
        """
        Jr = m_C * L**2 / 12.0
        return cls(m_Q=m_Q, J=tuple(J), m_C=m_C, J_C=(Jr, Jr, eps), m_L=m_L, J_Lc=(eps, eps, eps), L=L)

    @classmethod
    def from_sls(cls, p: Any, eps: float = 1e-9) -> "SLSBodyParams":
        """:meth:`analytic` from a ``jaxaero.models.sls.SLSParams``-like object (fields m_Q, m_L, m_C, L, J)."""
        J = np.asarray(getattr(p, "J"))
        J = np.diag(J) if J.ndim == 2 else J
        return cls.analytic(
            m_Q=float(p.m_Q), J=tuple(float(v) for v in J), m_C=float(p.m_C), m_L=float(p.m_L), L=float(p.L), eps=eps
        )


def load_sls_model(
    body: Optional[SLSBodyParams] = None, *, dt: float = 0.002, integrator: str = "RK4"
) -> mujoco.MjModel:
    """The SLS ``mujoco.MjModel`` from ``assets/sls_gazebo.xml`` with ``body``'s masses/inertias written in.

    Args:
      body: masses and inertias (default :meth:`SLSBodyParams.gazebo`).
      dt: MuJoCo timestep [s]; integrator: ``"RK4"``, ``"Euler"`` or ``"implicitfast"``.
    """
    body = SLSBodyParams.gazebo() if body is None else body
    check_positive("load_sls_model", "dt", dt)
    integ = {
        "RK4": mujoco.mjtIntegrator.mjINT_RK4,
        "Euler": mujoco.mjtIntegrator.mjINT_EULER,
        "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    }
    if integrator not in integ:
        raise ValueError(f"integrator = {integrator!r} is invalid: must be one of {sorted(integ)}")
    m = mujoco.MjModel.from_xml_path(os.path.join(ASSETS, "sls_gazebo.xml"))
    ib, ir, il = (
        mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in ("base_link", "pendulum_link", "load_link")
    )
    L = float(body.L)
    m.body_mass[ib], m.body_inertia[ib] = float(body.m_Q), np.asarray(body.J, float)
    m.body_mass[ir], m.body_inertia[ir] = float(body.m_C), np.asarray(body.J_C, float)
    m.body_ipos[ir] = [0.0, 0.0, L / 2]
    m.body_mass[il], m.body_inertia[il] = float(body.m_L), np.asarray(body.J_Lc, float)
    m.body_pos[il] = [0.0, 0.0, L]
    m.opt.timestep = dt
    m.opt.integrator = integ[integrator]
    return m


# ----------------------------------------------------------------------------------------------
# rotors: the aerodynamics are jaxaero.models.rotors' (one source of truth); only the motor lag is here


def px4_mix(u: jax.Array, rp: RotorParams) -> tuple[jax.Array, jax.Array]:
    """Physical ``u = [u_bar, tau] (4,)`` -> rotor speed commands (4,) [rad/s] and a saturation flag.

    :func:`jaxaero.models.rotors.px4_mix` ((2.31) -> (2.29) -> clip [0, 1] -> (2.30)) with ``u`` as one
    vector; returns ``(Omega_cmd (4,), saturated ())``, True if any rotor hit the PX4 output clip.
    """
    Om, sat = rotor_model.px4_mix(u[0], u[1:4], rp, True)
    return Om, jnp.any(sat)


def motor_lag(
    Omega: jax.Array, Omega_cmd: jax.Array, dt: float, rp: RotorParams, tau_up: float = 0.0125, tau_down: float = 0.025
) -> jax.Array:
    """RotorS's first-order motor filter over ``dt``, exact for a held command, then clipped to [0, Omega_max].

    ``Omega -> Omega_cmd + (Omega - Omega_cmd) exp(-dt / tau)`` with ``tau = tau_up`` when spinning up and
    ``tau_down`` when spinning down (RotorS ``timeConstantUp/Down``, Iris 0.0125 / 0.025 s). With
    ``tau_up = tau_down = rp.tau_m`` this is :func:`jaxaero.models.rotors.motor_step`.
    """
    tau = jnp.where(Omega_cmd > Omega, tau_up, tau_down)
    On = Omega_cmd + (Omega - Omega_cmd) * jnp.exp(-dt / tau)
    return jnp.clip(On, 0.0, rp.Omega_max)


# ----------------------------------------------------------------------------------------------
# the plant


class MJXSLSPlant:
    """The MJX slung-load plant with the ``jaxaero.sim.DiscretePlant`` interface.

    Use ``plant.discrete`` (a :class:`jaxaero.sim.DiscretePlant`) with :func:`jaxaero.sim.simulate`,
    ``dt`` equal to ``plant.dt``; the controller sees the 21-state (or, through
    :meth:`analytic_controller`, the analytic 16-state of (2.14)).

    Args:
      body: :class:`SLSBodyParams` (default Gazebo model of Section 2.3.3).
      rotors: :class:`jaxaero.models.rotors.RotorParams` (default ``RotorParams.iris()``: the Gazebo Iris,
        with RotorS drag C_D = 0.000175 and C_R = 1e-6; pass ``C_D=0, C_R=0`` to switch drag off).
      actuation: ``"wrench"`` (ideal u = [u_bar, tau]) or ``"px4"`` (mixer, motor lag, per-rotor aero).
      wind: constant wind velocity v_W (3,) in N [m/s], or a function ``t -> (3,)``.
      dt: MuJoCo timestep [s] (the plant step); integrator: MuJoCo integrator (default RK4).
      tau_up, tau_down: motor time constants [s] (RotorS Iris 0.0125, 0.025; see :func:`motor_lag`).
    """

    def __init__(
        self,
        body: Optional[SLSBodyParams] = None,
        rotors: Optional[RotorParams] = None,
        *,
        actuation: str = "px4",
        wind: Any = None,
        dt: float = 0.002,
        integrator: str = "RK4",
        tau_up: float = 0.0125,
        tau_down: float = 0.025,
    ) -> None:
        if actuation not in ("wrench", "px4"):
            raise ValueError(f"actuation = {actuation!r} is invalid: must be 'wrench' or 'px4'")
        self.body = SLSBodyParams.gazebo() if body is None else body
        self.rotors = RotorParams.iris() if rotors is None else rotors
        check_positive("MJXSLSPlant", "tau_up", tau_up)
        check_positive("MJXSLSPlant", "tau_down", tau_down)
        self.tau_up, self.tau_down = float(tau_up), float(tau_down)
        self.actuation = actuation
        self.dt = float(dt)
        self.integrator = integrator
        self.model = load_sls_model(self.body, dt=dt, integrator=integrator)
        self.mx = mjx.put_model(self.model)
        self._d0 = mjx.make_data(self.mx)
        self._ibase = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "base_link")
        if wind is None:
            wind = jnp.zeros(3)
        self.wind: Callable = wind if callable(wind) else (lambda t, w=jnp.asarray(wind, float): w)
        self.L = float(self.body.L)
        self.nq, self.nv, self.nx = self.model.nq, self.model.nv, self.model.nq + self.model.nv + 4

    def with_wind(self, wind: jax.Array) -> "MJXSLSPlant":
        """The same plant (same compiled MuJoCo model) with another wind ``(3,)`` or ``t -> (3,)``; ``wind``
        may be a traced array, so a batch of winds can be vmapped through one program."""
        import copy  # noqa: PLC0415

        new = copy.copy(self)
        new.wind = wind if callable(wind) else (lambda t, w=jnp.asarray(wind): w)
        return new

    # -- state layout and conversions ---------------------------------------------------------
    def split(self, x: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """``x (21,) -> (qpos (9,), qvel (8,), Omega (4,))``."""
        return x[: self.nq], x[self.nq : self.nq + self.nv], x[self.nq + self.nv :]

    def to_analytic(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Plant state (21,) -> ``(x_analytic (16,), singular)`` (see :mod:`jaxaero.models.mjx.statemap`)."""
        qpos, qvel, _ = self.split(x)
        return statemap.mjx_to_analytic(qpos, qvel, self.L)

    def from_analytic(self, xa: jax.Array, Omega: jax.Array | None = None) -> jax.Array:
        """Analytic 16-state -> plant state (21,); rotors at ``Omega`` (default: hover speed of the total mass)."""
        qpos, qvel, _ = statemap.analytic_to_mjx(jnp.asarray(xa), self.L)
        if Omega is None:
            Omega = self.hover_speed() * jnp.ones(4, qpos.dtype)
        return jnp.concatenate([qpos, qvel, jnp.broadcast_to(jnp.asarray(Omega, qpos.dtype), (4,))])

    def total_mass(self) -> float:
        b = self.body
        return float(b.m_Q + b.m_C + b.m_L)

    def hover_speed(self) -> float:
        """Rotor speed [rad/s] at which four rotors carry the total weight (9.81 m/s^2)."""
        return float(np.sqrt(self.total_mass() * 9.81 / (4 * float(self.rotors.C_T))))

    # -- dynamics ------------------------------------------------------------------------------
    def body_wrench(
        self, t: ArrayLike, x: jax.Array, u: jax.Array, dt: float
    ) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Force and torque on the drone in B (both (3,)), and the rotor speeds after ``dt``."""
        qpos, qvel, Om = self.split(x)
        if self.actuation == "wrench":
            z = jnp.zeros_like(u[0])
            return jnp.stack([z, z, -u[0]]), u[1:4], Om
        R = statemap.quat_to_R(qpos[3:7])
        rp = self.rotors
        Om_cmd, _ = px4_mix(u, rp)
        F_B, tau_B = rotor_model.rotor_wrench(Om, qvel[0:3], qvel[3:6], R, jnp.asarray(self.wind(t), x.dtype), rp)
        return F_B, tau_B, motor_lag(Om, Om_cmd, dt, rp, self.tau_up, self.tau_down)

    def step(self, t: ArrayLike, x: jax.Array, u: jax.Array, dt: float) -> jax.Array:
        """One plant step ``x (21,) -> x_next (21,)`` over ``dt`` [s] with input held (``DiscretePlant.step``).

        The body-frame wrench enters MuJoCo through six site actuators at the drone CoM (``assets``), so
        its direction follows the body inside every integrator stage (a world-frame ``xfrc_applied``
        held over the step would make the scheme first order). The rotor aerodynamics (which depend
        on velocity and rotor speed) are evaluated at the start of the step and held over it.
        """
        qpos, qvel, _ = self.split(x)
        F_B, tau_B, Om_next = self.body_wrench(t, x, u, dt)
        m = self.mx if dt == self.dt else self.mx.tree_replace({"opt.timestep": dt})
        d = self._d0.replace(qpos=qpos, qvel=qvel, ctrl=jnp.concatenate([F_B, tau_B]).astype(x.dtype))
        d = mjx.step(m, d)
        return jnp.concatenate([d.qpos, d.qvel, Om_next])

    @property
    def discrete(self) -> sim.DiscretePlant:
        """This plant as a :class:`jaxaero.sim.DiscretePlant` for :func:`jaxaero.sim.simulate`."""
        return sim.DiscretePlant(self.step)

    def analytic_controller(self, controller: sim.ControllerLike) -> sim.Controller:
        """Wrap a controller written for the analytic 16-state so it runs on this plant's 21-state.

        The controller receives ``to_analytic(y)`` (noise, if any, is added by ``simulate`` to the MJX
        state); its aux gains ``map_singular`` (the state map's flag).
        """
        ctrl = sim._as_controller(controller)

        def init(x0: jax.Array) -> jax.Array:
            return ctrl.init(self.to_analytic(x0)[0])

        def update(t: ArrayLike, y: jax.Array, cs: jax.Array) -> tuple[jax.Array, jax.Array, dict[str, Any]]:
            xa, sing = self.to_analytic(y)
            u, cs, aux = ctrl.update(t, xa, cs)
            return u, cs, dict(inner=aux, map_singular=sing)

        return sim.Controller(init, update)


# ----------------------------------------------------------------------------------------------
# hexarotor pushing on a plane


def load_hexarotor_model(
    params: HexarotorParams | None = None,
    plane: Plane | None = None,
    *,
    dt: float = 0.002,
    integrator: str = "RK4",
    solref: ArrayLike | Sequence[float] = (0.005, 1.0),
) -> mujoco.MjModel:
    """The hexarotor + plane ``mujoco.MjModel`` (``assets/hexarotor_plane.xml``) for given parameters.

    Args:
      params: ``jaxaero.models.hexarotor.HexarotorParams`` (default ``tarot680()``): mass, inertia and
        end-effector offset r_e are written in (the rigid end effector of ``ee_model="rigid"``).
      plane: ``jaxaero.models.hexarotor.Plane`` ``x + A1 y + A2 z + b = 0`` (default (5.126)); the MuJoCo
        plane's normal points to the free side ``n . p + b < 0``.
      solref: contact stiffness/damping of the end-effector tip (MuJoCo ``solref``: time constant [s],
        damping ratio); smaller = stiffer surface.
    """
    from jaxaero.models import hexarotor as H  # noqa: PLC0415

    params = H.HexarotorParams.tarot680() if params is None else params
    plane = H.Plane.thesis_5_126() if plane is None else plane
    # the plane pose goes into the XML before compiling: MuJoCo precomputes the poses of static world
    # geoms, so editing geom_quat of a compiled model is not seen by the C collision code
    n = np.array([1.0, float(plane.A1), float(plane.A2)])
    nn = n / np.linalg.norm(n)
    z = -nn  # plane geom z axis -> free side
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x_ax = np.cross(a, z)
    x_ax /= np.linalg.norm(x_ax)
    Rg = np.stack([x_ax, np.cross(z, x_ax), z], axis=1)
    quat = np.asarray(statemap.R_to_quat(jnp.asarray(Rg)))
    pos = -float(plane.b) * n / float(n @ n)
    with open(os.path.join(ASSETS, "hexarotor_plane.xml")) as fh:
        xml = fh.read()
    key = 'name="plane" type="plane" size="20 20 0.1" pos="0 0 0"'
    if key not in xml:
        raise RuntimeError("assets/hexarotor_plane.xml: plane geom not found")
    xml = xml.replace(
        key,
        f'name="plane" type="plane" size="20 20 0.1" pos="{pos[0]:.17g} {pos[1]:.17g} '
        f'{pos[2]:.17g}" quat="{quat[0]:.17g} {quat[1]:.17g} {quat[2]:.17g} {quat[3]:.17g}"',
    )
    m = mujoco.MjModel.from_xml_string(xml)
    ib = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base_link")
    iee = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "ee")
    itip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "ee_tip")
    J = np.asarray(params.J, float)
    if np.max(np.abs(J - np.diag(np.diag(J)))) > 1e-12:
        raise ValueError("HexarotorParams.J must be diagonal for the MJCF model (principal axes = body axes)")
    m.body_mass[ib], m.body_inertia[ib] = float(params.m), np.diag(J)
    m.body_pos[iee] = np.asarray(params.r_e, float)
    m.geom_solref[itip] = np.asarray(solref, float)
    m.opt.timestep = dt
    m.opt.integrator = {
        "RK4": mujoco.mjtIntegrator.mjINT_RK4,
        "Euler": mujoco.mjtIntegrator.mjINT_EULER,
        "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    }[integrator]
    return m


class MJXHexarotorPlant:
    """MJX tilted hexarotor with a rigid end effector in contact with a rigid plane (``DiscretePlant``).

    State ``x (22,) = [qpos (7): p_Q, quat | qvel (6): v_Q (N), omega (B) | Omega (6) | f_c (3)]`` where
    ``f_c`` is the contact force the plane applies to the robot (N frame) [N], measured by MuJoCo's
    constraint solver at the start of the last step (the 3-DoF force sensor of Section 5.5).

    Input (static ``actuation``): ``"wrench"``: ``u = [T_sum (3), tau_sum (3)]`` in B with the
    hexarotor sign convention (force on the body ``-R T_sum``, (2.23)); ``"rotors"``: ``u = Omega_cmd (6)``
    [rad/s], first-order motor lag ``tau_motor`` and ``[T_sum; tau_sum] = A6 Omega^2`` (2.21)-(2.22),
    speeds clipped to ``[0, Omega_max]``.
    """

    def __init__(
        self,
        params: HexarotorParams | None = None,
        plane: Plane | None = None,
        *,
        actuation: str = "wrench",
        dt: float = 0.002,
        tau_motor: float = 0.0125,
        solref: ArrayLike | Sequence[float] = (0.005, 1.0),
        integrator: str = "RK4",
    ) -> None:
        from jaxaero.models import hexarotor as H  # noqa: PLC0415

        if actuation not in ("wrench", "rotors"):
            raise ValueError(f"actuation = {actuation!r} is invalid: must be 'wrench' or 'rotors'")
        check_positive("MJXHexarotorPlant", "tau_motor", tau_motor)
        self.H = H
        self.params = H.HexarotorParams.tarot680() if params is None else params
        self.plane = H.Plane.thesis_5_126() if plane is None else plane
        self.actuation = actuation
        self.dt = float(dt)
        self.tau_motor = float(tau_motor)
        self.model = load_hexarotor_model(self.params, self.plane, dt=dt, solref=solref, integrator=integrator)
        self.mx = mjx.put_model(self.model)
        self._d0 = mjx.make_data(self.mx)
        self.nx = 7 + 6 + 6 + 3

    def split(self, x: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
        """``x (22,) -> (qpos (7,), qvel (6,), Omega (6,), f_c (3,))``."""
        return x[0:7], x[7:13], x[13:19], x[19:22]

    def to_analytic(self, x: jax.Array) -> jax.Array:
        """Plant state -> ``jaxaero.models.hexarotor`` 12-state ``[p_Q, eta, v_Q, omega]``."""
        from jaxaero.models import rotations as rot  # noqa: PLC0415

        qpos, qvel, _, _ = self.split(x)
        eta = rot.R_to_euler(statemap.quat_to_R(qpos[3:7]))
        return jnp.concatenate([qpos[0:3], eta, qvel[0:3], qvel[3:6]])

    def from_analytic(self, xh: jax.Array, Omega: jax.Array | None = None) -> jax.Array:
        """Hexarotor 12-state -> plant state (contact force reading 0; rotors at ``Omega`` or hover)."""
        from jaxaero.models import rotations as rot  # noqa: PLC0415

        xh = jnp.asarray(xh)
        quat = statemap.R_to_quat(rot.euler_to_R(xh[3:6]))
        Om = self.H.hover_rotor_speeds(self.params) if Omega is None else Omega
        Om = jnp.broadcast_to(jnp.asarray(Om, xh.dtype), (6,))
        return jnp.concatenate([xh[0:3], quat, xh[6:9], xh[9:12], Om, jnp.zeros(3, xh.dtype)])

    def step(self, t: ArrayLike, x: jax.Array, u: jax.Array, dt: float) -> jax.Array:
        """One plant step ``x (22,) -> x_next (22,)`` (``DiscretePlant.step``)."""
        qpos, qvel, Om, _ = self.split(x)
        if self.actuation == "wrench":
            w, Om_next = u, Om
        else:
            w = self.H.rotor_speeds_to_wrench(jnp.clip(Om, 0.0, self.params.Omega_max), self.params)
            Om_next = jnp.clip(u + (Om - u) * jnp.exp(-dt / self.tau_motor), 0.0, self.params.Omega_max)
        ctrl = jnp.concatenate([-w[0:3], w[3:6]]).astype(x.dtype)
        m = self.mx if dt == self.dt else self.mx.tree_replace({"opt.timestep": dt})
        d = self._d0.replace(qpos=qpos, qvel=qvel, ctrl=ctrl)
        d = mjx.step(m, d)
        # free-joint translational constraint force = contact force on the robot in N (only the tip collides)
        f_c = d.qfrc_constraint[0:3]
        return jnp.concatenate([d.qpos, d.qvel, Om_next, f_c])

    @property
    def discrete(self) -> sim.DiscretePlant:
        return sim.DiscretePlant(self.step)
