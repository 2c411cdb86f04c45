"""Which Monte-Carlo samples fail: failure rates explained by the sampled parameters.

Given a per-rollout failure flag (e.g. ``metrics["diverged"]`` of a
:class:`~jaxaero.studies.montecarlo.MCResult`) and the sampled parameters as named scalar features,
:func:`divergence_breakdown` reports, with numpy only (no fitting library):

* ``binned``: the failure rate in equal-count (quantile) bins of every feature, with binomial standard
  errors -- the one-variable picture;
* ``auc``: the one-variable ROC AUC of each feature and of its magnitude ``|x|`` (0.5: no information;
  1 or 0: the feature alone separates failures; ``|x|`` catches symmetric dependences such as "large
  disturbance of either sign");
* ``logistic``: a logistic regression of the flag on all standardised features (Newton / IRLS with a
  small ridge), coefficients in log-odds per standard deviation, McFadden's pseudo-R^2 and the in-sample
  AUC of the fitted score;
* ``tree``: a greedy depth-limited classification tree (Gini impurity, thresholds at feature quantiles,
  minimum leaf size) -- readable splits such as ``f_e_z <= -3.9``, with the failure rate of each leaf.

:func:`plot_breakdown` draws the binned rates of the most informative features; :func:`load_study` reads a
saved study's chunks (``out/<kind>/chunk_*.npz``) without recomputing anything.
"""

from __future__ import annotations

import os
import pathlib
from typing import Any, Mapping, Optional, Sequence

import numpy as np
from jax.typing import ArrayLike

__all__ = [
    "divergence_breakdown",
    "roc_auc",
    "fit_logistic",
    "fit_tree",
    "tree_rules",
    "plot_breakdown",
    "load_study",
    "breakdown_markdown",
]


def roc_auc(score: ArrayLike, flag: ArrayLike) -> float:
    """ROC AUC of ``score`` for the boolean ``flag`` (probability that a random flagged sample scores
    higher than a random unflagged one; ties count one half). NaN if either class is empty."""
    score = np.asarray(score, float)
    flag = np.asarray(flag, bool)
    n1 = int(flag.sum())
    n0 = flag.size - n1
    if n1 == 0 or n0 == 0:
        return float("nan")
    _, inv, counts = np.unique(score, return_inverse=True, return_counts=True)
    ranks = (np.cumsum(counts) - 0.5 * (counts - 1))[inv.reshape(-1)]  # average ranks over ties, 1-based
    return float((ranks[flag].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def _standardise(X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mu = X.mean(axis=0)
    sd = X.std(axis=0)
    sd = np.where(sd > 0, sd, 1.0)
    return (X - mu) / sd, mu, sd


def fit_logistic(
    X: ArrayLike, y: ArrayLike, *, ridge: float = 1e-4, iters: int = 50, tol: float = 1e-10
) -> tuple[float, np.ndarray, float]:
    """Logistic regression ``P(y) = sigmoid(b0 + X b)`` by Newton's method (IRLS) with an L2 penalty
    ``ridge * n / 2 |b|^2`` on the slopes (keeps separable data finite). Returns ``(b0, b, loglik)``."""
    X = np.asarray(X, float)
    y = np.asarray(y, float)
    n, d = X.shape
    A = np.hstack([np.ones((n, 1)), X])
    w = np.zeros(d + 1)
    pen = ridge * n * np.diag(np.r_[0.0, np.ones(d)])
    for _ in range(iters):
        z = A @ w
        p = 1.0 / (1.0 + np.exp(-z))
        g = A.T @ (y - p) - pen @ w
        H = (A * (p * (1 - p))[:, None]).T @ A + pen
        step = np.linalg.solve(H, g)
        w = w + step
        if np.max(np.abs(step)) < tol:
            break
    z = A @ w
    ll = float(np.sum(y * z - np.logaddexp(0.0, z)))
    return float(w[0]), w[1:], ll


def _gini(k: float, n: int) -> float:
    p = k / np.maximum(n, 1)
    return 2 * p * (1 - p)


def fit_tree(
    X: ArrayLike, y: ArrayLike, names: Sequence[str], *, depth: int = 2, min_leaf: int = 100, n_thresholds: int = 64
) -> dict[str, Any]:
    """A greedy classification tree on ``X`` (n, d) for boolean ``y``: at each node the split
    ``x_j <= t`` (``t`` among ``n_thresholds`` quantiles of the node's ``x_j``) of largest Gini
    decrease with both sides >= ``min_leaf`` samples, to ``depth`` levels.

    Returns the root node, a dict: ``n``, ``failed``, ``rate`` and, if split, ``feature``, ``threshold``,
    ``gain`` (Gini decrease weighted by the node's share of all samples), ``left`` (``<=``), ``right``."""
    X = np.asarray(X, float)
    y = np.asarray(y, bool)
    N = y.size

    def grow(idx: np.ndarray, level: int) -> dict[str, Any]:
        yi = y[idx]
        node: dict[str, Any] = {
            "n": int(idx.size),
            "failed": int(yi.sum()),
            "rate": float(yi.mean()) if idx.size else float("nan"),
        }
        if level >= depth or idx.size < 2 * min_leaf or yi.all() or not yi.any():
            return node
        g0 = _gini(yi.sum(), idx.size)
        best: tuple[float, int, float] | None = None
        for j in range(X.shape[1]):
            x = X[idx, j]
            order = np.argsort(x, kind="mergesort")
            xs, ys = x[order], yi[order]
            cum = np.cumsum(ys)
            ts = np.unique(np.quantile(xs, np.linspace(0, 1, n_thresholds + 2)[1:-1]))
            for t in ts:
                nl = int(np.searchsorted(xs, t, side="right"))
                nr = idx.size - nl
                if nl < min_leaf or nr < min_leaf:
                    continue
                kl = cum[nl - 1]
                kr = cum[-1] - kl
                g = g0 - (nl * _gini(kl, nl) + nr * _gini(kr, nr)) / idx.size
                if best is None or g > best[0]:
                    best = (g, j, float(t))
        if best is None or best[0] <= 0:
            return node
        g, j, t = best
        mask = X[idx, j] <= t
        node.update(
            feature=names[j],
            threshold=t,
            gain=float(g * idx.size / N),
            left=grow(idx[mask], level + 1),
            right=grow(idx[~mask], level + 1),
        )
        return node

    return grow(np.arange(N), 0)


def tree_rules(node: Mapping[str, Any], prefix: str = "") -> list[tuple[str, int, int, float]]:
    """The leaves of :func:`fit_tree` as ``(rule, n, failed, rate)``, rule like ``"a <= 1 & b > 2"``."""
    if "feature" not in node:
        return [(prefix or "all", node["n"], node["failed"], node["rate"])]
    f, t = node["feature"], node["threshold"]
    join = (prefix + " & ") if prefix else ""
    return tree_rules(node["left"], f"{join}{f} <= {t:.4g}") + tree_rules(node["right"], f"{join}{f} > {t:.4g}")


def divergence_breakdown(
    failed: ArrayLike,
    features: Mapping[str, ArrayLike],
    *,
    bins: int = 5,
    depth: int = 2,
    min_leaf: Optional[int] = None,
    logistic: Optional[Sequence[str]] = None,
    ridge: float = 1e-4,
    pair: Optional[Sequence[str]] = None,
) -> dict[str, Any]:
    """Explain a per-rollout failure flag by the sampled parameters.

    Args:
      failed: (n,) bool, e.g. ``metrics["diverged"]``.
      features: name -> (n,) array of scalar features (see :func:`sls_features`).
      bins: number of equal-count bins per feature for ``binned``.
      depth, min_leaf: of the tree (:func:`fit_tree`; ``min_leaf`` defaults to 2 % of ``n``, >= 20).
      logistic: names of the features in the logistic fit (default all).
      pair: two feature names: also the failure rate on the ``bins x bins`` grid of their equal-count
        bins (``binned2d``), for interactions.

    Returns a dict (JSON-ready): ``n``, ``failed``, ``rate``, ``binned`` {name: {edges, rate, se, n}},
    ``auc`` {name: {"x": AUC, "abs": AUC of |x|}}, ``ranking`` (names by ``max(|AUC - 0.5|)`` over x and
    |x|, most informative first), ``logistic`` {intercept, coef {name: log-odds per std}, mean, std,
    pseudo_r2, auc}, ``tree`` (:func:`fit_tree`) and ``rules`` (:func:`tree_rules`).
    """
    for name, v, lo in (("bins", bins, 1), ("depth", depth, 0), ("min_leaf", 1 if min_leaf is None else min_leaf, 1)):
        if not int(v) >= lo:
            raise ValueError(f"{name} = {v} is invalid: {name} must be >= {lo}")
    y = np.asarray(failed, bool).reshape(-1)
    names = list(features)
    X = np.stack([np.asarray(features[k], float).reshape(-1) for k in names], axis=1)
    if X.shape[0] != y.size:
        raise ValueError(f"features have {X.shape[0]} rows, failed has {y.size}")
    n = y.size
    out: dict[str, Any] = {"n": int(n), "failed": int(y.sum()), "rate": float(y.mean())}
    out["binned"] = {k: _binned(X[:, j], y, bins) for j, k in enumerate(names)}
    out["auc"] = {k: {"x": roc_auc(X[:, j], y), "abs": roc_auc(np.abs(X[:, j]), y)} for j, k in enumerate(names)}
    info = {k: max(abs(v["x"] - 0.5), abs(v["abs"] - 0.5)) for k, v in out["auc"].items()}
    out["ranking"] = sorted(names, key=lambda k: -info[k])
    if 0 < y.sum() < n:
        lnames = names if logistic is None else list(logistic)
        out["logistic"] = _logistic_summary(np.stack([X[:, names.index(k)] for k in lnames], axis=1), y, lnames, ridge)
    if pair is not None:
        fa, fb = pair
        ea, eb = (np.asarray(out["binned"][k]["edges"]) for k in (fa, fb))
        out["binned2d"] = _binned2d((fa, fb), (X[:, names.index(fa)], X[:, names.index(fb)]), y, (ea, eb), bins)
    ml = max(20, int(0.02 * n)) if min_leaf is None else int(min_leaf)
    out["tree"] = fit_tree(X, y, names, depth=depth, min_leaf=ml)
    out["rules"] = [list(r) for r in tree_rules(out["tree"])]
    return out


def _bin_index(edges: np.ndarray, x: np.ndarray, bins: int) -> np.ndarray:
    """The equal-count bin (0 .. bins - 1) of every ``x`` for the bin ``edges`` of its quantiles."""
    return np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)


def _binned(x: np.ndarray, y: np.ndarray, bins: int) -> dict[str, list[Any]]:
    """The failure rate of ``y`` in ``bins`` equal-count bins of ``x``, with binomial standard errors."""
    edges = np.quantile(x, np.linspace(0, 1, bins + 1))
    b = _bin_index(edges, x, bins)
    cnt = np.bincount(b, minlength=bins)
    r = np.bincount(b, weights=y, minlength=bins) / np.maximum(cnt, 1)
    return {
        "edges": edges.tolist(),
        "rate": r.tolist(),
        "n": cnt.astype(int).tolist(),
        "se": np.sqrt(r * (1 - r) / np.maximum(cnt, 1)).tolist(),
    }


def _logistic_summary(Xl: np.ndarray, y: np.ndarray, names: list[str], ridge: float) -> dict[str, Any]:
    """:func:`fit_logistic` on the standardised features ``Xl`` (n, d): coefficients in log-odds per
    standard deviation, McFadden's pseudo-R^2 against the intercept-only model and the in-sample AUC."""
    Z, mu, sd = _standardise(Xl)
    b0, b, ll = fit_logistic(Z, y, ridge=ridge)
    p0 = y.mean()
    ll0 = y.size * (p0 * np.log(p0) + (1 - p0) * np.log(1 - p0))
    return {
        "features": names,
        "intercept": b0,
        "coef": dict(zip(names, b.tolist())),
        "mean": dict(zip(names, mu.tolist())),
        "std": dict(zip(names, sd.tolist())),
        "loglik": ll,
        "pseudo_r2": float(1 - ll / ll0),
        "auc": roc_auc(Z @ b, y),
    }


def _binned2d(
    names: Sequence[str], xs: Sequence[np.ndarray], y: np.ndarray, edges: Sequence[np.ndarray], bins: int
) -> dict[str, Any]:
    """The failure rate on the ``bins x bins`` grid of the equal-count bins (``edges``) of two features
    ``names`` (values ``xs``): their interaction."""
    (xa, xb), (ea, eb) = xs, edges
    ia, ib = _bin_index(ea, xa, bins), _bin_index(eb, xb, bins)
    cnt = np.zeros((bins, bins))
    k1 = np.zeros((bins, bins))
    np.add.at(cnt, (ia, ib), 1.0)
    np.add.at(k1, (ia, ib), y.astype(float))
    return {
        "x": names[0],
        "y": names[1],
        "x_edges": ea.tolist(),
        "y_edges": eb.tolist(),
        "rate": (k1 / np.maximum(cnt, 1)).tolist(),
        "n": cnt.astype(int).tolist(),
    }


def breakdown_markdown(bd: Mapping[str, Any], top: int = 6, label: str = "") -> str:
    """A short markdown report of :func:`divergence_breakdown` (top features, logistic, tree leaves)."""
    lines = [
        f"**{label}** {bd['failed']} of {bd['n']} failed ({100 * bd['rate']:.1f} %).",
        "",
        "| feature | AUC (x) | AUC (abs x) | failure rate by quintile-like bin (low -> high x) | bin edges |",
        "|---|---|---|---|---|",
    ]
    for k in bd["ranking"][:top]:
        a, b = bd["auc"][k], bd["binned"][k]
        lines.append(
            f"| {k} | {a['x']:.3f} | {a['abs']:.3f} | "
            + " / ".join(f"{100 * r:.1f}" for r in b["rate"])
            + " % | "
            + ", ".join(f"{e:.3g}" for e in b["edges"])
            + " |"
        )
    lg = bd.get("logistic")
    if lg:
        co = sorted(lg["coef"].items(), key=lambda kv: -abs(kv[1]))
        lines += [
            "",
            f"Logistic fit on all features (log-odds per standard deviation; McFadden R^2 "
            f"{lg['pseudo_r2']:.3f}, in-sample AUC {lg['auc']:.3f}): " + ", ".join(f"{k} {v:+.2f}" for k, v in co),
        ]
    lines += ["", "| tree leaf | n | failed | rate |", "|---|---|---|---|"]
    for rule, nn, k, r in bd["rules"]:
        lines.append(f"| {rule} | {nn} | {k} | {100 * r:.1f} % |")
    return "\n".join(lines)


def plot_breakdown(
    breakdowns: Mapping[str, Mapping[str, Any]],
    path: str | os.PathLike[str] | None = None,
    top: int = 4,
    features: Optional[Sequence[str]] = None,
) -> Any:
    """Failure rate vs bin centre of the ``top`` most informative features (of the first breakdown, or
    ``features``), one panel per feature, one line per labelled breakdown; error bars are binomial SEs."""
    import matplotlib  # noqa: PLC0415

    if path is not None:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    first = next(iter(breakdowns.values()))
    feats = list(features) if features is not None else first["ranking"][:top]
    pairs = [(lab, bd["binned2d"]) for lab, bd in breakdowns.items() if "binned2d" in bd]
    ncol = max(len(feats), len(pairs))
    nrow = 2 if pairs else 1
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.0 * ncol, 3.0 * nrow), squeeze=False, layout="constrained")
    for ax, k in zip(axes[0], feats):
        for label, bd in breakdowns.items():
            b = bd["binned"][k]
            e = np.asarray(b["edges"])
            c = 0.5 * (e[:-1] + e[1:])
            ax.errorbar(
                c,
                100 * np.asarray(b["rate"]),
                yerr=100 * np.asarray(b["se"]),
                marker="o",
                ms=3,
                capsize=2,
                label=f"{label} (AUC {bd['auc'][k]['x']:.2f})",
            )
        ax.set_xlabel(k)
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("failed [%] (equal-count bins)")
    for ax in axes[0][len(feats) :]:
        ax.axis("off")
    for ax, (label, b2) in zip(axes[1] if pairs else [], pairs):
        r = 100 * np.asarray(b2["rate"])
        im = ax.pcolormesh(b2["y_edges"], b2["x_edges"], r, vmin=0, vmax=100, cmap="viridis")
        for i, j in np.ndindex(r.shape):
            xc = 0.5 * (b2["y_edges"][j] + b2["y_edges"][j + 1])
            yc = 0.5 * (b2["x_edges"][i] + b2["x_edges"][i + 1])
            ax.text(xc, yc, f"{r[i, j]:.0f}", ha="center", va="center", fontsize=7, color="w" if r[i, j] < 60 else "k")
        ax.set_xlabel(b2["y"])
        ax.set_ylabel(b2["x"])
        ax.set_title(f"{label}: failed [%]", fontsize=9)
    if pairs:
        for ax in axes[1][len(pairs) :]:
            ax.axis("off")
        if len(pairs) < ncol:  # in the first empty panel: keeps the columns aligned
            fig.colorbar(im, cax=axes[1][len(pairs)].inset_axes([0.05, 0.1, 0.07, 0.8]), label="failed [%]")
        else:
            fig.colorbar(im, ax=list(axes[1]), shrink=0.8)
    if path is not None:
        fig.savefig(path, dpi=120, bbox_inches="tight")
        plt.close(fig)
    return fig


def load_study(out: str | os.PathLike[str], kind: str) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``(metrics, samples)`` of controller ``kind`` from a saved study ``out/<kind>/chunk_*.npz``
    (:func:`jaxaero.thesis.sls_studies.run_study`), concatenated in rollout order; nothing is recomputed."""
    files = sorted(pathlib.Path(out, kind).glob("chunk_*.npz"))
    if not files:
        raise FileNotFoundError(f"no chunk_*.npz under {pathlib.Path(out, kind)}")
    parts = []
    for f in files:
        with np.load(f) as z:
            parts.append({k: z[k] for k in z.files})
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return (
        {k[2:]: v for k, v in cat.items() if k.startswith("m:")},
        {k[2:]: v for k, v in cat.items() if k.startswith("s:")},
    )
