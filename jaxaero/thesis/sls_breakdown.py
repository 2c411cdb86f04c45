"""The slung-load Monte-Carlo study's failures explained by its sampled parameters.

:func:`sls_features` turns the samples of :func:`jaxaero.thesis.sls_studies.sls_sampler` into named scalar
features (including the effective vertical load); :func:`main` runs the generic
:func:`jaxaero.studies.breakdown.divergence_breakdown` on a saved study and writes
``breakdown_<kind>.json``, ``breakdown.md`` and ``breakdown.png``.
"""

from __future__ import annotations

import argparse
import pathlib
from typing import TYPE_CHECKING, Mapping

import numpy as np

from jaxaero.studies.breakdown import breakdown_markdown, divergence_breakdown, load_study, plot_breakdown

if TYPE_CHECKING:
    from jaxaero.models.sls import SLSParams

__all__ = ["sls_features", "main"]


def sls_features(samples: Mapping[str, np.ndarray], params: SLSParams | None = None) -> dict[str, np.ndarray]:
    """Named scalar features of the SLS study's samples (:func:`jaxaero.thesis.sls_studies.sls_sampler`; the
    ``samples`` of an ``MCResult``, keys like ``"['f_e']"``).

    Per component: ``m_Q, m_L, L, drag, f_e_x/y/z, tau_e_x/y/z, p_L0_x/y/z``; magnitudes ``|f_e|``,
    ``|f_e_xy|``, ``|tau_e|``, ``|p_L0|``; and the effective vertical load ratio
    ``load = ((m_Q + m_L + m_C) g - f_e_z) / ((m_Q + m_L + m_C)_nominal g)`` (NED, z down: the plant
    applies ``-f_e`` to the quadrotor, so a negative ``f_e_z`` pushes it down and adds to the weight the
    thrust must carry; ``m_C`` nominal, it is not sampled)."""
    from jaxaero.thesis import sls_studies as sls  # noqa: PLC0415

    p = sls.nominal_params() if params is None else params
    get = lambda k: np.asarray(samples[f"['{k}']"], float)  # noqa: E731
    F = {k: get(k) for k in ("m_Q", "m_L", "L", "drag")}
    for name in ("f_e", "tau_e", "p_L0"):
        v = get(name)
        for j, c in enumerate("xyz"):
            F[f"{name}_{c}"] = v[:, j]
        F[f"|{name}|"] = np.linalg.norm(v, axis=1)
    F["|f_e_xy|"] = np.linalg.norm(get("f_e")[:, :2], axis=1)
    M0 = p.m_Q + p.m_L + p.m_C
    F["load"] = ((F["m_Q"] + F["m_L"] + p.m_C) * p.g - F["f_e_z"]) / (M0 * p.g)
    return F


def configure(ap: argparse.ArgumentParser) -> None:
    """Add this command's arguments to the parser ``ap``."""
    ap.add_argument("dir", help="a run_study output directory (DIR/<kind>/chunk_*.npz)")
    ap.add_argument("--kinds", default=None, help="comma-separated (default: every DIR/<kind> with chunks)")
    ap.add_argument("--out", default=None, help="where to write (default: DIR)")
    ap.add_argument("--depth", type=int, default=3)
    ap.add_argument("--bins", type=int, default=5)
    ap.add_argument(
        "--flag",
        default="diverged",
        choices=("diverged", "unstable"),
        help="diverged, or unstable = diverged or singular",
    )
    ap.add_argument(
        "--plot-features",
        default="load,drag,f_e_z,m_Q,|tau_e|,|p_L0|",
        help="features of the figure's top row ('' for the 4 most informative)",
    )
    ap.add_argument("--pair", default="load,drag", help="two features for the 2-D rate grid ('' for none)")
    ap.add_argument(
        "--exclude",
        default="|f_e|,|tau_e|,|p_L0|,|f_e_xy|,load",
        help="features left out of the logistic fit (collinear with the components)",
    )


def run(a: argparse.Namespace) -> int:
    """Run the command with the parsed arguments ``a``."""
    import json  # noqa: PLC0415

    d = pathlib.Path(a.dir)
    out = pathlib.Path(a.out or d)
    out.mkdir(parents=True, exist_ok=True)
    kinds = (
        [k for k in a.kinds.split(",") if k]
        if a.kinds
        else sorted(p.name for p in d.iterdir() if p.is_dir() and any(p.glob("chunk_*.npz")))
    )
    excl = {k for k in a.exclude.split(",") if k}
    bds, md = {}, []
    for kind in kinds:
        m, s = load_study(d, kind)
        flag = m["diverged"] | (m["singular"] if a.flag == "unstable" else False)
        F = sls_features(s)
        if not flag.any() or flag.all():
            md.append(f"**{kind}**: {int(flag.sum())} of {flag.size} {a.flag}: nothing to break down.")
            continue
        pair = tuple(a.pair.split(",")) if a.pair else None
        bd = divergence_breakdown(
            flag, F, bins=a.bins, depth=a.depth, logistic=[k for k in F if k not in excl], pair=pair
        )
        bds[kind] = bd
        (out / f"breakdown_{kind}.json").write_text(json.dumps(bd, indent=1))
        md.append(breakdown_markdown(bd, label=kind))
        print(md[-1], "\n")
    (out / "breakdown.md").write_text(
        f"Divergence breakdown of {d} (`jaxaero reproduce breakdown`, flag "
        f"{a.flag}, tree depth {a.depth})\n\n" + "\n\n".join(md) + "\n"
    )
    if bds:
        feats = [k for k in a.plot_features.split(",") if k] or None
        plot_breakdown(bds, out / "breakdown.png", top=4, features=feats)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``jaxaero reproduce breakdown`` with the command-line arguments ``argv``."""
    ap = argparse.ArgumentParser(prog="jaxaero reproduce breakdown", description=__doc__.splitlines()[0])
    configure(ap)
    return run(ap.parse_args(argv))
