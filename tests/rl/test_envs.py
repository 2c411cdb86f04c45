"""The Brax-API quadrotor environment: fields, rewards (6.25)-(6.28), termination, action map."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero.models import quadrotor as quad
from jaxaero.rl import envs


def test_state_has_brax_fields_and_replace():
    env = envs.QuadrotorEnv(envs.EnvConfig(reward="rc"))
    st = jax.jit(env.reset)(jax.random.PRNGKey(0))
    for f in ("pipeline_state", "obs", "reward", "done", "metrics", "info"):
        assert hasattr(st, f)
    assert st.obs.shape == (12,) and env.observation_size == 12 and env.action_size == 4
    st2 = jax.jit(env.step)(st, jnp.zeros(4))
    assert st2.obs.shape == (12,) and st2.reward.shape == () and float(st2.done) == 0.0
    assert st.replace(done=jnp.ones(())).done == 1.0


def test_initial_distribution_is_the_documented_box():
    env = envs.QuadrotorEnv()
    s = jax.vmap(env.sample_initial_state)(jax.random.split(jax.random.PRNGKey(1), 2000))
    c = env.config
    lim = np.r_[c.init_pos_spread, [c.init_eta_spread] * 3, [c.init_vel_spread] * 3, [c.init_omega_spread] * 3]
    d = np.asarray(s) - np.r_[1.0, 1.0, 0.0, np.zeros(9)]
    assert np.all(np.abs(d) <= lim + 1e-6)
    np.testing.assert_allclose(np.abs(d).max(axis=0), lim, rtol=0.02)  # the box is filled


def test_rewards_by_hand():
    s = jnp.array([0.3, -0.4, 0.2, 0, 0, 0, 1.0, 2.0, 2.0, 0.0, 3.0, 4.0])
    tau = jnp.array([0.03, 0.0, 0.04])
    assert float(envs.reward("ra", s, tau)) == pytest.approx(1 - 3 - 5)
    assert float(envs.reward("rb", s, tau)) == pytest.approx(1 - 3 - 5 - np.sqrt(0.29))
    assert float(envs.reward("rc", s, tau)) == pytest.approx(1 - 3 - 5 - np.sqrt(0.29) - 0.05)
    s_out = s.at[2].set(-0.6)  # above the band: r0 = -1
    assert float(envs.reward("ra", s_out, tau)) == pytest.approx(-1 - 3 - 5)


def test_step_is_624_with_the_mapped_input_and_action_repeat():
    cfg = envs.EnvConfig(reward="ra", action_repeat=3)
    env = envs.QuadrotorEnv(cfg)
    s0 = jnp.array([1.0, 1.0, 0, 0.05, -0.02, 0.1, 0.1, 0, 0, 0.1, 0, 0], jnp.float32)
    a = jnp.array([0.2, -0.5, 0.3, 2.0])  # last one is clipped to 1
    st = env.step(env.reset_to(s0), a)
    u = jnp.array([0.5 * 9.81 * 1.2, -0.025, 0.015, 0.05])
    np.testing.assert_allclose(envs.action_to_input(a, env.params, cfg), u, rtol=1e-6)
    ref = s0
    for _ in range(3):
        ref = quad.step(ref, u, env.params, 1e-3)
    np.testing.assert_allclose(st.pipeline_state, ref, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(envs.input_to_action(u, env.params, cfg), jnp.clip(a, -1, 1), rtol=1e-6)


def test_termination_outside_the_volume_with_penalty():
    env = envs.QuadrotorEnv(envs.EnvConfig(reward="ra"))
    s0 = jnp.zeros(12).at[0].set(2.9995).at[6].set(1.0)  # crosses p1 = 3 in the first step
    st = env.step(env.reset_to(s0), jnp.zeros(4))
    assert float(st.done) == 1.0
    assert float(st.reward) == pytest.approx(float(envs.reward("ra", st.obs, jnp.zeros(3))) - 1000.0, rel=1e-5)
    st2 = env.step(env.reset_to(jnp.zeros(12)), jnp.zeros(4))
    assert float(st2.done) == 0.0


def test_nonfinite_action_ends_the_episode_with_a_finite_reward():
    """A NaN action is a crash: done, the state frozen at the last finite one, the reward of that state with
    zero torque minus the crash penalty (finite: no NaN reaches GAE). A wrong action shape is an error."""
    env = envs.QuadrotorEnv(envs.EnvConfig(reward="rc"))
    st0 = env.reset_to(jnp.zeros(12).at[0].set(0.5))
    st = env.step(st0, jnp.array([0.0, jnp.nan, 0.0, 0.0]))
    assert float(st.done) == 1.0
    np.testing.assert_array_equal(np.asarray(st.obs), np.asarray(st0.obs))
    expect = float(envs.reward("rc", st0.obs, jnp.zeros(3))) - env.config.crash_penalty
    assert np.isfinite(float(st.reward)) and float(st.reward) == pytest.approx(expect, rel=1e-6)
    for bad in (jnp.zeros(3), jnp.zeros(5), jnp.zeros((2, 4))):
        with pytest.raises(ValueError, match=r"action has shape .*expected \(4,\)"):
            env.step(st0, bad)


def test_invalid_config_raises():
    with pytest.raises(ValueError, match="reward"):
        envs.EnvConfig(reward="rd")
    with pytest.raises(ValueError, match="action_repeat"):
        envs.EnvConfig(action_repeat=0)
    with pytest.raises(ValueError, match="tilt_limit"):
        envs.EnvConfig(tilt_limit=1.6)


def test_fast_hover_check_agrees_with_the_full_hover_test():
    # a stateless PD law (6.29) at the origin: the trainer's fast check and the trajectory-keeping
    # hover test (jaxaero.sim) must give the same flags, and the law must actually hover some states
    from jaxaero.control.pd import PDGains, pd_law
    from jaxaero.rl import evaluate
    from jaxaero.thesis import ch6

    qp = quad.QuadParams.section_6_3_1()
    z = jnp.zeros(3, jnp.float32)
    g = PDGains(k1p_o=0.1, k1d_o=0.15, k2p_o=0.1, k2d_o=0.15, k1p_i=0.3, k1d_i=0.1, k2p_i=0.3, k2d_i=0.1)
    law = lambda s: pd_law(g, qp, s, z, z)[0]  # noqa: E731  (stiffer than the thesis gains)
    cfg = envs.EnvConfig(reward="rc", action_repeat=10)
    s0s = ch6.hover_initial_states(12)
    ok_fast, left_fast, sf = jax.jit(lambda s: evaluate.hover_success_fast(law, cfg, s))(s0s)
    full = evaluate.hover_test(lambda t, y: law(y), cfg, s0s)
    np.testing.assert_array_equal(np.asarray(ok_fast), np.asarray(full["success"]))
    np.testing.assert_array_equal(np.asarray(left_fast), np.asarray(full["left_volume"]))
    np.testing.assert_allclose(jnp.linalg.norm(sf[:, 0:3], axis=-1), full["final_pos_err"], rtol=1e-4, atol=1e-5)
    assert np.asarray(ok_fast).mean() > 0.5
    # a law that flies off fails it
    ok_bad, left_bad, _ = jax.jit(lambda s: evaluate.hover_success_fast(lambda x: law(x).at[1].set(0.05), cfg, s))(
        s0s
    )  # constant roll torque: tips over
    assert not np.any(np.asarray(ok_bad)) and np.all(np.asarray(left_bad))


# ---- the training protocol of the Chapter 6 code (AuthorsHoverEnv)

from jaxaero.models import rlschool as rls  # noqa: E402


def test_authors_substeps_follow_the_simulators_integer_division():
    c = envs.AuthorsEnvConfig()
    # the simulator's int(dt / precision) with the period in float32 is 9 (in float64 it is 10)
    assert int(np.float32(0.01) / 0.001) == 9 == c.n_substeps == c.action_repeat and int(0.01 / 0.001) == 10
    assert c.actions_per_episode == 1000 and c.episode_length == 9000
    c10 = envs.AuthorsEnvConfig(substeps=None)
    assert c10.n_substeps == 10 and c10.actions_per_episode == 1000
    # one action is exactly n_substeps steps of the plant with the mapped voltages
    a = jnp.array([-0.31, -0.30, -0.32, -0.29])
    for cfg in (c, c10):
        env = envs.AuthorsHoverEnv(cfg)
        st = jax.jit(env.step)(env.reset(None), a)
        U = rls.voltage_from_action(a, env.params)
        x = rls.at_rest(jnp.float32)
        for _ in range(cfg.n_substeps):
            x = rls.substep(x, U, env.params)
        for got, want in zip(jax.tree_util.tree_leaves(st.pipeline_state), jax.tree_util.tree_leaves(x)):
            np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(U, 0.1 + (a + 1) * 7.45, rtol=1e-6)


def test_authors_reset_is_at_rest_5m_above_the_ground():
    env = envs.AuthorsHoverEnv()
    st = env.reset(jax.random.PRNGKey(3))
    x = st.pipeline_state
    assert np.all(np.asarray(x.p) == 0) and np.all(np.asarray(x.v) == 0) and np.all(np.asarray(x.w_r) == 0)
    np.testing.assert_array_equal(x.R, np.eye(3))
    assert st.obs.shape == (16,) == (env.observation_size,)
    assert float(st.obs[15]) == 5.0 and float(st.obs[8]) == pytest.approx(-9.8)
    s2 = envs.AuthorsHoverEnv(plant="thesis").reset(None)
    assert s2.obs.shape == (12,) and np.all(np.asarray(s2.obs) == 0)


def test_authors_reward_terms_by_hand():
    c = envs.AuthorsEnvConfig()
    v, w, p, tau = (
        np.array([1.0, 2.0, 2.0]),
        np.array([0.0, 3.0, 4.0]),
        np.array([0.3, -0.4, 0.0]),
        np.array([0.03, 0.04, 0.0]),
    )
    f = jax.jit(
        lambda P, crash, dz, wts: envs.authors_reward(
            c, P, crash, jnp.asarray(v), jnp.asarray(w), jnp.asarray(p), jnp.asarray(tau), dz, wts
        )
    )
    # in the band: -0.01 P + 1 - 3 - 5 (+ -0.5 - 0.05) + 10
    assert float(f(12.0, False, 0.2, (0.0, 0.0))) == pytest.approx(-0.12 + 1 - 3 - 5 + 10, rel=1e-12)
    assert float(f(12.0, False, -0.49, (1.0, 0.0))) == pytest.approx(-0.12 + 1 - 3 - 5 - 0.5 + 10, rel=1e-12)
    assert float(f(12.0, False, 0.2, (1.0, 1.0))) == pytest.approx(-0.12 + 1 - 3 - 5 - 0.5 - 0.05 + 10, rel=1e-12)
    # out of the band: 0.5 - |dz|, floored at -20; the power term is capped at 1; a crash loses the healthy 1
    assert float(f(12.0, False, 3.0, (0.0, 0.0))) == pytest.approx(-0.12 + 1 - 8 + (0.5 - 3.0), rel=1e-12)
    assert float(f(12.0, False, -40.0, (0.0, 0.0))) == pytest.approx(-0.12 + 1 - 8 - 20, rel=1e-12)
    assert float(f(500.0, True, 0.0, (0.0, 0.0))) == pytest.approx(-1 + 0 - 8 + 10, rel=1e-12)


def test_authors_step_reward_is_the_hand_computation_on_the_new_state():
    env = envs.AuthorsHoverEnv(reward="rc")
    st = env.reset(None)
    a = jnp.array([0.1, -0.2, 0.15, -0.05])
    for _ in range(30):
        st = env.step(st, a)
    x = st.pipeline_state
    c = env.config
    n = lambda q: float(np.linalg.norm(np.asarray(q, np.float64)))  # noqa: E731
    dz = float(x.p[2])
    band = 10.0 if abs(dz) < 0.5 else max(-20.0, 0.5 - abs(dz))
    want = -min(0.01 * float(x.power), 1.0) + 1.0 - n(x.v) - n(x.omega) - n(x.p) - n(x.tau_prop) + band
    assert float(st.reward) == pytest.approx(want, rel=1e-5, abs=1e-5)
    assert float(st.done) == 0 and float(x.power) > 0 and n(x.omega) > 0.1
    assert float(st.metrics["altitude"]) == pytest.approx(c.height + dz, rel=1e-6)


def test_authors_ground_and_failure_bounds_terminate():
    env = envs.AuthorsHoverEnv(reward="ra")
    x = rls.at_rest(jnp.float32)
    falling = x.__class__(
        **{**x.__dict__, "p": jnp.array([0.0, 0.0, -4.98], jnp.float32), "v": jnp.array([0.0, 0.0, -5.0], jnp.float32)}
    )
    st = env.step(env.reset_to(falling), -jnp.ones(4))
    assert float(st.done) == 1.0 and float(st.metrics["altitude"]) < 0
    # the healthy reward is lost at the crash
    n = float(np.linalg.norm(st.pipeline_state.v)) + float(np.linalg.norm(st.pipeline_state.omega))
    dz = abs(float(st.pipeline_state.p[2]))
    want = -min(0.01 * float(st.pipeline_state.power), 1.0) - n + max(-20.0, 0.5 - dz)
    assert float(st.reward) == pytest.approx(want, rel=1e-5)
    spinning = x.__class__(**{**x.__dict__, "omega": jnp.array([0.0, 0.0, 1000.5], jnp.float32)})
    assert float(env.step(env.reset_to(spinning), jnp.zeros(4)).done) == 1.0
    fast = x.__class__(**{**x.__dict__, "v": jnp.array([200.0, 0.0, 0.0], jnp.float32)})
    assert float(env.step(env.reset_to(fast), jnp.zeros(4)).done) == 1.0
    st_nan = env.step(env.reset(None), jnp.array([jnp.nan, 0.0, 0.0, 0.0]))
    assert float(st_nan.done) == 1.0 and np.isfinite(float(st_nan.reward))
    # staying in the air is no termination
    assert float(env.step(env.reset(None), jnp.zeros(4)).done) == 0.0


def test_authors_thesis_plant_is_624_with_u_tau_actions_and_the_ground_at_5m():
    env = envs.AuthorsHoverEnv(plant="thesis", reward="rc")
    a = jnp.array([0.2, -0.5, 0.3, 0.1])
    st = env.step(env.reset(None), a)
    u = envs.action_to_input(a, env.params, env.config)
    ref = jnp.zeros(12)
    for _ in range(9):
        ref = quad.step(ref, u, env.params, 1e-3)
    np.testing.assert_allclose(st.pipeline_state, ref, rtol=1e-6, atol=1e-8)
    s = np.asarray(st.pipeline_state, np.float64)
    want = (
        1.0
        - np.linalg.norm(s[6:9])
        - np.linalg.norm(s[9:12])
        - np.linalg.norm(s[0:3])
        - np.linalg.norm(np.asarray(u[1:4]))
        + 10.0
    )  # no motor model: no power term
    assert float(st.reward) == pytest.approx(want, rel=1e-5)
    below = jnp.zeros(12, jnp.float32).at[2].set(4.999).at[8].set(2.0)  # NED: p3 = +5 is the ground
    assert float(env.step(env.reset_to(below), jnp.zeros(4)).done) == 1.0


def test_authors_invalid_config_raises():
    for kw, name in (
        ({"plant": "x"}, "plant"),
        ({"reward": "rd"}, "reward"),
        ({"substeps": 0}, "substeps"),
        ({"episode_actions": 0}, "episode_actions"),
        ({"control_dt": 1e-4}, "control_dt"),
        ({"height": 0.0}, "height"),
    ):
        with pytest.raises(ValueError, match=name):
            envs.AuthorsEnvConfig(**kw)
