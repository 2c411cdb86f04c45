"""``jaxaero tune`` and ``jaxaero identify``: gradient tuning of the slung-load QSFs' LQR weights and the
identification of the load's masses and drag."""

from __future__ import annotations

import argparse
import pathlib

from jaxaero.thesis.cli_common import add_sampler_args, args_dict, dump_json, enable_x64, sampler_kw, subparser

__all__ = ["add_tune", "add_identify"]


def add_tune(sub: argparse._SubParsersAction) -> None:
    """``jaxaero tune {outer, full, outer-full, outer-through-inner}``."""
    t = subparser(
        sub,
        "tune",
        "gradient tuning of the slung-load QSFs' LQR weights through closed-loop rollouts",
        "jaxaero tune outer --n-train 16 --n-test 256 --steps 30 --out runs/tune_outer.json",
    )
    ts = t.add_subparsers(dest="target", metavar="TARGET", required=True)
    for add in (_add_outer, _add_full, _add_outer_full, _add_outer_through_inner):
        add(ts)


def _add_outer(ts: argparse._SubParsersAction) -> None:
    """``tune outer``: the outer-loop QSF's weights on the 10-state model."""
    to = subparser(
        ts,
        "outer",
        "LQR log-weights of the outer-loop QSF (10-state model); held-out test",
        "jaxaero tune outer --n-train 16 --steps 30",
    )
    to.add_argument("--n-train", type=int, default=32)
    to.add_argument("--n-test", type=int, default=512)
    to.add_argument("--t-final", type=float, default=5.0)
    to.add_argument("--steps", type=int, default=40)
    to.add_argument("--lr", type=float, default=0.1)
    to.add_argument("--input-weight", type=float, default=1e-3)
    to.add_argument("--seed", type=int, default=0)
    to.add_argument("--out", default=None, help="write the result as JSON here")
    to.set_defaults(func=_run_tune_outer)


def _add_full(ts: argparse._SubParsersAction) -> None:
    """``tune full``: a full-SLS QSF's weights."""
    from jaxaero.thesis.sls_mc import CONTROLLERS  # noqa: PLC0415
    from jaxaero.thesis.sls_tuning import WEIGHT_PARAMS  # noqa: PLC0415

    tf = subparser(
        ts,
        "full",
        "LQR log-weights of a full-SLS QSF (short horizons)",
        "jaxaero tune full --kind QSF_1 --n-train 8 --t-final 3",
    )
    tf.add_argument("--kind", default="QSF_1", choices=CONTROLLERS[:3])
    tf.add_argument("--n-train", type=int, default=16)
    tf.add_argument("--n-test", type=int, default=256)
    tf.add_argument("--t-final", type=float, default=3.0)
    tf.add_argument("--dt", type=float, default=2e-3, help="RK4 step [s]")
    tf.add_argument("--control-dt", type=float, default=1e-2, help="controller period [s] (Section 3.2: 0.01)")
    tf.add_argument("--steps", type=int, default=30)
    tf.add_argument("--lr", type=float, default=0.05)
    tf.add_argument("--input-weight", type=float, default=0.0, help="weight of mean |u - u_hover|^2")
    tf.add_argument(
        "--weights",
        default="tied",
        choices=WEIGHT_PARAMS,
        help="tied: 10 log-weights (x/y chains shared, R fixed); diag: all 16 + log r",
    )
    tf.add_argument("--grad", default="forward", choices=("forward", "reverse"))
    tf.add_argument("--remat", action="store_true", help="reverse mode: checkpoint every control period")
    tf.add_argument("--seed", type=int, default=0)
    tf.add_argument("--max-error", type=float, default=10.0, help="clip |e(t)| in the cost at this [m]")
    add_sampler_args(tf)
    tf.add_argument("--out", default=None)
    tf.set_defaults(func=_run_tune_full)


def _add_outer_full(ts: argparse._SubParsersAction) -> None:
    """``tune outer-full``: outer-loop weights evaluated through the PX4 loop on the full plant."""
    of = subparser(
        ts,
        "outer-full",
        "evaluate outer-loop QSF weights on the full plant through the PX4 loop",
        "jaxaero tune outer-full --tuned tuned=runs/tune_outer.json --n-test 256",
    )
    of.add_argument(
        "--tuned",
        action="append",
        default=[],
        help="NAME=PATH: a `tune outer` / `tune outer-through-inner` JSON whose 'theta' to evaluate",
    )
    of.add_argument("--n-test", type=int, default=256)
    of.add_argument("--t-final", type=float, default=4.0)
    of.add_argument("--dt", type=float, default=2e-3, help="plant RK4 step [s] (the PX4 loop runs at 4 ms)")
    of.add_argument("--input-weight", type=float, default=1e-3)
    of.add_argument("--seed", type=int, default=0)
    of.add_argument("--chunk", type=int, default=256)
    of.add_argument("--no-model", action="store_true", help="skip the 10-state model evaluation")
    of.add_argument("--out", default=None)
    of.set_defaults(func=_run_outer_full)


def _add_outer_through_inner(ts: argparse._SubParsersAction) -> None:
    """``tune outer-through-inner``: outer-loop weights by gradient through the PX4 loop."""
    ti = subparser(
        ts,
        "outer-through-inner",
        "outer-loop QSF weights by gradient through the PX4 loop on the full plant (short horizon, few scenarios)",
        "jaxaero tune outer-through-inner --n-train 8 --steps 20",
    )
    ti.add_argument("--n-train", type=int, default=8)
    ti.add_argument("--t-final", type=float, default=2.0)
    ti.add_argument("--dt", type=float, default=2e-3)
    ti.add_argument("--steps", type=int, default=20)
    ti.add_argument("--lr", type=float, default=0.05)
    ti.add_argument("--input-weight", type=float, default=1e-3)
    ti.add_argument("--max-error", type=float, default=10.0)
    ti.add_argument("--grad", default="forward", choices=("forward", "reverse"))
    ti.add_argument("--seed", type=int, default=0)
    ti.add_argument("--out", default=None)
    ti.set_defaults(func=_run_tune_outer_through_inner)


def _run_tune_outer(a) -> int:
    from jaxaero.thesis import sls_tuning as T  # noqa: PLC0415

    enable_x64(a)
    res = T.tune_outer_lqr_weights(
        n_train=a.n_train,
        n_test=a.n_test,
        t_final=a.t_final,
        steps=a.steps,
        lr=a.lr,
        input_weight=a.input_weight,
        seed=a.seed,
        log=print,
    )
    dump_json(
        {
            "heldout": T.compare_heldout(res),
            "history": res["history"],
            "theta": res["theta"],
            "theta0": res["theta0"],
            "K_thesis": res["K_thesis"],
            "K_tuned": res["K_tuned"],
            "times": res["times"],
            "args": args_dict(a),
        },
        a.out,
    )
    return 0


def _run_tune_full(a) -> int:
    import time  # noqa: PLC0415

    from jaxaero.thesis import sls_tuning as T  # noqa: PLC0415

    enable_x64(a)
    t0 = time.perf_counter()
    res = T.tune_lqr_weights(
        a.kind,
        n_train=a.n_train,
        n_test=a.n_test,
        t_final=a.t_final,
        dt=a.dt,
        control_dt=a.control_dt,
        steps=a.steps,
        lr=a.lr,
        input_weight=a.input_weight,
        weights=a.weights,
        grad=a.grad,
        remat=a.remat,
        seed=a.seed,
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


def _run_outer_full(a) -> int:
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
        thetas,
        n_test=a.n_test,
        seed=a.seed,
        t_final=a.t_final,
        dt=a.dt,
        input_weight=a.input_weight,
        model=not a.no_model,
        chunk=a.chunk,
    )
    rep = dict(T.outer_full_report(thetas, ev), args=args_dict(a), times=ev["times"])
    if a.out:
        io.save_npz(
            pathlib.Path(a.out).with_suffix(".npz"),
            **{f"{part}/{n}/{k}": v for part in ("full", "model") for n, m in ev[part].items() for k, v in m.items()},
        )
    dump_json(rep, a.out)
    return 0


def _run_tune_outer_through_inner(a) -> int:
    import time  # noqa: PLC0415

    import numpy as np  # noqa: PLC0415

    from jaxaero.thesis import sls_tuning as T  # noqa: PLC0415

    enable_x64(a)
    t0 = time.perf_counter()
    res = T.tune_outer_through_inner(
        n_train=a.n_train,
        t_final=a.t_final,
        dt=a.dt,
        steps=a.steps,
        lr=a.lr,
        input_weight=a.input_weight,
        seed=a.seed,
        grad=a.grad,
        max_error=a.max_error,
        log=print,
    )
    poles = np.sort(np.abs(T.closed_loop_poles(T.outer_gain_from_log_weights(res["theta"]))))[::-1]
    dump_json(
        {
            "theta": res["theta"],
            "theta0": res["theta0"],
            "history": res["history"],
            "q": np.exp(res["theta"]["log_q"]),
            "r": float(np.exp(res["theta"]["log_r"])),
            "poles_abs_sorted": [float(v) for v in poles],
            "times": res["times"],
            "wall_s": time.perf_counter() - t0,
            "args": args_dict(a),
        },
        a.out,
    )
    return 0


def add_identify(sub: argparse._SubParsersAction) -> None:
    """``jaxaero identify {gc, sweep, observability}``."""
    from jaxaero.thesis import sls_identification as I  # noqa: PLC0415

    p = subparser(
        sub,
        "identify",
        "identify the slung load's masses and drag from closed-loop records by gradient",
        "jaxaero identify gc --noise 0.01",
    )
    s = p.add_subparsers(dest="target", metavar="TARGET", required=True)
    g = subparser(
        s, "gc", "m_Q, m_L and the drag scale from one GC figure-8 record", "jaxaero identify gc --noise 0.01"
    )
    g.add_argument("--noise", type=float, default=0.0, help="state noise, fraction of each state's std")
    g.add_argument("--steps", type=int, default=40)
    g.add_argument("--out", default=None)
    g.set_defaults(func=_run_identify_gc)
    sw = subparser(s, "sweep", "joint identification over noise levels x seeds", "jaxaero identify sweep --seeds 4")
    ob = subparser(
        s,
        "observability",
        "Gauss-Newton conditioning per record and jointly",
        "jaxaero identify observability --out runs/ident_obs.json",
    )
    I.configure_sweep(sw)
    I.configure_observability(ob)
    for q in (sw, ob):
        q.set_defaults(func=I.run)


def _run_identify_gc(a) -> int:
    from jaxaero.thesis import sls_identification as I  # noqa: PLC0415

    enable_x64(a)
    dump_json(I.identify_demo(noise_std=a.noise, steps=a.steps), a.out)
    return 0
