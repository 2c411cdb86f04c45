"""Fig. 6.5 under the authors' training protocol: r_a, r_b, r_c x 6 seeds in one vmapped program.

``jaxaero reproduce ch6-authors --epochs N --out DIR`` trains the ``authors`` preset
(:func:`jaxaero.rl.ppo.preset`: Spinning Up's PPO on the voltage-driven quadrotor of
:mod:`jaxaero.models.rlschool`, 4000 steps per epoch, 10 ms actions, 10 s episodes) for every
reward x seed as ONE program (the reward enters as the traced weights ``(w_p, w_tau)``), in chunks
of ``--chunk`` epochs. After each chunk the runner states and the per-epoch logs are written
atomically to ``DIR/run/``; the same command resumes from there. ``--wall-limit S`` stops before a
chunk would end past S seconds of this call, and the results are written either way:

* ``DIR/ch6_authors.json``: per run the mean episode return of the first epoch, its mean over the
  last 100 epochs, its maximum, the first epoch whose 10-epoch running mean passes +5,000, and the
  mean episode length over the last 100 epochs; per reward the counts against the authors' logs
  (:data:`AUTHORS`).
* ``DIR/fig6_5_authors.png``: mean episode return against epoch, one panel per reward, 6 seeds each,
  with the band in which the authors' runs ended.
* ``DIR/run/log.npz``: every per-epoch metric of every run (``v_avg`` = mean return of the episodes
  that ended in the epoch, ``episode_length``, ``actor_steps`` = policy steps before the KL stop,
  ``kl``, ``sigma``, ``crash_rate``).

Options: ``--rewards``, ``--seeds``, ``--plant {rlschool,thesis}``, ``--substeps`` (9 as the authors'
runs; 10 for the intended timing), ``--rollout-unroll`` (fewer loop trips on an accelerator).
"""

from __future__ import annotations

import argparse
import functools
import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero import io
from jaxaero.rl import ppo
from jaxaero.rl.envs import REWARD_WEIGHTS

__all__ = ["AUTHORS", "train", "summarise", "plot", "main"]

#: what the authors' logs show (6 seeds per reward; mean episode return per epoch): the start range, the
#: end range (mean over each run's last 100 epochs) and how many of 6 runs end above a level
AUTHORS = {
    "epochs_logged": [3870, 3990],
    "start_range": [-5800, -900],
    "rb": {"end_range": [5600, 8100], "above": 5600, "n_above": 6},
    "ra": {"above": 4000, "n_above": 4},
    "rc": {"above": 3900, "n_above": 3},
    "others_end_range": [-5000, 900],
    "pass_5000_epochs": [1000, 2500],
    "final_episode_length": [500, 990],
}
LOG_KEYS = ("v_avg", "episode_length", "actor_steps", "kl", "sigma", "crash_rate", "episodes")


def _log(msg: str) -> None:
    print(f"[ch6_authors {time.strftime('%H:%M:%S')}] {msg}", flush=True)


@functools.lru_cache(maxsize=4)
def _programs(cfg: ppo.PPOConfig):
    """Jitted ``init(keys, w)`` and ``run(rs, w, n)`` over runs whose reward weights are ``w (R, 2)``."""

    def train_of(w):
        return ppo.make_train(cfg, ppo.make_env(cfg, reward_weights=(w[0], w[1])))

    init = jax.jit(jax.vmap(lambda k, w: train_of(w).init(k)))

    def run(rs, w, n):
        return jax.vmap(lambda r, ww: train_of(ww).run(r, n))(rs, w)

    return init, jax.jit(run, static_argnums=2)


def _ident(cfg: ppo.PPOConfig, runs) -> dict:
    """What a stored run must match to be resumed: the configuration without its epoch count (a run may
    be extended by a later call) and the runs."""
    import dataclasses  # noqa: PLC0415

    d = {"config": repr(dataclasses.replace(cfg, num_iterations=1)), "runs": [list(r) for r in runs]}
    return json.loads(json.dumps(d))


def train(cfg: ppo.PPOConfig, rewards, seeds, run_dir: pathlib.Path, chunk: int = 50, wall_limit: float | None = None):
    """Train every reward x seed of ``cfg`` in one vmapped program, chunked and resumable.

    Returns ``(runs [(reward, seed)], log {key: (R, epochs)}, info)``."""
    t0 = time.perf_counter()
    runs = [(r, int(s)) for r in rewards for s in seeds]
    keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray([s for _, s in runs]))
    w = jnp.asarray([REWARD_WEIGHTS[r] for r, _ in runs], jnp.float32)
    init, run = _programs(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    ident = _ident(cfg, runs)
    state_path, log_path, meta_path = run_dir / "state.npz", run_dir / "log.npz", run_dir / "meta.json"
    template = jax.eval_shape(init, keys, w)
    log = {k: np.zeros((len(runs), 0), np.float32) for k in LOG_KEYS}
    walls: list = []
    if state_path.exists() and meta_path.exists():
        meta = io.read_json(meta_path, "run metadata")
        if meta.get("ident") != ident:
            raise ValueError(f"{run_dir} holds runs of another configuration or set of runs; use another --out")
        z = io.load_npz(state_path, "runner states", "delete it to start again")
        leaves = [z[f"leaf_{i:05d}"] for i in range(len(z))]
        tl, td = jax.tree_util.tree_flatten(template)
        if len(leaves) != len(tl) or any(a.shape != b.shape for a, b in zip(leaves, tl)):
            raise ValueError(f"{state_path} does not match this configuration's runner state")
        rs = jax.tree_util.tree_unflatten(td, [jnp.asarray(x, t.dtype) for x, t in zip(leaves, tl)])
        lz = io.load_npz(log_path, "epoch log")
        log = {k: lz[k] for k in LOG_KEYS}
        walls = meta.get("chunk_walls_s", [])
        _log(f"resuming {len(runs)} runs at epoch {int(rs.iteration[0])} from {run_dir}")
    else:
        _log(f"compiling and initialising {len(runs)} runs ({cfg.num_envs} x {cfg.num_steps} steps per epoch)")
        rs = init(keys, w)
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
        io.save_npz(state_path, **{f"leaf_{i:05d}": np.asarray(x) for i, x in enumerate(leaves)})
        io.save_npz(log_path, **log)
        io.write_json(meta_path, {"ident": ident, "epochs_done": done, "chunk_walls_s": walls})
        med = {
            r: float(np.median([log["v_avg"][i, -1] for i, (rr, _) in enumerate(runs) if rr == r]))
            for r in dict.fromkeys(rr for rr, _ in runs)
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


def _running(x, k=10):
    c = np.cumsum(np.r_[0.0, x])
    out = np.full(len(x), np.nan)
    if len(x) >= k:
        out[k - 1 :] = (c[k:] - c[:-k]) / k
    return out


def summarise(runs, log) -> dict:
    """Per-run and per-reward numbers set beside :data:`AUTHORS` (see the module docstring)."""
    rows = []
    for i, (r, s) in enumerate(runs):
        v, L = log["v_avg"][i], log["episode_length"][i]
        tail = slice(max(0, len(v) - 100), len(v))
        run10 = _running(v)
        hit = np.nonzero(run10 > 5000)[0]
        rows.append(
            {
                "reward": r,
                "seed": s,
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
    for r in dict.fromkeys(r for r, _ in runs):
        ends = [x["end_mean_last100"] for x in rows if x["reward"] == r]
        lvl = AUTHORS[r]["above"]
        per_reward[r] = {
            "end_median": float(np.median(ends)),
            "end_min": float(np.min(ends)),
            "end_max": float(np.max(ends)),
            f"n_above_{lvl}": int(sum(e > lvl for e in ends)),
            "n_runs": len(ends),
            "authors_n_above": AUTHORS[r]["n_above"],
            "starts": [x["start"] for x in rows if x["reward"] == r],
        }
    return {"runs": rows, "per_reward": per_reward, "authors": AUTHORS}


def plot(runs, log, path: pathlib.Path) -> pathlib.Path:
    """Fig. 6.5: mean episode return per epoch, a panel per reward, with the authors' end levels."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    rewards = list(dict.fromkeys(r for r, _ in runs))
    fig, axes = plt.subplots(1, len(rewards), figsize=(4.6 * len(rewards), 3.6), sharey=True, squeeze=False)
    for ax, r in zip(axes[0], rewards):
        for i, (rr, s) in enumerate(runs):
            if rr == r:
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


def configure(ap) -> None:
    """The arguments of ``jaxaero reproduce ch6-authors``."""
    ap.add_argument("--epochs", type=int, default=4000, help="epochs per run (the authors logged 3870-3990)")
    ap.add_argument("--out", type=pathlib.Path, required=True)
    ap.add_argument("--rewards", nargs="+", default=["ra", "rb", "rc"], choices=["ra", "rb", "rc"])
    ap.add_argument("--seeds", nargs="+", type=int, default=list(range(6)))
    ap.add_argument("--chunk", type=int, default=50, help="epochs per compiled chunk and checkpoint")
    ap.add_argument("--wall-limit", type=float, default=None, help="stop before a chunk ends past S seconds")
    ap.add_argument("--plant", choices=["rlschool", "thesis"], default="rlschool")
    ap.add_argument("--substeps", type=int, default=9, help="physics steps per 10 ms action (authors: 9)")
    ap.add_argument("--rollout-unroll", type=int, default=1, help="unroll of the rollout loop (accelerators)")


def run(a) -> int:
    """Train, summarise and plot with the parsed arguments ``a`` (the same command resumes)."""
    for name in ("epochs", "chunk", "substeps", "rollout_unroll"):
        if getattr(a, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} = {getattr(a, name)} is invalid: must be >= 1")
    cfg = ppo.preset(
        "authors",
        "rb",
        num_iterations=a.epochs,
        rollout_unroll=a.rollout_unroll,
        env_plant=a.plant,
        env_substeps=a.substeps,
    )
    a.out.mkdir(parents=True, exist_ok=True)
    with io.directory_lock(a.out):
        _log(f"device {jax.devices()[0].device_kind}; {len(a.rewards) * len(a.seeds)} runs x {a.epochs} epochs")
        runs, log, info = train(cfg, a.rewards, a.seeds, a.out / "run", a.chunk, a.wall_limit)
        args = " ".join(
            f"--{k.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, list) else v}"
            for k, v in vars(a).items()
            if k in ("epochs", "rewards", "seeds", "chunk", "plant", "substeps")
        )
        res = {
            **summarise(runs, log),
            "train": info,
            "device": jax.devices()[0].device_kind,
            "jax": jax.__version__,
            "command": "jaxaero reproduce ch6-authors " + args,
        }
        io.write_json(a.out / "ch6_authors.json", res)
        if log["v_avg"].shape[1]:
            plot(runs, log, a.out / "fig6_5_authors.png")
        for r, d in res["per_reward"].items():
            _log(
                f"{r}: end (last 100 epochs) median {d['end_median']:.0f} [{d['end_min']:.0f}, {d['end_max']:.0f}]; "
                f"{d[[k for k in d if k.startswith('n_above')][0]]}/{d['n_runs']} above {AUTHORS[r]['above']} "
                f"(authors {d['authors_n_above']}/6)"
            )
    return 0


def main(argv=None) -> int:
    """``jaxaero reproduce ch6-authors`` with the command-line arguments ``argv``."""
    ap = argparse.ArgumentParser(prog="jaxaero reproduce ch6-authors", description=__doc__.split("\n")[0])
    configure(ap)
    return run(ap.parse_args(argv))
