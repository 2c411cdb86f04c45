"""Check the documentation against the tree: links resolve and every quoted command parses.

Run from the repository root: ``python docs/check_docs.py`` (exit status 1 and one line per problem
when something is wrong).

* Links: every relative Markdown link ``[text](target)`` and image in ``README.md`` and ``docs/**/*.md``
  names an existing file, and its ``#anchor`` (if any) a heading of the target page (the slug rule of
  GitHub and of Python-Markdown's ``toc``: lower case, punctuation dropped, spaces to hyphens).
* Commands: every inline code span of those pages that starts with ``jaxaero`` or ``python -m jaxaero``
  is parsed by the ``jaxaero`` command's own parser (:func:`jaxaero.cli.build_parser`), so a renamed
  command or option is caught; upper-case words (``DIR``, ``S``) stand for any value, and a bare
  ``jaxaero COMMAND`` named in prose need only exist. Spans listing alternatives (``a | b``) are
  skipped. ``python -m pytest tests/FILE`` and ``python benchmarks/FILE`` spans must name an
  existing file.

Nothing is executed: argparse only parses.
"""

from __future__ import annotations

import contextlib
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
    """README.md and every Markdown page of the docs site."""
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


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


def check_command(span: str, parser) -> str | None:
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


def check_commands(path: pathlib.Path, parser) -> tuple[list[str], int]:
    """Problems with the commands of one page, and how many commands were parsed."""
    problems, n = [], 0
    for span in CODE.findall(strip_fences(path.read_text(encoding="utf-8"))):
        why = check_command(span, parser)
        if span.strip().startswith(("jaxaero ", "python -m jaxaero", "python -m pytest ", "python benchmarks/")):
            n += 1
        if why:
            problems.append(f"{path.relative_to(ROOT)}: `{span}`: {why}")
    return problems, n


def main() -> int:
    sys.path.insert(0, str(ROOT))
    from jaxaero.cli import build_parser  # noqa: PLC0415

    parser = build_parser()
    problems, n_links, n_cmds = [], 0, 0
    for path in pages():
        problems += check_links(path)
        n_links += len(LINK.findall(CODE.sub("", strip_fences(path.read_text(encoding="utf-8")))))
        p, n = check_commands(path, parser)
        problems += p
        n_cmds += n
    for line in problems:
        print(line)
    print(f"{len(pages())} pages, {n_links} links, {n_cmds} commands: {len(problems)} problems")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
