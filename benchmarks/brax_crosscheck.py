"""Cross-check: brax's own PPO trainer (``brax.training.agents.ppo.train``) on the jaxaero hover env.

The env (:class:`jaxaero.rl.envs.QuadrotorEnv`) goes into brax unchanged: brax wraps it with its own
``EpisodeWrapper`` / ``VmapWrapper`` / ``AutoResetWrapper`` (truncation at 25 actions = the 1 s episode
of the ``fast`` preset, handled by brax's own ``truncation`` mask in its GAE; its
``bootstrap_on_timeout`` option expects an env-set ``info['time_out']``, which the Brax Env API does not
require) and trains its own networks, losses and optimiser.
Only the *settings* are matched to our ``fast`` preset (64 envs x 16 steps per update, 4 minibatches,
4 epochs, gamma 0.98, lambda 0.95, eps 0.2, reward x 0.1, tanh MLP 64-64 actor and critic, action
every 40 ms). brax has one Adam for both networks (alpha = 5e-4) and a tanh-squashed Gaussian.
Options beyond the matched settings: ``--distribution normal --init-noise-std 0.2231`` (our policy's
Gaussian with a learned state-independent sigma from exp(-1.5)), ``--learning-rate`` (3e-3, our
critic's, is what lets brax learn here), ``--num-envs``, ``--normalize-observations``,
``--entropy-cost``. Results: docs/results/rl.md, section 5.

After every brax "epoch" (``--check-every`` training steps) the deterministic brax policy is run
through the same hover test as ``jaxaero train --hover-check`` (100 initial states, 10 s,
:func:`jaxaero.rl.evaluate.hover_success_fast`); the first pass gives brax's time-to-hover.

Prints ``name value unit`` lines: ``brax_ppo_time_to_hover`` (s, wall from script start, compile
included; nan if it never passes), ``brax_ppo_time_to_hover_cpu`` (process CPU s),
``brax_ppo_env_steps_per_s`` (physics steps/s during training, measured after the first epoch),
``brax_ppo_best_hover_rate``. With ``--json PATH`` the numbers are also written atomically.

brax 0.14.2's trainer needs jax < 0.10; run it from a separate venv, e.g.::

    python -m venv /tmp/braxenv && /tmp/braxenv/bin/pip install "jax[cpu]==0.9.*" brax==0.14.2 chex
    PYTHONPATH=/work/main /tmp/braxenv/bin/python benchmarks/brax_crosscheck.py --seeds 0 1 2 3 4

When brax (or its trainer) cannot be imported on this JAX, the script says so and exits 0 with
``brax_ppo_skipped 1 flag`` (so a benchmark run does not fail on a machine without brax).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time

_T0_WALL = time.perf_counter()
_T0_CPU = time.process_time()


class _Hovered(Exception):
    pass


def _skip(why: str) -> int:
    print(f"# brax cross-check skipped: {why}", file=sys.stderr)
    print("brax_ppo_skipped 1 flag")
    return 0


def run_one(seed: int, max_steps: int, check_every: int, threshold: float, num_envs: int = 64,
            normalize_observations: bool = False, learning_rate: float = 5e-4, entropy_cost: float = 0.0,
            distribution: str = "tanh_normal", init_noise_std: float | None = None):
    import jax
    import jax.numpy as jnp
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo_train

    from jaxaero.models import quadrotor as quad
    from jaxaero.rl import evaluate, ppo
    from jaxaero.rl.envs import QuadrotorEnv, action_to_input
    from jaxaero.thesis import ch6

    t0w, t0c = time.perf_counter(), time.process_time()
    fast = ppo.preset("fast", "rc")
    env = QuadrotorEnv(fast.env)          # unchanged env; brax adds its own wrappers
    T_agent = fast.env.episode_length // fast.env.action_repeat
    qp = quad.QuadParams.section_6_3_1()
    s0s = ch6.hover_initial_states()
    obs_scale = jnp.asarray(fast.obs_scale, jnp.float32)

    # brax's default sigma is a scalar parameter initialised to 1 (through a softplus for tanh_normal);
    # --init-noise-std S makes it a learned state-independent log-sigma from S, as our fast preset's
    # exp(log_std_init) = exp(-1.5) = 0.223
    std_kw = {} if init_noise_std is None else {"noise_std_type": "log", "init_noise_std": init_noise_std}

    def net_factory(obs_size, action_size, preprocess_observations_fn=None):
        # brax's train() passes its own preprocess_observations_fn (its running normaliser, or the identity
        # when normalize_observations is off), which would override one bound with functools.partial, so
        # the fixed input scaling of our fast preset is chosen here: brax's normaliser when it is on,
        # otherwise obs / obs_scale (the scaling our trainer uses)
        pre = preprocess_observations_fn if normalize_observations else (lambda obs, _p: obs / obs_scale)
        return ppo_networks.make_ppo_networks(
            obs_size, action_size, policy_hidden_layer_sizes=(64, 64), value_hidden_layer_sizes=(64, 64),
            activation=jnp.tanh, preprocess_observations_fn=pre, distribution_type=distribution,
            **std_kw)

    n_mb, unroll = 4, 16  # default: 64 trajectories of 16 steps per update, as fast's 64 envs x 16
    if num_envs % n_mb:
        raise ValueError(f"--num-envs must be a multiple of {n_mb}, got {num_envs}")
    batch_size = num_envs // n_mb
    per_step = batch_size * n_mb * unroll  # agent steps per brax training step
    log = {"checks": [], "seed": seed, "num_envs": num_envs, "normalize_observations": normalize_observations,
           "learning_rate": learning_rate, "entropy_cost": entropy_cost, "distribution": distribution,
           "init_noise_std": init_noise_std}
    rate_fn = {}

    def policy_params_fn(current_step, make_policy, params):
        if "f" not in rate_fn:
            def rate(p):
                inf = make_policy(p, deterministic=True)

                def pol(s):
                    a, _ = inf(s[None], jax.random.PRNGKey(0))
                    return action_to_input(a[0], qp, fast.env)

                ok, left, sf = evaluate.hover_success_fast(pol, fast.env, s0s)
                # how close a failing policy gets: the fraction that leaves the volume, and the median
                # final distance to the target of those that stay in it (inf if none stays)
                dist = jnp.where(left, jnp.inf, jnp.linalg.norm(sf[:, 0:3], axis=-1))
                return jnp.mean(ok.astype(jnp.float32)), jnp.mean(left.astype(jnp.float32)), jnp.median(dist)
            rate_fn["f"] = jax.jit(rate)
        r, left_frac, med_dist = (float(x) for x in rate_fn["f"](params))
        now_w, now_c = time.perf_counter() - t0w, time.process_time() - t0c
        log["checks"].append({"agent_steps": int(current_step), "rate": r, "left": left_frac,
                              "median_final_dist_m": med_dist, "wall_s": now_w, "cpu_s": now_c})
        if len(log["checks"]) == 2:
            log["_w1"], log["_s1"] = now_w, current_step
        if r >= threshold:
            log["tth_wall"], log["tth_cpu"], log["tth_steps"] = now_w, now_c, int(current_step)
            raise _Hovered

    num_evals = max(2, max_steps // (check_every * per_step) + 1)
    try:
        ppo_train.train(
            environment=env, num_timesteps=max_steps, episode_length=T_agent, action_repeat=1,
            num_envs=num_envs, learning_rate=learning_rate, entropy_cost=entropy_cost, discounting=fast.gamma,
            unroll_length=unroll, batch_size=batch_size, num_minibatches=n_mb,
            num_updates_per_batch=fast.actor_epochs, reward_scaling=fast.reward_scale, clipping_epsilon=0.2,
            gae_lambda=0.95, max_grad_norm=0.5, normalize_advantage=True, bootstrap_on_timeout=False,
            normalize_observations=normalize_observations, network_factory=net_factory, seed=seed, num_evals=num_evals,
            run_evals=False, use_pmap_on_reset=False, policy_params_fn=policy_params_fn)
    except _Hovered:
        pass
    last = log["checks"][-1]
    if "_w1" in log and last["agent_steps"] > log["_s1"]:
        # throughput after the first epoch (compile excluded), including the hover checks' small cost
        log["agent_steps_per_s"] = (last["agent_steps"] - log["_s1"]) / (last["wall_s"] - log["_w1"])
    log["best_rate"] = max(c["rate"] for c in log["checks"])
    log["action_repeat"] = fast.env.action_repeat
    return log


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--max-steps", type=int, default=600 * 1024, help="agent steps (default: fast's 600 its)")
    ap.add_argument("--check-every", type=int, default=20, help="brax training steps between hover checks")
    ap.add_argument("--threshold", type=float, default=0.95)
    ap.add_argument("--json", type=str, default=None)
    # beyond the matched settings: brax-typical choices (its locomotion examples use thousands of envs,
    # a running observation normaliser and some entropy bonus)
    ap.add_argument("--num-envs", type=int, default=64, help="parallel envs (multiple of 4; default fast's 64)")
    ap.add_argument("--normalize-observations", action="store_true", help="brax's running normaliser on")
    ap.add_argument("--learning-rate", type=float, default=5e-4)
    ap.add_argument("--entropy-cost", type=float, default=0.0)
    # closer to our policy: a plain Gaussian (actions clipped to [-1, 1] by the env, as in our trainer)
    ap.add_argument("--distribution", choices=["tanh_normal", "normal"], default="tanh_normal")
    ap.add_argument("--init-noise-std", type=float, default=None,
                    help="learned state-independent sigma from this value (ours: exp(-1.5) = 0.223)")
    args = ap.parse_args(argv)
    try:
        import jax
        import brax
        from brax.training.agents.ppo import train as _  # noqa: F401
    except Exception as e:  # noqa: BLE001
        return _skip(f"{type(e).__name__}: {e} (brax 0.14.2's trainer needs jax < 0.10)")
    print(f"# brax {brax.__version__}, jax {jax.__version__}, {jax.devices()[0].device_kind}", file=sys.stderr)
    results = []
    for s in args.seeds:
        r = run_one(s, args.max_steps, args.check_every, args.threshold, args.num_envs,
                    args.normalize_observations, args.learning_rate, args.entropy_cost, args.distribution,
                    args.init_noise_std)
        print(f"# seed {s}: " + json.dumps({k: v for k, v in r.items() if k != "checks"}), file=sys.stderr)
        results.append(r)
    ar = results[0]["action_repeat"]
    for r in results:
        s = r["seed"]
        print(f"brax_ppo_time_to_hover_seed{s} {r.get('tth_wall', math.nan):.2f} s")
        print(f"brax_ppo_time_to_hover_cpu_seed{s} {r.get('tth_cpu', math.nan):.2f} s")
    ok = [r for r in results if "tth_wall" in r]
    print(f"brax_ppo_hover_success_rate_over_seeds {len(ok) / len(results):.2f} fraction")
    med = sorted(r["tth_wall"] for r in ok)[len(ok) // 2] if ok else math.nan
    print(f"brax_ppo_time_to_hover {med:.2f} s")
    sps = [r["agent_steps_per_s"] for r in results if "agent_steps_per_s" in r]
    if sps:
        print(f"brax_ppo_env_steps_per_s {ar * sorted(sps)[len(sps) // 2]:.4g} steps/s")
    if args.json:
        d = os.path.dirname(os.path.abspath(args.json))
        fd, tmp = tempfile.mkstemp(dir=d, suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            json.dump(results, f, indent=1)
        os.chmod(tmp, 0o644)
        os.replace(tmp, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
