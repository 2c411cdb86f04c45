"""Fig. 6.5 and Table 6.1 under the authors' training protocol, every run in one vmapped program.

``jaxaero reproduce ch6-authors --epochs N --out DIR`` trains the ``authors`` preset
(:func:`jaxaero.rl.ppo.preset`: Spinning Up's PPO on the voltage-driven quadrotor of
:mod:`jaxaero.models.rlschool`, 4000 steps per epoch, 10 ms actions, 10 s episodes) for every
reward x seed as ONE program (the reward enters as the traced weights ``(w_p, w_tau)``), in chunks
of ``--chunk`` epochs. ``--table6-1`` adds the hyperparameter grid of Section 6.3.3 (Table 6.1, Fig. 6.6):
the 27 combinations of :func:`jaxaero.thesis.ch6.grid` ``(lambda, eps, alpha, beta)`` on r_c x
``--grid-seeds`` seeds, in the same program (the hyperparameters are traced :class:`~jaxaero.rl.ppo.HParams`).
A run is ``(reward, seed, set)``: set 0 is the preset's hyperparameters (the authors' training script:
lambda 0.95, eps 0.2, alpha 3e-4, beta 4e-4), set k = 1..27 the k-th grid combination. After each chunk the runner states and the per-epoch logs are written
atomically to ``DIR/run/``; the same command resumes from there. ``--wall-limit S`` stops before a
chunk would end past S seconds of this call, and the results are written either way:

* ``DIR/ch6_authors.json``: per run the mean episode return of the first epoch, its mean over the
  last 100 epochs, its maximum, the first epoch whose 10-epoch running mean passes +5,000, and the
  mean episode length over the last 100 epochs; per reward the counts against the authors' logs
  (:data:`AUTHORS`).
* ``DIR/fig6_5_authors.png``: mean episode return against epoch, one panel per reward, 6 seeds each,
  with the band in which the authors' runs ended.
* with ``--table6-1``, ``table6_1`` in the JSON (per set: the seeds' end levels, how many pass the
  success level, the first epoch the seed-mean passes +5,000) and ``DIR/fig6_6_authors.png`` (the
  seed-mean return of every combination, the successful ones labelled).
* ``DIR/run/log.npz``: every per-epoch metric of every run (``v_avg`` = mean return of the episodes
  that ended in the epoch, ``episode_length``, ``actor_steps`` = policy steps before the KL stop,
  ``kl``, ``sigma``, ``crash_rate``).

Options: ``--rewards``, ``--seeds``, ``--plant {rlschool,thesis}``, ``--substeps`` (9 as the authors'
runs; 10 for the intended timing), ``--rollout-unroll`` (fewer loop trips on an accelerator),
``--summarise`` (no training: the JSON, the figures and the printed outcome of the study stored in ``DIR``,
e.g. one trained elsewhere; the training calls' device and timing are kept from its JSON).
"""

from __future__ import annotations

import argparse
import functools
import json
import pathlib
import time
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero import io
from jaxaero.thesis import ch6
from jaxaero.rl import ppo
from jaxaero.rl.envs import REWARD_WEIGHTS

__all__ = [
    "AUTHORS",
    "GRID_SUCCESS",
    "THESIS_TABLE6_1",
    "study_runs",
    "run_hparams",
    "thesis_set",
    "train",
    "load",
    "summarise",
    "report",
    "plot",
    "main",
]

#: what the authors' logs show (6 seeds per reward; mean episode return per epoch): the start range, the
#: end range (mean over each run's last 100 epochs) and how many of 6 runs end above a level
AUTHORS: dict[str, Any] = {
    "epochs_logged": [3870, 3990],
    "start_range": [-5800, -900],
    "rb": {"end_range": [5600, 8100], "above": 5600, "n_above": 6},
    "ra": {"above": 4000, "n_above": 4},
    "rc": {"above": 3900, "n_above": 3},
    "others_end_range": [-5000, 900],
    "pass_5000_epochs": [1000, 2500],
    "final_episode_length": [500, 990],
}
#: Table 6.1 under this protocol: a run succeeds when its mean return over the last 100 epochs passes the
#: level above which the authors' successful r_c runs ended (+3,900: the policy holds the hover band for
#: most of the 10 s episode); a combination succeeds when ``min_seeds`` of its seeds succeed (as
#: :func:`jaxaero.rl.grid.run_grid`)
GRID_SUCCESS: dict[str, Any] = {"above": 3900.0, "min_seeds": 4, "reward": "rc"}
#: the thesis's Table 6.1, the combinations that trained there (its sets 1-5) as ``(lambda, eps, alpha, beta)``;
#: the grid of this runner numbers every combination of :func:`jaxaero.thesis.ch6.grid` instead (1..27)
THESIS_TABLE6_1 = ch6.TABLE_6_1
LOG_KEYS = ("v_avg", "episode_length", "actor_steps", "kl", "sigma", "crash_rate", "episodes")


def _log(msg: str) -> None:
    print(f"[ch6_authors {time.strftime('%H:%M:%S')}] {msg}", flush=True)


@functools.lru_cache(maxsize=4)
def _programs(cfg: ppo.PPOConfig) -> tuple[Callable[..., Any], Callable[..., Any]]:
    """Jitted ``init(keys, w, hp)`` and ``run(rs, w, n)`` over runs whose reward weights are ``w (R, 2)``
    and whose hyperparameters are ``hp`` (an :class:`~jaxaero.rl.ppo.HParams` of ``(R,)`` arrays)."""

    def train_of(w: jax.Array) -> Any:
        return ppo.make_train(cfg, ppo.make_env(cfg, reward_weights=(w[0], w[1])))

    init = jax.jit(jax.vmap(lambda k, w, h: train_of(w).init(k, h)))

    def run(rs: Any, w: jax.Array, n: int) -> Any:
        return jax.vmap(lambda r, ww: train_of(ww).run(r, n))(rs, w)

    return init, jax.jit(run, static_argnums=2)


def study_runs(
    rewards: Sequence[str] = ("ra", "rb", "rc"),
    seeds: Sequence[int] = tuple(range(6)),
    *,
    table6_1: bool = False,
    grid_seeds: Sequence[int] = tuple(range(6)),
) -> list[tuple[str, int, int]]:
    """The runs ``(reward, seed, set)`` of Fig. 6.5 (set 0, every reward x seed), then, with ``table6_1``,
    of Table 6.1 (r_c x sets 1..27 x ``grid_seeds``)."""
    from jaxaero.thesis import ch6  # noqa: PLC0415

    for r in rewards:
        if r not in REWARD_WEIGHTS:
            raise ValueError(f"reward {r!r} is invalid: must be one of {sorted(REWARD_WEIGHTS)}")
    runs = [(r, int(s), 0) for r in rewards for s in seeds]
    if table6_1:
        runs += [(GRID_SUCCESS["reward"], int(s), k) for k in range(1, len(ch6.grid()) + 1) for s in grid_seeds]
    if not runs:
        raise ValueError("no runs: give --rewards and --seeds, or --table6-1 with --grid-seeds")
    return runs


def run_hparams(cfg: ppo.PPOConfig, sets: Sequence[int]) -> ppo.HParams:
    """Stacked :class:`~jaxaero.rl.ppo.HParams` of the hyperparameter ``sets`` (0: the preset's; k >= 1:
    the k-th combination of :func:`jaxaero.thesis.ch6.grid`)."""
    from jaxaero.thesis import ch6  # noqa: PLC0415

    combos = ch6.grid()
    rows = []
    for k in sets:
        if not 0 <= k <= len(combos):
            raise ValueError(f"hyperparameter set {k} is invalid: must be in [0, {len(combos)}]")
        if k == 0:
            rows.append(tuple(float(getattr(cfg, f)) for f in ppo.HParams._fields))
        else:
            lam, eps, a, b = combos[k - 1]
            rows.append((cfg.gamma, lam, eps, a, b, cfg.ent_coef))
    cols = np.asarray(rows, np.float64).T
    return ppo.HParams(*(jnp.asarray(c, jnp.float32) for c in cols))


def thesis_set(k: int) -> int | None:
    """The number in the thesis's Table 6.1 (1-5) of grid combination ``k`` (1..27), or None where the thesis
    lists it as not trained."""
    from jaxaero.thesis import ch6  # noqa: PLC0415

    combo = ch6.grid()[k - 1]
    hits = [i + 1 for i, c in enumerate(THESIS_TABLE6_1) if np.allclose(c, combo, rtol=1e-9, atol=0.0)]
    return hits[0] if hits else None


def _ident(cfg: ppo.PPOConfig, runs: Sequence[tuple[str, int, int]]) -> dict:
    """What a stored run must match to be resumed: the configuration without its epoch count (a run may
    be extended by a later call) and the runs."""
    import dataclasses  # noqa: PLC0415

    d = {"config": repr(dataclasses.replace(cfg, num_iterations=1)), "runs": [list(r) for r in runs]}
    return json.loads(json.dumps(d))


def _read(run_dir: pathlib.Path, template: Any) -> tuple[Any, dict[str, np.ndarray]]:
    """The stored runner states (shaped as ``template``) and epoch log of ``run_dir``."""
    state_path = run_dir / "state.npz"
    z = io.load_npz(state_path, "runner states", "delete it to start again")
    leaves = [z[f"leaf_{i:05d}"] for i in range(len(z))]
    tl, td = jax.tree_util.tree_flatten(template)
    if len(leaves) != len(tl) or any(a.shape != b.shape for a, b in zip(leaves, tl)):
        raise ValueError(f"{state_path} does not match this configuration's runner state")
    rs = jax.tree_util.tree_unflatten(td, [jnp.asarray(x, t.dtype) for x, t in zip(leaves, tl)])
    lz = io.load_npz(run_dir / "log.npz", "epoch log")
    return rs, {k: lz[k] for k in LOG_KEYS}


def config(
    epochs: int = 4000, plant: str = "rlschool", substeps: int = 9, rollout_unroll: int = 1, **overrides: Any
) -> ppo.PPOConfig:
    """The ``authors`` preset as this runner trains it (the reward enters per run as traced weights);
    ``overrides`` go to :func:`jaxaero.rl.ppo.preset` (e.g. ``num_steps`` for a short test)."""
    for name, v in (("epochs", epochs), ("substeps", substeps), ("rollout_unroll", rollout_unroll)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{name} = {v!r} is invalid: must be an int >= 1")
    return ppo.preset(
        "authors",
        "rb",
        num_iterations=int(epochs),
        rollout_unroll=int(rollout_unroll),
        env_plant=plant,
        env_substeps=int(substeps),
        **overrides,
    )


def load(run_dir: pathlib.Path) -> tuple[ppo.PPOConfig, list[tuple[str, int, int]], Any, dict]:
    """A stored study: ``(cfg, runs, runner_state, log)``; ``runner_state.params`` holds the policies of
    every run stacked on a leading axis (evaluate them with :mod:`jaxaero.thesis.ch6_authors_eval`)."""
    run_dir = pathlib.Path(run_dir)
    meta = io.read_json(run_dir / "meta.json", "run metadata")
    if "preset" not in meta or "runs" not in meta:
        raise ValueError(f"{run_dir / 'meta.json'} does not describe a ch6-authors study (no preset/runs)")
    cfg = config(**meta["preset"])
    runs = [(str(r), int(s), int(k)) for r, s, k in meta["runs"]]
    keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray([s for _, s, _ in runs]))
    w = jnp.asarray([REWARD_WEIGHTS[r] for r, _, _ in runs], jnp.float32)
    if meta.get("ident") != _ident(cfg, runs):
        raise ValueError(f"{run_dir / 'meta.json'}: its configuration does not rebuild from its preset arguments")
    init, _ = _programs(cfg)
    template = jax.eval_shape(init, keys, w, run_hparams(cfg, [k for _, _, k in runs]))
    rs, log = _read(run_dir, template)
    return cfg, runs, rs, log


def train(
    cfg: ppo.PPOConfig,
    runs: list[tuple[str, int, int]],
    run_dir: pathlib.Path,
    chunk: int = 50,
    wall_limit: float | None = None,
    preset: dict | None = None,
) -> tuple[list[tuple[str, int, int]], dict, dict]:
    """Train every run ``(reward, seed, set)`` (:func:`study_runs`) of ``cfg`` in one vmapped program,
    chunked and resumable. ``preset`` (the keyword arguments of :func:`config` that built ``cfg``) is
    stored so that :func:`load` can rebuild the study.

    Returns ``(runs, log {key: (R, epochs)}, info)``."""
    t0 = time.perf_counter()
    runs = [(r, int(s), int(k)) for r, s, k in runs]
    keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray([s for _, s, _ in runs]))
    w = jnp.asarray([REWARD_WEIGHTS[r] for r, _, _ in runs], jnp.float32)
    hp = run_hparams(cfg, [k for _, _, k in runs])
    init, run = _programs(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    ident = _ident(cfg, runs)
    state_path, log_path, meta_path = run_dir / "state.npz", run_dir / "log.npz", run_dir / "meta.json"
    template = jax.eval_shape(init, keys, w, hp)
    log = {k: np.zeros((len(runs), 0), np.float32) for k in LOG_KEYS}
    walls: list = []
    if state_path.exists() and meta_path.exists():
        meta = io.read_json(meta_path, "run metadata")
        if meta.get("ident") != ident:
            raise ValueError(f"{run_dir} holds runs of another configuration or set of runs; use another --out")
        rs, log = _read(run_dir, template)
        walls = meta.get("chunk_walls_s", [])
        _log(f"resuming {len(runs)} runs at epoch {int(rs.iteration[0])} from {run_dir}")
    else:
        _log(f"compiling and initialising {len(runs)} runs ({cfg.num_envs} x {cfg.num_steps} steps per epoch)")
        rs = init(keys, w, hp)
    done, total = int(rs.iteration[0]), cfg.num_iterations
    while done < total:
        n = min(chunk, total - done)
        t1 = time.perf_counter()
        if wall_limit is not None and walls and t1 - t0 + 1.1 * np.median(walls[-3:]) * n / chunk > wall_limit:
            _log(
                f"stopping at epoch {done} of {total}: the next chunk would pass --wall-limit {wall_limit:.0f} s "
                f"(run the same command again to continue)"
            )
            break
        rs, m = run(rs, w, n)
        jax.block_until_ready(rs)
        walls.append(time.perf_counter() - t1)
        done = int(rs.iteration[0])
        for k in LOG_KEYS:
            log[k] = np.concatenate([log[k], np.asarray(m[k], np.float32).reshape(len(runs), n)], axis=1)
        leaves = jax.tree_util.tree_leaves(jax.device_get(rs))
        io.save_npz(state_path, False, **{f"leaf_{i:05d}": np.asarray(x) for i, x in enumerate(leaves)})
        io.save_npz(log_path, False, **log)
        io.write_json(
            meta_path,
            {"ident": ident, "epochs_done": done, "chunk_walls_s": walls, "runs": ident["runs"], "preset": preset},
        )
        groups = dict.fromkeys((rr, k > 0) for rr, _, k in runs)
        med = {
            f"{r}{' grid' if g else ''}": float(
                np.median([log["v_avg"][i, -1] for i, (rr, _, k) in enumerate(runs) if (rr, k > 0) == (r, g)])
            )
            for r, g in groups
        }
        _log(
            f"epoch {done}/{total}: chunk of {n} in {walls[-1]:.1f} s ({walls[-1] / n:.3f} s/epoch for "
            f"{len(runs)} runs); median return " + ", ".join(f"{r} {v:.0f}" for r, v in med.items())
        )
    info = {
        "complete": done >= total,
        "epochs_done": done,
        "epochs_planned": total,
        "chunk": chunk,
        "chunk_walls_s": walls,
        "wall_s_this_call": time.perf_counter() - t0,
    }
    return runs, log, info


def _running(x: np.ndarray, k: int = 10) -> np.ndarray:
    c = np.cumsum(np.r_[0.0, x])
    out = np.full(len(x), np.nan)
    if len(x) >= k:
        out[k - 1 :] = (c[k:] - c[:-k]) / k
    return out


def summarise(runs: Sequence[tuple[str, int, int]], log: dict[str, np.ndarray]) -> dict:
    """Per-run numbers, per reward (set 0) beside :data:`AUTHORS` and, for the grid runs, Table 6.1 under
    :data:`GRID_SUCCESS` (see the module docstring)."""
    from jaxaero.thesis import ch6  # noqa: PLC0415

    rows: list[dict[str, Any]] = []
    for i, (r, s, k) in enumerate(runs):
        v, L = log["v_avg"][i], log["episode_length"][i]
        tail = slice(max(0, len(v) - 100), len(v))
        hit = np.nonzero(_running(v) > 5000)[0]
        rows.append(
            {
                "reward": r,
                "seed": s,
                "set": k,
                "epochs": int(len(v)),
                "start": float(v[0]) if len(v) else None,
                "end_mean_last100": float(np.mean(v[tail])) if len(v) else None,
                "max": float(np.max(v)) if len(v) else None,
                "first_epoch_running10_above_5000": int(hit[0]) + 1 if len(hit) else None,
                "episode_length_last100": float(np.mean(L[tail])) if len(v) else None,
                "actor_steps_last100": float(np.mean(log["actor_steps"][i][tail])) if len(v) else None,
            }
        )
    per_reward = {}
    for r in dict.fromkeys(x["reward"] for x in rows if x["set"] == 0):
        ends = [x["end_mean_last100"] for x in rows if x["reward"] == r and x["set"] == 0]
        lvl = AUTHORS[r]["above"]
        per_reward[r] = {
            "end_median": float(np.median(ends)),
            "end_min": float(np.min(ends)),
            "end_max": float(np.max(ends)),
            f"n_above_{lvl}": int(sum(e > lvl for e in ends)),
            "n_runs": len(ends),
            "authors_n_above": AUTHORS[r]["n_above"],
            "starts": [x["start"] for x in rows if x["reward"] == r and x["set"] == 0],
        }
    out = {"runs": rows, "per_reward": per_reward, "authors": AUTHORS}
    sets = sorted({x["set"] for x in rows if x["set"] > 0})
    if sets:
        combos, table = ch6.grid(), []
        for k in sets:
            idx = [i for i, x in enumerate(rows) if x["set"] == k]
            ends = [rows[i]["end_mean_last100"] for i in idx]
            hit = np.nonzero(_running(np.mean(log["v_avg"][idx], axis=0)) > 5000)[0]
            n_ok = int(sum(e > GRID_SUCCESS["above"] for e in ends))
            lam, eps, al, be = combos[k - 1]
            table.append(
                {
                    "set": k,
                    "thesis_set": thesis_set(k),
                    "lambda": lam,
                    "eps": eps,
                    "alpha": al,
                    "beta": be,
                    "seeds": len(idx),
                    "n_success": n_ok,
                    "success": n_ok >= min(GRID_SUCCESS["min_seeds"], len(idx)),
                    "end_median": float(np.median(ends)),
                    "end_min": float(np.min(ends)),
                    "end_max": float(np.max(ends)),
                    "first_epoch_seed_mean_above_5000": int(hit[0]) + 1 if len(hit) else None,
                }
            )
        out["table6_1"] = {
            "criterion": GRID_SUCCESS,
            "sets": table,
            "n_success": sum(t["success"] for t in table),
            "thesis_sets_success": [t["thesis_set"] for t in table if t["success"] and t["thesis_set"]],
        }
    return out


def plot(runs: Sequence[tuple[str, int, int]], log: dict[str, np.ndarray], path: pathlib.Path) -> pathlib.Path:
    """Fig. 6.5: mean episode return per epoch of the set-0 runs, a panel per reward, with the authors'
    end levels."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    rewards = list(dict.fromkeys(r for r, _, k in runs if k == 0))
    fig, axes = plt.subplots(1, len(rewards), figsize=(4.6 * len(rewards), 3.6), sharey=True, squeeze=False)
    for ax, r in zip(axes[0], rewards):
        for i, (rr, s, k) in enumerate(runs):
            if rr == r and k == 0:
                ax.plot(np.arange(1, log["v_avg"].shape[1] + 1), log["v_avg"][i], lw=0.8, label=f"seed {s}")
        if r == "rb":
            ax.axhspan(*AUTHORS["rb"]["end_range"], color="0.85", zorder=0, label="authors' end, 6/6")
        else:
            ax.axhline(
                AUTHORS[r]["above"], color="0.5", ls="--", lw=0.8, label=f"authors: {AUTHORS[r]['n_above']}/6 end above"
            )
        ax.axhspan(*AUTHORS["start_range"], color="0.93", zorder=0)
        ax.set_title(f"{r[0]}_{r[1]}")
        ax.set_xlabel("epoch (4000 steps)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, loc="lower right")
    axes[0][0].set_ylabel("mean episode return")
    fig.tight_layout()
    out = io.save_figure(fig, path, dpi=130)
    plt.close(fig)
    return out


def plot_table(
    runs: Sequence[tuple[str, int, int]], log: dict[str, np.ndarray], summary: dict, path: pathlib.Path
) -> pathlib.Path:
    """Fig. 6.6 under this protocol: the seed-mean return (10-epoch running mean) of every grid
    combination; the successful ones (Table 6.1) in colour and labelled, the others grey."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for t in summary["table6_1"]["sets"]:
        idx = [i for i, (_, _, k) in enumerate(runs) if k == t["set"]]
        y = _running(np.mean(log["v_avg"][idx], axis=0))
        x = np.arange(1, len(y) + 1)
        if t["success"]:
            th = f" (thesis {t['thesis_set']})" if t["thesis_set"] else ""
            lab = f"set {t['set']}{th}: lambda {t['lambda']}, eps {t['eps']}, alpha {t['alpha']:g}, beta {t['beta']:g}"
            ax.plot(x, y, lw=1.2, label=lab)
        else:
            ax.plot(x, y, lw=0.6, color="0.75", label="_failed")
    ax.axhline(GRID_SUCCESS["above"], color="0.4", ls="--", lw=0.8)
    ax.set_xlabel("epoch (4000 steps)")
    ax.set_ylabel("seed-mean return (10-epoch mean)")
    ax.set_title(
        f"Table 6.1 grid on r_c: {summary['table6_1']['n_success']} of {len(summary['table6_1']['sets'])} succeed"
    )
    ax.grid(alpha=0.3)
    if summary["table6_1"]["n_success"]:
        ax.legend(fontsize=6, loc="lower right")
    fig.tight_layout()
    out = io.save_figure(fig, path, dpi=130)
    plt.close(fig)
    return out


def configure(ap: argparse.ArgumentParser) -> None:
    """The arguments of ``jaxaero reproduce ch6-authors``."""
    from jaxaero._cli_args import int_at_least  # noqa: PLC0415

    ap.add_argument(
        "--epochs", type=int_at_least(1), default=4000, help="epochs per run (the authors logged 3870-3990)"
    )
    ap.add_argument("--out", type=pathlib.Path, required=True)
    ap.add_argument("--rewards", nargs="*", default=["ra", "rb", "rc"], choices=["ra", "rb", "rc"])
    ap.add_argument("--seeds", nargs="*", type=int, default=list(range(6)))
    ap.add_argument("--table6-1", action="store_true", help="also train the 27-set grid of Table 6.1 on r_c")
    ap.add_argument("--grid-seeds", nargs="+", type=int, default=list(range(6)), help="seeds per grid set")
    ap.add_argument("--chunk", type=int_at_least(1), default=50, help="epochs per compiled chunk and checkpoint")
    ap.add_argument("--wall-limit", type=float, default=None, help="stop before a chunk ends past S seconds")
    ap.add_argument("--plant", choices=["rlschool", "thesis"], default="rlschool")
    ap.add_argument("--substeps", type=int_at_least(1), default=9, help="physics steps per 10 ms action (authors: 9)")
    ap.add_argument(
        "--rollout-unroll", type=int_at_least(1), default=1, help="unroll of the rollout loop (accelerators)"
    )
    ap.add_argument(
        "--summarise", action="store_true", help="only summarise and plot the study stored in --out (no training)"
    )


def report(out: pathlib.Path, runs: Sequence[tuple[str, int, int]], log: dict[str, np.ndarray], extra: dict) -> dict:
    """Write ``out/ch6_authors.json`` (:func:`summarise` and ``extra``) and the figures, and print the outcome
    per reward and of Table 6.1 (which sets succeed). Returns the JSON."""
    res = {**summarise(runs, log), **extra}
    io.write_json(out / "ch6_authors.json", res)
    import importlib.util  # noqa: PLC0415

    if log["v_avg"].shape[1] and importlib.util.find_spec("matplotlib") is None:
        _log("matplotlib is not installed (pip install 'jaxaero[plot]'): the figures are not drawn")
    elif log["v_avg"].shape[1]:
        if res["per_reward"]:
            plot(runs, log, out / "fig6_5_authors.png")
        if "table6_1" in res:
            plot_table(runs, log, res, out / "fig6_6_authors.png")
    for r, d in res["per_reward"].items():
        _log(
            f"{r}: end (last 100 epochs) median {d['end_median']:.0f} [{d['end_min']:.0f}, {d['end_max']:.0f}]; "
            f"{d[[k for k in d if k.startswith('n_above')][0]]}/{d['n_runs']} above {AUTHORS[r]['above']} "
            f"(authors {d['authors_n_above']}/6)"
        )
    if "table6_1" in res:
        t = res["table6_1"]["sets"]
        ok = [f"{x['set']}" + (f" (thesis {x['thesis_set']})" if x["thesis_set"] else "") for x in t if x["success"]]
        fast = [x for x in t if x["success"] and x["first_epoch_seed_mean_above_5000"] is not None]
        first = min(fast, key=lambda x: x["first_epoch_seed_mean_above_5000"]) if fast else None
        lams = sorted({x["lambda"] for x in t if x["success"]})
        _log(
            f"Table 6.1: {len(ok)} of {len(t)} sets succeed: {', '.join(ok) or 'none'}; lambda of those: {lams}"
            + (
                f"; fastest set {first['set']} (seed mean past +5,000 at epoch {first['first_epoch_seed_mean_above_5000']})"
                if first
                else ""
            )
            + " (the thesis: 5 of 27, set 3 fastest, only lambda = 0.95)"
        )
    return res


def run(a: argparse.Namespace) -> int:
    """Train, summarise and plot with the parsed arguments ``a`` (the same command resumes); with
    ``a.summarise`` only summarise and plot the study stored in ``a.out``."""
    if a.summarise:
        _, runs, _, log = load(a.out / "run")
        meta = io.read_json(a.out / "run" / "meta.json", "run metadata")
        old = a.out / "ch6_authors.json"
        # the device and timing of the training calls, which this call does not repeat
        kept = (
            {k: v for k, v in io.read_json(old, "results").items() if k in ("train", "device", "jax", "command")}
            if old.exists()
            else {}
        )
        extra = {"epochs_done": int(meta["epochs_done"]), "preset": meta["preset"], **kept}
        _log(f"{len(runs)} runs at epoch {extra['epochs_done']} in {a.out / 'run'} (not trained further)")
        report(a.out, runs, log, extra)
        return 0
    preset = {"epochs": a.epochs, "plant": a.plant, "substeps": a.substeps, "rollout_unroll": a.rollout_unroll}
    cfg = config(**preset)
    runs = study_runs(a.rewards, a.seeds, table6_1=a.table6_1, grid_seeds=a.grid_seeds)
    a.out.mkdir(parents=True, exist_ok=True)
    with io.directory_lock(a.out):
        _log(f"device {jax.devices()[0].device_kind}; {len(runs)} runs x {a.epochs} epochs")
        runs, log, info = train(cfg, runs, a.out / "run", a.chunk, a.wall_limit, preset=preset)
        args = " ".join(
            f"--{k.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, list) else v}"
            for k, v in vars(a).items()
            if k in ("epochs", "rewards", "seeds", "chunk", "plant", "substeps")
        )
        if a.table6_1:
            args += " --table6-1 --grid-seeds " + " ".join(map(str, a.grid_seeds))
        extra = {
            "train": info,
            "device": jax.devices()[0].device_kind,
            "jax": jax.__version__,
            "command": "jaxaero reproduce ch6-authors " + args,
        }
        report(a.out, runs, log, extra)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``jaxaero reproduce ch6-authors`` with the command-line arguments ``argv``."""
    ap = argparse.ArgumentParser(prog="jaxaero reproduce ch6-authors", description=__doc__.split("\n")[0])
    configure(ap)
    return run(ap.parse_args(argv))
