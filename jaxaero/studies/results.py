"""Results of the Monte-Carlo studies: :class:`MCResult` (per-rollout metrics and the samples that
produced them), its summary statistics, a markdown table and figures; re-exported by
:mod:`jaxaero.studies.montecarlo`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["MCResult", "summary_table", "plot_cdfs", "plot_histograms", "ERROR_METRICS"]

ERROR_METRICS = ("rmse", "peak_error", "ss_error", "settling_time")


@dataclasses.dataclass
class MCResult:
    """Per-rollout metrics (dict name -> (n, ...) numpy array) and the samples that produced them.

    ``samples`` is a flat dict ``keystr(path) -> (n, ...)`` of the sampler's output leaves.
    """

    scenario: str
    metrics: dict[str, np.ndarray]
    samples: dict[str, np.ndarray]
    wall_s: float = float("nan")
    computed_chunks: int = 0

    @property
    def n(self) -> int:
        return int(len(self.metrics["diverged"]))

    @property
    def success(self) -> np.ndarray:
        """Rollouts that neither diverged nor hit a singularity."""
        return ~self.metrics["diverged"] & ~self.metrics["singular"]

    def summary(self) -> dict[str, Any]:
        """Rates and statistics of each metric over successful rollouts (dict of dicts)."""
        ok = self.success
        stats: dict[str, dict[str, float]] = {}
        rows: dict[str, Any] = {
            "n": self.n,
            "diverged_rate": float(np.mean(self.metrics["diverged"])),
            "singular_rate": float(np.mean(self.metrics["singular"])),
            "metrics": stats,
        }
        for name, v in self.metrics.items():
            if name in ("diverged", "singular") or v.dtype == bool:
                continue
            v2 = v.reshape(len(v), -1)
            for j in range(v2.shape[1]):
                col = v2[ok, j]
                key = name if v2.shape[1] == 1 else f"{name}[{j}]"
                fin = col[np.isfinite(col)]
                stats[key] = {
                    "mean": float(np.mean(fin)) if fin.size else float("inf"),
                    "std": float(np.std(fin)) if fin.size else float("nan"),
                    # order statistics (no interpolation, so an inf tail stays inf instead of nan)
                    "median": float(np.percentile(col, 50, method="inverted_cdf")) if col.size else float("nan"),
                    "p95": float(np.percentile(col, 95, method="inverted_cdf")) if col.size else float("nan"),
                    "max": float(np.max(col)) if col.size else float("nan"),
                    "inf_rate": float(np.mean(~np.isfinite(col))) if col.size else float("nan"),
                }
        return rows


def summary_table(
    results: Mapping[str, MCResult], metrics: Sequence[str] = ("rmse", "peak_error", "ss_error", "settling_time")
) -> str:
    """A markdown table: one row per labelled result, median / p95 of each metric and failure rates."""
    head = ["controller", "n", "diverged %", "singular %"]
    for m in metrics:
        head += [f"{m} median", f"{m} p95"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, r in results.items():
        s = r.summary()
        row = [label, str(s["n"]), f"{100 * s['diverged_rate']:.2f}", f"{100 * s['singular_rate']:.2f}"]
        for m in metrics:
            st = s["metrics"].get(m, {})
            row += [f"{st.get('median', float('nan')):.4g}", f"{st.get('p95', float('nan')):.4g}"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def _metric_axes(metrics: Sequence[str], axes: Any | None) -> Any:
    """``axes``, or one new row of panels, one per metric (matplotlib imported here)."""
    if axes is not None:
        return axes
    import matplotlib.pyplot as plt  # noqa: PLC0415

    _, new = plt.subplots(1, len(metrics), figsize=(4 * len(metrics), 3.2), squeeze=False)
    return new[0]


def plot_cdfs(results: Mapping[str, MCResult], metrics: Sequence[str] = ERROR_METRICS, axes: Any | None = None) -> Any:
    """Empirical CDFs of each metric per labelled result (matplotlib imported here)."""
    axes = _metric_axes(metrics, axes)
    for ax, m in zip(axes, metrics):
        for label, r in results.items():
            v = np.sort(r.metrics[m].reshape(r.n, -1)[:, 0])
            p = np.arange(1, len(v) + 1) / len(v)
            fin = np.isfinite(v)
            ax.step(v[fin], p[fin], where="post", label=label)
        ax.set_xlabel(m)
        ax.set_ylabel("fraction of rollouts <= x")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    return axes[0].figure


def plot_histograms(
    results: Mapping[str, MCResult], metrics: Sequence[str] = ERROR_METRICS, bins: int = 40, axes: Any | None = None
) -> Any:
    """Histograms of each (finite) metric per labelled result."""
    axes = _metric_axes(metrics, axes)
    for ax, m in zip(axes, metrics):
        for label, r in results.items():
            v = r.metrics[m].reshape(r.n, -1)[:, 0]
            ax.hist(v[np.isfinite(v)], bins=bins, alpha=0.5, label=label)
        ax.set_xlabel(m)
        ax.set_ylabel("rollouts")
    axes[0].legend(fontsize=8)
    return axes[0].figure
