"""The package's shape: no import cycles, a light core import, no hidden configuration, an annotated public API.

The layer contracts themselves (the core never imports the reproduction layer; packages in layers) are
import-linter contracts in pyproject.toml, checked by `lint-imports` in .ci/run.
"""

import ast
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PKG = ROOT / "jaxaero"

grimp = pytest.importorskip("grimp")


def _graph():
    return grimp.build_graph("jaxaero")


def _cycles(adj: dict) -> list:
    """Strongly connected components with more than one node (Tarjan), i.e. the import cycles."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in adj.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))
    for v in sorted(adj):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle_between_modules():
    g = _graph()
    adj = {m: set(g.find_modules_directly_imported_by(m)) for m in g.modules}
    assert _cycles(adj) == []


def test_no_import_cycle_between_subpackages():
    g = _graph()

    def top(m):
        parts = m.split(".")
        return ".".join(parts[:2])

    adj = {}
    for m in g.modules:
        for w in g.find_modules_directly_imported_by(m):
            if top(m) != top(w) and top(w) != "jaxaero":
                adj.setdefault(top(m), set()).add(top(w))
    assert _cycles(adj) == []


def test_the_library_reads_only_the_cache_directory_from_the_environment():
    hits = []
    for path in PKG.rglob("*.py"):
        for i, line in enumerate(path.read_text().splitlines(), 1):
            if re.search(r"\benviron\b|\bgetenv\b", line):
                hits.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()}")
    assert len(hits) == 1 and "JAXAERO_CACHE_DIR" in hits[0] and hits[0].startswith("jaxaero/io.py"), hits


def test_import_jaxaero_needs_only_jax_numpy_and_optax():
    code = (
        "import sys, jaxaero, jaxaero.models.sls, jaxaero.control.qsf, jaxaero.sim; "
        "heavy = [m for m in ('mujoco', 'matplotlib', 'brax', 'scipy', 'diffrax', 'tqdm', 'jaxaero.thesis') "
        "if m in sys.modules]; print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def _unannotated(path: pathlib.Path) -> list[str]:
    """The public functions and methods of one module that lack a parameter or return annotation."""
    out: list[str] = []

    def visit(body: list, prefix: str, in_class: bool) -> None:
        for n in body:
            if isinstance(n, ast.ClassDef) and not n.name.startswith("_"):
                visit(n.body, f"{prefix}{n.name}.", True)
            elif isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef) and not n.name.startswith("_"):
                a = n.args
                params = [*a.posonlyargs, *a.args, *a.kwonlyargs, *filter(None, [a.vararg, a.kwarg])]
                if in_class and params and params[0].arg in ("self", "cls"):
                    params = params[1:]
                missing = [x.arg for x in params if x.annotation is None] + (["return"] if n.returns is None else [])
                if missing:
                    out.append(f"{path.relative_to(ROOT)}:{n.lineno} {prefix}{n.name}: {', '.join(missing)}")

    visit(ast.parse(path.read_text()).body, "", False)
    return out


def test_every_public_function_has_type_hints():
    """mypy checks the bodies of annotated functions; this makes sure the public ones are annotated."""
    missing = [m for path in sorted(PKG.rglob("*.py")) for m in _unannotated(path)]
    assert not missing, f"{len(missing)} public functions lack annotations:\n" + "\n".join(missing)


def test_the_annotation_check_sees_a_missing_hint(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def f(x: int):\n    return x\n\nclass A:\n    def g(self, y) -> int:\n        return y\n")
    global ROOT
    saved, ROOT = ROOT, tmp_path
    try:
        assert _unannotated(f) == ["m.py:1 f: return", "m.py:5 A.g: y"]
    finally:
        ROOT = saved
