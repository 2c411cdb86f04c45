"""SLS studies: parameters identified from a closed-loop trajectory; the SLS Monte-Carlo scenarios."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import sim, trajectories as tr
from jaxaero.models import sls
from jaxaero.studies import montecarlo as mc
from jaxaero.thesis import sls_studies as S


def test_identify_masses_and_drag_from_gc_trajectory():
    """Record a GC closed loop of a plant with m_Q, m_L and drag off their nominal values; recover them."""
    from jaxaero.control import geometric as G
    from jaxaero.thesis import ch3_gc

    p = S.nominal_params()
    truth = {"m_Q": 1.75, "m_L": 0.2, "L": float(p.L), "drag": 1.4}
    pt = S.perturbed_params(p, {k: jnp.asarray(v) for k, v in truth.items()})
    ctrl = G.sls_geometric_controller(ch3_gc.gc_model(p), ch3_gc.gc_gains(params=p), tr.figure8_sls)
    x0 = jnp.zeros(16).at[0:3].set(tr.figure8_sls(0.0)[:3] + jnp.array([0.5, -0.5, 0.3]))
    dt = 4e-3
    tj = jax.jit(lambda: sim.simulate(lambda t, x, u: sls.full_dynamics(x, u, pt), ctrl, x0, 4.0, dt))()
    assert not bool(tj.diverged)
    est, hist = S.identify_params(tj.t, tj.x, tj.u, params=p, steps=40)
    assert hist[-1] < 1e-6 * hist[0]
    for k in ("m_Q", "m_L", "drag"):
        assert est[k] == pytest.approx(truth[k], rel=2e-2), (k, est)


def test_sls_sampler_ranges():
    samp = S.sls_sampler()
    s = jax.vmap(samp)(jax.random.split(jax.random.PRNGKey(0), 256))
    p = S.nominal_params()
    assert np.all(np.abs(s["m_Q"] / p.m_Q - 1) <= 0.2 + 1e-12)
    assert np.all(np.abs(s["L"] / p.L - 1) <= 0.1 + 1e-12)
    assert np.all((s["drag"] >= 0.5) & (s["drag"] <= 1.5))
    assert np.all(np.abs(s["f_e"]) <= np.array([5.0, 5.0, 10.0]))
    assert s["p_L0"].shape == (256, 3)
    with pytest.raises(ValueError, match="kind"):
        S.make_controller("PID", tr.figure8_sls, 1e-3)


def test_gc_montecarlo_on_sls_scenarios():
    """The SLS scenario plumbing end to end with the GC: the nominal sample (no mismatch, no disturbance,
    no offset) equals a direct ``sim.simulate`` of the same closed loop; random samples run and are flagged."""
    sc = S.sls_scenario("GC", t_final=0.3, dt=2e-3)
    samp = S.sls_sampler()
    r = mc.montecarlo(sc, samp, 4, jax.random.PRNGKey(0), chunk=4, progress=False)
    assert r.n == 4 and set(r.metrics) >= {"rmse", "diverged", "singular", "peak_input"}
    assert r.metrics["peak_input"].shape == (4, 4)
    assert np.all(np.isfinite(r.metrics["rmse"]) | r.metrics["diverged"])
    # the nominal sample through the scenario == the closed loop built by hand
    p = S.nominal_params()
    nominal = {**S.roa_base_sample(p), "p_L0": jnp.array([0.5, 0.0, 0.0])}
    tj = jax.jit(lambda s: mc.rollout(sc, s, jax.random.PRNGKey(0)))(nominal)
    ctrl = S.make_controller("GC", tr.setpoint([0.0, 0.0, 0.0, 0.0]), 2e-3)
    x0 = jnp.zeros(16).at[0].set(0.5)
    tj2 = jax.jit(lambda: sim.simulate(lambda t, x, u: sls.full_dynamics(x, u, p), ctrl, x0, 0.3, 2e-3))()
    np.testing.assert_allclose(tj.x, tj2.x, rtol=1e-12, atol=1e-12)


def _fake_result(rmse, ss, diverged, singular):
    n = len(rmse)
    m = {
        "rmse": np.asarray(rmse, float),
        "peak_error": 2 * np.asarray(rmse, float),
        "ss_error": np.asarray(ss, float),
        "settling_time": np.ones(n),
        "peak_input": np.ones((n, 4)),
        "diverged": np.asarray(diverged),
        "singular": np.asarray(singular),
    }
    return mc.MCResult(scenario="x", metrics=m, samples={})


def test_study_summary_counts_and_order_statistics():
    r = _fake_result(
        [0.1, 0.2, 0.3, np.inf], [0.01, 0.5, 0.02, np.inf], [False, False, False, True], [False, False, True, True]
    )
    s = S.study_summary({"A": r}, success_tol=0.1)["A"]
    # success: rollout 0 only (1 has ss 0.5 > tol, 2 singular, 3 diverged)
    assert s["success_rate"] == 0.25 and s["stable_rate"] == 0.5
    assert s["diverged"] == 1 and s["singular"] == 2 and s["singular_not_diverged"] == 1
    assert s["rmse_p50"] == 0.2 and np.isinf(s["rmse_p99"])  # a diverged rollout is an inf, not dropped
    table = S.summary_markdown({"A": s}, 0.1)
    assert "| A | 4 | 25.00 | 50.00 | 1 | 2 |" in table


def test_run_study_gc_resumes_and_refuses_other_settings(tmp_path):
    """The one-command study end to end with the GC (cheap to build): files, resume, settings check."""
    import json

    kw = dict(kinds=("GC",), chunk=4, t_final=0.2, dt=2e-3, progress=False, log=lambda *a: None)
    r1 = S.run_study(tmp_path, 6, **kw)
    for f in ("summary.md", "summary.json", "cdf.png", "settings.json", "GC/chunk_00001.npz"):
        assert (tmp_path / f).exists(), f
    js = json.loads((tmp_path / "summary.json").read_text())
    assert js["summary"]["GC"]["n"] == 6 and js["timing"]["GC"]["computed_chunks"] == 2
    r2 = S.run_study(tmp_path, 6, **kw)  # resumed: nothing recomputed, same numbers
    assert r2["timing"]["GC"]["computed_chunks"] == 0
    np.testing.assert_array_equal(r1["results"]["GC"].metrics["rmse"], r2["results"]["GC"].metrics["rmse"])
    with pytest.raises(ValueError, match="t_final"):
        S.run_study(tmp_path, 6, **dict(kw, t_final=0.4))


def test_outer_gain_from_thesis_log_weights_is_the_section_4_3_3_gain():
    from jaxaero.control import qsf

    K = np.asarray(S.outer_gain_from_log_weights(S.outer_thesis_log_weights()))
    np.testing.assert_allclose(K, qsf.sls_outer_lqr_gain(), rtol=1e-8, atol=1e-10)
    # differentiable through the CARE: a larger position weight raises the position gain
    g = jax.grad(lambda th: S.outer_gain_from_log_weights(th)[0, 0])(S.outer_thesis_log_weights())
    assert float(g["log_q"][0]) > 0 and float(g["log_r"]) < 0


def test_tied_thesis_weights_are_the_section_3_2_1_gain():
    from jaxaero.control import qsf

    q, r = S.lqr_weights_from_log(S.thesis_log_weights("tied"))
    np.testing.assert_allclose(np.asarray(q), [100, 100, 100, 1, 1, 1] * 2 + [1] * 4)
    assert float(r) == pytest.approx(0.1)
    np.testing.assert_allclose(
        np.asarray(S.lqr_gain_from_log_weights(S.thesis_log_weights("tied"))),
        qsf.sls_full_lqr_gain(),
        rtol=1e-8,
        atol=1e-8,
    )
    with pytest.raises(ValueError, match="weights"):
        S.thesis_log_weights("block")


def test_full_qsf_forward_mode_gradient_matches_finite_differences():
    """The gradient ``tune-full`` uses: forward mode through the differentiable CARE and a full-SLS
    QSF_1 closed loop (16 states, the QSFA control law, RK4), float64. A directional derivative along a
    random direction of the 10 tied log-weights against a central difference; 2 scenarios of a mild
    box, 0.3 s at 100 Hz control (the compile of the tangent program dominates: ~25 s)."""
    from jaxaero.studies import tuning

    sc = S.sls_scenario("QSF_1", t_final=0.3, dt=5e-3, control_dt=1e-2, K="sample")
    J = tuning.closed_loop_cost(sc, lambda th: {"K": S.lqr_gain_from_log_weights(th)})
    samp = S.sls_sampler(f_e_max=(1.0, 1.0, 2.0), tau_e_max=(0.0, 0.0, 0.0), p0_box=(1.0, 1.0, 1.0))
    samples, keys = tuning.draw_samples(samp, 2, jax.random.PRNGKey(0))
    th = S.thesis_log_weights("tied")
    leaves, tdef = jax.tree_util.tree_flatten(th)
    d = jax.tree_util.tree_unflatten(
        tdef, [jax.random.normal(jax.random.PRNGKey(i + 1), a.shape) for i, a in enumerate(leaves)]
    )
    # one compiled program (under the suite's XLA flags: 23 instead of 48 s of compile, same values); the finite
    # differences use its primal output at the shifted weights
    _assert_directional_derivative_matches_fd(J, th, d, samples, keys, min_abs=1e-6)


def test_full_qsf_cost_traces_with_a_traced_gain():
    """The tuning path of the full-SLS QSF (``K="sample"``): the closed-loop cost of a traced gain from
    the CARE traces (eval_shape: no XLA compile), and the gain at the thesis weights is the Section 3.2.1
    gain (up to the solver's rounding off the chain blocks)."""
    from jaxaero.control import qsf
    from jaxaero.studies import tuning

    th0 = S.thesis_log_weights()
    np.testing.assert_allclose(
        np.asarray(S.lqr_gain_from_log_weights(th0)), qsf.sls_full_lqr_gain(), rtol=1e-8, atol=1e-8
    )
    sc = S.sls_scenario("QSF_0", t_final=0.02, dt=1e-2, K="sample")
    J = tuning.closed_loop_cost(sc, lambda th: {"K": S.lqr_gain_from_log_weights(th)})
    samples, keys = tuning.draw_samples(S.sls_sampler(), 2, jax.random.PRNGKey(0))
    out = jax.eval_shape(J, th0, samples, keys)
    assert out.shape == () and out.dtype == jnp.float64


def test_scaled_gain_design_is_the_time_scaled_section_3_2_gain():
    """``integral="scaled"``: every QSF gets the x/y-chain poles of the printed design times 2 (checked on
    the closed-loop eigenvalues), QSF_0 with an integral gain, QSF_1/QSF_2 without."""
    from jaxaero.control import qsf

    K0, ks0 = S.qsf_gains("QSF_0", integral="scaled")
    K1, ks1 = S.qsf_gains("QSF_1", integral="scaled")
    assert ks1 is None and ks0 is not None and np.all(np.asarray(ks0) > 0)
    np.testing.assert_allclose(K0, K1)
    A, B = qsf.brunovsky([6, 6, 2, 2])
    Kp = np.asarray(qsf.sls_full_lqr_gain())
    ev_p = np.sort_complex(np.linalg.eigvals((A - B @ Kp)[:6, :6]))
    ev_s = np.sort_complex(np.linalg.eigvals((A - B @ np.asarray(K1))[:6, :6]))
    np.testing.assert_allclose(ev_s, 2.0 * ev_p, rtol=1e-8)
    with pytest.raises(ValueError, match="integral"):
        S.qsf_gains("QSF_0", integral="bogus")


def _nominal_outer_sample(p_L0=(0.8, -0.5, 0.4)):
    p = sls.SLSParams.table_4_1()
    return {
        "m_Q": jnp.asarray(p.m_Q),
        "m_L": jnp.asarray(p.m_L),
        "L": jnp.asarray(p.L),
        "f_e": jnp.zeros(3),
        "p_L0": jnp.asarray(p_L0),
    }


def test_outer_full_scenario_is_the_ch4_cascade_on_the_nominal_plant():
    """On the nominal Table 4.1 plant without disturbance the study's full-plant scenario (outer QSF ->
    (4.13) -> PX4 loop, QSF evaluated only at its 50 Hz updates) is ``jaxaero.thesis.ch4``'s closed
    loop: same states and inputs (1 s, RK4 2 ms, PX4 at 4 ms)."""
    from jaxaero.thesis import ch4

    s = _nominal_outer_sample()
    scn = ch4.OuterScenario("t", jnp.zeros(16).at[0:3].set(s["p_L0"]), tr.setpoint([0.0, 0.0, 0.0]), 1.0, dt=2e-3)
    tj = ch4.run(scn)
    sc = S.outer_full_scenario(t_final=1.0, dt=2e-3)
    tj2 = jax.jit(lambda s: mc.rollout(sc, s, jax.random.PRNGKey(0)))(s)
    assert tj2.x.shape == tj.x.shape and not bool(tj2.diverged)
    np.testing.assert_allclose(np.asarray(tj2.x), np.asarray(tj.x), atol=1e-10)
    np.testing.assert_allclose(np.asarray(tj2.u), np.asarray(tj.u), atol=1e-9)
    np.testing.assert_allclose(np.asarray(tj2.aux["setpoint"]), np.asarray(tj.aux["setpoint"]), atol=1e-9)
    # the study's cost is the outer tuning's cost on F = aux["setpoint"]
    c = S.outer_full_cost(1e-3)(sc, tj2, s)
    e2 = np.sum((np.asarray(tj.x[:, 0:3])) ** 2, axis=1).mean()
    dF = np.asarray(tj.aux["setpoint"]) - S.hover_force_nominal()
    np.testing.assert_allclose(float(c), e2 + 1e-3 * np.sum(dF**2, axis=1).mean(), rtol=1e-12)


def test_outer_through_inner_forward_gradient_matches_finite_differences():
    """The gradient ``tune-outer-full`` uses: forward mode through the CARE, the outer QSF and the PX4
    cascade on the full plant (float64), along a random direction of the 11 log-weights, against a
    central difference (2 scenarios, 0.2 s; the suite's XLA flags for the compile)."""
    from jaxaero.studies import tuning

    sc = S.outer_full_scenario(t_final=0.2, dt=4e-3, K="sample")
    J = tuning.closed_loop_cost(sc, lambda th: {"K": S.outer_gain_from_log_weights(th)}, S.outer_full_cost(1e-3))
    samples, keys = tuning.draw_samples(S.outer_sampler(), 2, jax.random.PRNGKey(0))
    th = S.outer_thesis_log_weights()
    d = {"log_q": jax.random.normal(jax.random.PRNGKey(1), (10,)), "log_r": jnp.asarray(0.7)}
    _assert_directional_derivative_matches_fd(J, th, d, samples, keys, min_abs=1e-8)


def test_outer_pole_helpers_and_paired_comparison():
    from jaxaero.control import qsf

    P = S.closed_loop_poles(S.outer_gain_from_log_weights(S.outer_thesis_log_weights()))
    assert P.shape == (10,) and np.all(P.real < 0)
    assert np.abs(P).max() == pytest.approx(9.95, abs=0.01)  # docs/results/mjx.md: fastest 9.95 rad/s
    np.testing.assert_allclose(
        np.sort(np.abs(P)), np.sort(np.abs(S.closed_loop_poles(qsf.sls_outer_lqr_gain()))), rtol=1e-6
    )
    pi = S.inner_attitude_poles()
    assert np.all(pi.real < 0) and 6.5 < np.abs(pi).max() < 8.0
    a = {
        "cost": np.array([1.0, 2.0, 4.0]),
        "diverged": np.zeros(3, bool),
        "singular": np.zeros(3, bool),
        "rmse": np.array([1.0, 1.0, 1.0]),
        "peak_error": np.ones(3),
    }
    b = dict(a, cost=np.array([0.5, 3.0, 2.0]))
    r = S.compare_paired(a, b)
    assert r["better_on_pct"] == pytest.approx(200 / 3) and r["cost_reduction_pct"] == pytest.approx(100 * 1.5 / 7)
    assert r["cost_change_pct_p10_p50_p90"][1] == pytest.approx(-50.0)


def _assert_directional_derivative_matches_fd(J, th, d, samples, keys, min_abs):
    """Forward-mode ``dJ/dth . d`` against a central difference of the same compiled program's primal
    (under the suite's XLA flags, conftest: codegen options only, same values; the full-SLS tangent program
    compiles in 23 instead of 48 s, the outer one in 9 instead of 14 s); ``|dJ| > min_abs`` so it cannot pass by
    being zero."""
    f = jax.jit(lambda th: jax.jvp(lambda t: J(t, samples, keys), (th,), (d,))).lower(th).compile()
    v, dv = f(th)
    h = 1e-5
    shift = lambda c: jax.tree_util.tree_map(lambda a, b: a + c * b, th, d)  # noqa: E731
    fd = (f(shift(h))[0] - f(shift(-h))[0]) / (2 * h)
    assert np.isfinite(float(v)) and abs(float(dv)) > min_abs
    np.testing.assert_allclose(float(dv), float(fd), rtol=1e-5)


def test_run_study_refuses_bad_arguments_before_writing_settings(tmp_path):
    """An invalid argument is reported with its name before settings.json exists: it must not leave a
    settings file that then refuses the corrected command."""
    kw = dict(kinds=("GC",), chunk=2, t_final=0.02, dt=1e-2, progress=False, log=lambda *a: None)
    for bad, match in (
        (dict(n=0), "n = 0"),
        (dict(n=2, chunk=0), "chunk = 0"),
        (dict(n=2, integral="bogus"), "integral"),
        (dict(n=2, kinds=()), "kinds"),
        (dict(n=2, t_final=-1.0), "t_final"),
        (dict(n=2, sampler_kw={"f_e_max": (5.0, 5.0)}), "f_e_max"),
    ):
        with pytest.raises(ValueError, match=match):
            S.run_study(tmp_path, **{**kw, **bad})
        assert not (tmp_path / "settings.json").exists(), bad


def test_run_study_settings_are_never_left_truncated(tmp_path, monkeypatch, die_mid_write):
    """An interruption while settings.json is written leaves no settings file (or a complete one), never a
    truncated one that the resume then fails to parse."""
    import json

    Interrupted = die_mid_write("settings.json")
    with pytest.raises(Interrupted):
        S.run_study(tmp_path, 2, kinds=("GC",), chunk=2, t_final=0.02, dt=1e-2, progress=False, log=lambda *a: None)
    monkeypatch.undo()
    sp = tmp_path / "settings.json"
    assert not sp.exists() or json.loads(sp.read_text())["n"] == 2


def test_sls_sampler_and_measure_rate_refuse_bad_arguments():
    for kw, match in (
        (dict(f_e_max=(1.0, 2.0)), "f_e_max"),
        (dict(tau_e_max=(-1.0, 0.0, 0.0)), "tau_e_max"),
        (dict(p0_box=(1.0, np.nan, 1.0)), "p0_box"),
        (dict(drag_range=(-0.5, 1.0)), "drag_range"),
        (dict(rel_mass=1.2), "rel_mass"),
        (dict(noise_std=-0.1), "noise_std"),
    ):
        with pytest.raises(ValueError, match=match):
            S.sls_sampler(**kw)
    with pytest.raises(ValueError, match="chunks"):
        S.measure_rate("GC", n=2, t_final=0.02, dt=1e-2, chunks=0)


def test_sls_roa_name_carries_a_non_default_gain_design(monkeypatch):
    """A map saved with one QSF gain design is not resumed as another's: the design is in the scenario
    name montecarlo checks (the default keeps the names of the maps saved before)."""
    from jaxaero.studies import roa

    monkeypatch.setattr(roa, "success_map", lambda sc, *a, **k: sc)
    names = {i: S.sls_roa("QSF_1", "angles", num=2, t_final=0.1, integral=i).name for i in ("lqr", "scaled")}
    assert names["lqr"] == "sls_stab_QSF_1_roa_angles"
    assert names["scaled"] != names["lqr"]
