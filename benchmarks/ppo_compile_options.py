"""Compile time and run time of one PPO training chunk under XLA compile options (issue 6's cold-start wall).

    python benchmarks/ppo_compile_options.py [--preset fast|gpu] [--iterations 10] [--options JSON ...]

Each ``--options`` value is a JSON object of XLA debug options passed to ``Lowered.compile``. The default
set depends on the backend. On the CPU it is the LLVM optimisation levels. On a GPU it is GEMM
autotuning and Triton GEMM fusions, the LLVM level, and ``jaxaero train --compile-options fast`` (those
two off and the LLVM module split over all host cores). Every option set compiles the same lowered
chunk (``jax.jit(train.run).lower(rs, n)``) from scratch. The persistent compilation cache is not used,
but XLA:GPU keeps its autotuning results for the process. So the first set (the defaults) is the cold
baseline, and a later set that autotunes reuses those results. The chunk then runs 5 times. Prints
``name value unit`` lines after a header naming the device, like ``benchmarks/run.py``. The last
``v_avg`` is printed too: the options may change rounding, never the algorithm.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

if __name__ == "__main__" and __package__ is None:  # `python benchmarks/ppo_compile_options.py`
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

CPU_SETS = [{}, {"xla_backend_optimization_level": 0}, {"xla_llvm_disable_expensive_passes": True}]
GPU_SETS = [{}, {"xla_gpu_autotune_level": 0},
            {"xla_gpu_autotune_level": 0, "xla_gpu_enable_triton_gemm": False},
            {"xla_backend_optimization_level": 0}, "fast"]  # "fast": jaxaero train --compile-options fast


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default=None, help="PPO preset (default: gpu on an accelerator, fast on the CPU)")
    p.add_argument("--iterations", type=int, default=10, help="iterations per chunk (the CLI's checkpoint chunk)")
    p.add_argument("--options", action="append", default=None, help="JSON object of XLA options (repeatable)")
    args = p.parse_args(argv)

    import jax  # noqa: PLC0415

    from benchmarks.run import device_header  # noqa: PLC0415
    from jaxaero.rl import ppo  # noqa: PLC0415
    from jaxaero.rl.cli import FAST_COMPILE_GPU  # noqa: PLC0415

    backend = jax.default_backend()
    print(device_header(), flush=True)
    preset = args.preset or ("fast" if backend == "cpu" else "gpu")
    sets = [json.loads(o) for o in args.options] if args.options else (CPU_SETS if backend == "cpu" else GPU_SETS)
    sets = [dict(FAST_COMPILE_GPU) if o == "fast" else o for o in sets]
    train = ppo.make_train(ppo.preset(preset, "rc"))
    rs0 = jax.jit(train.init)(jax.random.PRNGKey(0))
    low = jax.jit(train.run, static_argnums=1).lower(rs0, args.iterations)
    for k, opts in enumerate(sets):
        t0 = time.perf_counter()
        try:
            exe = low.compile(opts) if opts else low.compile()
        except Exception as e:  # noqa: BLE001  an option this jaxlib does not know: report, go on
            print(f"set {k} {json.dumps(opts)}: compile failed: {str(e).splitlines()[0][:200]}", flush=True)
            continue
        t_c = time.perf_counter() - t0
        rs, m = exe(rs0)
        jax.block_until_ready(rs)
        t0 = time.perf_counter()
        for _ in range(5):
            rs, m = exe(rs)
        jax.block_until_ready(rs)
        t_r = (time.perf_counter() - t0) / 5
        tag = f"ppo_chunk_{preset}_opts{k}"
        print(f"# opts{k} = {json.dumps(opts)}")
        print(f"{tag}_compile {t_c:.3f} s")
        print(f"{tag}_run_{args.iterations}it {t_r:.4f} s")
        print(f"{tag}_v_avg {float(m['v_avg'][-1]):.4f} reward")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
