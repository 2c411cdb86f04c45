"""The scalar program of jaxaero.codegen as a GPU kernel (jaxaero.codegen._pallas), checked on the CPU.

The Pallas kernel runs here in interpret mode and the same rows as an XLA graph (the "xla" row
evaluator); both must equal the traced function. The Triton lowering for CUDA is also checked (it needs no GPU): the kernel
that runs on a GPU is exactly what is lowered here.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import codegen
from jaxaero.codegen import _build, _cuda, _pallas, _runtime
from test_codegen import _f as _codegen_f

pytestmark = pytest.mark.skipif(not codegen.compiler_available(), reason="no C compiler on this machine")


def _f(x, A):
    """The function the C code is checked on (test_codegen), with a constant output too."""
    return {**_codegen_f(x, A), "c": jnp.full((2,), 3.5)}


X0 = jnp.array([0.3, -0.2, 0.5])
A0 = jnp.arange(9.0).reshape(3, 3) / 7


class _Rows:
    """The program as XLA row operations (``batched_kernel(mode="xla")``), called like ``gpu_call``."""

    gpu = "xla"

    def __init__(self, c):
        g, outs = c._graph
        self.gpu_call = _pallas.vmappable(_pallas.batched_kernel(g, outs, c._in_specs, c._out_specs, mode="xla"))


@pytest.fixture(scope="module", params=["interpret", "xla"])
def cf(request):
    c = codegen.c_function(_f, X0, A0, gpu="interpret")
    return c if request.param == "interpret" else _Rows(c)


def _flat_ref(xs, A):
    ref = jax.vmap(_f, (0, None))(xs, A)
    return jax.tree_util.tree_leaves(ref)


def _assert_same(got, ref):
    assert len(got) == len(ref)
    for a, b in zip(got, ref):
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=1e-14, atol=1e-14)


def test_kernel_equals_traced_function_under_vmap(cf):
    rng = np.random.default_rng(0)
    xs = jnp.asarray(rng.normal(size=(37, 3)) * 1.5)  # 37: a partial last block
    As = jnp.broadcast_to(A0, (37, 3, 3))
    _assert_same(jax.jit(jax.vmap(cf.gpu_call))(xs, As), _flat_ref(xs, A0))
    # an unbatched argument (in_axes None) is broadcast, and the unbatched call works too
    _assert_same(jax.vmap(cf.gpu_call, (0, None))(xs, A0), _flat_ref(xs, A0))
    one = cf.gpu_call(xs[3], A0)
    _assert_same([o[None] for o in one], _flat_ref(xs[3:4], A0))


def test_nested_vmap_is_one_kernel_over_the_product(cf):
    rng = np.random.default_rng(1)
    xs = jnp.asarray(rng.normal(size=(4, 6, 3)))
    fn = jax.vmap(jax.vmap(cf.gpu_call, (0, None)), (0, None))
    got = jax.jit(fn)(xs, A0)
    ref = _flat_ref(xs.reshape(24, 3), A0)
    _assert_same([g.reshape((24,) + g.shape[2:]) for g in got], ref)
    jaxpr = str(jax.make_jaxpr(fn)(xs, A0))
    if cf.gpu == "interpret":
        assert jaxpr.count("pallas_call") == 1


def test_float32_kernel():
    c = codegen.c_function(_f, X0.astype(jnp.float32), A0.astype(jnp.float32), gpu="interpret")
    xs = jnp.asarray(np.random.default_rng(2).normal(size=(20, 3)), jnp.float32)
    got = jax.vmap(c.gpu_call, (0, None))(xs, A0.astype(jnp.float32))
    ref = _flat_ref(xs, A0.astype(jnp.float32))
    for a, b in zip(got, ref):
        assert a.dtype == b.dtype
        np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=2e-6, atol=2e-6)


def test_triton_lowering_for_cuda_without_a_gpu():
    pytest.importorskip("jax._src.lib.triton", reason="this jaxlib has no Triton dialect")
    c = codegen.c_function(_f, X0, A0, gpu="pallas")
    exp = c.cuda_export(1000)
    with pytest.raises(ValueError, match="of must be"):
        c.cuda_export(1000, of="gpu")
    txt = exp.mlir_module()
    assert txt.count("__gpu$xla.gpu.triton") == 1
    assert [tuple(o.shape) for o in exp.out_avals] == [
        (1000, 2),
        (1000, 3),
        (1000,),
        (1000,),
        (1000, 3),
    ]  # c, i, n, ok, y


def test_cpu_calls_keep_the_ffi_path():
    c = codegen.c_function(_f, X0, A0)
    assert c.gpu == "pallas" and c.n_ops <= codegen.PALLAS_MAX_OPS  # "auto" picks the kernel
    jaxpr = str(jax.make_jaxpr(jax.vmap(c, (0, None)))(jnp.ones((5, 3)), A0))
    assert "pallas_call" not in jaxpr  # no GPU here: the kernel branch is not even traced


def test_bad_gpu_option_is_named():
    with pytest.raises(ValueError, match="gpu must be"):
        codegen.c_function(_f, X0, A0, gpu="rocm")


def test_block_choice_spreads_small_batches():
    from jaxaero.codegen._pallas import MIN_PROGRAMS, pick_block

    assert pick_block(1 << 20) == 128  # large batches: full blocks
    assert pick_block(10_000) == 32 and -(-10_000 // 32) >= MIN_PROGRAMS // 2
    assert pick_block(5) == 16 and pick_block(40) == 32
    with pytest.raises(ValueError, match="gpu_block"):
        codegen.c_function(_f, X0, A0, gpu_block=48)


def test_cuda_kernel_builds_and_lowers_to_an_ffi_call(monkeypatch):
    """gpu="cuda": nvcc compiles the C program as a kernel with its XLA FFI handler, and a vmapped call on
    CUDA lowers to one custom call of that target (no GPU needed for either; nvcc is)."""
    if _cuda.nvcc() is None:
        pytest.skip("no nvcc on this machine")
    monkeypatch.setattr(_runtime, "_GPU_PRESENT", True)  # as on a GPU machine: build at construction
    c = codegen.c_function(_f, X0, A0, gpu="cuda")
    assert c.cuda_path and c._cuda_target and c.nvcc_s >= 0.0
    txt = c.cuda_export(1000, of="call").mlir_module()
    assert txt.count(c._cuda_target) == 1 and "pallas" not in txt and "callback" not in txt
    # the CPU path of the same function is unchanged
    got = jax.jit(jax.vmap(c, (0, None)))(jnp.stack([X0, -X0]), A0)
    _assert_same(jax.tree_util.tree_leaves(got), _flat_ref(jnp.stack([X0, -X0]), A0))


def test_auto_picks_cuda_for_long_programs_and_falls_back_to_the_host_if_nvcc_fails(monkeypatch):
    """gpu="auto" on a GPU machine: programs over PALLAS_MAX_OPS go to the nvcc kernel; if that build
    fails, a warning and the host C code, never an error. A program within the limit stays a Pallas
    kernel, and without a GPU nothing changes."""
    c0 = codegen.c_function(_f, X0, A0)  # no GPU here: the host path, as before
    assert c0.gpu in ("pallas", "callback") and c0._cuda_target is None
    monkeypatch.setattr(_runtime, "_GPU_PRESENT", True)
    assert codegen.c_function(_f, X0, A0).gpu == "pallas"  # short: Pallas, as before
    monkeypatch.setattr(_runtime, "PALLAS_MAX_OPS", 1)  # make _f a "long" program
    monkeypatch.setattr(_runtime, "_cuda_available", lambda: True)

    def broken(*a, **k):
        raise RuntimeError("nvcc failed:\nsimulated")

    monkeypatch.setattr(_cuda, "build", broken)
    with pytest.warns(UserWarning, match="CUDA kernel could not be built"):
        c = codegen.c_function(_f, X0, A0)
    assert c.gpu == "callback" and c._cuda_target is None
    got = jax.jit(jax.vmap(c, (0, None)))(jnp.stack([X0, -X0]), A0)
    _assert_same(jax.tree_util.tree_leaves(got), _flat_ref(jnp.stack([X0, -X0]), A0))
    with pytest.raises(codegen.CodegenError, match="simulated"):  # asked for by name: the error stands
        codegen.c_function(_f, X0, A0, gpu="cuda")
    monkeypatch.undo()
    if _cuda.nvcc() is not None and _build.ffi_include() is not None:
        monkeypatch.setattr(_runtime, "_GPU_PRESENT", True)
        monkeypatch.setattr(_runtime, "PALLAS_MAX_OPS", 1)
        c = codegen.c_function(_f, X0, A0)  # nvcc works here: the kernel is built
        assert c.gpu == "cuda" and c._cuda_target
