"""Run the benchmarks and print ``name value unit`` lines after a header naming the device.

Benchmarks live in ``benchmarks/bench_*.py``; each module defines functions ``bench_*()`` that return an
iterable of ``(name, value, unit)`` or ``(name, value, unit, goal)`` tuples, where ``goal`` names the
target or anchor the value is compared with (a module may also give them in a dict ``GOALS``).

Examples::

    python benchmarks/run.py                      # everything
    python benchmarks/run.py qsf quad             # modules or functions whose name contains a filter
    python benchmarks/run.py --quick              # small sizes: a smoke run
    python benchmarks/run.py studies --set mc_batch=64
    python benchmarks/run.py --markdown BENCHMARKS.md   # also rewrite this device's table in BENCHMARKS.md
"""

from __future__ import annotations

import argparse
import datetime
import importlib.util
import os
import pathlib
import platform
import re
import subprocess
import sys
import traceback

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from benchmarks import _util  # noqa: E402


def device_name() -> str:
    import jax  # noqa: PLC0415

    devs = jax.devices()
    kinds = sorted({d.device_kind for d in devs})
    if jax.default_backend() == "cpu":
        return f"CPU, {os.cpu_count()} cores ({platform.processor() or platform.machine()})"
    return f"{len(devs)} x {', '.join(kinds)}"


def device_header() -> str:
    import jax  # noqa: PLC0415

    return (
        f"# device: {jax.default_backend()} x{len(jax.devices())} ({device_name()}); "
        f"jax {jax.__version__}; {datetime.date.today().isoformat()}"
    )


def _commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def run(filters: list[str], emit=print) -> tuple[list[tuple], int]:
    """Run the matching benchmarks; ``emit`` each line as it comes. Returns ``(rows, failures)`` with rows
    ``(name, value, unit, goal, function)``."""
    rows, failed = [], 0
    for path in sorted(HERE.glob("bench_*.py")):
        fnames = None
        spec = importlib.util.spec_from_file_location(path.stem, path)
        mod = importlib.util.module_from_spec(spec)
        try:
            spec.loader.exec_module(mod)
        except Exception:  # a broken module must not hide the others
            traceback.print_exc()
            failed += 1
            continue
        goals = getattr(mod, "GOALS", {})
        fnames = sorted(n for n in dir(mod) if n.startswith("bench_"))
        for fname in fnames:
            if filters and not any(f in path.stem or f in fname for f in filters):
                continue
            try:
                for row in getattr(mod, fname)():
                    name, value, unit = row[:3]
                    goal = row[3] if len(row) > 3 else goals.get(name, "")
                    emit(f"{name} {value:.6g} {unit}")
                    rows.append((name, value, unit, goal, fname))
            except Exception:
                traceback.print_exc()
                emit(f"{fname} nan error")
                rows.append((fname, float("nan"), "error", "", fname))
                failed += 1
    return rows, failed


_HEAD = "| benchmark | value | unit | goal or anchor | measured | command |\n|---|---|---|---|---|---|\n"


def markdown_rows(rows: list[tuple], argv_extra: str) -> dict[str, str]:
    """One Markdown table row per benchmark row, by name, with the date, commit and jax version."""
    import jax  # noqa: PLC0415

    when = f"{datetime.date.today().isoformat()}, {_commit()}, jax {jax.__version__}"
    return {
        n: f"| `{n}` | {v:.4g} | {u} | {g} | {when} | `python benchmarks/run.py {f[6:]}{argv_extra}` |\n"
        for n, v, u, g, f in rows
    }


def update_markdown(path: pathlib.Path, title: str, rows: dict[str, str]) -> None:
    """Put ``rows`` into the table of the section ``## title`` of ``path`` (created if missing): a row
    measured now replaces the row of the same name, every other row keeps its own date until it is
    measured again; the sections of other devices are left as they are."""
    from jaxaero import io  # noqa: PLC0415

    intro = (
        "# Benchmarks\n\nCurrent numbers, one table per device, written by "
        "`python benchmarks/run.py [filter] --markdown BENCHMARKS.md` (do not edit by hand): each row keeps "
        "the date, commit and jax version it was measured at until it is measured again. Compare values as "
        "ratios measured side by side in one run: these machines are shared and noisy.\n\n"
    )
    old = path.read_text() if path.exists() else intro
    parts = re.split(r"(?m)^(?=## )", old)
    head = parts[0] if parts[0].startswith("# Benchmarks") else intro
    sections = {p.splitlines()[0][3:].strip(): p for p in parts[1:]}
    kept = {}
    if title in sections:
        for line in sections[title].splitlines(keepends=True):
            m = re.match(r"\| `([^`]+)` \|", line)
            if m:
                kept[m.group(1)] = line
    kept.update(rows)
    sections[title] = f"## {title}\n\n" + _HEAD + "".join(kept[k] for k in sorted(kept)) + "\n"
    order = sorted(sections, key=lambda t: (not t.startswith("CPU"), t))
    io.write_text(path, head + "".join(sections[t].rstrip() + "\n\n" for t in order).rstrip() + "\n")


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(
        prog="python benchmarks/run.py",
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("Examples::")[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("filters", nargs="*", help="substrings of module or function names (default: all)")
    ap.add_argument("--quick", action="store_true", help="small sizes: a smoke run, not a measurement")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="a size or option of a benchmark")
    ap.add_argument("--markdown", default=None, metavar="PATH", help="rewrite this device's table in PATH")
    a = ap.parse_args(argv)
    _util.QUICK = a.quick
    for kv in a.set:
        if "=" not in kv:
            ap.error(f"--set {kv!r} is invalid: must be NAME=VALUE")
        k, v = kv.split("=", 1)
        _util.OPTIONS[k] = v
    if a.markdown and a.quick:
        ap.error("--markdown records measurements: it cannot be combined with --quick")
    print(device_header(), flush=True)
    rows, failed = run(a.filters, emit=lambda line: print(line, flush=True))
    if a.markdown:
        extra = "".join(f" --set {kv}" for kv in a.set)
        update_markdown(pathlib.Path(a.markdown), device_name(), markdown_rows(rows, extra))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
