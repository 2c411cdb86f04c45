"""Region-of-attraction success maps over grids or samples of initial conditions.

A success map runs the closed loop of a :class:`~jaxaero.studies.montecarlo.Scenario` from every point
of a set of initial conditions (a grid over two or more coordinates, or random samples) and marks a
rollout *successful* when it neither diverged nor met a singularity and its steady-state error
(``ss_error``, the mean error norm over the last ``ss_window`` of the horizon) is below ``tol``.
The map is drawn over two chosen coordinates, optionally against a domain boundary such as the QSF
domain of Section 3.1.4 (:func:`sls_qsf_domain_margin`, the zero level set of which bounds it).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Callable, Mapping, Optional, Sequence, TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxaero.studies.montecarlo import MCResult, Scenario, montecarlo

if TYPE_CHECKING:
    from matplotlib.figure import Figure
    from matplotlib.figure import SubFigure


__all__ = ["grid", "success_map", "ROAResult", "plot_success_map", "sls_qsf_domain_margin"]


def grid(lo: Sequence[float], hi: Sequence[float], num: Sequence[int]) -> tuple[np.ndarray, list[np.ndarray]]:
    """A regular grid: ``points (prod(num), d)`` in C order and the per-axis coordinates."""
    lo, hi, num = list(lo), list(hi), [int(k) for k in num]
    if not (len(lo) == len(hi) == len(num)) or not lo:
        raise ValueError("grid: lo, hi and num must have the same non-zero length")
    if any(k < 1 for k in num):
        raise ValueError(f"grid: num = {num} is invalid: every entry must be >= 1")
    axes = [np.linspace(a, b, k) for a, b, k in zip(lo, hi, num)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=-1), axes


@dataclasses.dataclass
class ROAResult:
    """Success map: ``points (N, d)``, ``success (N,)``, the full :class:`MCResult`, the grid ``axes``
    (None for scattered samples) and the success tolerance."""

    points: np.ndarray
    success: np.ndarray
    result: MCResult
    axes: Optional[list[np.ndarray]]
    tol: float

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.success))

    def as_grid(self) -> np.ndarray:
        """``success`` reshaped to the grid (requires a grid)."""
        if self.axes is None:
            raise ValueError("as_grid: the map was computed on scattered points, not a grid")
        return self.success.reshape([len(a) for a in self.axes])


def success_map(
    scenario: Scenario,
    base_sample: Mapping[str, Any],
    x0_of_point: Callable[[jax.Array], jax.Array],
    points: ArrayLike,
    *,
    tol: float = 0.05,
    axes: list[np.ndarray] | None = None,
    chunk: int = 1024,
    out: str | os.PathLike[str] | None = None,
    devices: Any | None = None,
    progress: bool = True,
) -> ROAResult:
    """Run ``scenario`` from every initial condition ``x0_of_point(points[i])``.

    Args:
      scenario: the closed loop; its ``x0`` must read ``sample["x0"]``.
      base_sample: the sample (params, disturbances...) shared by all points; ``"x0"`` is set per point.
      x0_of_point: ``point (d,) -> x0 (n,)``.
      points: (N, d) initial-condition coordinates (e.g. from :func:`grid`).
      tol: success threshold on ``ss_error`` [units of the scenario's output].
      axes: the grid axes (from :func:`grid`) for plotting.
      chunk, out, devices, progress: as for :func:`jaxaero.studies.montecarlo.montecarlo` (the map is
        resumable and shardable in the same way).
    """
    if not tol > 0:
        raise ValueError(f"tol = {tol} is invalid: tol must be > 0")
    pts = jnp.asarray(np.asarray(points, float))
    if pts.ndim != 2:
        raise ValueError(f"points has shape {pts.shape}; expected (N, d)")

    def sampler(i: jax.Array, key: jax.Array) -> dict[str, Any]:
        s = dict(base_sample)
        s["x0"] = x0_of_point(pts[i])
        return s

    r = montecarlo(
        scenario,
        sampler,
        pts.shape[0],
        jax.random.PRNGKey(0),
        chunk=chunk,
        out=out,
        devices=devices,
        progress=progress,
        indexed=True,
    )
    ok = ~r.metrics["diverged"] & ~r.metrics["singular"] & (r.metrics["ss_error"] <= tol)
    return ROAResult(points=np.asarray(pts), success=ok, result=r, axes=axes, tol=tol)


def plot_success_map(
    roa: ROAResult,
    dims: Sequence[int] = (0, 1),
    labels: Sequence[str] = ("x", "y"),
    ax: Any | None = None,
    domain: Optional[Callable[[np.ndarray], ArrayLike]] = None,
    title: Optional[str] = None,
) -> Figure | SubFigure | Any:
    """Scatter (or image, for a 2-D grid) of successes over two coordinates.

    ``domain(point) -> margin`` (vectorised over points with numpy) draws its zero contour, e.g. the QSF
    domain boundary from :func:`sls_qsf_domain_margin`.
    """
    import matplotlib.pyplot as plt  # noqa: PLC0415

    if ax is None:
        _, ax = plt.subplots(figsize=(4.5, 4))
    i, j = dims
    P = roa.points
    ax.scatter(P[~roa.success, i], P[~roa.success, j], s=8, c="tab:red", marker="x", label="failure")
    ax.scatter(P[roa.success, i], P[roa.success, j], s=8, c="tab:green", label="success")
    if domain is not None and roa.axes is not None and len(roa.axes) == 2:
        X, Y = np.meshgrid(roa.axes[0], roa.axes[1], indexing="ij")
        pts = np.stack([X.ravel(), Y.ravel()], axis=-1)
        Z = np.asarray(domain(pts)).reshape(X.shape)
        if Z.min() < 0 < Z.max():
            ax.contour(X, Y, Z, levels=[0.0], colors="k", linewidths=1.2)
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_title(title or f"success {100 * roa.success_rate:.1f} %")
    ax.legend(fontsize=7, loc="upper right")
    return ax.figure


def sls_qsf_domain_margin(x: jax.Array, tol: float = 1e-3) -> jax.Array:
    """Signed margin of the full-SLS QSF domain (Section 3.1.4): negative outside.

    ``min(|c_beta|, |c_theta|, |c_phi|, |q . R n3|) - tol`` for a full state ``x (..., 16)``: the model
    singularities ``beta, theta = +-90 deg``, (3.51a) ``phi = +-90 deg`` and (3.51b) the pendulum
    perpendicular to the thrust axis. (3.51c) zero thrust and (3.51d) load free fall depend on the
    acceleration, not on the state alone; the QSF flags them at run time (``aux.singular``).
    """
    from jaxaero.models import rotations as rot  # noqa: PLC0415
    from jaxaero.models.sls import FULL  # noqa: PLC0415

    x = jnp.asarray(x)
    alpha, beta = x[..., FULL.alpha], x[..., FULL.beta]
    phi, theta, psi = x[..., FULL.phi], x[..., FULL.theta], x[..., FULL.psi]

    def one(a: jax.Array, b: jax.Array, ph: jax.Array, th: jax.Array, ps: jax.Array) -> jax.Array:
        q = rot.pendulum_q(a, b)
        Rn3 = rot.euler_to_R(jnp.stack([ph, th, ps]))[:, 2]
        return jnp.min(jnp.abs(jnp.stack([jnp.cos(b), jnp.cos(th), jnp.cos(ph), q @ Rn3])))

    f = one
    for _ in range(x.ndim - 1):
        f = jax.vmap(f)
    return f(alpha, beta, phi, theta, psi) - tol
