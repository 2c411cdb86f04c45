"""The evaluation path of the authors' protocol against independent computations: the env stepped by hand,
the plant's own equations at a hover, metrics of hand-made trajectories, and vmap against a loop."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero.models import rlschool as rls
from jaxaero.rl import evaluate_authors as ea
from jaxaero.rl import networks as nets
from jaxaero.rl import tasks
from jaxaero.rl.envs import AuthorsEnvConfig, AuthorsHoverEnv, action_to_input

F64 = jnp.float64


def _net(seed, obs_size=16):
    return nets.init_actor_critic(jax.random.PRNGKey(seed), obs_size, 4, 64, dtype=F64, kind="torch")


def _hover_action(P):
    """The action whose voltage is the hover voltage of :func:`rls.hover_voltage` (the inverse of the env's map)."""
    return 2.0 * (rls.hover_voltage(P) - P.u_min) / (P.u_max - P.u_min) - 1.0


def _by_hand(env, policy, x0, n):
    """The env's own step, one action at a time, stopped at the first termination."""
    st = env.reset_to(x0)
    step = jax.jit(env.step)
    poses, dones = [ea._pose(env.config, st.pipeline_state)], [False]
    for _ in range(n):
        if dones[-1]:  # the evaluation freezes a terminated flight
            poses.append(poses[-1])
            dones.append(True)
            continue
        st = step(st, policy(st.obs))
        poses.append(ea._pose(env.config, st.pipeline_state))
        dones.append(bool(st.done))
    return np.stack(poses), np.asarray(dones)


@pytest.mark.parametrize("plant", ["rlschool", "thesis"])
def test_rollout_is_the_env_stepped_by_hand_with_the_same_policy(plant):
    cfg = AuthorsEnvConfig(plant=plant)
    env = AuthorsHoverEnv(cfg)
    params = _net(0, env.observation_size)
    pol = lambda o: nets.actor_mean(params, o)  # noqa: E731
    x0 = jax.tree_util.tree_map(lambda a: a.astype(F64), env.initial_state(F64))
    tr = jax.jit(lambda x: ea.rollout(ea.mean_policy(params), cfg, x, 40))(x0)
    poses, dones = _by_hand(env, pol, x0, 40)
    np.testing.assert_allclose(tr["pose"], poses, rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(tr["done"], dones)
    assert not dones[-1]
    np.testing.assert_allclose(tr["t"], np.arange(41) * cfg.n_substeps * cfg.dt, rtol=1e-12)
    if plant == "thesis":  # the plant applies the commanded input exactly
        u = jax.vmap(lambda a: action_to_input(a, env.params, cfg))(tr["action"])
        np.testing.assert_allclose(tr["wrench"], u, rtol=1e-12)


def test_rollout_terminates_where_the_env_does_and_freezes_the_state():
    # full voltage climbs through a small failure range within the test
    cfg = AuthorsEnvConfig(fail_range=0.3)
    env = AuthorsHoverEnv(cfg)
    up = lambda o: jnp.ones(4, o.dtype)  # noqa: E731
    tr = ea.rollout(up, cfg, rls.at_rest(F64), 60)
    poses, dones = _by_hand(env, up, rls.at_rest(F64), 60)
    np.testing.assert_array_equal(tr["done"], dones)
    k = int(np.argmax(dones))
    assert 5 < k < 60 and np.linalg.norm(poses[k, 0:3]) > 0.3 >= np.linalg.norm(poses[k - 1, 0:3])
    np.testing.assert_allclose(tr["pose"][: k + 1], poses[: k + 1], rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(tr["pose"][k:], np.broadcast_to(tr["pose"][k], tr["pose"][k:].shape))
    assert np.all(np.asarray(tr["wrench"][k:]) == 0.0)
    m = ea.hover_metrics(tr["pose"], tr["wrench"], tr["done"], cfg.n_substeps * cfg.dt, 0.1)
    assert not bool(m["stayed_up"]) and not bool(m["success"])


def test_rotor_wrench_is_the_thrust_that_accelerates_the_plant():
    """From rest and level (no drag, no inflow) one substep's vertical acceleration is (T - m g) / m, and the
    torque is the plant's own tau_prop."""
    P = rls.RLSchoolParams()
    x = dataclasses.replace(rls.at_rest(F64), w_r=jnp.asarray([400.0, 410.0, 390.0, 405.0], F64))
    xn = rls.substep(x, jnp.asarray([6.0, 5.0, 7.0, 5.5], F64), P)
    w = ea.rotor_wrench(x, xn, P)
    np.testing.assert_allclose(P.m * (xn.v[2] - x.v[2]) / P.h, w[0] - P.m * P.g, rtol=1e-10)
    np.testing.assert_allclose(w[1:], xn.tau_prop, rtol=1e-12)
    assert w[0] > 0 and abs(float(w[3])) > 0  # unequal voltages: a yaw reaction


def test_hover_voltage_policy_holds_the_hover_and_the_start_offset():
    cfg = AuthorsEnvConfig()
    P = rls.RLSchoolParams()
    a_h = _hover_action(P)
    hold = lambda o: jnp.full(4, a_h, o.dtype)  # noqa: E731
    starts = ea.hover_starts(0, dtype=F64)
    # rotors at the hover speed: it stays where it starts (the reset, and [1, 1, 0] m from it)
    res = jax.jit(lambda s: ea.hover_test(hold, cfg, s, rotor_speed=None))(starts)
    np.testing.assert_allclose(res["final_pos_err"], [0.0, np.sqrt(2.0)], atol=0.01)
    assert np.all(res["stayed_up"]) and bool(res["success"][0]) and not bool(res["success"][1])
    assert np.all(res["final_speed"] < 0.01) and np.all(res["final_tilt"] < 1e-6)
    # the rotors' thrust over the last 2 s is the weight; a constant voltage has no torque oscillation
    n_ss = int(round(ea.SS_WINDOW / (cfg.n_substeps * cfg.dt)))
    np.testing.assert_allclose(res["wrench"][:, -n_ss:, 0], P.m * P.g, rtol=1e-3)
    assert np.all(res["incr_rms_tau"] < 1e-6)
    assert res["pose"].shape == (2, ea.n_actions(cfg, tasks.HOVER_T) + 1, 12) and res["t"][-1] == pytest.approx(9.999)
    # from stopped rotors (the training reset) it sinks while they spin up (the drag, not the thrust, then
    # stops the descent: the hover voltage only balances the weight), above the ground 5 m below
    res0 = jax.jit(lambda s: ea.hover_test(hold, cfg, s))(starts[:1])
    z = res0["pose"][0, :, 2]
    assert bool(res0["stayed_up"][0]) and -cfg.height < float(z.min()) < -1.0
    assert float(res0["final_speed"][0]) < 0.01 and float(z[-1]) == pytest.approx(float(z.min()), abs=0.01)


def test_hover_metrics_of_a_hand_made_flight():
    # 4 periods of 0.5 s; the last 1 s is the last 2 samples
    pose = np.zeros((5, 12))
    pose[:, 0:3] = [[1, 1, 0], [0.6, 0, 0], [0.3, 0, 0], [0, 0.4, 0], [0.1, 0, 0]]
    pose[-1, 3:6] = [0.02, -0.05, 0.3]
    pose[-1, 6:9] = [0.03, 0.04, 0.0]
    tau = np.array([[0, 0, 0], [0.1, 0, 0], [0.1, 0.2, 0], [0, 0.2, 0]])
    wrench = np.concatenate([np.full((4, 1), 5.0), tau], axis=1)
    done = np.zeros(5, bool)
    m = ea.hover_metrics(jnp.asarray(pose), jnp.asarray(wrench), jnp.asarray(done), 0.5, 1.0)
    assert float(m["final_pos_err"]) == pytest.approx(0.1)
    assert float(m["max_err_last"]) == pytest.approx(0.4)
    assert float(m["final_speed"]) == pytest.approx(0.05)
    assert float(m["final_tilt"]) == pytest.approx(0.05)
    assert bool(m["stayed_up"]) and bool(m["success"])  # 0.1 m, 0.05 m/s, 2.9 deg
    assert float(m["incr_rms_tau"]) == pytest.approx(np.sqrt((0.01 + 0.04 + 0.01) / 3))
    assert float(m["incr_rms_u"]) == 0.0
    assert float(m["ss_p2p_tau"]) == pytest.approx(0.05)  # last 2 periods: channel 1 goes 0.1 -> 0
    assert float(m["ss_pos_err"]) == pytest.approx(0.25)
    # a terminated flight is neither up nor a success, wherever it ended
    m2 = ea.hover_metrics(jnp.asarray(pose), jnp.asarray(wrench), jnp.asarray(done).at[-1].set(True), 0.5, 1.0)
    assert not bool(m2["stayed_up"]) and not bool(m2["success"])
    assert set(m) == set(ea.METRICS)
    with pytest.raises(ValueError, match="control_dt"):
        ea.hover_metrics(jnp.asarray(pose), jnp.asarray(wrench), jnp.asarray(done), 0.0)


def test_hover_test_vmapped_over_policies_equals_a_loop():
    cfg = AuthorsEnvConfig()
    ps = [_net(s) for s in (1, 2, 3)]
    stacked = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *ps)
    starts = ea.hover_starts(2, dtype=F64)

    def flight(p):
        return ea.hover_test(ea.mean_policy(p), cfg, starts, t_final=0.5, trajectories=False)

    vm = jax.jit(jax.vmap(flight))(stacked)
    one = jax.jit(flight)
    for i, p in enumerate(ps):
        r = one(p)
        for k in ea.METRICS:
            np.testing.assert_allclose(vm[k][i], r[k], rtol=1e-9, atol=1e-12, err_msg=k)
    assert vm["final_pos_err"].shape == (3, 4) and "pose" not in vm


def test_hover_starts_and_initial_state():
    s = ea.hover_starts(5, dtype=F64)
    np.testing.assert_array_equal(s[0], np.zeros(12))
    np.testing.assert_array_equal(s[1], np.r_[1.0, 1.0, np.zeros(10)])
    np.testing.assert_array_equal(s[2:], tasks.hover_initial_states(5, dtype=F64))
    cfg = AuthorsEnvConfig()
    x = ea.initial_state(cfg, s[3])
    np.testing.assert_allclose(ea._pose(cfg, x), s[3], rtol=1e-10, atol=1e-14)  # the angles read back
    np.testing.assert_array_equal(x.w_r, np.zeros(4))
    with pytest.raises(ValueError, match="n = -1"):
        ea.hover_starts(-1)
    with pytest.raises(ValueError, match="s12 has shape"):
        ea.initial_state(cfg, np.zeros(13))
    with pytest.raises(ValueError, match="starts has shape"):
        ea.hover_test(lambda o: o[:4], cfg, np.zeros((2, 11)))
    with pytest.raises(ValueError, match="t_final"):
        ea.n_actions(cfg, 0.0)
    with pytest.raises(ValueError, match="policy"):
        ea.as_policy(3)


def test_tracking_a_constant_reference_is_the_hover_task_shifted():
    """The observation relative to the reference: at a constant reference point c the flight is the hover
    flight from the origin, shifted by c (the plant is translation invariant)."""
    cfg = AuthorsEnvConfig()
    params = _net(4)
    c = jnp.asarray([1.0, -2.0, 3.0], F64)
    ref = lambda t: c + 0.0 * t  # noqa: E731 -- z up already: plant_reference negates the third coordinate
    tr = ea.figure8_tracking(
        ea.mean_policy(params),
        cfg,
        t_final=0.4,
        ref=lambda t: ref(t) * jnp.asarray([1.0, 1.0, -1.0]),
        vel_err_clip=None,
        dtype=F64,
    )
    hov = ea.rollout(ea.mean_policy(params), cfg, ea.initial_state(cfg, jnp.zeros(12, F64), rotor_speed=None), 44)
    np.testing.assert_allclose(tr["p"] - c, hov["pose"][:, 0:3], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tr["p_ref"], np.broadcast_to(c, tr["p_ref"].shape), rtol=1e-12)
    err = np.linalg.norm(np.asarray(tr["p"][:-1] - tr["p_ref"][:-1]), axis=-1)
    np.testing.assert_allclose(tr["err"], err, rtol=1e-12)
    assert float(tr["rmse"]) == pytest.approx(np.sqrt(np.mean(err**2)), rel=1e-12)


def test_figure8_reference_in_the_plant_frame_and_the_pd_baseline():
    t = jnp.asarray(0.7, F64)
    np.testing.assert_allclose(
        ea.plant_reference(AuthorsEnvConfig())(t), tasks.figure8(t) * np.array([1, 1, -1]), rtol=1e-15
    )
    assert ea.plant_reference(AuthorsEnvConfig(plant="thesis")) is tasks.figure8
    pd = ea.pd_figure8(t_final=1.0)
    err = np.linalg.norm(np.asarray(pd["p"] - pd["p_ref"]), axis=-1)
    np.testing.assert_allclose(pd["err"], err, rtol=1e-6, atol=1e-7)  # float32, as the (6.23) evaluation
    assert float(pd["rmse"]) == pytest.approx(np.sqrt(np.mean(np.asarray(pd["err"], float) ** 2)), rel=1e-6)
    assert not bool(pd["diverged"])
