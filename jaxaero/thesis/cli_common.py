"""What the reproduction layer's commands share: the parser of a subcommand, argument types and the JSON /
Markdown output (written atomically with :mod:`jaxaero.io`)."""

from __future__ import annotations

import argparse
import json
import pathlib
from typing import Any, Callable, Sequence

__all__ = [
    "subparser",
    "dump_json",
    "vec_arg",
    "parse_kinds",
    "enable_x64",
    "parse_devices",
    "add_sampler_args",
    "sampler_kw",
    "args_dict",
    "write_md",
    "add_numbers",
    "picked",
    "add_commands",
    "add_group",
]


def subparser(
    sub: argparse._SubParsersAction, name: str, help: str, example: str, description: str | None = None
) -> argparse.ArgumentParser:
    """The parser of subcommand ``name``: its help, and an example in the epilog."""
    return sub.add_parser(
        name,
        help=help,
        description=description or help,
        epilog=f"example:\n  {example}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def dump_json(obj: Any, path: str | None) -> None:
    """Print ``obj`` as JSON and, with a ``path``, write it there atomically."""
    import numpy as np  # noqa: PLC0415

    from jaxaero import io  # noqa: PLC0415

    txt = json.dumps(obj, indent=1, default=lambda o: np.asarray(o).tolist())
    print(txt)
    if path:
        pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
        io.write_text(path, txt + "\n")


def vec_arg(text: str) -> tuple:
    """Argument type of a vector option: comma-separated numbers ``x,y,z``."""
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated numbers 'x,y,z', got {text!r}") from None


def parse_kinds(text: str, allowed: Sequence[str]) -> tuple:
    """The controllers of ``--kinds`` (comma-separated, each one of ``allowed``)."""
    kinds = tuple(k.strip() for k in text.split(",") if k.strip())
    bad = [k for k in kinds if k not in allowed]
    if bad or not kinds:
        raise ValueError(f"--kinds {text!r} is invalid: choose from {', '.join(allowed)}")
    return kinds


def enable_x64(args: argparse.Namespace) -> None:
    """float64 unless the command was given ``--f32``."""
    import jax  # noqa: PLC0415

    if not getattr(args, "f32", False):
        jax.config.update("jax_enable_x64", True)


def parse_devices(text: str | None) -> str | int | None:
    """``--devices``: ``None`` (one device), ``"all"`` or a device count."""
    if text is None:
        return None
    if text != "all" and not text.isdigit():
        raise ValueError(f"--devices {text!r} is invalid: 'all' or a device count >= 1")
    return "all" if text == "all" else int(text)


def add_sampler_args(p: argparse.ArgumentParser) -> None:
    """The options of the slung-load scenario sampler (plant, disturbance and initial-state boxes)."""
    p.add_argument("--rel-mass", type=float, default=None, help="masses +- this fraction (default 0.2)")
    p.add_argument("--rel-L", type=float, default=None, help="L +- this fraction (default 0.1)")
    p.add_argument("--f-e-max", type=vec_arg, default=None, help="force disturbance box, 'x,y,z' N (default 5,5,10)")
    p.add_argument(
        "--tau-e-max", type=vec_arg, default=None, help="torque disturbance box, 'x,y,z' N m (default 1,0.2,0.2)"
    )
    p.add_argument("--p0-box", type=vec_arg, default=None, help="initial load offset box, 'x,y,z' m (default 2,2,2)")


def sampler_kw(a: argparse.Namespace) -> dict:
    """The sampler options that were given, as keyword arguments of the sampler."""
    return {
        k: getattr(a, k) for k in ("rel_mass", "rel_L", "f_e_max", "tau_e_max", "p0_box") if getattr(a, k) is not None
    }


def args_dict(a: argparse.Namespace) -> dict:
    """The parsed arguments, without the command's function (for the record in a result file)."""
    return {k: v for k, v in vars(a).items() if not callable(v)}


def write_md(out: str | None, name: str, text: str) -> None:
    """Print ``text`` and, with ``--out``, write it to ``out/name.md`` atomically."""
    from jaxaero import io  # noqa: PLC0415

    print(text)
    if out:
        pathlib.Path(out).mkdir(parents=True, exist_ok=True)
        io.write_text(pathlib.Path(out) / f"{name}.md", text + "\n")


def add_numbers(p: argparse.ArgumentParser, helps: dict | None = None, **defaults: int | float) -> None:
    """One option ``--a-name`` per keyword ``a_name=default``, of the default's type (int or float), in order;
    ``helps`` maps a keyword to its help text."""
    helps = helps or {}
    for name, default in defaults.items():
        p.add_argument("--" + name.replace("_", "-"), type=type(default), default=default, help=helps.get(name))


def picked(a: argparse.Namespace, *names: str) -> dict:
    """The parsed options ``names`` as keyword arguments of the function the command runs."""
    return {n: getattr(a, n) for n in names}


def add_commands(sub: argparse._SubParsersAction, commands: Sequence[tuple[str, str, str, Callable, Callable]]) -> None:
    """One subcommand per ``(name, help, example, configure(parser), run(args))``, in order."""
    for name, help, example, configure, run in commands:
        p = subparser(sub, name, help, example)
        configure(p)
        p.set_defaults(func=run)


def add_group(
    sub: argparse._SubParsersAction,
    name: str,
    help: str,
    example: str,
    commands: Sequence[tuple[str, str, str, Callable, Callable]],
) -> argparse.ArgumentParser:
    """Subcommand ``name`` with a required ``TARGET``, one per entry of ``commands`` (:func:`add_commands`)."""
    p = subparser(sub, name, help, example)
    add_commands(p.add_subparsers(dest="target", metavar="TARGET", required=True), commands)
    return p
