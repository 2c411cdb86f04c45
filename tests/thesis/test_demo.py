"""``jaxaero demo`` (jaxaero.thesis.demo): argument validation, and the quick run end to end."""

import numpy as np
import pytest

from jaxaero import cli
from jaxaero.thesis import demo


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(control_dt=0.0), "control-dt"),
        (dict(control_dt=0.0105), "multiple"),
        (dict(t_final=-1.0), "t-final"),
        (dict(t_final=0.005), "t-final"),
        (dict(lti_t=-1.0), "lti-t"),
        (dict(backend="gpu"), "backend"),
    ],
)
def test_demo_rejects_bad_arguments_before_any_work(tmp_path, kw, match):
    with pytest.raises(ValueError, match=match):
        demo.run_demo(str(tmp_path), progress=lambda *_: None, **kw)
    assert not any(tmp_path.iterdir())


def test_demo_cli_parses():
    args = cli.build_parser().parse_args(["demo", "--out", "x", "--t-final", "5", "--lti-t", "0"])
    assert (args.out, args.t_final, args.control_dt, args.lti_t) == ("x", 5.0, 0.01, 0.0)


def test_demo_quick_figure8(tmp_path):
    """--quick: 4 s of the figure-8, one closed loop per controller, no exactness
    compile, with the default backend (generated C where a compiler exists, as on CI; XLA otherwise:
    the demo's code is the same for both, only ``sim.simulate``'s backend differs, and that is tested
    against XLA in tests/control/test_qsf_codegen.py). Outputs written atomically; QSF_2 (drag-free
    design) already tracks worse."""
    from jaxaero import codegen

    backend = "c" if codegen.compiler_available() else "xla"
    res = demo.run_demo(str(tmp_path), progress=lambda *_: None, quick=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.png", "summary.md"]
    md = (tmp_path / "summary.md").read_text()
    for s in ("QSF_0", "QSF_1", "QSF_2", "r<0>", "Exactness check skipped", "Timings", f"Backend: {backend}"):
        assert s in md, s
    m = res["metrics"]
    assert set(m) == {"QSF_0", "QSF_1", "QSF_2"}
    assert res["lti_max_error"] is None
    for r in m.values():
        assert not r["diverged"] and not r["singular"]
        assert np.all(np.isfinite(r["rmse"]))
    h = lambda n: float(np.hypot(*m[n]["rmse"][:2]))  # noqa: E731
    # measured 1.99 m against 1.40 m over the first 4 s (the 40 s run: 1.7 m against 0.45 m)
    assert h("QSF_2") > 1.2 * h("QSF_1"), (h("QSF_2"), h("QSF_1"))
    assert m["QSF_1"]["peak"][:2].max() < 2.0  # starts at rest on y_d(0): the transient stays bounded
