"""Chapter 5 scenarios as data: plant, controller, initial state, horizon, rates (one function per figure).

Each function returns a :class:`Scenario`; :func:`run` rolls it out with :func:`jaxaero.sim.simulate`.
Tests, the notebook ``notebooks/05_iandi.py`` and ``benchmarks/bench_iandi.py`` share these.

Section 5.2 (Fig. 5.1-5.8): ``A = b = 1``, ``p(0) = (-1, 0)``, set point ``p_d = (-2, 1)``,
``A_hat(0) = 0.8``, ``kv = kp = 4``, ``kf = 1``. The thesis gives neither ``f_d`` nor the I&I ``gamma``
for this example; we use ``f_d = 1 N`` and ``gamma = 1`` (documented choices).

Section 5.5 (Fig. 5.12-5.16): Tarot 680 (Table 5.1, rigid end effector), Table 5.2 gains, the plane
(5.126) ``p_E1 + p_E2 + 3 p_E3 = 0``, ``lambda_d = 5 N`` (the multiplier in newtons: contact force
``n lambda``), ``p_E(0) = 0``. The thesis gives no initial estimate; we use ``A_hat(0) = (0, 0)`` (no
prior: the plane ``x = 0``), 1 ms plant and control steps, and start in the approach mode (the end
effector touches the plane at t = 0 and the guarded move detects the contact within milliseconds).

Section 5.2.3 (Fig. 5.9): ``a = 1``, ``theta(0) = (pi/6, -pi/3)``, ``X_e2d = 0.5``, ``f_d = 10``,
``a_hat(0) = 0.1``, ``kv = kp = 4``, ``gamma = 0.08``; unit link masses and lengths (not given).
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, Any, NamedTuple, Sequence

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from jaxaero import sim
from jaxaero.control import iandi
from jaxaero.models import manipulators as man
from jaxaero.trajectories import setpoint, smooth_step

if TYPE_CHECKING:
    from jaxaero.models.hexarotor import HexarotorParams, Plane

#: a vector given as an array or as the thesis's printed numbers
Vector = ArrayLike | Sequence[float]

__all__ = [
    "Scenario",
    "run",
    "section_5_2",
    "section_5_2_3",
    "hexarotor_plant",
    "hexarotor_y0",
    "hexarotor_stabilisation",
    "hexarotor_figure8",
    "hexarotor_approach_lift",
    "figure8_5_127",
    "random_plane_batch",
    "robustness_batch",
]


class Scenario(NamedTuple):
    """A closed-loop experiment: everything :func:`jaxaero.sim.simulate` needs, plus ``info`` (params, gains)."""

    plant: Any
    controller: Any
    x0: Any
    t_final: float
    dt: float
    control_dt: float
    info: dict


def run(scn: Scenario, **kw: Any) -> sim.Trajectory:
    """Roll out ``scn`` (extra keywords go to :func:`jaxaero.sim.simulate`)."""
    return sim.simulate(scn.plant, scn.controller, scn.x0, scn.t_final, scn.dt, control_dt=scn.control_dt, **kw)


def section_5_2(
    law: str = "iandi",
    *,
    params: man.CartesianLineParams | None = None,
    gains: iandi.HybridGains | None = None,
    A_hat0: float = 0.8,
    A_law: ArrayLike | None = None,
    fd: float = 1.0,
    p2_0: float = 0.0,
    p2d: float = 1.0,
    t_final: float = 10.0,
    dt: float = 1e-3,
) -> Scenario:
    """The planar Cartesian manipulator of Section 5.2 (Fig. 5.1-5.4 for ``"lyapunov"``, 5.5-5.8 for ``"iandi"``).

    ``params``: the line (default ``A = b = 1``, :meth:`~jaxaero.models.manipulators.CartesianLineParams.section_5_2`;
    its ``A`` is also the slope of the ``"exact"`` law); ``gains``: default ``kp = kv = 4``, ``kf = 1``,
    ``gamma = 1`` (:class:`~jaxaero.control.iandi.HybridGains`); ``A_law``: see
    :func:`jaxaero.control.iandi.cartesian_lyapunov_law`."""
    params = man.CartesianLineParams.section_5_2() if params is None else params
    gains = iandi.HybridGains() if gains is None else gains
    ref = setpoint([p2d])
    ctrl = iandi.cartesian_controller(law, ref, fd, gains, control_dt=dt, A_hat0=A_hat0, A_true=params.A, A_law=A_law)
    plant = sim.DiscretePlant(functools.partial(man.cartesian_step, params=params))
    x0 = man.cartesian_state(p2_0, 0.0, params)
    return Scenario(
        plant, ctrl, x0, t_final, dt, dt, dict(params=params, gains=gains, ref=ref, fd=fd, A_hat0=A_hat0, law=law)
    )


def section_5_2_3(
    *,
    theta0: Sequence[float] = (math.pi / 6, -math.pi / 3),
    a: float = 1.0,
    gains: iandi.HybridGains | None = None,
    A_hat0: float = 0.1,
    fd: float = 10.0,
    xe2d: float = 0.5,
    t_final: float = 20.0,
    dt: float = 1e-3,
    force_compensation: bool = True,
) -> Scenario:
    """The 2-DoF arm of Section 5.2.3 (Fig. 5.9) with the I&I law: ``theta(0) = (pi/6, -pi/3)``, ``a = 1``
    (the line through the initial tip), unit link masses and lengths (not given in the thesis); gains
    ``kv = kp = 4``, ``gamma = 0.08`` (default ``gains``), ``a_hat(0) = 0.1``, ``f_d = 10``, set point
    ``X_e2d = 0.5``. ``force_compensation``: see :func:`jaxaero.control.iandi.arm_iandi_law` (``False``: the
    printed torque (5.75))."""
    arm = man.ArmParams.section_5_2_3(a=a, theta0=theta0)
    gains = iandi.HybridGains(kp=4.0, kv=4.0, kf=1.0, gamma=0.08) if gains is None else gains
    ref = setpoint([xe2d])
    ctrl = iandi.arm_controller(
        arm, ref, fd, gains, control_dt=dt, A_hat0=A_hat0, force_compensation=force_compensation
    )
    plant = sim.DiscretePlant(functools.partial(man.arm_step, p=arm))
    x0 = man.arm_state(theta0, arm)
    return Scenario(
        plant, ctrl, x0, t_final, dt, dt, dict(params=arm, gains=gains, ref=ref, fd=fd, A_hat0=A_hat0, law="iandi")
    )


# ----------------------------------------------------------------------------------------------
# Section 5.5: the hexarotor on an unknown plane


def hexarotor_plant(
    params: HexarotorParams, plane: Plane, *, kp: float = 400.0, kd: float = 40.0, actuation: str = "rotors"
) -> sim.DiscretePlant:
    """The hexarotor with plane contact and its force sensors as a :class:`~jaxaero.sim.DiscretePlant`.

    State (16,): the hexarotor state (12,) of :mod:`jaxaero.models.hexarotor`, then the readings of the
    end-effector force sensors during the last step: the body-frame 3-DoF force (3,) [N] and the 1-DoF
    normal force (1,) [N]. Input: rotor speeds Omega (6,) [rad/s], clipped to ``[0, Omega_max]``
    (``actuation="rotors"``), or the body wrench (6,) itself (``"wrench"``: the thesis's idealised
    actuation of Section 5.4, no rotor limits).
    One RK4 step of :func:`~jaxaero.models.hexarotor.contact_dynamics` (Baumgarte ``kp``, ``kd``).
    """
    from jaxaero.models import hexarotor as hx  # noqa: PLC0415

    if actuation not in ("rotors", "wrench"):
        raise ValueError(f"actuation = {actuation!r} is invalid: must be 'rotors' or 'wrench'")

    def f(x: jax.Array, w: jax.Array) -> jax.Array:
        return hx.contact_dynamics(x, w, params, plane, kp=kp, kd=kd)[0]

    def step(t: ArrayLike, y: jax.Array, Omega: jax.Array, dt: float) -> jax.Array:
        x = y[:12]
        if actuation == "rotors":
            w = hx.rotor_speeds_to_wrench(jnp.clip(Omega, 0.0, params.Omega_max), params)
        else:
            w = Omega
        k1 = f(x, w)
        k2 = f(x + dt / 2 * k1, w)
        k3 = f(x + dt / 2 * k2, w)
        k4 = f(x + dt * k3, w)
        xn = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        _, lam, _ = hx.contact_dynamics(xn, w, params, plane, kp=kp, kd=kd)
        r = hx.force_sensor(xn, lam, params, plane)
        return jnp.concatenate([xn, r.f_body, r.f_normal[None]])

    return sim.DiscretePlant(step)


def hexarotor_y0(params: HexarotorParams, p_E: Vector = (0.0, 0.0, 0.0), eta: Vector = (0.0, 0.0, 0.0)) -> jax.Array:
    """Initial measured state (16,) with the end effector at ``p_E`` [m], attitude ``eta``, at rest, no force."""
    from jaxaero.models import hexarotor as hx  # noqa: PLC0415
    from jaxaero.models import rotations as rot  # noqa: PLC0415

    eta = jnp.asarray(eta, dtype=jnp.result_type(float))
    p_E = jnp.asarray(p_E, dtype=eta.dtype)
    off = params.r_e if params.ee_model == "thesis" else rot.euler_to_R(eta) @ params.r_e
    return jnp.concatenate([hx.make_state(p=p_E - off, eta=eta), jnp.zeros(4, eta.dtype)])


def figure8_5_127(t: ArrayLike) -> jax.Array:
    """The figure-8 on the plane (5.127)-(5.128): ``[p_E2d, p_E3d] = [2 sin t, 2 sin t cos t]`` [m]."""
    return jnp.stack([2.0 * jnp.sin(t), 2.0 * jnp.sin(t) * jnp.cos(t)])


def _hex_common(ee_model):
    from jaxaero.control import se3  # noqa: PLC0415
    from jaxaero.models import hexarotor as hx  # noqa: PLC0415

    return hx.HexarotorParams.tarot680(ee_model=ee_model), se3.SE3Gains.table_5_2(), hx


def _hex_scenario(ctrl: Any, y0: jax.Array, t_final: float, dt: float, actuation: str, info: dict) -> Scenario:
    """The hexarotor on ``info["plane"]`` under ``ctrl``, the controller running at the RK4 step ``dt``."""
    plant = hexarotor_plant(info["params"], info["plane"], actuation=actuation)
    return Scenario(plant, ctrl, y0, t_final, dt, dt, info)


def hexarotor_stabilisation(
    *,
    sensor: str = "3dof",
    A1: float = 1.0,
    A2: float = 3.0,
    b: float = 0.0,
    A_hat0: Vector = (0.0, 0.0),
    p_Ed: Sequence[float] = (1.0, 2.0),
    eta_d: Sequence[float] = (0.1, 0.2, 0.3),
    lam_d: float = 5.0,
    gamma: float = 0.95,
    t_final: float = 8.0,
    dt: float = 1e-3,
    ee_model: str = "thesis",
    p_E0: Sequence[float] | None = None,
    mode0: int = 0,
    t_lift: float | None = None,
    actuation: str = "wrench",
    t_ramp: float = 0.0,
    **ctrl_kw: Any,
) -> Scenario:
    """Fig. 5.12-5.13: stabilisation on the plane (5.126) to ``(p_E2, p_E3) = p_Ed``, ``eta = eta_d``.

    ``p_E1`` follows from the plane (``-7`` for the defaults). ``p_E0`` defaults to the point of the plane
    with ``p_E2 = p_E3 = 0``. ``actuation``: ``"wrench"`` (default, the thesis's idealised actuation;
    with the Tarot 680 rotor limits lambda_d = 5 N on (5.126) is not realisable, see the notebook) or
    ``"rotors"``. ``t_ramp > 0`` blends the set point in with a smooth step over ``[0, t_ramp]`` s.
    """
    params, se3g, hx = _hex_common(ee_model)
    plane = hx.Plane(
        A1=jnp.asarray(A1, dtype=jnp.result_type(float)),
        A2=jnp.asarray(A2, dtype=jnp.result_type(float)),
        b=jnp.asarray(b, dtype=jnp.result_type(float)),
    )
    gains = iandi.PlaneContactGains(gamma=gamma, lam_d=lam_d)
    target = jnp.asarray(list(p_Ed) + list(eta_d), dtype=jnp.result_type(float))
    start = jnp.asarray([p_E0[1], p_E0[2], 0.0, 0.0, 0.0] if p_E0 is not None else [0.0] * 5, dtype=target.dtype)
    if t_ramp > 0:
        ref = lambda t: start + (target - start) * smooth_step(t, 0.0, t_ramp)
    else:
        ref = lambda t: target + 0.0 * t
    ctrl = iandi.plane_controller(
        params,
        se3g,
        ref,
        gains,
        control_dt=dt,
        A_hat0=A_hat0,
        sensor=sensor,
        mode0=mode0,
        t_lift=t_lift,
        output=actuation,
        **ctrl_kw,
    )
    if p_E0 is None:
        p_E0 = (-b, 0.0, 0.0)
    info = dict(params=params, plane=plane, gains=gains, ref=ref, sensor=sensor, A_hat0=A_hat0)
    return _hex_scenario(ctrl, hexarotor_y0(params, p_E0), t_final, dt, actuation, info)


def hexarotor_figure8(
    *,
    sensor: str = "3dof",
    A_hat0: Vector = (0.0, 0.0),
    lam_d: float = 5.0,
    t_final: float = 15.0,
    dt: float = 1e-3,
    ee_model: str = "thesis",
    actuation: str = "wrench",
    **ctrl_kw: Any,
) -> Scenario:
    """Fig. 5.14-5.16: the figure-8 (5.127)-(5.128) on the plane (5.126), level attitude reference."""
    params, se3g, hx = _hex_common(ee_model)
    plane = hx.Plane.thesis_5_126()
    gains = iandi.PlaneContactGains(lam_d=lam_d)
    ref = lambda t: jnp.concatenate([figure8_5_127(t), jnp.zeros(3, jnp.result_type(float)) * t])
    ctrl = iandi.plane_controller(
        params, se3g, ref, gains, control_dt=dt, A_hat0=A_hat0, sensor=sensor, output=actuation, **ctrl_kw
    )
    info = dict(params=params, plane=plane, gains=gains, ref=ref, sensor=sensor, A_hat0=A_hat0)
    return _hex_scenario(ctrl, hexarotor_y0(params, (0.0, 0.0, 0.0)), t_final, dt, actuation, info)


def hexarotor_approach_lift(
    *,
    t_lift: float = 10.0,
    sensor: str = "3dof",
    A_hat0: Vector = (0.5, 2.0),
    lam_d: float = 2.0,
    t_ramp: float = 6.0,
    t_final: float = 13.0,
    dt: float = 1e-3,
    actuation: str = "rotors",
    **kw: Any,
) -> Scenario:
    """Approach from 0.3 m off the plane (5.126) in free motion, contact detection, stabilisation, lift-off.

    Rotor-level by default (allocation with the Tarot 680 limits), level attitude, ``lambda_d = 2 N``
    (the largest round value the rotor limits sustain on (5.126), see the notebook) and the set point
    blended in over ``t_ramp`` s.
    """
    n = jnp.array([1.0, 1.0, 3.0])
    p0 = -0.3 * n / jnp.linalg.norm(n)  # 0.3 m from the plane along its unit normal, on the free side
    return hexarotor_stabilisation(
        sensor=sensor,
        A_hat0=A_hat0,
        t_lift=t_lift,
        t_final=t_final,
        dt=dt,
        p_E0=tuple(float(c) for c in p0),
        eta_d=(0.0, 0.0, 0.0),
        actuation=actuation,
        lam_d=lam_d,
        t_ramp=t_ramp,
        **kw,
    )


def random_plane_batch(
    key: jax.Array, n: int, *, noise_max: float = 0.5, est_spread: float = 1.0
) -> dict[str, jax.Array]:
    """Random planes, initial estimates and force-noise levels for the robustness study.

    ``A1 ~ U(-1, 1)``, ``A2 ~ U(2, 4)`` (planes the hexarotor can push on within its rotor limits: the
    vertical push ``A2 lambda_d`` must stay below the weight), ``b ~ U(-1, 1)``,
    ``A_hat(0) = A + U(-est_spread, est_spread)^2``, force-noise standard deviation ``~ U(0, noise_max)`` N.
    Returns a dict of arrays with leading dimension ``n``.
    """
    import jax  # noqa: PLC0415

    k1, k2, k3, k4, k5 = jax.random.split(key, 5)
    A1 = jax.random.uniform(k1, (n,), minval=-1.0, maxval=1.0)
    A2 = jax.random.uniform(k2, (n,), minval=2.0, maxval=4.0)
    b = jax.random.uniform(k3, (n,), minval=-1.0, maxval=1.0)
    A_hat0 = jnp.stack([A1, A2], 1) + jax.random.uniform(k4, (n, 2), minval=-est_spread, maxval=est_spread)
    noise = jax.random.uniform(k5, (n,), minval=0.0, maxval=noise_max)
    return dict(A1=A1, A2=A2, b=b, A_hat0=A_hat0, noise=noise)


def robustness_batch(
    key: jax.Array,
    n: int = 1000,
    *,
    t_final: float = 6.0,
    dt: float = 1e-3,
    chunk: int = 100,
    sensor: str = "3dof",
    lam_d: float = 5.0,
    sampler_kw: dict[str, float] | None = None,
    tol_e: float = 0.01,
    tol_A: float = 0.05,
    tail: float = 0.5,
) -> dict[str, jax.Array]:
    """The robustness study: ``n`` random planes / initial estimates / force-noise levels, vmapped.

    Each run starts on its plane at ``(p_E2, p_E3) = (0, 0)`` at rest (level), stabilises to
    ``(1, 2)``, ``eta = (0.1, 0.2, 0.3)``, ``lambda_d`` with the I&I law (wrench-level actuation as in the
    thesis), and Gaussian noise of its own standard deviation on every force reading (3-DoF and 1-DoF).
    Runs are vmapped in chunks of ``chunk`` (``lax.map``) to bound memory. ``sampler_kw``: keywords of
    :func:`random_plane_batch` (``noise_max``, ``est_spread``).

    Returns a dict of (n,) arrays: the sampled ``A1, A2, b, A_hat0 (n, 2), noise`` and
    ``t_conv`` (first time after which ``|e|_inf < tol_e`` and ``|theta - A|_inf < tol_A`` hold to the end,
    ``inf`` if never), ``e_final`` (mean ``|e|_inf`` over the last ``tail`` s), ``A_err_final`` and
    ``lam_err_final`` (mean ``|lambda - lambda_d|`` of the true, noise-free multiplier, same window),
    ``diverged``.
    """
    import jax  # noqa: PLC0415

    from jaxaero.models import hexarotor as hx  # noqa: PLC0415

    smp = random_plane_batch(key, n, **(sampler_kw or {}))
    keys = jax.random.split(jax.random.fold_in(key, 1), n)
    params, se3g, _ = _hex_common("thesis")
    gains = iandi.PlaneContactGains(lam_d=lam_d)
    target = jnp.asarray([1.0, 2.0, 0.1, 0.2, 0.3])
    ref = lambda t: target + 0.0 * t
    n_tail = max(1, int(round(tail / dt)))

    def one(args):
        A1, A2, b, A_hat0, noise, k = args
        plane = hx.Plane(A1=A1, A2=A2, b=b)
        ctrl = iandi.plane_controller(
            params, se3g, ref, gains, control_dt=dt, A_hat0=A_hat0, sensor=sensor, output="wrench"
        )
        y0 = hexarotor_y0(params, jnp.stack([-b, 0.0 * b, 0.0 * b]))
        nstd = jnp.concatenate([jnp.zeros(12, y0.dtype), jnp.full(4, noise, y0.dtype)])
        tr = sim.simulate(
            hexarotor_plant(params, plane, actuation="wrench"),
            ctrl,
            y0,
            t_final,
            dt,
            control_dt=dt,
            noise_std=nstd,
            key=k,
        )
        A = jnp.stack([A1, A2])
        e_inf = jnp.max(jnp.abs(tr.aux["e"]), axis=1)
        A_inf = jnp.max(jnp.abs(tr.aux["theta"] - A), axis=1)
        ok = (e_inf < tol_e) & (A_inf < tol_A) & tr.valid
        # first index from which ok holds to the end
        bad_idx = jnp.where(~ok, jnp.arange(ok.shape[0]), -1)
        last_bad = jnp.max(bad_idx)
        t_conv = jnp.where(last_bad == ok.shape[0] - 1, jnp.inf, (last_bad + 1) * dt)
        # the true multiplier from the noise-free plant state (the controller saw the noisy reading)
        lam_true = tr.x[:, 15] / jnp.linalg.norm(plane.normal)
        return dict(
            t_conv=t_conv,
            e_final=jnp.mean(e_inf[-n_tail:]),
            A_err_final=jnp.mean(A_inf[-n_tail:]),
            lam_err_final=jnp.mean(jnp.abs(lam_true[-n_tail:] - lam_d)),
            diverged=tr.diverged,
        )

    out = jax.lax.map(
        one, (smp["A1"], smp["A2"], smp["b"], smp["A_hat0"], smp["noise"], keys), batch_size=min(chunk, n)
    )
    return dict(smp, **out)
