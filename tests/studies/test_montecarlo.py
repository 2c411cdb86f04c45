"""Monte-Carlo machinery on the point-mass example: metrics, determinism, chunking, resume, flags."""

import os
import pathlib
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero.studies import examples as ex
from jaxaero.studies import montecarlo as mc

REPO = pathlib.Path(__file__).resolve().parents[2]
K0 = np.asarray(ex.point_mass_lqr(jnp.zeros(4), jnp.log(0.1)))


def _scenario(K=K0):
    return ex.point_mass_scenario(jnp.asarray(K), t_final=2.0, dt=0.02)


def test_metrics_match_independent_computation():
    sc = _scenario()
    sample = ex.point_mass_sampler()(jax.random.PRNGKey(3))
    m = mc.rollout_metrics(sc, sample, jax.random.PRNGKey(0))
    # independent: explicit python RK4 loop in numpy
    f = lambda x, u: np.asarray(ex.point_mass_dynamics(x, u, sample["mass"], sample["drag"], sample["w"]))
    x = np.asarray(sample["x0"], float)
    xs, us = [], []
    for _ in range(100):
        u = -K0 @ x
        xs.append(x.copy())
        us.append(u)
        h = 0.02
        k1 = f(x, u)
        k2 = f(x + h / 2 * k1, u)
        k3 = f(x + h / 2 * k2, u)
        k4 = f(x + h * k3, u)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    e = np.linalg.norm(np.array(xs)[:, :2], axis=1)
    np.testing.assert_allclose(m["rmse"], np.sqrt(np.mean(e**2)), rtol=1e-10)
    np.testing.assert_allclose(m["peak_error"], e.max(), rtol=1e-12)
    np.testing.assert_allclose(m["ss_error"], e[-10:].mean(), rtol=1e-10)
    np.testing.assert_allclose(m["peak_input"], np.abs(np.array(us)).max(axis=0), rtol=1e-10)
    out = np.nonzero(e > sc.settle_tol)[0]
    expect = np.inf if out[-1] == 99 else (out[-1] + 1) * 0.02
    assert float(m["settling_time"]) == pytest.approx(expect)
    assert not bool(m["diverged"]) and not bool(m["singular"])


def test_diverged_is_flagged_not_nan():
    sc = _scenario()
    # an unstable plant (exponential growth rate 10/s) leaves the bound 1e3 within the horizon
    sc = mc.Scenario(**{**sc.__dict__, "max_abs_state": 1e3, "plant": lambda s: lambda t, x, u: 10.0 * x})
    r = mc.montecarlo(sc, ex.point_mass_sampler(), 8, jax.random.PRNGKey(1), chunk=8, progress=False)
    assert r.metrics["diverged"].all()
    assert np.isposinf(r.metrics["rmse"]).all()
    for v in r.metrics.values():
        assert not np.isnan(np.asarray(v, float)).any()
    assert r.summary()["diverged_rate"] == 1.0


def test_singular_flag_from_scenario():
    sc = _scenario()
    sc = mc.Scenario(**{**sc.__dict__, "singular": lambda x: jnp.abs(x[0]) > 1.5})
    r = mc.montecarlo(sc, ex.point_mass_sampler(x0_box=2.0), 64, jax.random.PRNGKey(2), chunk=64, progress=False)
    expect = np.abs(r.samples["['x0']"][:, 0]) > 1.5  # starts outside: flagged at t = 0
    assert np.all(r.metrics["singular"][expect])
    assert 0 < r.metrics["singular"].mean() < 1


def test_chunking_does_not_change_results_and_vmap_equals_loop():
    sc = _scenario()
    samp = ex.point_mass_sampler()
    key = jax.random.PRNGKey(7)
    a = mc.montecarlo(sc, samp, 37, key, chunk=16, progress=False)
    b = mc.montecarlo(sc, samp, 37, key, chunk=37, progress=False)
    # the dynamics are bit-identical; XLA may fuse the error-norm reductions differently for another
    # batch shape (FMA contraction), hence 1-ulp differences in the error metrics
    np.testing.assert_array_equal(a.metrics["peak_input"], b.metrics["peak_input"])
    for k in a.metrics:
        np.testing.assert_allclose(a.metrics[k], b.metrics[k], rtol=1e-14, atol=0)
    # rollout 5 run alone equals its batched result
    k5 = jax.random.split(jax.random.fold_in(key, 5))
    m5 = mc.rollout_metrics(sc, samp(k5[0]), k5[1])
    np.testing.assert_allclose(a.metrics["rmse"][5], m5["rmse"], rtol=1e-12)
    assert a.n == 37 and a.samples["['mass']"].shape == (37,)


def test_resume_after_kill_is_identical(tmp_path):
    """Kill the process (os._exit) right after chunk 1 is saved; the resumed study recomputes only
    the missing chunks and equals an uninterrupted one."""
    out = tmp_path / "study"
    script = textwrap.dedent(f"""
        import os, jax, jax.numpy as jnp, numpy as np
        jax.config.update("jax_enable_x64", True)
        from jaxaero.studies import examples as ex, montecarlo as mc
        K = jnp.asarray(np.array({K0.tolist()}))
        sc = ex.point_mass_scenario(K, t_final=2.0, dt=0.02)
        def hook(k, m):
            if k == 1:
                os._exit(3)
        mc.montecarlo(sc, ex.point_mass_sampler(), 50, jax.random.PRNGKey(11), chunk=12,
                      out={str(out)!r}, progress=False, on_chunk=hook)
    """)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 3, p.stderr
    saved = sorted(out.glob("chunk_*.npz"))
    assert [s.name for s in saved] == ["chunk_00000.npz", "chunk_00001.npz"]
    assert not list(out.glob(".*.tmp"))
    mtimes = [s.stat().st_mtime_ns for s in saved]

    sc = _scenario()
    seen = []
    r = mc.montecarlo(
        sc,
        ex.point_mass_sampler(),
        50,
        jax.random.PRNGKey(11),
        chunk=12,
        out=out,
        progress=False,
        on_chunk=lambda k, m: seen.append(k),
    )
    assert seen == [2, 3, 4] and r.computed_chunks == 3
    assert [s.stat().st_mtime_ns for s in saved] == mtimes  # finished chunks not redone
    fresh = mc.montecarlo(sc, ex.point_mass_sampler(), 50, jax.random.PRNGKey(11), chunk=12, progress=False)
    for k in fresh.metrics:
        np.testing.assert_array_equal(r.metrics[k], fresh.metrics[k])
    for k in fresh.samples:
        np.testing.assert_array_equal(r.samples[k], fresh.samples[k])
    # a second resume loads everything and computes nothing
    again = mc.montecarlo(sc, ex.point_mass_sampler(), 50, jax.random.PRNGKey(11), chunk=12, out=out, progress=False)
    assert again.computed_chunks == 0
    np.testing.assert_array_equal(again.metrics["rmse"], fresh.metrics["rmse"])
    # different settings on the same directory are refused
    with pytest.raises(ValueError, match="n = 50"):
        mc.montecarlo(sc, ex.point_mass_sampler(), 60, jax.random.PRNGKey(11), chunk=12, out=out, progress=False)


def test_summary_table_and_figures():
    sc = _scenario()
    r = mc.montecarlo(sc, ex.point_mass_sampler(), 40, jax.random.PRNGKey(0), chunk=40, progress=False)
    s = r.summary()
    assert s["n"] == 40 and s["metrics"]["rmse"]["median"] > 0
    assert s["metrics"]["rmse"]["median"] == pytest.approx(np.percentile(r.metrics["rmse"], 50, method="inverted_cdf"))
    assert "peak_input[1]" in s["metrics"]
    table = mc.summary_table({"lqr": r})
    assert table.count("\n") == 2 and "| lqr | 40 |" in table
    import matplotlib

    matplotlib.use("Agg")
    fig = mc.plot_cdfs({"lqr": r})
    assert len(fig.axes) == 4
    fig = mc.plot_histograms({"lqr": r}, metrics=("rmse",))
    assert len(fig.axes) == 1


def test_invalid_arguments():
    sc = _scenario()
    with pytest.raises(ValueError, match="n = 0"):
        mc.montecarlo(sc, ex.point_mass_sampler(), 0, jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="ss_window"):
        mc.Scenario(**{**sc.__dict__, "ss_window": 0.0})
    with pytest.raises(ValueError, match="reserved"):
        mc.Scenario(**{**sc.__dict__, "metrics": {"rmse": lambda t, e, s: 0.0}})
    with pytest.raises(ValueError, match="rel"):
        mc.scaled(1.0, 1.5)


def test_nan_input_is_flagged_inf_not_nan():
    """A controller that returns NaN (here: once |p_x| > 1) makes the rollout diverge; its peak input is
    +inf like the error metrics, never a NaN that would reach the summary statistics."""
    sc = _scenario()
    bad_ctrl = lambda s: lambda t, y: -jnp.asarray(K0) @ y * jnp.where(jnp.abs(y[0]) > 1.0, jnp.nan, 1.0)
    sc = mc.Scenario(**{**sc.__dict__, "controller": bad_ctrl})
    r = mc.montecarlo(sc, ex.point_mass_sampler(x0_box=2.0), 16, jax.random.PRNGKey(4), chunk=16, progress=False)
    starts_out = np.abs(r.samples["['x0']"][:, 0]) > 1.0
    assert starts_out.any() and (~starts_out).any()
    assert np.all(r.metrics["diverged"][starts_out])
    for k, v in r.metrics.items():
        assert not np.isnan(np.asarray(v, float)).any(), k
    assert np.all(np.isposinf(r.metrics["peak_input"][starts_out]))
    ok = ~r.metrics["diverged"]
    assert ok.any() and np.all(np.isfinite(r.metrics["peak_input"][ok]))


def test_resume_refuses_other_scenario_fields_sampler_or_dtype(tmp_path):
    """Same out, name, n, chunk and key but another horizon, sampler or dtype: refused, not mixed."""
    sc = _scenario()
    samp = ex.point_mass_sampler()
    key = jax.random.PRNGKey(8)
    kw = dict(chunk=4, out=tmp_path, progress=False)
    first = mc.montecarlo(sc, samp, 8, key, **kw)
    again = mc.montecarlo(sc, ex.point_mass_sampler(), 8, key, **kw)  # same arguments: resumes
    assert again.computed_chunks == 0
    np.testing.assert_array_equal(again.metrics["rmse"], first.metrics["rmse"])
    with pytest.raises(ValueError, match="t_final"):
        mc.montecarlo(mc.Scenario(**{**sc.__dict__, "t_final": 1.0}), samp, 8, key, **kw)
    with pytest.raises(ValueError, match="sampler"):
        mc.montecarlo(sc, ex.point_mass_sampler(x0_box=1.0), 8, key, **kw)
    with pytest.raises(ValueError, match="dtype"):
        mc.montecarlo(sc, samp, 8, key, dtype=jnp.float32, **kw)


def test_samplers_refuse_non_finite_parameters():
    with pytest.raises(ValueError, match="finite"):
        mc.uniform(0.0, np.inf)
    with pytest.raises(ValueError, match="finite"):
        mc.uniform([0.0, np.nan], [1.0, 1.0])
    with pytest.raises(ValueError, match="std"):
        mc.normal(0.0, np.nan)
    with pytest.raises(ValueError, match="chunk = 0"):
        mc.montecarlo(_scenario(), ex.point_mass_sampler(), 4, jax.random.PRNGKey(0), chunk=0)
