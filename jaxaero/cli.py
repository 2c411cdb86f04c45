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
from typing import Any, Callable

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
    parser.add_argument(
        "--traceback", action="store_true", help="show the full traceback of an error instead of the one-line message"
    )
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
    """Run a subcommand; every failure a user can cause is one line on stderr and an exit status
    (:func:`run_reporting`), Ctrl-C included (status 130, also while the parser imports its modules)."""
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print("jaxaero: interrupted", file=sys.stderr)
        return 130
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return run_reporting(f"jaxaero {args.command}", args.func, args, traceback=args.traceback)


def _os_message(exc: OSError) -> str:
    """An ``OSError`` as one sentence: jaxaero's own messages as they are, the system's as 'what: path'."""
    if exc.filename is not None and exc.strerror:
        return f"{exc.strerror}: {exc.filename}"
    return str(exc)


def run_reporting(prog: str, fn: Callable[..., Any], *args: Any, traceback: bool = False) -> int:
    """``fn(*args)`` as a command's exit status, every expected failure as one line ``PROG: error: ...``:

    * status 2, bad input: ``ValueError`` (the library's checks name the field and the allowed range),
      :class:`jaxaero.io.DamagedFileError` (a damaged or foreign file, named, with what to do),
      ``FileNotFoundError``, ``FileExistsError``, ``NotADirectoryError``, ``IsADirectoryError``;
    * status 1, the system: ``PermissionError`` (an unwritable directory),
      :class:`jaxaero.io.DirectoryInUseError` (another process holds the directory), other ``OSError``
      (e.g. a full disk);
    * status 130, Ctrl-C (``KeyboardInterrupt``): ``PROG: interrupted`` and what was saved, if the
      command says.

    ``traceback=True`` (``jaxaero --traceback ...``) re-raises instead (the full traceback).
    """

    from jaxaero import io  # noqa: PLC0415

    err: BaseException
    try:
        return int(fn(*args) or 0)
    except KeyboardInterrupt as exc:
        kind, msg, status, err = "interrupted", str(exc), 130, exc
    except (ValueError, FileNotFoundError, FileExistsError, NotADirectoryError, IsADirectoryError) as exc:
        kind, msg, status, err = "error", _os_message(exc) if isinstance(exc, OSError) else str(exc), 2, exc
    except (io.DirectoryInUseError, OSError) as exc:
        kind, msg, status, err = "error", _os_message(exc) if isinstance(exc, OSError) else str(exc), 1, exc
    if traceback:
        raise err
    text = " ".join(msg.split())  # one line, whatever the message holds
    print(f"{prog}: {kind}{': ' if text else ''}{text}", file=sys.stderr)
    return status


if __name__ == "__main__":
    sys.exit(main())
