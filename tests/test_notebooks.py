"""Every notebook in notebooks/ is executed in quick mode (JAXAERO_QUICK=1), so none can rot.

The notebooks' one source is the jupytext percent-format ``notebooks/*.py``: each is converted to a
notebook here and executed by a kernel, with the result cache in a fresh temporary directory, so a
notebook that needs reproduced data computes its quick version through ``jaxaero.thesis.results``.
"""

import os
import pathlib

import pytest

NB_DIR = pathlib.Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NB_DIR.glob("[0-9]*.py"))

#: The kernels inherit this process's environment, so they compile with the suite's XLA_FLAGS (conftest:
#: LLVM optimisation off, XLA:CPU's legacy fusion emitters; code generation only): the quick runs are
#: compile-bound.


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path):
    jupytext = pytest.importorskip("jupytext")
    nbclient = pytest.importorskip("nbclient")
    nb = jupytext.read(path)
    assert any(c.cell_type == "code" for c in nb.cells), f"{path.name} holds no code cell"
    env_before = dict(os.environ)
    os.environ["JAXAERO_QUICK"] = "1"
    os.environ["MPLBACKEND"] = "Agg"
    os.environ["JAXAERO_CACHE_DIR"] = str(tmp_path / "cache")
    # the kernel is a new process: it finds this checkout's jaxaero even where it is not pip-installed
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(NB_DIR.parent), env_before.get("PYTHONPATH")]))
    try:
        client = nbclient.NotebookClient(
            nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
        )
        client.execute()
    finally:
        os.environ.clear()
        os.environ.update(env_before)
    errors = [
        o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.get("output_type") == "error"
    ]
    assert not errors, errors


def _without_version(text: str) -> str:
    return "\n".join(line for line in text.splitlines() if "jupytext_version:" not in line)


def test_notebook_sources_round_trip():
    """Each source is in jupytext's percent format as jupytext writes it (reading and writing it back
    changes nothing), so the file is the notebook and nothing else."""
    jupytext = pytest.importorskip("jupytext")
    for path in NOTEBOOKS:
        text = path.read_text()
        again = jupytext.writes(jupytext.reads(text, fmt="py:percent"), fmt="py:percent")
        # the header names the jupytext version that wrote it; any version's rewrite is the same file
        assert _without_version(again) == _without_version(text), (
            f"{path.name} is not in jupytext percent format as written by jupytext"
        )


def test_there_are_notebooks():
    assert len(NOTEBOOKS) >= 1, "notebooks/ holds no notebook"


# ------------------------------------------------------------------------------------------------
# jaxaero.thesis.results: where the notebooks get reproduced data


def test_results_paths_live_in_the_cache_and_quick_is_separate(tmp_path, monkeypatch):
    from jaxaero.thesis import results

    monkeypatch.setenv("JAXAERO_CACHE_DIR", str(tmp_path))
    assert results.path("roa") == tmp_path / "results" / "roa"
    assert results.path("roa", quick=True) == tmp_path / "results" / "quick" / "roa"
    assert not results.exists("roa")
    # the commands write where path() reads, one command line per plane
    cmds = results.command("roa")
    assert len(cmds) == 2 and all(c.startswith("jaxaero roa ") and str(results.path("roa")) in c for c in cmds)
    with pytest.raises(ValueError, match="name"):
        results.path("nope")


def test_results_ensure_computes_once_and_checks_the_files(tmp_path, monkeypatch):
    from jaxaero.thesis import results

    monkeypatch.setenv("JAXAERO_CACHE_DIR", str(tmp_path))
    calls = []

    def compute(d):
        calls.append(d)
        for f in results.RESULTS["roa"].files:
            (d / f).write_text("{}")

    d = results.ensure("roa", compute)
    assert d == results.path("roa") and calls == [d] and results.exists("roa")
    assert results.ensure("roa", compute) == d and len(calls) == 1  # found: not computed again
    assert not results.exists("roa", quick=True)  # the full result is not the quick one

    with pytest.raises(RuntimeError, match="missing"):
        results.ensure("ch6", lambda d: (d / "rewards.json").write_text("{}"))
    # no quick version registered and none given: the caller learns it is missing
    assert results.ensure("sitl", quick=True) is None
