"""Robustness as distributions for the other controllers of the thesis: I&I over random planes
(Chapter 5) and the RL policy against the PD (6.29) over initial states (Chapter 6).

* :func:`iandi_planes`: the random-plane batch of :func:`jaxaero.thesis.ch5.robustness_batch`
  (planes, initial estimates and force-noise levels drawn at random; I&I plane-contact law, 3-DoF
  sensor) summarised as distributions: convergence rate, percentiles of the convergence time and of the
  final position / parameter / multiplier errors.
* :func:`rl_vs_pd`: the hover test of Section 6.3.3 for a policy and the PD over ``n`` initial states
  drawn like :func:`jaxaero.thesis.ch6.hover_initial_states` with the spread scaled by ``scale``
  (``scale = 1``: the thesis's distribution; larger: harder starts), success rate and percentiles.

Command line::

    jaxaero reproduce compare iandi --n 1000
    jaxaero reproduce compare rl --run RUN_DIR --n 1000 --scales 1,2,4
    jaxaero reproduce compare rl --train-preset fast --n 1000     # trains a policy first
"""

from __future__ import annotations

import argparse
from typing import Any, Callable, Mapping, Sequence, TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import DTypeLike

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from jaxaero.rl.envs import EnvConfig
    from jaxaero.rl.ppo import PPOConfig


__all__ = ["iandi_planes", "summarize", "hover_states", "rl_vs_pd", "train_quick_policy", "plot_cdfs"]


def summarize(values: Mapping[str, Any], percentiles: Sequence[float] = (50, 90, 99)) -> dict[str, dict[str, float]]:
    """Percentiles (order statistics; ``inf`` stays ``inf``) of every 1-D float array in ``values``."""
    out: dict[str, dict[str, float]] = {}
    for k, raw in values.items():
        v = np.asarray(raw)
        if v.ndim != 1 or not np.issubdtype(v.dtype, np.floating):
            continue
        out[k] = {f"p{q}": float(np.percentile(v, q, method="inverted_cdf")) for q in percentiles}
        out[k]["finite_rate"] = float(np.mean(np.isfinite(v)))
    return out


def iandi_planes(n: int = 1000, seed: int = 0, *, t_final: float = 6.0, chunk: int = 250, **kw: Any) -> dict:
    """I&I plane contact over ``n`` random planes (``ch5.robustness_batch``), as distributions.

    Returns ``dict(raw=per-run numpy arrays, summary=percentiles, converged_rate, diverged, wall_s)``."""
    import time  # noqa: PLC0415

    from jaxaero.thesis import ch5  # noqa: PLC0415

    t0 = time.perf_counter()
    raw = jax.jit(lambda k: ch5.robustness_batch(k, n, t_final=t_final, chunk=min(chunk, n), **kw))(
        jax.random.PRNGKey(seed)
    )
    raw = jax.tree_util.tree_map(np.asarray, raw)
    return {
        "raw": raw,
        "n": n,
        "t_final": t_final,
        "wall_s": time.perf_counter() - t0,
        "converged_rate": float(np.mean(np.isfinite(raw["t_conv"]))),
        "diverged": int(np.sum(raw["diverged"])),
        "summary": summarize({k: raw[k] for k in ("t_conv", "e_final", "A_err_final", "lam_err_final")}),
    }


def hover_states(n: int, scale: float = 1.0, seed: int = 1, dtype: DTypeLike = jnp.float32) -> jax.Array:
    """``n`` initial states ``(n, 12)`` around ``p = [1, 1, 0]`` with ``scale`` times the half-widths of
    ``ch6.HOVER_SPREAD`` (``scale = 1``, ``seed = ch6.HOVER_SEED``, ``n = 100``: the documented set)."""
    from jaxaero.thesis import ch6  # noqa: PLC0415

    z = jax.random.uniform(jax.random.PRNGKey(seed), (n, 12), dtype, -1.0, 1.0)
    center = jnp.zeros(12, dtype).at[0:3].set(jnp.array([1.0, 1.0, 0.0], dtype))
    return center + scale * jnp.asarray(ch6.HOVER_SPREAD, dtype) * z


def train_quick_policy(
    preset: str = "fast", reward: str = "rc", seed: int = 0, **overrides: Any
) -> tuple[Callable[..., Any], PPOConfig, float]:
    """Train one PPO policy with :mod:`jaxaero.rl.ppo` (``preset`` of ``ppo.preset``) and return
    ``(policy s -> u, config, wall_s)``."""
    import time  # noqa: PLC0415

    from jaxaero.rl import evaluate, ppo  # noqa: PLC0415
    from jaxaero.rl.envs import thesis_env  # noqa: PLC0415

    cfg = ppo.preset(preset, reward, **overrides)
    env = thesis_env(cfg.env, f"preset {preset!r}")
    t0 = time.perf_counter()
    out = jax.block_until_ready(jax.jit(ppo.make_train(cfg))(jax.random.PRNGKey(seed)))
    pol = evaluate.make_policy(out["runner_state"].params, env)
    return pol, cfg, time.perf_counter() - t0


def rl_vs_pd(
    policy: Callable[..., jax.Array] | None,
    env_config: EnvConfig | None = None,
    *,
    n: int = 1000,
    scales: Sequence[float] = (1.0, 2.0, 4.0),
    seed: int = 1,
) -> dict:
    """Hover test of ``policy`` (``s -> u``; None: the PD only) and of the PD (6.29) from the same ``n``
    initial states per spread ``scale``. Returns ``{scale: {"RL": metrics, "PD": metrics, "summary": ...}}`` (numpy)."""
    from jaxaero.rl import evaluate  # noqa: PLC0415
    from jaxaero.rl.envs import EnvConfig  # noqa: PLC0415

    env_config = EnvConfig() if env_config is None else env_config
    pd_hover, _ = evaluate.pd_baseline(env_config)
    keys = ("success", "left_volume", "final_pos_err", "ss_pos_err", "final_speed", "final_tilt")
    out = {}
    for sc in scales:
        s0s = hover_states(n, sc, seed)
        runs = {"PD": evaluate.hover_test(pd_hover, env_config, s0s, control_dt=env_config.dt)}
        if policy is not None:
            runs["RL"] = evaluate.hover_test(lambda t, y: policy(y), env_config, s0s)
        res = {k: {m: np.asarray(v[m]) for m in keys} for k, v in runs.items()}
        summ = {
            k: dict(
                success_rate=float(np.mean(v["success"])),
                left_volume=int(np.sum(v["left_volume"])),
                **summarize({m: v[m] for m in ("final_pos_err", "ss_pos_err")}),
            )
            for k, v in res.items()
        }
        out[float(sc)] = dict(res, summary=summ)
    return out


def plot_cdfs(groups: dict, metric: str, ax: Any | None = None, logx: bool = True) -> Axes | Any:
    """Empirical CDFs of ``groups[label][metric]`` (finite values; the curve tops out at the finite rate)."""
    import matplotlib.pyplot as plt  # noqa: PLC0415

    if ax is None:
        _, ax = plt.subplots(figsize=(4.5, 3.2))
    for label, d in groups.items():
        v = np.sort(np.asarray(d[metric], float))
        p = np.arange(1, v.size + 1) / v.size
        fin = np.isfinite(v)
        ax.step(v[fin], p[fin], where="post", label=label)
    if logx:
        ax.set_xscale("log")
    ax.set_xlabel(metric)
    ax.set_ylabel("fraction <= x")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return ax


def configure(ap: argparse.ArgumentParser) -> None:
    """Add this command's arguments to the parser ``ap``."""
    sub = ap.add_subparsers(dest="cmd", required=True)
    a1 = sub.add_parser("iandi", help="I&I over random planes")
    a1.add_argument("--n", type=int, default=1000)
    a1.add_argument("--t-final", type=float, default=6.0)
    a1.add_argument("--seed", type=int, default=0)
    a1.add_argument("--out", default=None, help="JSON summary here")
    a2 = sub.add_parser("rl", help="RL policy vs PD over initial states")
    a2.add_argument("--run", default=None, help="a `jaxaero train` run directory")
    a2.add_argument("--train-preset", default=None, help="train a policy with this ppo preset instead")
    a2.add_argument("--n", type=int, default=1000)
    a2.add_argument("--scales", default="1,2,4")
    a2.add_argument("--out", default=None)


def run(a: argparse.Namespace) -> int:
    """Run the command with the parsed arguments ``a``."""
    import json  # noqa: PLC0415
    import pathlib  # noqa: PLC0415

    def dump(obj: Any) -> None:
        txt = json.dumps(obj, indent=1)
        print(txt)
        if a.out:
            from jaxaero.studies.montecarlo import write_text_atomic  # noqa: PLC0415

            pathlib.Path(a.out).parent.mkdir(parents=True, exist_ok=True)
            write_text_atomic(a.out, txt)  # an interrupted write never leaves a truncated result

    if a.cmd == "iandi":
        r = iandi_planes(a.n, a.seed, t_final=a.t_final)
        dump({k: v for k, v in r.items() if k != "raw"})
    else:
        if (a.run is None) == (a.train_preset is None):
            raise ValueError("give exactly one of --run and --train-preset")
        info = {}
        if a.run is not None:
            from jaxaero.rl import load_policy  # noqa: PLC0415

            # the loaded policy is a function that carries its training config as an attribute
            pol: Any = load_policy(a.run)
            env = pol.config.env
            info["run"] = a.run
        else:
            pol, cfg, wall = train_quick_policy(a.train_preset)
            env = cfg.env
            info.update(train_preset=a.train_preset, train_wall_s=wall)
        r = rl_vs_pd(pol, env, n=a.n, scales=tuple(float(s) for s in a.scales.split(",")))
        dump(dict(info, n=a.n, results={str(k): v["summary"] for k, v in r.items()}))
    return 0


def main(argv: list[str] | None = None) -> int:
    """``jaxaero reproduce compare`` with the command-line arguments ``argv``."""
    ap = argparse.ArgumentParser(prog="jaxaero reproduce compare", description=__doc__.splitlines()[0])
    configure(ap)
    return run(ap.parse_args(argv))
