"""Figs. 6.7-6.11 for the policies trained by ``jaxaero reproduce ch6-authors``: the hover test and the figure-8.

``jaxaero reproduce ch6-authors-eval --run DIR [--out OUT]`` loads the study in ``DIR``
(:func:`jaxaero.thesis.ch6_authors.load`) and flies the mean action of every Fig. 6.5 policy (the
3 rewards x 6 seeds; ``--grid`` adds the Table 6.1 runs) in the plant it was trained on
(:mod:`jaxaero.rl.evaluate_authors`), all runs of a batch in one vmapped program:

* the hover test of Section 6.3.3 for ``--hover-t`` s (10) from rest, rotors stopped as at the
  training reset: from the reset point itself (``origin``, how the policies were trained), from
  ``p(0) = [1, 1, 0]`` m (``p0``, how the thesis's Figs. 6.7-6.10 start) and from ``--hover-n``
  perturbed starts around ``p0`` (the success rate). Per run and start: the final position error,
  stayed up (never terminated), success (ends within 0.2 m, 0.1 m/s and 5 deg), the final speed and
  tilt, and the oscillation of the wrench ``[T, tau]`` that the rotors produce (the RMS change of the
  torque between control periods, its half peak-to-peak and the roll/pitch spread over the last 2 s).
  Per reward: the counts and the medians over the runs that stayed up, and which reward has the smallest
  torque and attitude oscillation from ``p0`` (the thesis: r_c).
* the figure-8 of Fig. 6.11 for every run (the policy fed its state relative to the moving reference,
  the velocity error clipped to 0.5 m/s), against the PD (6.29) on the (6.23) model: the RMSE.

The best policy of a reward is its run with the highest mean training return over the last 100 epochs
(the training's own measure, not the evaluation's). Writes ``OUT/ch6_authors_eval.json``,
``OUT/fig6_7_10_authors.png`` (thrust, torque, position and roll/pitch of each reward's best policy from
``p0``) and ``OUT/fig6_11_authors.png`` (their figure-8 error and the PD's), atomically; without
matplotlib the JSON only. ``OUT`` defaults to ``DIR``.
"""

from __future__ import annotations

import argparse
import pathlib
import time
from typing import Any, Callable, Sequence

import jax
import numpy as np

from jaxaero import io
from jaxaero.rl import evaluate_authors as ea
from jaxaero.rl import tasks
from jaxaero.rl.envs import AuthorsEnvConfig
from jaxaero.thesis import ch6_authors as ca

__all__ = ["STARTS", "OSCILLATION", "study_dir", "evaluate", "summarise", "plot_hover", "plot_figure8", "main"]

#: the named hover starts: rows 0 and 1 of :func:`jaxaero.rl.evaluate_authors.hover_starts`
STARTS = ("origin", "p0")
#: the oscillation metrics compared between the rewards (Figs. 6.7, 6.8 and 6.10)
OSCILLATION = ("incr_rms_tau", "ss_p2p_tau", "ss_tilt_std")
#: the command's example (its --help and the reproduce table)
EXAMPLE = "jaxaero reproduce ch6-authors-eval --run runs/ch6_authors --hover-n 100"
_PER_START = ("final_pos_err", "final_speed", "final_tilt") + OSCILLATION + ("std_tau", "ss_pos_err")


def _log(msg: str) -> None:
    print(f"[ch6_authors_eval {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def study_dir(path: pathlib.Path) -> pathlib.Path:
    """The run directory of a study: ``path/run`` (the ``--out`` of ``ch6-authors``) or ``path`` itself."""
    path = pathlib.Path(path)
    for d in (path / "run", path):
        if (d / "meta.json").exists():
            return d
    raise FileNotFoundError(f"{path} holds no ch6-authors study (no run/meta.json or meta.json)")


def _batched(fn: Callable[[Any], dict], params: Any, n: int, batch: int) -> dict[str, np.ndarray]:
    """``fn`` over the leading axis of ``params`` in batches of ``batch`` runs (the last one padded with
    repeats of the last run, so one program serves every batch), as NumPy."""
    parts: list[dict] = []
    batch = min(batch, n)
    for i in range(0, n, batch):
        idx = np.minimum(np.arange(i, i + batch), n - 1)
        out = jax.device_get(fn(jax.tree_util.tree_map(lambda a: a[idx], params)))
        parts.append({k: np.asarray(v)[: min(batch, n - i)] for k, v in out.items()})
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def evaluate(
    cfg: Any,
    params: Any,
    *,
    hover_n: int = tasks.HOVER_N,
    hover_t: float = tasks.HOVER_T,
    fig8_t: float = tasks.FIG8_T,
    batch: int = 32,
) -> dict[str, dict[str, np.ndarray]]:
    """Every policy of ``params`` (stacked on a leading axis; ``cfg`` the study's :class:`~jaxaero.rl.ppo.PPOConfig`)
    through the hover test from :func:`~jaxaero.rl.evaluate_authors.hover_starts` ``(hover_n)`` (``hover``:
    the :data:`~jaxaero.rl.evaluate_authors.METRICS` as ``(R, hover_n + 2)``) and the figure-8 (``fig8``:
    ``rmse``, ``stayed_up`` ``(R,)``)."""
    env = cfg.env
    n = int(jax.tree_util.tree_leaves(params)[0].shape[0])
    starts = ea.hover_starts(hover_n)

    def hover(p: Any) -> dict:
        return ea.hover_test(ea.mean_policy(p), env, starts, t_final=hover_t, trajectories=False)

    def fig8(p: Any) -> dict:
        r = ea.figure8_tracking(ea.mean_policy(p), env, t_final=fig8_t)
        return {"rmse": r["rmse"], "stayed_up": r["stayed_up"]}

    _log(f"hover test: {n} runs x {starts.shape[0]} starts x {hover_t:g} s ({ea.n_actions(env, hover_t)} actions)")
    hov = _batched(jax.jit(jax.vmap(hover)), params, n, batch)
    _log(f"figure-8: {n} runs x {fig8_t:.2f} s")
    f8 = _batched(jax.jit(jax.vmap(fig8)), params, n, batch)
    return {"hover": hov, "fig8": f8}


def _stats(x: np.ndarray) -> dict[str, float | None]:
    x = np.asarray(x, float)
    if not x.size:
        return {"median": None, "min": None, "max": None}
    return {"median": float(np.median(x)), "min": float(np.min(x)), "max": float(np.max(x))}


def _group(runs_ix: Sequence[int], hov: dict, f8: dict, pd_rmse: float) -> dict:
    """Counts and statistics over the runs ``runs_ix`` (the medians over the runs that stayed up)."""
    ix = np.asarray(runs_ix, int)
    out: dict[str, Any] = {"n_runs": int(ix.size)}
    for j, name in enumerate(STARTS):
        up = hov["stayed_up"][ix, j]
        d: dict[str, Any] = {"n_stayed_up": int(up.sum()), "n_success": int(hov["success"][ix, j].sum())}
        for k in _PER_START:
            d[k] = _stats(hov[k][ix, j][up])
        out[name] = d
    if hov["success"].shape[1] > len(STARTS):
        rate = hov["success"][ix, len(STARTS) :].mean(axis=1)
        out["perturbed_success_rate"] = {**_stats(rate), "mean": float(rate.mean())}
    up8 = f8["stayed_up"][ix]
    out["fig8"] = {
        "n_stayed_up": int(up8.sum()),
        "rmse": _stats(f8["rmse"][ix][up8]),
        "n_better_than_pd": int(np.sum(up8 & (f8["rmse"][ix] < pd_rmse))),
    }
    return out


def summarise(
    runs: Sequence[tuple[str, int, int]], train: dict, res: dict, pd: dict, *, hover_n: int, hover_t: float
) -> dict:
    """The JSON of the command: per run, per reward (set 0) and, for grid runs, per set; ``train`` is
    :func:`jaxaero.thesis.ch6_authors.summarise` of the study, ``res`` the selected runs' :func:`evaluate`
    (in the order of ``runs``), ``pd`` :func:`jaxaero.rl.evaluate_authors.pd_figure8`."""
    hov, f8, pd_rmse = res["hover"], res["fig8"], float(pd["rmse"])
    ends = {(x["reward"], x["seed"], x["set"]): x["end_mean_last100"] for x in train["runs"]}
    rows = []
    for i, (r, s, k) in enumerate(runs):
        row: dict[str, Any] = {"reward": r, "seed": s, "set": k, "train_end_mean_last100": ends[(r, s, k)]}
        for j, name in enumerate(STARTS):
            row[name] = {m: (bool if m in ("stayed_up", "success") else float)(hov[m][i, j]) for m in ea.METRICS}
        if hov["success"].shape[1] > len(STARTS):
            row["perturbed_success_rate"] = float(hov["success"][i, len(STARTS) :].mean())
        row["fig8_rmse"], row["fig8_stayed_up"] = float(f8["rmse"][i]), bool(f8["stayed_up"][i])
        rows.append(row)
    per_reward: dict[str, Any] = {}
    for r in dict.fromkeys(r for r, _, k in runs if k == 0):
        ix = [i for i, (rr, _, k) in enumerate(runs) if rr == r and k == 0]
        best = max(ix, key=lambda i: ends[runs[i]])
        per_reward[r] = {
            **_group(ix, hov, f8, pd_rmse),
            "best": {"seed": runs[best][1], **{name: rows[best][name] for name in STARTS}},
        }
        per_reward[r]["best"]["fig8_rmse"] = rows[best]["fig8_rmse"]
        per_reward[r]["best"]["fig8_stayed_up"] = rows[best]["fig8_stayed_up"]
    smallest = {}
    for m in OSCILLATION:
        med = {r: d["p0"][m]["median"] for r, d in per_reward.items() if d["p0"][m]["median"] is not None}
        smallest[m] = min(med, key=lambda r: med[r]) if med else None
    out: dict[str, Any] = {
        "hover": {"starts": list(STARTS), "perturbed_starts": hover_n, "t_final": hover_t, "rotors": "stopped"},
        "pd_fig8": {"rmse": pd_rmse, "diverged": bool(pd["diverged"])},
        "runs": rows,
        "per_reward": per_reward,
        "smallest_oscillation_from_p0": smallest,
        "rc_smallest_oscillation": bool(smallest) and all(v == "rc" for v in smallest.values()),
    }
    sets = sorted({k for _, _, k in runs if k > 0})
    if sets:
        out["per_set"] = {
            str(k): {
                "thesis_set": ca.thesis_set(k),
                **_group([i for i, x in enumerate(runs) if x[2] == k], hov, f8, pd_rmse),
            }
            for k in sets
        }
    return out


def _traces(env: Any, params: Any, idx: Sequence[int], hover_t: float, fig8_t: float) -> tuple[dict, dict]:
    """The hover flights from ``p0`` and the figure-8 errors of the runs ``idx`` (for the figures)."""
    sub = jax.tree_util.tree_map(lambda a: a[np.asarray(idx)], params)
    p0 = ea.hover_starts(0)[1:2]
    hov = jax.jit(jax.vmap(lambda p: ea.hover_test(ea.mean_policy(p), env, p0, t_final=hover_t)))(sub)
    f8 = jax.jit(jax.vmap(lambda p: ea.figure8_tracking(ea.mean_policy(p), env, t_final=fig8_t)))(sub)
    return jax.device_get(hov), jax.device_get(f8)


def plot_hover(rewards: Sequence[str], hov: dict, path: pathlib.Path) -> pathlib.Path:
    """Figs. 6.7-6.10: thrust, torque, position and roll/pitch of each reward's best policy from ``p0``
    (``hov``: :func:`jaxaero.rl.evaluate_authors.hover_test` with trajectories, vmapped over the rewards)."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    t, ta = np.asarray(hov["t"][0]), np.asarray(hov["t"][0][:-1])
    rows = (
        ("thrust T [N] (Fig. 6.7)", lambda i: [(ta, hov["wrench"][i, 0, :, 0], "T")]),
        ("torque [N m] (Fig. 6.8)", lambda i: [(ta, hov["wrench"][i, 0, :, 1 + c], f"tau{c + 1}") for c in range(3)]),
        ("position [m] (Fig. 6.9)", lambda i: [(t, hov["pose"][i, 0, :, c], f"p{c + 1}") for c in range(3)]),
        (
            "roll, pitch [rad] (Fig. 6.10)",
            lambda i: [(t, hov["pose"][i, 0, :, 3 + c], n) for c, n in enumerate(("roll", "pitch"))],
        ),
    )
    fig, axes = plt.subplots(len(rows), len(rewards), figsize=(4.4 * len(rewards), 9.0), sharex=True, squeeze=False)
    for col, r in enumerate(rewards):
        for row, (label, lines) in enumerate(rows):
            ax = axes[row][col]
            for x, y, name in lines(col):
                ax.plot(x, np.asarray(y), lw=0.8, label=name)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6, loc="upper right")
            if col == 0:
                ax.set_ylabel(label, fontsize=8)
        axes[0][col].set_title(f"{r[0]}_{r[1]}: best policy from p(0) = [1, 1, 0]", fontsize=9)
        axes[-1][col].set_xlabel("t [s]")
    fig.tight_layout()
    out = io.save_figure(fig, path, dpi=120)
    plt.close(fig)
    return out


def plot_figure8(rewards: Sequence[str], f8: dict, pd: dict, path: pathlib.Path) -> pathlib.Path:
    """Fig. 6.11: the figure-8 position error of each reward's best policy and of the PD (6.29)."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, ax = plt.subplots(figsize=(7.0, 3.8))
    for i, r in enumerate(rewards):
        t = np.asarray(f8["t"][i][:-1])
        ax.plot(t, np.asarray(f8["err"][i]), lw=1.0, label=f"{r[0]}_{r[1]}, RMSE {float(f8['rmse'][i]):.2f} m")
    ax.plot(np.asarray(pd["t"]), np.asarray(pd["err"]), lw=1.0, color="k", label=f"PD (6.29), RMSE {pd['rmse']:.2f} m")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|p - p_r| [m]")
    ax.set_title("figure-8 tracking error (Fig. 6.11)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    out = io.save_figure(fig, path, dpi=130)
    plt.close(fig)
    return out


def configure(ap: argparse.ArgumentParser) -> None:
    """The arguments of ``jaxaero reproduce ch6-authors-eval``."""
    from jaxaero._cli_args import float_in, int_at_least  # noqa: PLC0415

    ap.add_argument("--run", type=pathlib.Path, required=True, help="the --out of ch6-authors (or its run/)")
    ap.add_argument("--out", type=pathlib.Path, default=None, help="where to write (default: --run)")
    ap.add_argument("--grid", action="store_true", help="also evaluate the Table 6.1 grid runs")
    ap.add_argument("--hover-n", type=int_at_least(0), default=tasks.HOVER_N, help="perturbed starts around p0")
    ap.add_argument("--hover-t", type=float_in(0.0, float("inf"), lo_open=True), default=tasks.HOVER_T, help="[s]")
    ap.add_argument("--fig8-t", type=float_in(0.0, float("inf"), lo_open=True), default=tasks.FIG8_T, help="[s]")
    ap.add_argument("--batch", type=int_at_least(1), default=32, help="runs per compiled batch")


def run(a: argparse.Namespace) -> int:
    """Evaluate, summarise and plot with the parsed arguments ``a``."""
    run_dir = study_dir(a.run)
    out_dir = pathlib.Path(a.out) if a.out is not None else run_dir.parent
    cfg, runs, rs, log = ca.load(run_dir)
    if not isinstance(cfg.env, AuthorsEnvConfig):
        raise ValueError(f"{run_dir}: its configuration's env is not the authors' protocol (AuthorsEnvConfig)")
    epochs = int(np.asarray(rs.iteration).reshape(-1)[0])
    _log(f"device {jax.devices()[0].device_kind}; {len(runs)} runs at epoch {epochs} in {run_dir}")
    sel = [i for i, (_, _, k) in enumerate(runs) if k == 0 or a.grid]
    if not sel:
        raise ValueError(f"{run_dir} holds no Fig. 6.5 runs (set 0); pass --grid to evaluate its grid runs")
    params = jax.tree_util.tree_map(lambda x: x[np.asarray(sel)], rs.params)
    res = evaluate(cfg, params, hover_n=a.hover_n, hover_t=a.hover_t, fig8_t=a.fig8_t, batch=a.batch)
    _log("PD (6.29) figure-8 on the (6.23) model")
    pd = ea.pd_figure8(a.fig8_t)
    chosen = [runs[i] for i in sel]
    summary = summarise(chosen, ca.summarise(runs, log), res, pd, hover_n=a.hover_n, hover_t=a.hover_t)
    cmd = f"jaxaero reproduce ch6-authors-eval --run {a.run}" + (" --grid" if a.grid else "")
    for k, d in (("hover-n", tasks.HOVER_N), ("hover-t", tasks.HOVER_T), ("fig8-t", tasks.FIG8_T)):
        v = getattr(a, k.replace("-", "_"))
        cmd += f" --{k} {v:g}" if v != d else ""
    summary.update(
        epochs=epochs, device=jax.devices()[0].device_kind, jax=jax.__version__, plant=cfg.env.plant, command=cmd
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    io.write_json(out_dir / "ch6_authors_eval.json", summary)
    rewards = list(summary["per_reward"])
    import importlib.util  # noqa: PLC0415

    if importlib.util.find_spec("matplotlib") is None:
        _log("matplotlib is not installed (pip install 'jaxaero[plot]'): the figures are not drawn")
    elif rewards:
        _log("figures: Figs. 6.7-6.10 and 6.11 of each reward's best policy")
        best = [chosen.index((r, summary["per_reward"][r]["best"]["seed"], 0)) for r in rewards]
        hov, f8 = _traces(cfg.env, params, best, a.hover_t, a.fig8_t)
        plot_hover(rewards, hov, out_dir / "fig6_7_10_authors.png")
        plot_figure8(rewards, f8, pd, out_dir / "fig6_11_authors.png")
    for r, d in summary["per_reward"].items():
        p0 = d["p0"]
        _log(
            f"{r}: from p0 {p0['n_stayed_up']}/{d['n_runs']} stayed up, {p0['n_success']} succeed, final error "
            f"median {_fmt(p0['final_pos_err']['median'])} m, torque RMS change {_fmt(p0['incr_rms_tau']['median'])} "
            f"N m; from the origin {d['origin']['n_stayed_up']} up, {d['origin']['n_success']} succeed; figure-8 RMSE "
            f"median {_fmt(d['fig8']['rmse']['median'])} m (best policy {d['best']['fig8_rmse']:.2f} m)"
        )
    _log(
        f"PD figure-8 RMSE {summary['pd_fig8']['rmse']:.2f} m; smallest oscillation from p0: "
        + ", ".join(f"{m} {r}" for m, r in summary["smallest_oscillation_from_p0"].items())
    )
    _log(f"wrote {out_dir / 'ch6_authors_eval.json'}")
    return 0


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"


def main(argv: Sequence[str] | None = None) -> int:
    """``jaxaero reproduce ch6-authors-eval`` with the command-line arguments ``argv``."""
    ap = argparse.ArgumentParser(
        prog="jaxaero reproduce ch6-authors-eval",
        description=__doc__.split("\n")[0],
        epilog=f"example:\n  {EXAMPLE}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    configure(ap)
    return run(ap.parse_args(argv))
