"""A PPO hyperparameter grid as one compiled program.

``combos`` of ``(lambda, eps, alpha, beta)`` times ``seeds`` seeds (the thesis's Section 6.3.3 grid, 27 x 6,
is :func:`jaxaero.thesis.ch6.grid`): all runs are one ``jax.jit(jax.vmap(train))`` over stacked
:class:`~jaxaero.rl.ppo.HParams` and PRNG keys, followed by one vmapped hover test of the final policies.

Classification (the thesis: "training was defined to fail if there is convergence to a local maximum
which is unable to stabilize the quadrotor"): a *run* succeeds when its final deterministic policy
passes the hover test of :mod:`jaxaero.rl.tasks` on at least ``run_threshold`` (default 0.9) of
the initial states, i.e. it stabilises the vehicle near the origin from around [1, 1, 0]; a
*combination* succeeds when at least ``min_seeds`` (default 4) of its 6 seeds succeed.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxaero.rl import ppo
from jaxaero.rl.evaluate import SS_WINDOW  # noqa: F401  (documented metric window)
from jaxaero.rl import tasks

__all__ = ["grid_hparams", "run_grid"]


def grid_hparams(config: ppo.PPOConfig, combos, dtype=jnp.float32) -> ppo.HParams:
    """Stack ``combos [(lambda, eps, alpha, beta), ...]`` into an :class:`HParams` of arrays ``(C,)``."""
    c = len(combos)
    col = lambda i: jnp.asarray([x[i] for x in combos], dtype)  # noqa: E731
    full = lambda v: jnp.full((c,), v, dtype)  # noqa: E731
    return ppo.HParams(gamma=full(config.gamma), gae_lambda=col(0), clip_eps=col(1), lr_actor=col(2),
                       lr_critic=col(3), ent_coef=full(config.ent_coef))


def _hover_success_rate(params, config: ppo.PPOConfig, s0s):
    """Hover-test success rate of one policy (pure, vmappable over params)."""
    from jaxaero.rl.evaluate import hover_success_fast, make_policy  # noqa: PLC0415

    ok, _, _ = hover_success_fast(make_policy(params, config.env), config.env, s0s)
    return jnp.mean(ok.astype(jnp.float32))


def run_grid(config: ppo.PPOConfig, combos, seeds=6, *, hover_n: int = tasks.HOVER_N,
             run_threshold: float = 0.9, min_seeds: int = 4, seed0: int = 0):
    """Train every ``combo x seed`` in one program and classify them.

    Returns a dict with ``combos`` (C tuples), ``v_avg (C, seeds, iterations)``,
    ``hover_rate (C, seeds)``, ``run_success (C, seeds)``, ``combo_success (C,)`` (numpy arrays).
    """
    import numpy as np  # noqa: PLC0415

    combos = list(combos)
    C = len(combos)
    hp = grid_hparams(config, combos)
    hp_b = jax.tree_util.tree_map(lambda x: jnp.repeat(x, seeds), hp)
    keys = jax.vmap(jax.random.PRNGKey)(jnp.tile(jnp.arange(seeds) + seed0, C))
    train = ppo.make_train(config)
    s0s = tasks.hover_initial_states(hover_n)

    def one(key, h):
        out = train(key, h)
        rate = _hover_success_rate(out["runner_state"].params, config, s0s)
        return out["metrics"]["v_avg"], rate

    v_avg, rate = jax.jit(jax.vmap(one))(keys, hp_b)
    v_avg = np.asarray(v_avg).reshape(C, seeds, -1)
    rate = np.asarray(rate).reshape(C, seeds)
    run_ok = rate >= run_threshold
    return {"combos": combos, "v_avg": v_avg, "hover_rate": rate, "run_success": run_ok,
            "combo_success": run_ok.sum(axis=1) >= min(min_seeds, seeds)}
