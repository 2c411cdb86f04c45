"""The slung-load study breakdown: features of the sampled parameters and the command line."""

import json

import numpy as np
import pytest

from jaxaero.studies import breakdown as B
from jaxaero.thesis import sls_breakdown as SB


def _fake_study(tmp_path, n_chunks=2, chunk=300, seed=5):
    """Chunk files shaped like run_study's, with 'diverged' iff f_e_z < -5 N (NED: pushed down)."""
    from jaxaero.thesis import sls_studies as sls

    p = sls.nominal_params()
    rng = np.random.default_rng(seed)
    d = tmp_path / "QSF_0"
    d.mkdir()
    allfz = []
    for c in range(n_chunks):
        fz = rng.uniform(-10, 10, chunk)
        allfz.append(fz)
        s = {
            "['m_Q']": np.full(chunk, p.m_Q),
            "['m_L']": np.full(chunk, p.m_L),
            "['L']": np.full(chunk, p.L),
            "['drag']": rng.uniform(0.5, 1.5, chunk),
            "['f_e']": np.stack([rng.uniform(-5, 5, chunk), rng.uniform(-5, 5, chunk), fz], 1),
            "['tau_e']": rng.uniform(-1, 1, (chunk, 3)),
            "['p_L0']": rng.uniform(-2, 2, (chunk, 3)),
            "['noise']": np.zeros((chunk, 16)),
        }
        m = {"diverged": fz < -5.0, "singular": np.zeros(chunk, bool), "ss_error": np.ones(chunk)}
        np.savez(d / f"chunk_{c:05d}.npz", **{"m:" + k: v for k, v in m.items()}, **{"s:" + k: v for k, v in s.items()})
    return np.concatenate(allfz), p


def test_sls_features_load_study_and_cli(tmp_path):
    fz, p = _fake_study(tmp_path)
    m, s = B.load_study(tmp_path, "QSF_0")
    np.testing.assert_array_equal(s["['f_e']"][:, 2], fz)  # chunk order kept
    F = SB.sls_features(s)
    M0g = (p.m_Q + p.m_L + p.m_C) * p.g
    np.testing.assert_allclose(F["load"], 1 - fz / M0g, rtol=1e-12)  # nominal masses: weight minus f_e_z
    assert F["f_e_z"].shape == (600,) and np.all(F["|f_e|"] >= np.abs(F["f_e_z"]))
    assert SB.main([str(tmp_path), "--depth", "1", "--out", str(tmp_path / "o")]) == 0
    bd = json.loads((tmp_path / "o" / "breakdown_QSF_0.json").read_text())
    assert bd["tree"]["feature"] in ("f_e_z", "load")
    thr = bd["tree"]["threshold"]
    assert (thr if bd["tree"]["feature"] == "f_e_z" else (1 - thr) * M0g) == pytest.approx(-5.0, abs=0.5)
    rates = sorted(r[3] for r in bd["rules"])
    assert len(rates) == 2 and rates[0] < 0.05 and rates[1] > 0.95
    assert (tmp_path / "o" / "breakdown.png").stat().st_size > 1000
    assert "QSF_0" in (tmp_path / "o" / "breakdown.md").read_text()
