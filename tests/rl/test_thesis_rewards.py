"""The thesis_rewards study: r_a, r_b, r_c as traced reward weights in ONE vmapped program equal the
static rewards, and the chunked, checkpointed training resumes bit for bit."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero.rl import envs, ppo


def test_reward_weights_give_the_static_rewards_bit_for_bit():
    cfg = envs.EnvConfig(action_repeat=3)
    states = jax.random.normal(jax.random.PRNGKey(0), (32, 12)) * jnp.asarray([1.0] * 3 + [0.2] * 9)
    acts = jax.random.uniform(jax.random.PRNGKey(1), (32, 4), minval=-1.0, maxval=1.0)
    for name, w in envs.REWARD_WEIGHTS.items():
        static = envs.QuadrotorEnv(cfg, reward=name)
        step_s = jax.jit(jax.vmap(lambda s, a: static.step(static.reset_to(s), a).reward))
        step_w = jax.jit(
            jax.vmap(
                lambda s, a, ww: (
                    envs.QuadrotorEnv(cfg, reward_weights=(ww[0], ww[1]))
                    .step(envs.QuadrotorEnv(cfg).reset_to(s), a)
                    .reward
                ),
                in_axes=(0, 0, None),
            )
        )
        a, b = step_s(states, acts), step_w(states, acts, jnp.asarray(w))
        assert np.array_equal(a, b), name
    r = envs.reward("ra", states[0], acts[0, 1:] * 0.05, (jnp.float32(1.0), jnp.float32(1.0)))
    assert float(r) == float(envs.reward("rc", states[0], acts[0, 1:] * 0.05))


def test_vmapped_reward_training_matches_separate_runs_and_resumes(tmp_path):
    from jaxaero.thesis import ch6_study as st

    cfg = ppo.preset("tiny", "rc", num_iterations=2)
    rewards, seeds = ("ra", "rc"), (1,)
    # stopped after the first chunk by the wall limit, then resumed by the same call
    runs, _, _, info = st.train_rewards_vmapped(cfg, rewards, seeds, tmp_path / "a", chunk=1, wall_limit=0.0)
    assert not info["complete"] and info["iterations_done"] == 1
    runs, params, v_avg, info = st.train_rewards_vmapped(cfg, rewards, seeds, tmp_path / "a", chunk=1)
    assert info["complete"] and runs == [("ra", 1), ("rc", 1)] and v_avg.shape == (2, 2)
    _, params_b, v_b, _ = st.train_rewards_vmapped(cfg, rewards, seeds, tmp_path / "b", chunk=1)
    for x, y in zip(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(params_b)):
        assert np.array_equal(x, y)
    np.testing.assert_array_equal(v_avg, v_b)
    # each row equals the separately compiled run with the static reward (vmap rounds differently)
    for i, rew in enumerate(rewards):
        single = jax.jit(ppo.make_train(ppo.preset("tiny", rew, num_iterations=2)))(jax.random.PRNGKey(1))
        for x, y in zip(jax.tree_util.tree_leaves(single["runner_state"].params), jax.tree_util.tree_leaves(params)):
            np.testing.assert_allclose(x, y[i], rtol=2e-5, atol=1e-6)
        np.testing.assert_allclose(single["metrics"]["v_avg"], v_avg[i], rtol=2e-5, atol=1e-5)
    # the rewards differ, so the runs do
    assert not np.allclose(params["actor"][0]["W"][0], params["actor"][0]["W"][1])


def test_authors_reward_weights_give_the_static_rewards_bit_for_bit():
    # the Fig. 6.5 runner vmaps the three rewards of the authors' protocol as traced (w_p, w_tau)
    acts = jax.random.uniform(jax.random.PRNGKey(2), (8, 4), minval=-1.0, maxval=1.0)
    for plant in envs.PLANTS:
        for name, w in envs.REWARD_WEIGHTS.items():
            static = envs.AuthorsHoverEnv(plant=plant, reward=name)

            def roll(env):
                st = env.reset(None)
                out = []
                for a in acts:
                    st = env.step(st, a)
                    out.append(st.reward)
                return jnp.stack(out)

            a = jax.jit(lambda: roll(static))()
            b = jax.jit(lambda ww: roll(envs.AuthorsHoverEnv(plant=plant, reward_weights=(ww[0], ww[1]))))(
                jnp.asarray(w, jnp.float32)
            )
            assert np.array_equal(a, b), (plant, name)
        assert not np.array_equal(a, jax.jit(lambda: roll(envs.AuthorsHoverEnv(plant=plant, reward="ra")))())
