"""Run the benchmarks and print ``name value unit`` lines after a header naming the device.

Benchmarks live in ``benchmarks/bench_*.py``; each module defines functions ``bench_*()`` that return an
iterable of ``(name, value, unit)`` or ``(name, value, unit, goal)`` tuples, where ``goal`` names the
target or anchor the value is compared with (a module may also give them in a dict ``GOALS``). After each
module a ``# bench_x: W s wall, C s CPU`` line gives its wall and CPU time (with its child processes), so
that the length of a full run can be planned (on a loaded machine the CPU time is the better guide).

``--markdown PATH`` writes the whole of ``PATH`` (``BENCHMARKS.md``): a header with the date, commit and
jax version it was written at, one table per device (a row measured now replaces the row of the same
name; every other row keeps the date, commit and jax version it was measured at), a ``GPU`` section that
says so where no GPU was measured, and the table of renamed benchmarks (:data:`RENAMED`).

Examples::

    python benchmarks/run.py                      # everything
    python benchmarks/run.py qsf quad             # modules or functions whose name contains a filter
    python benchmarks/run.py bench_mc_sls         # exactly this function (or module): a filter bench_*
    python benchmarks/run.py --quick              # small sizes: a smoke run
    python benchmarks/run.py studies --set mc_batch=64
    python benchmarks/run.py --markdown BENCHMARKS.md   # measure, and rewrite BENCHMARKS.md with the rows
    python benchmarks/run.py --rewrite BENCHMARKS.md    # rewrite it from the rows it holds, measuring nothing
"""

from __future__ import annotations

import argparse
import datetime
import importlib.util
import math
import os
import pathlib
import platform
import re
import subprocess
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Mapping
from typing import Any, NamedTuple

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from benchmarks import _util  # noqa: E402


class Row(NamedTuple):
    """One measured value: ``function`` is the ``bench_*`` function that returned it."""

    name: str
    value: float
    unit: str
    goal: str
    function: str


class Renamed(NamedTuple):
    """A benchmark that no longer prints under ``old``: ``new`` is the row that measures it now (``""``:
    none does), ``since`` the commit of the change, ``change`` what changed besides the name."""

    old: str
    new: str
    since: str
    change: str


_REWARDS = ("ra", "rb", "rc")

#: every benchmark name that ``benchmarks/run.py`` printed and prints no more; written into the
#: ``Renamed benchmarks`` section of BENCHMARKS.md, and a table row under an old name is dropped once its
#: new name has a row of the same device
RENAMED: tuple[Renamed, ...] = (
    Renamed(
        "ppo_time_to_hover_best_rate",
        "ppo_time_to_hover_best_rate_seed0",
        "c8e7016",
        "one row per seed (seeds 0..4); the old row was the one run of seed 0",
    ),
    Renamed(
        "ppo_time_to_hover_process_wall",
        "ppo_time_to_hover_process_wall_seed0",
        "6f3c6ac",
        "one row per seed (seeds 0..4); the old row was the one run of seed 0",
    ),
    *(
        Renamed(
            f"ppo_hover_osc_tau_{rew}",
            f"ppo_hover_osc_tau_det_{rew}",
            "58ed670",
            "the deterministic policy's RMS torque change per control period over the 10 s "
            f"(`incr_rms_tau`; before, the largest torque oscillation amplitude over the three axes); "
            f"`ppo_hover_osc_tau_stoch_{rew}` the stochastic policy's",
        )
        for rew in _REWARDS
    ),
    *(
        Renamed(f"ppo_hover_osc_u_{rew}", "", "58ed670", "the thrust oscillation amplitude is no longer reported")
        for rew in _REWARDS
    ),
    Renamed(
        "ppo_rc_smallest_torque_oscillation",
        "ppo_rc_smallest_torque_oscillation_det",
        "58ed670",
        "by the deterministic policy's `incr_rms_tau`; `..._stoch` by the stochastic policy's",
    ),
    Renamed(
        "ppo_figure8_rmse_rc_best",
        "",
        "58ed670",
        "the best seed on the clip tuned on the reported seeds; `ppo_figure8_rmse_rc` is now the median "
        "over seeds 20..25 with the clip chosen on seeds 10..15",
    ),
    Renamed(
        "qsf_full_gpu_xla_rows_throughput",
        "",
        "70f8ba6",
        "the scalar program's rows as an XLA graph: measured by `qsf_full_gpu_eval_throughput` with "
        "`--set gpu_mode=xla` until 6a92d69, where codegen dropped that mode",
    ),
)

#: names that kept their name but measure something else since ``since`` (``new`` is the same name): a row of
#: such a name measured before that commit is not comparable with one measured after
REDEFINED: tuple[Renamed, ...] = (
    Renamed(
        "ppo_time_to_hover",
        "ppo_time_to_hover",
        "c8e7016",
        "the median over seeds 0..4 (a seed that never passes counts as infinitely slow); before, the one run of "
        "seed 0 (now `ppo_time_to_hover_seed0`)",
    ),
    Renamed(
        "pd_hover_osc_tau",
        "pd_hover_osc_tau",
        "58ed670",
        "the RMS torque change per control period over the 10 s (`incr_rms_tau`); before, the largest torque "
        "oscillation amplitude over the three axes",
    ),
    Renamed(
        "ppo_figure8_rmse_rc",
        "ppo_figure8_rmse_rc",
        "58ed670",
        "the median over seeds 20..25 with the velocity clip chosen on seeds 10..15; before, the median over the "
        "seeds the clip was chosen on",
    ),
)

#: the results page that holds the GPU training throughput of the Chapter 6 reproduction
GPU_RESULTS = "docs/results/ch6_authors.md"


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


def stamp() -> str:
    """``date, commit, jax version`` of now: the ``measured`` cell of a row and the header's line."""
    import jax  # noqa: PLC0415

    return f"{datetime.date.today().isoformat()}, {_commit()}, jax {jax.__version__}"


def _load(path: pathlib.Path) -> Any:
    spec = importlib.util.spec_from_file_location(path.stem, path)
    if spec is None or spec.loader is None:
        raise ImportError(f"{path} is not a Python module")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _cpu_s() -> float:
    """CPU seconds of this process and its finished children (compilers, worker processes)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def selected(filters: Iterable[str], module: str, function: str) -> bool:
    """Whether ``function`` of ``module`` runs under ``filters`` (none: all). A filter that starts with
    ``bench_`` names one module or one function exactly (``bench_mc_sls`` is not ``bench_mc_sls_cpu_scaling``:
    the command of a table row measures that row's function only); any other filter is a substring of the
    module's or the function's name."""
    filters = list(filters)
    if not filters:
        return True
    return any(f in (module, function) if f.startswith("bench_") else (f in module or f in function) for f in filters)


def run(
    filters: list[str], emit: Callable[[str], Any] = print, directory: pathlib.Path = HERE
) -> tuple[list[Row], int, list[Mapping[str, str]]]:
    """Run the matching benchmarks of ``directory``; ``emit`` each line as it comes. Returns ``(rows, failures, goals)``:
    ``goals`` the ``GOALS`` of every module (loaded whether or not it matched), so that the goal column of
    rows not measured now follows the modules too. Every function starts with the run's ``jax_enable_x64``
    (several turn float64 on): a row measures the same alone as in a full run, where a float32 benchmark
    would otherwise run in float64 after a float64 one."""
    import jax  # noqa: PLC0415

    rows: list[Row] = []
    goals_all: list[Mapping[str, str]] = []
    failed = 0
    for path in sorted(directory.glob("bench_*.py")):
        try:
            mod = _load(path)
        except Exception:  # a broken module must not hide the others
            traceback.print_exc()
            emit(f"{path.stem} nan error")
            failed += 1
            continue
        goals = getattr(mod, "GOALS", {})
        goals_all.append(goals)
        fnames = sorted(n for n in dir(mod) if n.startswith("bench_"))
        t0, c0, ran = time.perf_counter(), _cpu_s(), False
        for fname in fnames:
            if not selected(filters, path.stem, fname):
                continue
            ran = True
            x64 = jax.config.read("jax_enable_x64")
            try:
                for row in getattr(mod, fname)():
                    name, value, unit = row[:3]
                    goal = row[3] if len(row) > 3 else goals.get(name, "")
                    emit(f"{name} {value:.6g} {unit}")
                    rows.append(Row(name, float(value), unit, goal, fname))
            except Exception:
                traceback.print_exc()
                emit(f"{fname} nan error")
                rows.append(Row(fname, math.nan, "error", "", fname))
                failed += 1
            finally:  # a function that turns float64 on does so for itself only
                jax.config.update("jax_enable_x64", x64)
        if ran:
            emit(f"# {path.stem}: {time.perf_counter() - t0:.1f} s wall, {_cpu_s() - c0:.1f} s CPU")
    return rows, failed, goals_all


# ---------------------------------------------------------------- BENCHMARKS.md

_COLUMNS = ("benchmark", "value", "unit", "goal or anchor", "measured", "command")
_GPU_TITLE = "GPU"
_RENAMED_TITLE = "Renamed benchmarks"


def _cell(text: str) -> str:
    # a table cell is one line without an unescaped bar
    return " ".join(str(text).split()).replace("|", "\\|")


def _line(cells: Iterable[str]) -> str:
    return "| " + " | ".join(cells) + " |\n"


def markdown_rows(rows: Iterable[Row], argv_extra: str = "", when: str | None = None) -> dict[str, list[str]]:
    """The table cells of each measured row, by name: value, unit, goal, ``when`` (default :func:`stamp`) and
    the command that measures it. Rows of a benchmark that failed are left out (the table keeps the last
    good measurement, with its own date and commit)."""
    when = stamp() if when is None else when
    return {
        r.name: [
            f"`{r.name}`",
            f"{r.value:.4g}",
            _cell(r.unit),
            _cell(r.goal),
            when,
            f"`python benchmarks/run.py {r.function}{argv_extra}`",
        ]
        for r in rows
        if r.unit != "error"
    }


def parse_tables(text: str) -> dict[str, dict[str, list[str]]]:
    """The device tables of a BENCHMARKS.md: device title -> benchmark name -> the row's cells (the generated
    sections, ``GPU`` and ``Renamed benchmarks``, are not device tables)."""
    tables: dict[str, dict[str, list[str]]] = {}
    for part in re.split(r"(?m)^(?=## )", text)[1:]:
        title = part.splitlines()[0][3:].strip()
        if title in (_GPU_TITLE, _RENAMED_TITLE):
            continue
        rows = {}
        for line in part.splitlines():
            m = re.match(r"\| `([^`]+)` \|", line)
            if m:
                cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
                if len(cells) == len(_COLUMNS):
                    rows[m.group(1)] = cells
        if rows:
            tables[title] = rows
    return tables


def _goal(name: str, goals: Iterable[Mapping[str, str]]) -> str | None:
    for g in goals:
        if goal := g.get(name, ""):
            return goal
    return None


def render(
    tables: Mapping[str, Mapping[str, list[str]]],
    when: str,
    goals: Iterable[Mapping[str, str]] = (),
    renamed: Iterable[Renamed] = RENAMED,
    redefined: Iterable[Renamed] = REDEFINED,
) -> str:
    """The whole BENCHMARKS.md: header (written ``when``), a table per device (CPU first), the ``GPU``
    section where no GPU table exists, and the renamed benchmarks. A row's goal cell is the current one of
    its module's ``GOALS`` where it has one (the goal belongs to the benchmark, not to the measurement)."""
    goals, renamed = list(goals), list(renamed)
    old_names = {r.old: r.new for r in renamed}
    out = [
        "# Benchmarks\n\n",
        f"Written {when} (date, commit, jax version) by `python benchmarks/run.py [filter] --markdown "
        "BENCHMARKS.md` (do not edit by hand). "
        "One table per device; each row keeps the date, commit and jax version it was measured at (its "
        "`measured` cell) until it is measured again, and its `command` measures it again. Compare values as "
        "ratios measured side by side in one run: these machines are shared and noisy.\n",
    ]
    for title in sorted(tables, key=lambda t: (not t.startswith("CPU"), t)):
        rows = tables[title]
        out += [f"\n## {title}\n\n", _line(_COLUMNS), "|---" * len(_COLUMNS) + "|\n"]
        for name in sorted(rows):
            if old_names.get(name) in rows:  # an old name whose new name is measured
                continue
            cells = list(rows[name])
            goal = _goal(name, goals)
            if goal is not None:
                cells[3] = _cell(goal)
            out.append(_line(cells))
    if all(t.startswith("CPU") for t in tables):
        out.append(
            f"\n## {_GPU_TITLE}\n\nNot measured on a GPU at this commit; the training throughput of the Chapter 6 "
            f"reproduction (`jaxaero reproduce ch6-authors`), measured on one H200 and one H100: [{GPU_RESULTS}]({GPU_RESULTS}).\n"
        )
    if renamed:
        out += [
            f"\n## {_RENAMED_TITLE}\n\n",
            "Names that `benchmarks/run.py` printed and prints no more (`RENAMED` in `benchmarks/run.py`).\n\n",
            _line(["old name", "new name", "since", "what changed"]),
            "|---" * 4 + "|\n",
        ]
        for r in renamed:
            new = f"`{r.new}`" if r.new else "none"
            out.append(_line([f"`{r.old}`", new, r.since, _cell(r.change)]))
    redefined = list(redefined)
    if redefined:
        out += [
            "\nNames that kept their name and changed what they measure (`REDEFINED` in `benchmarks/run.py`): "
            "rows measured before and after the commit are not comparable.\n\n",
            _line(["name", "since", "what it measures now"]),
            "|---" * 3 + "|\n",
        ]
        for r in redefined:
            out.append(_line([f"`{r.old}`", r.since, _cell(r.change)]))
    return "".join(out)


def update_markdown(
    path: pathlib.Path,
    title: str | None,
    rows: Mapping[str, list[str]],
    goals: Iterable[Mapping[str, str]] = (),
    when: str | None = None,
) -> str:
    """Write the whole of ``path`` from its device tables with ``rows`` (cells from :func:`markdown_rows`)
    put into the table ``title``: a row measured now replaces the row of the same name, every other row
    keeps its own date until it is measured again, and the tables of other devices are left as they are.
    Returns the text written."""
    from jaxaero import io  # noqa: PLC0415

    tables = parse_tables(path.read_text()) if path.exists() else {}
    if title is not None and rows:
        tables[title] = {**tables.get(title, {}), **rows}
    text = render(tables, stamp() if when is None else when, goals)
    io.write_text(path, text)
    return text


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(
        prog="python benchmarks/run.py",
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("Examples::")[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "filters", nargs="*", help="substrings of module or function names; bench_NAME: exactly that one (default: all)"
    )
    ap.add_argument("--quick", action="store_true", help="small sizes: a smoke run, not a measurement")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="a size or option of a benchmark")
    ap.add_argument("--markdown", default=None, metavar="PATH", help="write PATH with this device's rows measured now")
    ap.add_argument(
        "--rewrite", default=None, metavar="PATH", help="write PATH from the rows it holds, measuring nothing"
    )
    a = ap.parse_args(argv)
    _util.QUICK = a.quick
    for kv in a.set:
        if "=" not in kv:
            ap.error(f"--set {kv!r} is invalid: must be NAME=VALUE")
        k, v = kv.split("=", 1)
        _util.OPTIONS[k] = v
    if a.markdown and a.quick:
        ap.error("--markdown records measurements: it cannot be combined with --quick")
    if a.rewrite and (a.markdown or a.filters or a.quick or a.set):
        ap.error("--rewrite measures nothing: it takes no filters, --markdown, --quick or --set")
    if a.rewrite:
        goals, failed = [], 0
        for path in sorted(HERE.glob("bench_*.py")):
            try:
                goals.append(getattr(_load(path), "GOALS", {}))
            except Exception:  # its rows keep the goal cells they have
                traceback.print_exc()
                failed += 1
        update_markdown(pathlib.Path(a.rewrite), None, {}, goals)
        return 1 if failed else 0
    print(device_header(), flush=True)
    rows, failed, goals = run(a.filters, emit=lambda line: print(line, flush=True))
    if a.markdown:
        extra = "".join(f" --set {kv}" for kv in a.set)
        update_markdown(pathlib.Path(a.markdown), device_name(), markdown_rows(rows, extra), goals)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
