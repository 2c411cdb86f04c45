"""The issue-8 SLS robustness studies: QSF_0/1/2 and the GC over random scenarios (Section 3.2 as distributions).

Scenario (per sample): the full 16-state SLS plant ``jaxaero.models.sls.full_dynamics`` with Table 3.1
parameters perturbed -- quadrotor mass ``m_Q``, load mass ``m_L``, rod length ``L`` (relative uniform),
all drag coefficients ``D, A, B`` scaled by one uniform factor -- a constant disturbance ``f_e``,
``tau_e`` (2.16) drawn uniformly in a box, and the initial load position drawn around the reference's
start (rest, hanging load, level). The controllers are designed once on the *nominal* Table 3.1 model
(so every sample is a model mismatch) and see the true state (optionally with sensor noise):

* ``QSF_0``, ``QSF_1``, ``QSF_2``: :func:`jaxaero.control.qsf.full_system_qsf` designed on Table 3.1
  (rod included), integral + drag / drag / neither, with the Section 3.2.1 LQR gain
  (``Q = blockdiag(diag(100,100,100,1,1,1) x2, I2, I2)``, ``R = 0.1 I4``); QSF_0's integral action from
  the augmented LQR by default (:func:`qsf_gains`; the thesis's ``K_sigma`` with ``integral="thesis"``);
* ``GC``: the geometric controller of [3] with the gains of ``jaxaero.thesis.ch3_gc``.

The output is the load position ``p_L``; metrics are those of :mod:`jaxaero.studies.montecarlo`
(errors in m, settling to ``settle_tol`` m), ``singular`` from the controllers' own flags.

Command line (``python -m jaxaero.thesis.sls_studies -h``)::

    python -m jaxaero.thesis.sls_studies mc --n 10000 --out DIR [--control-dt 0.01] [--kinds QSF_0,GC] ...
    python -m jaxaero.thesis.sls_studies rate --kind QSF_0 --n 64 --t-final 20     # mc_sls_rollouts_per_s
    python -m jaxaero.thesis.sls_studies tune-outer --n-train 16 --n-test 256 --steps 30
    python -m jaxaero.thesis.sls_studies tune-full --kind QSF_1 --n-train 8 --t-final 3 --control-dt 0.01
    python -m jaxaero.thesis.sls_studies identify [--noise 0.01]
    python -m jaxaero.thesis.sls_studies outer-full --tuned tuned=OUT.json --n-test 1024   # through the PX4 loop
    python -m jaxaero.thesis.sls_studies tune-outer-full --n-train 8 --t-final 2 --steps 20

``mc`` is chunked and resumable (:func:`run_study`): rerun the same command after an interruption.
Results of these commands: ``docs/results/studies.md``.
"""

from __future__ import annotations

import dataclasses
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero import trajectories as tr
from jaxaero.studies.montecarlo import Scenario, independent, scaled, uniform

__all__ = ["CONTROLLERS", "K_SIGMA_STAB", "K_SIGMA_TRACK", "nominal_params", "design_params", "qsf_gains", "make_controller",
           "sls_scenario", "sls_sampler", "perturbed_params", "identify_params", "thesis_log_weights",
           "lqr_weights_from_log", "lqr_gain_from_log_weights", "hover_input_nominal", "tune_lqr_weights",
           "outer_px4_controller", "outer_full_scenario", "outer_full_cost", "compare_paired",
           "closed_loop_poles", "inner_attitude_poles", "evaluate_outer_through_inner", "outer_full_report",
           "tune_outer_through_inner"]

CONTROLLERS = ("QSF_0", "QSF_1", "QSF_2", "GC")
K_SIGMA_STAB = (2.0, 2.0, 0.5, 0.5)          # Section 3.2.1
K_SIGMA_TRACK = (500.0, 500.0, 30.0, 30.0)   # Section 3.2.2


def nominal_params():
    """Table 3.1 (the nominal plant, rod mass included; samples perturb it)."""
    from jaxaero.models import sls  # noqa: PLC0415

    return sls.SLSParams.table_3_1()


def design_params(p=None):
    """The QSF design model: ``p`` itself (default Table 3.1), rod mass included.

    :func:`jaxaero.control.qsf.full_system_qsf` handles ``m_C > 0`` (it tracks the centre of
    oscillation shifted onto ``p_L`` at hover, the flat output of the rod model), so the study designs on
    the same nominal model as ``jaxaero.thesis.ch3``; every sample's perturbed plant is a mismatch."""
    return nominal_params() if p is None else p


def perturbed_params(p, s):
    """``p`` with the sampled ``m_Q, m_L, L`` and drag scale ``drag`` (multiplies D, A, B)."""
    return dataclasses.replace(p, m_Q=s["m_Q"], m_L=s["m_L"], L=s["L"], D=s["drag"] * jnp.asarray(p.D),
                               A=s["drag"] * jnp.asarray(p.A), B=s["drag"] * jnp.asarray(p.B))


INTEGRAL_DESIGNS = ("lqr", "thesis", "scaled")


def qsf_gains(kind: str, tracking: bool = False, integral: str = "lqr"):
    """``(K (4, 16), K_sigma (4,) or None)`` of ``kind`` in ``QSF_0/1/2``.

    QSF_1 and QSF_2: the Section 3.2.1 LQR gain, no integral action. QSF_0: ``integral="lqr"`` (default)
    designs ``K`` and ``K_sigma`` by one augmented LQR (``qsf.sls_full_lqr_integral_gain``, as
    ``jaxaero.thesis.ch3`` does for the disturbed and tracking studies: the thesis's ``K_sigma`` either
    rejects a constant disturbance with a 12.5 s time constant, [2, 2, 0.5, 0.5], or destabilises the loop,
    [500, 500, 30, 30]); ``integral="thesis"`` uses the Section 3.2.1 LQR gain with the thesis's
    ``K_sigma`` (:data:`K_SIGMA_STAB` / :data:`K_SIGMA_TRACK`). ``integral="scaled"``: every QSF uses the
    time-scaled Section 3.2 design of ``jaxaero.thesis.ch3.SCALED_GAIN_SET`` (x/y poles x 2,
    ``qsf.sls_full_time_scaled_gain``; QSF_0 with the scaled ``K_sigma = [4, 4, 1, 1]``), the weakest change
    found under which QSF_0 rejects the Section 3.2 disturbance (docs/results/ch3.md)."""
    from jaxaero.control import qsf  # noqa: PLC0415

    if integral not in INTEGRAL_DESIGNS:
        raise ValueError(f"integral = {integral!r} is invalid: must be one of {INTEGRAL_DESIGNS}")
    if integral == "scaled":
        from jaxaero.thesis.ch3 import SCALED_GAIN_SET  # noqa: PLC0415

        K, ks = qsf.sls_full_time_scaled_gain(SCALED_GAIN_SET["scale"], SCALED_GAIN_SET["K_sigma"])
        return (K, np.asarray(ks)) if kind == "QSF_0" else (K, None)
    if kind != "QSF_0":
        return qsf.sls_full_lqr_gain(), None
    if integral == "lqr":
        K, ks = qsf.sls_full_lqr_integral_gain()
        return K, ks
    return qsf.sls_full_lqr_gain(), np.asarray(K_SIGMA_TRACK if tracking else K_SIGMA_STAB)


#: how a study evaluates its closed loops: ``xla``; ``c``: the QSF in generated C inside the XLA loop
#: (``TrackingQSF.compiled``); ``c-period``: every control period (controller, plant, RK4 steps) in
#: generated C with the sample's parameters as inputs (``sim.simulate(backend="c")``, GC included)
BACKENDS = ("xla", "c", "c-period")


def make_controller(kind: str, reference, control_dt: float, tracking: bool = False, params=None, K=None,
                    integral: str = "lqr", gains=None, backend: str = "xla", dtype=None):
    """The ``sim.Controller`` of ``kind`` in :data:`CONTROLLERS`, designed on ``params`` (Table 3.1).

    The QSFs are built on :func:`design_params` of ``params`` with the gains of :func:`qsf_gains`; the
    GC's model uses ``m_Q, m_L, L, J`` only (``jaxaero.thesis.ch3_gc.gc_model``). ``K`` (4, 16)
    overrides the LQR gain (e.g. a tuned one; QSF_0 keeps its ``K_sigma``). ``gains``: precomputed
    :func:`qsf_gains` (they are solved with numpy, so a controller built under a trace -- a traced ``K``
    for tuning -- needs them computed outside it).

    ``backend="c"``: the QSF's evaluation is generated C (:meth:`jaxaero.control.qsf.TrackingQSF.compiled`,
    for ``dtype``, default JAX's default float); the same controller to rounding, 4-10x faster on a CPU
    (the GC stays XLA). ``"c-period"`` returns the plain controller: :func:`sls_scenario` then has
    ``sim.simulate`` compile each whole control period, GC included.
    """
    p = nominal_params() if params is None else params
    if kind not in CONTROLLERS:
        raise ValueError(f"kind = {kind!r} is invalid: must be one of {CONTROLLERS}")
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r} is invalid: must be one of {BACKENDS}")
    if kind == "GC":
        from jaxaero.control import geometric as G  # noqa: PLC0415
        from jaxaero.thesis import ch3_gc  # noqa: PLC0415

        return G.sls_geometric_controller(ch3_gc.gc_model(p), ch3_gc.gc_gains(params=p), reference)
    from jaxaero.control import qsf  # noqa: PLC0415

    K0, ks = qsf_gains(kind, tracking, integral) if gains is None else gains
    K = K0 if K is None else K
    variant = int(kind[-1])
    ctrl = qsf.full_system_qsf(design_params(p), K, ks, drag=variant in (0, 1))
    if backend == "c":
        ctrl = ctrl.compiled(dtype)
    return ctrl.controller(reference, control_dt)   # "c-period": the scenario compiles the whole period


def sls_scenario(kind: str, *, tracking: bool = False, t_final: float = 20.0, dt: float = 1e-3,
                 control_dt: Optional[float] = None, noise: bool = False, settle_tol: float = 0.05,
                 params=None, K=None, integral: str = "lqr", backend: str = "xla", dtype=None) -> Scenario:
    """The Monte-Carlo scenario for controller ``kind``: set point ``x = 0`` (``tracking=False``, the
    stabilisation of Section 3.2.1 from random initial load positions) or the figure-8 (3.52).

    ``K``: None (the Section 3.2.1 LQR gain), a (4, 16) gain, or ``"sample"``: the QSF gain is read
    from ``sample["K"]`` (for :func:`tune_lqr_weights`)."""
    from jaxaero.models import sls  # noqa: PLC0415

    if isinstance(K, str) and backend != "xla":
        raise ValueError("backend must be 'xla' when K = 'sample' (the gain is traced)")
    p = nominal_params() if params is None else params
    reference = tr.figure8_sls if tracking else tr.setpoint([0.0, 0.0, 0.0, 0.0])
    cdt = dt if control_dt is None else control_dt
    if isinstance(K, str) and K == "sample":
        # gains from the sample (tuning): the QSF is rebuilt around a traced K; building it once here
        # with a concrete gain runs the QSFA (which needs concrete values) and fills its cache
        make_controller(kind, reference, cdt, tracking, p, None, integral)
        g0 = qsf_gains(kind, tracking, integral)
        controller = lambda s: make_controller(kind, reference, cdt, tracking, p, s["K"], integral, g0)
    else:
        ctrl = make_controller(kind, reference, cdt, tracking, p, K, integral,
                               backend="c" if backend == "c" else "xla", dtype=dtype)
        controller = lambda s: ctrl
    L = sls.FULL

    def plant(s):
        pp = perturbed_params(p, s)
        return lambda t, x, u: sls.full_dynamics(x, u, pp, s["f_e"], s["tau_e"])

    def x0(s):
        start = reference(jnp.asarray(0.0, s["p_L0"].dtype))[:3]
        return jnp.zeros(16, s["p_L0"].dtype).at[L.p_L].set(start + s["p_L0"])

    return Scenario(name=f"sls_{'fig8' if tracking else 'stab'}_{kind}", plant=plant,
                    controller=controller, x0=x0, reference=lambda t: reference(t)[:3],
                    output=lambda x: x[L.p_L], t_final=t_final, dt=dt, control_dt=control_dt,
                    noise_std=(lambda s: s["noise"]) if noise else None, settle_tol=settle_tol,
                    max_abs_state=1e4, backend="c" if backend == "c-period" else "xla")


def sls_sampler(*, rel_mass: float = 0.2, rel_L: float = 0.1, drag_range=(0.5, 1.5),
                f_e_max=(5.0, 5.0, 10.0), tau_e_max=(1.0, 0.2, 0.2), p0_box=(2.0, 2.0, 2.0),
                noise_std: float = 0.0):
    """Independent uniform uncertainty around Table 3.1 (defaults: masses +-20 %, L +-10 %, drag x0.5-1.5,
    disturbance up to the Section 3.2.1 magnitudes ``f_e = [5, 5, 10] N``, ``tau_e`` up to 1 N m about
    x; initial load offset in ``+-p0_box`` m)."""
    p = nominal_params()
    fe, te, pb = (np.asarray(v, float) for v in (f_e_max, tau_e_max, p0_box))
    for name, v in (("f_e_max", fe), ("tau_e_max", te), ("p0_box", pb)):
        if v.shape != (3,) or not np.all(np.isfinite(v) & (v >= 0)):
            raise ValueError(f"sls_sampler: {name} = {v.tolist()} is invalid: must be 3 finite values >= 0")
    d = np.asarray(drag_range, float)
    if d.shape != (2,) or not (np.all(np.isfinite(d)) and 0 <= d[0] <= d[1]):
        raise ValueError(f"sls_sampler: drag_range = {d.tolist()} is invalid: must be (lo, hi) with 0 <= lo <= hi")
    for name, v in (("rel_mass", rel_mass), ("rel_L", rel_L)):
        if not 0 <= v < 1:
            raise ValueError(f"sls_sampler: {name} = {v} is invalid: must be in [0, 1)")
    if not (np.isfinite(noise_std) and noise_std >= 0):
        raise ValueError(f"sls_sampler: noise_std = {noise_std} is invalid: must be >= 0")
    return independent(m_Q=scaled(p.m_Q, rel_mass), m_L=scaled(p.m_L, rel_mass), L=scaled(p.L, rel_L),
                       drag=uniform(*drag_range), f_e=uniform(-fe, fe), tau_e=uniform(-te, te),
                       p_L0=uniform(-pb, pb), noise=jnp.full(16, noise_std))


def identify_params(ts, xs, us, *, params=None, f_e=None, tau_e=None, steps: int = 60,
                    method: str = "one_step", optimizer="lbfgs"):
    """Identify ``m_Q``, ``m_L`` and the drag scale (multiplying Table 3.1's ``D, A, B``) from a recorded
    full-state trajectory by gradient (:func:`jaxaero.studies.tuning.identify` on
    ``sls.full_dynamics``; log-parameters, L-BFGS by default -- the split of the total mass between
    quadrotor and load is weakly conditioned and Adam crawls along it). ``L``, ``m_C``, ``J`` are known.

    Args:
      ts (N,), xs (N, 16), us (N, 4): the record (inputs held between samples, e.g. a ``Trajectory``).
      params: the prior model (default Table 3.1); its values are the initial guess.

    Returns:
      ``(estimates, history)``, ``estimates = {"m_Q": kg, "m_L": kg, "drag": scale}``.
    """
    from jaxaero.models import sls  # noqa: PLC0415
    from jaxaero.studies import tuning  # noqa: PLC0415

    p = nominal_params() if params is None else params

    def f(th, x, u):
        s = {"m_Q": jnp.exp(th["log_m_Q"]), "m_L": jnp.exp(th["log_m_L"]), "L": jnp.asarray(p.L),
             "drag": jnp.exp(th["log_drag"])}
        return sls.full_dynamics(x, u, perturbed_params(p, s), f_e, tau_e)

    th0 = {"log_m_Q": jnp.log(jnp.asarray(p.m_Q, float)), "log_m_L": jnp.log(jnp.asarray(p.m_L, float)),
           "log_drag": jnp.asarray(0.0)}
    th, hist = tuning.identify(f, th0, ts, xs, us, method=method, steps=steps, optimizer=optimizer)
    return {"m_Q": float(jnp.exp(th["log_m_Q"])), "m_L": float(jnp.exp(th["log_m_L"])),
            "drag": float(jnp.exp(th["log_drag"]))}, hist


WEIGHT_PARAMS = ("tied", "diag")


def thesis_log_weights(weights: str = "diag"):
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


def lqr_weights_from_log(theta):
    """``(diag Q (16,), r)`` of a :func:`thesis_log_weights`-shaped ``theta`` (either parametrisation)."""
    if "log_q" in theta:
        return jnp.exp(theta["log_q"]), jnp.exp(theta["log_r"])
    qxy = jnp.exp(theta["log_q_xy"])
    q = jnp.concatenate([qxy, qxy, jnp.exp(theta["log_q_z"]), jnp.exp(theta["log_q_psi"])])
    return q, jnp.asarray(0.1, q.dtype)


def lqr_gain_from_log_weights(theta):
    """QSF gain ``K (4, 16)`` on the Brunovsky chains (6, 6, 2, 2) for ``Q = diag(q)``, ``R = r I4``
    (:func:`lqr_weights_from_log`), by the differentiable CARE (:mod:`jaxaero.control.lqr`)."""
    from jaxaero.control import lqr as L  # noqa: PLC0415

    A, B = L.brunovsky([6, 6, 2, 2])
    q, r = lqr_weights_from_log(theta)
    K, _, _ = L.lqr(A, B, jnp.diag(q), r * jnp.eye(4), eigvals=False)
    return K


def hover_input_nominal(params=None):
    """``[ (m_Q + m_L + m_C) g, 0, 0, 0 ]``: the full SLS input ``[ubar, tau]`` at hover (Table 3.1)."""
    p = nominal_params() if params is None else params
    return np.array([(p.m_Q + p.m_L + p.m_C) * p.g, 0.0, 0.0, 0.0])


def tune_lqr_weights(kind: str = "QSF_1", *, n_train: int = 16, n_test: int = 64, t_final: float = 3.0,
                     dt: float = 2e-3, control_dt: Optional[float] = 1e-2, steps: int = 30, lr: float = 0.05,
                     tracking: bool = False, sampler=None, sampler_kw=None, key=None, seed: int = 0,
                     input_weight: float = 0.0, weights: str = "tied", grad: str = "forward",
                     remat: bool = False, max_error: Optional[float] = 10.0, log=None) -> dict:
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

    import optax  # noqa: PLC0415

    from jaxaero.studies import tuning  # noqa: PLC0415

    key = jax.random.PRNGKey(seed) if key is None else key
    sampler = sls_sampler(**(sampler_kw or {})) if sampler is None else sampler
    sc = sls_scenario(kind, tracking=tracking, t_final=t_final, dt=dt, control_dt=control_dt, K="sample")
    gains_fn = lambda th: {"K": lqr_gain_from_log_weights(th)}
    u0 = hover_input_nominal()
    cost = lambda sc_, tj, s: tuning.tracking_cost(sc_, tj, input_weight=input_weight, u_ref=u0,
                                                   max_error=max_error)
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
    return {"theta": jax.tree_util.tree_map(np.asarray, th), "theta0": jax.tree_util.tree_map(np.asarray, th0),
            "q_tuned": np.asarray(q1), "r_tuned": float(r1), "q_thesis": np.asarray(q0), "r_thesis": float(r0),
            "history": hist, "thesis": e0, "tuned": e1, "K_thesis": np.asarray(gains_fn(th0)["K"]),
            "K_tuned": np.asarray(gains_fn(th)["K"]), "times": times}


# ----------------------------------------------------------------------------------------------
# the >= 10,000-scenario study: one command, chunked and resumable


PERCENTILES = (50, 90, 99)


def _pct(v, q):
    v = np.asarray(v, float)
    return float(np.percentile(v, q, method="inverted_cdf")) if v.size else float("nan")


def study_summary(results, success_tol: float = 0.1) -> dict:
    """Per-controller rates and percentiles of a study (dict of :class:`MCResult` by controller).

    ``stable``: neither diverged nor singular. ``success``: stable and ``ss_error <= success_tol`` (m).
    Percentiles are order statistics over *all* rollouts (a diverged rollout counts as ``+inf``), so a
    controller that fails 5 % of the time has an infinite p99, not a flattering one."""
    out = {}
    for kind, r in results.items():
        m = r.metrics
        stable = ~m["diverged"] & ~m["singular"]
        succ = stable & (m["ss_error"] <= success_tol)
        row = {"n": r.n, "success_rate": float(np.mean(succ)), "stable_rate": float(np.mean(stable)),
               "diverged": int(np.sum(m["diverged"])), "singular": int(np.sum(m["singular"])),
               "singular_not_diverged": int(np.sum(m["singular"] & ~m["diverged"]))}
        for name in ("rmse", "peak_error", "ss_error", "settling_time"):
            for q in PERCENTILES:
                row[f"{name}_p{q}"] = _pct(m[name], q)
        row["peak_input_thrust_p99"] = _pct(m["peak_input"][:, 0], 99)
        out[kind] = row
    return out


def summary_markdown(summary: dict, success_tol: float) -> str:
    """The study table (markdown) from :func:`study_summary`."""
    head = ["controller", "n", f"success % (ss err <= {success_tol:g} m)", "stable %", "diverged", "singular",
            "RMSE p50 / p90 / p99 [m]", "peak p50 / p90 / p99 [m]", "ss err p50 / p90 [m]", "settle p50 [s]"]
    f = lambda v: f"{v:.3g}"  # noqa: E731
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for kind, s in summary.items():
        lines.append("| " + " | ".join([
            kind, str(s["n"]), f"{100 * s['success_rate']:.2f}", f"{100 * s['stable_rate']:.2f}",
            str(s["diverged"]), str(s["singular"]),
            " / ".join(f(s[f"rmse_p{q}"]) for q in PERCENTILES),
            " / ".join(f(s[f"peak_error_p{q}"]) for q in PERCENTILES),
            f"{f(s['ss_error_p50'])} / {f(s['ss_error_p90'])}", f(s["settling_time_p50"])]) + " |")
    return "\n".join(lines)


def plot_study(results, path=None, success_tol: float = 0.1):
    """CDFs of RMSE, peak and steady-state error (log x; diverged rollouts never reach the top)."""
    import matplotlib  # noqa: PLC0415

    if path is not None:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from jaxaero.studies.montecarlo import plot_cdfs  # noqa: PLC0415

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    plot_cdfs(results, metrics=("rmse", "peak_error", "ss_error"), axes=axes)
    for ax in axes:
        ax.set_xscale("log")
    axes[2].axvline(success_tol, color="k", ls=":", lw=1)
    n = max(r.n for r in results.values())
    fig.suptitle(f"SLS Monte-Carlo, {n} scenarios per controller (same scenarios for all)")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return fig


def run_study(out, n: int, *, kinds=CONTROLLERS, chunk: int = 256, t_final: float = 20.0, dt: float = 1e-3,
              control_dt: Optional[float] = None, seed: int = 0, tracking: bool = False, dtype=None,
              devices=None, success_tol: float = 0.1, integral: str = "lqr", progress: bool = True,
              sampler_kw: Optional[dict] = None, backend: str = "xla", log=print) -> dict:
    """The SLS robustness study of issue 8: ``n`` scenarios of :func:`sls_sampler` for every controller.

    All controllers see the *same* ``n`` scenarios (same key; rollout ``i`` is drawn from
    ``fold_in(key, i)``). Each controller's rollouts go to ``out/<kind>/chunk_*.npz`` through
    :func:`jaxaero.studies.montecarlo.montecarlo`, so an interrupted study resumes where it stopped
    (rerun the same command). Writes ``out/settings.json`` (a rerun with other settings is refused),
    ``out/summary.md``, ``out/summary.json`` (table + timings) and ``out/cdf.png``.

    ``sampler_kw``: keyword arguments of :func:`sls_sampler` (default: its defaults). ``backend``: how the
    QSFs are evaluated (:func:`make_controller`; recorded in the settings when not ``"xla"``).

    Returns ``dict(results={kind: MCResult}, summary=..., timing=...)``.
    """
    import json  # noqa: PLC0415
    import os  # noqa: PLC0415
    import pathlib  # noqa: PLC0415
    import time  # noqa: PLC0415

    from jaxaero.studies.montecarlo import montecarlo, write_text_atomic  # noqa: PLC0415

    # validated before settings.json is written: a bad value must not leave a settings file that then
    # refuses the corrected command
    kinds = tuple(kinds)
    bad = [k for k in kinds if k not in CONTROLLERS]
    if not kinds or bad:
        raise ValueError(f"kinds = {kinds} is invalid: must be a non-empty subset of {CONTROLLERS}")
    for name, v in (("n", n), ("chunk", chunk)):
        if not int(v) >= 1:
            raise ValueError(f"{name} = {v} is invalid: {name} must be >= 1")
    for name, v in (("t_final", t_final), ("dt", dt), ("control_dt", control_dt), ("success_tol", success_tol)):
        if v is not None and not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} = {v} is invalid: {name} must be > 0 (finite)")
    if integral not in INTEGRAL_DESIGNS:
        raise ValueError(f"integral = {integral!r} is invalid: must be one of {INTEGRAL_DESIGNS}")
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r} is invalid: must be one of {BACKENDS}")
    sampler = sls_sampler(**(sampler_kw or {}))          # validates the sampler's arguments
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    settings = {"n": int(n), "chunk": int(chunk), "t_final": float(t_final), "dt": float(dt),
                "control_dt": None if control_dt is None else float(control_dt), "seed": int(seed),
                "tracking": bool(tracking), "dtype": None if dtype is None else str(np.dtype(dtype)),
                "integral": integral, "x64": bool(jax.config.jax_enable_x64),
                "sampler": {k: np.asarray(v).tolist() for k, v in sorted((sampler_kw or {}).items())}}
    if backend != "xla":    # (absent for XLA, so that studies written before the C backend still resume)
        settings["backend"] = backend
    sp = out / "settings.json"
    if sp.exists():
        old = json.loads(sp.read_text())
        diff = {k: (old.get(k), v) for k, v in settings.items() if old.get(k) != v}
        if diff:
            raise ValueError(f"{sp} was written with other settings {diff} (old, new): use another --out "
                             "or the same settings to resume")
    else:
        write_text_atomic(sp, json.dumps(settings, indent=1))
    key = jax.random.PRNGKey(seed)
    results, timing = {}, {}
    for kind in kinds:
        w0, c0 = time.perf_counter(), time.process_time()
        sc = sls_scenario(kind, tracking=tracking, t_final=t_final, dt=dt, control_dt=control_dt,
                          integral=integral, backend=backend, dtype=dtype)
        build = (time.perf_counter() - w0, time.process_time() - c0)
        marks = []
        w1, c1 = time.perf_counter(), time.process_time()
        r = montecarlo(sc, sampler, n, key, chunk=chunk, out=out / kind, devices=devices, progress=progress,
                       dtype=dtype, on_chunk=lambda k, m: marks.append((time.perf_counter(), time.process_time())))
        t = {"build_wall_s": build[0], "build_cpu_s": build[1], "run_wall_s": time.perf_counter() - w1,
             "computed_chunks": r.computed_chunks, "chunk": chunk, "first_chunk_wall_s": float("nan"),
             "steady_rollouts_per_s": float("nan"), "steady_rollouts_per_cpu_s": float("nan"),
             "loadavg": list(os.getloadavg())}
        if marks:
            t["first_chunk_wall_s"] = marks[0][0] - w1
        if len(marks) >= 2:   # chunks after the first run the compiled program only
            dw = marks[-1][0] - marks[0][0]
            dc = marks[-1][1] - marks[0][1]
            t["steady_rollouts_per_s"] = chunk * (len(marks) - 1) / dw
            t["steady_rollouts_per_cpu_s"] = chunk * (len(marks) - 1) / dc
        timing[kind] = t
        results[kind] = r
        log(f"{kind}: {r.n} rollouts, {r.computed_chunks} chunks computed, build {build[0]:.0f} s, "
            f"run {t['run_wall_s']:.0f} s (steady {t['steady_rollouts_per_s']:.3g} rollouts/s)")
    summ = study_summary(results, success_tol)
    table = summary_markdown(summ, success_tol)
    write_text_atomic(out / "summary.md",
        f"SLS Monte-Carlo study, settings {json.dumps(settings)}, device {jax.devices()[0].device_kind}\n\n"
        + table + "\n")
    write_text_atomic(out / "summary.json", json.dumps({"settings": settings, "summary": summ, "timing": timing,
                                                        "device": jax.devices()[0].device_kind}, indent=1))
    plot_study(results, out / "cdf.png", success_tol)
    log(table)
    return {"results": results, "summary": summ, "timing": timing}


def measure_rate(kind: str = "QSF_0", n: int = 64, t_final: float = 20.0, dt: float = 1e-3,
                 control_dt: Optional[float] = None, dtype=None, chunks: int = 1, devices=None,
                 backend: str = "xla", integral: str = "lqr") -> dict:
    """Rollouts per second of ``kind`` (``mc_sls_rollouts_per_s``): ``chunks + 1`` batches of ``n``; the
    first compiles, the others are timed (wall and process CPU time). ``per_20s`` rates scale to 20 s
    horizons (cost is linear in the horizon)."""
    import os  # noqa: PLC0415
    import time  # noqa: PLC0415

    from jaxaero.studies.montecarlo import montecarlo  # noqa: PLC0415

    for name, v in (("n", n), ("chunks", chunks)):
        if not int(v) >= 1:
            raise ValueError(f"{name} = {v} is invalid: {name} must be >= 1 (one compiling batch, then "
                             "chunks timed ones)")
    load0 = os.getloadavg()
    w0, c0 = time.perf_counter(), time.process_time()
    sc = sls_scenario(kind, t_final=t_final, dt=dt, control_dt=control_dt, backend=backend, dtype=dtype,
                      integral=integral)
    build_w = time.perf_counter() - w0
    marks = []
    w1, c1 = time.perf_counter(), time.process_time()
    r = montecarlo(sc, sls_sampler(), n * (chunks + 1), jax.random.PRNGKey(0), chunk=n, devices=devices,
                   progress=False, dtype=dtype,
                   on_chunk=lambda k, m: marks.append((time.perf_counter(), time.process_time())))
    steady_w = (marks[-1][0] - marks[0][0]) / chunks
    steady_c = (marks[-1][1] - marks[0][1]) / chunks
    scale = t_final / 20.0
    rate = n / steady_w * scale
    return {"kind": kind, "n": n, "t_final": t_final, "dt": dt, "control_dt": control_dt or dt,
            "dtype": str(np.dtype(dtype)) if dtype is not None else str(jnp.result_type(float)),
            "backend": backend, "integral": integral,
            "build_wall_s": build_w, "compile_wall_s": (marks[0][0] - w1) - steady_w,
            "steady_chunk_wall_s": steady_w, "steady_chunk_cpu_s": steady_c,
            "rollouts_per_s_20s": rate, "rollouts_per_cpu_s_20s": n / steady_c * scale,
            "projected_10k_wall_s": 1e4 / rate, "projected_10k_cpu_s": 1e4 / (n / steady_c * scale),
            "diverged_frac": float(np.mean(r.metrics["diverged"])),
            "singular_frac": float(np.mean(r.metrics["singular"])),
            "loadavg_start": list(load0), "loadavg_end": list(os.getloadavg()),
            "device": jax.devices()[0].device_kind, "n_devices": len(jax.devices())}


# ----------------------------------------------------------------------------------------------
# region of attraction (issue 8, item 2): QSF against the GC, drawn against the QSF domain

#: the planes of initial conditions :func:`sls_roa` maps: (coordinates, state indices, default box)
ROA_PLANES = {
    "angles": (("alpha(0) [rad]", "beta(0) [rad]"), (3, 4), ((-1.8, -1.8), (1.8, 1.8))),
    "position": (("p_L1(0) [m]", "p_L3(0) [m]"), (0, 2), ((-8.0, -8.0), (8.0, 8.0))),
}


def roa_base_sample(params=None) -> dict:
    """The nominal sample (Table 3.1, drag scale 1, no disturbance, no noise) the maps share."""
    p = nominal_params() if params is None else params
    return {"m_Q": jnp.asarray(p.m_Q), "m_L": jnp.asarray(p.m_L), "L": jnp.asarray(p.L), "drag": jnp.asarray(1.0),
            "f_e": jnp.zeros(3), "tau_e": jnp.zeros(3), "p_L0": jnp.zeros(3), "noise": jnp.zeros(16)}


def sls_roa(kind: str, plane: str = "angles", *, num: int = 41, box=None, t_final: float = 15.0,
            dt: float = 1e-3, control_dt: Optional[float] = None, tol: float = 0.1, integral: str = "lqr",
            backend: str = "xla", chunk: int = 512, out=None, progress: bool = True):
    """Success map of ``kind`` over a ``num x num`` grid of initial conditions in ``plane``.

    ``plane="angles"``: the pendulum angles ``(alpha(0), beta(0))`` with the load at the origin, at rest,
    the quadrotor level above it on the cable (the QSF domain of Section 3.1.4 is ``|alpha|, |beta| <
    90 deg`` there: ``c_beta = 0`` and the cable perpendicular to the thrust (3.51b));
    ``plane="position"``: the initial load position ``(p_L1, p_L3)`` (set point 0), hanging at rest.
    The plant is the nominal Table 3.1 model (drag scale 1, no disturbance, no noise), so the map is the
    controller's own region of attraction. Success: not diverged, not singular, steady-state error
    (last 10 % of ``t_final``) <= ``tol`` m. Returns a :class:`jaxaero.studies.roa.ROAResult`;
    resumable through ``out`` like :func:`jaxaero.studies.montecarlo.montecarlo`.
    """
    from jaxaero.studies import roa  # noqa: PLC0415

    if plane not in ROA_PLANES:
        raise ValueError(f"plane = {plane!r} is invalid: must be one of {sorted(ROA_PLANES)}")
    if num < 2:
        raise ValueError(f"num = {num} is invalid: must be >= 2")
    _, idx, box0 = ROA_PLANES[plane]
    lo, hi = box0 if box is None else box
    pts, axes = roa.grid(lo, hi, [num, num])
    sc = sls_scenario(kind, t_final=t_final, dt=dt, control_dt=control_dt, integral=integral, backend=backend)
    # the QSF gain design changes the map but no field montecarlo checks on resume: a non-default one is
    # part of the name (the default keeps the names of maps saved before)
    tag = "" if integral == "lqr" or kind == "GC" else f"_{integral}"
    sc = dataclasses.replace(sc, name=f"{sc.name}_roa_{plane}{tag}", x0=lambda s: s["x0"])
    i, j = idx

    def x0_of_point(pt):
        return jnp.zeros(16, pt.dtype).at[i].set(pt[0]).at[j].set(pt[1])

    return roa.success_map(sc, roa_base_sample(), x0_of_point, pts, tol=tol, axes=axes, chunk=chunk, out=out,
                           progress=progress)


def plot_roa(maps: dict, plane: str, path=None):
    """Side-by-side success maps ``{kind: ROAResult}``; the angle plane gets the QSF domain boundary
    (black: ``|alpha| = 90 deg`` or ``|beta| = 90 deg``)."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from jaxaero.studies import roa  # noqa: PLC0415

    labels, (i, j), _ = ROA_PLANES[plane]
    dom = None
    if plane == "angles":
        # level attitude, load at rest: the QSF domain component around hover (Section 3.1.4) is bounded
        # by c_beta = 0 and by the cable perpendicular to the thrust, q . R n3 = c_alpha c_beta = 0; the
        # signed margin min(c_alpha, c_beta) has exactly that zero level set (the unsigned
        # roa.sls_qsf_domain_margin is only negative in a band too thin for the grid)
        def dom(P):
            return np.minimum(np.cos(P[:, 0]), np.cos(P[:, 1]))
    fig, axs = plt.subplots(1, len(maps), figsize=(4.6 * len(maps), 4.2), squeeze=False)
    for ax, (k, r) in zip(axs[0], maps.items()):
        roa.plot_success_map(r, labels=labels, ax=ax, domain=dom,
                             title=f"{k}: success {100 * r.success_rate:.1f} %")
    fig.tight_layout()
    if path is not None:
        tmp = str(path) + ".tmp.png"
        fig.savefig(tmp, dpi=110)
        import os  # noqa: PLC0415

        os.replace(tmp, path)
    return fig


# ----------------------------------------------------------------------------------------------
# gradient tuning on the outer-loop QSF (10-state model, Section 4.3): cheap enough to finish on a CPU

OUTER_ORDERS = (4, 4, 2)


def outer_thesis_log_weights():
    """``log`` of the Section 4.3.3 weights ``Q = blockdiag(10 I4, 10 I4, I2)``, ``R = 0.1 I3``."""
    return {"log_q": jnp.log(jnp.asarray([10.0] * 8 + [1.0] * 2)), "log_r": jnp.log(jnp.asarray(0.1))}


def outer_gain_from_log_weights(theta):
    """Outer-loop QSF gain ``K (3, 10)`` on the chains (4, 4, 2) for ``Q = diag(exp(log_q))``,
    ``R = exp(log_r) I3``, by the differentiable CARE; exactly block diagonal (the LQR of decoupled
    chains with diagonal weights is; the mask removes solver rounding and keeps the QSF's step-0 rows
    on their own chains)."""
    from jaxaero.control import lqr as L  # noqa: PLC0415

    A, B = L.brunovsky(list(OUTER_ORDERS))
    K, _, _ = L.lqr(A, B, jnp.diag(jnp.exp(theta["log_q"])), jnp.exp(theta["log_r"]) * jnp.eye(3), eigvals=False)
    mask = np.zeros((3, 10))
    o = 0
    for i, r in enumerate(OUTER_ORDERS):
        mask[i, o:o + r] = 1.0
        o += r
    return K * jnp.asarray(mask, K.dtype)


def outer_sampler(*, rel_mass: float = 0.2, rel_L: float = 0.1, f_e_max=(1.0, 1.0, 2.0), p0_box=(1.0, 1.0, 1.0)):
    """Table 4.1 masses +-``rel_mass``, ``L`` +-``rel_L``, a constant force disturbance in ``+-f_e_max`` N
    and the initial load offset (rest, hanging load) in ``+-p0_box`` m."""
    from jaxaero.models import sls  # noqa: PLC0415

    p = sls.SLSParams.table_4_1()
    fe, pb = np.asarray(f_e_max, float), np.asarray(p0_box, float)
    return independent(m_Q=scaled(p.m_Q, rel_mass), m_L=scaled(p.m_L, rel_mass), L=scaled(p.L, rel_L),
                       f_e=uniform(-fe, fe), p_L0=uniform(-pb, pb))


def outer_scenario(*, t_final: float = 5.0, dt: float = 2e-3, control_dt: float = 0.02, K=None) -> Scenario:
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
    base = qsf.outer_loop_qsf(p, K0)        # concrete build: runs (and caches) the QSFA
    if isinstance(K, str) and K == "sample":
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

    return Scenario(name="outer_stab", plant=plant_aug, controller=ctrl_aug,
                    x0=lambda s: jnp.concatenate([x0(s), s["L"][None]]), reference=lambda t: ref(t),
                    output=output, t_final=t_final, dt=dt, control_dt=control_dt, settle_tol=0.05)


def hover_force_nominal():
    from jaxaero.models import sls  # noqa: PLC0415

    p = sls.SLSParams.table_4_1()
    return np.array([0.0, 0.0, (p.m_Q + p.m_L + p.m_C) * p.g])


def tune_outer_lqr_weights(*, n_train: int = 32, n_test: int = 512, t_final: float = 5.0, dt: float = 2e-3,
                           steps: int = 40, lr: float = 0.1, input_weight: float = 1e-3, seed: int = 0,
                           log=None) -> dict:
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
    return {"theta": jax.tree_util.tree_map(np.asarray, th), "theta0": jax.tree_util.tree_map(np.asarray, th0),
            "history": hist, "thesis": e0, "tuned": e1, "K_thesis": np.asarray(gains_fn(th0)["K"]),
            "K_tuned": np.asarray(gains_fn(th)["K"]),
            "times": {"optimize_wall_s": t_opt, "evaluate_wall_s": time.perf_counter() - t0}}


def compare_heldout(res: dict) -> dict:
    """Held-out comparison of :func:`tune_outer_lqr_weights` / :func:`tune_lqr_weights` results."""
    a, b = res["thesis"], res["tuned"]
    ok = ~a["diverged"] & ~b["diverged"]
    return {"n_test": int(len(a["cost"])), "cost_thesis_mean": float(np.mean(a["cost"])),
            "cost_tuned_mean": float(np.mean(b["cost"])),
            "cost_reduction_pct": float(100 * (1 - np.mean(b["cost"]) / np.mean(a["cost"]))),
            "better_on_pct": float(100 * np.mean(b["cost"] < a["cost"])),
            "rmse_thesis_median": float(np.median(a["rmse"][ok])), "rmse_tuned_median": float(np.median(b["rmse"][ok])),
            "peak_error_thesis_median": float(np.median(a["peak_error"][ok])),
            "peak_error_tuned_median": float(np.median(b["peak_error"][ok])),
            "cost_change_pct_median": float(100 * np.median(b["cost"] / a["cost"] - 1)),
            "peak_input_thesis_median": [float(v) for v in np.median(a["peak_input"], axis=0)],
            "peak_input_tuned_median": [float(v) for v in np.median(b["peak_input"], axis=0)],
            "peak_input_thesis_max": [float(v) for v in np.max(a["peak_input"][ok], axis=0)] if ok.any() else None,
            "peak_input_tuned_max": [float(v) for v in np.max(b["peak_input"][ok], axis=0)] if ok.any() else None,
            "singular_thesis": int(np.sum(a["singular"])), "singular_tuned": int(np.sum(b["singular"])),
            "diverged_thesis": int(np.sum(a["diverged"])), "diverged_tuned": int(np.sum(b["diverged"]))}


# ----------------------------------------------------------------------------------------------
# the outer-loop QSF through the PX4 inner loop on the full 16-state plant (Chapter 4's set-up as a
# distribution): checks whether weights tuned on the 10-state model transfer, and tunes through it


def outer_px4_controller(K, *, p_design=None, p_meas=None, reference=None, outer_dt: float = 0.02,
                         inner_dt: float = 0.004, psi_d: float = 0.0, gains=None):
    """The Chapter 4 cascade (as :func:`jaxaero.thesis.ch4.make_controller`) as one
    ``sim.Controller`` at ``inner_dt``: outer-loop QSF with gain ``K`` (3, 10) designed on ``p_design``
    (default nominal Table 4.1) at ``outer_dt`` -> (4.13) thrust vector (rotor drag of ``p_design``
    compensated) -> ``px4.setpoint_from_force`` -> PX4 attitude/rate loop (``gains``, default PX4 v1.13)
    and actuator chain at ``inner_dt``.

    Differences to ch4 (none in value when ``p_meas`` is ``p_design``): the full state is mapped to the
    outer state (``p_Q = p_L - L q``, ``v_Q``) with ``p_meas`` (default ``p_design``; the studies pass the
    sample's true ``L``: the quadrotor's own position and velocity are measured, as in the outer-model
    tuning, which sees the true outer state), and the QSF is evaluated only at its 50 Hz updates (a
    ``lax.cond`` on the step index derived from ``t``, unbatched under ``vmap``) instead of at every
    inner step and then selected. ``aux``: the PX4 loop's (``saturated``, ``singular``, ...) plus ``F``
    (3,), the held outer-loop force."""
    from jaxaero.control import px4, qsf  # noqa: PLC0415
    from jaxaero.models import rotations as rot  # noqa: PLC0415
    from jaxaero.models import sls  # noqa: PLC0415

    pd = sls.SLSParams.table_4_1() if p_design is None else p_design
    pm = pd if p_meas is None else p_meas
    ref = tr.setpoint([0.0, 0.0, 0.0]) if reference is None else reference
    outer = qsf.outer_loop_qsf(pd, K)
    chain = px4.QuadRotorChain()
    every = int(round(outer_dt / inner_dt))
    if every < 1 or abs(every * inner_dt - outer_dt) > 1e-9:
        raise ValueError(f"outer_dt = {outer_dt} is invalid: must be an integer multiple of inner_dt = {inner_dt}")
    order = outer.ref_order
    D = jnp.asarray(pd.D)

    def outer_force(t, y):
        xo = sls.full_to_outer(y, pm)
        inf = outer.info(xo, tr.derivatives(ref, t, order).astype(y.dtype))
        return inf.u, inf.singular

    def setpoint_of(F, y):
        R = rot.euler_to_R(y[5:8])
        vQ = sls.quad_velocity(y, pm)
        thrust_vec = F - R @ (D.astype(y.dtype) * (R.T @ vQ))   # (4.13)
        return px4.setpoint_from_force(-thrust_vec, psi_d, chain)

    holder = {}
    att = px4.px4_attitude_controller(lambda t, y: holder["sp"], gains=gains, chain=chain, dt=inner_dt,
                                      eta_slice=slice(5, 8), omega_slice=slice(13, 16))

    def init(x0):
        F0, _ = outer_force(0.0, x0)
        return (att.init(x0), F0, jnp.asarray(False))

    def update(t, y, state):
        rs, F_hold, sing = state
        k = jnp.round(jnp.asarray(t) / inner_dt).astype(jnp.int32)
        F, sing = jax.lax.cond(k % every == 0, lambda: outer_force(t, y), lambda: (F_hold, sing))
        holder["sp"] = setpoint_of(F, y)
        u, rs, aux = att.update(t, y, rs)
        return u, (rs, F, sing), dict(aux, F=F, singular=sing | aux["singular"])

    from jaxaero import sim as _sim  # noqa: PLC0415

    return _sim.Controller(init=init, update=update)


def _thrust_axis_error(traj, e, s):
    """RMS (over time) angle [rad] between the body thrust axis ``R n3`` and the commanded force ``F``."""
    from jaxaero.models import rotations as rot  # noqa: PLC0415

    R = jax.vmap(rot.euler_to_R)(traj.x[:, 5:8])
    F = traj.aux["F"]
    c = jnp.sum(R[:, :, 2] * F, axis=-1) / jnp.maximum(jnp.linalg.norm(F, axis=-1), 1e-9)
    ang = jnp.arccos(jnp.clip(c, -1.0, 1.0))
    return jnp.sqrt(jnp.mean(ang ** 2))


def outer_full_scenario(*, t_final: float = 4.0, dt: float = 2e-3, outer_dt: float = 0.02,
                        inner_dt: float = 0.004, K=None, gains=None) -> Scenario:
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
    qsf.outer_loop_qsf(p, qsf.sls_outer_lqr_gain())   # concrete build: runs (and caches) the QSFA
    meas = lambda s: dataclasses.replace(p, L=s["L"])
    if isinstance(K, str) and K == "sample":
        controller = lambda s: outer_px4_controller(s["K"], p_design=p, p_meas=meas(s), reference=ref,
                                                    outer_dt=outer_dt, inner_dt=inner_dt, gains=gains)
    else:
        K0 = qsf.sls_outer_lqr_gain() if K is None else K
        controller = lambda s: outer_px4_controller(K0, p_design=p, p_meas=meas(s), reference=ref,
                                                    outer_dt=outer_dt, inner_dt=inner_dt, gains=gains)

    def plant(s):
        pp = dataclasses.replace(p, m_Q=s["m_Q"], m_L=s["m_L"], L=s["L"])
        return lambda t, x, u: sls.full_dynamics(x, u, pp, s["f_e"])

    def x0(s):
        return jnp.zeros(16, s["p_L0"].dtype).at[sls.FULL.p_L].set(s["p_L0"])

    F0 = jnp.asarray(hover_force_nominal())
    extra = {"peak_F_dev": lambda tj, e, s: jnp.max(jnp.abs(tj.aux["F"] - F0.astype(tj.x.dtype)), axis=0),
             "thrust_axis_rms": _thrust_axis_error,
             "saturated_frac": lambda tj, e, s: jnp.mean(tj.aux["saturated"].astype(tj.x.dtype))}
    return Scenario(name="outer_px4_stab", plant=plant, controller=controller, x0=x0, reference=ref,
                    output=lambda x: x[sls.FULL.p_L], t_final=t_final, dt=dt, control_dt=inner_dt,
                    settle_tol=0.05, metrics=extra)


def outer_full_cost(input_weight: float = 1e-3, max_error: Optional[float] = None):
    """The outer-loop tuning's cost on a full-plant rollout: ``mean_t |p_L - p_d|^2 + input_weight
    mean_t |F - F_hover|^2`` (+1000 x the diverged fraction of the horizon), ``F`` the commanded
    outer-loop force (``aux["F"]``, what ``traj.u`` is in :func:`outer_scenario`)."""
    from jaxaero import sim as _sim  # noqa: PLC0415
    from jaxaero.studies import tuning  # noqa: PLC0415

    F0 = hover_force_nominal()

    def cost(sc, tj, s):
        tF = _sim.Trajectory(t=tj.t, x=tj.x, u=tj.aux["F"], aux=tj.aux, valid=tj.valid, x_final=tj.x_final,
                              valid_final=tj.valid_final)
        return tuning.tracking_cost(sc, tF, input_weight=input_weight, u_ref=F0, max_error=max_error)

    return cost


def compare_paired(a: dict, b: dict) -> dict:
    """Thesis (``a``) vs tuned (``b``) per-rollout metrics on the same scenarios: means, medians and the
    paired per-scenario cost change distribution."""
    ok = ~a["diverged"] & ~b["diverged"]
    ratio = b["cost"] / a["cost"]
    out = {"n": int(len(a["cost"])), "cost_thesis_mean": float(np.mean(a["cost"])),
           "cost_tuned_mean": float(np.mean(b["cost"])),
           "cost_reduction_pct": float(100 * (1 - np.mean(b["cost"]) / np.mean(a["cost"]))),
           "cost_thesis_median": float(np.median(a["cost"])), "cost_tuned_median": float(np.median(b["cost"])),
           "better_on_pct": float(100 * np.mean(b["cost"] < a["cost"])),
           "cost_change_pct_p10_p50_p90": [float(100 * (np.percentile(ratio, q) - 1)) for q in (10, 50, 90)],
           "diverged_thesis": int(np.sum(a["diverged"])), "diverged_tuned": int(np.sum(b["diverged"])),
           "diverged_thesis_pct": float(100 * np.mean(a["diverged"])),
           "diverged_tuned_pct": float(100 * np.mean(b["diverged"])),
           "singular_thesis": int(np.sum(a["singular"])), "singular_tuned": int(np.sum(b["singular"])),
           "n_both_stable": int(np.sum(ok))}
    for m in ("rmse", "peak_error", "thrust_axis_rms", "saturated_frac"):
        if m in a and ok.any():
            out[f"{m}_median"] = [float(np.median(a[m][ok])), float(np.median(b[m][ok]))]
    for m in ("peak_F_dev", "peak_input"):
        if m in a and ok.any():
            out[f"{m}_median"] = [[float(v) for v in np.median(a[m][ok], axis=0)],
                                  [float(v) for v in np.median(b[m][ok], axis=0)]]
    return out


def closed_loop_poles(K) -> np.ndarray:
    """Eigenvalues of ``A - B K`` on the outer chains (4, 4, 2): the feedback-linearised outer loop."""
    from jaxaero.control import lqr as L  # noqa: PLC0415

    A, B = L.brunovsky(list(OUTER_ORDERS))
    return np.linalg.eigvals(np.asarray(A) - np.asarray(B) @ np.asarray(K))


def inner_attitude_poles(gains=None, J: float = 0.03) -> np.ndarray:
    """Poles of the linearised PX4 roll loop (continuous approximation: P on attitude, PID on rate,
    torque ``S_roll tau_tilde``, inertia ``J``; derivative filter and sampling neglected): states
    ``[phi, omega, integral]`` with ``omega' = S/J (kp (P_att (phi_d - phi) - omega) + ki int - kd omega')``."""
    from jaxaero.control import px4  # noqa: PLC0415

    g = px4.PX4Gains() if gains is None else gains
    S1 = float(px4.QuadRotorChain().scaling()[1])
    P, kp, ki, kd = (float(np.asarray(v)[0]) for v in (g.att_p, g.rate_p, g.rate_i, g.rate_d))
    b = S1 / J
    m = 1.0 + b * kd                   # (1 + b kd) omega' = b (kp (P e - omega) + ki int)
    A = np.array([[0.0, 1.0, 0.0],
                  [-b * kp * P / m, -b * kp / m, b * ki / m],
                  [-P, -1.0, 0.0]])    # int' = P (phi_d - phi) - omega (rate error)
    return np.linalg.eigvals(A)


def evaluate_outer_through_inner(thetas: dict, *, n_test: int = 256, seed: int = 0, t_final: float = 4.0,
                                 dt: float = 2e-3, input_weight: float = 1e-3, model: bool = True,
                                 chunk: int = 256) -> dict:
    """Evaluate outer-loop log-weights (``thetas``: name -> ``outer_thesis_log_weights``-shaped dict) on the
    held-out scenarios of :func:`tune_outer_lqr_weights` (``key = split(PRNGKey(seed))[1]``, the first
    ``n_test`` draws; 256 = exactly its held-out set) on the full plant through the PX4 loop
    (:func:`outer_full_scenario`) and, if ``model``, on the 10-state model (:func:`outer_scenario`).
    Returns ``{"full": {name: metrics}, "model": {name: metrics}, "times": ...}`` (numpy per rollout)."""
    import time  # noqa: PLC0415

    from jaxaero.studies import tuning  # noqa: PLC0415

    _, k_te = jax.random.split(jax.random.PRNGKey(seed))
    S_te, n_te = tuning.draw_samples(outer_sampler(), n_test, k_te)
    out = {"full": {}, "model": {}, "times": {}}
    sc_f = outer_full_scenario(t_final=t_final, dt=dt, K="sample")
    cost_f = outer_full_cost(input_weight)

    def chunked(sc, gains, cost):
        parts = []
        for i in range(0, n_test, chunk):
            sl = jax.tree_util.tree_map(lambda a: a[i:i + chunk], (S_te, n_te))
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


def outer_full_report(thetas: dict, ev: dict) -> dict:
    """Summary of :func:`evaluate_outer_through_inner`: weights and outer closed-loop poles per entry of
    ``thetas``, the inner loop's poles, and :func:`compare_paired` of every entry against ``"thesis"`` on
    the full plant (with ``agree_with_model_pct``: per scenario, the model's "tuned is better" equals the
    full plant's) and on the model."""
    rep = {"inner_attitude_poles": [[float(z.real), float(z.imag)] for z in inner_attitude_poles()],
           "weights": {}, "full": {}, "model": {}}
    for name, th in thetas.items():
        ev_p = closed_loop_poles(outer_gain_from_log_weights(th))
        rep["weights"][name] = {"q": [float(v) for v in np.exp(np.asarray(th["log_q"]))],
                                "r": float(np.exp(th["log_r"])),
                                "poles_abs_sorted": [float(v) for v in np.sort(np.abs(ev_p))[::-1]],
                                "poles": [[float(z.real), float(z.imag)] for z in ev_p]}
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


def tune_outer_through_inner(*, n_train: int = 8, t_final: float = 2.0, dt: float = 2e-3, steps: int = 20,
                             lr: float = 0.05, input_weight: float = 1e-3, seed: int = 0, theta0=None,
                             grad: str = "forward", max_error: Optional[float] = 10.0, log=None) -> dict:
    """Tune the outer-loop LQR log-weights (10 + 1) by Adam on :func:`outer_full_cost` through full-plant
    rollouts with the PX4 loop (:func:`outer_full_scenario`), forward mode by default (11 tangents; no
    stored trajectory), from ``theta0`` (default the thesis weights), keeping the best iterate. Training
    scenarios: the first ``n_train`` draws of the outer tuning's training key (``split(PRNGKey(seed))[0]``;
    disjoint from the held-out key). Returns ``dict(theta, theta0, history, times)``."""
    import time  # noqa: PLC0415

    import optax  # noqa: PLC0415

    from jaxaero.studies import tuning  # noqa: PLC0415

    k_tr, _ = jax.random.split(jax.random.PRNGKey(seed))
    S_tr, n_tr = tuning.draw_samples(outer_sampler(), n_train, k_tr)
    sc = outer_full_scenario(t_final=t_final, dt=dt, K="sample")
    J = tuning.closed_loop_cost(sc, lambda th: {"K": outer_gain_from_log_weights(th)},
                                outer_full_cost(input_weight, max_error=max_error))
    th0 = outer_thesis_log_weights() if theta0 is None else jax.tree_util.tree_map(jnp.asarray, theta0)
    th, hist, times = _timed_adam(J, th0, lr, steps, (S_tr, n_tr), grad, log)
    return {"theta": jax.tree_util.tree_map(np.asarray, th), "theta0": jax.tree_util.tree_map(np.asarray, th0),
            "history": hist, "times": times}


# ----------------------------------------------------------------------------------------------
# command line: python -m jaxaero.thesis.sls_studies {mc, rate, tune-outer, tune-full, identify}


def identify_demo(truth=None, *, t_final: float = 4.0, dt: float = 4e-3, noise_std: float = 0.0, seed: int = 0,
                  steps: int = 40) -> dict:
    """Record a GC figure-8 closed loop of a plant whose ``m_Q, m_L`` and drag scale are off Table 3.1
    (default truth ``m_Q = 1.75 kg, m_L = 0.2 kg, drag x1.4``), optionally add Gaussian noise of
    ``noise_std`` (relative to each state's std) to the recorded states, and identify them by gradient
    (:func:`identify_params`). Returns ``dict(truth, prior, estimate, rel_error, loss)``."""
    from jaxaero import sim  # noqa: PLC0415
    from jaxaero.control import geometric as G  # noqa: PLC0415
    from jaxaero.models import sls  # noqa: PLC0415
    from jaxaero.thesis import ch3_gc  # noqa: PLC0415

    p = nominal_params()
    truth = {"m_Q": 1.75, "m_L": 0.2, "drag": 1.4} if truth is None else dict(truth)
    pt = perturbed_params(p, {"m_Q": jnp.asarray(truth["m_Q"]), "m_L": jnp.asarray(truth["m_L"]),
                              "L": jnp.asarray(p.L), "drag": jnp.asarray(truth["drag"])})
    ctrl = G.sls_geometric_controller(ch3_gc.gc_model(p), ch3_gc.gc_gains(params=p), tr.figure8_sls)
    x0 = jnp.zeros(16).at[0:3].set(tr.figure8_sls(0.0)[:3] + jnp.array([0.5, -0.5, 0.3]))
    tj = jax.jit(lambda: sim.simulate(lambda t, x, u: sls.full_dynamics(x, u, pt), ctrl, x0, t_final, dt))()
    xs = tj.x
    if noise_std > 0:
        xs = xs + noise_std * jnp.std(xs, axis=0) * jax.random.normal(jax.random.PRNGKey(seed), xs.shape)
    est, hist = identify_params(tj.t, xs, tj.u, params=p, steps=steps)
    prior = {"m_Q": float(p.m_Q), "m_L": float(p.m_L), "drag": 1.0}
    return {"truth": truth, "prior": prior, "estimate": est, "noise_std": noise_std, "diverged": bool(tj.diverged),
            "rel_error": {k: est[k] / truth[k] - 1 for k in truth}, "loss_first": float(hist[0]),
            "loss_last": float(hist[-1])}


def main(argv=None) -> int:
    import argparse  # noqa: PLC0415
    import json  # noqa: PLC0415

    ap = argparse.ArgumentParser(prog="python -m jaxaero.thesis.sls_studies", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    mc = sub.add_parser("mc", help="the Monte-Carlo study (chunked, resumable: rerun the same command)")
    mc.add_argument("--n", type=int, default=10000)
    mc.add_argument("--out", required=True)
    mc.add_argument("--kinds", default=",".join(CONTROLLERS))
    mc.add_argument("--chunk", type=int, default=256)
    mc.add_argument("--t-final", type=float, default=20.0)
    mc.add_argument("--dt", type=float, default=1e-3)
    mc.add_argument("--control-dt", type=float, default=None, help="controller period (default: --dt, 1 kHz)")
    mc.add_argument("--seed", type=int, default=0)
    mc.add_argument("--tracking", action="store_true", help="figure-8 (3.52) instead of set-point stabilisation")
    mc.add_argument("--integral", default="lqr", choices=INTEGRAL_DESIGNS)
    mc.add_argument("--f32", action="store_true", help="float32 (default float64)")
    mc.add_argument("--backend", default="xla", choices=BACKENDS,
                    help="QSF evaluation: XLA, or C generated from the same trace (jaxaero.codegen; CPU)")
    mc.add_argument("--devices", default=None, help="'all' or a count: shard each chunk over devices")
    mc.add_argument("--tol", type=float, default=0.1, help="success: steady-state error <= tol [m]")
    mc.add_argument("--no-progress", action="store_true")
    mc.add_argument("--rel-mass", type=float, default=None, help="masses +- this fraction (default 0.2)")
    mc.add_argument("--rel-L", type=float, default=None, help="L +- this fraction (default 0.1)")
    mc.add_argument("--f-e-max", default=None, help="force disturbance box, 'x,y,z' N (default 5,5,10)")
    mc.add_argument("--tau-e-max", default=None, help="torque disturbance box, 'x,y,z' N m (default 1,0.2,0.2)")
    mc.add_argument("--p0-box", default=None, help="initial load offset box, 'x,y,z' m (default 2,2,2)")
    ro = sub.add_parser("roa", help="region of attraction: success maps of QSFs and GC over a grid of initial "
                                    "conditions (nominal plant), against the QSF domain")
    ro.add_argument("--kinds", default="QSF_1,GC")
    ro.add_argument("--plane", default="angles", choices=sorted(ROA_PLANES))
    ro.add_argument("--num", type=int, default=41, help="grid points per axis")
    ro.add_argument("--t-final", type=float, default=15.0)
    ro.add_argument("--control-dt", type=float, default=None)
    ro.add_argument("--tol", type=float, default=0.1)
    ro.add_argument("--integral", default="lqr", choices=INTEGRAL_DESIGNS)
    ro.add_argument("--backend", default="xla", choices=BACKENDS)
    ro.add_argument("--chunk", type=int, default=512)
    ro.add_argument("--out", required=True)
    ro.add_argument("--no-progress", action="store_true")
    rt = sub.add_parser("rate", help="mc_sls_rollouts_per_s: 2 batches, the second timed")
    rt.add_argument("--kind", default="QSF_0", choices=CONTROLLERS)
    rt.add_argument("--n", type=int, default=64)
    rt.add_argument("--t-final", type=float, default=20.0)
    rt.add_argument("--dt", type=float, default=1e-3)
    rt.add_argument("--control-dt", type=float, default=None)
    rt.add_argument("--f32", action="store_true")
    rt.add_argument("--devices", default=None)
    rt.add_argument("--backend", default="xla", choices=BACKENDS)
    rt.add_argument("--integral", default="lqr", choices=INTEGRAL_DESIGNS)
    rt.add_argument("--chunks", type=int, default=1, help="timed batches after the compiling one")
    to = sub.add_parser("tune-outer", help="LQR log-weights of the outer-loop QSF by gradient; held-out test")
    to.add_argument("--n-train", type=int, default=32)
    to.add_argument("--n-test", type=int, default=512)
    to.add_argument("--t-final", type=float, default=5.0)
    to.add_argument("--steps", type=int, default=40)
    to.add_argument("--lr", type=float, default=0.1)
    to.add_argument("--input-weight", type=float, default=1e-3)
    to.add_argument("--seed", type=int, default=0)
    to.add_argument("--out", default=None, help="write the result as JSON here")
    tf = sub.add_parser("tune-full", help="LQR log-weights of a full-SLS QSF by gradient (short horizons)")
    tf.add_argument("--kind", default="QSF_1", choices=CONTROLLERS[:3])
    tf.add_argument("--n-train", type=int, default=16)
    tf.add_argument("--n-test", type=int, default=256)
    tf.add_argument("--t-final", type=float, default=3.0)
    tf.add_argument("--dt", type=float, default=2e-3, help="RK4 step [s]")
    tf.add_argument("--control-dt", type=float, default=1e-2, help="controller period [s] (Section 3.2: 0.01)")
    tf.add_argument("--steps", type=int, default=30)
    tf.add_argument("--lr", type=float, default=0.05)
    tf.add_argument("--input-weight", type=float, default=0.0, help="weight of mean |u - u_hover|^2")
    tf.add_argument("--weights", default="tied", choices=WEIGHT_PARAMS,
                    help="tied: 10 log-weights (x/y chains shared, R fixed); diag: all 16 + log r")
    tf.add_argument("--grad", default="forward", choices=("forward", "reverse"))
    tf.add_argument("--remat", action="store_true", help="reverse mode: checkpoint every control period")
    tf.add_argument("--seed", type=int, default=0)
    tf.add_argument("--max-error", type=float, default=10.0, help="clip |e(t)| in the cost at this [m]")
    for name, hlp in (("--f-e-max", "force disturbance box 'x,y,z' N (default 5,5,10)"),
                      ("--tau-e-max", "torque disturbance box 'x,y,z' N m (default 1,0.2,0.2)"),
                      ("--p0-box", "initial load offset box 'x,y,z' m (default 2,2,2)")):
        tf.add_argument(name, default=None, help=hlp)
    tf.add_argument("--rel-mass", type=float, default=None)
    tf.add_argument("--rel-L", type=float, default=None)
    tf.add_argument("--out", default=None)
    of = sub.add_parser("outer-full", help="outer-loop QSF weights on the full plant through the PX4 loop "
                        "(held-out scenarios of tune-outer)")
    of.add_argument("--tuned", action="append", default=[],
                    help="NAME=PATH: a tune-outer / tune-outer-full JSON whose 'theta' to evaluate (repeatable)")
    of.add_argument("--n-test", type=int, default=256)
    of.add_argument("--t-final", type=float, default=4.0)
    of.add_argument("--dt", type=float, default=2e-3, help="plant RK4 step [s] (the PX4 loop runs at 4 ms)")
    of.add_argument("--input-weight", type=float, default=1e-3)
    of.add_argument("--seed", type=int, default=0)
    of.add_argument("--chunk", type=int, default=256)
    of.add_argument("--no-model", action="store_true", help="skip the 10-state model evaluation")
    of.add_argument("--out", default=None)
    ti = sub.add_parser("tune-outer-full", help="outer-loop QSF weights by gradient through the PX4 loop "
                        "on the full plant (short horizon, few scenarios)")
    ti.add_argument("--n-train", type=int, default=8)
    ti.add_argument("--t-final", type=float, default=2.0)
    ti.add_argument("--dt", type=float, default=2e-3)
    ti.add_argument("--steps", type=int, default=20)
    ti.add_argument("--lr", type=float, default=0.05)
    ti.add_argument("--input-weight", type=float, default=1e-3)
    ti.add_argument("--max-error", type=float, default=10.0)
    ti.add_argument("--grad", default="forward", choices=("forward", "reverse"))
    ti.add_argument("--seed", type=int, default=0)
    ti.add_argument("--out", default=None)
    idp = sub.add_parser("identify", help="m_Q, m_L and drag from a GC closed-loop record, by gradient")
    idp.add_argument("--noise", type=float, default=0.0, help="state noise, fraction of each state's std")
    idp.add_argument("--steps", type=int, default=40)
    idp.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    if not getattr(a, "f32", False):
        jax.config.update("jax_enable_x64", True)
    dev = None
    if getattr(a, "devices", None) is not None:
        if a.devices != "all" and not a.devices.isdigit():
            ap.error(f"--devices {a.devices!r} is invalid: 'all' or a device count >= 1")
        dev = "all" if a.devices == "all" else int(a.devices)

    def dump(obj, path):
        txt = json.dumps(obj, indent=1, default=lambda o: np.asarray(o).tolist())
        print(txt)
        if path:
            import pathlib  # noqa: PLC0415

            import os  # noqa: PLC0415

            pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
            pathlib.Path(str(path) + ".tmp").write_text(txt)
            os.replace(str(path) + ".tmp", path)                  # atomic: never a half-written result

    if a.cmd == "mc":
        kinds = tuple(k.strip() for k in a.kinds.split(",") if k.strip())
        bad = [k for k in kinds if k not in CONTROLLERS]
        if bad:
            ap.error(f"--kinds {bad} invalid: choose from {CONTROLLERS}")
        vec = lambda t: tuple(float(v) for v in t.split(","))  # noqa: E731
        skw = {k: f(getattr(a, k)) for k, f in (("rel_mass", float), ("rel_L", float), ("f_e_max", vec),
                                                 ("tau_e_max", vec), ("p0_box", vec))
               if getattr(a, k) is not None}
        run_study(a.out, a.n, kinds=kinds, chunk=a.chunk, t_final=a.t_final, dt=a.dt, control_dt=a.control_dt,
                  seed=a.seed, tracking=a.tracking, dtype=jnp.float32 if a.f32 else None, devices=dev,
                  success_tol=a.tol, integral=a.integral, progress=not a.no_progress, sampler_kw=skw,
                  backend=a.backend)
    elif a.cmd == "roa":
        import pathlib  # noqa: PLC0415
        import time  # noqa: PLC0415

        kinds = tuple(k.strip() for k in a.kinds.split(",") if k.strip())
        bad = [k for k in kinds if k not in CONTROLLERS]
        if bad:
            ap.error(f"--kinds {bad} invalid: choose from {CONTROLLERS}")
        out = pathlib.Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        maps, rows = {}, {}
        for k in kinds:
            t0 = time.perf_counter()
            r = sls_roa(k, a.plane, num=a.num, t_final=a.t_final, control_dt=a.control_dt, tol=a.tol,
                        integral=a.integral, backend=a.backend, chunk=a.chunk, out=out / f"{k}_{a.plane}",
                        progress=not a.no_progress)
            maps[k] = r
            m = r.result.metrics
            rows[k] = {"success_rate": r.success_rate, "diverged": int(m["diverged"].sum()),
                       "singular": int(m["singular"].sum()), "n": int(len(r.success)),
                       "wall_s": time.perf_counter() - t0, "computed_chunks": r.result.computed_chunks}
            print(f"{k} ({a.plane}): success {100 * r.success_rate:.1f} % of {len(r.success)}, "
                  f"{rows[k]['wall_s']:.0f} s")
        plot_roa(maps, a.plane, out / f"roa_{a.plane}.png")
        dump({"plane": a.plane, "num": a.num, "t_final": a.t_final, "tol": a.tol, "integral": a.integral,
              "backend": a.backend, "control_dt": a.control_dt, "results": rows}, str(out / f"roa_{a.plane}.json"))
    elif a.cmd == "rate":
        dump(measure_rate(a.kind, a.n, a.t_final, a.dt, a.control_dt, jnp.float32 if a.f32 else None,
                          chunks=a.chunks, devices=dev, backend=a.backend, integral=a.integral), None)
    elif a.cmd == "tune-outer":
        res = tune_outer_lqr_weights(n_train=a.n_train, n_test=a.n_test, t_final=a.t_final, steps=a.steps,
                                     lr=a.lr, input_weight=a.input_weight, seed=a.seed, log=print)
        dump({"heldout": compare_heldout(res), "history": res["history"], "theta": res["theta"],
              "theta0": res["theta0"], "K_thesis": res["K_thesis"], "K_tuned": res["K_tuned"],
              "times": res["times"], "args": vars(a)}, a.out)
    elif a.cmd == "tune-full":
        import time  # noqa: PLC0415

        vec = lambda t: tuple(float(v) for v in t.split(","))  # noqa: E731
        skw = {k: f(getattr(a, k)) for k, f in (("rel_mass", float), ("rel_L", float), ("f_e_max", vec),
                                                 ("tau_e_max", vec), ("p0_box", vec))
               if getattr(a, k) is not None}
        t0 = time.perf_counter()
        res = tune_lqr_weights(a.kind, n_train=a.n_train, n_test=a.n_test, t_final=a.t_final, dt=a.dt,
                               control_dt=a.control_dt, steps=a.steps, lr=a.lr, input_weight=a.input_weight,
                               weights=a.weights, grad=a.grad, remat=a.remat, seed=a.seed, sampler_kw=skw,
                               max_error=a.max_error,
                               log=print)
        dump({"heldout": compare_heldout(res), "history": res["history"], "theta": res["theta"],
              "theta0": res["theta0"], "q_thesis": res["q_thesis"], "r_thesis": res["r_thesis"],
              "q_tuned": res["q_tuned"], "r_tuned": res["r_tuned"], "K_thesis": res["K_thesis"],
              "K_tuned": res["K_tuned"], "times": res["times"], "wall_s": time.perf_counter() - t0,
              "args": vars(a)}, a.out)
    elif a.cmd == "outer-full":
        import os  # noqa: PLC0415
        import pathlib  # noqa: PLC0415

        thetas = {"thesis": outer_thesis_log_weights()}
        for spec in a.tuned:
            name, path = spec.split("=", 1)
            th = json.loads(pathlib.Path(path).read_text())["theta"]
            thetas[name] = {k: jnp.asarray(v) for k, v in th.items()}
        load0 = os.getloadavg()
        ev = evaluate_outer_through_inner(thetas, n_test=a.n_test, seed=a.seed, t_final=a.t_final, dt=a.dt,
                                          input_weight=a.input_weight, model=not a.no_model, chunk=a.chunk)
        rep = dict(outer_full_report(thetas, ev), args=vars(a), times=ev["times"],
                   loadavg=[list(load0), list(os.getloadavg())])
        if a.out:
            from jaxaero import io as jio  # noqa: PLC0415

            jio.save_npz(pathlib.Path(a.out).with_suffix(".npz"),
                             **{f"{part}/{n}/{k}": v for part in ("full", "model") for n, m in ev[part].items()
                            for k, v in m.items()})
        dump(rep, a.out)
    elif a.cmd == "tune-outer-full":
        import os  # noqa: PLC0415
        import time  # noqa: PLC0415

        t0, load0 = time.perf_counter(), os.getloadavg()
        res = tune_outer_through_inner(n_train=a.n_train, t_final=a.t_final, dt=a.dt, steps=a.steps, lr=a.lr,
                                       input_weight=a.input_weight, seed=a.seed, grad=a.grad,
                                       max_error=a.max_error, log=print)
        dump({"theta": res["theta"], "theta0": res["theta0"], "history": res["history"],
              "q": np.exp(res["theta"]["log_q"]), "r": float(np.exp(res["theta"]["log_r"])),
              "poles_abs_sorted": [float(v) for v in
                                   np.sort(np.abs(closed_loop_poles(outer_gain_from_log_weights(res["theta"]))))[::-1]],
              "times": res["times"], "wall_s": time.perf_counter() - t0,
              "loadavg": [list(load0), list(os.getloadavg())], "args": vars(a)}, a.out)
    elif a.cmd == "identify":
        dump(identify_demo(noise_std=a.noise, steps=a.steps), a.out)
    return 0


def _timed_adam(J, th0, lr, steps, args, grad, log):
    """``tuning.optimize`` with Adam (best iterate kept), logging each step and timing the first step
    (compile) and the whole run: ``(theta, history, times)``."""
    import time  # noqa: PLC0415

    import optax  # noqa: PLC0415

    from jaxaero.studies import tuning  # noqa: PLC0415

    clock = {"t": time.perf_counter(), "c": time.process_time()}
    times = {}

    def cb(k, th, v):
        if k == 0:
            times["first_step_wall_s"] = time.perf_counter() - clock["t"]
            times["first_step_cpu_s"] = time.process_time() - clock["c"]
        if log is not None:
            log(f"step {k}: train cost {v:.5f}")

    th, hist = tuning.optimize(J, th0, optimizer=optax.adam(lr), steps=steps, args=args, callback=cb,
                               grad=grad, keep_best=True)
    times["optimize_wall_s"] = time.perf_counter() - clock["t"]
    times["optimize_cpu_s"] = time.process_time() - clock["c"]
    return th, hist, times


if __name__ == "__main__":
    from jaxaero.cli import run_reporting

    raise SystemExit(run_reporting("python -m jaxaero.thesis.sls_studies", main))

