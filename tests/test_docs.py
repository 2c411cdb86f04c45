"""The documentation checker (docs/check_docs.py) passes on the tree, and each of its checks catches what it
is for: a broken link, a command that does not parse, a name that is not in jaxaero, an incomplete package
map and development history."""

import importlib.util
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def check_docs():
    spec = importlib.util.spec_from_file_location("check_docs", ROOT / "docs" / "check_docs.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_tree_passes():
    """README, BENCHMARKS, the docs pages, the notebooks and the docstrings: every check passes."""
    proc = subprocess.run(
        [sys.executable, str(ROOT / "docs" / "check_docs.py")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert " 0 problems" in proc.stdout


@pytest.mark.parametrize(
    "text",
    [
        "## 2026-12-21: the QSF rerun",
        "- 2025-03: switched the integrator",
        "with a small penalty (we tried 0.1) it fails",
        "This time the gain converges.",
        "the start of the previous session's runs",
        "fixed in issue " + "12",  # planted faults are built, so the tree itself holds none
        "see #12 for the numbers",
        "the thesis text at " + "../" + "shared/spec",
        "as DESIGN.md says",
        "our first attempt diverged",
    ],
)
def test_history_is_caught(check_docs, text):
    assert check_docs.history_hits(text), text


@pytest.mark.parametrize(
    "text",
    [
        "| `lqr_eager_n12_f64_time` | 0.002174 | s | | 2026-12-22, 7820b8d, jax 0.10.2 | `python benchmarks/run.py` |",
        "the state at this time step is frozen",
        "Build attempts, best first",
        "figure-8 (3.52), Table 3.1, Figs. 3.2-3.8, Section 4.3.3",
        "[Chapter 3](results/ch3.md#departures-in-one-place), colour '#1f77b4'",
        "iterations 2000-3000 of 4000",
    ],
)
def test_current_facts_pass(check_docs, text):
    assert not check_docs.history_hits(text), check_docs.history_hits(text)


def test_docstrings_are_what_is_checked_in_modules(check_docs, tmp_path):
    """In Python modules the docstrings and ``#:`` comments are checked, not the code."""
    f = tmp_path / "m.py"
    f.write_text(
        '"""A model.\n\nThe rate was halved (we tried 2 ms).\n"""\n'
        "session = 1  # a name in code is not prose\n"
        "#: kept from the previous session\n"
        "X = 1\n"
    )
    hits = [h for line, text in check_docs.docstrings(f) for h in check_docs.history_hits(text, line)]
    assert [(n, t.lower()) for n, t in hits] == [(3, "we tried"), (6, "previous session")]


def test_broken_links_commands_and_names_are_caught(check_docs, tmp_path, monkeypatch):
    page = tmp_path / "page.md"
    page.write_text(
        "# Title\n\n[ok](#title) [gone](missing.md) [bad anchor](#nowhere)\n\n"
        "`jaxaero reproduce ch3 --out DIR` `jaxaero reproduce ch99` `jaxaero.control.qsfa` "
        "`jaxaero.control.no_such_module` `jaxaero.models.sls`, `.SLSParams`, `.nothing_here` "
        "`benchmarks/run.py` `benchmarks/no_such_bench.py` `test_here` `tests/t.py::test_nowhere`\n"
    )
    monkeypatch.setattr(check_docs, "ROOT", tmp_path)
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "benchmarks" / "run.py").write_text("")
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "t.py").write_text("")
    (tmp_path / "tests" / "test_t.py").write_text("def test_here():\n    pass\n")
    links = check_docs.check_links(page)
    assert len(links) == 2 and "missing.md" in links[0] and "#nowhere" in links[1]
    from jaxaero.cli import build_parser

    commands, n = check_docs.check_commands(page, build_parser())
    assert n == 2 and len(commands) == 1 and "ch99" in commands[0]
    names = check_docs.check_names(page)
    assert len(names) == 4, names
    assert "no_such_module" in names[0] and "nothing_here" in names[1] and "no_such_bench" in names[2]
    assert "test_nowhere" in names[3]


def test_package_map_must_match_the_tree(check_docs, tmp_path, monkeypatch):
    pkg = tmp_path / "jaxaero"
    for sub, mods in {"models": ["sls", "rotors", "_private"], "control": ["lqr"]}.items():
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
        for m in mods:
            (pkg / sub / f"{m}.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "io.py").write_text("")
    readme = tmp_path / "README.md"
    monkeypatch.setattr(check_docs, "ROOT", tmp_path)
    head = "## Map of the package\n\n| module | what |\n| --- | --- |\n"
    readme.write_text(
        head + "| `jaxaero.models` | `sls`, `rot*` |\n| `jaxaero.control` | `lqr` |\n| `jaxaero.io` | files |\n"
    )
    assert check_docs.check_package_map(readme) == []
    readme.write_text(head + "| `jaxaero.models` | `sls`, `nosuchmod` |\n| `jaxaero.io` | files |\n")
    problems = check_docs.check_package_map(readme)
    assert any("`nosuchmod`" in p for p in problems)
    assert any("does not name `rotors`" in p for p in problems)
    assert any("no row for jaxaero.control" in p for p in problems)


def _tracked(*paths: str) -> list[pathlib.Path]:
    try:
        out = subprocess.run(["git", "ls-files", "-z", *paths], cwd=ROOT, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [ROOT / p for p in out.decode().split("\0") if p]


def test_docs_stay_small_and_no_result_data_is_tracked():
    """The site's sources (pages, figures) stay under 3 MB, and result data (arrays, checkpoints) is written
    by the commands into --out or the user cache, never committed, except the fixtures of the tests."""
    docs = [p for p in _tracked("docs") if p.is_file() and not p.is_symlink()]
    assert sum(p.stat().st_size for p in docs) < 3 * 2**20
    data = (".npz", ".npy", ".pt", ".pth", ".ckpt", ".pkl", ".msgpack", ".h5")
    tracked = [p.relative_to(ROOT) for p in _tracked() if p.name.endswith(data)]
    assert [p for p in tracked if p.parts[0] != "tests"] == []


def test_benchmark_rows_quoted_must_exist(check_docs, tmp_path, monkeypatch):
    monkeypatch.setattr(check_docs, "ROOT", tmp_path)
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "benchmarks" / "bench_ppo.py").write_text("")
    rows = {"lqr_eager_n12_f64_time", "lqr_batch1000_f32_time"}
    page = tmp_path / "page.md"
    page.write_text(
        "The `lqr_eager_*`, `lqr_batch1000` and `ppo_time_to_hover` rows of `BENCHMARKS.md`; "
        "`control_dt` is an option.\n\n| row | what |\n|---|---|\n| `lqr_missing_*` | none |\n"
    )
    problems = check_docs.check_benchmark_rows(page, rows)
    assert len(problems) == 2, problems
    assert "ppo_time_to_hover" in problems[0] and "lqr_missing_*" in problems[1]


#: the figures and tables of the thesis's Chapters 2-6 (Zifei Jiang, Nonlinear Control of Aerial Manipulators)
THESIS_FIGURES = {2: 7, 3: 19, 4: 6, 5: 16, 6: 11}
THESIS_TABLES = {3: 1, 4: 1, 5: 2, 6: 2}


def _items_in_rows(text: str) -> set[str]:
    """The figures and tables named in the first cells of a page's tables ("Fig. 3.13-3.14", "Table 6.1, Fig. 6.6")."""
    out = set()
    for line in text.splitlines():
        if not line.startswith("| "):
            continue
        first = line.split("|")[1]
        for kind, ch, a, b in re.findall(r"(Figs?\.|Tables?) (\d)\.(\d+)(?:-\d\.(\d+))?", first):
            k = "Table" if kind.startswith("Table") else "Fig."
            out |= {f"{k} {ch}.{n}" for n in range(int(a), int(b or a) + 1)}
        for ch, n in re.findall(r"Table (\d)\.(\d+)", first):
            out.add(f"Table {ch}.{n}")
    return out


def test_every_thesis_figure_and_table_has_a_results_row():
    """Each figure and table of Chapters 2-6 has a row on its chapter's results page, saying what the thesis
    reports, what jaxaero gets and the verdict (diagrams and parameter tables included, as such)."""
    for ch in range(2, 7):
        text = (ROOT / "docs" / "results" / f"ch{ch}.md").read_text()
        items = _items_in_rows(text)
        wanted = {f"Fig. {ch}.{n}" for n in range(1, THESIS_FIGURES[ch] + 1)}
        wanted |= {f"Table {ch}.{n}" for n in range(1, THESIS_TABLES.get(ch, 0) + 1)}
        assert wanted <= items, f"ch{ch}.md has no row for {sorted(wanted - items)}"


def test_lists_of_subcommands_must_be_complete(check_docs, tmp_path, monkeypatch):
    from jaxaero.cli import build_parser

    parser = build_parser()
    targets = sorted(check_docs.subcommands(check_docs.subcommands(parser)["reproduce"]))
    commands = sorted(check_docs.subcommands(parser))
    monkeypatch.setattr(check_docs, "ROOT", tmp_path)
    page = tmp_path / "page.md"
    good = ", ".join(f"`{t}`" for t in targets)
    page.write_text(
        f"`jaxaero reproduce {{{','.join(targets)}}}`, with TARGET one of {good}; `{'jaxaero ' + ' | '.join(commands)}`\n"
    )
    assert check_docs.check_command_lists(page, parser) == []
    page.write_text(
        f"`jaxaero reproduce {{{','.join(targets[1:])}}}` and TARGET one of {good}, `ch99`; "
        f"`jaxaero {' | '.join(commands[:-1])}`\n"
    )
    problems = check_docs.check_command_lists(page, parser)
    assert len(problems) == 3, problems
    assert targets[0] in problems[0] and "ch99" in problems[1] and commands[-1] in problems[2]
