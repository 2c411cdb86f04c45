"""Check the documentation against the tree: links resolve, quoted commands parse, named things exist.

Run from the repository root: ``python docs/check_docs.py`` (exit status 1 and one line per problem
when something is wrong).

* Links: every relative Markdown link ``[text](target)`` and image in ``README.md``, ``BENCHMARKS.md``
  and ``docs/**/*.md`` names an existing file, and its ``#anchor`` (if any) a heading of the target page
  (the slug rule of GitHub and of Python-Markdown's ``toc``: lower case, punctuation dropped, spaces to
  hyphens).
* Commands: every inline code span of those pages that starts with ``jaxaero`` or ``python -m jaxaero``
  is parsed by the ``jaxaero`` command's own parser (:func:`jaxaero.cli.build_parser`), so a renamed
  command or option is caught; upper-case words (``DIR``, ``S``) stand for any value, and a bare
  ``jaxaero COMMAND`` named in prose need only exist. Spans listing alternatives (``a | b``) are
  skipped, but a list of every subcommand (``jaxaero reproduce {ch3,ch4,...}``, "TARGET one of ...",
  ``jaxaero demo | train | ...``) must name each one. ``python -m pytest tests/FILE`` and
  ``python benchmarks/FILE`` spans must name an existing file.
* Names: every code span that starts with a dotted ``jaxaero.`` name names a module or attribute that
  exists (imported and looked up); ``.name`` right after one in the same line is resolved in the same
  package. A span naming a repository file (``benchmarks/run.py``, ``tests/test_sim.py``) names one that
  exists, and one naming a test (``test_x``, ``tests/f.py::test_x``) a test function under ``tests/``.
* Benchmark rows quoted as rows of ``BENCHMARKS.md`` are rows of it.
* The README opens with the install and test commands of ``.ci/run``.
* The package map: the table under *Map of the package* in ``README.md`` names every public module of
  every package it lists (``sitl_*`` covers a family), nothing that is not there, and every public module
  and subpackage of ``jaxaero`` has a row.
* No development history: ``README.md``, ``BENCHMARKS.md``, ``docs/**/*.md``, the notebooks and the
  docstrings (and ``#:`` attribute comments) of ``jaxaero/`` state what is, not how it came to be: no
  dated log entries (a measurement's provenance, ``DATE, COMMIT``, is allowed), no "we tried" /
  "this time" / "previous session" / "first attempt", no issue or pull-request numbers, no paths
  outside the repository.

Nothing is executed: argparse only parses, and only the ``jaxaero`` modules named are imported.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import fnmatch
import importlib
import io
import pathlib
import re
import shlex
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
CODE = re.compile(r"`([^`\n]+)`")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
FENCE = re.compile(r"^\s*(```|~~~)")


def pages() -> list[pathlib.Path]:
    """README.md, BENCHMARKS.md and every Markdown page of the docs site."""
    return [ROOT / "README.md", ROOT / "BENCHMARKS.md", *sorted((ROOT / "docs").rglob("*.md"))]


def strip_fences(text: str) -> str:
    """``text`` with fenced code blocks blanked (their links and spans are code, not Markdown)."""
    out, inside = [], False
    for line in text.splitlines():
        if FENCE.match(line):
            inside = not inside
            out.append("")
            continue
        out.append("" if inside else line)
    return "\n".join(out)


def slug(heading: str) -> str:
    """The anchor of a heading: Markdown markup and punctuation dropped, lower case, spaces to hyphens."""
    text = re.sub(r"`([^`]*)`", r"\1", heading)
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)
    text = re.sub(r"[*_]", "", text).strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return re.sub(r"\s", "-", text)


def anchors(path: pathlib.Path) -> set[str]:
    """The heading anchors of a Markdown page (repeated headings get ``-1``, ``-2``, ...)."""
    seen: dict[str, int] = {}
    out = set()
    for line in strip_fences(path.read_text(encoding="utf-8")).splitlines():
        m = HEADING.match(line)
        if not m:
            continue
        s = slug(m.group(2))
        n = seen.get(s, 0)
        seen[s] = n + 1
        out.add(s if n == 0 else f"{s}-{n}")
    return out


def check_links(path: pathlib.Path) -> list[str]:
    """Problems with the relative links of one page."""
    problems = []
    text = strip_fences(path.read_text(encoding="utf-8"))
    text = CODE.sub("", text)
    for m in LINK.finditer(text):
        target = m.group(1)
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
            continue
        file_part, _, anchor = target.partition("#")
        dest = path if not file_part else (path.parent / file_part).resolve()
        where = f"{path.relative_to(ROOT)}: link {target!r}"
        if not dest.exists():
            problems.append(f"{where}: no file {dest.relative_to(ROOT) if dest.is_relative_to(ROOT) else dest}")
            continue
        if anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            problems.append(f"{where}: no heading with anchor #{anchor} in {dest.relative_to(ROOT)}")
    return problems


def check_command(span: str, parser: argparse.ArgumentParser) -> str | None:
    """Why the command in a code span does not parse, or None when it does (or is not a command)."""
    span = span.strip()
    if span.startswith("python -m jaxaero"):
        argv_text = span[len("python -m jaxaero") :]
    elif span.startswith("jaxaero ") and not span.startswith("jaxaero."):
        argv_text = span[len("jaxaero") :]
    elif span.startswith("python -m pytest "):
        files = [w.split("::")[0] for w in shlex.split(span)[3:] if w.startswith("tests/")]
        missing = [f for f in files if not (ROOT / f).exists()]
        return f"no test file {missing}" if missing else None
    elif span.startswith("python benchmarks/"):
        f = shlex.split(span)[1]
        return None if (ROOT / f).exists() else f"no file {f}"
    else:
        return None
    if " | " in argv_text or "{" in argv_text or "..." in argv_text or "CHAPTER" in argv_text:
        return None  # a list of alternatives or an elided command, not one command line
    if argv_text.strip() in ("", "COMMAND --help"):
        return None
    try:
        argv = shlex.split(argv_text)
    except ValueError as exc:
        return f"cannot split: {exc}"
    argv = [a for a in argv if a != "(source"]
    if not argv or argv[0].endswith(":"):
        return None  # quoted output of a command, not a command line
    # placeholders (DIR, S, N, ...) stand for any value; "1" is a valid directory name, seed and count
    argv = ["1" if re.fullmatch(r"[A-Z]+", a) else a for a in argv]
    if len(argv) <= 2 and not any(a.startswith("-") for a in argv):
        argv = [*argv, "--help"]  # a command named in prose: it must exist, its arguments are elsewhere
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            parser.parse_args(argv)
    except SystemExit as exc:
        if exc.code not in (0, None):
            return err.getvalue().strip().splitlines()[-1] if err.getvalue().strip() else f"exit {exc.code}"
    return None


def check_commands(path: pathlib.Path, parser: argparse.ArgumentParser) -> tuple[list[str], int]:
    """Problems with the commands of one page, and how many commands were parsed."""
    problems, n = [], 0
    for span in CODE.findall(strip_fences(path.read_text(encoding="utf-8"))):
        why = check_command(span, parser)
        if span.strip().startswith(("jaxaero ", "python -m jaxaero", "python -m pytest ", "python benchmarks/")):
            n += 1
        if why:
            problems.append(f"{path.relative_to(ROOT)}: `{span}`: {why}")
    return problems, n


# ---------------------------------------------------------------------------------------------------------
# names and files the pages mention

NAME = re.compile(r"^(jaxaero(?:\.[A-Za-z_]\w*)+)")
REL_NAME = re.compile(r"^\.([A-Za-z_]\w*)$")
TEST_NAME = re.compile(r"^(?:[\w./-]*\.py::)?(test_\w+)$")
REPO_FILE = re.compile(
    r"^((?:benchmarks|tests|jaxaero|notebooks|docs)/[\w./-]*\.(?:py|md|yml|toml|json|png))(?:::\S*)?$"
)


def subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """The subcommands of a parser by name."""
    for action in parser._actions:  # argparse keeps its subparsers there and nowhere public
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def check_command_lists(path: pathlib.Path, parser: argparse.ArgumentParser) -> list[str]:
    """Lists of alternatives name every subcommand: ``jaxaero reproduce {a,b}`` and "TARGET one of `a`, `b`"
    list exactly the reproduce targets, ``jaxaero a | b | ...`` and ``jaxaero tune {a,b}`` exactly theirs."""
    problems = []
    text = strip_fences(path.read_text(encoding="utf-8"))
    top = subcommands(parser)

    def compare(listed: list[str], command: str, where: str) -> None:
        sub = top if command == "jaxaero" else subcommands(top[command]) if command in top else {}
        if set(listed) != set(sub):
            missing, extra = sorted(set(sub) - set(listed)), sorted(set(listed) - set(sub))
            problems.append(f"{path.relative_to(ROOT)}: {where}: missing {missing}, not commands {extra}")

    for span in CODE.findall(text):
        m = re.fullmatch(r"jaxaero (\w+) \{([\w,-]+)\}", span.strip())
        if m:
            compare(m.group(2).split(","), m.group(1), f"`{span}`")
    for m in re.finditer(r"TARGET one of ((?:`[\w-]+`,?\s*(?:or\s+)?)+)", text):
        compare(re.findall(r"`([\w-]+)`", m.group(1)), "reproduce", "the list of TARGETs")
    for span in re.findall(r"`(jaxaero [\w-]+(?:\s*\|\s*[\w-]+)+[^`]*)`", text):
        names = [w.split()[0] for w in span[len("jaxaero ") :].split("|")]
        if len(names) > 4:  # the whole command tree, not a few alternatives
            compare(names, "jaxaero", f"`{span}`")
    return problems


def resolve(name: str) -> bool:
    """Whether a dotted ``jaxaero.`` name is a module or an attribute reachable from one."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            if not hasattr(obj, attr):
                # a submodule not imported by its package
                try:
                    obj = importlib.import_module(f"{obj.__name__}.{attr}")
                except (ImportError, AttributeError):
                    return False
            else:
                obj = getattr(obj, attr)
        return True
    return False


def defined_tests() -> set[str]:
    """The names of the test functions under ``tests/``."""
    return {m for f in (ROOT / "tests").rglob("test_*.py") for m in re.findall(r"^def (test_\w+)", f.read_text(), re.M)}


def check_names(path: pathlib.Path) -> list[str]:
    """Problems with the ``jaxaero.`` names, tests and repository files named in the code spans of one page."""
    problems = []
    tests: set[str] | None = None
    for line in strip_fences(path.read_text(encoding="utf-8")).splitlines():
        package = None
        for span in CODE.findall(line):
            span = span.strip()
            m = NAME.match(span)
            rel = REL_NAME.match(span)
            if m:
                name = m.group(1)
                package = name.rsplit(".", 1)[0]
            elif rel and package:
                name = f"{package}.{rel.group(1)}"
            else:
                t = TEST_NAME.match(span.split()[-1]) if span.split() else None
                if t and "[" not in span:
                    tests = defined_tests() if tests is None else tests
                    if t.group(1) not in tests:
                        problems.append(f"{path.relative_to(ROOT)}: `{span}`: no test {t.group(1)} under tests/")
                f = REPO_FILE.match(span)
                # an upper-case word (NN, DIR) stands for any name
                if (
                    f
                    and not re.search(r"(?<![a-z])[A-Z]{2,}(?![a-z])", f.group(1))
                    and not (ROOT / f.group(1)).exists()
                ):
                    problems.append(f"{path.relative_to(ROOT)}: `{span}`: no file {f.group(1)}")
                continue
            if not resolve(name):
                problems.append(f"{path.relative_to(ROOT)}: `{span}`: no {name} in jaxaero")
    return problems


def benchmark_rows() -> set[str]:
    """The row names of ``BENCHMARKS.md`` (first column of its tables)."""
    f = ROOT / "BENCHMARKS.md"
    return set(re.findall(r"^\| `([^`]+)` \|", f.read_text(encoding="utf-8"), re.M)) if f.exists() else set()


def check_benchmark_rows(path: pathlib.Path, rows: set[str]) -> list[str]:
    """Benchmark rows a page quotes (a paragraph or table about rows of ``BENCHMARKS.md``) must be rows
    of ``BENCHMARKS.md``; a name may be a prefix or a pattern with ``*``."""
    problems = []
    paragraphs = re.split(r"\n\s*\n", strip_fences(path.read_text(encoding="utf-8")))
    # the first word of a row name: of a recorded row, or of a benchmark module (benchmarks/bench_ppo.py: ppo)
    prefixes = {r.split("_")[0] for r in rows}
    prefixes |= {f.stem.split("_")[1] for f in (ROOT / "benchmarks").glob("bench_*.py")}
    for i, para in enumerate(paragraphs):
        about = "BENCHMARKS.md" in para or (i > 0 and "BENCHMARKS.md" in paragraphs[i - 1])
        if not (about and re.search(r"\brows?\b", para)):
            continue
        for span in CODE.findall(para):
            name = span.strip()
            if not re.fullmatch(r"[a-z][a-z0-9]*_[a-z0-9_*]*", name) or name.split("_")[0] not in prefixes:
                continue
            if not any(fnmatch.fnmatch(r, name if "*" in name else name + "*") for r in rows):
                problems.append(f"{path.relative_to(ROOT)}: `{name}`: no such row in BENCHMARKS.md")
    return problems


def check_readme_opening(readme: pathlib.Path) -> list[str]:
    """The README opens with a code block holding the install and test commands that ``.ci/run`` runs."""
    ci = ROOT / ".ci" / "run"
    if not ci.exists():
        return []
    wanted = [
        line.strip().replace(" -q -e ", " -e ")
        for line in ci.read_text(encoding="utf-8").splitlines()
        if line.strip().startswith(("python3 -m pip install", "python3 -m pytest"))
    ]
    m = re.search(r"```\w*\n(.*?)```", readme.read_text(encoding="utf-8"), re.S)
    block = m.group(1) if m else ""
    return [f"README.md: the first code block lacks the command of .ci/run: {w}" for w in wanted if w not in block]


def public_modules(package: str) -> set[str]:
    """The public modules and subpackages of a ``jaxaero`` package, from the tree."""
    d = ROOT.joinpath(*package.split("."))
    out = {f.stem for f in d.glob("*.py") if not f.name.startswith("_")}
    out |= {s.name for s in d.iterdir() if s.is_dir() and (s / "__init__.py").exists() and not s.name.startswith("_")}
    return out


def check_package_map(readme: pathlib.Path) -> list[str]:
    """Problems with the package map of the README: a row per subpackage, naming its public modules."""
    problems, rows, inside = [], [], False
    for line in strip_fences(readme.read_text(encoding="utf-8")).splitlines():
        heading = HEADING.match(line)
        if heading:
            inside = heading.group(2).lower().startswith("map of the package")
            continue
        if inside and line.startswith("|") and "`jaxaero" in line:
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            rows.append((CODE.findall(cells[0]), CODE.findall(" ".join(cells[1:]))))
    if not rows:
        return ["README.md: no package map (a table under a heading 'Map of the package')"]
    listed = set()
    for packages, spans in rows:
        listed |= set(packages)
        subpackages = [p for p in packages if ROOT.joinpath(*p.split(".")).is_dir()]
        names = {s.split("(")[0].strip() for s in spans if re.fullmatch(r"[\w*]+", s.split("(")[0].strip())}
        present = set().union(*(public_modules(p) for p in subpackages)) if subpackages else set()
        for n in sorted(names):
            if not fnmatch.filter(present, n) and not any(resolve(f"{p}.{n}") for p in packages):
                problems.append(f"README.md: package map: `{n}` is in none of {', '.join(packages)}")
        for mod in sorted(present):
            if not any(fnmatch.fnmatch(mod, n) for n in names | set(packages)):
                problems.append(f"README.md: package map: {', '.join(packages)} row does not name `{mod}`")
    for sub in sorted(public_modules("jaxaero")):
        if f"jaxaero.{sub}" not in listed:
            problems.append(f"README.md: package map: no row for jaxaero.{sub}")
    return problems


# ---------------------------------------------------------------------------------------------------------
# development history: the pages state what is

#: a date ``YYYY-MM`` or ``YYYY-MM-DD``, except a measurement's provenance ``DATE, COMMIT`` (BENCHMARKS.md)
DATED = r"\b20\d\d-(?:0[1-9]|1[0-2])(?:-\d\d)?(?![-\d])(?!, [0-9a-f]{7,40}\b)"
HISTORY = re.compile(
    "|".join(
        [
            DATED,
            r"\b(?:we|I) (?:tried|attempted)\b",
            r"\b(?:first|second|third|earlier|previous|last|another|failed|next) attempts?\b",
            r"\battempt (?:#?\d|no\.)",
            r"\bthis time\b(?! (?:step|instant|index|grid|point|horizon|window|scale|constant|series))",
            r"\b(?:this|previous|last|earlier|next|work|working|a later|an earlier) sessions?\b",
            r"\bsessions? \d",
            r"\b(?:issues?|PR|pull requests?|tickets?) #?\d+\b",
            r"(?<![\w&/\"'#])#\d{1,5}\b(?![\w.])",
            r"\.\./shared\b|\bDESIGN\.md\b|/work/|\bworktrees?\b",
        ]
    ),
    re.IGNORECASE,
)


def history_hits(text: str, first_line: int = 1) -> list[tuple[int, str]]:
    """``(line number, matched text)`` of every history pattern in ``text``."""
    out = []
    for i, line in enumerate(text.splitlines()):
        for m in HISTORY.finditer(line):
            out.append((first_line + i, m.group(0)))
    return out


def docstrings(path: pathlib.Path) -> list[tuple[int, str]]:
    """``(first line, text)`` of every string statement (docstrings, attribute docstrings) and every ``#:``
    comment of a Python file: what the API reference shows."""
    source = path.read_text(encoding="utf-8")
    out = [
        (node.lineno, node.value.value)
        for node in ast.walk(ast.parse(source))
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)
    ]
    out += [(i + 1, line) for i, line in enumerate(source.splitlines()) if line.lstrip().startswith("#:")]
    return out


def history_sources() -> list[pathlib.Path]:
    """The files checked for development history."""
    return [*pages(), *sorted((ROOT / "notebooks").glob("*.py")), *sorted((ROOT / "jaxaero").rglob("*.py"))]


def check_history(path: pathlib.Path) -> list[str]:
    """Lines of one file (of a ``jaxaero`` module: its docstrings) that tell development history."""
    if path.is_relative_to(ROOT / "jaxaero"):
        hits = [h for line, text in docstrings(path) for h in history_hits(text, line)]
    else:
        hits = history_hits(path.read_text(encoding="utf-8"))
    return [f"{path.relative_to(ROOT)}:{n}: development history ({text!r}): state what is" for n, text in hits]


def main() -> int:
    sys.path.insert(0, str(ROOT))
    from jaxaero.cli import build_parser  # noqa: PLC0415

    parser = build_parser()
    problems, n_links, n_cmds = [], 0, 0
    for path in pages():
        problems += check_links(path)
        n_links += len(LINK.findall(CODE.sub("", strip_fences(path.read_text(encoding="utf-8")))))
        problems += check_command_lists(path, parser)
        p, n = check_commands(path, parser)
        problems += p
        n_cmds += n
        problems += check_names(path)
    rows = benchmark_rows()
    for path in pages():
        if path.name != "BENCHMARKS.md":
            problems += check_benchmark_rows(path, rows)
    problems += check_package_map(ROOT / "README.md")
    problems += check_readme_opening(ROOT / "README.md")
    sources = history_sources()
    for path in sources:
        problems += check_history(path)
    for line in problems:
        print(line)
    print(
        f"{len(pages())} pages, {n_links} links, {n_cmds} commands, {len(sources)} files without history: "
        f"{len(problems)} problems"
    )
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
