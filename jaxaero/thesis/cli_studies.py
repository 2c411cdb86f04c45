"""``jaxaero mc`` and ``jaxaero roa``: the slung-load Monte-Carlo study and the region-of-attraction maps."""

from __future__ import annotations

import argparse
import pathlib

from jaxaero.thesis.cli_common import add_commands, add_numbers, add_sampler_args, dump_json, enable_x64, picked
from jaxaero.thesis.cli_common import parse_devices, parse_kinds, sampler_kw

__all__ = ["add_studies"]


def _cfg_mc(p: argparse.ArgumentParser) -> None:
    from jaxaero.thesis.sls_mc import BACKENDS, CONTROLLERS, INTEGRAL_DESIGNS  # noqa: PLC0415

    p.add_argument("--n", type=int, default=10000, help="scenarios (default 10000)")
    p.add_argument("--out", required=True, help="study directory (one subdirectory per controller)")
    p.add_argument("--kinds", default=",".join(CONTROLLERS), help=f"controllers, from {','.join(CONTROLLERS)}")
    p.add_argument("--chunk", type=int, default=256, help="scenarios per chunk file (default 256)")
    add_numbers(p, dict(dt="RK4 step [s]"), t_final=20.0, dt=1e-3)
    p.add_argument("--control-dt", type=float, default=None, help="controller period (default: --dt, 1 kHz)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tracking", action="store_true", help="figure-8 (3.52) instead of set-point stabilisation")
    p.add_argument("--integral", default="lqr", choices=INTEGRAL_DESIGNS)
    p.add_argument("--f32", action="store_true", help="float32 (default float64)")
    p.add_argument(
        "--backend",
        default="xla",
        choices=BACKENDS,
        help="QSF evaluation: XLA, or C generated from the same trace (jaxaero.codegen; CPU)",
    )
    p.add_argument("--devices", default=None, help="'all' or a count: shard each chunk over devices")
    p.add_argument("--tol", type=float, default=0.1, help="success: steady-state error <= tol [m]")
    p.add_argument("--no-progress", action="store_true")
    add_sampler_args(p)


def _run_mc(a: argparse.Namespace) -> int:
    import jax.numpy as jnp  # noqa: PLC0415

    from jaxaero.thesis import sls_mc  # noqa: PLC0415

    enable_x64(a)
    sls_mc.run_study(
        a.out,
        a.n,
        kinds=parse_kinds(a.kinds, sls_mc.CONTROLLERS),
        **picked(a, "chunk", "t_final", "dt", "control_dt", "seed", "tracking"),
        dtype=jnp.float32 if a.f32 else None,
        devices=parse_devices(a.devices),
        success_tol=a.tol,
        integral=a.integral,
        progress=not a.no_progress,
        sampler_kw=sampler_kw(a),
        backend=a.backend,
    )
    return 0


def _cfg_roa(p: argparse.ArgumentParser) -> None:
    from jaxaero.thesis.sls_mc import BACKENDS, INTEGRAL_DESIGNS  # noqa: PLC0415
    from jaxaero.thesis.sls_roa import ROA_PLANES  # noqa: PLC0415

    p.add_argument("--kinds", default="QSF_1,GC")
    p.add_argument("--plane", default="angles", choices=sorted(ROA_PLANES))
    p.add_argument("--num", type=int, default=41, help="grid points per axis")
    p.add_argument("--t-final", type=float, default=15.0)
    p.add_argument("--control-dt", type=float, default=None)
    p.add_argument("--tol", type=float, default=0.1)
    p.add_argument("--integral", default="lqr", choices=INTEGRAL_DESIGNS)
    p.add_argument("--backend", default="xla", choices=BACKENDS)
    p.add_argument("--chunk", type=int, default=512)
    p.add_argument("--out", required=True)
    p.add_argument("--no-progress", action="store_true")


#: the options of ``jaxaero roa`` passed on to :func:`jaxaero.thesis.sls_roa.sls_roa` and recorded in its JSON
_ROA_OPTIONS = ("num", "t_final", "tol", "integral", "backend", "control_dt")


def _run_roa(a: argparse.Namespace) -> int:
    import time  # noqa: PLC0415

    from jaxaero.thesis import sls_mc, sls_roa  # noqa: PLC0415

    enable_x64(a)
    kinds = parse_kinds(a.kinds, sls_mc.CONTROLLERS)
    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    maps, rows = {}, {}
    for k in kinds:
        t0 = time.perf_counter()
        r = sls_roa.sls_roa(
            k,
            a.plane,
            **picked(a, *_ROA_OPTIONS, "chunk"),
            out=out / f"{k}_{a.plane}",
            progress=not a.no_progress,
        )
        maps[k] = r
        m = r.result.metrics
        rows[k] = {
            "success_rate": r.success_rate,
            "diverged": int(m["diverged"].sum()),
            "singular": int(m["singular"].sum()),
            "n": int(len(r.success)),
            "wall_s": time.perf_counter() - t0,
            "computed_chunks": r.result.computed_chunks,
        }
        print(f"{k} ({a.plane}): success {100 * r.success_rate:.1f} % of {len(r.success)}, {rows[k]['wall_s']:.0f} s")
    sls_roa.plot_roa(maps, a.plane, out / f"roa_{a.plane}.png")
    dump_json(
        {"plane": a.plane, **picked(a, *_ROA_OPTIONS), "results": rows},
        str(out / f"roa_{a.plane}.json"),
    )
    return 0


def add_studies(sub: argparse._SubParsersAction) -> None:
    """``jaxaero mc`` (the chunked, resumable slung-load Monte-Carlo study) and ``jaxaero roa`` (success maps
    over a grid of initial conditions)."""
    add_commands(
        sub,
        (
            (
                "mc",
                "the slung-load Monte-Carlo study: QSF_0/1/2 and the GC over random plants, "
                "disturbances and initial states (chunked, resumable: rerun the same command)",
                "jaxaero mc --n 1000 --out runs/mc --kinds QSF_0,GC",
                _cfg_mc,
                _run_mc,
            ),
            (
                "roa",
                "region of attraction: success maps of the QSFs and the GC over a grid of initial "
                "conditions (nominal plant), against the QSF domain",
                "jaxaero roa --kinds QSF_1,GC --num 21 --out runs/roa",
                _cfg_roa,
                _run_roa,
            ),
        ),
    )
