"""The QSFs evaluated by generated C (TrackingQSF.compiled): the same controller as the XLA evaluation.

Also the unrolled pivoted solve that replaced LAPACK inside TrackingQSF.info (so the whole info graph
can become C)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import codegen
from jaxaero.control import qsf
from jaxaero.models import sls
from jaxaero.thesis import ch3

needs_cc = pytest.mark.skipif(not codegen.compiler_available(), reason="no C compiler on this machine")


def test_small_solve_det_equals_lapack_and_pivots():
    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 4, 6):
        for _ in range(20):
            A = rng.normal(size=(n, n))
            if n > 1:
                A[0, 0] = 1e-14  # forces a row exchange at the first column
            b = rng.normal(size=n)
            x, det = qsf.small_solve_det(jnp.asarray(A), jnp.asarray(b))
            np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-9, atol=1e-11)
            np.testing.assert_allclose(det, np.linalg.det(A), rtol=1e-11, atol=1e-14)
    # differentiable (jvp == finite differences)
    A = jnp.asarray(rng.normal(size=(4, 4)))
    b = jnp.asarray(rng.normal(size=4))
    dA = jnp.asarray(rng.normal(size=(4, 4)))
    _, t = jax.jvp(lambda A: qsf.small_solve_det(A, b)[0], (A,), (dA,))
    h = 1e-6
    fd = (np.linalg.solve(A + h * dA, b) - np.linalg.solve(A - h * dA, b)) / (2 * h)
    np.testing.assert_allclose(t, fd, rtol=1e-6, atol=1e-8)


@pytest.fixture(scope="module")
def full_c():
    p = sls.SLSParams.table_3_1()
    ks = qsf.sls_full_lqr_integral_gain()
    ctrl = qsf.full_system_qsf(p, *ks)
    return ctrl, ctrl.compiled()


@needs_cc
def test_full_qsf_in_c_equals_xla(full_c):
    ctrl, cc = full_c
    assert cc._cfun.n_ops < 20000 and cc._cfun.ffi in (True, False)
    rng = np.random.default_rng(1)
    X = rng.normal(size=(32, 16)) * 0.3
    Y = rng.normal(size=(32, 4, 7))
    S = rng.normal(size=(32, 4)) * 0.1
    a = jax.jit(jax.vmap(cc.info))(X, Y, S)
    b = jax.jit(jax.vmap(ctrl.info))(X, Y, S)  # the XLA reference (13 -> 4.5 s of compile)
    scale = np.abs(np.asarray(b.u)).max()
    np.testing.assert_allclose(a.u, b.u, rtol=1e-11, atol=1e-11 * scale)
    np.testing.assert_allclose(a.z, b.z, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.v, b.v, rtol=1e-11, atol=1e-11 * np.abs(np.asarray(b.v)).max())
    np.testing.assert_array_equal(a.singular, b.singular)
    # the program the GPU kernel runs (jaxaero.codegen._pallas), evaluated here op by op on (N,) rows (XLA:CPU
    # would take minutes to fuse 8k rows), equals the same reference; and it lowers to one Triton kernel
    # for CUDA (no GPU needed for the lowering)
    from jaxaero.codegen import _pallas

    cf = cc._cfun
    # 8k operations: too long for Triton to compile in reasonable time, so GPUs default to the host C code
    assert cf.n_ops > codegen.PALLAS_MAX_OPS and cf.gpu == "callback"
    rows = _pallas.batched_kernel(*cf._graph, cf._in_specs, cf._out_specs, mode="xla")
    with jax.disable_jit():
        got = rows(jnp.asarray(X), jnp.asarray(Y), jnp.asarray(S))
    for g_, r_ in zip(got, jax.tree_util.tree_leaves(b)):
        r_ = np.asarray(r_)
        assert g_.dtype == r_.dtype and g_.shape == r_.shape
        sc = max(1.0, float(np.abs(r_).max())) if r_.dtype != bool else 1.0
        np.testing.assert_allclose(np.asarray(g_, float), r_.astype(float), rtol=1e-10, atol=1e-11 * sc)
    assert cf.cuda_export(4096).mlir_module().count("__gpu$xla.gpu.triton") == 1
    # host evaluation (no JAX dispatch) and the eager single call agree with the jitted batch
    h = cc._cfun.numpy(X, Y, S)
    np.testing.assert_array_equal(h.u, np.asarray(a.u))
    np.testing.assert_allclose(cc(X[0], Y[0], S[0]), b.u[0], rtol=1e-11, atol=1e-11 * scale)
    # derivatives come from the JAX graph (custom_jvp): a forward-mode directional derivative of the
    # compiled controller against central differences of its C values
    dx = jnp.asarray(rng.normal(size=16))
    _, t = jax.jvp(lambda x: cc(x, Y[0], S[0]), (jnp.asarray(X[0]),), (dx,))
    h = 1e-6
    fd = (
        cc._cfun.numpy(X[0] + h * np.asarray(dx), Y[0], S[0]).u
        - cc._cfun.numpy(X[0] - h * np.asarray(dx), Y[0], S[0]).u
    ) / (2 * h)
    np.testing.assert_allclose(t, fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


@needs_cc
def test_singular_points_flagged_in_c(full_c):
    ctrl, cc = full_c
    x = jnp.zeros(16).at[sls.FULL.beta].set(jnp.pi / 2)  # c_beta = 0: outside the QSF domain
    out = cc.info(x, jnp.zeros((4, 7)))
    assert bool(out.singular) and bool(jnp.all(jnp.isfinite(out.u)))
    np.testing.assert_allclose(out.u, ctrl.u_nominal)
    x = jnp.zeros(16).at[sls.FULL.v_L].set(jnp.array([0.0, 0.0, 0.0]))
    yd = jnp.zeros((4, 7)).at[2, 2].set(-9.81)  # reference: load in free fall (3.51d)
    a, b = cc.info(x, yd), ctrl.info(x, yd)
    assert bool(a.singular) == bool(b.singular)


@needs_cc
def test_outer_loop_qsf_in_c_equals_xla():
    p = sls.SLSParams.table_4_1()
    ctrl = qsf.outer_loop_qsf(p, qsf.sls_outer_lqr_gain())
    cc = ctrl.compiled()
    rng = np.random.default_rng(2)
    X = rng.normal(size=(16, 10)) * 0.2
    Y = rng.normal(size=(16, 3, 5)) * 0.5
    a, b = jax.vmap(cc)(X, Y), jax.jit(jax.vmap(ctrl))(X, Y)  # (eager, b took 300 op-by-op compiles)
    np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-11 * np.abs(np.asarray(b)).max())


@needs_cc
def test_c_closed_loop_matches_lti_prediction():
    """The exactness check with the generated C in every RK4 stage (float64, 1 ms)."""
    p = sls.SLSParams.table_3_1()
    ctrl = qsf.full_system_qsf(p, qsf.sls_full_lqr_gain()).compiled()
    scn = ch3.stabilization((2.0, 2.0, 2.0), t_final=1.0)
    _, z, _, err = ch3.lti_check(ctrl, scn, t_final=1.0, dt=1e-3, n_save=10)
    assert np.abs(z[0]).max() > 0.1
    assert err <= 1e-6, err


def test_compiled_needs_concrete_gain():
    p = sls.SLSParams.table_3_1()
    K = qsf.sls_full_lqr_gain()

    def f(K):
        return qsf.full_system_qsf(p, K).compiled()

    with pytest.raises(ValueError, match="concrete"):
        jax.jit(f)(K)


@needs_cc
def test_qsf_closed_loop_in_c_equals_xla():
    """The figure-8 (3.52) loop three ways: XLA, the C QSF inside the XLA loop, the whole period in C."""
    from jaxaero import sim

    scn = ch3.tracking(False, t_final=0.5)
    q = ch3.make_qsf(scn, "QSF_0")
    f = ch3.plant(scn)
    x0 = jnp.asarray(scn.x0)

    def run(ctrl, backend):
        c = ctrl.controller(scn.reference, scn.control_dt)
        return jax.jit(lambda x0: sim.simulate(f, c, x0, 0.5, scn.dt, control_dt=scn.control_dt, backend=backend))(x0)

    a, b, c = run(q, "xla"), run(q.compiled(), "xla"), run(q, "c")
    assert float(jnp.abs(a.x[-1] - a.x[0]).max()) > 1e-2
    for other in (b, c):
        np.testing.assert_allclose(other.x, a.x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(other.u, a.u, rtol=1e-11, atol=1e-10)
        np.testing.assert_array_equal(other.aux.singular, a.aux.singular)
