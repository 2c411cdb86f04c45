"""PPO pieces against independent computations, and vmap over seeds == separate runs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero.rl import networks as nets
from jaxaero.rl import ppo


def _gae_numpy(r, v, v_next, term, done, gamma, lam):
    T, N = r.shape
    adv = np.zeros((T, N))
    for n in range(N):
        acc = 0.0
        for t in reversed(range(T)):
            nv = 0.0 if term[t, n] else v_next[t, n]
            delta = r[t, n] + gamma * nv - v[t, n]
            acc = delta + gamma * lam * (0.0 if done[t, n] else 1.0) * acc
            adv[t, n] = acc
    return adv


def test_gae_matches_numpy_reference_with_terminations_and_truncations():
    rng = np.random.default_rng(0)
    T, N = 37, 5
    r, v, vn = rng.normal(size=(3, T, N))
    term = rng.random((T, N)) < 0.08
    trunc = (rng.random((T, N)) < 0.08) & ~term
    done = term | trunc
    adv, ret = ppo.compute_gae(
        jnp.asarray(r), jnp.asarray(v), jnp.asarray(vn), jnp.asarray(term), jnp.asarray(done), 0.97, 0.9
    )
    ref = _gae_numpy(r, v, vn, term, done, 0.97, 0.9)
    np.testing.assert_allclose(adv, ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ret, ref + v, rtol=1e-12, atol=1e-12)
    # truncation bootstraps, termination does not: they differ whenever v_next != 0
    adv_as_term, _ = ppo.compute_gae(
        jnp.asarray(r), jnp.asarray(v), jnp.asarray(vn), jnp.asarray(done), jnp.asarray(done), 0.97, 0.9
    )
    assert not np.allclose(adv_as_term, adv)


def test_gae_lambda_one_is_discounted_return_minus_value():
    r = jnp.array([[1.0], [2.0], [3.0]])
    v = jnp.array([[0.5], [0.2], [0.1]])
    vn = jnp.array([[0.2], [0.1], [7.0]])
    f = jnp.zeros((3, 1), bool)
    adv, _ = ppo.compute_gae(r, v, vn, f, f, 0.9, 1.0)
    # A_0 = r0 + .9 r1 + .81 r2 + .729 v(s3) - v(s0)
    assert float(adv[0, 0]) == pytest.approx(1 + 0.9 * 2 + 0.81 * 3 + 0.729 * 7 - 0.5, rel=1e-12)


def test_clipped_surrogate_hand_computation():
    ratio = jnp.array([0.5, 0.9, 1.0, 1.1, 1.5, 0.5, 1.5])
    adv = jnp.array([1.0, 1.0, 1.0, 1.0, 1.0, -2.0, -2.0])
    eps = 0.2
    # min(k A, clip(k) A): A>0 -> min(k, clip k) A; A<0 -> max(k, clip k) A
    hand = [min(0.5, 0.8), 0.9, 1.0, 1.1, min(1.5, 1.2), -2 * max(0.5, 0.8), -2 * max(1.5, 1.2)]
    assert float(ppo.clipped_surrogate(ratio, adv, eps)) == pytest.approx(np.mean(hand), rel=1e-12)
    # gradient is zero where the clip is active and the clipped term is the minimum
    g = jax.grad(lambda k: ppo.clipped_surrogate(k, adv, eps))(ratio)
    np.testing.assert_allclose(g, np.array([1, 1, 1, 1, 0, 0, -2]) / 7.0, atol=1e-12)


def test_log_prob_is_the_normalised_gaussian():
    from scipy.stats import multivariate_normal

    mu = jnp.array([0.1, -0.3, 0.2, 0.0])
    log_std = jnp.array([-0.5, -1.0, 0.0, -2.0])
    a = jnp.array([0.3, -0.1, -0.4, 0.05])
    ref = multivariate_normal(mean=np.asarray(mu), cov=np.diag(np.exp(2 * np.asarray(log_std)))).logpdf(a)
    assert float(nets.log_prob(mu, log_std, a)) == pytest.approx(ref, rel=1e-10)


def test_presets_match_table_6_2():
    c = ppo.preset("thesis", "rc")
    assert c.num_envs * c.num_steps == 4000 and c.actor_epochs == 80 and c.critic_epochs == 80
    assert (c.gamma, c.gae_lambda, c.clip_eps, c.lr_actor, c.lr_critic) == (0.99, 0.95, 0.2, 3e-4, 1e-3)
    assert c.hidden == 64 and c.env.episode_length == 1000 and c.env.dt == 1e-3
    with pytest.raises(ValueError, match="num_minibatches"):
        ppo.preset("fast", num_minibatches=7)
    with pytest.raises(ValueError, match="preset"):
        ppo.preset("slow")


def test_vmap_over_seeds_and_hparams_equals_separate_runs():
    cfg = ppo.preset("tiny", "rc", num_iterations=2)
    train = ppo.make_train(cfg)
    keys = jnp.stack([jax.random.PRNGKey(1), jax.random.PRNGKey(2)])
    hp = cfg.hparams()
    hps = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), hp)
    hps = hps._replace(clip_eps=jnp.array([0.1, 0.3], jnp.float32))
    batched = jax.jit(jax.vmap(train))(keys, hps)
    for i in range(2):
        single = jax.jit(train)(keys[i], jax.tree_util.tree_map(lambda x: x[i], hps))
        for a, b in zip(
            jax.tree_util.tree_leaves(single["runner_state"].params),
            jax.tree_util.tree_leaves(batched["runner_state"].params),
        ):
            np.testing.assert_allclose(a, b[i], rtol=2e-5, atol=1e-6)
        np.testing.assert_allclose(
            single["metrics"]["reward_mean"], batched["metrics"]["reward_mean"][i], rtol=2e-5, atol=1e-6
        )
    # the two seeds really differ
    assert not np.allclose(
        batched["runner_state"].params["actor"][0]["W"][0], batched["runner_state"].params["actor"][0]["W"][1]
    )


def test_joint_epochs_update_the_actor_exactly_as_separate_epochs():
    # the actor loss does not depend on the critic, and both modes shuffle the actor's minibatches
    # with the same key: after one iteration the actors agree; the critics see other minibatch orders
    base = ppo.preset("tiny", "rc", num_iterations=1, actor_epochs=2, critic_epochs=2, init="lecun")
    import dataclasses

    outs = [
        jax.jit(ppo.make_train(dataclasses.replace(base, joint_epochs=j)))(jax.random.PRNGKey(5)) for j in (False, True)
    ]
    pa, pb = (o["runner_state"].params for o in outs)
    for a, b in zip(jax.tree_util.tree_leaves(pa["actor"]), jax.tree_util.tree_leaves(pb["actor"])):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(pa["log_std"], pb["log_std"], rtol=1e-5, atol=1e-6)
    assert not np.allclose(pa["critic"][0]["W"], pb["critic"][0]["W"])
    with pytest.raises(ValueError, match="joint_epochs"):
        ppo.preset("tiny", joint_epochs=True, actor_epochs=2, critic_epochs=3)
    with pytest.raises(ValueError, match="init"):
        ppo.preset("tiny", init="xavier")


def test_flat_optimizer_is_the_same_adam_on_one_vector():
    # Adam is elementwise and the clip's global norm is one sum over all leaves: on one flat vector per
    # network (optax.flatten) the parameters after an iteration agree to rounding, with clipping active
    import dataclasses

    base = ppo.preset("tiny", "rc", num_iterations=1, max_grad_norm=0.05)
    outs = [
        jax.jit(ppo.make_train(dataclasses.replace(base, flat_optimizer=f)))(jax.random.PRNGKey(3))
        for f in (False, True)
    ]
    pl, pf = (o["runner_state"].params for o in outs)
    p0 = jax.jit(ppo.make_train(base).init)(jax.random.PRNGKey(3)).params
    for a, b in zip(jax.tree_util.tree_leaves(pl), jax.tree_util.tree_leaves(pf)):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    assert not np.allclose(pl["actor"][0]["W"], p0["actor"][0]["W"])  # the iteration did move them
    # and the clip was active (without it the run differs), so the flat global norm was exercised
    pn = jax.jit(ppo.make_train(dataclasses.replace(base, max_grad_norm=None)))(jax.random.PRNGKey(3))
    assert not np.allclose(pn["runner_state"].params["actor"][0]["W"], pl["actor"][0]["W"], rtol=1e-3, atol=1e-5)
    # the flat state holds Adam's moments as one vector per network, not one array per leaf
    st_l, st_f = (o["runner_state"].opt_actor for o in outs)
    n_actor = sum(x.size for x in jax.tree_util.tree_leaves(ppo._split_params(p0)[0]))
    assert max(x.size for x in jax.tree_util.tree_leaves(st_f)) == n_actor
    assert max(x.size for x in jax.tree_util.tree_leaves(st_l)) < n_actor


def test_lecun_init_has_the_documented_scale():
    p = nets.init_actor_critic(jax.random.PRNGKey(0), 12, 4, 256, kind="lecun")
    w = np.asarray(p["critic"][1]["W"])  # (256, 256), gain 1: variance 1/fan_in
    assert abs(w.var() * 256 - 1.0) < 0.05 and np.abs(w).max() <= np.sqrt(3.0 / 256) + 1e-7


# ---- the authors' protocol (Spinning Up's PPO): configuration, rewards-to-go, the KL stop


def _small_authors(**kw):
    """The authors preset, shrunk for tests: 64-step epochs, 20-action episodes."""
    return ppo.preset("authors", "rb", **{"num_steps": 64, "env_episode_actions": 20, **kw})


def test_authors_preset_is_the_published_protocol():
    c = ppo.preset("authors", "rc")
    assert "authors" in ppo.PRESETS
    e = c.env
    assert (e.plant, e.reward, e.dt, e.control_dt, e.n_substeps, e.actions_per_episode) == (
        "rlschool",
        "rc",
        1e-3,
        1e-2,
        9,
        1000,
    )
    assert (e.height, e.hover_band, e.in_band_reward, e.out_band_floor, e.healthy_reward, e.power_cap) == (
        5.0,
        0.5,
        10.0,
        -20.0,
        1.0,
        1.0,
    )
    assert (e.fail_range, e.fail_velocity, e.fail_omega) == (1000.0, 100.0, 1000.0)
    assert (c.num_envs, c.num_steps, c.num_minibatches, c.actor_epochs, c.critic_epochs) == (1, 4000, 1, 80, 80)
    assert (c.target_kl, c.lr_actor, c.lr_critic, c.gamma, c.gae_lambda, c.clip_eps) == (
        0.01,
        3e-4,
        4e-4,
        0.99,
        0.95,
        0.2,
    )
    assert c.learn_sigma and c.log_std_init == -0.5 and c.hidden == 64 and c.normalize_adv
    assert c.critic_target == "rtg" and c.reset_every_iteration and not c.desync_episodes
    assert c.max_grad_norm is None and c.reward_scale == 1.0 and c.obs_scale is None and c.init == "torch"
    assert c.steps_per_iteration == 4000 * 9  # physics steps per epoch
    assert ppo.preset("authors", env_plant="thesis").env.plant == "thesis"
    with pytest.raises(ValueError, match="target_kl"):
        ppo.preset("authors", target_kl=-1.0)
    with pytest.raises(ValueError, match="reset_every_iteration"):
        ppo.preset("authors", desync_episodes=True)


def test_rewards_to_go_match_a_numpy_loop():
    rng = np.random.default_rng(4)
    T, N, g = 29, 3, 0.97
    r, vn = rng.normal(size=(2, T, N))
    term = rng.random((T, N)) < 0.1
    done = term | (rng.random((T, N)) < 0.1)
    got = ppo.compute_rewards_to_go(jnp.asarray(r), jnp.asarray(vn), jnp.asarray(term), jnp.asarray(done), g)
    ref = np.zeros((T, N))
    for n in range(N):
        acc = 0.0
        for t in reversed(range(T)):
            if done[t, n] or t == T - 1:
                acc = r[t, n] + g * (0.0 if term[t, n] else vn[t, n])
            else:
                acc = r[t, n] + g * acc
            ref[t, n] = acc
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


def test_kl_early_stop_matches_an_eager_loop():
    import optax

    cfg = _small_authors(lr_actor=1e-4)
    train = ppo.make_train(cfg)
    rs = jax.jit(train.init)(jax.random.PRNGKey(0))
    rs1, traj, fs, fc = jax.jit(train.rollout)(rs)
    rs2, m = jax.jit(train.learn)(rs1, traj, fs, fc)
    n_steps = int(m["actor_steps"])
    # the same steps by hand: GAE, advantages normalised over the batch, Adam until the KL before a step > 0.015
    next_v = nets.critic(rs1.params, traj.next_obs)
    adv, _ = ppo.compute_gae(traj.reward, traj.value, next_v, traj.terminated, traj.done, 0.99, 0.95)
    adv = adv.reshape(-1)
    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    obs, act, lp0 = (x.reshape((adv.shape[0],) + x.shape[2:]) for x in (traj.obs, traj.action, traj.log_prob))
    pa = {"actor": rs1.params["actor"], "log_std": rs1.params["log_std"]}
    opt = optax.adam(1e-4)
    st = opt.init(pa)

    def logp(pa):
        p = {**rs1.params, **pa}
        return nets.log_prob(nets.actor_mean(p, obs), p["log_std"], act)

    def loss(pa):
        ratio = jnp.exp(logp(pa) - lp0)
        return -jnp.mean(jnp.minimum(ratio * adv, jnp.clip(ratio, 0.8, 1.2) * adv))

    taken = 0
    for _ in range(80):
        if float(jnp.mean(lp0 - logp(pa))) > 0.015:
            break
        upd, st = opt.update(jax.grad(loss)(pa), st, pa)
        pa = optax.apply_updates(pa, upd)
        taken += 1
    assert 1 < taken < 80, taken  # the stop did fire, after some steps
    assert n_steps == taken
    for a, b in zip(
        jax.tree_util.tree_leaves(pa),
        jax.tree_util.tree_leaves({"actor": rs2.params["actor"], "log_std": rs2.params["log_std"]}),
    ):
        np.testing.assert_allclose(a, b, rtol=2e-4, atol=2e-6)
    assert float(m["kl"]) > 0.015
    # with the stop off, all 80 steps run
    _, m80 = jax.jit(ppo.make_train(_small_authors(lr_actor=1e-4, target_kl=None, num_minibatches=1)).learn)(
        rs1, traj, fs, fc
    )
    assert "actor_steps" not in m80


def test_authors_vmap_over_seeds_equals_separate_runs_with_their_own_stops():
    cfg = _small_authors(num_iterations=2, lr_actor=2e-3)
    train = ppo.make_train(cfg)
    keys = jnp.stack([jax.random.PRNGKey(1), jax.random.PRNGKey(7)])
    batched = jax.jit(jax.vmap(train))(keys)
    for i in range(2):
        single = jax.jit(train)(keys[i])
        for a, b in zip(
            jax.tree_util.tree_leaves(single["runner_state"].params),
            jax.tree_util.tree_leaves(batched["runner_state"].params),
        ):
            np.testing.assert_allclose(a, b[i], rtol=1e-4, atol=1e-6)
        np.testing.assert_array_equal(single["metrics"]["actor_steps"], batched["metrics"]["actor_steps"][i])
    # every epoch starts fresh 20-action episodes: 64 steps hold at most 3 finished ones
    ep = np.asarray(batched["metrics"]["episodes"])
    assert np.all(ep <= 3) and np.all(np.asarray(batched["metrics"]["episode_length"]) <= 20)


def test_init_defaults_and_the_torch_init():
    assert ppo.PPOConfig().init == "lecun" and ppo.preset("thesis").init == "orthogonal"
    assert ppo.preset("fast").init == "lecun" and ppo.preset("authors").init == "torch"
    p = nets.init_actor_critic(jax.random.PRNGKey(0), 16, 4, 256, kind="torch")
    w, b = np.asarray(p["actor"][1]["W"]), np.asarray(p["actor"][1]["b"])  # U(+-1/sqrt(256))
    assert np.abs(w).max() <= 1 / 16 + 1e-7 and abs(w.var() * 256 * 3 - 1.0) < 0.05 and np.abs(b).max() > 0.03
    with pytest.raises(ValueError, match="init"):
        nets.init_mlp(jax.random.PRNGKey(0), [2, 3], 1.0, kind="he")
