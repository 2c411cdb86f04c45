"""Joint identification of m_Q, m_L, drag and a constant external wrench (f_e, tau_e) from SLS records."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero.thesis import sls_identification as I

DT = 4e-3


@pytest.fixture(scope="module")
def records():
    exc = I.excitations(I.JOINT)
    return exc, jax.jit(lambda e: I.simulate_records(e, t_final=2.0, dt=DT))(exc)


def test_noise_free_joint_fit_recovers_masses_drag_and_disturbance(records):
    """4 records (figure-8, vertical, lateral, step) of the plant with f_e and tau_e; from the Table 3.1
    prior and a zero disturbance the preconditioned L-BFGS recovers all 9 parameters to rounding."""
    _, rec = records
    assert bool(jnp.all(rec.ok))
    # (I.fit inside jax.jit: the same program, compiled with the suite's fast XLA flags)
    th, hist = jax.jit(lambda *a: I.fit(*a, DT, 60))(jnp.asarray(I.prior_vector()), rec.x, rec.u, I.data_scale(rec.x))
    hist = np.asarray(hist)
    last = hist[np.isfinite(hist)][-1]  # NaN past the stop
    assert last < 1e-18 * hist[0]
    err = np.asarray(th) - I.truth_vector()
    np.testing.assert_allclose(err, 0.0, atol=1e-8)  # log-masses/drag (relative), N, N m
    p, fe, te = I.unpack(th)
    assert float(p.m_Q) == pytest.approx(I.TRUTH["m_Q"], rel=1e-8)
    assert float(p.m_L) == pytest.approx(I.TRUTH["m_L"], rel=1e-8)
    np.testing.assert_allclose(np.asarray(fe), I.TRUTH["f_e"], atol=1e-8)
    np.testing.assert_allclose(np.asarray(te), I.TRUTH["tau_e"], atol=1e-8)


def test_identification_loss_gradient_matches_finite_differences(records):
    _, rec = records
    xs, us = rec.x[:2, :150], rec.u[:2, :150]
    sc = I.data_scale(xs)
    th = jnp.asarray(I.prior_vector()) + 0.05 * jax.random.normal(jax.random.PRNGKey(3), (9,))
    L = jax.jit(lambda th: I.loss(th, xs, us, sc, DT))  # jitted: eager dispatch was ~240 small compiles
    g = np.asarray(jax.jit(jax.grad(lambda th: I.loss(th, xs, us, sc, DT)))(th))
    h = 1e-6
    fd = np.array([(float(L(th.at[i].add(h))) - float(L(th.at[i].add(-h)))) / (2 * h) for i in range(9)])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-9 * np.max(np.abs(fd)))


def test_vmap_over_records_equals_loop(records):
    exc, rec = records
    xs, us = rec.x[:, :200], rec.u[:, :200]
    sc = I.data_scale(xs)
    th = jnp.asarray(I.prior_vector())
    # (each jitted: eager dispatch was ~150 small compiles)
    vm = np.asarray(jax.jit(lambda th, xs, us: I.record_losses(th, xs, us, sc, DT))(th, xs, us))
    res = jax.jit(lambda th, x, u: I.residuals(th, x, u, sc, DT))
    loop = np.array([float(jnp.mean(res(th, xs[k], us[k]) ** 2)) for k in range(xs.shape[0])])
    np.testing.assert_allclose(vm, loop, rtol=1e-12)
    assert float(jax.jit(lambda th, xs, us: I.loss(th, xs, us, sc, DT))(th, xs, us)) == pytest.approx(
        loop.mean(), rel=1e-12
    )
    # the records themselves: the vmapped closed loops equal one-at-a-time runs
    one = jax.jit(lambda e: I.simulate_records(e, t_final=0.4, dt=DT))
    both = one(exc)
    for k in (0, 2):
        ek = jax.tree_util.tree_map(lambda a: a[k : k + 1], exc)
        np.testing.assert_allclose(np.asarray(one(ek).x[0]), np.asarray(both.x[k]), rtol=1e-12, atol=1e-12)


def test_input_noise_enters_the_plant_not_the_log(records):
    exc, _ = records
    n = 100
    w = 0.05 * jax.random.normal(jax.random.PRNGKey(0), (exc["a"].shape[0], n, 4))
    rec = jax.jit(lambda w: I.simulate_records(exc, w, t_final=n * DT, dt=DT))(w)
    np.testing.assert_allclose(np.asarray(rec.u_applied - rec.u), np.asarray(w), atol=1e-12)
    # at the truth the logged input leaves a residual, the applied one none
    sc = I.data_scale(rec.x)
    th = jnp.asarray(I.truth_vector())
    L = jax.jit(lambda u: I.loss(th, rec.x, u, sc, DT))  # jitted: eager dispatch was ~100 small compiles
    assert float(L(rec.u_applied)) < 1e-20
    assert float(L(rec.u)) > 1e-8


def test_bad_record_names_and_seed_counts_are_refused():
    with pytest.raises(ValueError, match="bogus"):
        I.excitations(("figure8", "bogus"))
    with pytest.raises(ValueError, match="seeds = 1"):
        I.sweep(seeds=1)  # one seed: err_std (ddof=1) would be NaN


def test_cli_result_is_never_left_truncated(tmp_path, monkeypatch):
    """A process killed while it writes the result leaves no result file and no temporary (the bytes go to
    a unique temporary that only a completed write moves onto the final name)."""
    import json
    import os

    class Killed(BaseException):
        pass

    def killed(*a, **k):
        raise Killed

    monkeypatch.setattr(I, "observability", lambda **kw: {"sets": list(range(200))})
    out = tmp_path / "ident_obs.json"
    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(Killed):
        I.main(["observability", "--out", str(out)])
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    monkeypatch.setattr(I, "observability", lambda **kw: {"sets": list(range(200))})
    assert I.main(["observability", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["sets"] == list(range(200))
