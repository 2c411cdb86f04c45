"""Reproduced result data in the user cache: find it, or compute it by running its reproduce command.

The notebooks and the results pages read data that one of the ``jaxaero`` commands produces (the regions
of attraction, the Chapter 6 study, the MJX software-in-the-loop trajectories). That data lives in the
user cache, ``jaxaero.io.cache_dir("results", name)`` (``$JAXAERO_CACHE_DIR/results/<name>``, by default
``~/.cache/jaxaero/results/<name>``), never inside the installed package, so a notebook runs the same from
a source checkout and from a wheel.

Each entry of :data:`RESULTS` names the files a complete result holds and the command that writes them.
:func:`ensure` returns the directory when those files are there and otherwise runs the command (in
``quick`` mode a small version of it, written to ``results/quick/<name>`` so that it never stands in for
the full result)::

    from jaxaero.thesis import results
    d = results.ensure("roa")                 # runs `jaxaero roa ...` the first time
    d = results.ensure("roa", quick=True)     # a 5 x 5 grid of the geometric controller, seconds
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Callable, Optional, Sequence

from jaxaero import io

__all__ = ["Result", "RESULTS", "path", "exists", "ensure", "command"]


@dataclasses.dataclass(frozen=True)
class Result:
    """One reproduced result: the files that make it complete and the command lines that write them.

    ``argv`` and ``quick_argv`` are lists of ``jaxaero`` command lines (argument lists without the
    program name) with ``{out}`` standing for the result directory; ``quick_argv`` empty means the result
    has no small version (its computation takes minutes however short the horizon).
    """

    name: str
    files: tuple[str, ...]
    argv: tuple[tuple[str, ...], ...]
    quick_argv: tuple[tuple[str, ...], ...] = ()
    about: str = ""


RESULTS: dict[str, Result] = {
    r.name: r
    for r in [
        Result(
            "roa",
            ("roa_angles.json", "roa_position.json"),
            tuple(
                (
                    "roa",
                    "--kinds",
                    "QSF_1,GC",
                    "--plane",
                    plane,
                    "--num",
                    "41",
                    "--t-final",
                    "15",
                    "--backend",
                    "c",
                    "--no-progress",
                    "--out",
                    "{out}",
                )
                for plane in ("angles", "position")
            ),
            tuple(
                (
                    "roa",
                    "--kinds",
                    "GC",
                    "--plane",
                    plane,
                    "--num",
                    "5",
                    "--t-final",
                    "2",
                    "--no-progress",
                    "--out",
                    "{out}",
                )
                for plane in ("angles", "position")
            ),
            "regions of attraction of QSF_1 and the geometric controller (41 x 41 grids, two planes)",
        ),
        Result(
            "ch6",
            ("rewards.json", "fig8.json", "table61.json"),
            (("reproduce", "ch6", "--out", "{out}", "--parts", "rewards", "fig8", "table61", "figures"),),
            (),
            "the Chapter 6 reward, figure-8 and Table 6.1 studies (fast preset, 600 iterations, 6 seeds)",
        ),
        Result(
            "sitl",
            ("sitl_runs.npz",),
            (("reproduce", "sitl", "--out", "{out}"),),
            (),
            "the MJX software-in-the-loop trajectories of Sections 2.3.3, 3.3, 4.3.1 and 5.4",
        ),
    ]
}


def _entry(name: str) -> Result:
    if name not in RESULTS:
        raise ValueError(f"name = {name!r} is invalid: must be one of {sorted(RESULTS)}")
    return RESULTS[name]


def path(name: str, *, quick: bool = False) -> pathlib.Path:
    """The cache directory of result ``name`` (``results/<name>``, or ``results/quick/<name>``); not created."""
    _entry(name)
    return io.cache_dir("results", "quick", name) if quick else io.cache_dir("results", name)


def exists(name: str, *, quick: bool = False) -> bool:
    """Whether every file of result ``name`` is in its cache directory."""
    d = path(name, quick=quick)
    return all((d / f).is_file() for f in _entry(name).files)


def command(name: str, *, quick: bool = False) -> list[str]:
    """The shell command lines that (re)compute result ``name`` into its cache directory."""
    r = _entry(name)
    out = str(path(name, quick=quick))
    argvs = r.quick_argv if quick else r.argv
    return [" ".join(["jaxaero", *(a.replace("{out}", out) for a in argv)]) for argv in argvs]


def _run_commands(argvs: Sequence[Sequence[str]], out: pathlib.Path) -> None:
    import argparse  # noqa: PLC0415

    from jaxaero.thesis import cli  # noqa: PLC0415  (the commands of the reproduction layer)

    parser = argparse.ArgumentParser(prog="jaxaero")
    cli.register(parser.add_subparsers(dest="command"))
    for argv in argvs:
        args = parser.parse_args([a.replace("{out}", str(out)) for a in argv])
        rc = int(args.func(args) or 0)
        if rc:
            raise RuntimeError(f"`jaxaero {' '.join(argv)}` exited with status {rc}")


def ensure(
    name: str, compute: Optional[Callable[[pathlib.Path], None]] = None, *, quick: bool = False
) -> Optional[pathlib.Path]:
    """The directory of result ``name``, computed first when any of its files is missing.

    ``compute(directory)``, if given, writes the files instead of the registered command (a notebook may
    pass its own small computation). Without ``compute``, the registered command runs (its quick version
    when ``quick``); a result without a quick version returns ``None`` in quick mode when it is missing,
    so the caller can skip what needs it. The directory is locked while it is computed: a second process
    asking for the same result at the same time gets a ``RuntimeError`` naming the directory instead of
    interleaving its files with the first one's.
    """
    r = _entry(name)
    d = path(name, quick=quick)
    if exists(name, quick=quick):
        return d
    argvs = r.quick_argv if quick else r.argv
    if compute is None and not argvs:
        return None
    d.mkdir(parents=True, exist_ok=True)
    with io.directory_lock(d, name=".results.lock"):
        if not exists(name, quick=quick):
            if compute is not None:
                compute(d)
            else:
                _run_commands(argvs, d)
    missing = [f for f in r.files if not (d / f).is_file()]
    if missing:
        raise RuntimeError(f"result {name!r}: the computation left {missing} missing in {d}")
    return d
