"""Running SITL scenarios on the MJX plant (one at a time, or a batch in one vmapped program) and their
metrics."""

from __future__ import annotations

from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero import sim
from jaxaero.thesis.sitl_control import K_SIGMA_QSF0, _delayed, _design_params, full_qsf_controller
from jaxaero.thesis.sitl_control import integral_preset_ratios, outer_qsf_controller, rotor_fit_design_params
from jaxaero.thesis.sitl_scenarios import SITLScenario, initial_state, make_plant

__all__ = ["run", "run_full_batch", "metrics", "settling_time"]


def run(scn: SITLScenario, key: jax.Array | None = None) -> tuple[sim.Trajectory, jax.Array, dict]:
    """Run a scenario on MJX. Returns ``(traj, xa, info)``: the :class:`jaxaero.sim.Trajectory` (21-state),
    the analytic 16-states ``xa (N, 16)`` and a dict with the plant, reference and controller object."""
    plant = make_plant(scn)
    x0 = initial_state(scn, plant)
    ref = scn.ref()
    if scn.controller == "outer":
        from jaxaero.control import qsf  # noqa: PLC0415

        ctrl_obj, c = outer_qsf_controller(
            ref, plant, scn.outer_dt, scn.inner_dt, K=qsf.sls_outer_lqr_gain(q12=scn.outer_q12)
        )
        cdt = scn.inner_dt
    else:
        ctrl_obj, c0 = full_qsf_controller(scn.controller, ref, scn.outer_dt)
        c = plant.analytic_controller(c0)
        cdt = scn.outer_dt
    noise = None if scn.noise_std is None else scn.noise_std
    key = jax.random.PRNGKey(0) if key is None else key
    fn = jax.jit(
        lambda x0: sim.simulate(
            plant.discrete,
            c,
            x0,
            scn.t_final,
            scn.plant_dt,
            control_dt=cdt,
            noise_std=noise,
            key=key,
            delay_steps=scn.delay_steps,
            u0=jnp.zeros(4).at[0].set(plant.total_mass() * 9.81),
        )
    )
    traj = fn(x0)
    xa = jax.vmap(lambda x: plant.to_analytic(x)[0])(traj.x)
    return traj, xa, dict(plant=plant, reference=ref, controller=ctrl_obj)


def _check_batch(scns: Sequence[SITLScenario]) -> bool:
    """Raise ``ValueError`` unless the scenarios can share one compiled program (one design model, the
    same horizon, rates, rotor constants and drag design); returns whether the design has drag."""
    s0 = scns[0]
    design = s0.controller != "QSF_2"
    for s in scns:
        if s.controller not in ("QSF_0", "QSF_1", "QSF_2") or (s.controller != "QSF_2") != design:
            raise ValueError(f"scenario {s.name!r}: a batch needs one design model (QSF_0/QSF_1 or QSF_2)")
        if (s.t_final, s.plant_dt, s.outer_dt, s.C_D, s.C_R, s.drag_design) != (
            s0.t_final,
            s0.plant_dt,
            s0.outer_dt,
            s0.C_D,
            s0.C_R,
            s0.drag_design,
        ):
            raise ValueError(
                f"scenario {s.name!r}: t_final, rates, rotor constants and drag design must match the batch's"
            )
        if s.integral not in ("thesis", "lqr", "preset"):
            raise ValueError(
                f"scenario {s.name!r}: integral = {s.integral!r} is invalid: must be 'thesis', 'lqr' or 'preset'"
            )
    return design


def _batch_arrays(
    scns: Sequence[SITLScenario], nx: int, K: jax.Array, K_lqr: jax.Array, Ks_lqr: jax.Array, P_preset: np.ndarray
) -> tuple[jax.Array, ...]:
    """What the scenarios of a :func:`run_full_batch` differ in, stacked along the batch axis: gains ``K``,
    ``K_sigma``, the integrator's initial value, wind, figure-8 switch, set point, state-noise std and
    input delay."""

    def gains(s: SITLScenario) -> tuple[jax.Array, jax.Array]:
        if s.controller == "QSF_0" and s.integral == "lqr":
            return K_lqr, Ks_lqr
        return K, jnp.asarray(K_SIGMA_QSF0 if s.controller == "QSF_0" else (0.0,) * 4, float)

    def sigma0(s: SITLScenario) -> np.ndarray:
        # preset from the initial position error at rest (z~(0) = [e(0), 0, ...]; see integral_preset_ratios)
        if s.controller != "QSF_0" or s.integral != "preset" or s.p0 is None:
            return np.zeros(4)
        e0 = np.concatenate([np.asarray(s.p0, float) - np.asarray(s.y_d[:3], float), [0.0]])
        return P_preset * e0

    return (
        jnp.stack([gains(s)[0] for s in scns]),
        jnp.stack([gains(s)[1] for s in scns]),
        jnp.asarray(np.stack([sigma0(s) for s in scns])),
        jnp.stack([jnp.asarray(s.wind, float) for s in scns]),
        jnp.asarray([1.0 if s.reference == "figure8" else 0.0 for s in scns]),
        jnp.stack([jnp.asarray(s.y_d, float) for s in scns]),
        jnp.stack(
            [jnp.broadcast_to(jnp.asarray(0.0 if s.noise_std is None else s.noise_std, float), (nx,)) for s in scns]
        ),
        jnp.asarray([int(s.delay_steps) for s in scns]),
    )


def run_full_batch(
    scns: Sequence[SITLScenario], key: jax.Array | None = None
) -> list[tuple[sim.Trajectory, jax.Array, dict]]:
    """Run full-QSF scenarios that share a design model in one compiled, vmapped program.

    QSF_0 and QSF_1 share the design model with drag (QSF_1 = QSF_0 with ``K_sigma = 0``, exactly: the
    integral states are integrated but multiplied by 0), and differ from each other, and across
    scenarios, only in data: initial state, ``K_sigma``, the integrator's initial value (``"preset"``),
    wind, reference (``ref(t) = s figure8(t) + (1 - s) y_d`` with ``s`` in {0, 1}), state-noise std and
    input delay (a delay buffer as long as the batch's largest delay). QSF_2 (drag-free design) needs a
    batch of its own. All scenarios of a batch must share ``t_final``, the rates and the rotor constants.
    All share the noise key, so noisy scenarios see the same noise sequence.

    Returns a list of ``(traj, xa, info)`` as :func:`run`.
    """
    from jaxaero.control import qsf  # noqa: PLC0415
    from jaxaero.trajectories import figure8_sls  # noqa: PLC0415

    s0 = scns[0]
    design = _check_batch(scns)
    p = _design_params() if s0.drag_design == "table_3_1" else rotor_fit_design_params(make_plant(s0).rotors)
    K = jnp.asarray(qsf.sls_full_lqr_gain())
    K_lqr, Ks_lqr = (jnp.asarray(a) for a in qsf.sls_full_lqr_integral_gain())
    P_preset = integral_preset_ratios(np.asarray(K), K_SIGMA_QSF0)
    qsf.full_system_qsf(p, K, jnp.zeros(4), drag=design)  # concrete QSFA run (cached) before tracing
    plant = make_plant(s0)
    X0 = jnp.stack([initial_state(s, plant) for s in scns])

    KK, KS, SG0, W, S8, YD, NS, DL = _batch_arrays(scns, plant.nx, K, K_lqr, Ks_lqr, P_preset)
    any_noise = any(s.noise_std is not None for s in scns)
    n_delay = max(int(s.delay_steps) for s in scns)
    u0 = jnp.zeros(4).at[0].set(plant.total_mass() * 9.81)
    key = jax.random.PRNGKey(0) if key is None else key

    def one(x0, Kv, ks, sg0, w, s8, yd, ns, dl):
        ctrl = qsf.full_system_qsf(p, Kv, ks, drag=design)
        ref = lambda t: s8 * figure8_sls(t) + (1.0 - s8) * yd  # noqa: E731
        pl = plant.with_wind(w)
        c_qsf = pl.analytic_controller(ctrl.controller(ref, s0.outer_dt))
        c = sim.Controller(lambda x0_: jnp.asarray(sg0, jnp.asarray(x0_).dtype) + c_qsf.init(x0_), c_qsf.update)
        if n_delay > 0:
            c = _delayed(c, dl, n_delay, u0)
        return sim.simulate(
            pl.discrete,
            c,
            x0,
            s0.t_final,
            s0.plant_dt,
            control_dt=s0.outer_dt,
            noise_std=ns if any_noise else None,
            key=key,
            u0=u0,
        )

    trajs = jax.jit(jax.vmap(one))(X0, KK, KS, SG0, W, S8, YD, NS, DL)
    out = []
    for i, s in enumerate(scns):
        tr = jax.tree_util.tree_map(lambda a: a[i], trajs)
        xa = jax.vmap(lambda x: plant.to_analytic(x)[0])(tr.x)
        out.append((tr, xa, dict(plant=plant.with_wind(jnp.asarray(s.wind, float)), reference=s.ref(), scenario=s)))
    return out


def metrics(
    scn: SITLScenario,
    traj: sim.Trajectory,
    xa: jax.Array,
    plant: Any,
    t_steady: float = 5.0,
    tol: float = 0.05,
    lost: float = 50.0,
) -> dict:
    """Metrics of one SITL run (load position ``p_L`` against the reference).

    ``steady`` (3,): mean error over the last ``t_steady`` s [m]; ``steady_max``: max norm there;
    ``settle``: first time after which ``|e| < tol`` [s]; ``overshoot``: largest excursion past the set
    point against the initial error's sign, over the axes that start more than 0.1 m away [m];
    ``peak_rotor``: largest rotor speed [rad/s] (control-rate samples); ``sat_frac``: fraction of control
    periods in which the PX4 output clip [0, 1] was active on some rotor; ``u_max``: largest ``u_bar``;
    ``diverged`` (the rollout's flag, or ``|e| > lost`` m at some sample: the vehicle is lost),
    ``singular`` (the QSF's or the state map's flag at any sample).
    """
    from jaxaero.models.mjx import plant as P  # noqa: PLC0415

    t = np.asarray(traj.t)
    yd = np.asarray(jax.vmap(scn.ref())(traj.t))
    e = np.asarray(xa[:, :3]) - yd[:, :3]
    en = np.linalg.norm(e, axis=1)
    last = t >= t[-1] - t_steady
    sat = np.asarray(jax.vmap(lambda u: P.px4_mix(u, plant.rotors)[1])(traj.u))
    over = 0.0
    if scn.reference == "setpoint":
        for i in range(3):
            if abs(e[0, i]) > 0.1:
                over = max(over, float(np.max(-np.sign(e[0, i]) * e[:, i])))
    aux = traj.aux
    sing = False
    if isinstance(aux, dict):
        if "map_singular" in aux:
            sing |= bool(np.any(np.asarray(aux["map_singular"])))
        inner = aux.get("inner")
        if inner is not None and hasattr(inner, "singular"):
            sing |= bool(np.any(np.asarray(inner.singular)))
    return dict(
        name=scn.name,
        figure=scn.figure,
        controller=scn.controller,
        steady=e[last].mean(axis=0),
        steady_max=float(en[last].max()),
        psi_steady=float(np.mean(np.asarray(xa[last, 7]) - yd[last, 3])),
        settle=settling_time(t, en, tol),
        overshoot=over,
        peak_rotor=float(np.max(np.asarray(traj.x[:, 17:21]))),
        sat_frac=float(np.mean(sat)),
        u_max=float(np.max(np.asarray(traj.u[:, 0]))),
        diverged=bool(traj.diverged) or bool(np.max(en) > lost),
        singular=sing,
    )


def settling_time(t: np.ndarray, err: np.ndarray, tol: float) -> float:
    """First time after which ``|err|`` (N,) stays below ``tol`` (``inf`` if never)."""
    t, err = np.asarray(t), np.abs(np.asarray(err))
    bad = np.nonzero(err > tol)[0]
    if bad.size == 0:
        return float(t[0])
    if bad[-1] == len(t) - 1:
        return float("inf")
    return float(t[bad[-1] + 1])
