"""``jaxaero reproduce TARGET``: a chapter's results of the thesis, as Markdown tables."""

from __future__ import annotations

import argparse
import pathlib
from typing import Any, Callable

from jaxaero.thesis.cli_common import add_numbers, enable_x64, subparser, write_md

__all__ = ["REPRODUCE_TARGETS", "add_reproduce"]


def _markdown(name: str, x64: bool = False) -> Callable:
    """A target that returns its Markdown (or ``(markdown, exit status)``): printed, and written to
    ``--out``/``name``.md; ``x64``: in float64."""

    def deco(tables: Callable) -> Callable:
        def run(a: argparse.Namespace) -> int:
            if x64:
                enable_x64(a)
            res = tables(a)
            text, status = res if isinstance(res, tuple) else (res, 0)
            write_md(a.out, name, text)
            return status

        return run

    return deco


@_markdown("ch3", x64=True)
def _ch3(a: argparse.Namespace) -> str:
    from jaxaero.thesis import ch3  # noqa: PLC0415

    gains = ch3.scaled_gains(a.scale) if a.scale else None
    kw: dict[str, Any] = dict(gains=gains, variants=ch3.TABLE_VARIANTS) if gains is not None else {}
    rows = ch3.section_3_2_table(control_dt=a.control_dt, dt=a.dt, **kw)
    studies = dict.fromkeys(r["study"] for r in rows)
    return "\n".join(f"\n### {name}\n\n" + ch3.markdown_table(rows, name) for name in studies)


@_markdown("ch3_lti", x64=True)
def _ch3_lti(a: argparse.Namespace) -> tuple[str, int]:
    from jaxaero.thesis import ch3  # noqa: PLC0415

    rows = ch3.lti_report(a.t_final, a.dt)
    ok = all(r["max_err"] <= 1e-6 for r in rows)
    text = "\n".join(f"{r['name']}: max |z~ - LTI| = {r['max_err']:.3g}" for r in rows)
    return text + f"\n\ntarget <= 1e-6: {'met' if ok else 'NOT met'}", 0 if ok else 1


@_markdown("ch3_gc", x64=True)
def _ch3_gc(a: argparse.Namespace) -> str:
    from jaxaero.thesis import ch3_gc  # noqa: PLC0415

    rows = ch3_gc.gc_vs_qsf(dt=a.dt, control_dt=a.control_dt, gc_labels=(("GC", None), ("GC_sep", ch3_gc.GC_BANDWIDTH)))
    return ch3_gc.markdown_tables(rows)


@_markdown("ch4", x64=True)
def _ch4(a: argparse.Namespace) -> str:
    import numpy as np  # noqa: PLC0415

    from jaxaero.thesis import ch4  # noqa: PLC0415

    lines = [
        "| scenario | peak error [m] | steady error [m] | RMSE [m] | saturated | diverged |",
        "|---|---|---|---|---|---|",
    ]
    f = lambda v: ", ".join(f"{x:.3f}" for x in np.asarray(v))  # noqa: E731
    for scn in (ch4.stabilization(t_final=a.t_final), ch4.tracking(t_final=a.t_final)):
        m = ch4.metrics(scn, ch4.run(scn))
        lines.append(
            f"| {scn.name} | {f(m['peak'])} | {f(m['steady'])} | {f(m['rmse'])} | "
            f"{100 * m['saturated_fraction']:.0f} % | {m['diverged']} |"
        )
    return "\n".join(lines)


@_markdown("ch5", x64=True)
def _ch5(a: argparse.Namespace) -> str:
    import numpy as np  # noqa: PLC0415

    from jaxaero.thesis import ch5  # noqa: PLC0415
    from jaxaero.thesis import hexarotor_free as hf  # noqa: PLC0415

    f = lambda v: ", ".join(f"{x:.4g}" for x in np.atleast_1d(np.asarray(v, float)))  # noqa: E731
    rows = ["| thesis item | run | result |", "|---|---|---|"]
    for law, fig in (("lyapunov", "Fig. 5.1-5.4"), ("iandi", "Fig. 5.5-5.8")):
        x = ch5.run(ch5.section_5_2(law, t_final=10.0)).aux
        rows.append(
            f"| {fig} | Section 5.2, {law} law, 10 s | e2 = {f(x['e2'][-1])} m, A - A_hat = "
            f"{f(1 - x['A_hat'][-1])}, f_d - f1 = {f(1 - x['f1'][-1])} N |"
        )
    arm = ch5.run(ch5.section_5_2_3(t_final=20.0)).aux
    rows.append(
        f"| Fig. 5.9 | 2-DoF arm, I&I, 20 s | e2 = {f(arm['e2'][-1])} m, f1 = {f(arm['f1'][-1])} N, "
        f"a_hat = {f(arm['A_hat'][-1])} |"
    )
    sc = hf.fig_5_10()
    m = hf.metrics(sc, hf.run(sc))
    rows.append(
        f"| Fig. 5.10-5.11 | hexarotor free motion, {sc.t_final:g} s | "
        + ", ".join(f"{k} = {f(v)}" for k, v in m.items() if np.size(v) <= 3)
        + " |"
    )
    for sensor in ("3dof", "1dof"):
        tr = ch5.run(ch5.hexarotor_stabilisation(sensor=sensor, t_final=8.0))
        k = int(round(5.0 / float(tr.t[1] - tr.t[0])))
        rows.append(
            f"| Fig. 5.12-5.13 | plane stabilisation, {sensor} sensor, at 5 s | p_E = {f(tr.aux['pE'][k])} m, "
            f"A_hat = {f(tr.aux['theta'][k])}, lambda = {f(tr.aux['lam'][k])} N |"
        )
    f8 = ch5.run(ch5.hexarotor_figure8(t_final=15.0))
    n5 = int(round(5.0 / float(f8.t[1] - f8.t[0])))
    e = np.asarray(f8.aux["e"])[-n5:]
    rows.append(
        f"| Fig. 5.14-5.16 | figure-8 on the plane, 15 s | RMS error over the last 5 s = "
        f"{f(np.sqrt((e**2).mean(0)))} m, A_hat = {f(f8.aux['theta'][-1])} |"
    )
    return "\n".join(rows)


def _sitl(a: argparse.Namespace) -> int:
    from jaxaero.thesis import sitl  # noqa: PLC0415

    enable_x64(a)
    save = str(pathlib.Path(a.out) / "sitl_runs.npz") if a.out else None
    if save:
        pathlib.Path(a.out).mkdir(parents=True, exist_ok=True)
    if a.robustness:
        res = sitl.run_robustness(save=save)
        write_md(a.out, "sitl_robustness", sitl.robustness_table(res))
    else:
        res = sitl.run_all(save=save)
        write_md(a.out, "sitl", sitl.markdown_table(res))
    return 0


def _delegate(module: str) -> Callable[[argparse.Namespace], int]:
    def run(a: argparse.Namespace) -> int:
        import importlib  # noqa: PLC0415

        return importlib.import_module(module).run(a)

    return run


def _cfg_ch3(p: argparse.ArgumentParser) -> None:
    add_numbers(p, control_dt=0.01, dt=1e-3)
    p.add_argument("--scale", type=float, default=None, help="time-scaled gains (jaxaero.thesis.ch3.scaled_gains)")


def _cfg_ch4(p: argparse.ArgumentParser) -> None:
    p.add_argument("--t-final", type=float, default=None, help="horizon [s] (default 15 s / 32 s)")


def _cfg_sitl(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robustness", action="store_true", help="integral preset, sensor noise and input delay")


#: the targets in order: (name, help, example, run(args) or the module that defines ``configure(parser)``
#: (its own ``--out`` included) and ``run(args)``, configure(parser) of a target run here)
_TARGETS = (
    (
        "ch3",
        "Section 3.2: QSF_0/QSF_0_th/QSF_1/QSF_2 on the stabilisation and tracking studies (Figs. 3.2-3.8)",
        "jaxaero reproduce ch3 --out runs/ch3",
        _ch3,
        _cfg_ch3,
    ),
    (
        "ch3-lti",
        "the QSF closed loop against its LTI prediction expm((A_c - B_c K) t) (target <= 1e-6)",
        "jaxaero reproduce ch3-lti --t-final 10",
        _ch3_lti,
        lambda p: add_numbers(p, t_final=10.0, dt=1e-3),
    ),
    (
        "ch3-gc",
        "Section 3.2.3: the geometric controller against the QSFs (Figs. 3.9-3.12)",
        "jaxaero reproduce ch3-gc --out runs/ch3_gc",
        _ch3_gc,
        lambda p: add_numbers(p, control_dt=4e-3, dt=2e-3),
    ),
    (
        "ch4",
        "Chapter 4: the outer-loop QSF through the PX4 attitude loop (Figs. 4.1-4.6, simulated)",
        "jaxaero reproduce ch4 --out runs/ch4",
        _ch4,
        _cfg_ch4,
    ),
    (
        "ch5",
        "Chapter 5: the I&I laws on the manipulators and the hexarotor on a plane (Figs. 5.1-5.16)",
        "jaxaero reproduce ch5 --out runs/ch5",
        _ch5,
        None,
    ),
    (
        "ch6",
        "Chapter 6: the reward, figure-8 and hyperparameter studies (Figs. 6.5-6.11)",
        "jaxaero reproduce ch6 --out runs/ch6 --parts rewards figures",
        "jaxaero.thesis.ch6_study",
        None,
    ),
    (
        "ch6-authors",
        "Fig. 6.5 under the authors' published training protocol "
        "(10 ms actions, 10 s episodes, Spinning Up's PPO; 3 rewards x 6 seeds in one program)",
        "jaxaero reproduce ch6-authors --epochs 4000 --out runs/ch6_authors --chunk 100",
        "jaxaero.thesis.ch6_authors",
        None,
    ),
    (
        "ch6-authors-eval",
        "Figs. 6.7-6.11 for the ch6-authors policies: hover test, oscillation, figure-8 against the PD",
        "jaxaero reproduce ch6-authors-eval --run runs/ch6_authors",
        "jaxaero.thesis.ch6_authors_eval",
        None,
    ),
    (
        "sitl",
        "the MJX software-in-the-loop runs of Sections 2.3.3, 3.3 and 4.3.1 (Figs. 3.13-3.18, 4.4-4.6)",
        "jaxaero reproduce sitl --out runs/sitl",
        _sitl,
        _cfg_sitl,
    ),
    (
        "compare",
        "I&I over random planes; the RL policy against the PD over initial states",
        "jaxaero reproduce compare iandi --n 1000",
        "jaxaero.thesis.compare",
        None,
    ),
    (
        "breakdown",
        "which Monte-Carlo samples fail, explained by the sampled parameters",
        "jaxaero reproduce breakdown runs/mc",
        "jaxaero.thesis.sls_breakdown",
        None,
    ),
)


def _configure(run: Callable | str, options: Callable | None) -> Callable:
    """configure(parser) of a target: its options and its ``run``; a module name delegates both to the module."""

    def configure(p: argparse.ArgumentParser) -> None:
        if isinstance(run, str):
            import importlib  # noqa: PLC0415

            importlib.import_module(run).configure(p)
            p.set_defaults(func=_delegate(run))
            return
        if options is not None:
            options(p)
        p.set_defaults(func=run)

    return configure


#: ``jaxaero reproduce TARGET``: name -> (help, example, configure(parser)); configure sets ``func`` = run(args)
REPRODUCE_TARGETS: dict[str, tuple] = {
    name: (help, example, _configure(run, options)) for name, help, example, run, options in _TARGETS
}
#: the targets whose module defines its own options, ``--out`` included
_DELEGATED = {name for name, _, _, run, _ in _TARGETS if isinstance(run, str)}


def add_reproduce(sub: argparse._SubParsersAction) -> None:
    """``jaxaero reproduce TARGET``, one subcommand per entry of :data:`REPRODUCE_TARGETS`."""
    r = subparser(
        sub, "reproduce", "reproduce a chapter's results of the thesis", "jaxaero reproduce ch3 --out runs/ch3"
    )
    rs = r.add_subparsers(dest="target", metavar="TARGET", required=True)
    for name, (hlp, example, configure) in REPRODUCE_TARGETS.items():
        p = subparser(rs, name, hlp, example)
        if name not in _DELEGATED:
            p.add_argument("--out", default=None, help="write the tables here (Markdown)")
        configure(p)
