"""PPO on the Chapter 6 quadrotor: training throughput, time to a hovering policy, the 162-run grid.

* ``ppo_env_steps_per_s``: physics steps of (6.24) per second during training (``fast`` preset, after
  compilation; agent steps are this / action_repeat).
* ``ppo_time_to_hover``: wall seconds from the start of ``jaxaero train --preset fast --reward rc
  --hover-check --stop-on-hover`` (a fresh process with an empty XLA cache, so compilation is
  included) until a checkpoint passes the hover test (>= 95 % of the 100 initial states): the median
  over seeds 0..4 (``--set tth_seeds=N``: seeds 0..N-1), with each seed's wall and process-CPU time, the success
  rate over seeds (a seed that never passes within the preset's 600 iterations is nan, counts as
  infinitely slow in the median, and ``..._best_rate_seedN`` says how close it got) and seed 0 again
  with the warm cache. ``..._from_launch`` is the same median timed from the launch of the process
  (interpreter start and imports, before ``jaxaero train``'s own clock starts) on the same clock.
  ``--set tth_preset=gpu`` times another preset (names then read ``ppo_time_to_hover_gpu...``),
  ``--set tth_args=...`` adds ``jaxaero train`` arguments (e.g. ``--checkpoint-every 5``),
  ``--set tth_warm_seeds=all`` reruns every seed warm (default ``0``), ``--set tth_logdir=DIR``
  keeps each run's ``train_log.json`` (with its ``timing``: compile, first chunk, hover checks).
  Per seed also: the hover iteration, the time of the first hover check, the compile times.
* ``ppo_iteration_ms``: ms per PPO iteration after compilation, for each preset in
  ``--set steps_presets="fast gpu"`` (default ``fast``; names get ``_<preset>`` for the others).
* ``ppo_grid_wall``: wall seconds of the Section 6.3.3 grid (27 combinations x 6 seeds = 162 runs of
  the ``fast`` preset, one program, including compilation and the hover-test classification). In
  quick mode (or on CPU) a reduced grid runs: 3 combinations x 2 seeds x 20 iterations.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

import jax

if __name__ == "__main__" and __package__ is None:  # `python benchmarks/bench_ppo.py`
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks._util import QUICK, block, on_gpu, option
from jaxaero.rl import ppo


def _steps_one(preset: str):
    cfg = ppo.preset(preset, "rc", num_iterations=10 if QUICK else 40)
    train = ppo.make_train(cfg)
    rs = jax.jit(train.init)(jax.random.PRNGKey(0))
    n = cfg.num_iterations
    run = jax.jit(train.run, static_argnums=1)
    rs2, _ = run(rs, n)
    block(rs2)
    t0 = time.perf_counter()
    rs3, _ = run(rs2, n)
    block(rs3)
    dt = time.perf_counter() - t0
    sfx = "" if preset == "fast" else f"_{preset}"
    return [
        (f"ppo_env_steps_per_s{sfx}", n * cfg.steps_per_iteration / dt, "steps/s"),
        (f"ppo_agent_steps_per_s{sfx}", n * cfg.num_envs * cfg.num_steps / dt, "steps/s"),
        (f"ppo_iteration_ms{sfx}", 1e3 * dt / n, "ms"),
    ]


def bench_ppo_env_steps_per_s():
    out = []
    for preset in option("steps_presets", "fast").split():
        out += _steps_one(preset)
    return out


def _train_once(seed: int, cache_dir: str, out_dir: str, preset: str = "fast", extra=()):
    """One ``jaxaero train --preset P --reward rc --hover-check --stop-on-hover`` in a fresh process."""
    cmd = [
        sys.executable,
        "-m",
        "jaxaero",
        "train",
        "--preset",
        preset,
        "--reward",
        "rc",
        "--seed",
        str(seed),
        "--out",
        out_dir,
        "--hover-check",
        "--stop-on-hover",
        "--no-progress",
        *extra,
    ]
    # the child must not expect the GPU memory that this process (steps benchmark) already preallocated
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": cache_dir, "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}
    t0, u0 = time.perf_counter(), time.time()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if r.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed (exit {r.returncode}):\n{r.stderr[-3000:]}")
    wall = time.perf_counter() - t0
    with open(os.path.join(out_dir, "train_log.json")) as f:
        log = json.load(f)
    # from the launch of the process (interpreter start, imports) to the passing check, on one clock
    log["time_to_hover_from_launch_s"] = log["hover_unix_s"] - u0 if log.get("hover_unix_s") else None
    log["launch_to_start_s"] = log["start_unix_s"] - u0 if log.get("start_unix_s") else None
    logdir = option("tth_logdir", None)
    if logdir:
        os.makedirs(logdir, exist_ok=True)
        name = f"{preset}_seed{seed}_{'warm' if os.path.basename(out_dir).startswith('warm') else 'cold'}.json"
        with open(os.path.join(logdir, name), "w") as f:
            json.dump({**log, "process_wall_s": wall, "cmd": cmd}, f, indent=1)
    return log, wall


def bench_ppo_time_to_hover():
    """Seeds 0..4, each from a cold XLA cache (a fresh empty cache dir), then seed 0 (or all) again warm."""
    if QUICK:
        return []
    import shlex

    preset = option("tth_preset", "fast")
    extra = shlex.split(option("tth_args", ""))
    name = "ppo_time_to_hover" + ("" if preset == "fast" else f"_{preset}")
    seeds = list(range(option("tth_seeds", 5)))
    warm_env = option("tth_warm_seeds", "0")
    warm_seeds = seeds if warm_env == "all" else [int(s) for s in warm_env.split()]
    out, tths, cpus, warms, launches = [], [], [], [], []
    nan = float("nan")
    with tempfile.TemporaryDirectory() as d:
        for s in seeds:
            log, wall = _train_once(s, os.path.join(d, f"cache{s}"), os.path.join(d, f"run{s}"), preset, extra)
            tth = log["time_to_hover_s"]
            checks = log["hover_checks"]
            best = max([c["success_rate"] for c in checks] or [0.0])
            tim = log.get("timing", {})
            out += [
                (f"{name}_seed{s}", nan if tth is None else tth, "s"),
                (f"{name}_cpu_seed{s}", log.get("time_to_hover_cpu_s", nan), "s"),
                (f"{name}_best_rate_seed{s}", best, "fraction"),
                (f"{name}_iteration_seed{s}", log.get("hover_iteration", nan), "iterations"),
                (f"{name}_first_check_seed{s}", checks[0]["wall_s"] if checks else nan, "s"),
                (f"{name}_compile_chunk_seed{s}", tim.get("compile_first_chunk_s", nan), "s"),
                (f"{name}_hover_checks_total_seed{s}", tim.get("hover_checks_s", nan), "s"),
                (f"{name}_process_wall_seed{s}", wall, "s"),
                (f"{name}_from_launch_seed{s}", log.get("time_to_hover_from_launch_s") or nan, "s"),
                (f"{name}_launch_to_start_seed{s}", log.get("launch_to_start_s") or nan, "s"),
            ]
            # a seed that never passes counts as infinitely slow in the medians (not dropped)
            tths.append(float("inf") if tth is None else tth)
            cpus.append(float("inf") if tth is None else log["time_to_hover_cpu_s"])
            launches.append(log.get("time_to_hover_from_launch_s") or float("inf"))
        for s in warm_seeds:
            warm, _ = _train_once(s, os.path.join(d, f"cache{s}"), os.path.join(d, f"warm{s}"), preset, extra)
            w = nan if warm["time_to_hover_s"] is None else warm["time_to_hover_s"]
            warms.append(w)
            out.append((f"{name}_warm_cache_seed{s}", w, "s"))
    n = len(seeds)
    # median over all seeds (a seed that did not pass counts as inf: reported as nan if it is the median)
    med = lambda v: (lambda m: nan if m == float("inf") else m)(sorted(v)[len(v) // 2]) if v else nan  # noqa: E731
    passed = [t for t in tths if t != float("inf")]
    out += [
        (name, med(tths), "s"),
        (f"{name}_cpu", med(cpus), "s"),
        (f"{name}_from_launch", med(launches), "s"),
        (f"{name}_max", max(tths) if len(passed) == n else nan, "s"),
        (f"{name}_success_over_seeds", len(passed) / n, "fraction"),
    ]
    if len(warms) > 1:
        out.append((f"{name}_warm_cache", med(warms), "s"))
    return out


def bench_ppo_grid_wall():
    from jaxaero.rl.grid import run_grid
    from jaxaero.thesis import ch6

    full = on_gpu() and not QUICK
    if full:
        cfg, combos, seeds = ppo.preset("fast", "rc"), ch6.grid(), 6
    else:
        cfg, combos, seeds = ppo.preset("fast", "rc", num_iterations=20), ch6.grid()[18:21], 2
    t0 = time.perf_counter()
    res = run_grid(cfg, combos, seeds, hover_n=100 if full else 20)
    wall = time.perf_counter() - t0
    runs = len(combos) * seeds
    return [
        ("ppo_grid_wall" if full else "ppo_grid_wall_reduced", wall, "s"),
        ("ppo_grid_runs", runs, "runs"),
        ("ppo_grid_successful_combos", int(res["combo_success"].sum()), "combos"),
    ]


def bench_ppo_rewards():
    """Figs. 6.7-6.11 in numbers (:mod:`jaxaero.thesis.ch6_study`, parts ``rewards`` and ``fig8``):
    r_a, r_b, r_c (fast preset, seeds 0..5), medians over seeds of the hover-test success, the
    steady-state position error and the input oscillation ``incr_rms_tau`` (RMS torque change per
    control period over the whole 10 s) of the deterministic and the stochastic policy; the
    figure-8 RMSE of r_c policies with the clip chosen on seeds 10..15 and reported on seeds 20..25,
    and of the PD (6.29). ``--set rewards_json=PATH`` also writes the per-seed results."""
    if QUICK:
        return []
    import numpy as np

    from jaxaero.thesis import ch6_study

    res = {"rewards": ch6_study.reward_part(), "fig8": ch6_study.fig8_part()}
    path = option("rewards_json", None)
    if path:
        fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)), suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            json.dump(res, f, indent=1)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    med = lambda v: float(np.median(v))  # noqa: E731
    out, osc = [], {}
    for rew, rows in res["rewards"]["rewards"].items():
        osc[rew] = {m: med([r[m]["incr_rms_tau"] for r in rows]) for m in ("det", "stoch")}
        out += [
            (f"ppo_hover_success_{rew}", med([r["det"]["success_rate"] for r in rows]), "fraction"),
            (f"ppo_hover_ss_pos_err_{rew}", med([r["det"]["ss_pos_err"] for r in rows]), "m"),
            (f"ppo_hover_osc_tau_det_{rew}", osc[rew]["det"], "N m"),
            (f"ppo_hover_osc_tau_stoch_{rew}", osc[rew]["stoch"], "N m"),
        ]
    pd = res["rewards"]["pd"]
    f8 = res["fig8"]
    out += [("pd_hover_ss_pos_err", pd["ss_pos_err"], "m"), ("pd_hover_osc_tau", pd["incr_rms_tau"], "N m")]
    out += [
        (f"ppo_rc_smallest_torque_oscillation_{m}", float(osc["rc"][m] < min(osc["ra"][m], osc["rb"][m])), "flag")
        for m in ("det", "stoch")
    ]
    out += [
        ("ppo_figure8_clip_vel_chosen", f8["chosen"][0], "m/s"),
        ("ppo_figure8_rmse_rc", med(f8["test_rmse_chosen"]), "m"),
        ("ppo_figure8_rmse_rc_unclipped", med(f8["test_rmse_unclipped"]), "m"),
        ("ppo_figure8_rc_seeds_beating_pd", sum(r < f8["pd_rmse"] for r in f8["test_rmse_chosen"]), "seeds"),
        ("pd_figure8_rmse", f8["pd_rmse"], "m"),
    ]
    return out


def main(argv=None) -> int:
    """Run the PPO benchmarks, print ``name value unit`` lines and (``--out PATH``) write them atomically.

    The file is rewritten (temporary file + ``os.replace``) after every benchmark, so a run cut off
    midway leaves the lines finished so far, never a torn file. ``--only grid hover`` etc. (keys
    ``steps``, ``hover``, ``grid``, ``rewards``) run a subset.
    """
    import argparse

    from benchmarks.run import device_header

    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=None)
    ap.add_argument("--only", nargs="*", default=None)
    args = ap.parse_args(argv)
    lines = [device_header()]
    print(lines[0], flush=True)

    def flush():
        if args.out:
            d = os.path.dirname(os.path.abspath(args.out))
            fd, tmp = tempfile.mkstemp(dir=d, suffix=".tmp")
            with os.fdopen(fd, "w") as f:
                f.write("\n".join(lines) + "\n")
            os.chmod(tmp, 0o644)
            os.replace(tmp, args.out)

    benches = {
        "steps": bench_ppo_env_steps_per_s,
        "hover": bench_ppo_time_to_hover,
        "grid": bench_ppo_grid_wall,
        "rewards": bench_ppo_rewards,
    }
    failed = 0
    for key, fn in benches.items():
        if args.only and key not in args.only:
            continue
        try:
            for name, value, unit in fn():
                lines.append(f"{name} {value:.6g} {unit}")
                print(lines[-1], flush=True)
        except Exception:  # noqa: BLE001
            import traceback

            traceback.print_exc()
            lines.append(f"{fn.__name__} nan error")
            failed += 1
        flush()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
