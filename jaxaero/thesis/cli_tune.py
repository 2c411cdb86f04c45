"""``jaxaero tune`` and ``jaxaero identify``: gradient tuning of the slung-load QSFs' LQR weights and the
identification of the load's masses and drag."""

from __future__ import annotations

import argparse
import pathlib
from typing import Callable

from jaxaero.thesis.cli_common import add_group, add_numbers, add_sampler_args, args_dict, dump_json, enable_x64
from jaxaero.thesis.cli_common import picked, sampler_kw

__all__ = ["add_tune", "add_identify"]


def add_tune(sub: argparse._SubParsersAction) -> None:
    """``jaxaero tune {outer, full, outer-full, outer-through-inner}``."""
    add_group(
        sub,
        "tune",
        "gradient tuning of the slung-load QSFs' LQR weights through closed-loop rollouts",
        "jaxaero tune outer --n-train 16 --n-test 256 --steps 30 --out runs/tune_outer.json",
        _TUNE_TARGETS,
    )


_TRAINING_HELP = dict(
    dt="RK4 step [s]",
    control_dt="controller period [s] (Section 3.2: 0.01)",
    input_weight="weight of mean |u - u_hover|^2",
    max_error="clip |e(t)| in the cost at this [m]",
)


def _cfg_outer(p: argparse.ArgumentParser) -> None:
    add_numbers(p, n_train=32, n_test=512, t_final=5.0, steps=40, lr=0.1, input_weight=1e-3, seed=0)
    p.add_argument("--out", default=None, help="write the result as JSON here")


def _cfg_full(p: argparse.ArgumentParser) -> None:
    from jaxaero.thesis.sls_mc import CONTROLLERS  # noqa: PLC0415
    from jaxaero.thesis.sls_tuning import WEIGHT_PARAMS  # noqa: PLC0415

    p.add_argument("--kind", default="QSF_1", choices=CONTROLLERS[:3])
    add_numbers(p, _TRAINING_HELP, n_train=16, n_test=256, t_final=3.0, dt=2e-3, control_dt=1e-2, steps=30, lr=0.05)
    add_numbers(p, _TRAINING_HELP, input_weight=0.0)
    p.add_argument(
        "--weights",
        default="tied",
        choices=WEIGHT_PARAMS,
        help="tied: 10 log-weights (x/y chains shared, R fixed); diag: all 16 + log r",
    )
    p.add_argument("--grad", default="forward", choices=("forward", "reverse"))
    p.add_argument("--remat", action="store_true", help="reverse mode: checkpoint every control period")
    add_numbers(p, _TRAINING_HELP, seed=0, max_error=10.0)
    add_sampler_args(p)
    p.add_argument("--out", default=None)


def _cfg_outer_full(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--tuned",
        action="append",
        default=[],
        help="NAME=PATH: a `tune outer` / `tune outer-through-inner` JSON whose 'theta' to evaluate",
    )
    add_numbers(
        p,
        dict(dt="plant RK4 step [s] (the PX4 loop runs at 4 ms)"),
        n_test=256,
        t_final=4.0,
        dt=2e-3,
        input_weight=1e-3,
        seed=0,
        chunk=256,
    )
    p.add_argument("--no-model", action="store_true", help="skip the 10-state model evaluation")
    p.add_argument("--out", default=None)


def _cfg_outer_through_inner(p: argparse.ArgumentParser) -> None:
    add_numbers(p, n_train=8, t_final=2.0, dt=2e-3, steps=20, lr=0.05, input_weight=1e-3, max_error=10.0)
    p.add_argument("--grad", default="forward", choices=("forward", "reverse"))
    add_numbers(p, seed=0)
    p.add_argument("--out", default=None)


def _run_tune_outer(a: argparse.Namespace) -> int:
    from jaxaero.thesis import sls_tuning as T  # noqa: PLC0415

    enable_x64(a)
    res = T.tune_outer_lqr_weights(
        **picked(a, "n_train", "n_test", "t_final", "steps", "lr", "input_weight", "seed"), log=print
    )
    keep = ("history", "theta", "theta0", "K_thesis", "K_tuned", "times")
    dump_json({"heldout": T.compare_heldout(res), **{k: res[k] for k in keep}, "args": args_dict(a)}, a.out)
    return 0


def _run_tune_full(a: argparse.Namespace) -> int:
    import time  # noqa: PLC0415

    from jaxaero.thesis import sls_tuning as T  # noqa: PLC0415

    enable_x64(a)
    t0 = time.perf_counter()
    names = ("n_train", "n_test", "t_final", "dt", "control_dt", "steps", "lr", "input_weight", "weights", "grad")
    res = T.tune_lqr_weights(
        a.kind,
        **picked(a, *names, "remat", "seed"),
        sampler_kw=sampler_kw(a),
        max_error=a.max_error,
        log=print,
    )
    keep = ("history", "theta", "theta0", "q_thesis", "r_thesis", "q_tuned", "r_tuned", "K_thesis", "K_tuned", "times")
    dump_json(
        {
            "heldout": T.compare_heldout(res),
            **{k: res[k] for k in keep},
            "wall_s": time.perf_counter() - t0,
            "args": args_dict(a),
        },
        a.out,
    )
    return 0


def _run_outer_full(a: argparse.Namespace) -> int:
    import jax.numpy as jnp  # noqa: PLC0415

    from jaxaero import io  # noqa: PLC0415
    from jaxaero.thesis import sls_tuning as T  # noqa: PLC0415

    enable_x64(a)
    thetas = {"thesis": T.outer_thesis_log_weights()}
    for spec in a.tuned:
        if "=" not in spec:
            raise ValueError(f"--tuned {spec!r} is invalid: must be NAME=PATH")
        name, path = spec.split("=", 1)
        th = io.read_json(path, "tuning result", "give the JSON written by `jaxaero tune outer --out`")["theta"]
        thetas[name] = {k: jnp.asarray(v) for k, v in th.items()}
    ev = T.evaluate_outer_through_inner(
        thetas, **picked(a, "n_test", "seed", "t_final", "dt", "input_weight", "chunk"), model=not a.no_model
    )
    rep = dict(T.outer_full_report(thetas, ev), args=args_dict(a), times=ev["times"])
    if a.out:
        io.save_npz(
            pathlib.Path(a.out).with_suffix(".npz"),
            **{f"{part}/{n}/{k}": v for part in ("full", "model") for n, m in ev[part].items() for k, v in m.items()},
        )
    dump_json(rep, a.out)
    return 0


def _run_tune_outer_through_inner(a: argparse.Namespace) -> int:
    import time  # noqa: PLC0415

    import numpy as np  # noqa: PLC0415

    from jaxaero.thesis import sls_tuning as T  # noqa: PLC0415

    enable_x64(a)
    t0 = time.perf_counter()
    names = ("n_train", "t_final", "dt", "steps", "lr", "input_weight", "seed", "grad", "max_error")
    res = T.tune_outer_through_inner(**picked(a, *names), log=print)
    poles = np.sort(np.abs(T.closed_loop_poles(T.outer_gain_from_log_weights(res["theta"]))))[::-1]
    theta = res["theta"]
    dump_json(
        {
            **{k: res[k] for k in ("theta", "theta0", "history")},
            "q": np.exp(theta["log_q"]),
            "r": float(np.exp(theta["log_r"])),
            "poles_abs_sorted": [float(v) for v in poles],
            "times": res["times"],
            "wall_s": time.perf_counter() - t0,
            "args": args_dict(a),
        },
        a.out,
    )
    return 0


#: ``jaxaero tune TARGET``: (name, help, example, configure(parser), run(args))
_TUNE_TARGETS = (
    (
        "outer",
        "LQR log-weights of the outer-loop QSF (10-state model); held-out test",
        "jaxaero tune outer --n-train 16 --steps 30",
        _cfg_outer,
        _run_tune_outer,
    ),
    (
        "full",
        "LQR log-weights of a full-SLS QSF (short horizons)",
        "jaxaero tune full --kind QSF_1 --n-train 8 --t-final 3",
        _cfg_full,
        _run_tune_full,
    ),
    (
        "outer-full",
        "evaluate outer-loop QSF weights on the full plant through the PX4 loop",
        "jaxaero tune outer-full --tuned tuned=runs/tune_outer.json --n-test 256",
        _cfg_outer_full,
        _run_outer_full,
    ),
    (
        "outer-through-inner",
        "outer-loop QSF weights by gradient through the PX4 loop on the full plant (short horizon, few scenarios)",
        "jaxaero tune outer-through-inner --n-train 8 --steps 20",
        _cfg_outer_through_inner,
        _run_tune_outer_through_inner,
    ),
)


def _cfg_identify_gc(p: argparse.ArgumentParser) -> None:
    p.add_argument("--noise", type=float, default=0.0, help="state noise, fraction of each state's std")
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--out", default=None)


def add_identify(sub: argparse._SubParsersAction) -> None:
    """``jaxaero identify {gc, sweep, observability}``."""
    from jaxaero.thesis import sls_identification as I  # noqa: PLC0415

    targets: list[tuple[str, str, str, Callable, Callable]] = [
        (
            "gc",
            "m_Q, m_L and the drag scale from one GC figure-8 record",
            "jaxaero identify gc --noise 0.01",
            _cfg_identify_gc,
            _run_identify_gc,
        ),
        (
            "sweep",
            "joint identification over noise levels x seeds",
            "jaxaero identify sweep --seeds 4",
            I.configure_sweep,
            I.run,
        ),
        (
            "observability",
            "Gauss-Newton conditioning per record and jointly",
            "jaxaero identify observability --out runs/ident_obs.json",
            I.configure_observability,
            I.run,
        ),
    ]
    add_group(
        sub,
        "identify",
        "identify the slung load's masses and drag from closed-loop records by gradient",
        "jaxaero identify gc --noise 0.01",
        targets,
    )


def _run_identify_gc(a: argparse.Namespace) -> int:
    from jaxaero.thesis import sls_identification as I  # noqa: PLC0415

    enable_x64(a)
    dump_json(I.identify_demo(noise_std=a.noise, steps=a.steps), a.out)
    return 0
