"""Compile time and throughput of codegen's GPU kernel against the length of the scalar program.

    python benchmarks/gpu_kernel_scaling.py 25 100 400     # rounds; ops = 80 x rounds

A synthetic program of ``rounds`` rounds of ``y = sin(y) * 1.0001 + cos(reverse(y)) * 0.5`` over 16
float32 values (80 scalar operations a round), as a Pallas/Triton kernel (``gpu="pallas"``), batch
2^20: first call (C build, XLA and Triton compile, run), steady run, and the largest absolute difference
from the XLA evaluation of the same function. Session 6 ran this inline on an H200 (BENCHMARKS.md):
25 rounds (2,000 ops) compiled in 22.8 s and ran at 2.6e8 evals/s with zero difference; 100 rounds did
not finish compiling in the ~97 s left of the call.
"""
import sys
import time

import jax
import jax.numpy as jnp

from jaxaero import codegen


def main(rounds):
    jax.config.update("jax_enable_x64", True)
    for n in rounds:
        def f(x, n=n):
            y = x
            for _ in range(n):
                y = jnp.sin(y) * 1.0001 + jnp.cos(y[::-1]) * 0.5
            return y

        x = jnp.ones(16, jnp.float32)
        c = codegen.c_function(f, x, name=f"scaling{n}", gpu="pallas")
        X = jax.random.normal(jax.random.PRNGKey(0), (1 << 20, 16), jnp.float32)
        g = jax.jit(jax.vmap(c))
        t = time.time()
        r = g(X).block_until_ready()
        t1 = time.time() - t
        t = time.time()
        r = g(X).block_until_ready()
        t2 = time.time() - t
        ref = jax.jit(jax.vmap(f))(X)
        print(n, c.n_ops, "first", round(t1, 2), "run", round(t2, 4), "evals/s %.3g" % ((1 << 20) / t2),
              "err", float(jnp.max(jnp.abs(r - ref))), flush=True)


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [25, 100, 400])
