"""``jaxaero demo``: the flagship scenario — the SLS quasi-static feedback found by the QSFA.

Figure-8 tracking (3.52) by the full 16-state slung-load system with rotor drag (Table 3.1: rod mass,
drag ``D, A, B``), from rest at ``y_d(0)``, no disturbance (Fig. 3.6-3.8): QSF_0 (integral action + drag
compensation), QSF_1 (drag compensation) and QSF_2 (designed on the drag-free model). QSF_0 and QSF_1
converge to the reference; QSF_2 keeps an error of the order of a metre in ``p_L1, p_L2``.

Every controller is what the QSFA computes from the model's vector fields: one QSFA run per design model
(with drag for QSF_0/QSF_1, without for QSF_2). QSF_1 is QSF_0's law with ``K_sigma = 0``; QSF_0's ``K,
K_sigma`` come from one augmented LQR (:func:`jaxaero.control.qsf.sls_full_lqr_integral_gain`). Each
controller is one compiled closed loop, the same code for both backends.

Exactness: the continuous closed loop of QSF_1 (the law evaluated in every RK4 stage, no zero-order
hold) is compared with the LTI prediction ``expm((A_c - B_c K) t) z~(0)`` on the first ``--lti-t`` seconds
of the same figure-8 (:func:`jaxaero.thesis.ch3.lti_check`; a third compile, skipped with
``--quick`` or ``--lti-t 0``).

``--backend`` (default ``auto``: ``c`` where a C compiler exists, else ``xla``): with ``c`` each
controller's control period (reference derivatives, QSF, integral state, RK4 steps) is C generated from
its own trace (``sim.simulate(backend="c")``, :mod:`jaxaero.codegen`), one program per controller and
about 5-10 s of code generation each instead of XLA's large compiles; the exactness check then
evaluates the compiled QSF (``TrackingQSF.compiled()``) in every RK4 stage. Both backends give the
same trajectories to rounding (tested).

Writes ``demo.png`` (load path, errors and inputs) and ``summary.md`` (structure found, peak /
steady-state / RMS errors per controller, the exactness line, timings) into ``--out``, both atomically.
"""

from __future__ import annotations

import argparse
import pathlib
import time
from typing import TYPE_CHECKING, Any, Callable

if TYPE_CHECKING:
    import numpy as np

    from jaxaero import sim
    from jaxaero.control.qsf import TrackingQSF
    from jaxaero.models.sls import SLSParams
    from jaxaero.thesis.ch3 import SLSScenario

from jaxaero import io
from jaxaero.thesis.constants import variant_flags

#: the Section 3.2 variants the demo flies
CONTROLLERS = ("QSF_0", "QSF_1", "QSF_2")
_LABELS = {"QSF_0": "QSF_0 (integral + drag)", "QSF_1": "QSF_1 (drag)", "QSF_2": "QSF_2 (drag-free design)"}
_PLANT_DT = 1e-3
_HEADER = [
    "controller",
    "peak e1",
    "peak e2",
    "peak e3",
    "peak e_psi",
    "ss e1",
    "ss e2",
    "ss e3",
    "ss e_psi",
    "RMSE |e_pL|",
    "singular/diverged",
]


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``jaxaero demo`` to the command tree ``sub``."""
    p = sub.add_parser(
        "demo",
        help="flagship: SLS QSF from the QSFA, figure-8 with rotor drag, QSF_0/1/2",
        description=__doc__.split("\n\n")[0],
        epilog="example: jaxaero demo --out out/demo  (or --quick: 4 s, no exactness check)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", default="out/demo", help="output directory (default out/demo)")
    p.add_argument("--t-final", type=float, default=None, help="horizon [s] (default 40, 4 with --quick)")
    p.add_argument(
        "--control-dt", type=float, default=0.01, help="QSF period [s], a multiple of the 1 ms RK4 step (default 0.01)"
    )
    p.add_argument(
        "--lti-t",
        type=float,
        default=None,
        help="horizon [s] of the exactness check (default 2, 0 = skip; skipped with --quick)",
    )
    p.add_argument(
        "--backend",
        default="auto",
        choices=("auto", "xla", "c"),
        help="how the closed loops run: XLA, or generated C (jaxaero.codegen); auto = C if a C compiler is found",
    )
    p.add_argument("--quick", action="store_true", help="a 4 s smoke run without the exactness check")
    p.set_defaults(func=main)


def _table(rows: list[list[str]], header: list[str]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def _validate(T: float, control_dt: float, lti_t: float) -> None:
    if not control_dt > 0:
        raise ValueError(f"--control-dt = {control_dt} is invalid: must be > 0")
    n = round(control_dt / _PLANT_DT)
    if n < 1 or abs(n * _PLANT_DT - control_dt) > 1e-9:
        raise ValueError(f"--control-dt = {control_dt} is invalid: must be a multiple of the RK4 step {_PLANT_DT} s")
    if not T > 0:
        raise ValueError(f"--t-final = {T} is invalid: must be > 0")
    if T < control_dt:
        raise ValueError(f"--t-final = {T} is invalid: must be >= --control-dt = {control_dt}")
    if not lti_t >= 0:
        raise ValueError(f"--lti-t = {lti_t} is invalid: must be >= 0")
    if 0 < lti_t < _PLANT_DT:
        raise ValueError(f"--lti-t = {lti_t} is invalid: must be 0 (skip) or >= {_PLANT_DT} s")


def _settings(
    t_final: float | None, control_dt: float, lti_t: float | None, backend: str, quick: bool
) -> tuple[float, float, str]:
    """``(T, lti_t, backend)``: the defaults of ``--quick`` applied, every option checked before any work,
    ``auto`` resolved to ``c`` where a C compiler exists, else ``xla``."""
    T = (4.0 if quick else 40.0) if t_final is None else t_final
    lti_t = (0.0 if quick else 2.0) if lti_t is None else lti_t
    _validate(T, control_dt, lti_t)
    if backend not in ("auto", "xla", "c"):
        raise ValueError(f"--backend = {backend!r} is invalid: must be auto, xla or c")
    if backend == "auto":
        from jaxaero import codegen  # noqa: PLC0415

        backend = "c" if codegen.compiler_available() else "xla"
    return T, lti_t, backend


def _design(
    p: SLSParams, q_sigma: tuple[float, ...], progress: Callable[[str], Any], timings: dict[str, float]
) -> tuple[np.ndarray, dict[str, tuple[Any, Any]], TrackingQSF, TrackingQSF]:
    """The gains and one QSFA run per design model (with drag for QSF_0/QSF_1, without for QSF_2).

    Returns ``(K, gains, base, base2)``: the Section 3.2 LQR gain ``K``, ``{variant: (K, K_sigma)}`` (QSF_0's
    from the augmented LQR, ``K_sigma = 0`` for the others) and the QSFs found on the two design models."""
    import jax.numpy as jnp  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    from jaxaero.control import qsf  # noqa: PLC0415

    K = np.asarray(qsf.sls_full_lqr_gain())
    K0, ks0 = qsf.sls_full_lqr_integral_gain(q_sigma)
    gains = {"QSF_0": (K0, ks0), "QSF_1": (K, np.zeros(4)), "QSF_2": (K, np.zeros(4))}
    t0 = time.perf_counter()
    progress("running the QSFA on the 16-state SLS (Table 3.1, with rotor drag) ...")
    base = qsf.full_system_qsf(p, K, jnp.zeros(4), drag=True)
    progress(str(base.structure))
    progress("running the QSFA on the drag-free design model (QSF_2) ...")
    base2 = qsf.full_system_qsf(p, K, jnp.zeros(4), drag=False)
    timings["QSFA (both design models)"] = time.perf_counter() - t0
    return K, gains, base, base2


def _rollouts(
    p: SLSParams,
    scn: SLSScenario,
    gains: dict[str, tuple[Any, Any]],
    T: float,
    control_dt: float,
    backend: str,
    progress: Callable[[str], Any],
    timings: dict[str, float],
) -> dict[str, sim.Trajectory]:
    """One compiled closed loop per controller on the plant ``p`` (Table 3.1 with drag), no disturbance."""
    import jax  # noqa: PLC0415
    import jax.numpy as jnp  # noqa: PLC0415

    from jaxaero import sim  # noqa: PLC0415
    from jaxaero.control import qsf  # noqa: PLC0415
    from jaxaero.models import sls  # noqa: PLC0415

    plant_fn = lambda t, x, u: sls.full_dynamics(x, u, p)  # noqa: E731  (Table 3.1 with drag, no disturbance)
    trajs = {}
    for n in CONTROLLERS:
        _, drag = variant_flags(n)
        what = "generating C for" if backend == "c" else "compiling"
        progress(
            f"{what} {n} and running it ({T:g} s figure-8, QSF at {1 / control_dt:g} Hz with zero-order "
            f"hold, RK4 at {1 / _PLANT_DT:g} Hz) ..."
        )
        t1 = time.perf_counter()
        ctrl = qsf.full_system_qsf(p, jnp.asarray(gains[n][0]), jnp.asarray(gains[n][1]), drag=drag)
        c = ctrl.controller(scn.reference, control_dt)
        trajs[n] = jax.jit(
            lambda x0, c=c: sim.simulate(plant_fn, c, x0, T, _PLANT_DT, control_dt=control_dt, backend=backend)
        )(jnp.asarray(scn.x0))
        jax.block_until_ready(trajs[n].x)
        timings[f"{'C code' if backend == 'c' else 'compile'} + rollout {n}"] = time.perf_counter() - t1
    return trajs


def _exactness(
    p: SLSParams, K: np.ndarray, lti_t: float, backend: str, progress: Callable[[str], Any], timings: dict[str, float]
) -> float | None:
    """Max ``|z~(t) - expm((A_c - B_c K) t) z~(0)|`` of QSF_1's continuous closed loop over ``lti_t`` s
    (:func:`jaxaero.thesis.ch3.lti_check`); ``None`` when ``lti_t`` is 0."""
    if not lti_t > 0:
        return None
    from jaxaero.control import qsf  # noqa: PLC0415
    from jaxaero.thesis import ch3  # noqa: PLC0415

    progress(f"exactness: continuous closed loop of QSF_1 vs its LTI prediction over {lti_t:g} s ...")
    t1 = time.perf_counter()
    ctrl1 = qsf.full_system_qsf(p, K, drag=True)  # no integral action
    if backend == "c":
        ctrl1 = ctrl1.compiled()
    _, _, _, lti_err = ch3.lti_check(ctrl1, ch3.tracking(False, lti_t), lti_t, _PLANT_DT, n_save=20)
    timings["exactness check (compile + run)"] = time.perf_counter() - t1
    return lti_err


def _metric_rows(scn: SLSScenario, trajs: dict[str, sim.Trajectory]) -> tuple[dict[str, dict], list[list[str]]]:
    """``(metrics, rows)``: :func:`jaxaero.thesis.ch3.metrics` per controller and its row of the summary table."""
    import numpy as np  # noqa: PLC0415

    from jaxaero.thesis import ch3  # noqa: PLC0415

    rows, results = [], {}
    for n in CONTROLLERS:
        m = ch3.metrics(scn, trajs[n])
        results[n] = m
        flags = "diverged" if m["diverged"] else ("singular" if m["singular"] else "no")
        rows.append(
            [_LABELS[n]]
            + [f"{v:.3g}" for v in m["peak"]]
            + [f"{v:.3g}" for v in m["steady"]]
            + [f"{np.sqrt((m['rmse'][:3] ** 2).sum()):.3g}", flags]
        )
    return results, rows


def _summary(
    scn: SLSScenario,
    base: TrackingQSF,
    base2: TrackingQSF,
    rows: list[list[str]],
    lti_err: float | None,
    lti_t: float,
    control_dt: float,
    backend: str,
    timings: dict[str, float],
) -> str:
    """The text of ``summary.md``: structure found, error table, exactness line, backend and timings."""
    same = str(base2.structure) == str(base.structure)
    if lti_err is None:
        exact = "Exactness check skipped (--quick or --lti-t 0); `jaxaero reproduce ch3-lti` runs it over 10 s."
    else:
        exact = (
            f"Exactness: continuous closed loop of QSF_1 (law evaluated in every RK4 stage, 1 ms) on the "
            f"figure-8, max |z~(t) - expm((A_c - B_c K) t) z~(0)| over 0..{lti_t:g} s = **{lti_err:.2g}** "
            f"(target <= 1e-6)."
        )
    how = "control periods in C generated from the traced controller and plant, jaxaero.codegen"
    s = scn.t_final
    md = [
        f"# jaxaero demo: {scn.name} (3.52), full 16-state SLS with rotor drag (Table 3.1)",
        "",
        "Structure found by the QSFA (design model with drag"
        + ("; the drag-free model of QSF_2 gives the same" if same else "")
        + "):",
        "",
        "```",
        str(base.structure),
        "```",
        "",
        *([] if same else ["Drag-free design model (QSF_2):", "", "```", str(base2.structure), "```", ""]),
        f"{s:g} s from rest at y_d(0), QSF every {control_dt * 1e3:g} ms (zero-order hold), RK4 at 1 ms. "
        f"Errors y - y_d of p_L1, p_L2, p_L3 [m] and psi [rad]; steady state = mean |error| over the last 25 % "
        f"({0.75 * s:g}-{s:g} s).",
        "",
        _table(rows, _HEADER),
        "",
        exact,
        "",
        f"Backend: {backend} ({how if backend == 'c' else 'XLA'}). "
        "Timings (wall, this machine): " + "; ".join(f"{k} {v:.1f} s" for k, v in timings.items()) + ".",
    ]
    return "\n".join(md) + "\n"


def _plot(scn: SLSScenario, trajs: dict[str, sim.Trajectory], path: pathlib.Path) -> None:
    """``demo.png``: load path against the reference, horizontal and vertical errors, thrust (atomic)."""
    import jax  # noqa: PLC0415
    import jax.numpy as jnp  # noqa: PLC0415
    import matplotlib  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    from jaxaero import trajectories  # noqa: PLC0415
    from jaxaero.thesis import ch3  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    t = np.asarray(trajs["QSF_1"].t)
    yd = np.asarray(jax.vmap(trajectories.figure8_sls)(jnp.asarray(t)))
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    axes[0, 0].plot(yd[:, 1], yd[:, 0], "k:", lw=1.5, label="reference")
    for i, n in enumerate(CONTROLLERS):
        tr = trajs[n]
        x = np.asarray(tr.x)
        e = np.asarray(ch3.output_error(scn, tr))
        c = f"C{i}"
        axes[0, 0].plot(x[:, 1], x[:, 0], color=c, lw=1, label=n)
        axes[0, 1].plot(t, e[:, 0], "-", color=c, lw=1, label=f"{n} e1")
        axes[0, 1].plot(t, e[:, 1], "--", color=c, lw=1, label=f"{n} e2")
        axes[1, 0].plot(t, e[:, 2], "-", color=c, lw=1, label=f"{n} e3")
        axes[1, 1].plot(t, np.asarray(tr.u)[:, 0], color=c, lw=1, label=n)
    axes[0, 0].set_xlabel("p_L2 (east) [m]")
    axes[0, 0].set_ylabel("p_L1 (north) [m]")
    axes[0, 0].set_aspect("equal", adjustable="datalim")
    axes[0, 1].set_ylabel("horizontal error e1 (solid), e2 (dashed) [m]")
    axes[1, 0].set_ylabel("vertical error e3 [m]")
    axes[1, 1].set_ylabel("thrust ubar [N]")
    for a in (axes[0, 1], axes[1, 0], axes[1, 1]):
        a.set_xlabel("t [s]")
    for a in axes.flat:
        a.legend(fontsize=7, ncol=2)
        a.grid(alpha=0.3)
    fig.suptitle(
        "Full SLS with rotor drag, figure-8 (3.52): QSF_0 and QSF_1 converge, QSF_2 (drag-free design) does not"
    )
    fig.tight_layout()
    io.save_figure(fig, path, dpi=110)
    plt.close(fig)


def run_demo(
    out_dir: str,
    t_final: float | None = None,
    control_dt: float = 0.01,
    progress: Callable[[str], Any] = print,
    lti_t: float | None = None,
    backend: str = "auto",
    quick: bool = False,
) -> dict[str, Any]:
    """Run the demo, write ``summary.md`` and ``demo.png`` into ``out_dir``.

    Returns ``dict(metrics={name: ch3.metrics(...)}, lti_max_error=float | None, timings={...})``.
    """
    from jaxaero.thesis import ch3  # noqa: PLC0415  (no jax import at module level: the command line starts fast)

    T, lti_t, backend = _settings(t_final, control_dt, lti_t, backend, quick)
    import jax  # noqa: PLC0415

    jax.config.update("jax_enable_x64", True)

    scn = ch3.tracking(False, T)
    p = scn.plant_params()
    timings: dict[str, float] = {}
    K, gains, base, base2 = _design(p, scn.q_sigma, progress, timings)
    trajs = _rollouts(p, scn, gains, T, control_dt, backend, progress, timings)
    lti_err = _exactness(p, K, lti_t, backend, progress, timings)
    results, rows = _metric_rows(scn, trajs)

    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    io.write_text(out / "summary.md", _summary(scn, base, base2, rows, lti_err, lti_t, control_dt, backend, timings))
    _plot(scn, trajs, out / "demo.png")
    progress((out / "summary.md").read_text())
    progress(f"wrote {out / 'demo.png'} and {out / 'summary.md'}")
    return dict(metrics=results, lti_max_error=lti_err, timings=timings)


def main(args: argparse.Namespace) -> int:
    """``jaxaero demo`` with the parsed arguments ``args``."""
    run_demo(args.out, args.t_final, args.control_dt, lti_t=args.lti_t, backend=args.backend, quick=args.quick)
    return 0
