"""Section 3.2 scenario data and tables (jaxaero.thesis.ch3, ch3_gc): cheap checks, no QSF compile."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import sim
from jaxaero.thesis import ch3, ch3_gc as S


def test_studies_match_between_ch3_and_ch3_gc():
    # the two tables compare the same experiments: initial states, disturbances and references agree
    g = ch3.section_3_2_studies(t_stab=2.0, t_track=3.0)
    for grp, names in S.CH3_ORDER.items():
        assert len(g[grp]) == len(names)
        for scn, n in zip(g[grp], names):
            st = S.STUDIES[n]
            np.testing.assert_allclose(scn.x0, S.initial_state(st))
            assert (scn.f_e is not None) == st.disturbed
            if st.disturbed:
                np.testing.assert_allclose(scn.f_e, S.F_E)
                np.testing.assert_allclose(scn.tau_e, S.TAU_E)
            ts = jnp.array([0.0, 0.7, 5.3])
            np.testing.assert_allclose(jax.vmap(scn.reference)(ts), jax.vmap(st.reference)(ts), atol=1e-15)
    assert g["stab"][0].t_final == 2.0 and g["track"][0].t_final == 3.0
    # QSF_0's integral action is the augmented-LQR design in every study; the thesis K_sigma is data
    assert all(s.integral_design == "lqr" for grp in g.values() for s in grp)
    assert g["stab"][0].K_sigma == (2.0, 2.0, 0.5, 0.5) and g["track"][0].K_sigma == (500.0, 500.0, 30.0, 30.0)


def test_section_3_2_runs_rejects_unknown_variant():
    with pytest.raises(ValueError, match="QSF9"):
        ch3.section_3_2_runs(variants=("QSF9",))


def test_metrics_and_markdown_table_report_divergence_and_thrust():
    scn = ch3.stabilization((1.0, 0.0, 0.0), t_final=1.0)
    n = 10
    t = jnp.arange(n) * 0.1
    x = jnp.zeros((n, 16)).at[:, 0].set(jnp.linspace(1.0, 0.1, n))
    valid = jnp.arange(n) < 7  # diverged at t = 0.7 s
    u = jnp.zeros((n, 4)).at[:, 0].set(jnp.where(valid, 17.0, 1e9))  # the frozen tail is not counted
    aux = dict(singular=jnp.arange(n) >= 5)
    traj = sim.Trajectory(t=t, x=x, u=u, aux=aux, valid=valid, x_final=x[-1])
    m = ch3.metrics(scn, traj)
    np.testing.assert_allclose(m["peak"][0], 1.0)
    assert m["diverged"] and m["t_diverged"] == pytest.approx(0.7)
    assert m["singular"] and m["t_singular"] == pytest.approx(0.5)
    assert m["peak_thrust"] == 17.0 and m["min_thrust"] == 17.0
    row = dict(m, study=scn.name, variant="X")
    md = ch3.markdown_table([row, dict(row, study="other")], scn.name)
    assert md.count("| X |") == 1 and "diverged at 0.70 s" in md and "singular flag from 0.50 s" in md


def test_gc_rows_of_the_comparison_are_the_gc_rollouts():
    # gc_vs_qsf batches the studies; its GC trajectories equal single run_gc rollouts
    rows = S.gc_vs_qsf(t_stab=0.2, t_track=0.2, qsf_variants=(), progress=lambda *_: None)
    assert [r["study"] for r in rows] == list(S.STUDIES) and {r["variant"] for r in rows} == {"GC"}
    for name in ("stab_m05", "fig8_dist"):
        st = dataclasses.replace(S.STUDIES[name], t_final=0.2)
        ref = jax.jit(lambda st=st: S.run_gc(st))()
        got = next(r for r in rows if r["study"] == name)
        np.testing.assert_allclose(got["traj"].x, ref.x, rtol=1e-10, atol=1e-12)
        e = np.asarray(ref.x[:, 0:3] - jax.vmap(st.reference)(ref.t)[:, 0:3])
        np.testing.assert_allclose(got["peak"][:3], np.abs(e).max(0), rtol=1e-12)
