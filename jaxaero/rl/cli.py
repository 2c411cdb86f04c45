"""``jaxaero train`` and ``jaxaero eval``: PPO on the Chapter 6 quadrotor from the command line.

``jaxaero train --reward {ra,rb,rc} --preset {thesis,fast,gpu,tiny} --seed N --out DIR [--resume DIR]``
    trains in chunks of ``--checkpoint-every`` iterations (one compiled ``lax.scan`` per chunk),
    shows a tqdm bar (V_avg, env steps/s, ETA) and writes an atomic checkpoint after every chunk.
    ``--resume DIR`` continues a run; because chunks are aligned to multiples of
    ``--checkpoint-every`` from iteration 0 and the checkpoint holds every bit of the state, the
    result equals the uninterrupted run bit for bit on CPU. ``--hover-check`` runs the hover test on
    every checkpoint and records the wall time from start until one passes (``time_to_hover_s`` in
    ``train_log.json``); ``--stop-on-hover`` ends the run there.
    ``--hover-device cpu`` (the default ``auto`` picks it when training on an accelerator) runs the
    check on the host CPU: the same test (100 states, 10 s, same criteria; float rounding of the
    CPU), but off the GPU, whose loops pay kernel launches for each of the 10,000 physics steps.
    On an accelerator the next chunk is dispatched before the checkpoint and the check of the
    previous one, so both overlap training (the trained iterates are unchanged). ``train_log.json``
    records where the time went (``timing``: jax import, backend start, the compilations, the
    first chunk, the checks).
``jaxaero eval DIR``
    hover test, figure-8 against the PD (6.29), training curves: figures and ``eval.json`` in DIR.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import time

__all__ = ["register", "train_main", "eval_main"]


def register(subparsers) -> None:
    from jaxaero.cli import float_in, int_at_least  # noqa: PLC0415

    p = subparsers.add_parser("train", help="train a PPO hover policy for the Chapter 6 quadrotor")
    p.add_argument("--reward", choices=["ra", "rb", "rc"], default="rc")
    p.add_argument("--preset", choices=["thesis", "fast", "gpu", "tiny"], default="fast",
                   help="thesis (Table 6.2), fast (CPU wall time), gpu (fast with cheaper sequential "
                        "iterations, for an accelerator) or tiny (smoke tests)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=str, default=None, help="run directory (default runs/<preset>_<reward>_<seed>)")
    p.add_argument("--resume", type=str, default=None, help="continue the run in this directory")
    p.add_argument("--iterations", type=int_at_least(1), default=None, help="override the preset's iteration count")
    p.add_argument("--checkpoint-every", type=int_at_least(1), default=None, help="iterations per chunk/checkpoint")
    p.add_argument("--stop-after", type=int_at_least(0), default=None,
                   help="stop (as if interrupted) once this many iterations are done")
    p.add_argument("--hover-check", action="store_true", help="run the hover test at every checkpoint")
    p.add_argument("--hover-threshold", type=float_in(0.0, 1.0, lo_open=True), default=0.95,
                   help="success rate of the hover test that counts as passing (default 0.95)")
    p.add_argument("--stop-on-hover", action="store_true", help="stop when a checkpoint passes the hover test")
    p.add_argument("--hover-device", choices=["auto", "default", "cpu"], default="auto",
                   help="where the hover check runs: the training device (default), the host CPU (cpu), "
                        "or cpu when training on an accelerator (auto)")
    p.add_argument("--async-host", choices=["auto", "on", "off"], default="auto",
                   help="write checkpoints and run hover checks in background threads while the device trains "
                        "(auto: on an accelerator whose hover check runs on the host CPU)")
    p.add_argument("--hover-checks", choices=["auto", "all", "latest"], default="auto",
                   help="with --hover-check in background threads: all = every checkpoint, in order; latest = "
                        "whenever the checker is free it takes the newest checkpoint and skips older ones still "
                        "waiting (a check takes longer than a chunk on a GPU, so in-order checks lag); auto = latest "
                        "with --async-host, else all (the same thing when checks run inline)")
    p.add_argument("--compile-options", choices=["auto", "default", "fast", "graphs"], default="auto",
                   help="XLA options for the training programs: fast = on a GPU no GEMM autotuning, no Triton "
                        "GEMM fusions and XLA's compilation spread over the host's cores (the MLPs are 64 wide: "
                        "tuning their GEMMs costs compile time and buys nothing measurable); on the CPU the "
                        "same as default. graphs = fast, and XLA's command buffers (CUDA graphs) extended to while "
                        "loops and conditionals, down to one-kernel graphs: the loops of an iteration (rollout steps, "
                        "physics steps, minibatches) run without a return to the host per trip. auto = default (see "
                        "FAST_COMPILE_GPU, GRAPHS_GPU)")
    p.add_argument("--program", choices=["auto", "fused", "split"], default="auto",
                   help="fused = each chunk one compiled scan over its iterations; split = every iteration two "
                        "compiled programs (the rollout, then GAE and the updates), dispatched from Python, compiled "
                        "side by side in two threads (XLA compiles a program on one thread, so two half-size "
                        "programs are ready sooner). Same algorithm; the fusion differs, so the rounding can. "
                        "auto = fused")
    p.add_argument("--optimizer", choices=["auto", "leaves", "flat"], default="auto",
                   help="leaves = each network's gradient clip and Adam applied leaf by leaf; flat = on one flat "
                        "vector per network (optax.flatten: the same algorithm, rounded differently, fewer kernels "
                        "to compile and launch); auto = the preset's (PPOConfig.flat_optimizer). New runs only: a "
                        "resumed run keeps its own")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=train_main)

    e = subparsers.add_parser("eval", help="evaluate a trained run: hover test, figure-8 vs PD, curves")
    e.add_argument("run_dir")
    e.add_argument("--no-figures", action="store_true")
    e.add_argument("--hover-n", type=int_at_least(1), default=None, help="hover-test initial states (default 100)")
    e.set_defaults(func=eval_main)


# iterations per chunk (and hover check) when --checkpoint-every is not given, per preset. gpu: the
# loop waits for the slower of a chunk and the check of the previous one (~0.1 s on the host CPU)
DEFAULT_CHECKPOINT_EVERY = {"gpu": 10}


def _hover_checker(config, params_like, device=None, done=None):
    """``rate(params) -> float``: the hover test (fast form, :func:`jaxaero.rl.evaluate.make_hover_rate`).

    Compilation starts at once in a background thread (XLA releases the GIL while compiling), so
    on a multi-core machine it overlaps the compilation of the first training chunk. ``device``
    (e.g. the host CPU): compile for and run on that device (the parameters are copied there).
    """
    import jax  # noqa: PLC0415

    from jaxaero.rl import evaluate  # noqa: PLC0415

    def make():
        if device is None:
            return evaluate.make_hover_rate(config.env).lower(params_like).compile()
        sh = jax.sharding.SingleDeviceSharding(device)
        like = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sh), params_like)
        with jax.default_device(device):  # the 100 initial states are built on `device` too
            return evaluate.make_hover_rate(config.env).lower(like).compile()

    exe = _background(make, done)
    if device is None:
        return lambda params: float(exe()(params))
    return lambda params: float(exe()(jax.device_put(params, device)))


def _background(make, done=None):
    """Run ``make()`` (a compilation) in a thread; the returned ``get()`` waits for and returns it.
    ``done()`` is called in the thread when ``make()`` returns (timing)."""
    import threading  # noqa: PLC0415

    box = {}

    def work():
        try:
            box["v"] = make()
            if done is not None:
                done()
        except BaseException as e:  # noqa: BLE001  (re-raised in the caller)
            box["e"] = e

    th = threading.Thread(target=work, daemon=True)
    th.start()

    def get():
        th.join()
        if "e" in box:
            raise box["e"]
        return box["v"]

    return get


class _LatestCheck:
    """Hover checks in one background thread that, whenever it is free, takes the newest checkpoint submitted
    and skips older ones still waiting (``--hover-checks latest``). On an H100 a 10-iteration chunk of the gpu
    preset takes ~55 ms and a check ~90 ms on the host CPU, so checks taken in order fall behind training
    (the passing one ran ~50 iterations, ~0.4 s, after its checkpoint). Side by side on one H100 (session
    12, 5 seeds, ``--compile-options fast``) this policy cut the time to hover by 0.3-0.7 s per seed
    (median 6.65 -> 6.32 s). Checks are never reordered; ``skipped`` counts the checkpoints not checked."""

    def __init__(self, fn):
        import collections  # noqa: PLC0415
        import threading  # noqa: PLC0415

        self.fn, self.cv = fn, threading.Condition()
        self.slot, self.busy, self.closed, self.skipped = None, False, False, 0
        self.results = collections.deque()
        self.thread = threading.Thread(target=self._work, daemon=True, name="check")
        self.thread.start()

    def submit(self, *args):
        with self.cv:
            self.skipped += self.slot is not None
            self.slot = args
            self.cv.notify_all()

    def _work(self):
        while True:
            with self.cv:
                while self.slot is None and not self.closed:
                    self.cv.wait()
                if self.slot is None:
                    return
                args, self.slot, self.busy = self.slot, None, True
            try:
                res = self.fn(*args)
            except BaseException as e:  # noqa: BLE001  (re-raised in the training loop)
                res = e
            with self.cv:
                self.results.append(res)
                self.busy = False
                self.cv.notify_all()

    def finished(self, wait=False):
        """The results of the checks done so far, in order (``wait``: also the one running and the newest
        waiting)."""
        with self.cv:
            while wait and (self.slot is not None or self.busy):
                self.cv.wait()
            out = list(self.results)
            self.results.clear()
        for res in out:
            if isinstance(res, BaseException):
                raise res
            yield res

    def close(self):
        with self.cv:
            self.closed, self.slot = True, None
            self.cv.notify_all()
        self.thread.join()


class _HostWork:
    """Checkpoint writes and hover checks, run inline or (``background``) each kind in its own worker
    thread, in submission order. ``submit`` returns ``wait()`` for that job's result; ``finished(kind)``
    yields the results of the jobs of that kind done so far, in order (all of them with ``wait``)."""

    def __init__(self, background: bool):
        import collections  # noqa: PLC0415
        from concurrent.futures import ThreadPoolExecutor  # noqa: PLC0415

        self.background = background
        self.pools = {}
        self.queues = collections.defaultdict(collections.deque)
        self._pool = lambda kind: self.pools.setdefault(kind, ThreadPoolExecutor(1, thread_name_prefix=kind))

    def submit(self, kind, fn, *args):
        if self.background:
            fut = self._pool(kind).submit(fn, *args)
        else:
            from concurrent.futures import Future  # noqa: PLC0415

            fut = Future()
            fut.set_result(fn(*args))
        self.queues[kind].append(fut)
        return fut.result

    def finished(self, kind, wait=False):
        q = self.queues[kind]
        while q and (wait or q[0].done()):
            yield q.popleft().result()

    def close(self) -> float:
        """Wait for every checkpoint write (checks still queued are dropped); total write time [s]."""
        for f in self.queues["check"]:
            f.cancel()
        total = sum(f.result() for f in self.queues["save"])
        for p in self.pools.values():
            p.shutdown(wait=True)
        return total


# XLA:GPU debug options of ``--compile-options fast``: they change how XLA picks GEMM kernels and splits the LLVM
# module, never the program (same HLO; GEMM algorithms can differ in rounding). Measured by
# benchmarks/ppo_compile_options.py and gpu_session.sh C (BENCHMARKS.md).
FAST_COMPILE_GPU = {"xla_gpu_autotune_level": 0, "xla_gpu_enable_triton_gemm": False,
                    "xla_gpu_force_compilation_parallelism": os.cpu_count() or 1}
# (``xla_gpu_enable_llvm_module_compilation_parallelism`` was in this set until jaxlib 0.11.2 refused it on an
# H100, session 12: "No such compile option")


# ``--compile-options graphs``: the fast set, plus while loops and conditionals in XLA's command buffers (CUDA graphs
# with conditional nodes: a loop trip no longer returns to the host) and graphs of any size (XLA's default leaves
# sequences under 5 kernels, e.g. a physics step's one fusion, outside). Same HLO; only how the thunks are launched.
GRAPHS_GPU = {**FAST_COMPILE_GPU,
              "xla_gpu_enable_command_buffer": "FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL",
              "xla_gpu_graph_min_graph_size": 1}


def compile_options(choice: str, backend: str) -> dict:
    """The ``compiler_options`` for ``--compile-options`` ``choice`` on ``backend`` (empty: XLA's defaults)."""
    if choice not in ("auto", "default", "fast", "graphs"):
        raise ValueError(f"compile_options must be one of auto, default, fast, graphs; got {choice!r}")
    if backend != "gpu":
        return {}
    return dict(FAST_COMPILE_GPU) if choice == "fast" else dict(GRAPHS_GPU) if choice == "graphs" else {}


def train_main(args) -> int:
    t_start = time.perf_counter()
    c_start = time.process_time()
    u_start = time.time()
    timing = {}
    mark = lambda name: timing.setdefault(name, round(time.perf_counter() - t_start, 4))  # noqa: E731
    import jax  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    from jaxaero.rl import checkpoint as ck  # noqa: PLC0415
    from jaxaero.rl import ppo  # noqa: PLC0415

    mark("jax_import_s")
    if jax.config.jax_compilation_cache_dir and "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        # cache every program (by default those compiling in < 1 s, e.g. the hover check, are not)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    backend = jax.default_backend()
    mark("backend_start_s")

    if args.resume:
        run_dir = pathlib.Path(args.out or args.resume)
        config, rs, history, meta = ck.load(args.resume)
        if run_dir != pathlib.Path(args.resume):
            run_dir.mkdir(parents=True, exist_ok=True)
            ck.write_json_atomic(run_dir / ck.CONFIG, {k: meta[k] for k in ("config", "seed", "preset", "reward",
                                                                             "checkpoint_every")})
        seed, every = meta["seed"], meta["checkpoint_every"]
        history = {k: list(v) for k, v in history.items()}
    else:
        over = {} if args.iterations is None else {"num_iterations": args.iterations}
        if getattr(args, "optimizer", "auto") != "auto":
            over["flat_optimizer"] = args.optimizer == "flat"
        config = ppo.preset(args.preset, args.reward, **over)
        seed = args.seed
        every = args.checkpoint_every or DEFAULT_CHECKPOINT_EVERY.get(
            args.preset, max(1, min(20, config.num_iterations // 10 or 1)))
        run_dir = pathlib.Path(args.out or f"runs/{args.preset}_{args.reward}_{seed}")
        run_dir.mkdir(parents=True, exist_ok=True)
        ck.write_json_atomic(run_dir / ck.CONFIG, {"config": ck.config_to_dict(config), "seed": seed,
                                                   "preset": args.preset, "reward": args.reward,
                                                   "checkpoint_every": every})
        rs = None
        history = {}
    if args.iterations is not None and args.resume:
        config = dataclasses.replace(config, num_iterations=args.iterations)

    train = ppo.make_train(config)
    # compile init, the first chunk and the hover check concurrently (ahead of time, from shapes):
    # XLA releases the GIL while compiling, so on two cores the compiles overlap
    key = jax.random.PRNGKey(seed)
    rs_shape = jax.eval_shape(train.init, key)
    done_it = int(rs.iteration) if rs is not None else 0
    first_n = min(every - done_it % every, config.num_iterations - done_it) if done_it < config.num_iterations else 1
    copts = compile_options(getattr(args, "compile_options", "auto"), backend)
    run_jit = jax.jit(train.run, static_argnums=1)
    program = getattr(args, "program", "auto")
    program = "fused" if program == "auto" else program
    # the chunk's compile is the longest and the first chunk waits for it: trace and lower it here, before the
    # hover check and train.init are traced in other threads (tracing holds the GIL: traced side by side, the
    # three took turns and the chunk's compile started late), then compile it in the background
    if program == "split":
        roll_low = jax.jit(train.rollout).lower(rs_shape)
        learn_low = jax.jit(train.learn).lower(*jax.eval_shape(train.rollout, rs_shape))
        mark("lower_first_chunk_s")
        split_exes = (_background(lambda: roll_low.compile(copts or None), lambda: mark("compile_rollout_s")),
                      _background(lambda: learn_low.compile(copts or None), lambda: mark("compile_learn_s")))
        exes = {}
    else:
        first_low = run_jit.lower(rs_shape, first_n)
        mark("lower_first_chunk_s")
        exes = {first_n: _background(lambda: first_low.compile(copts or None),
                                     lambda: mark("compile_first_chunk_s"))}
    hover_dev = None
    if args.hover_device == "cpu" or (args.hover_device == "auto" and backend != "cpu"):
        hover_dev = jax.devices("cpu")[0]
    if rs is None:  # before the hover check is traced: the first chunk needs rs, the first check comes later
        rs = jax.jit(train.init, compiler_options=copts or None)(key)
    hover_rate = _hover_checker(config, rs_shape.params, hover_dev, lambda: mark("compile_hover_check_s")) \
        if args.hover_check else None
    jax.block_until_ready(rs)
    mark("init_s")

    def run(rs, n):
        if program == "split":   # n iterations of two dispatches; metrics as one list per chunk (stacked on the host)
            roll, learn = (get() for get in split_exes)
            mark("compile_first_chunk_s")
            ms = []
            for _ in range(n):
                rs, m = learn(*roll(rs))
                ms.append(m)
            return rs, ms
        if n not in exes:
            exes[n] = _background(lambda: run_jit.lower(rs_shape, n).compile(copts or None))
        return exes[n]()(rs)

    total = config.num_iterations
    stop_at = total if args.stop_after is None else min(total, args.stop_after)
    chunk = lambda d: min(every - d % every, total - d)  # noqa: E731  (chunks aligned to multiples of `every`)
    # on an accelerator, dispatch the next chunk before saving and checking the last one (async
    # dispatch: the device trains while the host writes the checkpoint and the CPU runs the check;
    # not when the check shares the device, where it would queue behind the next chunk)
    pipeline = backend != "cpu" and (hover_dev is not None or not args.hover_check)
    # with the host free of the device's work, checkpoint writes and hover checks need not hold up the
    # loop either: on an H200 they were 3.8 of the 5.9 s of a warm time-to-hover (BENCHMARKS.md, session 6)
    async_host = getattr(args, "async_host", "auto")
    async_host = pipeline if async_host == "auto" else async_host == "on"
    pipeline = pipeline or async_host

    from tqdm.auto import tqdm  # noqa: PLC0415

    bar = tqdm(total=total, initial=done_it, unit="it", disable=args.no_progress, dynamic_ncols=True)
    policy = getattr(args, "hover_checks", "auto")
    policy = ("latest" if async_host else "all") if policy == "auto" else policy
    log = {"time_to_hover_s": None, "hover_checks": [], "backend": backend,
           "hover_device": "cpu" if hover_dev is not None else backend, "checkpoint_every": every,
           "async_host": bool(async_host), "compile_options": copts, "hover_check_policy": policy,
           "start_unix_s": u_start, "program": program,
           "optimizer": "flat" if config.flat_optimizer else "leaves"}
    steps_per_it = config.steps_per_iteration
    t_check = t_save = 0.0
    host = _HostWork(async_host)

    def save_job(rs, hist, it):
        t = time.perf_counter()
        ck.save(run_dir, rs, hist, {"iteration": it, "seed": seed, "checkpoint_every": every})
        return time.perf_counter() - t

    def check_job(params, it, saved):
        saved()                                    # "a checkpoint passes": its file is written first
        t = time.perf_counter()
        rate = hover_rate(params)
        done = time.perf_counter()
        return {"iteration": it, "success_rate": rate, "wall_s": done - t_start,
                "cpu_s": time.process_time() - c_start, "check_s": done - t, "unix_s": time.time()}

    def take(res):
        """Record a finished check; True when training should stop."""
        nonlocal t_check
        t_check += res.pop("check_s")
        log["hover_checks"].append(res)
        if res["success_rate"] >= args.hover_threshold and log["time_to_hover_s"] is None:
            log["time_to_hover_s"] = res["wall_s"]
            log["hover_unix_s"] = res["unix_s"]      # the launcher's clock: time from the process launch
            log["time_to_hover_cpu_s"] = res["cpu_s"]
            log["hover_iteration"] = res["iteration"]
            return bool(args.stop_on_hover)
        return False

    checker = _LatestCheck(check_job) if args.hover_check and async_host and policy == "latest" else None

    def check(params, it, saved, wait=False):
        """Submit the check of checkpoint ``it`` (None: nothing new), then the results finished so far."""
        if params is not None:
            if checker is not None:
                checker.submit(params, it, saved)
            else:
                host.submit("check", check_job, params, it, saved)
        return checker.finished(wait) if checker is not None else host.finished("check", wait=wait)

    stop = False
    pending = run(rs, chunk(done_it)) if done_it < stop_at else None
    t0 = time.perf_counter()
    while pending is not None and not stop:
        n = chunk(done_it)
        rs, m = pending
        m = jax.device_get(m)
        if isinstance(m, list):  # split program: one dict per iteration
            m = {k: np.stack([mi[k] for mi in m]) for k in m[0]}
        t1 = time.perf_counter()
        dt, t0 = t1 - t0, t1
        done_it = int(rs.iteration)
        mark("first_chunk_done_s")
        pending = None
        if pipeline and done_it < stop_at:
            pending = run(rs, chunk(done_it))
        for k, v in m.items():
            history.setdefault(k, []).extend(np.asarray(v).tolist())
        saved = host.submit("save", save_job, rs, {k: np.asarray(v) for k, v in history.items()}, done_it)
        if not async_host:
            t_save += time.perf_counter() - t1
        bar.update(n)
        bar.set_postfix(V_avg=f"{float(m['v_avg'][-1]):.1f}", steps_s=f"{n * steps_per_it / dt:.3g}")
        if args.hover_check:
            for res in check(rs.params, done_it, saved):
                stop = take(res) or stop
        if not pipeline and done_it < stop_at and not stop:
            pending = run(rs, chunk(done_it))
        if pending is None and not stop and args.hover_check:   # training is over: the last checks decide
            for res in check(None, done_it, saved, wait=True):
                stop = take(res) or stop
    if checker is not None:
        checker.close()
        log["hover_checks_skipped"] = checker.skipped
    t_bg_save = host.close()
    if async_host:
        t_save = t_bg_save
    bar.close()
    log["wall_s"] = time.perf_counter() - t_start
    log["cpu_s"] = time.process_time() - c_start
    log["iterations"] = done_it
    log["env_steps"] = done_it * steps_per_it
    log["agent_steps"] = done_it * config.num_envs * config.num_steps
    timing.update({"hover_checks_s": round(t_check, 4), "checkpoint_saves_s": round(t_save, 4)})
    log["timing"] = timing
    ck.write_json_atomic(run_dir / "train_log.json", log)
    print(json.dumps({"run_dir": str(run_dir), **log}))
    return 0


def eval_main(args) -> int:
    from jaxaero.rl import evaluate  # noqa: PLC0415

    summary = evaluate.evaluate_run(args.run_dir, figures=not args.no_figures, hover_n=args.hover_n)
    print(json.dumps(summary, indent=2))
    return 0
