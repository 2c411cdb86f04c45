"""Every notebook in notebooks/ is executed in quick mode (JAXAERO_QUICK=1), so none can rot."""

import os
import pathlib

import pytest

NB_DIR = pathlib.Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NB_DIR.glob("*.ipynb"))

#: The kernels inherit this process's environment, so they compile with the suite's XLA_FLAGS (conftest:
#: LLVM optimisation off, XLA:CPU's legacy fusion emitters; code generation only). The quick runs are
#: compile-bound (measured alone on the 2-core machine, 2026-12-21: 275 -> 183 s for the seven notebooks
#: besides 06_ppo, 54 -> 23 s for 06_ppo).


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(path, as_version=4)
    env_before = dict(os.environ)
    os.environ["JAXAERO_QUICK"] = "1"
    os.environ["MPLBACKEND"] = "Agg"
    # the kernel is a new process: it finds this checkout's jaxaero even where it is not pip-installed
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(NB_DIR.parent), env_before.get("PYTHONPATH")]))
    try:
        client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                         resources={"metadata": {"path": str(tmp_path)}})
        client.execute()
    finally:
        os.environ.clear()
        os.environ.update(env_before)
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors, errors


def test_there_are_notebooks():
    assert len(NOTEBOOKS) >= 1, "notebooks/ holds no notebook"
