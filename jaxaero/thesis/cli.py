"""The reproduction layer's commands: ``jaxaero mc | roa | tune | identify | reproduce``.

Each registers into the one ``jaxaero`` command tree (:mod:`jaxaero.cli`). Long work shows a progress
bar (``--no-progress`` turns it off where offered); results are written atomically
(:mod:`jaxaero.io`); bad arguments raise ``ValueError`` naming the option, which the command prints
as one line with exit status 2.
"""

from __future__ import annotations

import argparse
import json
import pathlib
from typing import Any, Callable

__all__ = ["register", "REPRODUCE_TARGETS"]


def _parser(sub, name: str, help: str, example: str, description: str | None = None):
    return sub.add_parser(
        name,
        help=help,
        description=description or help,
        epilog=f"example:\n  {example}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def _dump(obj: Any, path: str | None) -> None:
    """Print ``obj`` as JSON and, with a ``path``, write it there atomically."""
    import numpy as np  # noqa: PLC0415

    from jaxaero import io  # noqa: PLC0415

    txt = json.dumps(obj, indent=1, default=lambda o: np.asarray(o).tolist())
    print(txt)
    if path:
        pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
        io.write_text(path, txt + "\n")


def _vec(text: str) -> tuple:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated numbers 'x,y,z', got {text!r}") from None


def _kinds(text: str, allowed) -> tuple:
    kinds = tuple(k.strip() for k in text.split(",") if k.strip())
    bad = [k for k in kinds if k not in allowed]
    if bad or not kinds:
        raise ValueError(f"--kinds {text!r} is invalid: choose from {', '.join(allowed)}")
    return kinds


def _x64(args) -> None:
    import jax  # noqa: PLC0415

    if not getattr(args, "f32", False):
        jax.config.update("jax_enable_x64", True)


def _devices(text: str | None):
    if text is None:
        return None
    if text != "all" and not text.isdigit():
        raise ValueError(f"--devices {text!r} is invalid: 'all' or a device count >= 1")
    return "all" if text == "all" else int(text)


def _sampler_args(p) -> None:
    p.add_argument("--rel-mass", type=float, default=None, help="masses +- this fraction (default 0.2)")
    p.add_argument("--rel-L", type=float, default=None, help="L +- this fraction (default 0.1)")
    p.add_argument("--f-e-max", type=_vec, default=None, help="force disturbance box, 'x,y,z' N (default 5,5,10)")
    p.add_argument(
        "--tau-e-max", type=_vec, default=None, help="torque disturbance box, 'x,y,z' N m (default 1,0.2,0.2)"
    )
    p.add_argument("--p0-box", type=_vec, default=None, help="initial load offset box, 'x,y,z' m (default 2,2,2)")


def _sampler_kw(a) -> dict:
    return {
        k: getattr(a, k) for k in ("rel_mass", "rel_L", "f_e_max", "tau_e_max", "p0_box") if getattr(a, k) is not None
    }


# ----------------------------------------------------------------------------------------------
# jaxaero mc / roa


def _add_mc(sub) -> None:
    from jaxaero.thesis.sls_mc import BACKENDS, CONTROLLERS, INTEGRAL_DESIGNS  # noqa: PLC0415

    p = _parser(
        sub,
        "mc",
        "the slung-load Monte-Carlo study: QSF_0/1/2 and the GC over random plants, "
        "disturbances and initial states (chunked, resumable: rerun the same command)",
        "jaxaero mc --n 1000 --out runs/mc --kinds QSF_0,GC",
    )
    p.add_argument("--n", type=int, default=10000, help="scenarios (default 10000)")
    p.add_argument("--out", required=True, help="study directory (one subdirectory per controller)")
    p.add_argument("--kinds", default=",".join(CONTROLLERS), help=f"controllers, from {','.join(CONTROLLERS)}")
    p.add_argument("--chunk", type=int, default=256, help="scenarios per chunk file (default 256)")
    p.add_argument("--t-final", type=float, default=20.0)
    p.add_argument("--dt", type=float, default=1e-3, help="RK4 step [s]")
    p.add_argument("--control-dt", type=float, default=None, help="controller period (default: --dt, 1 kHz)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tracking", action="store_true", help="figure-8 (3.52) instead of set-point stabilisation")
    p.add_argument("--integral", default="lqr", choices=INTEGRAL_DESIGNS)
    p.add_argument("--f32", action="store_true", help="float32 (default float64)")
    p.add_argument(
        "--backend",
        default="xla",
        choices=BACKENDS,
        help="QSF evaluation: XLA, or C generated from the same trace (jaxaero.codegen; CPU)",
    )
    p.add_argument("--devices", default=None, help="'all' or a count: shard each chunk over devices")
    p.add_argument("--tol", type=float, default=0.1, help="success: steady-state error <= tol [m]")
    p.add_argument("--no-progress", action="store_true")
    _sampler_args(p)
    p.set_defaults(func=_run_mc)


def _run_mc(a) -> int:
    import jax.numpy as jnp  # noqa: PLC0415

    from jaxaero.thesis import sls_mc  # noqa: PLC0415

    _x64(a)
    sls_mc.run_study(
        a.out,
        a.n,
        kinds=_kinds(a.kinds, sls_mc.CONTROLLERS),
        chunk=a.chunk,
        t_final=a.t_final,
        dt=a.dt,
        control_dt=a.control_dt,
        seed=a.seed,
        tracking=a.tracking,
        dtype=jnp.float32 if a.f32 else None,
        devices=_devices(a.devices),
        success_tol=a.tol,
        integral=a.integral,
        progress=not a.no_progress,
        sampler_kw=_sampler_kw(a),
        backend=a.backend,
    )
    return 0


def _add_roa(sub) -> None:
    from jaxaero.thesis.sls_mc import BACKENDS, INTEGRAL_DESIGNS  # noqa: PLC0415
    from jaxaero.thesis.sls_roa import ROA_PLANES  # noqa: PLC0415

    p = _parser(
        sub,
        "roa",
        "region of attraction: success maps of the QSFs and the GC over a grid of initial "
        "conditions (nominal plant), against the QSF domain",
        "jaxaero roa --kinds QSF_1,GC --num 21 --out runs/roa",
    )
    p.add_argument("--kinds", default="QSF_1,GC")
    p.add_argument("--plane", default="angles", choices=sorted(ROA_PLANES))
    p.add_argument("--num", type=int, default=41, help="grid points per axis")
    p.add_argument("--t-final", type=float, default=15.0)
    p.add_argument("--control-dt", type=float, default=None)
    p.add_argument("--tol", type=float, default=0.1)
    p.add_argument("--integral", default="lqr", choices=INTEGRAL_DESIGNS)
    p.add_argument("--backend", default="xla", choices=BACKENDS)
    p.add_argument("--chunk", type=int, default=512)
    p.add_argument("--out", required=True)
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_run_roa)


def _run_roa(a) -> int:
    import time  # noqa: PLC0415

    from jaxaero.thesis import sls_mc, sls_roa  # noqa: PLC0415

    _x64(a)
    kinds = _kinds(a.kinds, sls_mc.CONTROLLERS)
    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    maps, rows = {}, {}
    for k in kinds:
        t0 = time.perf_counter()
        r = sls_roa.sls_roa(
            k,
            a.plane,
            num=a.num,
            t_final=a.t_final,
            control_dt=a.control_dt,
            tol=a.tol,
            integral=a.integral,
            backend=a.backend,
            chunk=a.chunk,
            out=out / f"{k}_{a.plane}",
            progress=not a.no_progress,
        )
        maps[k] = r
        m = r.result.metrics
        rows[k] = {
            "success_rate": r.success_rate,
            "diverged": int(m["diverged"].sum()),
            "singular": int(m["singular"].sum()),
            "n": int(len(r.success)),
            "wall_s": time.perf_counter() - t0,
            "computed_chunks": r.result.computed_chunks,
        }
        print(f"{k} ({a.plane}): success {100 * r.success_rate:.1f} % of {len(r.success)}, {rows[k]['wall_s']:.0f} s")
    sls_roa.plot_roa(maps, a.plane, out / f"roa_{a.plane}.png")
    _dump(
        {
            "plane": a.plane,
            "num": a.num,
            "t_final": a.t_final,
            "tol": a.tol,
            "integral": a.integral,
            "backend": a.backend,
            "control_dt": a.control_dt,
            "results": rows,
        },
        str(out / f"roa_{a.plane}.json"),
    )
    return 0


# ----------------------------------------------------------------------------------------------
# jaxaero tune {full, outer, outer-full, outer-through-inner}


def _add_tune(sub) -> None:
    from jaxaero.thesis.sls_mc import CONTROLLERS  # noqa: PLC0415
    from jaxaero.thesis.sls_tuning import WEIGHT_PARAMS  # noqa: PLC0415

    t = _parser(
        sub,
        "tune",
        "gradient tuning of the slung-load QSFs' LQR weights through closed-loop rollouts",
        "jaxaero tune outer --n-train 16 --n-test 256 --steps 30 --out runs/tune_outer.json",
    )
    ts = t.add_subparsers(dest="target", metavar="TARGET", required=True)
    to = _parser(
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
    tf = _parser(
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
    _sampler_args(tf)
    tf.add_argument("--out", default=None)
    tf.set_defaults(func=_run_tune_full)
    of = _parser(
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
    ti = _parser(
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

    _x64(a)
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
    _dump(
        {
            "heldout": T.compare_heldout(res),
            "history": res["history"],
            "theta": res["theta"],
            "theta0": res["theta0"],
            "K_thesis": res["K_thesis"],
            "K_tuned": res["K_tuned"],
            "times": res["times"],
            "args": _args_dict(a),
        },
        a.out,
    )
    return 0


def _run_tune_full(a) -> int:
    import time  # noqa: PLC0415

    from jaxaero.thesis import sls_tuning as T  # noqa: PLC0415

    _x64(a)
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
        sampler_kw=_sampler_kw(a),
        max_error=a.max_error,
        log=print,
    )
    keep = ("history", "theta", "theta0", "q_thesis", "r_thesis", "q_tuned", "r_tuned", "K_thesis", "K_tuned", "times")
    _dump(
        {
            "heldout": T.compare_heldout(res),
            **{k: res[k] for k in keep},
            "wall_s": time.perf_counter() - t0,
            "args": _args_dict(a),
        },
        a.out,
    )
    return 0


def _run_outer_full(a) -> int:
    import jax.numpy as jnp  # noqa: PLC0415

    from jaxaero import io  # noqa: PLC0415
    from jaxaero.thesis import sls_tuning as T  # noqa: PLC0415

    _x64(a)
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
    rep = dict(T.outer_full_report(thetas, ev), args=_args_dict(a), times=ev["times"])
    if a.out:
        io.save_npz(
            pathlib.Path(a.out).with_suffix(".npz"),
            **{f"{part}/{n}/{k}": v for part in ("full", "model") for n, m in ev[part].items() for k, v in m.items()},
        )
    _dump(rep, a.out)
    return 0


def _run_tune_outer_through_inner(a) -> int:
    import time  # noqa: PLC0415

    import numpy as np  # noqa: PLC0415

    from jaxaero.thesis import sls_tuning as T  # noqa: PLC0415

    _x64(a)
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
    _dump(
        {
            "theta": res["theta"],
            "theta0": res["theta0"],
            "history": res["history"],
            "q": np.exp(res["theta"]["log_q"]),
            "r": float(np.exp(res["theta"]["log_r"])),
            "poles_abs_sorted": [float(v) for v in poles],
            "times": res["times"],
            "wall_s": time.perf_counter() - t0,
            "args": _args_dict(a),
        },
        a.out,
    )
    return 0


def _args_dict(a) -> dict:
    return {k: v for k, v in vars(a).items() if not callable(v)}


# ----------------------------------------------------------------------------------------------
# jaxaero identify {gc, sweep, observability}


def _add_identify(sub) -> None:
    from jaxaero.thesis import sls_identification as I  # noqa: PLC0415

    p = _parser(
        sub,
        "identify",
        "identify the slung load's masses and drag from closed-loop records by gradient",
        "jaxaero identify gc --noise 0.01",
    )
    s = p.add_subparsers(dest="target", metavar="TARGET", required=True)
    g = _parser(s, "gc", "m_Q, m_L and the drag scale from one GC figure-8 record", "jaxaero identify gc --noise 0.01")
    g.add_argument("--noise", type=float, default=0.0, help="state noise, fraction of each state's std")
    g.add_argument("--steps", type=int, default=40)
    g.add_argument("--out", default=None)
    g.set_defaults(func=_run_identify_gc)
    sw = _parser(s, "sweep", "joint identification over noise levels x seeds", "jaxaero identify sweep --seeds 4")
    ob = _parser(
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

    _x64(a)
    _dump(I.identify_demo(noise_std=a.noise, steps=a.steps), a.out)
    return 0


# ----------------------------------------------------------------------------------------------
# jaxaero reproduce TARGET


def _md(out: str | None, name: str, text: str) -> None:
    """Print ``text`` and, with ``--out``, write it to ``out/name.md`` atomically."""
    from jaxaero import io  # noqa: PLC0415

    print(text)
    if out:
        pathlib.Path(out).mkdir(parents=True, exist_ok=True)
        io.write_text(pathlib.Path(out) / f"{name}.md", text + "\n")


def _ch3(a) -> int:
    from jaxaero.thesis import ch3  # noqa: PLC0415

    gains = ch3.scaled_gains(a.scale) if a.scale else None
    kw = dict(gains=gains, variants=ch3.TABLE_VARIANTS) if gains is not None else {}
    rows = ch3.section_3_2_table(a.control_dt, a.dt, **kw)
    _md(
        a.out,
        "ch3",
        "\n".join(
            f"\n### {name}\n\n" + ch3.markdown_table(rows, name) for name in dict.fromkeys(r["study"] for r in rows)
        ),
    )
    return 0


def _ch3_lti(a) -> int:
    from jaxaero.thesis import ch3  # noqa: PLC0415

    rows = ch3.lti_report(a.t_final, a.dt)
    ok = all(r["max_err"] <= 1e-6 for r in rows)
    _md(
        a.out,
        "ch3_lti",
        "\n".join(f"{r['study']}: max |z~ - LTI| = {r['max_err']:.3g}" for r in rows)
        + f"\n\ntarget <= 1e-6: {'met' if ok else 'NOT met'}",
    )
    return 0 if ok else 1


def _ch3_gc(a) -> int:
    from jaxaero.thesis import ch3_gc  # noqa: PLC0415

    rows = ch3_gc.gc_vs_qsf(dt=a.dt, control_dt=a.control_dt, gc_labels=(("GC", None), ("GC_sep", ch3_gc.GC_BANDWIDTH)))
    _md(a.out, "ch3_gc", ch3_gc.markdown_tables(rows))
    return 0


def _ch4(a) -> int:
    import jax  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    from jaxaero.thesis import ch4  # noqa: PLC0415

    jax.config.update("jax_enable_x64", True)
    lines = [
        "| scenario | peak error [m] | steady error [m] | RMSE [m] | saturated | diverged |",
        "|---|---|---|---|---|---|",
    ]
    for scn in (ch4.stabilization(t_final=a.t_final), ch4.tracking(t_final=a.t_final)):
        m = ch4.metrics(scn, ch4.run(scn))
        f = lambda v: ", ".join(f"{x:.3f}" for x in np.asarray(v))  # noqa: E731
        lines.append(
            f"| {scn.name} | {f(m['peak'])} | {f(m['steady'])} | {f(m['rmse'])} | "
            f"{100 * m['saturated_fraction']:.0f} % | {m['diverged']} |"
        )
    _md(a.out, "ch4", "\n".join(lines))
    return 0


def _ch5(a) -> int:
    import jax  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    from jaxaero.thesis import ch5  # noqa: PLC0415
    from jaxaero.thesis import hexarotor_free as hf  # noqa: PLC0415

    jax.config.update("jax_enable_x64", True)
    f = lambda v: ", ".join(f"{x:.4g}" for x in np.atleast_1d(np.asarray(v, float)))  # noqa: E731
    rows = ["| thesis item | run | result |", "|---|---|---|"]
    for law, fig in (("lyapunov", "Fig. 5.1-5.4"), ("iandi", "Fig. 5.5-5.8")):
        x = ch5.run(ch5.section_5_2(law, t_final=10.0)).aux
        rows.append(
            f"| {fig} | Section 5.2, {law} law, 10 s | e2 = {f(x['e2'][-1])} m, A - A_hat = "
            f"{f(1 - x['A_hat'][-1])}, f_d - f1 = {f(1 - x['f1'][-1])} N |"
        )
    arm = ch5.run(ch5.section_5_2_3(t_final=20.0)).aux
    rows.append(
        f"| Fig. 5.9 | 2-DoF arm, I&I, 20 s | e2 = {f(arm['e2'][-1])} m, f1 = {f(arm['f1'][-1])} N, "
        f"a_hat = {f(arm['A_hat'][-1])} |"
    )
    sc = hf.fig_5_10()
    m = hf.metrics(sc, hf.run(sc))
    rows.append(
        f"| Fig. 5.10-5.11 | hexarotor free motion, {sc.t_final:g} s | "
        + ", ".join(f"{k} = {f(v)}" for k, v in m.items() if np.size(v) <= 3)
        + " |"
    )
    for sensor in ("3dof", "1dof"):
        tr = ch5.run(ch5.hexarotor_stabilisation(sensor=sensor, t_final=8.0))
        k = int(round(5.0 / float(tr.t[1] - tr.t[0])))
        rows.append(
            f"| Fig. 5.12-5.13 | plane stabilisation, {sensor} sensor, at 5 s | p_E = {f(tr.aux['pE'][k])} m, "
            f"A_hat = {f(tr.aux['theta'][k])}, lambda = {f(tr.aux['lam'][k])} N |"
        )
    f8 = ch5.run(ch5.hexarotor_figure8(t_final=15.0))
    n5 = int(round(5.0 / float(f8.t[1] - f8.t[0])))
    e = np.asarray(f8.aux["e"])[-n5:]
    rows.append(
        f"| Fig. 5.14-5.16 | figure-8 on the plane, 15 s | RMS error over the last 5 s = "
        f"{f(np.sqrt((e**2).mean(0)))} m, A_hat = {f(f8.aux['theta'][-1])} |"
    )
    _md(a.out, "ch5", "\n".join(rows))
    return 0


def _sitl(a) -> int:
    import jax  # noqa: PLC0415

    from jaxaero.thesis import sitl  # noqa: PLC0415

    jax.config.update("jax_enable_x64", True)
    save = str(pathlib.Path(a.out) / "sitl_runs.npz") if a.out else None
    if save:
        pathlib.Path(a.out).mkdir(parents=True, exist_ok=True)
    if a.robustness:
        res = sitl.run_robustness(save=save)
        _md(a.out, "sitl_robustness", sitl.robustness_table(res))
    else:
        res = sitl.run_all(save=save)
        _md(a.out, "sitl", sitl.markdown_table(res))
    return 0


def _delegate(module: str) -> Callable:
    def run(a) -> int:
        import importlib  # noqa: PLC0415

        return importlib.import_module(module).run(a)

    return run


#: ``jaxaero reproduce TARGET``: name -> (help, example, configure(parser), run(args))
REPRODUCE_TARGETS: dict[str, tuple] = {}


def _target(name: str, help: str, example: str):
    def deco(configure):
        REPRODUCE_TARGETS[name] = (help, example, configure)
        return configure

    return deco


_DELEGATED: set[str] = set()


def _delegated(name: str, module: str, help: str, example: str) -> None:
    """A target whose module defines ``configure(parser)`` (its own ``--out`` included) and ``run(args)``."""
    _DELEGATED.add(name)

    def configure(p):
        import importlib  # noqa: PLC0415

        importlib.import_module(module).configure(p)
        p.set_defaults(func=_delegate(module))

    REPRODUCE_TARGETS[name] = (help, example, configure)


@_target(
    "ch3",
    "Section 3.2: QSF_0/QSF_0_th/QSF_1/QSF_2 on the stabilisation and tracking studies (Figs. 3.2-3.8)",
    "jaxaero reproduce ch3 --out runs/ch3",
)
def _cfg_ch3(p):
    p.add_argument("--control-dt", type=float, default=0.01)
    p.add_argument("--dt", type=float, default=1e-3)
    p.add_argument("--scale", type=float, default=None, help="time-scaled gains (jaxaero.thesis.ch3.scaled_gains)")
    p.set_defaults(func=_ch3)


@_target(
    "ch3-lti",
    "the QSF closed loop against its LTI prediction expm((A_c - B_c K) t) (target <= 1e-6)",
    "jaxaero reproduce ch3-lti --t-final 10",
)
def _cfg_ch3_lti(p):
    p.add_argument("--t-final", type=float, default=10.0)
    p.add_argument("--dt", type=float, default=1e-3)
    p.set_defaults(func=_ch3_lti)


@_target(
    "ch3-gc",
    "Section 3.2.3: the geometric controller against the QSFs (Figs. 3.9-3.12)",
    "jaxaero reproduce ch3-gc --out runs/ch3_gc",
)
def _cfg_ch3_gc(p):
    p.add_argument("--control-dt", type=float, default=4e-3)
    p.add_argument("--dt", type=float, default=2e-3)
    p.set_defaults(func=_ch3_gc)


@_target(
    "ch4",
    "Chapter 4: the outer-loop QSF through the PX4 attitude loop (Figs. 4.1-4.6, simulated)",
    "jaxaero reproduce ch4 --out runs/ch4",
)
def _cfg_ch4(p):
    p.add_argument("--t-final", type=float, default=None, help="horizon [s] (default 15 s / 32 s)")
    p.set_defaults(func=_ch4)


@_target(
    "ch5",
    "Chapter 5: the I&I laws on the manipulators and the hexarotor on a plane (Figs. 5.1-5.16)",
    "jaxaero reproduce ch5 --out runs/ch5",
)
def _cfg_ch5(p):
    p.set_defaults(func=_ch5)


_delegated(
    "ch6",
    "jaxaero.thesis.ch6_study",
    "Chapter 6: the reward, figure-8 and hyperparameter studies (Figs. 6.5-6.11)",
    "jaxaero reproduce ch6 --out runs/ch6 --parts rewards figures",
)


_delegated(
    "ch6-authors",
    "jaxaero.thesis.ch6_authors",
    "Fig. 6.5 under the authors' published training protocol "
    "(10 ms actions, 10 s episodes, Spinning Up's PPO; 3 rewards x 6 seeds in one program)",
    "jaxaero reproduce ch6-authors --epochs 4000 --out runs/ch6_authors --chunk 100",
)


@_target(
    "sitl",
    "the MJX software-in-the-loop runs of Sections 2.3.3, 3.3 and 4.3.1 (Figs. 3.13-3.18, 4.4-4.6)",
    "jaxaero reproduce sitl --out runs/sitl",
)
def _cfg_sitl(p):
    p.add_argument("--robustness", action="store_true", help="integral preset, sensor noise and input delay")
    p.set_defaults(func=_sitl)


_delegated(
    "compare",
    "jaxaero.thesis.compare",
    "I&I over random planes; the RL policy against the PD over initial states",
    "jaxaero reproduce compare iandi --n 1000",
)


_delegated(
    "breakdown",
    "jaxaero.thesis.sls_breakdown",
    "which Monte-Carlo samples fail, explained by the sampled parameters",
    "jaxaero reproduce breakdown runs/mc",
)


def _add_reproduce(sub) -> None:
    r = _parser(sub, "reproduce", "reproduce a chapter's results of the thesis", "jaxaero reproduce ch3 --out runs/ch3")
    rs = r.add_subparsers(dest="target", metavar="TARGET", required=True)
    for name, (hlp, example, configure) in REPRODUCE_TARGETS.items():
        p = _parser(rs, name, hlp, example)
        if name not in _DELEGATED:
            p.add_argument("--out", default=None, help="write the tables here (Markdown)")
        configure(p)


def register(sub) -> None:
    """Add ``mc``, ``roa``, ``tune``, ``identify`` and ``reproduce`` to the ``jaxaero`` command tree."""
    _add_mc(sub)
    _add_roa(sub)
    _add_tune(sub)
    _add_identify(sub)
    _add_reproduce(sub)
