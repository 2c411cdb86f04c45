"""A PPO hyperparameter grid as one compiled program.

``combos`` of ``(lambda, eps, alpha, beta)`` times ``seeds`` seeds (the thesis's Section 6.3.3 grid, 27 x 6,
is :func:`jaxaero.thesis.ch6.grid`): all runs are one ``jax.jit(jax.vmap(train))`` over stacked
:class:`~jaxaero.rl.ppo.HParams` and PRNG keys, followed by one vmapped hover test of the final policies.

Classification (the thesis: "training was defined to fail if there is convergence to a local maximum
which is unable to stabilize the quadrotor"): a *run* succeeds when its final deterministic policy
passes the hover test of :mod:`jaxaero.rl.tasks` on at least ``run_threshold`` (default 0.9) of
the initial states, i.e. it stabilises the vehicle near the origin from around [1, 1, 0]; a
*combination* succeeds when at least ``min_seeds`` (default 4) of its 6 seeds succeed.

Scale-out: the runs are independent, so :func:`run_grid` cuts them into blocks of ``block`` runs (one
``jit(vmap(train))`` program for every block, the last padded) and hands block ``b`` to process
``b mod P`` of a ``jax.distributed`` program (:mod:`jaxaero.studies.distributed`) and, within a process,
to its local devices in turn (``devices``); the blocks run with no communication and their results are
exchanged once at the end. A run's results depend on the block size (the vmapped batch fixes the
compiled program), never on how many devices or processes share the blocks: with the same ``block``,
every run is bit-identical to the single-device program.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
from jax.typing import DTypeLike

from jaxaero.rl import networks as nets
from jaxaero.rl import ppo
from jaxaero.rl.envs import thesis_env
from jaxaero.rl.evaluate import SS_WINDOW  # noqa: F401  (documented metric window)
from jaxaero.rl import tasks

__all__ = ["grid_hparams", "run_grid"]


def grid_hparams(
    config: ppo.PPOConfig, combos: Sequence[Sequence[float]], dtype: DTypeLike = jnp.float32
) -> ppo.HParams:
    """Stack ``combos [(lambda, eps, alpha, beta), ...]`` into an :class:`HParams` of arrays ``(C,)``."""
    c = len(combos)
    col = lambda i: jnp.asarray([x[i] for x in combos], dtype)  # noqa: E731
    full = lambda v: jnp.full((c,), v, dtype)  # noqa: E731
    return ppo.HParams(
        gamma=full(config.gamma),
        gae_lambda=col(0),
        clip_eps=col(1),
        lr_actor=col(2),
        lr_critic=col(3),
        ent_coef=full(config.ent_coef),
    )


def _hover_success_rate(params: nets.Params, config: ppo.PPOConfig, s0s: jax.Array) -> jax.Array:
    """Hover-test success rate of one policy (pure, vmappable over params)."""
    from jaxaero.rl.evaluate import hover_success_fast, make_policy  # noqa: PLC0415

    env = thesis_env(config.env, "the hover test's config")
    ok, _, _ = hover_success_fast(make_policy(params, env), env, s0s)
    return jnp.mean(ok.astype(jnp.float32))


def run_grid(
    config: ppo.PPOConfig,
    combos: Sequence[Sequence[float]],
    seeds: int = 6,
    *,
    hover_n: int = tasks.HOVER_N,
    run_threshold: float = 0.9,
    min_seeds: int = 4,
    seed0: int = 0,
    block: int | None = None,
    devices: Any | None = None,
) -> dict[str, Any]:
    """Train every ``combo x seed`` and classify them.

    Args:
      config, combos, seeds: the PPO configuration, the ``(lambda, eps, alpha, beta)`` combinations and
        the number of seeds per combination (run ``(c, s)`` trains with ``PRNGKey(seed0 + s)``).
      hover_n, run_threshold, min_seeds: the classification (module docstring).
      block: runs per compiled program (default: all runs divided evenly over the workers, i.e. the
        devices of all processes); pass the same value to compare results across device or process
        counts.
      devices: the local devices to spread blocks over: None (the default device), ``"all"``
        (``jax.local_devices()``), an int (the first that many) or a list.

    Returns a dict with ``combos`` (C tuples), ``v_avg (C, seeds, iterations)``,
    ``hover_rate (C, seeds)``, ``run_success (C, seeds)``, ``combo_success (C,)`` (numpy arrays), and
    ``block``; the same on every process.
    """
    import numpy as np  # noqa: PLC0415

    from jaxaero.studies import distributed as dist  # noqa: PLC0415

    combos = list(combos)
    C = len(combos)
    if C < 1:
        raise ValueError("combos is invalid: at least one combination is needed")
    if isinstance(seeds, bool) or not isinstance(seeds, (int, np.integer)) or seeds < 1:
        raise ValueError(f"seeds = {seeds!r} is invalid: must be an int >= 1")
    local_devs = jax.local_devices()
    if devices is None:
        devs = [local_devs[0]]
    elif isinstance(devices, str) and devices == "all":
        devs = local_devs
    elif isinstance(devices, (int, np.integer)) and not isinstance(devices, bool):
        if not 1 <= devices <= len(local_devs):
            raise ValueError(f"devices = {devices} is invalid: must be in [1, {len(local_devs)}]")
        devs = local_devs[:devices]
    else:
        devs = list(devices)
    R = C * seeds
    workers = len(devs) * jax.process_count()
    block = -(-R // workers) if block is None else block
    if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1:
        raise ValueError(f"block = {block!r} is invalid: must be an int >= 1")
    block = int(min(block, R))
    n_blocks = -(-R // block)

    hp = grid_hparams(config, combos)
    hp_b = jax.tree_util.tree_map(lambda x: np.repeat(np.asarray(x), seeds), hp)  # run r = c * seeds + s
    seeds_b = np.tile(np.arange(seeds) + seed0, C)
    train = ppo.make_train(config)
    s0s = tasks.hover_initial_states(hover_n)

    def one(seed: jax.Array, h: ppo.HParams) -> tuple[jax.Array, jax.Array]:
        out = train(jax.random.PRNGKey(seed), h)
        rate = _hover_success_rate(out["runner_state"].params, config, s0s)
        return out["metrics"]["v_avg"], rate

    program = jax.jit(jax.vmap(one))
    pending = {}
    for j, b in enumerate(dist.owned_items(n_blocks)):
        # the last block is padded with copies of the last run: every block is the same program
        r = np.minimum(np.arange(b * block, (b + 1) * block), R - 1)
        dev = devs[j % len(devs)]
        args = jax.device_put((seeds_b[r], jax.tree_util.tree_map(lambda x: x[r], hp_b)), dev)
        pending[b] = program(*args)  # dispatched asynchronously: the devices' blocks overlap
    local = {b: tuple(np.asarray(a) for a in jax.device_get(v)) for b, v in pending.items()}
    if jax.process_count() > 1:
        template = jax.eval_shape(
            program,
            jax.ShapeDtypeStruct((block,), seeds_b.dtype),
            jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct((block,), x.dtype), hp_b),
        )
        parts = dist.gather_items(n_blocks, local, template)
    else:
        parts = [local[b] for b in range(n_blocks)]
    v_avg = np.concatenate([p[0] for p in parts])[:R].reshape(C, seeds, -1)
    rate = np.concatenate([p[1] for p in parts])[:R].reshape(C, seeds)
    run_ok = rate >= run_threshold
    return {
        "combos": combos,
        "v_avg": v_avg,
        "hover_rate": rate,
        "run_success": run_ok,
        "combo_success": run_ok.sum(axis=1) >= min(min_seeds, seeds),
        "block": block,
    }
