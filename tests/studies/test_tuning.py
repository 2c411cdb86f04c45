"""Gradient tuning of LQR weights through rollouts (via the differentiable CARE) and identification."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxaero import sim
from jaxaero.studies import examples as ex
from jaxaero.studies import tuning


def _setup():
    sc = ex.point_mass_scenario(None, t_final=3.0, dt=0.03)  # controller reads sample["K"]
    gains_fn = lambda th: {"K": ex.point_mass_lqr(th["log_q"], th["log_r"])}
    cost = lambda sc_, tj, s: tuning.tracking_cost(sc_, tj, input_weight=0.02)
    J = tuning.closed_loop_cost(sc, gains_fn, cost)
    samp = ex.point_mass_sampler(rel=0.3, w_max=0.3)
    return sc, gains_fn, cost, J, samp


def test_gradient_through_rollout_and_care_matches_fd():
    sc, gains_fn, cost, J, samp = _setup()
    S, keys = tuning.draw_samples(samp, 4, jax.random.PRNGKey(0))
    th = {"log_q": jnp.array([0.0, 0.0, -1.0, -1.0]), "log_r": jnp.array(0.5)}
    Jj = jax.jit(J)
    g = jax.jit(jax.grad(J))(th, S, keys)
    d = {"log_q": jnp.array([0.3, -0.2, 0.5, 0.1]), "log_r": jnp.array(-0.4)}
    h = 1e-5
    plus = jax.tree_util.tree_map(lambda a, b: a + h * b, th, d)
    minus = jax.tree_util.tree_map(lambda a, b: a - h * b, th, d)
    fd = (Jj(plus, S, keys) - Jj(minus, S, keys)) / (2 * h)
    lin = sum(jnp.sum(a * b) for a, b in zip(jax.tree_util.tree_leaves(g), jax.tree_util.tree_leaves(d)))
    np.testing.assert_allclose(lin, fd, rtol=1e-5)


def test_forward_mode_and_checkpointed_reverse_mode_give_the_same_gradient():
    """``grad="forward"`` (jacfwd over the weights) and reverse mode with every control period
    checkpointed (``remat=True``) give the plain reverse-mode value and gradient; the forward-mode
    gradient matches central finite differences."""
    sc, gains_fn, cost, J, samp = _setup()
    S, keys = tuning.draw_samples(samp, 4, jax.random.PRNGKey(0))
    th = {"log_q": jnp.array([0.0, 0.0, -1.0, -1.0]), "log_r": jnp.array(0.5)}
    v_rev, g_rev = jax.jit(tuning.value_and_grad(J, "reverse"))(th, S, keys)
    v_fwd, g_fwd = jax.jit(tuning.value_and_grad(J, "forward"))(th, S, keys)
    J_remat = tuning.closed_loop_cost(sc, gains_fn, cost, remat=True)
    v_rm, g_rm = jax.jit(tuning.value_and_grad(J_remat, "reverse"))(th, S, keys)
    for v, g in ((v_fwd, g_fwd), (v_rm, g_rm)):
        np.testing.assert_allclose(v, v_rev, rtol=1e-12)
        for a, b in zip(jax.tree_util.tree_leaves(g), jax.tree_util.tree_leaves(g_rev)):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
    Jj = jax.jit(J)
    h = 1e-5
    for i in range(4):
        e = jnp.zeros(4).at[i].set(h)
        fd = (Jj({**th, "log_q": th["log_q"] + e}, S, keys) - Jj({**th, "log_q": th["log_q"] - e}, S, keys)) / (2 * h)
        np.testing.assert_allclose(g_fwd["log_q"][i], fd, rtol=1e-5, atol=1e-9)
    with pytest.raises(ValueError, match="mode"):
        tuning.value_and_grad(J, "adjoint")


def test_tuned_weights_beat_initial_on_held_out():
    sc, gains_fn, cost, J, samp = _setup()
    S_tr, k_tr = tuning.draw_samples(samp, 16, jax.random.PRNGKey(1))
    S_te, k_te = tuning.draw_samples(samp, 64, jax.random.PRNGKey(2))  # held out
    th0 = {"log_q": jnp.zeros(4), "log_r": jnp.array(np.log(10.0))}  # sluggish start
    th, hist = tuning.optimize(J, th0, optimizer=optax.adam(0.1), steps=40, args=(S_tr, k_tr))
    assert hist.shape == (41,) and hist[-1] < 0.7 * hist[0]
    e0 = tuning.evaluate(sc, gains_fn(th0), S_te, k_te, cost)
    e1 = tuning.evaluate(sc, gains_fn(th), S_te, k_te, cost)
    assert e1["cost"].mean() < 0.8 * e0["cost"].mean()
    assert np.mean(e1["cost"] < e0["cost"]) > 0.9  # better on almost every scenario
    assert not e1["diverged"].any()


@pytest.mark.parametrize("method", ["one_step", "rollout"])
def test_identify_mass_and_drag(method):
    true = {"mass": 1.3, "drag": 0.7}
    dt = 0.02
    ts = dt * np.arange(200)
    us = np.stack([2.0 * np.sin(1.3 * ts), 1.5 * np.cos(0.7 * ts)], axis=1)
    f_true = lambda t, x, u: ex.point_mass_dynamics(x, u, true["mass"], true["drag"])
    _, xs = sim.integrate(
        f_true,
        jnp.array([0.5, -0.2, 0.0, 0.3]),
        lambda t: jnp.stack([2.0 * jnp.sin(1.3 * t), 1.5 * jnp.cos(0.7 * t)]),
        ts[-1],
        dt,
    )
    # the record holds the input at each sample (zero-order hold of the same sinusoid would differ:
    # integrate evaluates u at the step start, which is what the record stores)
    f = lambda th, x, u: ex.point_mass_dynamics(x, u, jnp.exp(th["log_m"]), jnp.exp(th["log_d"]))
    th0 = {"log_m": jnp.array(0.0), "log_d": jnp.array(np.log(0.3))}
    th, hist = tuning.identify(f, th0, ts, xs[:200], us, method=method, steps=300, optimizer=optax.adam(0.05))
    assert hist[-1] < 1e-3 * hist[0]
    np.testing.assert_allclose(np.exp(th["log_m"]), true["mass"], rtol=2e-2)
    np.testing.assert_allclose(np.exp(th["log_d"]), true["drag"], rtol=5e-2)
    with pytest.raises(ValueError, match="method"):
        tuning.identify(f, th0, ts, xs[:200], us, method="bogus")


def test_bad_arguments_are_refused_with_their_name():
    """Non-uniform or non-increasing record times (dt <= 0 would divide the one-step loss by zero), an
    unknown integrator, negative steps and an empty training batch are refused, not run into NaN."""
    f = lambda th, x, u: ex.point_mass_dynamics(x, u, jnp.exp(th["log_m"]), 0.5)
    th0 = {"log_m": jnp.array(0.0)}
    xs, us = np.zeros((5, 4)), np.zeros((5, 2))
    for ts in (np.zeros(5), np.array([0.0, 0.1, 0.2, 0.4, 0.5]), -0.1 * np.arange(5)):
        with pytest.raises(ValueError, match="ts"):
            tuning.identify(f, th0, ts, xs, us, steps=1)
    with pytest.raises(ValueError, match="integrator"):
        tuning.identify(f, th0, 0.1 * np.arange(5), xs, us, integrator="rk45")
    with pytest.raises(ValueError, match="steps"):
        tuning.identify(f, th0, 0.1 * np.arange(5), xs, us, steps=-1, optimizer="lbfgs")
    with pytest.raises(ValueError, match="n = 0"):
        tuning.draw_samples(ex.point_mass_sampler(), 0, jax.random.PRNGKey(0))
