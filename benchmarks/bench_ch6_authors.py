"""The ``authors`` preset (Chapter 6 as its authors trained it): environment steps per second and time per epoch.

* ``ch6_authors_agent_steps_per_s``: 10 ms actions per second during training (rollout and update of
  one run, one environment, 4000 actions per epoch, after compilation); the authors' code ran about 90.
* ``ch6_authors_physics_steps_per_s``: the same in 1 ms physics steps (9 per action).
* ``ch6_authors_epoch_s``: seconds per epoch (4000 actions and the update: up to 80 policy steps until
  the KL stop, 80 value steps, full batch); ``..._rollout_s`` and ``..._update_s`` are its two halves.
* ``ch6_authors_speedup_vs_authors``: agent steps per second over the authors' ~90.
* ``ch6_authors_policy_steps``: the policy steps the timed epochs took (the KL stop sets the update's cost).

``JAXAERO_BENCH_QUICK=1``: one epoch instead of three.
"""

from __future__ import annotations

import os
import sys
import time

import jax

if __name__ == "__main__" and __package__ is None:  # `python benchmarks/bench_ch6_authors.py`
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks._util import QUICK, block
from jaxaero.rl import ppo

AUTHORS_STEPS_PER_S = 90.0


def bench_ch6_authors_throughput():
    n = 1 if QUICK else 3
    cfg = ppo.preset("authors", "rb", num_iterations=n)
    train = ppo.make_train(cfg)
    rs = jax.jit(train.init)(jax.random.PRNGKey(0))
    run = jax.jit(train.run, static_argnums=1)
    rs, _ = run(rs, n)  # compile and warm up
    block(rs)
    t0 = time.perf_counter()
    rs, m = run(rs, n)
    block(rs)
    dt = time.perf_counter() - t0
    rollout = jax.jit(train.rollout)
    learn = jax.jit(train.learn)
    out = rollout(rs)
    block(learn(*out))
    t1 = time.perf_counter()
    out = rollout(rs)
    block(out)
    t2 = time.perf_counter()
    block(learn(*out))
    t3 = time.perf_counter()
    agent = n * cfg.num_envs * cfg.num_steps / dt
    return [
        ("ch6_authors_agent_steps_per_s", agent, "steps/s"),
        ("ch6_authors_physics_steps_per_s", n * cfg.steps_per_iteration / dt, "steps/s"),
        ("ch6_authors_epoch_s", dt / n, "s"),
        ("ch6_authors_rollout_s", t2 - t1, "s"),
        ("ch6_authors_update_s", t3 - t2, "s"),
        ("ch6_authors_policy_steps", float(m["actor_steps"].mean()), "steps"),
        ("ch6_authors_speedup_vs_authors", agent / AUTHORS_STEPS_PER_S, "x"),
    ]


if __name__ == "__main__":
    for name, value, unit in bench_ch6_authors_throughput():
        print(f"{name} {value:.6g} {unit}")

#: the anchors of BENCHMARKS.md's goal column
GOALS = {
    "ch6_authors_agent_steps_per_s": "authors' training: ~90 steps/s",
    "ch6_authors_speedup_vs_authors": "> 1",
}
