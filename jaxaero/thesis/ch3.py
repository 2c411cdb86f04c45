"""Chapter 3 experiments as data: the Section 3.2 QSF studies on the full 16-state SLS.

Each scenario is a :class:`SLSScenario` (plant parameters, disturbance, initial state, reference,
gains, horizon, rates). :func:`run` builds the requested QSF variant from the QSFA and rolls it out with
:func:`jaxaero.sim.simulate`; :func:`metrics` gives the peak, steady-state and RMS output errors.

Variants (Section 3.2): ``QSF_0`` integral action + drag compensation, ``QSF_1`` drag compensation only,
``QSF_2`` neither (designed on the drag-free model). Gains: LQR with ``Q = blockdiag(Q1..Q4)``,
``Q1 = Q2 = diag(100,100,100,1,1,1)``, ``Q3 = Q4 = I2``, ``R = 0.1 I4``. Integral action (QSF_0): by
default ``K`` and ``K_sigma`` come from one LQR on the chains augmented with the integrators
(``integral_design="lqr"``, :func:`jaxaero.control.qsf.sls_full_lqr_integral_gain`, ``q_sigma =
(100, 100, 10, 10)``), because the thesis's ``K_sigma`` on the Section 3.2 ``K`` (``integral_design=
"thesis"``, kept as the ``QSF_0_th`` row of the table) is either very slow or unstable with the sign
convention ``v = y_d^(r) - K z~ - K_sigma sigma``: ``[2, 2, 0.5, 0.5]`` (stabilisation) puts the slowest
closed-loop pole of the 6-chains at -0.08 rad/s (12.5 s), ``[500, 500, 30, 30]`` (tracking) gives
eigenvalues with real part +0.83 (x, y chains) and +0.34 (z, psi chains).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Callable, Optional, Sequence, TypedDict

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxaero import sim, trajectories
from jaxaero.thesis.constants import K_SIGMA_STAB, K_SIGMA_TRACK, QSF_VARIANTS, variant_flags

if TYPE_CHECKING:
    from jaxaero.control.qsf import TrackingQSF
    from jaxaero.models.sls import SLSParams

#: a gain or weight vector: an array, or the thesis's printed numbers as a tuple
Gains = ArrayLike | Sequence[float]
#: ``gains(variant, study) -> (K, K_sigma)`` of :func:`section_3_2_runs`
GainsFn = Callable[[str, "SLSScenario"], tuple[Any, Any]]

__all__ = [
    "SLSScenario",
    "lane_trajectory",
    "stabilization",
    "disturbed_stabilization",
    "tracking",
    "run",
    "metrics",
    "VARIANTS",
    "TABLE_VARIANTS",
    "lti_check",
    "section_3_2_studies",
    "section_3_2_runs",
    "section_3_2_table",
    "markdown_table",
    "integral_weight_sweep",
    "lti_report",
    "scaled_gains",
    "disturbed_equilibrium",
    "scale_sweep",
    "SCALED_GAIN_SET",
]

VARIANTS = QSF_VARIANTS


@dataclasses.dataclass(frozen=True)
class SLSScenario:
    """A closed-loop experiment on the full SLS (all fields are data)."""

    name: str
    x0: Any
    reference: Callable
    t_final: float
    K_sigma: tuple[float, ...] = K_SIGMA_STAB
    f_e: Any = None
    tau_e: Any = None
    dt: float = 1e-3
    control_dt: float = 1e-3
    params: Any = None  # SLSParams of the plant (default Table 3.1)
    integral_design: str = "lqr"  # "lqr": K and K_sigma from one augmented LQR; "thesis": K_sigma as given
    q_sigma: tuple[float, ...] = (100.0, 100.0, 10.0, 10.0)

    def plant_params(self) -> SLSParams:
        """The plant's :class:`~jaxaero.models.sls.SLSParams` (``params``, default Table 3.1)."""
        from jaxaero.models import sls  # noqa: PLC0415

        return sls.SLSParams.table_3_1() if self.params is None else self.params


def _x0(p_L: Gains) -> jax.Array:
    return jnp.zeros(16).at[0:3].set(jnp.asarray(p_L, float))


def stabilization(p_L0: Sequence[float] = (2.0, 2.0, 2.0), t_final: Optional[float] = None) -> SLSScenario:
    """Fig. 3.1-3.3: stabilisation of ``x = 0`` from rest at ``p_L(0)`` (``[2,2,2]`` or ``[-0.5,1.5,0]``)."""
    T = 20.0 if t_final is None else t_final
    return SLSScenario(
        name=f"stabilization from {list(p_L0)}",
        x0=_x0(p_L0),
        reference=trajectories.setpoint([0.0, 0.0, 0.0, 0.0]),
        t_final=T,
    )


def disturbed_stabilization(t_final: Optional[float] = None) -> SLSScenario:
    """Fig. 3.4-3.5: as :func:`stabilization` from ``[2,2,2]`` with ``f_e = [5,5,10] N``, ``tau_e = [1,0,0] N m``."""
    base = stabilization((2.0, 2.0, 2.0), t_final)
    # with the thesis's K_sigma = [2, 2, 0.5, 0.5] the slowest integral pole is -0.08 rad/s (12.5 s): the
    # disturbance is not rejected within the 20 s of Fig. 3.4 (measured: 37 m offset at 20 s); the integral
    # action here is designed with K by the augmented LQR (qsf.sls_full_lqr_integral_gain). Measured
    # (docs/results/ch3.md): that QSF_0 overturns (roll past 90 deg, divergence at ~0.3 s) because the 1 N m
    # roll torque acts on y^(6) like ~3600 m/s^6 against K_1 = 113; softer integrator weights survive but
    # leave tens of metres within 20 s (integral_weight_sweep)
    return dataclasses.replace(
        base,
        name="stabilization with constant disturbance",
        f_e=jnp.array([5.0, 5.0, 10.0]),
        tau_e=jnp.array([1.0, 0.0, 0.0]),
        integral_design="lqr",
    )


def tracking(disturbance: bool = False, t_final: Optional[float] = None) -> SLSScenario:
    """Fig. 3.6-3.11: the figure-8 (3.52) from rest at ``y_d(0)``, optionally with the constant disturbance."""
    T = 40.0 if t_final is None else t_final
    y0 = trajectories.figure8_sls(0.0)
    x0 = _x0(y0[:3]).at[7].set(y0[3])
    # the thesis's K_sigma = [500, 500, 30, 30] destabilises the LQR loop (see qsf.sls_full_lqr_integral_gain):
    # the integral action for tracking comes from the augmented LQR instead
    return SLSScenario(
        name="figure-8 tracking" + (" with disturbance" if disturbance else ""),
        x0=x0,
        reference=trajectories.figure8_sls,
        t_final=T,
        K_sigma=K_SIGMA_TRACK,
        integral_design="lqr",
        f_e=jnp.array([5.0, 5.0, 10.0]) if disturbance else None,
        tau_e=jnp.array([1.0, 0.0, 0.0]) if disturbance else None,
    )


def make_qsf(scn: SLSScenario, variant: str, K: Gains | None = None) -> TrackingQSF:
    """The QSF variant of a scenario (built by the QSFA on the design model)."""
    from jaxaero.control import qsf  # noqa: PLC0415

    if variant not in VARIANTS:
        raise ValueError(f"variant = {variant!r} is invalid: must be one of {VARIANTS}")
    integral, drag = variant_flags(variant)
    K_sigma: Gains | None = scn.K_sigma if integral else None
    if K is None:
        if integral and scn.integral_design == "lqr":
            K, K_sigma = qsf.sls_full_lqr_integral_gain(scn.q_sigma)
        else:
            K = qsf.sls_full_lqr_gain()
    return qsf.full_system_qsf(scn.plant_params(), K, K_sigma, drag=drag)


def plant(scn: SLSScenario) -> Callable[[Any, jax.Array, jax.Array], jax.Array]:
    """Continuous-time plant ``f(t, x, u)`` of the scenario (rotor drag and disturbances included)."""
    from jaxaero.models import sls  # noqa: PLC0415

    p = scn.plant_params()
    return lambda t, x, u: sls.full_dynamics(x, u, p, scn.f_e, scn.tau_e)


def run(scn: SLSScenario, variant: str = "QSF_0", K: Gains | None = None, *, jit: bool = True) -> sim.Trajectory:
    """Roll out ``variant`` on the scenario (RK4 at ``dt``, QSF at ``control_dt`` with zero-order hold)."""
    ctrl = make_qsf(scn, variant, K)
    c = ctrl.controller(scn.reference, scn.control_dt)
    f = plant(scn)
    fn = lambda x0: sim.simulate(f, c, x0, scn.t_final, scn.dt, control_dt=scn.control_dt)
    return (jax.jit(fn) if jit else fn)(jnp.asarray(scn.x0))


def output_error(scn: SLSScenario, traj: sim.Trajectory) -> jax.Array:
    """``y - y_d`` (N, 4) with ``y = [p_L, psi]``."""
    yd = jax.vmap(scn.reference)(traj.t)
    y = jnp.concatenate([traj.x[:, 0:3], traj.x[:, 7:8]], axis=1)
    return y - yd


def metrics(scn: SLSScenario, traj: sim.Trajectory, settle_fraction: float = 0.25) -> dict[str, Any]:
    """Peak |error|, steady-state |error| (mean over the last ``settle_fraction`` of the run) and RMSE,
    per output ``[p_L1, p_L2, p_L3, psi]``; plus the peak and minimum thrust (up to a divergence) and
    whether (and first when) the controller flagged a singular point or the state diverged. Works for
    any controller whose ``aux`` carries ``singular`` (the QSF's :class:`QSFInfo`, the GC's dict)."""
    e = np.asarray(output_error(scn, traj))
    n = e.shape[0]
    tail = e[int((1 - settle_fraction) * n) :]
    valid = np.asarray(traj.valid)
    t = np.asarray(traj.t)
    u = np.asarray(traj.u)[valid]  # inputs up to the divergence (the state is frozen after it)
    aux = traj.aux
    sing = aux.get("singular") if isinstance(aux, dict) else getattr(aux, "singular", None)
    sing = np.zeros(len(t), bool) if sing is None else np.asarray(sing)
    return dict(
        peak=np.abs(e).max(0),
        steady=np.abs(tail).mean(0),
        rmse=np.sqrt((e**2).mean(0)),
        peak_thrust=float(u[:, 0].max()),
        min_thrust=float(u[:, 0].min()),
        singular=bool(np.any(sing)),
        t_singular=float(t[np.argmax(sing)]) if sing.any() else None,
        diverged=bool(traj.diverged),
        # the first invalid sample ends the diverging period; a blow-up in the last period has none
        t_diverged=(
            float(t[np.argmin(valid)])
            if not valid.all()
            else float(2 * t[-1] - t[-2])
            if bool(traj.diverged) and len(t) > 1
            else None
        ),
    )


def lti_check(
    ctrl: TrackingQSF, scn: SLSScenario, t_final: float, dt: float = 1e-3, n_save: int = 50
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Exactness of the linearisation: integrate the *continuous-time* closed loop (the QSF evaluated in
    every RK4 stage, no zero-order hold) and compare ``z~(t)`` with the LTI prediction
    ``expm(A_cl t) z~(0)``.

    One compiled program: the RK4 stages are a ``lax.scan`` (one trace of the QSF), and ``z~(t_k)`` is the
    QSF's own error read-off at the first stage of step ``k`` (the state ``x(t_k)``), so no second QSF
    compile is needed. ``max_abs_error`` is the max over *every* step ``t_k = k dt``, ``k = 0 .. n-1``;
    the returned ``(t, z, z_lti)`` are ``n_save`` of them (from ``t = 0``). Returns
    ``(t, z, z_lti, max_abs_error)``."""
    import scipy.linalg  # noqa: PLC0415

    from jaxaero.models import sls  # noqa: PLC0415

    p = scn.plant_params()
    order = ctrl.ref_order
    if ctrl.K_sigma is not None:
        raise ValueError("lti_check compares the QSF without integral action (K_sigma = None)")
    n = int(round(t_final / dt))
    if n < 1:
        raise ValueError(f"t_final = {t_final} is invalid: must be >= dt = {dt}")

    def f_cl(t, x):
        inf = ctrl.info(x, trajectories.derivatives(scn.reference, t, order))
        return sls.full_dynamics(x, inf.u, p, scn.f_e, scn.tau_e), inf.z

    @jax.jit
    def roll(x0):
        cs = jnp.array([0.0, 0.5, 0.5, 1.0], dtype=x0.dtype)
        ws = jnp.array([1.0, 2.0, 2.0, 1.0], dtype=x0.dtype) / 6.0

        def body(x, k):
            t = k * dt

            def stage(carry, cw):  # the RK4 stages of sim.rk4_step_scan, also returning z~ of each stage
                k_prev, acc = carry
                c, w = cw
                kk, z = f_cl(t + c * dt, x + (c * dt) * k_prev)
                return (kk, acc + w * kk), z

            zero = jnp.zeros_like(x)
            (_, acc), zs = jax.lax.scan(stage, (zero, zero), (cs, ws))
            return x + dt * acc, zs[0]

        _, z = jax.lax.scan(body, x0, jnp.arange(n))
        return z

    z_all = np.asarray(roll(jnp.asarray(scn.x0)))
    A = ctrl.closed_loop_matrix()
    t_all = dt * np.arange(n)
    z_lti_all = np.stack([scipy.linalg.expm(A * t) @ z_all[0] for t in t_all])
    err = float(np.abs(z_all - z_lti_all).max())
    every = max(1, n // n_save)
    return t_all[::every], z_all[::every], z_lti_all[::every], err


#: Controllers of the Section 3.2 table. ``QSF_0``: integral action (``K`` and ``K_sigma`` from one augmented
#: LQR, :func:`jaxaero.control.qsf.sls_full_lqr_integral_gain`) + drag compensation; ``QSF_0_th``: the
#: thesis's ``K_sigma`` (the study's ``SLSScenario.K_sigma``) on the Section 3.2 LQR gain + drag
#: compensation; ``QSF_1``: drag compensation only; ``QSF_2``: neither (drag-free design model).
TABLE_VARIANTS = ("QSF_0", "QSF_0_th", "QSF_1", "QSF_2")


def section_3_2_studies(
    t_stab: Optional[float] = None, t_track: Optional[float] = None
) -> dict[str, list[SLSScenario]]:
    """The five Section 3.2 studies, grouped by reference: ``{"stab": [...], "track": [...]}``."""
    return {
        "stab": [
            stabilization((2.0, 2.0, 2.0), t_stab),
            stabilization((-0.5, 1.5, 0.0), t_stab),
            disturbed_stabilization(t_stab),
        ],
        "track": [tracking(False, t_track), tracking(True, t_track)],
    }


def lane_trajectory(trajs: sim.Trajectory, i: int, n: int) -> sim.Trajectory:
    """Lane ``i`` of a vmapped :class:`jaxaero.sim.Trajectory`, cut to its first ``n`` samples (a lane whose
    horizon is shorter than the batch's); the final state and flag are those at sample ``n`` when the lane
    ran past it."""
    tj = jax.tree_util.tree_map(lambda a: a[i], trajs)
    longer = n < tj.x.shape[0]
    return sim.Trajectory(
        t=tj.t[:n],
        x=tj.x[:n],
        u=tj.u[:n],
        aux=jax.tree_util.tree_map(lambda a: a[:n], tj.aux),
        valid=tj.valid[:n],
        x_final=tj.x[n] if longer else tj.x_final,
        valid_final=tj.valid[n] if longer else tj.valid_final,
    )


def _qsf_lane(p: Any, drag: bool, T: float, dt: float, control_dt: float) -> Callable:
    """One lane of a vmapped batch of QSF runs on the full SLS (2.1): ``one(K, K_sigma, w, x0, f_e, tau_e)``
    simulates the full-system QSF (3.46)-(3.48) with gains ``K, K_sigma`` (designed with or without
    ``drag``) on the reference ``w * figure8_sls(t)`` (``w`` = 1: the figure-8 (3.52), 0: the origin) under
    the constant disturbances ``f_e`` [N], ``tau_e`` [N m], ``T`` s at RK4 step ``dt``, the QSF every
    ``control_dt``."""
    from jaxaero.control import qsf  # noqa: PLC0415
    from jaxaero.models import sls  # noqa: PLC0415

    def one(K, ks, w, x0, fe, te):
        ctrl = qsf.full_system_qsf(p, K, ks, drag=drag)
        ref = lambda t: w * trajectories.figure8_sls(t)  # noqa: E731
        plant_fn = lambda t, x, u: sls.full_dynamics(x, u, p, fe, te)  # noqa: E731
        return sim.simulate(plant_fn, ctrl.controller(ref, control_dt), x0, T, dt, control_dt=control_dt)

    return one


def section_3_2_runs(
    control_dt: float = 0.01,
    dt: float = 1e-3,
    t_stab: Optional[float] = None,
    t_track: Optional[float] = None,
    params: SLSParams | None = None,
    groups: Sequence[str] = ("stab", "track"),
    variants: Sequence[str] = TABLE_VARIANTS,
    progress: Callable[[str], Any] = print,
    gains: GainsFn | None = None,
) -> list[dict[str, Any]]:
    """Roll out every (study, controller) pair of Section 3.2 with one compiled program per design
    model: two compiles in all (one if ``variants`` excludes ``QSF_2``).

    The studies differ only in data: initial state, disturbance, and the reference, ``w * y_d8(t)`` with
    ``w = 1`` for the figure-8 (3.52) and ``w = 0`` for the set point ``x = 0``; the QSF variants designed
    on the same model (``QSF_0``, ``QSF_0_th``, ``QSF_1``) differ only in ``(K, K_sigma)`` (``QSF_1`` has
    ``K_sigma = 0``). So every (variant, study) pair of a design model is one lane of a ``vmap``; all lanes
    run the longest horizon and are cut to their own. ``params``: plant and design model (default
    Table 3.1). ``gains(variant, study) -> (K, K_sigma)`` replaces the default gains (e.g.
    :func:`scaled_gains`; ``K_sigma = 0`` for no integral action). Returns a list of
    ``dict(study=SLSScenario, variant=str, traj=Trajectory)``.
    """
    from jaxaero.control import qsf  # noqa: PLC0415
    from jaxaero.models import sls  # noqa: PLC0415

    for v in variants:
        if v not in TABLE_VARIANTS:
            raise ValueError(f"variant {v!r} is invalid: must be one of {TABLE_VARIANTS}")
    p = sls.SLSParams.table_3_1() if params is None else params
    allg = section_3_2_studies(t_stab, t_track)
    scns = [s for g in groups for s in allg[g]]
    T = max(s.t_final for s in scns)
    K = np.asarray(qsf.sls_full_lqr_gain())
    K0, ks0 = qsf.sls_full_lqr_integral_gain(scns[0].q_sigma)

    def default_gains(v: str, s: SLSScenario) -> tuple[Any, Any]:
        return {
            "QSF_0": (K0, ks0),
            "QSF_0_th": (K, np.asarray(s.K_sigma, float)),
            "QSF_1": (K, np.zeros(4)),
            "QSF_2": (K, np.zeros(4)),
        }[v]

    gains = default_gains if gains is None else gains

    def weight(s):
        if s.reference is trajectories.figure8_sls:
            return 1.0
        ts = jnp.array([0.0, 1.3, 7.1])
        if np.abs(np.asarray(jax.vmap(s.reference)(ts))).max() == 0.0:
            return 0.0
        raise ValueError(f"{s.name}: reference must be the figure-8 (3.52) or the origin set point")

    out = []
    for design in (True, False):
        vs = [v for v in variants if (v != "QSF_2") == design]
        if not vs:
            continue
        qsf.full_system_qsf(p, K, jnp.zeros(4), drag=design)  # concrete QSFA run (cached) before tracing
        lanes = [(v, s) for v in vs for s in scns]
        Ks = jnp.stack([jnp.asarray(gains(v, s)[0]) for v, s in lanes])
        KSs = jnp.stack([jnp.asarray(gains(v, s)[1]) for v, s in lanes])
        W = jnp.asarray([weight(s) for _, s in lanes])
        X0 = jnp.stack([jnp.asarray(s.x0) for _, s in lanes])
        FE = jnp.stack([jnp.zeros(3) if s.f_e is None else jnp.asarray(s.f_e) for _, s in lanes])
        TE = jnp.stack([jnp.zeros(3) if s.tau_e is None else jnp.asarray(s.tau_e) for _, s in lanes])

        one = _qsf_lane(p, design, T, dt, control_dt)
        progress(
            f"{vs} x {len(scns)} studies ({len(lanes)} lanes in one vmap), {T:g} s, "
            f"QSF every {control_dt * 1e3:g} ms, RK4 {dt * 1e3:g} ms ..."
        )
        trajs = jax.jit(jax.vmap(one))(Ks, KSs, W, X0, FE, TE)
        for li, (v, s) in enumerate(lanes):
            n = int(round(s.t_final / control_dt))
            tj = lane_trajectory(trajs, li, n)
            out.append(dict(study=s, variant=v, traj=tj))
    return out


def section_3_2_table(progress: Callable[[str], Any] = print, **runs_kw: Any) -> list[dict[str, Any]]:
    """:func:`metrics` of every (study, controller) of :func:`section_3_2_runs` (called with ``runs_kw`` and
    ``progress``), each row printed as it comes."""
    rows = []
    for r in section_3_2_runs(progress=progress, **runs_kw):
        m = metrics(r["study"], r["traj"])
        m.update(study=r["study"].name, variant=r["variant"])
        rows.append(m)
        progress(
            f"  {m['variant']:7s} {m['study']:42s} peak {np.round(m['peak'], 3)} steady "
            f"{np.round(m['steady'], 4)} rmse {np.round(m['rmse'], 3)} min thrust {m['min_thrust']:.2f} "
            f"singular={m['singular']} diverged={m['diverged']} (t={m['t_diverged']})"
        )
    return rows


def integral_weight_sweep(
    q_sigmas: Sequence[Sequence[float]] = (
        (100, 100, 10, 10),
        (10, 10, 1, 1),
        (1, 1, 0.1, 0.1),
        (0.1, 0.1, 0.01, 0.01),
    ),
    control_dt: float = 0.01,
    dt: float = 2e-3,
    t_final: float = 20.0,
    params: SLSParams | None = None,
) -> list[dict[str, Any]]:
    """QSF_0 with the augmented-LQR integral design for several integrator weights ``q_sigma`` on the two
    disturbed studies (stabilisation from [2,2,2], figure-8), all lanes in one ``vmap``.

    Returns one :func:`metrics` dict per (q_sigma, study) with ``q_sigma``, ``K_sigma``, ``K1`` (the
    p_L1 row of ``K`` on its chain) and ``max_tilt_deg`` (max over the run, up to a divergence, of the
    angle between the thrust axis and the vertical).
    """
    from jaxaero.control import qsf  # noqa: PLC0415
    from jaxaero.models import sls  # noqa: PLC0415

    p = sls.SLSParams.table_3_1() if params is None else params
    g = section_3_2_studies(t_final, t_final)
    scns = [g["stab"][2], g["track"][1]]
    lanes = [(q, s) for q in q_sigmas for s in scns]
    gains = [qsf.sls_full_lqr_integral_gain(q) for q, _ in lanes]
    qsf.full_system_qsf(p, gains[0][0], jnp.zeros(4))  # concrete QSFA run (cached)
    W = jnp.asarray([1.0 if s.reference is trajectories.figure8_sls else 0.0 for _, s in lanes])

    def one(K, ks, w, x0, fe, te):
        c = qsf.full_system_qsf(p, K, ks)
        ref = lambda t: w * trajectories.figure8_sls(t)  # noqa: E731
        f = lambda t, x, u: sls.full_dynamics(x, u, p, fe, te)  # noqa: E731
        return sim.simulate(f, c.controller(ref, control_dt), x0, t_final, dt, control_dt=control_dt)

    trs = jax.jit(jax.vmap(one))(
        jnp.stack([jnp.asarray(k) for k, _ in gains]),
        jnp.stack([jnp.asarray(ks) for _, ks in gains]),
        W,
        jnp.stack([jnp.asarray(s.x0) for _, s in lanes]),
        jnp.stack([jnp.asarray(s.f_e) for _, s in lanes]),
        jnp.stack([jnp.asarray(s.tau_e) for _, s in lanes]),
    )
    rows = []
    for i, ((q, s), (K, ks)) in enumerate(zip(lanes, gains)):
        tj = jax.tree_util.tree_map(lambda a, i=i: a[i], trs)
        m = metrics(s, tj)
        x = np.asarray(tj.x)
        v = np.asarray(tj.valid)
        k = int(np.argmin(v)) if not v.all() else len(v)
        m.update(
            study=s.name,
            q_sigma=q,
            K_sigma=np.asarray(ks),
            K1=np.asarray(K)[0, :6],
            max_tilt_deg=float(np.degrees(np.arccos(np.clip(np.cos(x[:k, 5]) * np.cos(x[:k, 6]), -1, 1))).max()),
        )
        rows.append(m)
    return rows


# ------------------------------------------------------------------------------------------------
# The Section 3.2 disturbance with faster x/y chains (docs/results/ch3.md, "What it takes")


class _ScaledGainSet(TypedDict):
    scale: float  # pole scaling of the p_L1 / p_L2 6-chains
    K_sigma: tuple[float, ...]  # integral gains before scaling


#: The gain set found for the disturbed studies: the printed Section 3.2 LQR design with the poles of
#: the p_L1 / p_L2 6-chains doubled (:func:`jaxaero.control.qsf.sls_full_time_scaled_gain`), integral
#: gains twice the printed stabilisation ``K_sigma`` (``[4, 4, 1, 1]`` before scaling: slowest pole of
#: the x/y loops -0.61 rad/s, of p_L3 / psi -0.45 rad/s, against -0.16 and -0.21 with the printed
#: ``[2, 2, 0.5, 0.5]`` scaled the same way).
SCALED_GAIN_SET: _ScaledGainSet = dict(scale=2.0, K_sigma=(4.0, 4.0, 1.0, 1.0))


def scaled_gains(
    scale: float = SCALED_GAIN_SET["scale"], K_sigma: Sequence[float] = SCALED_GAIN_SET["K_sigma"]
) -> GainsFn:
    """``gains(variant, study) -> (K, K_sigma)`` for :func:`section_3_2_runs` with the time-scaled
    Section 3.2 design (:func:`jaxaero.control.qsf.sls_full_time_scaled_gain`): ``QSF_0`` the scaled ``K``
    with ``K_sigma`` (scaled with the chains); ``QSF_0_th`` the scaled ``K`` with the study's printed
    ``K_sigma`` scaled the same way (``[2, 2, 0.5, 0.5]`` / ``[500, 500, 30, 30]``); ``QSF_1``, ``QSF_2``
    the scaled ``K`` without integral action."""
    from jaxaero.control import qsf  # noqa: PLC0415

    K, ks = qsf.sls_full_time_scaled_gain(scale, K_sigma)

    def gains(v: str, s: SLSScenario) -> tuple[Any, Any]:
        if v == "QSF_0":
            return K, ks
        if v == "QSF_0_th":
            return qsf.sls_full_time_scaled_gain(scale, s.K_sigma)
        return K, np.zeros(4)

    return gains


def disturbed_equilibrium(
    K: Gains,
    f_e: Gains = (5.0, 5.0, 10.0),
    tau_e: Gains = (1.0, 0.0, 0.0),
    params: SLSParams | None = None,
    drag: bool = True,
    iterations: int = 8,
) -> dict[str, Any]:
    """Steady state of the QSF without integral action (QSF_1, or QSF_2 with ``drag=False``) under a
    constant disturbance, for the set point ``y_d = 0``: the prediction of the error chains.

    At an equilibrium the SLS is at rest with the cable vertical, the thrust axis balancing
    ``M g n3 - f_e`` (``f_e`` acts on the quadrotor as ``-f_e``, (2.16a)) and the body torque equal to
    ``tau_e`` (no drag at rest), so the state is fixed by the physics up to the position offset ``e``
    and the yaw ``psi``. The QSF's error chains satisfy ``(A_c - B_c K) z~ + w = 0`` there, ``w`` the
    disturbance's entry into the chains at that state (it enters ``y3''`` as ``-f_e3 / M``, ``y1^(4)``,
    ``y2^(4)`` through the tilt and ``y1^(6)``, ``y2^(6)`` through the torque); equivalently the QSF's
    input at that state equals the equilibrium input. This solves the latter for ``(e, psi)`` by Newton's
    method with a finite-difference Jacobian (the offsets enter almost linearly), one compile of the
    QSF. Returns ``dict(e=(3,), psi, u_eq=(4,), x_eq=(16,), tilt_deg, residual)``.
    """
    from jaxaero.control import qsf  # noqa: PLC0415
    from jaxaero.models import rotations, sls  # noqa: PLC0415

    p = sls.SLSParams.table_3_1() if params is None else params
    ctrl = qsf.full_system_qsf(p, K, None, drag=drag)
    f_e, tau_e = np.asarray(f_e, float), np.asarray(tau_e, float)
    M = float(p.m_Q + p.m_L + p.m_C)
    b = np.array([0.0, 0.0, M * float(p.g)]) - f_e
    ubar = float(np.linalg.norm(b))
    r3 = b / ubar  # R n3 at the equilibrium
    u_eq = np.concatenate([[ubar], tau_e])
    yd = jnp.zeros((4, ctrl.ref_order + 1))

    def state(w):  # w = (e1, e2, e3, psi)
        c, s_ = np.cos(w[3]), np.sin(w[3])
        r = (
            np.array([[c, s_, 0.0], [-s_, c, 0.0], [0.0, 0.0, 1.0]]) @ r3
        )  # Rz(psi)^T R n3 = [c_phi s_th, -s_phi, c_phi c_th]
        x = np.zeros(16)
        x[0:3] = w[0:3]
        x[5], x[6], x[7] = np.arcsin(-r[1]), np.arctan2(r[0], r[2]), w[3]
        return x

    u_of = jax.jit(lambda x: ctrl.info(x, yd).u)
    res = lambda w: np.asarray(u_of(jnp.asarray(state(w)))) - u_eq  # noqa: E731
    w = np.zeros(4)
    for _ in range(iterations):
        r0 = res(w)
        J = np.stack([(res(w + h * np.eye(4)[k]) - r0) / h for k, h in enumerate((1e-3, 1e-3, 1e-4, 1e-6))], 1)
        w = w - np.linalg.solve(J, r0)
    x_eq = state(w)
    R = np.asarray(rotations.euler_to_R(jnp.asarray(x_eq[5:8])))
    return dict(
        e=w[0:3],
        psi=float(w[3]),
        u_eq=u_eq,
        x_eq=x_eq,
        residual=float(np.abs(res(w)).max()),
        tilt_deg=float(np.degrees(np.arccos(np.clip(R[2, 2], -1.0, 1.0)))),
    )


def scale_sweep(
    scales: Sequence[float] = (1.0, 1.5, 1.75, 2.0, 2.25, 2.5),
    K_sigma: Sequence[float] = SCALED_GAIN_SET["K_sigma"],
    control_dt: float = 0.01,
    dt: float = 5e-3,
    t_stab: float = 20.0,
    t_track: float = 40.0,
    params: SLSParams | None = None,
    progress: Callable[[str], Any] = print,
) -> list[dict[str, Any]]:
    """QSF_0 (scaled ``K`` and ``K_sigma``) and QSF_1 (scaled ``K``) of :func:`scaled_gains` for several
    ``scale`` on the two disturbed studies (stabilisation from [2, 2, 2], figure-8), every lane of one
    ``vmap`` (one compile). Returns one :func:`metrics` dict per (scale, variant, study) with ``scale``,
    ``variant``, ``study`` and ``max_tilt_deg`` (up to a divergence)."""
    from jaxaero.control import qsf  # noqa: PLC0415
    from jaxaero.models import sls  # noqa: PLC0415

    p = sls.SLSParams.table_3_1() if params is None else params
    scns = [disturbed_stabilization(t_stab), tracking(True, t_track)]
    lanes = []
    for sc in scales:
        K, ks = qsf.sls_full_time_scaled_gain(sc, K_sigma)
        lanes += [(sc, "QSF_0", K, ks, s) for s in scns] + [(sc, "QSF_1", K, np.zeros(4), s) for s in scns]
    T = max(s.t_final for s in scns)
    qsf.full_system_qsf(p, lanes[0][2], jnp.zeros(4))  # concrete QSFA run (cached)

    one = _qsf_lane(p, True, T, dt, control_dt)
    progress(
        f"{len(lanes)} lanes (scales {list(scales)}), {T:g} s, QSF every {control_dt * 1e3:g} ms, "
        f"RK4 {dt * 1e3:g} ms ..."
    )
    st = lambda k: jnp.stack([jnp.asarray(l[k], float) for l in lanes])  # noqa: E731
    trs = jax.jit(jax.vmap(one))(
        st(2),
        st(3),
        jnp.asarray([float(l[4].reference is trajectories.figure8_sls) for l in lanes]),
        jnp.stack([jnp.asarray(l[4].x0) for l in lanes]),
        jnp.stack([jnp.asarray(l[4].f_e) for l in lanes]),
        jnp.stack([jnp.asarray(l[4].tau_e) for l in lanes]),
    )
    rows = []
    for i, (sc, v, _, _, s) in enumerate(lanes):
        n = int(round(s.t_final / control_dt))
        tj = lane_trajectory(trs, i, n)
        m = metrics(s, tj)
        x = np.asarray(tj.x)
        ok = np.asarray(tj.valid)
        k = int(np.argmin(ok)) if not ok.all() else len(ok)
        m.update(
            scale=sc,
            variant=v,
            study=s.name,
            max_tilt_deg=float(np.degrees(np.arccos(np.clip(np.cos(x[:k, 5]) * np.cos(x[:k, 6]), -1, 1))).max()),
        )
        rows.append(m)
    return rows


def markdown_table(rows: list[dict[str, Any]], study: str) -> str:
    """One markdown table (peak, steady-state, RMS error of ``p_L1, p_L2, p_L3, psi`` per controller) of
    the :func:`metrics` rows (with ``study`` and ``variant`` keys) of one study."""
    f = lambda a: " / ".join(f"{v:.3g}" for v in a)  # noqa: E731
    out = [
        "| controller | peak abs error p_L1 / p_L2 / p_L3 [m] / psi [rad] | steady-state (last 25 %) | RMSE | "
        "thrust min..max [N] | notes |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r["study"] != study:
            continue
        notes = []
        if r["diverged"]:
            notes.append(f"diverged at {r['t_diverged']:.2f} s (errors after it frozen)")
        if r["singular"]:
            notes.append(f"singular flag from {r['t_singular']:.2f} s")
        out.append(
            f"| {r['variant']} | {f(r['peak'])} | {f(r['steady'])} | {f(r['rmse'])} | "
            f"{r['min_thrust']:.1f}..{r['peak_thrust']:.1f} | {'; '.join(notes)} |"
        )
    return "\n".join(out)


def lti_report(t_final: float = 10.0, dt: float = 1e-3, progress: Callable[[str], Any] = print) -> list[dict[str, Any]]:
    """The exactness check: :func:`lti_check` of QSF_1 (drag-compensating design on the Table 3.1
    plant with drag, no integral, no disturbance) for the stabilisation from ``p_L(0) = [2, 2, 2]`` and
    the figure-8 (3.52), RK4 at ``dt`` over ``t_final``. Returns one dict per case with ``max_err``
    (max over the saved samples of ``|z~ - expm(A_cl t) z~(0)|``), ``z0_max``, the error at the saved
    times (``t``, ``err_t``) and the CPU / wall seconds of the case (compile included)."""
    import time  # noqa: PLC0415

    ctrl = make_qsf(stabilization((2.0, 2.0, 2.0), t_final), "QSF_1")
    rows = []
    for scn in (stabilization((2.0, 2.0, 2.0), t_final), tracking(False, t_final)):
        c0, w0 = time.process_time(), time.perf_counter()
        ts, z, z_lti, err = lti_check(ctrl, scn, t_final, dt, n_save=100)
        e_t = np.abs(z - z_lti).max(1)
        rows.append(
            dict(
                name=scn.name,
                max_err=err,
                z0_max=float(np.abs(z_lti[0]).max()),
                t=ts,
                err_t=e_t,
                cpu_s=time.process_time() - c0,
                wall_s=time.perf_counter() - w0,
            )
        )
        k = [int(np.searchsorted(ts, f * t_final)) - 1 for f in (0.1, 0.5, 1.0)]
        progress(
            f"{scn.name}: max |z~ - LTI| = {err:.3g} over {t_final:g} s (RK4 {dt * 1e3:g} ms); "
            f"at t = {', '.join(f'{ts[i]:g} s: {e_t[i]:.2g}' for i in k)}; "
            f"{rows[-1]['cpu_s']:.0f} s CPU, {rows[-1]['wall_s']:.0f} s wall"
        )
    return rows
