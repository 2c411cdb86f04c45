"""Every notebook in notebooks/ is executed in quick mode (JAXAERO_QUICK=1), so none can rot."""

import os
import pathlib

import pytest

NB_DIR = pathlib.Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NB_DIR.glob("*.ipynb"))

#: XLA flags of the notebook kernels: conftest's FAST_COMPILE (LLVM optimisation off, XLA:CPU's legacy fusion
#: emitters) for every program a notebook compiles. Code generation only, same values to rounding; the quick
#: runs are compile-bound (measured alone on the 2-core machine, 2026-12-21: 275 -> 183 s for the seven
#: notebooks besides 06_ppo, 54 -> 23 s for 06_ppo). A user's XLA_FLAGS are kept (and win: they come last).
KERNEL_XLA_FLAGS = "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false"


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
    os.environ["XLA_FLAGS"] = " ".join(filter(None, [KERNEL_XLA_FLAGS, env_before.get("XLA_FLAGS")]))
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
