"""The slung-load Monte-Carlo study: QSF_0/1/2 and the GC over random scenarios (Section 3.2 as distributions).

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
* ``GC``: the geometric controller of Section 3.2.3 with the gains of :mod:`jaxaero.thesis.ch3_gc`.

The output is the load position ``p_L``; metrics are those of :mod:`jaxaero.studies.montecarlo`
(errors in m, settling to ``settle_tol`` m), ``singular`` from the controllers' own flags.
``jaxaero mc --n 10000 --out DIR`` runs it (chunked and resumable: rerun the same command).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Callable, Mapping, Optional, Sequence, TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike, DTypeLike

from jaxaero import trajectories as tr
from jaxaero.studies.montecarlo import MCResult, Scenario, independent, scaled, uniform
from jaxaero.thesis.constants import K_SIGMA_STAB, K_SIGMA_TRACK

if TYPE_CHECKING:
    from jaxaero.sim import Controller
    from jaxaero.models.sls import SLSParams


__all__ = [
    "CONTROLLERS",
    "K_SIGMA_STAB",
    "K_SIGMA_TRACK",
    "nominal_params",
    "design_params",
    "perturbed_params",
    "qsf_gains",
    "make_controller",
    "sls_scenario",
    "sls_sampler",
    "study_summary",
    "summary_markdown",
    "plot_study",
    "run_study",
    "measure_rate",
    "INTEGRAL_DESIGNS",
    "BACKENDS",
    "PERCENTILES",
]

CONTROLLERS = ("QSF_0", "QSF_1", "QSF_2", "GC")


def nominal_params() -> SLSParams:
    """Table 3.1 (the nominal plant, rod mass included; samples perturb it)."""
    from jaxaero.models import sls  # noqa: PLC0415

    return sls.SLSParams.table_3_1()


def design_params(p: SLSParams | None = None) -> SLSParams:
    """The QSF design model: ``p`` itself (default Table 3.1), rod mass included.

    :func:`jaxaero.control.qsf.full_system_qsf` handles ``m_C > 0`` (it tracks the centre of
    oscillation shifted onto ``p_L`` at hover, the flat output of the rod model), so the study designs on
    the same nominal model as ``jaxaero.thesis.ch3``; every sample's perturbed plant is a mismatch."""
    return nominal_params() if p is None else p


def perturbed_params(p: SLSParams, s: Mapping[str, jax.Array]) -> SLSParams:
    """``p`` with the sampled ``m_Q, m_L, L`` and drag scale ``drag`` (multiplies D, A, B)."""
    return dataclasses.replace(
        p,
        m_Q=s["m_Q"],
        m_L=s["m_L"],
        L=s["L"],
        D=s["drag"] * jnp.asarray(p.D),
        A=s["drag"] * jnp.asarray(p.A),
        B=s["drag"] * jnp.asarray(p.B),
    )


INTEGRAL_DESIGNS = ("lqr", "thesis", "scaled")


def qsf_gains(
    kind: str, tracking: bool = False, integral: str = "lqr"
) -> tuple[jax.Array | np.ndarray, jax.Array | np.ndarray | None]:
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

        K, ks = qsf.sls_full_time_scaled_gain(SCALED_GAIN_SET["scale"], np.asarray(SCALED_GAIN_SET["K_sigma"], float))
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


def make_controller(
    kind: str,
    reference: Callable[[jax.Array], jax.Array],
    control_dt: float,
    tracking: bool = False,
    params: SLSParams | None = None,
    K: jax.Array | None = None,
    integral: str = "lqr",
    gains: tuple[jax.Array | np.ndarray, jax.Array | np.ndarray | None] | None = None,
    backend: str = "xla",
    dtype: DTypeLike | None = None,
) -> Controller:
    """The ``sim.Controller`` of ``kind`` in :data:`CONTROLLERS`, designed on ``params`` (Table 3.1).

    The QSFs are built on :func:`design_params` of ``params`` with the gains of :func:`qsf_gains`; the
    GC's model uses ``m_Q, m_L, L, J`` only (``jaxaero.thesis.ch3_gc.gc_model``). ``K`` (4, 16)
    overrides the LQR gain (e.g. a tuned one; QSF_0 keeps its ``K_sigma``). ``gains``: precomputed
    :func:`qsf_gains` (they are solved with numpy, so a controller built under a trace -- a traced ``K``
    for tuning -- needs them computed outside it).

    ``backend="c"``: the QSF's evaluation is generated C (:meth:`jaxaero.control.qsf.TrackingQSF.compiled`,
    for ``dtype``, default JAX's default float); the same controller to rounding, faster on a CPU
    (the GC stays XLA; ``python benchmarks/run.py bench_mc_sls`` with and without ``--set mc_backend=c``
    compares the two). ``"c-period"`` returns the plain controller: :func:`sls_scenario` then has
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
    variant = int(kind[-1])
    ctrl = qsf.full_system_qsf(design_params(p), K0 if K is None else K, ks, drag=variant in (0, 1))
    if backend == "c":
        ctrl = ctrl.compiled(dtype)
    return ctrl.controller(reference, control_dt)  # "c-period": the scenario compiles the whole period


def sls_scenario(
    kind: str,
    *,
    tracking: bool = False,
    t_final: float = 20.0,
    dt: float = 1e-3,
    control_dt: Optional[float] = None,
    noise: bool = False,
    settle_tol: float = 0.05,
    params: SLSParams | None = None,
    K: jax.Array | str | None = None,
    integral: str = "lqr",
    backend: str = "xla",
    dtype: DTypeLike | None = None,
) -> Scenario:
    """The Monte-Carlo scenario for controller ``kind``: set point ``x = 0`` (``tracking=False``, the
    stabilisation of Section 3.2.1 from random initial load positions) or the figure-8 (3.52).

    ``K``: None (the Section 3.2.1 LQR gain), a (4, 16) gain, or ``"sample"``: the QSF gain is read
    from ``sample["K"]`` (for :func:`tune_lqr_weights`)."""
    from jaxaero.models import sls  # noqa: PLC0415

    if isinstance(K, str) and K != "sample":
        raise ValueError(f"K = {K!r} is invalid: must be None, a (4, 16) gain or 'sample'")
    if isinstance(K, str) and backend != "xla":
        raise ValueError("backend must be 'xla' when K = 'sample' (the gain is traced)")
    p = nominal_params() if params is None else params
    reference = tr.figure8_sls if tracking else tr.setpoint([0.0, 0.0, 0.0, 0.0])
    cdt = dt if control_dt is None else control_dt
    if isinstance(K, str):  # "sample"
        # gains from the sample (tuning): the QSF is rebuilt around a traced K; building it once here
        # with a concrete gain runs the QSFA (which needs concrete values) and fills its cache
        make_controller(kind, reference, cdt, tracking, p, None, integral)
        g0 = qsf_gains(kind, tracking, integral)
        controller = lambda s: make_controller(kind, reference, cdt, tracking, p, s["K"], integral, g0)
    else:
        ctrl = make_controller(
            kind, reference, cdt, tracking, p, K, integral, backend="c" if backend == "c" else "xla", dtype=dtype
        )
        controller = lambda s: ctrl
    L = sls.FULL

    def plant(s: Mapping[str, jax.Array]) -> Callable[[Any, Any, Any], jax.Array]:
        pp = perturbed_params(p, s)
        return lambda t, x, u: sls.full_dynamics(x, u, pp, s["f_e"], s["tau_e"])

    def x0(s: Mapping[str, jax.Array]) -> jax.Array:
        start = reference(jnp.asarray(0.0, s["p_L0"].dtype))[:3]
        return jnp.zeros(16, s["p_L0"].dtype).at[L.p_L].set(start + s["p_L0"])

    return Scenario(
        name=f"sls_{'fig8' if tracking else 'stab'}_{kind}",
        plant=plant,
        controller=controller,
        x0=x0,
        reference=lambda t: reference(t)[:3],
        output=lambda x: x[L.p_L],
        t_final=t_final,
        dt=dt,
        control_dt=control_dt,
        noise_std=(lambda s: s["noise"]) if noise else None,
        settle_tol=settle_tol,
        max_abs_state=1e4,
        backend="c" if backend == "c-period" else "xla",
    )


def sls_sampler(
    *,
    rel_mass: float = 0.2,
    rel_L: float = 0.1,
    drag_range: Sequence[float] = (0.5, 1.5),
    f_e_max: Sequence[float] = (5.0, 5.0, 10.0),
    tau_e_max: Sequence[float] = (1.0, 0.2, 0.2),
    p0_box: Sequence[float] = (2.0, 2.0, 2.0),
    noise_std: float = 0.0,
) -> Callable[[jax.Array], dict[str, jax.Array]]:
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
    for name, rel in (("rel_mass", rel_mass), ("rel_L", rel_L)):
        if not 0 <= rel < 1:
            raise ValueError(f"sls_sampler: {name} = {rel} is invalid: must be in [0, 1)")
    if not (np.isfinite(noise_std) and noise_std >= 0):
        raise ValueError(f"sls_sampler: noise_std = {noise_std} is invalid: must be >= 0")
    return independent(
        m_Q=scaled(p.m_Q, rel_mass),
        m_L=scaled(p.m_L, rel_mass),
        L=scaled(p.L, rel_L),
        drag=uniform(*drag_range),
        f_e=uniform(-fe, fe),
        tau_e=uniform(-te, te),
        p_L0=uniform(-pb, pb),
        noise=jnp.full(16, noise_std),
    )


# ----------------------------------------------------------------------------------------------
# the >= 10,000-scenario study: one command, chunked and resumable


PERCENTILES = (50, 90, 99)


def _pct(values: ArrayLike, q: float) -> float:
    v = np.asarray(values, float)
    return float(np.percentile(v, q, method="inverted_cdf")) if v.size else float("nan")


def study_summary(results: Mapping[str, MCResult], success_tol: float = 0.1) -> dict[str, dict[str, Any]]:
    """Per-controller rates and percentiles of a study (dict of :class:`MCResult` by controller).

    ``stable``: neither diverged nor singular. ``success``: stable and ``ss_error <= success_tol`` (m).
    Percentiles are order statistics over *all* rollouts (a diverged rollout counts as ``+inf``), so a
    controller that fails 5 % of the time has an infinite p99, not a flattering one."""
    out = {}
    for kind, r in results.items():
        m = r.metrics
        stable = ~m["diverged"] & ~m["singular"]
        succ = stable & (m["ss_error"] <= success_tol)
        row: dict[str, Any] = {
            "n": r.n,
            "success_rate": float(np.mean(succ)),
            "stable_rate": float(np.mean(stable)),
            "diverged": int(np.sum(m["diverged"])),
            "singular": int(np.sum(m["singular"])),
            "singular_not_diverged": int(np.sum(m["singular"] & ~m["diverged"])),
        }
        for name in ("rmse", "peak_error", "ss_error", "settling_time"):
            for q in PERCENTILES:
                row[f"{name}_p{q}"] = _pct(m[name], q)
        row["peak_input_thrust_p99"] = _pct(m["peak_input"][:, 0], 99)
        out[kind] = row
    return out


def summary_markdown(summary: Mapping[str, Mapping[str, Any]], success_tol: float) -> str:
    """The study table (markdown) from :func:`study_summary`."""
    head = [
        "controller",
        "n",
        f"success % (ss err <= {success_tol:g} m)",
        "stable %",
        "diverged",
        "singular",
        "RMSE p50 / p90 / p99 [m]",
        "peak p50 / p90 / p99 [m]",
        "ss err p50 / p90 [m]",
        "settle p50 [s]",
    ]
    f = lambda v: f"{v:.3g}"  # noqa: E731
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for kind, s in summary.items():
        lines.append(
            "| "
            + " | ".join(
                [
                    kind,
                    str(s["n"]),
                    f"{100 * s['success_rate']:.2f}",
                    f"{100 * s['stable_rate']:.2f}",
                    str(s["diverged"]),
                    str(s["singular"]),
                    " / ".join(f(s[f"rmse_p{q}"]) for q in PERCENTILES),
                    " / ".join(f(s[f"peak_error_p{q}"]) for q in PERCENTILES),
                    f"{f(s['ss_error_p50'])} / {f(s['ss_error_p90'])}",
                    f(s["settling_time_p50"]),
                ]
            )
            + " |"
        )
    return "\n".join(lines)


def plot_study(
    results: Mapping[str, MCResult], path: str | os.PathLike[str] | None = None, success_tol: float = 0.1
) -> Any:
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


def run_study(
    out: str | os.PathLike[str],
    n: int,
    *,
    kinds: Sequence[str] = CONTROLLERS,
    chunk: int = 256,
    t_final: float = 20.0,
    dt: float = 1e-3,
    control_dt: Optional[float] = None,
    seed: int = 0,
    tracking: bool = False,
    dtype: DTypeLike | None = None,
    devices: Any | None = None,
    success_tol: float = 0.1,
    integral: str = "lqr",
    progress: bool = True,
    sampler_kw: Optional[dict[str, Any]] = None,
    backend: str = "xla",
    log: Callable[[str], Any] = print,
) -> dict[str, Any]:
    """The SLS robustness study: ``n`` scenarios of :func:`sls_sampler` for every controller.

    All controllers see the *same* ``n`` scenarios (same key; rollout ``i`` is drawn from
    ``fold_in(key, i)``). Each controller's rollouts go to ``out/<kind>/chunk_*.npz`` through
    :func:`jaxaero.studies.montecarlo.montecarlo`, so an interrupted study resumes where it stopped
    (rerun the same command). Writes ``out/settings.json`` (a rerun with other settings is refused),
    ``out/summary.md``, ``out/summary.json`` (table + timings) and ``out/cdf.png``.

    ``sampler_kw``: keyword arguments of :func:`sls_sampler` (default: its defaults). ``backend``: how the
    QSFs are evaluated (:func:`make_controller`; recorded in the settings when not ``"xla"``).

    Returns ``dict(results={kind: MCResult}, summary=..., timing=...)``.
    """
    import pathlib  # noqa: PLC0415

    _check_study_args(kinds, n, chunk, t_final, dt, control_dt, success_tol, integral, backend)
    sampler = sls_sampler(**(sampler_kw or {}))  # validates the sampler's arguments
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    settings = {
        "n": int(n),
        "chunk": int(chunk),
        "t_final": float(t_final),
        "dt": float(dt),
        "control_dt": None if control_dt is None else float(control_dt),
        "seed": int(seed),
        "tracking": bool(tracking),
        "dtype": None if dtype is None else str(np.dtype(dtype)),
        "integral": integral,
        "x64": bool(jax.config.read("jax_enable_x64")),
        "sampler": {k: np.asarray(v).tolist() for k, v in sorted((sampler_kw or {}).items())},
    }
    if backend != "xla":  # (absent for XLA, so that studies written before the C backend still resume)
        settings["backend"] = backend
    _check_or_write_settings(out / "settings.json", settings)
    key = jax.random.PRNGKey(seed)
    results, timing = {}, {}
    sc_kw: dict[str, Any] = dict(tracking=tracking, t_final=t_final, dt=dt, control_dt=control_dt, integral=integral)
    sc_kw.update(backend=backend, dtype=dtype)  # how the QSFs are evaluated
    mc_kw = dict(chunk=chunk, devices=devices, progress=progress, dtype=dtype)
    for kind in kinds:
        r, t = _timed_study(kind, sc_kw, sampler, n, key, dict(mc_kw, out=out / kind))
        results[kind], timing[kind] = r, t
        log(
            f"{kind}: {r.n} rollouts, {r.computed_chunks} chunks computed, build {t['build_wall_s']:.0f} s, "
            f"run {t['run_wall_s']:.0f} s (steady {t['steady_rollouts_per_s']:.3g} rollouts/s)"
        )
    summ = study_summary(results, success_tol)
    table = summary_markdown(summ, success_tol)
    _write_study_summary(out, settings, summ, timing, table)
    plot_study(results, out / "cdf.png", success_tol)
    log(table)
    return {"results": results, "summary": summ, "timing": timing}


def _check_study_args(
    kinds: Sequence[str],
    n: int,
    chunk: int,
    t_final: float,
    dt: float,
    control_dt: Optional[float],
    success_tol: float,
    integral: str,
    backend: str,
) -> None:
    """:func:`run_study`'s arguments, checked before ``settings.json`` is written: a bad value must not
    leave a settings file that then refuses the corrected command."""
    kinds = tuple(kinds)
    bad = [k for k in kinds if k not in CONTROLLERS]
    if not kinds or bad:
        raise ValueError(f"kinds = {kinds} is invalid: must be a non-empty subset of {CONTROLLERS}")
    for name, count in (("n", n), ("chunk", chunk)):
        if not int(count) >= 1:
            raise ValueError(f"{name} = {count} is invalid: {name} must be >= 1")
    for name, v in (("t_final", t_final), ("dt", dt), ("control_dt", control_dt), ("success_tol", success_tol)):
        if v is not None and not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} = {v} is invalid: {name} must be > 0 (finite)")
    if integral not in INTEGRAL_DESIGNS:
        raise ValueError(f"integral = {integral!r} is invalid: must be one of {INTEGRAL_DESIGNS}")
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r} is invalid: must be one of {BACKENDS}")


def _check_or_write_settings(sp: Any, settings: dict[str, Any]) -> None:
    """Refuse a study directory whose ``settings.json`` differs from ``settings``; write it if missing."""
    import json  # noqa: PLC0415

    from jaxaero.studies.montecarlo import write_text_atomic  # noqa: PLC0415

    if sp.exists():
        old = json.loads(sp.read_text())
        diff = {k: (old.get(k), v) for k, v in settings.items() if old.get(k) != v}
        if diff:
            raise ValueError(
                f"{sp} was written with other settings {diff} (old, new): use another --out "
                "or the same settings to resume"
            )
    else:
        write_text_atomic(sp, json.dumps(settings, indent=1))


def _timed_study(
    kind: str,
    scenario_kw: dict[str, Any],
    sampler: Callable[[jax.Array], Any],
    n: int,
    key: jax.Array,
    mc_kw: dict[str, Any],
) -> tuple[MCResult, dict[str, Any]]:
    """One controller's rollouts (:func:`jaxaero.studies.montecarlo.montecarlo`) and their timings: the
    scenario's build, the run, the first chunk (compiles) and the steady rate of the chunks after it."""
    import os  # noqa: PLC0415
    import time  # noqa: PLC0415

    from jaxaero.studies.montecarlo import montecarlo  # noqa: PLC0415

    w0, c0 = time.perf_counter(), time.process_time()
    sc = sls_scenario(kind, **scenario_kw)
    build = (time.perf_counter() - w0, time.process_time() - c0)
    marks = []
    w1 = time.perf_counter()
    r = montecarlo(
        sc, sampler, n, key, **mc_kw, on_chunk=lambda k, m: marks.append((time.perf_counter(), time.process_time()))
    )
    chunk = mc_kw["chunk"]
    t = {
        "build_wall_s": build[0],
        "build_cpu_s": build[1],
        "run_wall_s": time.perf_counter() - w1,
        "computed_chunks": r.computed_chunks,
        "chunk": chunk,
        "first_chunk_wall_s": float("nan"),
        "steady_rollouts_per_s": float("nan"),
        "steady_rollouts_per_cpu_s": float("nan"),
        "loadavg": list(os.getloadavg()),
    }
    if marks:
        t["first_chunk_wall_s"] = marks[0][0] - w1
    if len(marks) >= 2:  # chunks after the first run the compiled program only
        dw = marks[-1][0] - marks[0][0]
        dc = marks[-1][1] - marks[0][1]
        t["steady_rollouts_per_s"] = chunk * (len(marks) - 1) / dw
        t["steady_rollouts_per_cpu_s"] = chunk * (len(marks) - 1) / dc
    return r, t


def _write_study_summary(
    out: Any, settings: dict[str, Any], summ: dict[str, Any], timing: dict[str, Any], table: str
) -> None:
    """``out/summary.md`` (the table) and ``out/summary.json`` (settings, summary, timings), atomically."""
    import json  # noqa: PLC0415

    from jaxaero.studies.montecarlo import write_text_atomic  # noqa: PLC0415

    device = jax.devices()[0].device_kind
    write_text_atomic(
        out / "summary.md",
        f"SLS Monte-Carlo study, settings {json.dumps(settings)}, device {device}\n\n" + table + "\n",
    )
    write_text_atomic(
        out / "summary.json",
        json.dumps({"settings": settings, "summary": summ, "timing": timing, "device": device}, indent=1),
    )


def measure_rate(
    kind: str = "QSF_0",
    n: int = 64,
    t_final: float = 20.0,
    dt: float = 1e-3,
    control_dt: Optional[float] = None,
    dtype: DTypeLike | None = None,
    chunks: int = 1,
    devices: Any | None = None,
    backend: str = "xla",
    integral: str = "lqr",
) -> dict[str, Any]:
    """Rollouts per second of ``kind`` (``mc_sls_rollouts_per_s``): ``chunks + 1`` batches of ``n``; the
    first compiles, the others are timed (wall and process CPU time). ``per_20s`` rates scale to 20 s
    horizons (cost is linear in the horizon)."""
    import os  # noqa: PLC0415
    import time  # noqa: PLC0415

    from jaxaero.studies.montecarlo import montecarlo  # noqa: PLC0415

    for name, v in (("n", n), ("chunks", chunks)):
        if not int(v) >= 1:
            raise ValueError(
                f"{name} = {v} is invalid: {name} must be >= 1 (one compiling batch, then chunks timed ones)"
            )
    load0 = os.getloadavg()
    w0, _c0 = time.perf_counter(), time.process_time()
    sc = sls_scenario(
        kind, t_final=t_final, dt=dt, control_dt=control_dt, backend=backend, dtype=dtype, integral=integral
    )
    build_w = time.perf_counter() - w0
    marks = []
    w1, _c1 = time.perf_counter(), time.process_time()
    r = montecarlo(
        sc,
        sls_sampler(),
        n * (chunks + 1),
        jax.random.PRNGKey(0),
        chunk=n,
        devices=devices,
        progress=False,
        dtype=dtype,
        on_chunk=lambda k, m: marks.append((time.perf_counter(), time.process_time())),
    )
    steady_w = (marks[-1][0] - marks[0][0]) / chunks
    steady_c = (marks[-1][1] - marks[0][1]) / chunks
    scale = t_final / 20.0
    rate = n / steady_w * scale
    return {
        "kind": kind,
        "n": n,
        "t_final": t_final,
        "dt": dt,
        "control_dt": control_dt or dt,
        "dtype": str(np.dtype(dtype)) if dtype is not None else str(jnp.result_type(float)),
        "backend": backend,
        "integral": integral,
        "build_wall_s": build_w,
        "compile_wall_s": (marks[0][0] - w1) - steady_w,
        "steady_chunk_wall_s": steady_w,
        "steady_chunk_cpu_s": steady_c,
        "rollouts_per_s_20s": rate,
        "rollouts_per_cpu_s_20s": n / steady_c * scale,
        "projected_10k_wall_s": 1e4 / rate,
        "projected_10k_cpu_s": 1e4 / (n / steady_c * scale),
        "diverged_frac": float(np.mean(r.metrics["diverged"])),
        "singular_frac": float(np.mean(r.metrics["singular"])),
        "loadavg_start": list(load0),
        "loadavg_end": list(os.getloadavg()),
        "device": jax.devices()[0].device_kind,
        "n_devices": len(jax.devices()),
    }
