"""The Chapter 6 reward, figure-8 and hyperparameter studies (Figs. 6.5-6.11) as one reproducible command.

    jaxaero reproduce ch6 --out runs/ch6 [--parts rewards fig8 table61 figures]

Every part trains with the ``fast`` preset (600 iterations; all seeds of one setting in one vmapped
program) and evaluates the final policies, pure in the parameters, with one vmapped program per
setting. Each part writes ``OUT/<part>.json`` (atomic); ``figures`` draws the PNGs from those files.

* ``rewards`` (Figs. 6.5, 6.7-6.10): r_a, r_b, r_c, seeds 0..5 each. Per seed: the V_avg curve, and
  on the 100-state hover test (:mod:`jaxaero.thesis.ch6`) the success rate and the medians over
  the 100 states of :func:`jaxaero.rl.evaluate.input_oscillation`, for the deterministic policy
  (mean of the Gaussian, how the thesis tests a trained controller) and for the stochastic policy
  (the learned Gaussian, fresh draw every control period), and with one action noise common to
  all policies (``COMMON_SIGMA``, the same draws for every reward: ``stoch_common``, the closed
  loop's sensitivity to input noise). The primary oscillation metric was fixed
  before the run: ``incr_rms_tau`` of the deterministic policy over the whole 10 s (transient
  included). The PD (6.29) is run at 1 ms and its input sampled every 40 ms for the same metrics.
* ``fig8`` (Fig. 6.11): the r_c policy fed the relative state with per-axis clips of the position
  and velocity error it sees, candidates ``CLIP_CANDIDATES``. The clip is *chosen* on selection seeds
  10..15 (lowest median RMSE) and *reported* on test seeds 20..25, trained separately; the unclipped
  RMSE on the test seeds and the PD's RMSE are reported alongside.
* ``table61`` (Fig. 6.6): the five hyperparameter sets of Table 6.1 (lambda, eps, alpha, beta) for
  r_c, 6 seeds each (30 runs, one program): V_avg curves and the hover success of each run.
* ``thesis_rewards`` (not in the default parts; sized for a GPU): the ``rewards`` part with the
  ``thesis`` preset (Table 6.2: 4 envs x 1000 steps, the policy acting every 1 ms, M = B = 80
  full-batch epochs, fixed sigma = exp(-1), 4000 iterations): r_a, r_b, r_c x seeds 0..5 as ONE
  vmapped program of 18 runs (the reward enters as traced weights, ``QuadrotorEnv(reward_weights=)``,
  bit-identical to the static rewards), trained in chunks of ``--chunk`` iterations with an atomic
  checkpoint of all 18 runner states after each (``OUT/thesis_rewards_run/``; the same command
  resumes it, and ``--train-wall-limit S`` stops cleanly before S seconds so a time-limited call
  can be continued). Then the same evaluation as ``rewards`` (hover test, deterministic,
  stochastic and common-noise input oscillation, with the metrics per 1 ms control period), the
  medians over seeds and the seed-pair fractions in ``summary``; ``OUT/thesis_rewards.json`` and
  (``figures``) ``fig6_5_vavg_rewards_thesis.png``, ``fig6_7_torques_thesis.png``.
  ``--iterations N`` trains N of the thesis's 4000 iterations (recorded as ``thesis_budget_fraction``).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import functools
import json
import os
import pathlib
import platform
import re
import sys
import tempfile
import time
from typing import TYPE_CHECKING, Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero.rl import evaluate as ev
from jaxaero.rl import ppo
from jaxaero.thesis import ch6

if TYPE_CHECKING:
    from jax.typing import ArrayLike

    from jaxaero.rl.envs import EnvConfig

__all__ = [
    "train_seeds",
    "reward_part",
    "fig8_part",
    "table61_part",
    "thesis_rewards_part",
    "train_rewards_vmapped",
    "figures_part",
    "main",
    "CLIP_CANDIDATES",
    "REWARD_SEEDS",
    "FIG8_SELECT_SEEDS",
    "FIG8_TEST_SEEDS",
]

PRESET = "fast"
REWARD_SEEDS = tuple(range(0, 6))
FIG8_SELECT_SEEDS = tuple(range(10, 16))
FIG8_TEST_SEEDS = tuple(range(20, 26))
INF = float("inf")
# (velocity-error clip m/s, position-error clip m), per axis; inf = unclipped
CLIP_CANDIDATES = tuple((v, p) for v in (INF, 2.0, 1.0, 0.5) for p in (INF, 1.0, 0.5))
STOCH_KEY = 12345  # PRNG seed of the stochastic-policy hover rollouts
# action-noise standard deviation common to every policy (the "stoch_common" mode: same noise draws
# for all rewards, so differences come from the policies' feedback, not from their learned sigma)
COMMON_SIGMA = 0.1
OVERRIDES: dict = {}  # PPOConfig overrides for every part (``--iterations`` sets num_iterations; smoke runs)
# The reward comparison trains on r_a, r_b, r_c as (6.25)-(6.27) define them: without the fast preset's
# hover bonus (a position term r_a does not have) and with the episodes and constant step size under which
# the study's results were measured.
STUDY_SETTINGS: dict = {"env_hover_bonus": 0.0, "env_episode_length": 1000, "anneal_start": None}


def _log(msg: str) -> None:
    print(f"[ch6_study {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _f32(a: ArrayLike) -> list[Any]:
    """A float32 array as nested lists of the shortest decimals that read back as the same float32 values
    (``tolist()`` writes each as its float64 expansion, 17 digits: the thesis study's JSON was 3.3 MB)."""
    a = np.asarray(a, np.float32)
    return np.array([float(str(v)) for v in a.ravel()], dtype=object).reshape(a.shape).tolist()


def _write_json(path: pathlib.Path, obj: Any) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    # indented, but every innermost list of numbers on one line (a number per line made the files 2-3 MB)
    txt = re.sub(
        r"\[[-+0-9.eEaNIfinty,\s]*\]",
        lambda m: re.sub(r"\s+", "", m.group(0)).replace(",", ", "),
        json.dumps(obj, indent=1, allow_nan=True),
    )
    with os.fdopen(fd, "w") as f:
        f.write(txt)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def _header() -> dict[str, Any]:
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = None
    return {
        "date_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S"),
        "command": " ".join(["jaxaero", *sys.argv[1:]]),  # as typed: `jaxaero reproduce ch6 ...`
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "machine": platform.machine(),
        "load_1min_start": load,
        "preset": PRESET,
    }


def train_seeds(
    reward: str, seeds: Sequence[int], hparams: ppo.HParams | None = None, **overrides: Any
) -> tuple[ppo.PPOConfig, Any, np.ndarray, float]:
    """Train ``seeds`` (one vmapped program; ``hparams`` batched like the seeds or None).

    Returns ``(config, params (batched over seeds), v_avg (S, iterations) numpy, wall_s)``.
    """
    cfg = ppo.preset(PRESET, reward, **{**STUDY_SETTINGS, **OVERRIDES, **overrides})
    keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(seeds))
    train = ppo.make_train(cfg)
    t0 = time.perf_counter()
    if hparams is None:
        out = jax.block_until_ready(jax.jit(jax.vmap(train))(keys))
    else:
        out = jax.block_until_ready(jax.jit(jax.vmap(train))(keys, hparams))
    wall = time.perf_counter() - t0
    return cfg, out["runner_state"].params, np.asarray(out["metrics"]["v_avg"]), wall


def _floats(d: dict[str, Any]) -> dict[str, float]:
    return {k: float(v) for k, v in d.items()}


def _env(cfg: ppo.PPOConfig) -> EnvConfig:
    """The quadrotor environment of ``cfg``: this study's presets train on the thesis's plant (the authors'
    RLSchool protocol is :mod:`jaxaero.thesis.ch6_authors`)."""
    from jaxaero.rl.envs import EnvConfig  # noqa: PLC0415

    if not isinstance(cfg.env, EnvConfig):
        raise ValueError(f"cfg.env is a {type(cfg.env).__name__}: this study runs on an EnvConfig (the thesis's plant)")
    return cfg.env


def _pd_hover(env_config: EnvConfig, s0s: jax.Array) -> tuple[dict[str, float], np.ndarray]:
    """The PD (6.29) on the hover test at 1 ms, input and state sampled every control period."""
    pd_hover, _ = ev.pd_baseline(env_config)
    h = ev.hover_test(pd_hover, env_config, s0s, control_dt=env_config.dt)
    r = env_config.action_repeat
    u = h["u"][:, ::r]
    s = jnp.concatenate([h["x"][:, ::r], h["x"][:, -1:]], axis=1)
    m = ev.input_oscillation(u, s, env_config.dt * r)
    out = _floats({k: jnp.median(v) for k, v in m.items()})
    out["success_rate"] = float(jnp.mean(h["success"]))
    return out, np.asarray(u[0])


def reward_part(seeds: Sequence[int] = REWARD_SEEDS, hover_n: int = ch6.HOVER_N) -> dict[str, Any]:
    """The ``rewards`` part: r_a, r_b, r_c trained on ``seeds``, each evaluated on the hover test and its
    input oscillation (deterministic, stochastic and common-noise policies), and the PD (6.29)."""
    s0s = ch6.hover_initial_states(hover_n)
    res: dict[str, Any] = {
        "seeds": list(seeds),
        "hover_n": int(s0s.shape[0]),
        "common_sigma": COMMON_SIGMA,
        "rewards": {},
        "v_avg": {},
        "u_example": {},
    }
    for rew in ("ra", "rb", "rc"):
        _log(f"rewards: training {rew}, seeds {list(seeds)}")
        cfg, params, v_avg, wall = train_seeds(rew, seeds)
        _log(f"rewards: {rew} trained in {wall:.1f} s; evaluating")
        rows, u_example = _eval_rewards(cfg, [(rew, int(s)) for s in seeds], params, seeds, s0s)
        for i, row in enumerate(rows[rew]):
            row["v_avg_last"] = float(v_avg[i, -1])
        res["rewards"][rew] = rows[rew]
        res["v_avg"][rew] = _f32(v_avg)
        res["train_wall_s_" + rew] = wall
        res["u_example"][rew] = u_example[rew]  # seed 0 from the first hover state (Figs. 6.7/6.8)
    env = _env(cfg)
    res["pd"], u_pd = _pd_hover(env, s0s)
    res["u_example"]["pd"] = {"det": _f32(u_pd)}
    res["control_dt"] = env.dt * env.action_repeat
    return res


def _rmse_table(
    cfg: ppo.PPOConfig, params: Any, cands: Sequence[tuple[float, float]]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RMSE (S, C) and divergence flags of every seed's policy under every clip candidate."""
    vc = jnp.asarray([c[0] for c in cands], jnp.float32)
    pc = jnp.asarray([c[1] for c in cands], jnp.float32)
    env = _env(cfg)

    def per_seed(p: Any) -> tuple[jax.Array, jax.Array, jax.Array]:
        return jax.vmap(lambda v, q: ev.tracking_rmse(p, env, v, q))(vc, pc)

    rmse, err, div = jax.jit(jax.vmap(per_seed))(params)
    return np.asarray(rmse), np.asarray(err), np.asarray(div)


def _hover_rates(cfg: ppo.PPOConfig, params: Any, hover_n: int = ch6.HOVER_N) -> jax.Array:
    """Hover-test success rate of every seed's deterministic policy (one vmapped program)."""
    s0s = ch6.hover_initial_states(hover_n)
    env = _env(cfg)
    return jax.jit(jax.vmap(lambda p: ev.hover_metrics(p, env, s0s)["success_rate"]))(params)


def _pd_figure8(cfg: ppo.PPOConfig) -> dict[str, Any]:
    env = _env(cfg)
    _, pd_fig8 = ev.pd_baseline(env)
    return ev.tracking("controller", pd_fig8, env, control_dt=env.dt)


def fig8_part(
    select_seeds: Sequence[int] = FIG8_SELECT_SEEDS,
    test_seeds: Sequence[int] = FIG8_TEST_SEEDS,
    cands: Sequence[tuple[float, float]] = CLIP_CANDIDATES,
) -> dict[str, Any]:
    """The ``fig8`` part: the clip of the r_c policy's relative state chosen on ``select_seeds``, reported on
    ``test_seeds`` (trained separately) with the unclipped policy and the PD alongside."""
    res: dict[str, Any] = {
        "select_seeds": list(select_seeds),
        "test_seeds": list(test_seeds),
        "candidates": [list(c) for c in cands],
    }
    _log(f"fig8: training r_c selection seeds {list(select_seeds)}")
    cfg, p_sel, _, w1 = train_seeds("rc", select_seeds)
    rm_sel, _, dv_sel = _rmse_table(cfg, p_sel, cands)
    med_sel = np.median(rm_sel, axis=0)
    best = int(np.argmin(med_sel))
    res.update(
        {
            "select_rmse": rm_sel.tolist(),
            "select_diverged": dv_sel.tolist(),
            "select_median_rmse": med_sel.tolist(),
            "chosen": list(cands[best]),
            "train_wall_s_select": w1,
        }
    )
    _log(
        f"fig8: chosen clip (vel, pos) = {cands[best]} (selection median RMSE {med_sel[best]:.3f} m); "
        f"training test seeds {list(test_seeds)}"
    )
    cfg, p_test, _, w2 = train_seeds("rc", test_seeds)
    env = _env(cfg)
    rm_te, err_te, dv_te = _rmse_table(cfg, p_test, cands)
    unclipped = cands.index((INF, INF))
    rates = _hover_rates(cfg, p_test)
    tr_pd = _pd_figure8(cfg)
    res.update(
        {
            "test_rmse_all_candidates": rm_te.tolist(),
            "test_diverged": dv_te.tolist(),
            "test_rmse_chosen": rm_te[:, best].tolist(),
            "test_rmse_unclipped": rm_te[:, unclipped].tolist(),
            "test_hover_success": np.asarray(rates).tolist(),
            "test_err_chosen": err_te[:, best].tolist(),
            "pd_rmse": tr_pd["rmse"],
            "pd_err": np.asarray(tr_pd["err"])[:: env.action_repeat].tolist(),
            "pd_diverged": tr_pd["diverged"],
            "train_wall_s_test": w2,
            "control_dt": env.dt * env.action_repeat,
        }
    )
    return res


def table61_part(seeds: Sequence[int] = REWARD_SEEDS, hover_n: int = ch6.HOVER_N) -> dict[str, Any]:
    """The ``table61`` part: the five Table 6.1 sets for r_c, ``seeds`` each, in one program: V_avg curves
    and hover success."""
    from jaxaero.rl.grid import grid_hparams  # noqa: PLC0415

    sets = ch6.TABLE_6_1
    cfg = ppo.preset(PRESET, "rc", **STUDY_SETTINGS)
    hp = jax.tree_util.tree_map(lambda x: jnp.repeat(x, len(seeds)), grid_hparams(cfg, sets))
    all_seeds = list(seeds) * len(sets)
    _log(f"table61: training {len(sets)} sets x {len(seeds)} seeds = {len(all_seeds)} runs")
    cfg, params, v_avg, wall = train_seeds("rc", all_seeds, hp)
    _log(f"table61: trained in {wall:.1f} s; hover test")
    rate = np.asarray(_hover_rates(cfg, params, hover_n))
    n = len(seeds)
    return {
        "sets": [list(s) for s in sets],
        "seeds": list(seeds),
        "train_wall_s": wall,
        "v_avg": _f32(v_avg.reshape(len(sets), n, -1)),
        "hover_success": rate.reshape(len(sets), n).tolist(),
    }


THESIS_ITERATIONS = 4000  # Table 6.2's budget (4000 x 4000 transitions = 16 M steps)
U_EXAMPLE_STRIDE_1MS = 5  # the thesis part stores the example inputs every 5 ms (10 s at 1 ms is 10,000 samples)


def _reward_runs(rewards: Sequence[str], seeds: Sequence[int]) -> tuple[list[tuple[str, int]], jax.Array, jax.Array]:
    """``(runs [(reward, seed)], keys (R,), weights (R, 2))`` for every reward x seed, reward slowest."""
    from jaxaero.rl.envs import REWARD_WEIGHTS  # noqa: PLC0415

    runs = [(r, int(s)) for r in rewards for s in seeds]
    keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray([s for _, s in runs]))
    w = jnp.asarray([REWARD_WEIGHTS[r] for r, _ in runs], jnp.float32)
    return runs, keys, w


@functools.lru_cache(maxsize=8)
def _vmapped_reward_fns(cfg: ppo.PPOConfig) -> tuple[Any, Any]:
    """Jitted ``init(keys, w)`` and ``run(rs, w, n)`` over R runs whose reward is ``r_a - w_p|p| - w_tau|tau|``."""
    from jaxaero.rl.envs import QuadrotorEnv  # noqa: PLC0415

    env = _env(cfg)

    def train_of(w):
        return ppo.make_train(cfg, QuadrotorEnv(env, reward_weights=(w[0], w[1])))

    init = jax.jit(jax.vmap(lambda k, w: train_of(w).init(k)))

    def run(rs, w, n):
        return jax.vmap(lambda r, ww: train_of(ww).run(r, n))(rs, w)

    return init, jax.jit(run, static_argnums=2)


def train_rewards_vmapped(
    cfg: ppo.PPOConfig,
    rewards: Sequence[str],
    seeds: Sequence[int],
    run_dir: pathlib.Path,
    chunk: int = 100,
    wall_limit: float | None = None,
) -> tuple[list[tuple[str, int]], Any, np.ndarray, dict[str, Any]]:
    """Train ``cfg`` for every reward x seed in one vmapped program, in chunks, resumable.

    After every chunk of ``chunk`` iterations the R runner states and the V_avg history are written
    atomically to ``run_dir`` (:func:`jaxaero.rl.checkpoint.save`); an existing checkpoint of the
    same configuration and runs is resumed. ``wall_limit`` [s]: stop (checkpointed) when the next
    chunk would end after this many seconds. Returns ``(runs, params (R, ...), v_avg (R, it),
    info)`` where ``info["complete"]`` says whether ``cfg.num_iterations`` were reached.
    """
    from jaxaero.rl import checkpoint as ck  # noqa: PLC0415

    t0 = time.perf_counter()
    runs, keys, w = _reward_runs(rewards, seeds)
    init, run = _vmapped_reward_fns(cfg)
    # what a checkpoint must match to be resumed (not num_iterations: a run may be extended)
    ident = {"config": {k: v for k, v in ck.config_to_dict(cfg).items() if k != "num_iterations"}, "runs": runs}
    ident = json.loads(json.dumps(ident))  # tuples -> lists, as stored
    template = jax.eval_shape(init, keys, w)
    ck_path = run_dir / ck.CKPT
    rs: Any  # the runner states of the R runs (a RunnerState whose leaves lead with R)
    v_hist, walls = np.zeros((len(runs), 0), np.float32), []
    if ck_path.exists():
        leaves, metrics, meta = ck.read_arrays(ck_path)
        if {k: meta.get(k) for k in ident} != ident:
            raise ValueError(
                f"{ck_path} is a checkpoint of another configuration or set of runs; use another --out or delete it"
            )
        rs, v_hist = ck.restore(template, leaves, ck_path), metrics["v_avg"]
        walls = meta.get("chunk_walls_s", [])
        _log(f"resuming {len(runs)} runs at iteration {int(rs.iteration[0])} from {ck_path}")
    else:
        rs = init(keys, w)
    done = int(rs.iteration[0])
    total = cfg.num_iterations
    while done < total:
        n = min(chunk - done % chunk, total - done)
        t1 = time.perf_counter()
        if wall_limit is not None and walls and t1 - t0 + max(walls[-3:]) > wall_limit:
            _log(
                f"stopping at iteration {done} of {total}: the next chunk would pass --train-wall-limit "
                f"{wall_limit:.0f} s (checkpoint in {run_dir}; run the same command again to continue)"
            )
            break
        rs, m = run(rs, w, n)
        v = np.asarray(m["v_avg"]).reshape(len(runs), n)  # vmapped: (R, n)
        done = int(rs.iteration[0])
        walls.append(time.perf_counter() - t1)
        v_hist = np.concatenate([v_hist, v], axis=1)
        ck.save(run_dir, rs, {"v_avg": v_hist}, {**ident, "iteration": done, "chunk_walls_s": walls})
        _log(f"trained {done}/{total} iterations ({len(runs)} runs; chunk of {n} in {walls[-1]:.1f} s)")
    info = {
        "complete": done >= total,
        "iterations_done": done,
        "chunk_walls_s": walls,
        "chunk": chunk,
        "train_wall_s_this_call": time.perf_counter() - t0,
    }
    return runs, rs.params, v_hist, info


def _pairs_below(a: Sequence[float], b: Sequence[float]) -> float:
    """Fraction of the (i, j) pairs with ``a[i] < b[j]``."""
    return float(np.mean(np.asarray(a)[:, None] < np.asarray(b)[None, :]))


def _reward_summary(
    rows_by_reward: dict[str, list[dict[str, Any]]], modes: Sequence[str] = ("det", "stoch", "stoch_common")
) -> dict[str, dict[str, Any]]:
    """Medians over seeds [min, max] of every metric and the fractions P(rc < ra), P(rc < rb) of seed pairs."""
    out = {}
    for mode in modes:
        for k in (*ev.OSC_METRICS, "success_rate"):
            vals = {r: [row[mode][k] for row in rows] for r, rows in rows_by_reward.items()}
            e: dict[str, Any] = {
                r: {"median": float(np.median(v)), "min": float(np.min(v)), "max": float(np.max(v))}
                for r, v in vals.items()
            }
            if "rc" in vals:
                for o in ("ra", "rb"):
                    if o in vals:
                        e[f"P(rc<{o})"] = _pairs_below(vals["rc"], vals[o])
            out[f"{mode}.{k}"] = e
    return out


def _eval_rewards(
    cfg: ppo.PPOConfig,
    runs: list[tuple[str, int]],
    params: Any,
    seeds: Sequence[int],
    s0s: jax.Array,
    u_stride: int = 1,
) -> tuple[dict[str, list[dict[str, Any]]], dict[str, dict[str, Any]]]:
    """The ``rewards`` part's evaluation of R policies (one vmapped program per mode)."""
    env = _env(cfg)
    det = jax.jit(jax.vmap(lambda p: ev.hover_metrics(p, env, s0s)))(params)
    run_seeds = jnp.asarray([s for _, s in runs])
    stoch_keys = jax.vmap(lambda s: jax.random.fold_in(jax.random.PRNGKey(STOCH_KEY), s))(run_seeds)
    sto = jax.jit(jax.vmap(lambda p, k: ev.hover_metrics(p, env, s0s, key=k)))(params, stoch_keys)
    com = jax.jit(jax.vmap(lambda p, k: ev.hover_metrics(p, env, s0s, key=k, sigma=COMMON_SIGMA)))(params, stoch_keys)
    sigma = np.exp(np.asarray(params["log_std"]))
    rows: dict[str, list[dict[str, Any]]] = {}
    for i, (rew, s) in enumerate(runs):
        rows.setdefault(rew, []).append(
            {
                "seed": int(s),
                "det": {k: float(v[i]) for k, v in det.items()},
                "stoch": {k: float(v[i]) for k, v in sto.items()},
                "stoch_common": {k: float(v[i]) for k, v in com.items()},
                "sigma_action": sigma[i].tolist(),
            }
        )
    # inputs of each reward's first seed from the first hover state (Figs. 6.7/6.8), one program per mode
    rews = list(dict.fromkeys(r for r, _ in runs))
    idx = jnp.asarray([runs.index((r, int(seeds[0]))) for r in rews])
    p0 = jax.tree_util.tree_map(lambda x: x[idx], params)
    u0 = jax.jit(jax.vmap(lambda p: ev.hover_rollout(p, env, s0s[:1])[0][0]))(p0)
    u0s = jax.jit(jax.vmap(lambda p: ev.hover_rollout(p, env, s0s[:1], key=jax.random.PRNGKey(STOCH_KEY))[0][0]))(p0)
    u_example = {
        r: {"det": _f32(np.asarray(u0[j])[::u_stride]), "stoch": _f32(np.asarray(u0s[j])[::u_stride])}
        for j, r in enumerate(rews)
    }
    return rows, u_example


def thesis_rewards_part(
    out: pathlib.Path,
    seeds: Sequence[int] = REWARD_SEEDS,
    rewards: Sequence[str] = ("ra", "rb", "rc"),
    *,
    hover_n: int = ch6.HOVER_N,
    chunk: int = 100,
    wall_limit: float | None = None,
    preset: str = "thesis",
    eval_at_limit: bool = False,
) -> dict[str, Any] | None:
    """Train ``preset`` for every reward x seed as one program, then the ``rewards`` evaluation.
    When ``wall_limit`` stopped the training (checkpointed; call again to continue): None, or with
    ``eval_at_limit`` the evaluation of the policies reached (``complete`` False, ``iterations_done``)."""
    cfg = ppo.preset(preset, "rc", **{**STUDY_SETTINGS, "num_iterations": THESIS_ITERATIONS, **OVERRIDES})
    env = _env(cfg)
    _log(
        f"thesis_rewards: {preset} preset, {len(rewards)} rewards x {len(seeds)} seeds, "
        f"{cfg.num_iterations} iterations, chunks of {chunk}"
    )
    runs, params, v_avg, info = train_rewards_vmapped(
        cfg, rewards, seeds, out / "thesis_rewards_run", chunk, wall_limit
    )
    if not info["complete"] and not eval_at_limit:
        return None
    _log(f"thesis_rewards: trained; evaluating ({hover_n} hover states)")
    s0s = ch6.hover_initial_states(hover_n)
    t1 = time.perf_counter()
    rows, u_example = _eval_rewards(
        cfg, runs, params, seeds, s0s, U_EXAMPLE_STRIDE_1MS if env.action_repeat == 1 else 1
    )
    for rew, rr in rows.items():
        for row in rr:
            row["v_avg_last"] = float(v_avg[runs.index((rew, row["seed"])), -1])
    pd, u_pd = _pd_hover(env, s0s)
    stride = U_EXAMPLE_STRIDE_1MS if env.action_repeat == 1 else 1
    u_example["pd"] = {"det": _f32(u_pd[::stride])}
    res = {
        "preset": preset,
        "config": json.loads(json.dumps(dataclasses.asdict(cfg))),
        "seeds": list(seeds),
        "hover_n": int(s0s.shape[0]),
        "common_sigma": COMMON_SIGMA,
        "rewards": rows,
        "summary": _reward_summary(rows),
        "v_avg": {rew: _f32(v_avg[[runs.index((rew, int(s))) for s in seeds]]) for rew in rewards},
        "u_example": u_example,
        "u_example_stride": stride,
        "pd": pd,
        "control_dt": env.dt * env.action_repeat,
        "iterations_planned": cfg.num_iterations,
        "thesis_budget_fraction": info["iterations_done"] / THESIS_ITERATIONS,
        "eval_wall_s": time.perf_counter() - t1,
        **info,
    }
    return res


def _save(fig: Any, plt: Any, out: pathlib.Path, name: str, written: list[str]) -> None:
    """Lay out ``fig``, write it to ``out/name`` atomically, close it and record ``name`` in ``written``."""
    from jaxaero import io  # noqa: PLC0415

    fig.tight_layout()
    io.save_figure(fig, out / name, dpi=100)
    plt.close(fig)
    written.append(name)


def _finish_axes(ax: Any, xlabel: str, ylabel: str, title: str, legend_size: float | None = None) -> None:
    """Labels, grid, legend and title of a one-axes figure."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True)
    ax.legend(fontsize=legend_size)
    ax.set_title(title)


def _reward_figures(r: dict[str, Any], out: pathlib.Path, suffix: str, plt: Any) -> list[str]:
    """Fig. 6.5 (V_avg per reward) and Figs. 6.7/6.8 (example torques) from a rewards-part JSON."""
    written: list[str] = []
    preset = r.get("preset", PRESET)
    seeds = list(r.get("seeds", REWARD_SEEDS))
    fig, ax = plt.subplots(figsize=(7, 4))
    for rew, v in r["v_avg"].items():
        v = np.asarray(v)
        it = np.arange(1, v.shape[1] + 1)
        ax.plot(it, v.mean(0), label=rew if v.shape[0] == 1 else f"{rew} (mean of {v.shape[0]} seeds)")
        ax.fill_between(it, v.min(0), v.max(0), alpha=0.2)
    _finish_axes(
        ax,
        "iteration",
        "V_avg (return per 1 s episode)",
        f"Fig. 6.5: V_avg per reward, {preset} preset, "
        + (f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}..{seeds[-1]} (band: min-max)"),
    )
    _save(fig, plt, out, f"fig6_5_vavg_rewards{suffix}.png", written)

    dt = r["control_dt"] * r.get("u_example_stride", 1)
    fig, ax = plt.subplots(2, 4, figsize=(15, 6), sharex=True)
    for j, k in enumerate(("ra", "rb", "rc", "pd")):
        for row, mode in enumerate(("det", "stoch")):
            if k not in r["u_example"] or mode not in r["u_example"][k]:
                ax[row, j].set_axis_off()
                continue
            u = np.asarray(r["u_example"][k][mode])
            t = np.arange(u.shape[0]) * dt
            for i in range(3):
                ax[row, j].step(t, u[:, 1 + i], where="post", label=f"tau{i + 1}")
            name = f"PD (6.29), sampled every {1e3 * dt:.0f} ms" if k == "pd" else f"{k}, seed 0"
            ax[row, j].set_title(f"{name}: {'deterministic' if mode == 'det' else 'stochastic'}", fontsize=9)
            ax[row, j].grid(True)
        ax[1, j].set_xlabel("t [s]")
    ax[0, 0].set_ylabel("tau [N m]")
    ax[1, 0].set_ylabel("tau [N m]")
    ax[0, 0].legend(fontsize=7)
    every = f", plotted every {1e3 * dt:.0f} ms" if r.get("u_example_stride", 1) > 1 else ""
    fig.suptitle(
        f"Figs. 6.7/6.8: torque inputs on the hover test (first of the 100 initial states), {preset} preset{every}"
    )
    _save(fig, plt, out, f"fig6_7_torques{suffix}.png", written)
    return written


def figures_part(out: pathlib.Path) -> list[str]:
    """The ``figures`` part: the PNGs of Figs. 6.5-6.8 and 6.11 from the parts' JSON files in ``out``."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    written: list[str] = []
    for name, suffix in (("rewards.json", ""), ("thesis_rewards.json", "_thesis")):
        if (out / name).exists():
            written += _reward_figures(json.loads((out / name).read_text()), out, suffix, plt)
    if (out / "table61.json").exists():
        r = json.loads((out / "table61.json").read_text())
        fig, ax = plt.subplots(figsize=(7, 4))
        for i, (s, v) in enumerate(zip(r["sets"], r["v_avg"])):
            v = np.asarray(v)
            it = np.arange(1, v.shape[1] + 1)
            ax.plot(it, v.mean(0), label=f"set {i + 1}: lambda={s[0]}, eps={s[1]}, alpha={s[2]:g}, beta={s[3]:g}")
            ax.fill_between(it, v.min(0), v.max(0), alpha=0.12)
        title = "Fig. 6.6: r_c, Table 6.1 sets, fast preset, seeds 0..5 (band: min-max)"
        _finish_axes(ax, "iteration", "V_avg (return per 1 s episode)", title, legend_size=7)
        _save(fig, plt, out, "fig6_6_vavg_table61.png", written)
    if (out / "fig8.json").exists():
        r = json.loads((out / "fig8.json").read_text())
        dt = r["control_dt"]
        err = np.asarray(r["test_err_chosen"])
        t = np.arange(err.shape[1]) * dt
        fig, ax = plt.subplots(figsize=(8, 4))
        ax.plot(
            np.arange(len(r["pd_err"])) * dt, r["pd_err"], "C0", lw=2, label=f"PD (6.29): RMSE {r['pd_rmse']:.2f} m"
        )
        for i, s in enumerate(r["test_seeds"]):
            ax.plot(
                t,
                err[i],
                "C1",
                alpha=0.6,
                lw=1,
                label=(
                    f"PPO r_c, test seeds {r['test_seeds'][0]}..{r['test_seeds'][-1]}, clip {r['chosen']} "
                    f"(median RMSE {np.median(r['test_rmse_chosen']):.2f} m)"
                )
                if i == 0
                else None,
            )
        title = "Fig. 6.11: figure-8 tracking error (clip chosen on seeds 10..15)"
        _finish_axes(ax, "t [s]", "|p - p_r| [m]", title, legend_size=7)
        _save(fig, plt, out, "fig6_11_figure8.png", written)
    return written


def configure(ap: argparse.ArgumentParser) -> None:
    """Add this command's arguments to the parser ``ap``."""
    from jaxaero._cli_args import float_in, int_at_least  # noqa: PLC0415

    ap.add_argument("--out", required=True)
    iterations_help = "PPO iterations (default: the preset's, 600 for fast, 4000 for thesis_rewards)"
    ap.add_argument("--iterations", type=int_at_least(1), default=None, help=iterations_help)
    ap.add_argument(
        "--parts",
        nargs="*",
        default=["rewards", "fig8", "table61", "figures"],
        choices=["rewards", "fig8", "table61", "thesis_rewards", "figures"],
    )
    ap.add_argument(
        "--preset",
        default="thesis",
        choices=list(ppo.PRESETS),
        help="preset of the thesis_rewards part (default thesis; tiny for smoke runs)",
    )
    ap.add_argument("--chunk", type=int_at_least(1), default=100, help="thesis_rewards: iterations per checkpoint")
    ap.add_argument(
        "--train-wall-limit",
        type=float_in(0.0, float("inf"), lo_open=True),
        default=None,
        help="thesis_rewards: stop training (checkpointed, exit status 3) before this many seconds; "
        "the same command continues",
    )
    ap.add_argument(
        "--eval-at-limit",
        action="store_true",
        help="thesis_rewards: when --train-wall-limit stops the training, evaluate the policies "
        "reached anyway (JSON with complete = false and iterations_done)",
    )
    ap.add_argument(
        "--hover-n", type=int_at_least(1), default=ch6.HOVER_N, help="thesis_rewards: hover-test states (100)"
    )
    ap.add_argument("--seeds", type=int_at_least(1), default=len(REWARD_SEEDS), help="thesis_rewards: seeds 0..N-1 (6)")


def run(args: argparse.Namespace) -> int:
    """Run the command with the parsed arguments ``args``."""
    if args.iterations is not None:
        OVERRIDES["num_iterations"] = args.iterations
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for part in args.parts:
        if part == "figures":
            _log(f"figures: {figures_part(out)}")
            continue
        head = _header()
        t0, c0 = time.perf_counter(), time.process_time()
        if part == "thesis_rewards":
            head["preset"] = args.preset
            res = thesis_rewards_part(
                out,
                tuple(range(args.seeds)),
                hover_n=args.hover_n,
                chunk=args.chunk,
                wall_limit=args.train_wall_limit,
                preset=args.preset,
                eval_at_limit=args.eval_at_limit,
            )
            if res is None:
                return 3
            iters = res["iterations_done"]
        else:
            parts: dict[str, Callable[[], dict[str, Any]]] = {
                "rewards": reward_part,
                "fig8": fig8_part,
                "table61": table61_part,
            }
            res = parts[part]()
            iters = ppo.preset(PRESET, "rc", **{**STUDY_SETTINGS, **OVERRIDES}).num_iterations
        try:
            load_end = os.getloadavg()[0]
        except OSError:
            load_end = None
        res = {
            **head,
            "part": part,
            "iterations": iters,
            "wall_s": time.perf_counter() - t0,
            "cpu_s": time.process_time() - c0,
            "load_1min_end": load_end,
            **res,
        }
        _write_json(out / f"{part}.json", res)
        _log(f"{part}: done in {res['wall_s']:.1f} s -> {out / (part + '.json')}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``jaxaero reproduce ch6`` with the command-line arguments ``argv``."""

    ap = argparse.ArgumentParser(
        prog="jaxaero reproduce ch6",
        description=__doc__.splitlines()[0],
        epilog="example:\n  jaxaero reproduce ch6 --out runs/ch6 --parts rewards figures",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    configure(ap)
    return run(ap.parse_args(argv))
