"""Batched evaluation (hover rollouts, input-oscillation metrics, figure-8 RMSE) against the
trajectory-keeping closed loops of jaxaero.sim and hand computations; the figure-8 clip selection
uses only the selection seeds."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero.rl import evaluate as ev
from jaxaero.rl import networks as nets
from jaxaero.models.quadrotor import QuadParams
from jaxaero.rl import ppo
from jaxaero.rl.envs import input_to_action
from jaxaero.thesis import ch6


def _params(scale=1.0, seed=0):
    p = nets.init_actor_critic(jax.random.PRNGKey(seed), 12, 4, 16, -1.5, obs_scale=ppo.FAST_OBS_SCALE, kind="lecun")
    p["actor"][-1]["W"] = p["actor"][-1]["W"] * scale
    return p


def test_hover_rollout_is_the_hover_test_closed_loop():
    cfg = ppo.preset("fast", "rc")
    s0s = ch6.hover_initial_states(4)
    p = _params(30.0)  # a policy that actually moves the inputs (and crashes some runs)
    u, s, left = jax.jit(lambda q: ev.hover_rollout(q, cfg.env, s0s, t_final=1.2))(p)
    assert u.shape == (4, 30, 4) and s.shape == (4, 31, 12)
    pol = ev.make_policy(p, cfg.env)
    h = ev.hover_test(lambda t, y: pol(y), cfg.env, s0s, t_final=1.2)
    np.testing.assert_allclose(u, h["u"], atol=1e-5)
    np.testing.assert_allclose(s[:, :-1], h["x"], atol=1e-4)
    np.testing.assert_array_equal(left, h["left_volume"])
    _, left_fast, sf = ev.hover_success_fast(pol, cfg.env, s0s, t_final=1.2)
    np.testing.assert_array_equal(left, left_fast)
    np.testing.assert_allclose(s[:, -1], sf, atol=1e-4)
    assert float(jnp.std(u[..., 1:])) > 1e-3  # the comparison above is not of constants


def test_input_oscillation_by_hand():
    rng = np.random.default_rng(1)
    n, K, dt = 3, 60, 0.04
    u = rng.normal(size=(n, K, 4))
    s = rng.normal(size=(n, K + 1, 12))
    m = ev.input_oscillation(jnp.asarray(u), jnp.asarray(s), dt, ss_window=0.4)  # last 10 periods
    for i in range(n):
        tau = u[i, :, 1:]
        d = np.diff(tau, axis=0)
        assert float(m["incr_rms_tau"][i]) == pytest.approx(np.sqrt(np.mean(np.sum(d**2, axis=1))), rel=1e-5)
        assert float(m["incr_rms_u"][i]) == pytest.approx(np.sqrt(np.mean(np.diff(u[i, :, 0]) ** 2)), rel=1e-5)
        assert float(m["std_tau"][i]) == pytest.approx(np.sqrt(np.sum(tau.var(axis=0))), rel=1e-5)
        last = tau[-10:]
        assert float(m["ss_p2p_tau"][i]) == pytest.approx(np.max(0.5 * (last.max(0) - last.min(0))), rel=1e-5)
        assert float(m["ss_tilt_std"][i]) == pytest.approx(np.sqrt(np.sum(s[i, -10:, 3:5].var(axis=0))), rel=1e-5)
        assert float(m["ss_pos_err"][i]) == pytest.approx(np.mean(np.linalg.norm(s[i, -10:, 0:3], axis=1)), rel=1e-5)
    # a constant input has no oscillation; an alternating one +-a has increments of 2a
    a = 0.01
    alt = np.zeros((1, K, 4))
    alt[0, :, 1] = a * (-1.0) ** np.arange(K)
    m2 = ev.input_oscillation(jnp.asarray(alt), jnp.zeros((1, K + 1, 12)), dt)
    assert float(m2["incr_rms_tau"][0]) == pytest.approx(2 * a, rel=1e-6)
    assert float(m2["ss_p2p_tau"][0]) == pytest.approx(a, rel=1e-6)
    assert float(m2["incr_rms_u"][0]) == 0.0


def test_stochastic_rollout_draws_the_learned_gaussian_every_period():
    cfg = ppo.preset("fast", "rc")
    p = _params(0.0)  # mean action 0 everywhere: hover thrust and zero torque
    p["actor"][-1]["b"] = jnp.zeros(4)
    p["log_std"] = jnp.log(jnp.array([0.05, 0.1, 0.2, 0.3]))
    s0s = ch6.hover_initial_states(8)
    u_det, _, _ = ev.hover_rollout(p, cfg.env, s0s, t_final=2.0)
    u, _, _ = ev.hover_rollout(p, cfg.env, s0s, t_final=2.0, key=jax.random.PRNGKey(3))
    assert float(jnp.max(jnp.abs(jnp.diff(u_det, axis=1)))) == 0.0
    a = np.asarray(input_to_action(u, QuadParams.section_6_3_1(), cfg.env))  # (8, 50, 4)
    # sigma per channel (|a| < 1 with overwhelming probability at these sigmas: no clipping)
    np.testing.assert_allclose(a.reshape(-1, 4).std(axis=0), [0.05, 0.1, 0.2, 0.3], rtol=0.12)
    # a given sigma replaces the learned one, with the same underlying draws
    u2, _, _ = ev.hover_rollout(p, cfg.env, s0s, t_final=2.0, key=jax.random.PRNGKey(3), sigma=0.02)
    a2 = np.asarray(input_to_action(u2, QuadParams.section_6_3_1(), cfg.env))
    np.testing.assert_allclose(a2 / 0.02, a / np.array([0.05, 0.1, 0.2, 0.3]), rtol=1e-3, atol=1e-3)
    # independent over initial states and over time (no repeated draws)
    assert not np.allclose(a[0], a[1]) and not np.allclose(a[:, 0], a[:, 1])
    np.testing.assert_allclose(np.corrcoef(a[:, :-1, 2].ravel(), a[:, 1:, 2].ravel())[0, 1], 0.0, atol=0.15)


def test_tracking_rmse_is_the_tracking_closed_loop():
    cfg = ppo.preset("fast", "rc")
    p = _params(1.0, seed=2)
    pol = ev.make_policy(p, cfg.env)
    f = jax.jit(lambda q, v, x: ev.tracking_rmse(q, cfg.env, v, x, t_final=1.0))
    for clip in (1.0, None):
        tr = ev.tracking("policy", pol, cfg.env, t_final=1.0, vel_err_clip=clip)
        rmse, err, div = f(p, jnp.inf if clip is None else clip, jnp.inf)
        assert float(rmse) == pytest.approx(tr["rmse"], rel=1e-5)
        np.testing.assert_allclose(err, tr["err"], atol=1e-5)
        assert bool(div) == tr["diverged"]
    # the position clip acts: clipping the position error to 1 mm changes the flight
    p30 = _params(30.0, seed=2)
    assert abs(float(f(p30, jnp.inf, 1e-3)[0]) - float(f(p30, jnp.inf, jnp.inf)[0])) > 1e-3


def test_figure8_clip_is_chosen_on_the_selection_seeds_only(monkeypatch):
    from jaxaero.thesis import ch6_study as st

    cands = ((np.inf, np.inf), (1.0, np.inf), (0.5, 0.5))
    # fake runs: the selection seeds prefer candidate 1, the test seeds would prefer candidate 2
    table = {"sel": np.array([[3.0, 1.0, 2.0], [3.0, 1.5, 2.5]]), "test": np.array([[3.0, 2.0, 0.5], [4.0, 2.2, 0.7]])}

    def fake_train(reward, seeds, hparams=None, **kw):
        return ppo.preset("tiny", reward), ("sel" if seeds[0] == 10 else "test"), None, 0.0

    def fake_table(cfg, params, c):
        r = table[params]
        return r, np.zeros(r.shape + (5,)), np.zeros(r.shape, bool)

    monkeypatch.setattr(st, "train_seeds", fake_train)
    monkeypatch.setattr(st, "_rmse_table", fake_table)
    monkeypatch.setattr(st, "_hover_rates", lambda cfg, params: np.zeros(2))
    monkeypatch.setattr(st, "_pd_figure8", lambda cfg: {"rmse": 9.0, "err": np.zeros(10), "diverged": False})
    res = st.fig8_part((10, 11), (20, 21), cands)
    assert res["chosen"] == [1.0, np.inf]
    assert res["test_rmse_chosen"] == [2.0, 2.2] and res["test_rmse_unclipped"] == [3.0, 4.0]
