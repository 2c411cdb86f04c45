"""``jaxaero export KIND ...``: the library's controllers and trained policies as C99 for a flight computer.

Each kind builds a JAX function of the controller's measurable inputs (and its own state, as an
explicit input and output), exports it with :func:`jaxaero.codegen.export_c` and writes
``{name}.h``, ``{name}.c`` and ``example_main.c`` (one call at a representative input) into ``--out``.

========== =====================================================================================
kind       function exported
========== =====================================================================================
qsf-full   full-system QSF (3.46)-(3.48): ``(x (16,), yd (4, 7), sigma (4,)) -> u (4,),
           sigma_next (4,), singular``; ``sigma_next = sigma + control_dt * [z1, z7, z13, z15]``
qsf-outer  outer-loop QSF (4.24)-(4.29): ``(x (10,), yd (3, 5)) -> F (3,), singular`` (stateless)
gc         geometric controller of the SLS: ``(x (16,), yd (4, 7)) -> u (4,), singular``
iandi      I&I hybrid force-motion law of the hexarotor on a plane (5.114), (5.116)-(5.120):
           ``(p_E (3,), v_E (3,), lam (1,), A_hat (2,), ref (2, 3)) -> F (3,), A_hat_next (2,),
           theta (2,)``; ``A_hat_next = A_hat + control_dt * A_hat_dot``
ppo        a trained PPO run directory: the deterministic policy, observation ``s (12,)`` -> ``u (4,)``
           ``[thrust N, tau N m]``
========== =====================================================================================
"""

from __future__ import annotations

import argparse
import pathlib
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from jaxaero.control.qsf import TrackingQSF
    from jaxaero.models.sls import SLSParams

__all__ = ["register", "KINDS", "build"]

KINDS = ("qsf-full", "qsf-outer", "gc", "iandi", "ppo")

_EXAMPLE = """examples:
  jaxaero export qsf-full --out build/qsf                  # Table 3.1 parameters, LQR gains with integral action
  jaxaero export qsf-outer --params table_4_1 --dtype float32 --out build/outer
  jaxaero export gc --out build/gc
  jaxaero export iandi --control-dt 0.002 --out build/iandi
  jaxaero export ppo --run runs/tiny_rc_0 --out build/policy
then: cc -std=c99 -O2 -Wall -Wextra -pedantic build/qsf/example_main.c build/qsf/qsf_full.c -lm -o qsf && ./qsf
"""


def _sls_params(preset: str) -> SLSParams:
    from jaxaero.models import sls  # noqa: PLC0415

    return sls.SLSParams.table_3_1() if preset == "table_3_1" else sls.SLSParams.table_4_1()


def _signature(fn: Callable, shapes: dict, description: str) -> tuple[Callable, tuple, tuple, str]:
    """``(fn, example_args, arg_names, description)`` of :func:`build`: one zero example argument of each
    shape in ``shapes`` (argument name -> shape, in order)."""
    import jax.numpy as jnp  # noqa: PLC0415

    return fn, tuple(jnp.zeros(sh) for sh in shapes.values()), tuple(shapes), description


def _qsf_full(args: argparse.Namespace) -> tuple[Callable, tuple, tuple, str]:

    from jaxaero.control import qsf  # noqa: PLC0415

    p = _sls_params(args.params or "table_3_1")
    K, Ks = qsf.sls_full_lqr_integral_gain()
    ctrl = qsf.full_system_qsf(p, K, Ks, drag=not args.no_drag)
    description = (
        f"full-system QSF (thesis (3.46)-(3.48)), SLSParams.{args.params or 'table_3_1'}"
        f"{', drag-free design' if args.no_drag else ''}; gains: "
        f"qsf.sls_full_lqr_integral_gain() (LQR on the chains with integrators):\n"
        f"K = {np.array2string(np.asarray(K), precision=6, max_line_width=200)}\n"
        f"K_sigma = {np.asarray(Ks).tolist()}"
    )
    return _signature(_qsf_with_state(ctrl, args.control_dt), {"x": 16, "yd": (4, 7), "sigma": 4}, description)


def _qsf_outer(args: argparse.Namespace) -> tuple[Callable, tuple, tuple, str]:

    from jaxaero.control import qsf  # noqa: PLC0415

    p = _sls_params(args.params or "table_4_1")
    K = qsf.sls_outer_lqr_gain()
    ctrl = qsf.outer_loop_qsf(p, K)

    def law(x, yd):
        inf = ctrl.info(x, yd)
        return {"F": inf.u, "singular": inf.singular}

    description = (
        f"outer-loop QSF (thesis (4.24)-(4.29)), SLSParams.{args.params or 'table_4_1'}; gains: "
        f"qsf.sls_outer_lqr_gain() (Section 4.3.3), no integral action (as in Chapter 4):\n"
        f"K = {np.array2string(np.asarray(K), precision=6, max_line_width=200)}"
    )
    return _signature(law, {"x": 10, "yd": (3, 5)}, description)


def _qsf_with_state(ctrl: TrackingQSF, control_dt: float) -> Callable:
    """The QSF with its integrators as explicit state: ``sigma_next = sigma + dt * (position errors)``, the
    forward-Euler step of :meth:`jaxaero.control.qsf.TrackingQSF.controller`."""
    import jax.numpy as jnp  # noqa: PLC0415

    offs = [int(o) for o in ctrl._offs[: ctrl.m]]

    def step(x, yd, sigma):
        inf = ctrl.info(x, yd, sigma)
        pos_err = jnp.stack([inf.z[o] for o in offs])
        return {"u": inf.u, "sigma_next": sigma + control_dt * pos_err, "singular": inf.singular}

    return step


def _gc(args: argparse.Namespace) -> tuple[Callable, tuple, tuple, str]:

    from jaxaero.control import geometric as gc  # noqa: PLC0415

    p = _sls_params(args.params or "table_3_1")
    model = gc.SLSGCModel.from_sls(p)
    gains = gc.SLSGCGains()

    def law(x, yd):
        u, aux = gc.sls_gc_law(x, gc.sls_flat_reference(model, yd), model, gains)
        return {"u": u, "singular": aux["singular"]}

    description = (
        f"geometric controller of the slung load (jaxaero.control.geometric.sls_gc_law with the flatness "
        f"map sls_flat_reference), model SLSGCModel.from_sls(SLSParams.{args.params or 'table_3_1'}), "
        f"gains SLSGCGains() defaults"
    )
    return _signature(law, {"x": 16, "yd": (4, 7)}, description)


def _iandi(args: argparse.Namespace) -> tuple[Callable, tuple, tuple, str]:

    from jaxaero.control import iandi  # noqa: PLC0415
    from jaxaero.models import hexarotor  # noqa: PLC0415

    hp = hexarotor.HexarotorParams.tarot680()
    gains = iandi.PlaneContactGains.table_5_2()
    m, dt = float(hp.m), args.control_dt

    def law(p_E, v_E, lam, A_hat, ref):
        F, A_hat_dot, theta = iandi.plane_iandi_law(p_E, v_E, lam[0], A_hat, ref, gains, m)
        return {"F": F, "A_hat_next": A_hat + dt * A_hat_dot, "theta": theta}

    description = (
        f"I&I adaptive hybrid force-motion law of the hexarotor on an unknown plane (thesis (5.114), "
        f"(5.116)-(5.120); jaxaero.control.iandi.plane_iandi_law), PlaneContactGains.table_5_2(), "
        f"m = {m} kg (HexarotorParams.tarot680()), estimate integrated over control_dt = {dt} s"
    )
    return _signature(law, {"p_E": 3, "v_E": 3, "lam": 1, "A_hat": 2, "ref": (2, 3)}, description)


def _ppo(args: argparse.Namespace) -> tuple[Callable, tuple, tuple, str]:
    import jax  # noqa: PLC0415
    import jax.numpy as jnp  # noqa: PLC0415

    from jaxaero.models import quadrotor as quad  # noqa: PLC0415
    from jaxaero.rl import checkpoint as ck  # noqa: PLC0415
    from jaxaero.rl import networks as nets  # noqa: PLC0415
    from jaxaero.rl.envs import action_to_input  # noqa: PLC0415

    if not args.run:
        raise ValueError("ppo needs --run DIR (a jaxaero train run directory)")
    config, rs, _, _ = ck.load(args.run)
    dt = np.dtype(args.dtype)
    params = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dt), rs.params)
    qp = quad.QuadParams.section_6_3_1()

    def policy(s):
        return action_to_input(nets.actor_mean(params, s), qp, config.env)

    description = (
        f"PPO hover policy from {pathlib.Path(args.run).resolve().name} (deterministic: the mean of the trained "
        f"Gaussian mapped to [thrust N, tau N m]); s = [p, eta, v, omega] in the frames of (6.23); trained to "
        f"act every {config.env.dt * config.env.action_repeat} s"
    )
    return _signature(policy, {"s": 12}, description)


_BUILDERS = {"qsf-full": _qsf_full, "qsf-outer": _qsf_outer, "gc": _gc, "iandi": _iandi, "ppo": _ppo}


def build(args: argparse.Namespace) -> tuple[Callable, tuple, tuple, str]:
    """``(fn, example_args, arg_names, description)`` of the kind ``args.kind`` (the parsed options)."""
    return _BUILDERS[args.kind](args)


def _run(args: argparse.Namespace) -> int:
    import jax  # noqa: PLC0415

    from jaxaero import io as jio  # noqa: PLC0415
    from jaxaero.codegen.export import example_main, export_c  # noqa: PLC0415

    jax.config.update("jax_enable_x64", True)
    fn, ex_args, names, desc = build(args)
    name = args.name or args.kind.replace("-", "_")
    ex = export_c(fn, *ex_args, name=name, out_dir=args.out, dtype=args.dtype, description=desc, arg_names=names)
    main_path = jio.write_text(pathlib.Path(args.out) / "example_main.c", example_main(ex, *ex_args))
    print(
        f"{ex.header}\n{ex.source}\n{main_path}\n{name}: {ex.n_ops} scalar operations, "
        f"{len(ex.inputs)} inputs, {len(ex.outputs)} outputs ({ex.ctype})"
    )
    return 0


def register(subparsers: Any) -> None:
    """Add ``jaxaero export`` to the ``jaxaero`` command."""
    from jaxaero._cli_args import float_in  # noqa: PLC0415

    p = subparsers.add_parser(
        "export",
        help="write a controller or trained policy as dependency-free C99",
        description=__doc__.splitlines()[0],
        epilog=_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("kind", choices=KINDS, help="what to export (see `jaxaero export --help`)")
    p.add_argument("--out", required=True, help="output directory (created if missing)")
    p.add_argument("--name", default=None, help="C function and file name (default: the kind, e.g. qsf_full)")
    p.add_argument(
        "--dtype",
        choices=["float64", "float32"],
        default="float64",
        help="C type of every argument and of the arithmetic (double or float)",
    )
    p.add_argument(
        "--params",
        choices=["table_3_1", "table_4_1"],
        default=None,
        help="SLS parameter preset (qsf-full, gc: table_3_1; qsf-outer: table_4_1)",
    )
    p.add_argument("--no-drag", action="store_true", help="qsf-full: design without the rotor-drag model")
    dt_help = "controller period [s] over which the state arguments are integrated (default 0.001)"
    p.add_argument("--control-dt", type=float_in(0.0, 1.0, lo_open=True), default=0.001, help=dt_help)
    p.add_argument("--run", default=None, help="ppo: the run directory of `jaxaero train`")
    p.set_defaults(func=_run)
