"""The PD (6.29) scored on the thesis preset's training objective (docs/results/rl.md, section 6.2b).

Runs the PD from 200 initial states drawn from the training environment's reset distribution
(``QuadrotorEnv.sample_initial_state``, PRNGKey(1)) for 10 s at 1 ms and sums r_c (6.27) along the
way: over the first 1000 steps this is the episode return V_avg that PPO maximises with the thesis
preset (T = 1000 steps of 1 ms); the gamma = 0.99 discounted sum is what its critic estimates.

    python docs/results/rl_thesis_gamma/pd_return.py [RUN_DIR ...]
"""
import json
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero.rl import checkpoint, envs, evaluate as ev, ppo

cfg = ppo.preset("thesis", "rc")
env = envs.QuadrotorEnv(cfg.env)
s0s = jax.vmap(env.sample_initial_state)(jax.random.split(jax.random.PRNGKey(1), 200))
pd, _ = ev.pd_baseline(cfg.env)
h = ev.hover_test(pd, cfg.env, s0s)
x, u = h["x"], h["u"]  # the state at the start of every 1 ms step and the input held over it
r_c = jax.jit(jax.vmap(jax.vmap(lambda s, a: envs.reward("rc", s, a[1:4]))))  # (n, K, 12), (n, K, 4)
r = np.asarray(r_c(x[:, 1:], u[:, :x.shape[1] - 1]))
print(f"PD hover-test success on these states: {np.mean(h['success']):.2f}")
for n in (1000, 2000, 5000, r.shape[1]):
    print(f"PD r_c return over the first {n} steps ({n / 1000:g} s): mean {r[:, :n].sum(1).mean():.0f}")
print(f"PD gamma = 0.99 discounted return from s(0): mean {(r * 0.99 ** np.arange(r.shape[1])).sum(1).mean():.1f}")


# The same sums for the deterministic policies in run.py's output folders, if any are given. The
# 10 s sums are not the hover test: the rollout goes on after leaving the volume.
for d in sys.argv[1:]:
    gammas = json.loads((pathlib.Path(d) / "log.json").read_text())["gammas"]
    tmpl = jax.eval_shape(jax.vmap(ppo.make_train(cfg).init), jnp.stack([jax.random.PRNGKey(0)] * len(gammas)))
    path = pathlib.Path(d) / checkpoint.CKPT
    rs = checkpoint.restore(tmpl, checkpoint.read_arrays(path)[0], path)
    uu, ss, left = jax.jit(jax.vmap(lambda p: ev.hover_rollout(p, cfg.env, s0s)))(rs.params)
    for j, g in enumerate(gammas):
        rr = np.asarray(r_c(ss[j, :, 1:], uu[j]))
        print(f"{d} gamma {g}: deterministic policy, r_c return over the first 1 s {rr[:, :1000].sum(1).mean():.0f}, "
              f"left the volume within 10 s {np.mean(np.asarray(left[j])):.2f}")
