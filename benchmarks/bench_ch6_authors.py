"""The ``authors`` preset (Chapter 6 as its authors trained it): environment steps per second and time per epoch.

* ``ch6_authors_agent_steps_per_s``: 10 ms actions per second during training (rollout and update of
  one run, one environment, 4000 actions per epoch, after compilation); the authors' code ran about 90.
* ``ch6_authors_physics_steps_per_s``: the same in 1 ms physics steps (9 per action).
* ``ch6_authors_epoch_s``: seconds per epoch (4000 actions and the update: up to 80 policy steps until
  the KL stop, 80 value steps, full batch); ``..._rollout_s`` and ``..._update_s`` are its two halves.
* ``ch6_authors_speedup_vs_authors``: agent steps per second over the authors' ~90.
* ``ch6_authors_policy_steps``: the policy steps the timed epochs took (the KL stop sets the update's cost).

``--quick``: one epoch instead of three.

The goal column compares each rate with the authors' ~90 agent steps per second (:data:`GOALS`).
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


def _authors_goals() -> dict[str, str]:
    """The authors' rates in each row's unit, from their ~90 actions per second and the preset's epoch."""
    cfg = ppo.preset("authors", "rb")
    actions = cfg.num_envs * cfg.num_steps  # per epoch
    per_action = cfg.env.action_repeat  # physics steps per action
    a = AUTHORS_STEPS_PER_S
    return {
        "ch6_authors_agent_steps_per_s": f"authors' training: ~{a:.0f} steps/s",
        "ch6_authors_physics_steps_per_s": (
            f"authors' training: ~{a * per_action:.0f} steps/s (~{a:.0f} steps/s x {per_action} per action)"
        ),
        "ch6_authors_epoch_s": f"authors' training: ~{actions / a:.0f} s ({actions} actions at ~{a:.0f} steps/s)",
        "ch6_authors_speedup_vs_authors": f"> 1: faster than the authors' ~{a:.0f} steps/s",
    }


#: the anchors of BENCHMARKS.md's goal column
GOALS = _authors_goals()

if __name__ == "__main__":
    for name, value, unit in bench_ch6_authors_throughput():
        print(f"{name} {value:.6g} {unit}")
