"""Iterations (and gradient / agent steps) to the hover test of PPO candidate configurations.

The CPU harness behind the ``gpu`` preset (docs/results/rl.md, section 6.1): for each candidate (overrides
of the ``fast`` preset), the seeds train as one vmapped program in chunks of ``EVERY`` iterations and
after each chunk every seed's deterministic policy takes the hover test (fast form, 100 states, 10 s,
the issue's criteria, >= 0.95); a seed's count is the first checked iteration that passes.
On a GPU the cost of an iteration is its sequential steps (rollout steps x physics loop, gradient
steps), so the candidates are compared by iterations and sequential gradient steps, not CPU time.

    SEEDS="0 1 2" MAXIT=500 EVERY=10 nice -n 10 python -u benchmarks/tune_gpu_preset.py Q_128x8_joint8 \\
        [--out FILE.jsonl]

Vmapped and single runs round differently and the runs are chaotic, so the count of one seed differs
between this harness and ``jaxaero train`` (the distribution over seeds does not).
"""

from __future__ import annotations

import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

if __name__ == "__main__" and __package__ is None:
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from jaxaero.rl import evaluate as ev  # noqa: E402
from jaxaero.rl import ppo  # noqa: E402
from jaxaero.thesis import ch6  # noqa: E402

LR_HI = dict(lr_actor=1e-3, lr_critic=5e-3)
JOINT8 = dict(joint_epochs=True, actor_epochs=8, critic_epochs=8)
CANDIDATES = {
    "fast": {},
    "B_1024x8": dict(num_envs=1024, num_steps=8),
    "C_1024x8_lr1e-3": dict(num_envs=1024, num_steps=8, **LR_HI),
    "D_1024x8_joint4_mb2_lr1e-3": dict(num_envs=1024, num_steps=8, joint_epochs=True, actor_epochs=4,
                                       critic_epochs=4, num_minibatches=2, **LR_HI),
    "H_256x16_a8c16": dict(num_envs=256, actor_epochs=8, critic_epochs=16),
    "I_1024x16_a8c16_mb8_lr1e-3": dict(num_envs=1024, actor_epochs=8, critic_epochs=16, num_minibatches=8, **LR_HI),
    "J_1024x16_joint8_lr1e-3": dict(num_envs=1024, **JOINT8, **LR_HI),
    "P_128x8": dict(num_envs=128, num_steps=8),
    "Q_128x8_joint8": dict(num_envs=128, num_steps=8, **JOINT8),  # the gpu preset
    "R_256x4": dict(num_envs=256, num_steps=4),
    "S_128x8_joint8_mb2": dict(num_envs=128, num_steps=8, num_minibatches=2, **JOINT8),
    "T_256x8_joint8": dict(num_envs=256, num_steps=8, **JOINT8),
}
# session 13: variations of Q (the gpu preset) for fewer iterations to the hover test, run on a GPU (where a
# vmapped 6-seed candidate costs about what one seed does)
_Q = CANDIDATES["Q_128x8_joint8"]
CANDIDATES.update({
    "Q_lr7e-4": dict(_Q, lr_actor=7e-4, lr_critic=4e-3),
    "Q_lr1e-3": dict(_Q, **LR_HI),
    "Q_clip0.3": dict(_Q, clip_eps=0.3),
    "Q_sigma-2": dict(_Q, log_std_init=-2.0),
    "Q_gamma0.97": dict(_Q, gamma=0.97),
    "Q_epochs12": dict(_Q, actor_epochs=12, critic_epochs=12),
    "Q_mb2_lr1e-3": dict(_Q, num_minibatches=2, **LR_HI),
    "Q_256x8_lr1e-3": dict(_Q, num_envs=256, **LR_HI),
    "Q_256x8_mb8": dict(_Q, num_envs=256, num_minibatches=8),
})
# session 15 (no GPU came): variations not tried in session 13, each with a reason to hope for fewer iterations
# (a looser gradient clip or clip range, a shorter GAE horizon, a larger reward scale, a step size between 5e-4 and
# 7e-4) or for a cheaper iteration at the same count (6 joint epochs: 24 instead of 32 sequential gradient steps)
CANDIDATES.update({
    "Q_gn1.0": dict(_Q, max_grad_norm=1.0),
    "Q_lambda0.9": dict(_Q, gae_lambda=0.9),
    "Q_epochs6": dict(_Q, actor_epochs=6, critic_epochs=6),
    "Q_clip0.25": dict(_Q, clip_eps=0.25),
    "Q_rs0.2": dict(_Q, reward_scale=0.2),
    "Q_lr6e-4": dict(_Q, lr_actor=6e-4, lr_critic=3.5e-3),
})
# session 16: the same algorithm with each network's clip and Adam on one flat vector (fewer fusions to compile and
# launch; rounded differently): does the iteration count stay that of Q?
CANDIDATES["Q_flat"] = dict(_Q, flat_optimizer=True)


def run(name, over, seeds=(0, 1, 2), every=10, max_it=500):
    cfg = ppo.preset("fast", "rc", **{"num_iterations": max_it, **over})
    train = ppo.make_train(cfg)
    keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(seeds))
    rs = jax.jit(jax.vmap(train.init))(keys)
    run_chunk = jax.jit(jax.vmap(lambda r: train.run(r, every)))
    s0s = ch6.hover_initial_states()
    rate_fn = jax.jit(jax.vmap(lambda p: jnp.mean(
        ev.hover_success_fast(ev.make_policy(p, cfg.env), cfg.env, s0s)[0].astype(jnp.float32))))
    first, best = [None] * len(seeds), np.zeros(len(seeds))
    t_train = t_check = 0.0
    it = 0
    while it < max_it and any(f is None for f in first):
        t0 = time.perf_counter()
        rs, _ = run_chunk(rs)
        jax.block_until_ready(rs)
        t1 = time.perf_counter()
        rates = np.asarray(rate_fn(rs.params))
        t2 = time.perf_counter()
        if it > 0:  # the first chunk and check include compilation
            t_train, t_check = t_train + t1 - t0, t_check + t2 - t1
        it += every
        best = np.maximum(best, rates)
        first = [f if f is not None or r < 0.95 else it for f, r in zip(first, rates)]
    n_timed = it // every - 1
    gs = (cfg.actor_epochs + (0 if cfg.joint_epochs else cfg.critic_epochs)) * cfg.num_minibatches
    return {"name": name, "over": over, "seeds": list(seeds), "max_iterations": max_it, "every": every,
            "iters_to_hover": first, "grad_steps_per_it": gs,
            "grad_steps_to_hover": [None if f is None else f * gs for f in first],
            "agent_steps_to_hover": [None if f is None else f * cfg.num_envs * cfg.num_steps for f in first],
            "best_rates": best.tolist(),
            "cpu_wall_per_it_per_seed_s": t_train / max(1, n_timed * every) / len(seeds),
            "check_s": t_check / max(1, n_timed), "load_1min": os.getloadavg()[0]}


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("names", nargs="*", default=["fast", "Q_128x8_joint8"])
    ap.add_argument("--out", default=None, help="append one JSON line per candidate")
    args = ap.parse_args(argv)
    seeds = tuple(int(s) for s in os.environ.get("SEEDS", "0 1 2").split())
    from benchmarks.run import device_header

    print(device_header(), flush=True)
    for n in args.names:
        t0 = time.perf_counter()
        res = run(n, CANDIDATES[n], seeds, int(os.environ.get("EVERY", "10")), int(os.environ.get("MAXIT", "500")))
        res["wall_s"] = time.perf_counter() - t0
        print(json.dumps(res), flush=True)
        if args.out:
            with open(args.out, "a") as f:
                f.write(json.dumps(res) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
