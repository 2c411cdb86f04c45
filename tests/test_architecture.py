"""The package's shape: no import cycles, a light core import, no hidden configuration.

The layer contracts themselves (the core never imports the reproduction layer; packages in layers) are
import-linter contracts in pyproject.toml, checked by `lint-imports` in .ci/run.
"""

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
