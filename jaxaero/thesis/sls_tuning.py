"""Gradient tuning of the slung-load QSFs' LQR weights through closed-loop rollouts.

* the full-system QSF (:func:`tune_lqr_weights`, short horizons);
* the outer-loop QSF on the 10-state model (:func:`tune_outer_lqr_weights`, Section 4.3), and on the full
  16-state plant through the PX4 attitude loop (:func:`evaluate_outer_through_inner`,
  :func:`tune_outer_through_inner`): does a weight tuned on the model transfer?

``jaxaero tune {full,outer,outer-full,outer-through-inner} ...``.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Callable, Mapping, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxaero import trajectories as tr
from jaxaero.studies.montecarlo import Scenario, independent, scaled, uniform

from jaxaero.thesis.sls_mc import nominal_params, sls_sampler, sls_scenario

if TYPE_CHECKING:
    from jaxaero import sim
    from jaxaero.control.px4 import PX4Gains
    from jaxaero.models.sls import SLSParams

LogWeights = Mapping[str, Any]  # the log LQR weights, a dict of arrays (thesis_log_weights' shape)

__all__ = [
    "thesis_log_weights",
    "lqr_weights_from_log",
    "lqr_gain_from_log_weights",
    "hover_input_nominal",
    "tune_lqr_weights",
    "outer_thesis_log_weights",
    "outer_gain_from_log_weights",
    "outer_sampler",
    "outer_scenario",
    "hover_force_nominal",
    "tune_outer_lqr_weights",
    "compare_heldout",
    "outer_px4_controller",
    "outer_full_scenario",
    "outer_full_cost",
    "compare_paired",
    "closed_loop_poles",
    "inner_attitude_poles",
    "evaluate_outer_through_inner",
    "outer_full_report",
    "tune_outer_through_inner",
    "WEIGHT_PARAMS",
    "OUTER_ORDERS",
]

WEIGHT_PARAMS = ("tied", "diag")


def thesis_log_weights(weights: str = "diag") -> dict[str, jax.Array]:
    """``log`` of the Section 3.2.1 LQR weights ``Q = blockdiag(diag(100,100,100,1,1,1) x2, I2, I2)``,
    ``R = 0.1 I4``.

    ``weights="diag"``: ``{"log_q": (16,), "log_r": ()}`` (17 numbers; one of them redundant, since
    ``K`` depends on ``Q / r`` only). ``weights="tied"``: the 10 numbers a symmetric design has --
    ``{"log_q_xy": (6,), "log_q_z": (2,), "log_q_psi": (2,)}``, the ``p_L1`` and ``p_L2`` chains share
    their weights and ``R = 0.1 I4`` stays fixed (the scale is then the ``Q`` level)."""
    if weights not in WEIGHT_PARAMS:
        raise ValueError(f"weights = {weights!r} is invalid: must be one of {WEIGHT_PARAMS}")
    qxy = np.array([100.0, 100, 100, 1, 1, 1])
    if weights == "tied":
        return {"log_q_xy": jnp.log(jnp.asarray(qxy)), "log_q_z": jnp.zeros(2), "log_q_psi": jnp.zeros(2)}
    q = np.concatenate([qxy, qxy, np.ones(4)])
    return {"log_q": jnp.log(jnp.asarray(q)), "log_r": jnp.log(jnp.asarray(0.1))}


def lqr_weights_from_log(theta: LogWeights) -> tuple[jax.Array, jax.Array]:
    """``(diag Q (16,), r)`` of a :func:`thesis_log_weights`-shaped ``theta`` (either parametrisation)."""
    if "log_q" in theta:
        return jnp.exp(theta["log_q"]), jnp.exp(theta["log_r"])
    qxy = jnp.exp(theta["log_q_xy"])
    q = jnp.concatenate([qxy, qxy, jnp.exp(theta["log_q_z"]), jnp.exp(theta["log_q_psi"])])
    return q, jnp.asarray(0.1, q.dtype)


def lqr_gain_from_log_weights(theta: LogWeights) -> jax.Array:
    """QSF gain ``K (4, 16)`` on the Brunovsky chains (6, 6, 2, 2) for ``Q = diag(q)``, ``R = r I4``
    (:func:`lqr_weights_from_log`), by the differentiable CARE (:mod:`jaxaero.control.lqr`)."""
    from jaxaero.control import lqr as L  # noqa: PLC0415

    A, B = L.brunovsky([6, 6, 2, 2])
    q, r = lqr_weights_from_log(theta)
    return L.lqr(A, B, jnp.diag(q), r * jnp.eye(4), eigvals=False)[0]


def hover_input_nominal(params: SLSParams | None = None) -> np.ndarray:
    """``[ (m_Q + m_L + m_C) g, 0, 0, 0 ]``: the full SLS input ``[ubar, tau]`` at hover (Table 3.1)."""
    p = nominal_params() if params is None else params
    return np.array([(p.m_Q + p.m_L + p.m_C) * p.g, 0.0, 0.0, 0.0])


def tune_lqr_weights(
    kind: str = "QSF_1",
    *,
    n_train: int = 16,
    n_test: int = 64,
    t_final: float = 3.0,
    dt: float = 2e-3,
    control_dt: Optional[float] = 1e-2,
    steps: int = 30,
    lr: float = 0.05,
    tracking: bool = False,
    sampler: Callable[[jax.Array], Any] | None = None,
    sampler_kw: Mapping[str, Any] | None = None,
    key: jax.Array | None = None,
    seed: int = 0,
    input_weight: float = 0.0,
    weights: str = "tied",
    grad: str = "forward",
    remat: bool = False,
    max_error: Optional[float] = 10.0,
    log: Callable[[str], Any] | None = None,
) -> dict[str, Any]:
    """Tune the full-SLS QSF's LQR weights by gradient through closed-loop rollouts and the CARE.

    Starts from the thesis weights (:func:`thesis_log_weights` with ``weights``), minimises
    ``mean_t |p_L - p_d|^2 + input_weight mean_t |u - u_hover|^2`` (+1000 if diverged;
    :func:`jaxaero.studies.tuning.tracking_cost`, ``|e(t)|`` clipped at ``max_error`` m) over ``n_train`` sampled SLS scenarios with Adam, and
    evaluates tuned and thesis gains on ``n_test`` held-out scenarios (independent draws).

    ``grad``: ``"forward"`` (default; ``jax.jacfwd`` over the ``dim(theta)`` weights: no stored
    trajectory, compiles in minutes on a 2-core CPU) or ``"reverse"`` (``jax.grad``; ``remat=True``
    checkpoints every control period). ``sampler`` defaults to ``sls_sampler(**sampler_kw)``.

    Returns ``dict(theta, theta0, history, thesis=metrics, tuned=metrics, K_thesis, K_tuned, times)``
    (per-rollout numpy metrics incl. ``cost``; ``times``: wall and CPU seconds of the first optimiser
    step (compile + step), the remaining steps, and the evaluation).
    """
    import time  # noqa: PLC0415

    from jaxaero.studies import tuning  # noqa: PLC0415

    key = jax.random.PRNGKey(seed) if key is None else key
    sampler = sls_sampler(**(sampler_kw or {})) if sampler is None else sampler
    sc = sls_scenario(kind, tracking=tracking, t_final=t_final, dt=dt, control_dt=control_dt, K="sample")
    gains_fn = lambda th: {"K": lqr_gain_from_log_weights(th)}
    u0 = hover_input_nominal()
    cost = lambda sc_, tj, s: tuning.tracking_cost(sc_, tj, input_weight=input_weight, u_ref=u0, max_error=max_error)
    J = tuning.closed_loop_cost(sc, gains_fn, cost, remat=remat)
    k_tr, k_te = jax.random.split(key)
    S_tr, n_tr = tuning.draw_samples(sampler, n_train, k_tr)
    S_te, n_te = tuning.draw_samples(sampler, n_test, k_te)
    th0 = thesis_log_weights(weights)
    th, hist, times = _timed_adam(J, th0, lr, steps, (S_tr, n_tr), grad, log)
    t0, c0 = time.perf_counter(), time.process_time()
    e0 = tuning.evaluate(sc, gains_fn(th0), S_te, n_te, cost)
    e1 = tuning.evaluate(sc, gains_fn(th), S_te, n_te, cost)
    times["evaluate_wall_s"] = time.perf_counter() - t0
    times["evaluate_cpu_s"] = time.process_time() - c0
    q0, r0 = lqr_weights_from_log(th0)
    q1, r1 = lqr_weights_from_log(th)
    return {
        "theta": jax.tree_util.tree_map(np.asarray, th),
        "theta0": jax.tree_util.tree_map(np.asarray, th0),
        "q_tuned": np.asarray(q1),
        "r_tuned": float(r1),
        "q_thesis": np.asarray(q0),
        "r_thesis": float(r0),
        "history": hist,
        "thesis": e0,
        "tuned": e1,
        "K_thesis": np.asarray(gains_fn(th0)["K"]),
        "K_tuned": np.asarray(gains_fn(th)["K"]),
        "times": times,
    }


# ----------------------------------------------------------------------------------------------
# gradient tuning on the outer-loop QSF (10-state model, Section 4.3): cheap enough to finish on a CPU

OUTER_ORDERS = (4, 4, 2)


def outer_thesis_log_weights() -> dict[str, jax.Array]:
    """``log`` of the Section 4.3.3 weights ``Q = blockdiag(10 I4, 10 I4, I2)``, ``R = 0.1 I3``."""
    return {"log_q": jnp.log(jnp.asarray([10.0] * 8 + [1.0] * 2)), "log_r": jnp.log(jnp.asarray(0.1))}


def outer_gain_from_log_weights(theta: LogWeights) -> jax.Array:
    """Outer-loop QSF gain ``K (3, 10)`` on the chains (4, 4, 2) for ``Q = diag(exp(log_q))``,
    ``R = exp(log_r) I3``, by the differentiable CARE; exactly block diagonal (the LQR of decoupled
    chains with diagonal weights is; the mask removes solver rounding and keeps the QSF's step-0 rows
    on their own chains)."""
    from jaxaero.control import lqr as L  # noqa: PLC0415

    A, B = L.brunovsky(list(OUTER_ORDERS))
    K = L.lqr(A, B, jnp.diag(jnp.exp(theta["log_q"])), jnp.exp(theta["log_r"]) * jnp.eye(3), eigvals=False)[0]
    mask = np.zeros((3, 10))
    o = 0
    for i, r in enumerate(OUTER_ORDERS):
        mask[i, o : o + r] = 1.0
        o += r
    return K * jnp.asarray(mask, K.dtype)


def outer_sampler(
    *,
    rel_mass: float = 0.2,
    rel_L: float = 0.1,
    f_e_max: Sequence[float] = (1.0, 1.0, 2.0),
    p0_box: Sequence[float] = (1.0, 1.0, 1.0),
) -> Callable[[jax.Array], dict[str, jax.Array]]:
    """Table 4.1 masses +-``rel_mass``, ``L`` +-``rel_L``, a constant force disturbance in ``+-f_e_max`` N
    and the initial load offset (rest, hanging load) in ``+-p0_box`` m."""
    from jaxaero.models import sls  # noqa: PLC0415

    p = sls.SLSParams.table_4_1()
    fe, pb = np.asarray(f_e_max, float), np.asarray(p0_box, float)
    return independent(
        m_Q=scaled(p.m_Q, rel_mass),
        m_L=scaled(p.m_L, rel_mass),
        L=scaled(p.L, rel_L),
        f_e=uniform(-fe, fe),
        p_L0=uniform(-pb, pb),
    )


def _check_gain_arg(K: Any) -> None:
    if isinstance(K, str) and K != "sample":
        raise ValueError(f"K = {K!r} is invalid: must be None, a (3, 10) gain or 'sample'")


def outer_scenario(
    *, t_final: float = 5.0, dt: float = 2e-3, control_dt: float = 0.02, K: jax.Array | str | None = None
) -> Scenario:
    """Set-point regulation of the 10-state outer-loop model (4.11) by the outer-loop QSF (4.24)-(4.29)
    at 50 Hz (Section 4.3.2), designed on nominal Table 4.1; the plant has the sampled masses, length and
    disturbance. Output: the true load position ``p_Q + L q``. ``K``: None (Section 4.3.3 gain), a
    (3, 10) gain, or ``"sample"`` (read from ``sample["K"]``, for tuning)."""
    from jaxaero.control import qsf  # noqa: PLC0415
    from jaxaero.models import rotations as rot  # noqa: PLC0415
    from jaxaero.models import sls  # noqa: PLC0415

    p = sls.SLSParams.table_4_1()
    O = sls.OUTER
    ref = tr.setpoint([0.0, 0.0, 0.0])
    K0 = qsf.sls_outer_lqr_gain()
    base = qsf.outer_loop_qsf(p, K0)  # concrete build: runs (and caches) the QSFA
    _check_gain_arg(K)
    if isinstance(K, str):  # "sample"
        controller = lambda s: qsf.outer_loop_qsf(p, s["K"]).controller(ref, control_dt)
    else:
        ctrl = base if K is None else qsf.outer_loop_qsf(p, K)
        controller = lambda s: ctrl.controller(ref, control_dt)

    def plant(s):
        pp = dataclasses.replace(p, m_Q=s["m_Q"], m_L=s["m_L"], L=s["L"])
        return lambda t, x, F: sls.outer_dynamics(x, F, pp, s["f_e"])

    def x0(s):
        return jnp.zeros(10, s["p_L0"].dtype).at[O.p_Q].set(s["p_L0"] - s["L"] * jnp.array([0.0, 0.0, 1.0]))

    def output(x):
        return x[O.p_Q] + x[10] * rot.pendulum_q(x[O.alpha], x[O.beta])

    # the true L is carried as an 11th, constant state so the output map sees the sample's length
    def plant_aug(s):
        f = plant(s)
        return lambda t, x, F: jnp.concatenate([f(t, x[:10], F), jnp.zeros(1, x.dtype)])

    def ctrl_aug(s):
        c = controller(s)
        import jaxaero.sim as _sim  # noqa: PLC0415

        return _sim.Controller(init=lambda x: c.init(x[:10]), update=lambda t, y, st: c.update(t, y[:10], st))

    return Scenario(
        name="outer_stab",
        plant=plant_aug,
        controller=ctrl_aug,
        x0=lambda s: jnp.concatenate([x0(s), s["L"][None]]),
        reference=lambda t: ref(t),
        output=output,
        t_final=t_final,
        dt=dt,
        control_dt=control_dt,
        settle_tol=0.05,
    )


def hover_force_nominal() -> np.ndarray:
    """``[0, 0, (m_Q + m_L + m_C) g]``: the outer-loop force at hover (Table 4.1)."""
    from jaxaero.models import sls  # noqa: PLC0415

    p = sls.SLSParams.table_4_1()
    return np.array([0.0, 0.0, (p.m_Q + p.m_L + p.m_C) * p.g])


def tune_outer_lqr_weights(
    *,
    n_train: int = 32,
    n_test: int = 512,
    t_final: float = 5.0,
    dt: float = 2e-3,
    steps: int = 40,
    lr: float = 0.1,
    input_weight: float = 1e-3,
    seed: int = 0,
    log: Callable[[str], Any] | None = None,
) -> dict[str, Any]:
    """Tune the outer-loop QSF's LQR log-weights (10 + 1) by Adam on the closed-loop cost
    ``mean_t |p_L - p_d|^2 + input_weight mean_t |F - F_hover|^2`` through the rollouts and the CARE,
    over ``n_train`` sampled scenarios; evaluate thesis and tuned gains on ``n_test`` held-out ones.

    Returns ``dict(theta, theta0, history, thesis=metrics, tuned=metrics, K_thesis, K_tuned, times)``."""
    import time  # noqa: PLC0415

    import optax  # noqa: PLC0415

    from jaxaero.studies import tuning  # noqa: PLC0415

    key = jax.random.PRNGKey(seed)
    sampler = outer_sampler()
    sc = outer_scenario(t_final=t_final, dt=dt, K="sample")
    gains_fn = lambda th: {"K": outer_gain_from_log_weights(th)}
    F0 = hover_force_nominal()
    cost = lambda sc_, tj, s: tuning.tracking_cost(sc_, tj, input_weight=input_weight, u_ref=F0)
    J = tuning.closed_loop_cost(sc, gains_fn, cost)
    k_tr, k_te = jax.random.split(key)
    S_tr, n_tr = tuning.draw_samples(sampler, n_train, k_tr)
    S_te, n_te = tuning.draw_samples(sampler, n_test, k_te)
    th0 = outer_thesis_log_weights()
    t0 = time.perf_counter()
    cb = None if log is None else (lambda k, th, v: log(f"step {k}: train cost {v:.5f}"))
    th, hist = tuning.optimize(J, th0, optimizer=optax.adam(lr), steps=steps, args=(S_tr, n_tr), callback=cb)
    t_opt = time.perf_counter() - t0
    t0 = time.perf_counter()
    e0 = tuning.evaluate(sc, gains_fn(th0), S_te, n_te, cost)
    e1 = tuning.evaluate(sc, gains_fn(th), S_te, n_te, cost)
    return {
        "theta": jax.tree_util.tree_map(np.asarray, th),
        "theta0": jax.tree_util.tree_map(np.asarray, th0),
        "history": hist,
        "thesis": e0,
        "tuned": e1,
        "K_thesis": np.asarray(gains_fn(th0)["K"]),
        "K_tuned": np.asarray(gains_fn(th)["K"]),
        "times": {"optimize_wall_s": t_opt, "evaluate_wall_s": time.perf_counter() - t0},
    }


def compare_heldout(res: Mapping[str, Any]) -> dict[str, Any]:
    """Held-out comparison of :func:`tune_outer_lqr_weights` / :func:`tune_lqr_weights` results."""
    a, b = res["thesis"], res["tuned"]
    ok = ~a["diverged"] & ~b["diverged"]
    return {
        "n_test": int(len(a["cost"])),
        "cost_thesis_mean": float(np.mean(a["cost"])),
        "cost_tuned_mean": float(np.mean(b["cost"])),
        "cost_reduction_pct": float(100 * (1 - np.mean(b["cost"]) / np.mean(a["cost"]))),
        "better_on_pct": float(100 * np.mean(b["cost"] < a["cost"])),
        "rmse_thesis_median": float(np.median(a["rmse"][ok])),
        "rmse_tuned_median": float(np.median(b["rmse"][ok])),
        "peak_error_thesis_median": float(np.median(a["peak_error"][ok])),
        "peak_error_tuned_median": float(np.median(b["peak_error"][ok])),
        "cost_change_pct_median": float(100 * np.median(b["cost"] / a["cost"] - 1)),
        "peak_input_thesis_median": [float(v) for v in np.median(a["peak_input"], axis=0)],
        "peak_input_tuned_median": [float(v) for v in np.median(b["peak_input"], axis=0)],
        "peak_input_thesis_max": [float(v) for v in np.max(a["peak_input"][ok], axis=0)] if ok.any() else None,
        "peak_input_tuned_max": [float(v) for v in np.max(b["peak_input"][ok], axis=0)] if ok.any() else None,
        "singular_thesis": int(np.sum(a["singular"])),
        "singular_tuned": int(np.sum(b["singular"])),
        "diverged_thesis": int(np.sum(a["diverged"])),
        "diverged_tuned": int(np.sum(b["diverged"])),
    }


# ----------------------------------------------------------------------------------------------
# the outer-loop QSF through the PX4 inner loop on the full 16-state plant (Chapter 4's set-up as a
# distribution): checks whether weights tuned on the 10-state model transfer, and tunes through it


def outer_px4_controller(
    K: ArrayLike,
    *,
    p_design: SLSParams | None = None,
    p_meas: SLSParams | None = None,
    reference: Callable[[jax.Array], jax.Array] | None = None,
    outer_dt: float = 0.02,
    inner_dt: float = 0.004,
    psi_d: float = 0.0,
    gains: PX4Gains | None = None,
) -> sim.Controller:
    """The Chapter 4 cascade (:func:`jaxaero.control.outer_loop.outer_qsf_px4`) with gain ``K`` (3, 10)
    designed on ``p_design`` (default nominal Table 4.1), the full state mapped to the outer state with
    ``p_meas`` (default ``p_design``; the studies pass the sample's true ``L``: the quadrotor's own
    position and velocity are measured), reference ``reference`` (default the origin). ``aux``: the PX4
    loop's diagnostics plus ``setpoint`` (3,), the held outer-loop force ``F``."""
    from jaxaero.control import outer_loop, qsf  # noqa: PLC0415
    from jaxaero.models import sls  # noqa: PLC0415

    pd = sls.SLSParams.table_4_1() if p_design is None else p_design
    ref = tr.setpoint([0.0, 0.0, 0.0]) if reference is None else reference
    return outer_loop.outer_qsf_px4(
        qsf.outer_loop_qsf(pd, K),
        ref,
        params=pd,
        p_meas=p_meas,
        outer_dt=outer_dt,
        inner_dt=inner_dt,
        psi_d=psi_d,
        gains=gains,
    )


def _thrust_axis_error(traj: sim.Trajectory, e: jax.Array, s: Any) -> jax.Array:
    """RMS (over time) angle [rad] between the body thrust axis ``R n3`` and the commanded force ``F``."""
    from jaxaero.models import rotations as rot  # noqa: PLC0415

    R = jax.vmap(rot.euler_to_R)(traj.x[:, 5:8])
    F = traj.aux["setpoint"]
    c = jnp.sum(R[:, :, 2] * F, axis=-1) / jnp.maximum(jnp.linalg.norm(F, axis=-1), 1e-9)
    ang = jnp.arccos(jnp.clip(c, -1.0, 1.0))
    return jnp.sqrt(jnp.mean(ang**2))


def outer_full_scenario(
    *,
    t_final: float = 4.0,
    dt: float = 2e-3,
    outer_dt: float = 0.02,
    inner_dt: float = 0.004,
    K: jax.Array | str | None = None,
    gains: PX4Gains | None = None,
) -> Scenario:
    """:func:`outer_scenario`'s set-point regulation on the *full* 16-state plant (Table 4.1 with its
    drag, the sample's ``m_Q, m_L, L`` and force disturbance ``f_e``) flown through
    :func:`outer_px4_controller` (QSF designed on nominal Table 4.1; the true ``L`` for the state map).
    Same samples (:func:`outer_sampler`) and initial condition (load at ``p_L0``, hanging, rest, level)
    as :func:`outer_scenario`. ``K``: None (Section 4.3.3 gain), (3, 10) or ``"sample"``.
    Extra metrics: ``peak_F_dev`` (3,) = max |F - F_hover| of the commanded force, ``thrust_axis_rms``
    [rad] (:func:`_thrust_axis_error`), ``saturated_frac`` (of the inner steps)."""
    from jaxaero.control import qsf  # noqa: PLC0415
    from jaxaero.models import sls  # noqa: PLC0415

    p = sls.SLSParams.table_4_1()
    ref = tr.setpoint([0.0, 0.0, 0.0])
    qsf.outer_loop_qsf(p, qsf.sls_outer_lqr_gain())  # concrete build: runs (and caches) the QSFA
    meas = lambda s: dataclasses.replace(p, L=s["L"])
    _check_gain_arg(K)
    if isinstance(K, str):  # "sample"
        controller = lambda s: outer_px4_controller(
            s["K"], p_design=p, p_meas=meas(s), reference=ref, outer_dt=outer_dt, inner_dt=inner_dt, gains=gains
        )
    else:
        K0 = qsf.sls_outer_lqr_gain() if K is None else K
        controller = lambda s: outer_px4_controller(
            K0, p_design=p, p_meas=meas(s), reference=ref, outer_dt=outer_dt, inner_dt=inner_dt, gains=gains
        )

    def plant(s):
        pp = dataclasses.replace(p, m_Q=s["m_Q"], m_L=s["m_L"], L=s["L"])
        return lambda t, x, u: sls.full_dynamics(x, u, pp, s["f_e"])

    def x0(s):
        return jnp.zeros(16, s["p_L0"].dtype).at[sls.FULL.p_L].set(s["p_L0"])

    F0 = jnp.asarray(hover_force_nominal())
    extra = {
        "peak_F_dev": lambda tj, e, s: jnp.max(jnp.abs(tj.aux["setpoint"] - F0.astype(tj.x.dtype)), axis=0),
        "thrust_axis_rms": _thrust_axis_error,
        "saturated_frac": lambda tj, e, s: jnp.mean(tj.aux["saturated"].astype(tj.x.dtype)),
    }
    return Scenario(
        name="outer_px4_stab",
        plant=plant,
        controller=controller,
        x0=x0,
        reference=ref,
        output=lambda x: x[sls.FULL.p_L],
        t_final=t_final,
        dt=dt,
        control_dt=inner_dt,
        settle_tol=0.05,
        metrics=extra,
    )


def outer_full_cost(input_weight: float = 1e-3, max_error: Optional[float] = None) -> Callable[..., jax.Array]:
    """The outer-loop tuning's cost on a full-plant rollout: ``mean_t |p_L - p_d|^2 + input_weight
    mean_t |F - F_hover|^2`` (+1000 x the diverged fraction of the horizon), ``F`` the commanded
    outer-loop force (``aux["setpoint"]``, what ``traj.u`` is in :func:`outer_scenario`)."""
    from jaxaero import sim as _sim  # noqa: PLC0415
    from jaxaero.studies import tuning  # noqa: PLC0415

    F0 = hover_force_nominal()

    def cost(sc, tj, s):
        tF = _sim.Trajectory(
            t=tj.t,
            x=tj.x,
            u=tj.aux["setpoint"],
            aux=tj.aux,
            valid=tj.valid,
            x_final=tj.x_final,
            valid_final=tj.valid_final,
        )
        return tuning.tracking_cost(sc, tF, input_weight=input_weight, u_ref=F0, max_error=max_error)

    return cost


def compare_paired(a: Mapping[str, np.ndarray], b: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Thesis (``a``) vs tuned (``b``) per-rollout metrics on the same scenarios: means, medians and the
    paired per-scenario cost change distribution."""
    ok = ~a["diverged"] & ~b["diverged"]
    ratio = b["cost"] / a["cost"]
    out: dict[str, Any] = {
        "n": int(len(a["cost"])),
        "cost_thesis_mean": float(np.mean(a["cost"])),
        "cost_tuned_mean": float(np.mean(b["cost"])),
        "cost_reduction_pct": float(100 * (1 - np.mean(b["cost"]) / np.mean(a["cost"]))),
        "cost_thesis_median": float(np.median(a["cost"])),
        "cost_tuned_median": float(np.median(b["cost"])),
        "better_on_pct": float(100 * np.mean(b["cost"] < a["cost"])),
        "cost_change_pct_p10_p50_p90": [float(100 * (np.percentile(ratio, q) - 1)) for q in (10, 50, 90)],
        "diverged_thesis": int(np.sum(a["diverged"])),
        "diverged_tuned": int(np.sum(b["diverged"])),
        "diverged_thesis_pct": float(100 * np.mean(a["diverged"])),
        "diverged_tuned_pct": float(100 * np.mean(b["diverged"])),
        "singular_thesis": int(np.sum(a["singular"])),
        "singular_tuned": int(np.sum(b["singular"])),
        "n_both_stable": int(np.sum(ok)),
    }
    for m in ("rmse", "peak_error", "thrust_axis_rms", "saturated_frac"):
        if m in a and ok.any():
            out[f"{m}_median"] = [float(np.median(a[m][ok])), float(np.median(b[m][ok]))]
    for m in ("peak_F_dev", "peak_input"):
        if m in a and ok.any():
            out[f"{m}_median"] = [
                [float(v) for v in np.median(a[m][ok], axis=0)],
                [float(v) for v in np.median(b[m][ok], axis=0)],
            ]
    return out


def closed_loop_poles(K: ArrayLike) -> np.ndarray:
    """Eigenvalues of ``A - B K`` on the outer chains (4, 4, 2): the feedback-linearised outer loop."""
    from jaxaero.control import lqr as L  # noqa: PLC0415

    A, B = L.brunovsky(list(OUTER_ORDERS))
    return np.linalg.eigvals(np.asarray(A) - np.asarray(B) @ np.asarray(K))


def inner_attitude_poles(gains: PX4Gains | None = None, J: float = 0.03) -> np.ndarray:
    """Poles of the linearised PX4 roll loop (continuous approximation: P on attitude, PID on rate,
    torque ``S_roll tau_tilde``, inertia ``J``; derivative filter and sampling neglected): states
    ``[phi, omega, integral]`` with ``omega' = S/J (kp (P_att (phi_d - phi) - omega) + ki int - kd omega')``."""
    from jaxaero.control import px4  # noqa: PLC0415

    g = px4.PX4Gains() if gains is None else gains
    S1 = float(px4.QuadRotorChain().scaling()[1])
    P, kp, ki, kd = (float(np.asarray(v)[0]) for v in (g.att_p, g.rate_p, g.rate_i, g.rate_d))
    b = S1 / J
    m = 1.0 + b * kd  # (1 + b kd) omega' = b (kp (P e - omega) + ki int)
    A = np.array(
        [[0.0, 1.0, 0.0], [-b * kp * P / m, -b * kp / m, b * ki / m], [-P, -1.0, 0.0]]
    )  # int' = P (phi_d - phi) - omega (rate error)
    return np.linalg.eigvals(A)


def evaluate_outer_through_inner(
    thetas: Mapping[str, LogWeights],
    *,
    n_test: int = 256,
    seed: int = 0,
    t_final: float = 4.0,
    dt: float = 2e-3,
    input_weight: float = 1e-3,
    model: bool = True,
    chunk: int = 256,
) -> dict[str, Any]:
    """Evaluate outer-loop log-weights (``thetas``: name -> ``outer_thesis_log_weights``-shaped dict) on the
    held-out scenarios of :func:`tune_outer_lqr_weights` (``key = split(PRNGKey(seed))[1]``, the first
    ``n_test`` draws; 256 = exactly its held-out set) on the full plant through the PX4 loop
    (:func:`outer_full_scenario`) and, if ``model``, on the 10-state model (:func:`outer_scenario`).
    Returns ``{"full": {name: metrics}, "model": {name: metrics}, "times": ...}`` (numpy per rollout)."""
    import time  # noqa: PLC0415

    from jaxaero.studies import tuning  # noqa: PLC0415

    _, k_te = jax.random.split(jax.random.PRNGKey(seed))
    S_te, n_te = tuning.draw_samples(outer_sampler(), n_test, k_te)
    out: dict[str, dict[str, Any]] = {"full": {}, "model": {}, "times": {}}
    sc_f = outer_full_scenario(t_final=t_final, dt=dt, K="sample")
    cost_f = outer_full_cost(input_weight)

    def chunked(sc, gains, cost):
        parts = []
        for i in range(0, n_test, chunk):
            sl = jax.tree_util.tree_map(lambda a: a[i : i + chunk], (S_te, n_te))
            parts.append(tuning.evaluate(sc, gains, sl[0], sl[1], cost))
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

    t0 = time.perf_counter()
    for name, th in thetas.items():
        out["full"][name] = chunked(sc_f, {"K": outer_gain_from_log_weights(th)}, cost_f)
    out["times"]["full_wall_s"] = time.perf_counter() - t0
    if model:
        sc_m = outer_scenario(t_final=t_final, K="sample")
        F0 = hover_force_nominal()
        cost_m = lambda sc_, tj, s: tuning.tracking_cost(sc_, tj, input_weight=input_weight, u_ref=F0)
        t0 = time.perf_counter()
        for name, th in thetas.items():
            out["model"][name] = chunked(sc_m, {"K": outer_gain_from_log_weights(th)}, cost_m)
        out["times"]["model_wall_s"] = time.perf_counter() - t0
    return out


def outer_full_report(thetas: Mapping[str, LogWeights], ev: Mapping[str, Any]) -> dict[str, Any]:
    """Summary of :func:`evaluate_outer_through_inner`: weights and outer closed-loop poles per entry of
    ``thetas``, the inner loop's poles, and :func:`compare_paired` of every entry against ``"thesis"`` on
    the full plant (with ``agree_with_model_pct``: per scenario, the model's "tuned is better" equals the
    full plant's) and on the model."""
    rep: dict[str, Any] = {
        "inner_attitude_poles": [[float(z.real), float(z.imag)] for z in inner_attitude_poles()],
        "weights": {},
        "full": {},
        "model": {},
    }
    for name, th in thetas.items():
        ev_p = closed_loop_poles(outer_gain_from_log_weights(th))
        rep["weights"][name] = {
            "q": [float(v) for v in np.exp(np.asarray(th["log_q"]))],
            "r": float(np.exp(th["log_r"])),
            "poles_abs_sorted": [float(v) for v in np.sort(np.abs(ev_p))[::-1]],
            "poles": [[float(z.real), float(z.imag)] for z in ev_p],
        }
    for part in ("full", "model"):
        for name in thetas:
            if name != "thesis" and ev.get(part):
                rep[part][name] = compare_paired(ev[part]["thesis"], ev[part][name])
    for name in thetas:
        if name != "thesis" and ev.get("model"):
            bm = ev["model"][name]["cost"] < ev["model"]["thesis"]["cost"]
            bf = ev["full"][name]["cost"] < ev["full"]["thesis"]["cost"]
            rep["full"][name]["agree_with_model_pct"] = float(100 * np.mean(bm == bf))
    return rep


def tune_outer_through_inner(
    *,
    n_train: int = 8,
    t_final: float = 2.0,
    dt: float = 2e-3,
    grad: str = "forward",
    steps: int = 20,
    lr: float = 0.05,
    input_weight: float = 1e-3,
    seed: int = 0,
    theta0: LogWeights | None = None,
    max_error: Optional[float] = 10.0,
    log: Callable[[str], Any] | None = None,
) -> dict[str, Any]:
    """Tune the outer-loop LQR log-weights (10 + 1) by Adam on :func:`outer_full_cost` through full-plant
    rollouts with the PX4 loop (:func:`outer_full_scenario`), forward mode by default (11 tangents; no
    stored trajectory), from ``theta0`` (default the thesis weights), keeping the best iterate. Training
    scenarios: the first ``n_train`` draws of the outer tuning's training key (``split(PRNGKey(seed))[0]``;
    disjoint from the held-out key). Returns ``dict(theta, theta0, history, times)``."""

    from jaxaero.studies import tuning  # noqa: PLC0415

    k_tr, _ = jax.random.split(jax.random.PRNGKey(seed))
    S_tr, n_tr = tuning.draw_samples(outer_sampler(), n_train, k_tr)
    sc = outer_full_scenario(t_final=t_final, dt=dt, K="sample")
    J = tuning.closed_loop_cost(
        sc, lambda th: {"K": outer_gain_from_log_weights(th)}, outer_full_cost(input_weight, max_error=max_error)
    )
    th0 = outer_thesis_log_weights() if theta0 is None else jax.tree_util.tree_map(jnp.asarray, theta0)
    th, hist, times = _timed_adam(J, th0, lr, steps, (S_tr, n_tr), grad, log)
    return {
        "theta": jax.tree_util.tree_map(np.asarray, th),
        "theta0": jax.tree_util.tree_map(np.asarray, th0),
        "history": hist,
        "times": times,
    }


def _timed_adam(
    J: Callable[..., jax.Array],
    th0: Any,
    lr: float,
    steps: int,
    args: tuple[Any, ...],
    grad: str,
    log: Callable[[str], Any] | None,
) -> tuple[Any, np.ndarray, dict[str, float]]:
    """``tuning.optimize`` with Adam (best iterate kept), logging each step and timing the first step
    (compile) and the whole run: ``(theta, history, times)``."""
    import time  # noqa: PLC0415

    import optax  # noqa: PLC0415

    from jaxaero.studies import tuning  # noqa: PLC0415

    clock = {"t": time.perf_counter(), "c": time.process_time()}
    times: dict[str, float] = {}

    def cb(k: int, th: Any, v: float) -> None:
        if k == 0:
            times["first_step_wall_s"] = time.perf_counter() - clock["t"]
            times["first_step_cpu_s"] = time.process_time() - clock["c"]
        if log is not None:
            log(f"step {k}: train cost {v:.5f}")

    th, hist = tuning.optimize(
        J, th0, optimizer=optax.adam(lr), steps=steps, args=args, callback=cb, grad=grad, keep_best=True
    )
    times["optimize_wall_s"] = time.perf_counter() - clock["t"]
    times["optimize_cpu_s"] = time.process_time() - clock["c"]
    return th, hist, times
