"""Where the cold time-to-hover of the ``gpu`` preset goes on an accelerator (issue 6): one variant per child process.

    python benchmarks/ppo_gpu_probe.py [VARIANT ...] [--out FILE]

Each variant runs in a fresh Python process (nothing cached from an earlier compile: no persistent cache,
no XLA in-process caches) and prints ``name value unit`` lines:

* ``startup``: wall of ``import jaxaero.cli, jaxaero.rl.cli`` and of ``import jax; jax.devices()`` (the
  part of a ``jaxaero train`` launch before its own clock starts, and the backend start);
* ``chunk`` / ``chunk_default``: the CLI's training chunk (``jax.jit(train.run).lower(rs, 10)``) with
  ``--compile-options fast`` / XLA's defaults: trace+lower, compile, first run, steady run per 10 iterations;
* ``rollout`` / ``learn``: the two halves of an iteration (``train.rollout``, ``train.learn`` on a fixed
  rollout), each scanned 10 times, same timings: which half the compile and the iteration cost come from;
* ``split``: ``rollout`` and ``learn`` as two one-iteration programs compiled concurrently in two threads,
  then run as 10 iterations of two dispatches each: does splitting the program halve the compile wall?
* ``cmdbuf_off`` / ``cmdbuf_while``: the chunk with XLA's command buffers (CUDA graphs) off, or extended to
  while loops and conditionals (``--xla_gpu_enable_command_buffer``): the per-trip cost of the loops;
* ``unrollK``: the physics loop of an action unrolled K times (``EnvConfig.physics_unroll``);
* ``vmodule``: the ``chunk`` compile with XLA's scoped timers logged (``TF_CPP_VMODULE``), the 30 longest;
* ``NAME_flat``: variant NAME with ``PPOConfig.flat_optimizer`` (each network's clip and Adam on one flat vector).

Options may change rounding (GEMM choice, fusion), never the algorithm; ``v_avg`` after 60 iterations is printed
as a sanity value.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time

if __name__ == "__main__" and __package__ is None:
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

CMDBUF_DEFAULT = "FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN"
VARIANTS = ["startup", "chunk", "split", "cmdbuf_while", "rollout", "learn", "vmodule", "unroll4", "cmdbuf_off",
            "unroll8", "chunk_default", "unroll2"]


def _timed_runs(exe, rs, n=5):
    import jax  # noqa: PLC0415

    t0 = time.perf_counter()
    out = exe(rs)
    jax.block_until_ready(out)
    t_first = time.perf_counter() - t0
    pick = lambda o: o if hasattr(o, "_fields") else o[0]  # noqa: E731  (RunnerState, or (RunnerState, metrics))
    rs1 = pick(out)
    t0 = time.perf_counter()
    for _ in range(n):
        out = exe(rs1)
        rs1 = pick(out)
    jax.block_until_ready(out)
    return t_first, (time.perf_counter() - t0) / n, out


def child(variant: str) -> None:
    t_proc = time.perf_counter()
    import jax  # noqa: PLC0415

    from jaxaero.rl import ppo  # noqa: PLC0415
    from jaxaero.rl.cli import FAST_COMPILE_GPU  # noqa: PLC0415

    jax.devices()
    over = {}
    tag = f"probe_{variant}"
    if variant.endswith("_flat"):  # the same variant with PPOConfig.flat_optimizer (Adam on one flat vector)
        over["flat_optimizer"] = True
        variant = variant[:-len("_flat")]
    if variant.startswith("unroll"):
        over["env_physics_unroll"] = int(variant[6:])
    copts = {} if variant == "chunk_default" else dict(FAST_COMPILE_GPU) if jax.default_backend() == "gpu" else {}
    cfg = ppo.preset("gpu", "rc", **over)
    train = ppo.make_train(cfg)
    rs0 = jax.jit(train.init)(jax.random.PRNGKey(0))
    jax.block_until_ready(rs0)
    res = {}

    def compile_(fn, *args, static=()):
        t0 = time.perf_counter()
        low = jax.jit(fn, static_argnums=static).lower(*args)
        t1 = time.perf_counter()
        exe = low.compile(copts or None)
        t2 = time.perf_counter()
        return exe, t1 - t0, t2 - t1

    if variant in ("rollout", "learn"):
        if variant == "rollout":
            def prog(rs):
                return jax.lax.scan(lambda r, _: (train.rollout(r)[0], None), rs, None, length=10)[0]
            arg = rs0
        else:
            data = jax.jit(train.rollout)(rs0)

            def prog(rs):
                return jax.lax.scan(lambda r, _: (train.learn(r, *data[1:])[0], None), rs, None, length=10)[0]
            arg = data[0]
        exe, t_low, t_comp = compile_(prog, arg)
        t_first, t_run, _ = _timed_runs(exe, arg)
    elif variant == "split":
        import threading  # noqa: PLC0415

        t0 = time.perf_counter()
        lo_r = jax.jit(train.rollout).lower(rs0)
        data_shape = jax.eval_shape(train.rollout, rs0)
        lo_l = jax.jit(train.learn).lower(*data_shape)
        t_low = time.perf_counter() - t0
        box = {}
        t0 = time.perf_counter()
        ths = [threading.Thread(target=lambda k=k, lo=lo: box.__setitem__(k, lo.compile(copts or None)))
               for k, lo in (("r", lo_r), ("l", lo_l))]
        for th in ths:
            th.start()
        for th in ths:
            th.join()
        t_comp = time.perf_counter() - t0

        def ten(rs):
            for _ in range(10):
                rs = box["l"](*box["r"](rs))[0]
            return rs
        t_first, t_run, _ = _timed_runs(ten, rs0)
    else:
        exe, t_low, t_comp = compile_(train.run, rs0, 10, static=(1,))
        t_first, t_run, out = _timed_runs(lambda r: exe(r), rs0)
        rs = out[0]
        for _ in range(4):
            rs, m = exe(rs)
        res["v_avg_60it"] = float(m["v_avg"][-1])
    res.update({"trace_lower": t_low, "compile": t_comp, "first_run": t_first, "run_10it": t_run,
                "process": time.perf_counter() - t_proc})
    for k, v in res.items():
        unit = "reward" if k.startswith("v_avg") else "s"
        print(f"{tag}_{k} {v:.4f} {unit}", flush=True)


def startup() -> list[str]:
    lines = []
    for name, code in (("import_jaxaero_cli", "import jaxaero.cli, jaxaero.rl.cli"),
                       ("import_jax_and_devices", "import jax; jax.devices()"),
                       ("import_jax", "import jax"),
                       ("import_jax_devices_then_ppo", "import jax; jax.devices(); import jaxaero.rl.ppo, jaxaero.rl.cli"),
                       # the backend started in a thread while the main thread imports: does the start release the GIL?
                       ("import_jax_devices_threaded_ppo", "import threading, jax; t = threading.Thread(target=jax.devices);"
                        " t.start(); import jaxaero.rl.ppo, jaxaero.rl.cli; t.join()")):
        walls = []
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], check=True)
            walls.append(time.perf_counter() - t0)
        lines.append(f"probe_startup_{name} {sorted(walls)[1]:.4f} s")
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("variants", nargs="*", default=VARIANTS)
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    p.add_argument("--out", default=None)
    p.add_argument("--timeout", type=float, default=120.0, help="seconds per variant")
    args = p.parse_args(argv)
    if args.child:
        child(args.child)
        return 0
    from benchmarks.run import device_header  # noqa: PLC0415

    out = open(args.out, "a") if args.out else None

    def emit(line):
        print(line, flush=True)
        if out:
            out.write(line + "\n")
            out.flush()

    emit(device_header())
    env0 = {**os.environ, "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}
    env0.pop("JAX_COMPILATION_CACHE_DIR", None)
    for v in args.variants:
        base_v = v.removesuffix("_flat")
        if base_v not in VARIANTS or (base_v != v and base_v in ("startup", "vmodule")):
            raise SystemExit(f"variant = {v!r} is invalid: must be one of {VARIANTS}, or one of them but startup "
                             "and vmodule with _flat appended")
        if v == "startup":
            for line in startup():
                emit(line)
            continue
        env = dict(env0)
        flags = env.get("XLA_FLAGS", "")
        if base_v == "cmdbuf_off":
            env["XLA_FLAGS"] = flags + " --xla_gpu_enable_command_buffer="
        elif base_v == "cmdbuf_while":
            env["XLA_FLAGS"] = flags + (f" --xla_gpu_enable_command_buffer={CMDBUF_DEFAULT},WHILE,CONDITIONAL"
                                        " --xla_gpu_graph_min_graph_size=1")
        child_v = v
        if v == "vmodule":
            env["TF_CPP_MIN_LOG_LEVEL"] = "0"
            env["TF_CPP_VMODULE"] = "gpu_compiler=1,nvptx_compiler=1,compile_module_to_llvm_ir=1,hlo_pass_pipeline=1"
            child_v = "chunk"
        t0 = time.perf_counter()
        try:
            r = subprocess.run([sys.executable, os.path.abspath(__file__), "--child", child_v], env=env,
                               capture_output=True, text=True, timeout=args.timeout)
        except subprocess.TimeoutExpired:
            emit(f"# {v}: timed out after {args.timeout} s")
            continue
        emit(f"# {v}: rc {r.returncode}, {time.perf_counter() - t0:.1f} s")
        if v == "vmodule":
            timers, passes = [], {}
            scale = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
            for line in r.stderr.splitlines():
                m = re.search(r"HLO pass: (\S+) time: (\d+(?:\.\d+)?) (s|ms|us)", line)
                if m:  # one line per pass run: summed per pass name
                    passes[m.group(1)] = passes.get(m.group(1), 0.0) + float(m.group(2)) * scale[m.group(3)]
                    continue
                m = re.search(r"(\d+(?:\.\d+)?)\s*(s|ms|us)\b", line)
                if m and ("Timer" in line or "took" in line or "time" in line.lower()):
                    timers.append((float(m.group(1)) * scale[m.group(2)], line.strip()[-200:]))
            for sec, line in sorted(timers, reverse=True)[:20]:
                emit(f"#   {sec:8.3f} s  {line}")
            emit(f"#   HLO passes: {sum(passes.values()):.3f} s in all; the longest:")
            for name, sec in sorted(passes.items(), key=lambda kv: -kv[1])[:15]:
                emit(f"#   {sec:8.3f} s  pass {name}")
            if not timers:
                emit("#   (no timer lines) " + " | ".join(r.stderr.splitlines()[-5:])[-600:])
            continue
        for line in r.stdout.splitlines():
            emit(line.replace("probe_chunk", f"probe_{v}") if child_v != v else line)
        if r.returncode:
            emit("#   " + " | ".join(r.stderr.strip().splitlines()[-4:])[-800:])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
