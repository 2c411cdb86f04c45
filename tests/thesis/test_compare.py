"""Distribution helpers of jaxaero.thesis.compare (I&I planes, RL vs PD)."""

import numpy as np

from jaxaero.thesis import ch6
from jaxaero.thesis import compare


def test_hover_states_scale_one_is_the_documented_set():
    np.testing.assert_array_equal(
        np.asarray(compare.hover_states(ch6.HOVER_N, 1.0, ch6.HOVER_SEED)), np.asarray(ch6.hover_initial_states())
    )
    wide = np.asarray(compare.hover_states(200, 3.0, 0))
    half = np.asarray(ch6.HOVER_SPREAD)
    dev = np.abs(wide - np.r_[1.0, 1.0, np.zeros(10)])
    assert np.all(dev <= 3 * half + 1e-6) and np.any(dev > half)


def test_summarize_order_statistics_keep_inf():
    v = np.array([3.0, 1.0, 2.0, np.inf])
    s = compare.summarize({"t": v, "flag": np.array([True, False, True, True])})
    assert set(s) == {"t"}
    assert s["t"]["p50"] == 2.0 and np.isinf(s["t"]["p99"]) and s["t"]["finite_rate"] == 0.75


def test_cli_result_is_never_left_truncated(tmp_path, monkeypatch, die_mid_write):
    import json

    import pytest

    monkeypatch.setattr(
        compare, "iandi_planes", lambda n, seed, **kw: {"n": n, "raw": None, "values": list(range(200))}
    )
    out = tmp_path / "iandi.json"
    Interrupted = die_mid_write("iandi.json")
    with pytest.raises(Interrupted):
        compare.main(["iandi", "--n", "3", "--out", str(out)])
    monkeypatch.undo()
    assert not out.exists() or json.loads(out.read_text())["values"] == list(range(200))
