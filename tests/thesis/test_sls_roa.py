"""The SLS region-of-attraction maps (studies.sls.sls_roa / the `roa` CLI): QSF (generated C) and GC."""

import json

import numpy as np
import pytest

from jaxaero import cli, codegen
from jaxaero.thesis import sls_studies as sls


def test_bad_plane_and_grid_are_refused():
    with pytest.raises(ValueError, match="plane"):
        sls.sls_roa("GC", "speeds")
    with pytest.raises(ValueError, match="num"):
        sls.sls_roa("GC", num=1)


@pytest.mark.skipif(not codegen.compiler_available(), reason="no C compiler on this machine")
def test_roa_cli_small_grid_resumes(tmp_path, capsys):
    args = [
        "roa",
        "--kinds",
        "QSF_1,GC",
        "--plane",
        "angles",
        "--num",
        "3",
        "--t-final",
        "4",
        "--backend",
        "c",
        "--chunk",
        "5",
        "--no-progress",
        "--out",
        str(tmp_path),
    ]
    assert cli.main(args) == 0
    res = json.loads((tmp_path / "roa_angles.json").read_text())
    assert (tmp_path / "roa_angles.png").exists()
    for k in ("QSF_1", "GC"):
        r = res["results"][k]
        assert r["n"] == 9 and r["computed_chunks"] == 2
    # the centre (load below the quadrotor at rest on the set point) succeeds for both
    for k in ("QSF_1", "GC"):
        roa = sls.sls_roa(
            k,
            "angles",
            num=3,
            t_final=4.0,
            backend="c" if k != "GC" else "xla",
            chunk=5,
            out=tmp_path / f"{k}_angles",
            progress=False,
        )
        assert roa.result.computed_chunks == 0  # read back from the saved chunks
        assert roa.as_grid()[1, 1]
        np.testing.assert_array_equal(roa.points[4], [0.0, 0.0])
