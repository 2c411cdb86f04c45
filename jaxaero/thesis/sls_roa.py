"""Regions of attraction of the slung-load controllers: success maps of the QSFs and the GC over a grid of
initial conditions (nominal plant), drawn against the QSF's domain. ``jaxaero roa --out DIR``."""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Mapping, Optional, Sequence, TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np


from jaxaero.thesis.sls_mc import nominal_params, sls_scenario

if TYPE_CHECKING:
    from jaxaero.models.sls import SLSParams
    from jaxaero.studies.roa import ROAResult


__all__ = ["roa_base_sample", "sls_roa", "plot_roa", "ROA_PLANES"]

# ----------------------------------------------------------------------------------------------
# region of attraction: QSF against the GC, drawn against the QSF domain

#: the planes of initial conditions :func:`sls_roa` maps: (coordinates, state indices, default box)
ROA_PLANES: dict[str, tuple[tuple[str, str], tuple[int, int], tuple[tuple[float, float], tuple[float, float]]]] = {
    "angles": (("alpha(0) [rad]", "beta(0) [rad]"), (3, 4), ((-1.8, -1.8), (1.8, 1.8))),
    "position": (("p_L1(0) [m]", "p_L3(0) [m]"), (0, 2), ((-8.0, -8.0), (8.0, 8.0))),
}


def roa_base_sample(params: SLSParams | None = None) -> dict[str, jax.Array]:
    """The nominal sample (Table 3.1, drag scale 1, no disturbance, no noise) the maps share."""
    p = nominal_params() if params is None else params
    return {
        "m_Q": jnp.asarray(p.m_Q),
        "m_L": jnp.asarray(p.m_L),
        "L": jnp.asarray(p.L),
        "drag": jnp.asarray(1.0),
        "f_e": jnp.zeros(3),
        "tau_e": jnp.zeros(3),
        "p_L0": jnp.zeros(3),
        "noise": jnp.zeros(16),
    }


def sls_roa(
    kind: str,
    plane: str = "angles",
    *,
    num: int = 41,
    box: Sequence[Sequence[float]] | None = None,
    t_final: float = 15.0,
    dt: float = 1e-3,
    control_dt: Optional[float] = None,
    tol: float = 0.1,
    integral: str = "lqr",
    backend: str = "xla",
    chunk: int = 512,
    out: str | os.PathLike[str] | None = None,
    progress: bool = True,
) -> ROAResult:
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

    def x0_of_point(pt: jax.Array) -> jax.Array:
        return jnp.zeros(16, pt.dtype).at[i].set(pt[0]).at[j].set(pt[1])

    return roa.success_map(
        sc, roa_base_sample(), x0_of_point, pts, tol=tol, axes=axes, chunk=chunk, out=out, progress=progress
    )


def plot_roa(maps: Mapping[str, ROAResult], plane: str, path: str | os.PathLike[str] | None = None) -> Any:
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
        def dom(P: np.ndarray) -> np.ndarray:
            return np.minimum(np.cos(P[:, 0]), np.cos(P[:, 1]))

    fig, axs = plt.subplots(1, len(maps), figsize=(4.6 * len(maps), 4.2), squeeze=False)
    for ax, (k, r) in zip(axs[0], maps.items()):
        roa.plot_success_map(r, labels=labels, ax=ax, domain=dom, title=f"{k}: success {100 * r.success_rate:.1f} %")
    fig.tight_layout()
    if path is not None:
        tmp = str(path) + ".tmp.png"
        fig.savefig(tmp, dpi=110)
        import os  # noqa: PLC0415

        os.replace(tmp, path)
    return fig
