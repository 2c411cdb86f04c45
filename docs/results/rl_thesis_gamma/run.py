"""Does the thesis preset's discount explain its drift?  (docs/results/rl.md, section 6.2b)

The thesis preset acts every 1 ms with gamma = 0.99: the discounted return looks 1 / (1 - gamma) =
100 steps = 0.1 s ahead. A tilt held for 0.1 s moves the vehicle by about g * theta * t^2 / 2 =
0.9 mm per degree, so the critic, and through it the policy, barely sees the position terms of the
reward. This trains r_c with the thesis preset unchanged except gamma (one vmapped program over
gamma in {0.99, 0.995, 0.999}: horizons 0.1, 0.2, 1 s), seed 0, and runs the hover test after every
chunk. Resumable: the runner state is saved atomically after every chunk.

    python docs/results/rl_thesis_gamma/run.py OUT_DIR [--iterations 1000] [--chunk 50]
        [--gammas 0.99,0.995,0.999] [--critic-target {td0,gae}] [--spinup] [--episode-length 1000]

``--critic-target``: the thesis's ``td0`` ((6.21), the default) or ``gae`` (lambda-returns, which carry
the reward back lambda * gamma per step instead of one step per critic fit). ``--spinup`` also turns on
what OpenAI Spinning Up's PPO does beyond the printed algorithm (Table 6.2's K, M, B, T, alpha, beta,
gamma and epsilon are Spinning Up's defaults): advantages normalised per batch and a learned,
state-independent sigma from exp(-0.5). ``--episode-length``: T in 1 ms steps (Table 6.2: 1000).
"""
import argparse
import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero.rl import checkpoint, evaluate as ev, ppo
from jaxaero.scenarios import ch6

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("out")
ap.add_argument("--iterations", type=int, default=1000)
ap.add_argument("--chunk", type=int, default=50)
ap.add_argument("--gammas", default="0.99,0.995,0.999")
ap.add_argument("--critic-target", choices=["td0", "gae"], default="td0")
ap.add_argument("--spinup", action="store_true")
ap.add_argument("--episode-length", type=int, default=1000)
args = ap.parse_args()
out, iters, chunk = pathlib.Path(args.out), args.iterations, args.chunk
out.mkdir(parents=True, exist_ok=True)
GAMMAS = tuple(float(g) for g in args.gammas.split(","))
SPINUP = dict(normalize_adv=True, learn_sigma=True, log_std_init=-0.5)
cfg = ppo.preset("thesis", "rc", critic_target=args.critic_target, env_episode_length=args.episode_length,
                 **(SPINUP if args.spinup else {}))
hp = ppo.HParams(*(jnp.full((len(GAMMAS),), h) for h in cfg.hparams()))._replace(gamma=jnp.asarray(GAMMAS, jnp.float32))
keys = jnp.stack([jax.random.PRNGKey(0)] * len(GAMMAS))
train = ppo.make_train(cfg)
s0s = ch6.hover_initial_states(100)
run = jax.jit(jax.vmap(lambda rs: train.run(rs, chunk)))
metrics = jax.jit(jax.vmap(lambda p: ev.hover_metrics(p, cfg.env, s0s)))

log_f = out / "log.json"
init = jax.jit(jax.vmap(train.init))
if (out / checkpoint.CKPT).exists():  # resume: the runner state and log of the last completed chunk
    leaves, _, log = checkpoint.read_arrays(out / checkpoint.CKPT)  # saved together, in one atomic write
    # the stored run must be the one these arguments describe (the iteration count may grow); the
    # first version of this script stored the critic target instead of the whole config
    ident = lambda c: {k: v for k, v in c.items() if k != "num_iterations"}  # noqa: E731
    want = json.loads(json.dumps({"gammas": GAMMAS, "config": ident(checkpoint.config_to_dict(cfg)),
                                  "critic_target": cfg.critic_target}))
    have = {"gammas": log["gammas"], "config": ident(log["config"]) if "config" in log else want["config"],
            "critic_target": log.get("critic_target", want["critic_target"])}
    differ = [k for k in want if have[k] != want[k]]
    if differ:
        raise SystemExit(f"{out} holds a run made with other arguments (stored {' and '.join(differ)} not as given; "
                         f"stored gammas {log['gammas']}): pass the same ones, or another OUT_DIR")
    rs = checkpoint.restore(jax.eval_shape(init, keys, hp), leaves, out / checkpoint.CKPT)
else:
    rs = init(keys, hp)
    log = {"gammas": GAMMAS, "config": checkpoint.config_to_dict(cfg), "chunks": []}
done = log["chunks"][-1]["iteration"] if log["chunks"] else 0  # right even if --chunk changed on resume
while done < iters:
    t0 = time.perf_counter()
    rs, m = run(rs)
    jax.block_until_ready(rs)
    wall = time.perf_counter() - t0
    done += chunk
    hm = {k: np.asarray(v).tolist() for k, v in metrics(rs.params).items()}
    v = np.asarray(m["v_avg"])
    log["chunks"].append({"iteration": done, "wall_s": wall, "v_avg_mean": v.mean(axis=1).tolist(),
                          "hover": hm})
    checkpoint.save(out, rs, meta=log)
    checkpoint.write_json_atomic(log_f, log)  # a readable copy
    print(f"it {done:5d} {wall:6.1f}s  v_avg {np.round(v.mean(axis=1), 1)}  success {hm['success_rate']}  "
          f"ss_pos_err {np.round(hm['ss_pos_err'], 3)}  std_tau {np.round(hm['std_tau'], 4)}", flush=True)
