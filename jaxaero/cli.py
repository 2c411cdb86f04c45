"""The ``jaxaero`` command.

``jaxaero demo``                        the flagship scenario: figure + summary table
``jaxaero train ...`` / ``jaxaero eval DIR``   PPO for the Chapter 6 quadrotor (``jaxaero.rl.cli``)
``jaxaero mc | roa | tune | identify``  the slung-load studies (``jaxaero.thesis.cli``)
``jaxaero reproduce TARGET``            a chapter's results (``jaxaero.thesis.cli``)

Subcommands are registered by the modules that implement them, imported lazily, so ``jaxaero demo``
does not import the RL stack and vice versa.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from jaxaero._cli_args import float_in, int_at_least  # noqa: F401  (the argument types of every subcommand)

# module path -> function ``register(subparsers)`` adding its subcommands
_PLUGINS = [
    "jaxaero.thesis.demo",
    "jaxaero.rl.cli",
    "jaxaero.thesis.cli",
    "jaxaero.export_cli",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jaxaero", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for modname in _PLUGINS:
        try:
            mod = importlib.import_module(modname)
        except ImportError as exc:  # a missing optional dependency disables only its commands
            if exc.name and exc.name.startswith("jaxaero"):
                continue
            raise
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run a subcommand. A ``ValueError`` or ``FileNotFoundError`` it raises (bad input: the library's own
    checks name the field and the allowed range) is printed as one line, exit status 2;
    ``JAXAERO_TRACEBACK=1`` shows the traceback instead."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return run_reporting(f"jaxaero {args.command}", args.func, args)


def run_reporting(prog: str, fn, *args) -> int:
    """``fn(*args)`` as a command's exit status: bad input (``ValueError``, ``FileNotFoundError``) becomes
    one line ``PROG: error: ...`` and status 2; ``JAXAERO_TRACEBACK=1`` re-raises instead."""
    import os  # noqa: PLC0415

    try:
        return int(fn(*args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        if os.environ.get("JAXAERO_TRACEBACK"):
            raise
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
