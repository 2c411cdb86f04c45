"""Tests of :mod:`jaxaero.jaxpr`: folded/simplified graphs equal the originals and are smaller."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.experimental import jet

import jaxaero.jaxpr as C
from jaxaero.jaxpr import _simplify, compact, count_eqns


def _close(a, b, rtol=1e-12):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    np.testing.assert_allclose(a, b, rtol=0, atol=rtol * scale)


def _check(fun, *args, max_eqns=None):
    """compact(fun) == fun on args and on random args of the same shape; returns (before, after) counts."""
    g = compact(fun, *args)
    assert g is not fun, "compact fell back to the original function"
    rng = np.random.default_rng(1)
    for trial in range(3):
        xs = args if trial == 0 else [jnp.asarray(rng.normal(size=np.shape(a))) for a in args]
        jax.tree_util.tree_map(_close, g(*xs), fun(*xs))
    before, after = count_eqns(fun, *args), count_eqns(g, *args)
    if max_eqns is not None:
        assert after <= max_eqns, (before, after)
    return before, after


X = jnp.array([0.3, -1.2, 2.5])


@pytest.mark.parametrize(
    "name, fun, bound",
    [
        ("mul0", lambda x: x * jnp.zeros(3) + jnp.sin(x), 1),
        ("mul1", lambda x: jnp.ones(3) * x * 1.0 + 0.0, 0),
        ("add0 sub0", lambda x: (x + jnp.zeros(3)) - jnp.zeros_like(x), 0),
        ("0 - x", lambda x: jnp.zeros(3) - x, 1),
        ("neg0 neg neg", lambda x: -jnp.zeros(3) + -(-x), 0),
        ("div", lambda x: jnp.zeros(3) / x + x / 1.0, 0),
        ("dot zero", lambda x: jnp.dot(jnp.zeros((3, 3)), x) + jnp.cos(x), 1),
        ("dot_general zero rhs", lambda x: jnp.outer(x, jnp.zeros(2)).sum(0), 0),
        ("all-constant folding", lambda x: x + jnp.exp(jnp.arange(3.0)) * jnp.cos(jnp.ones(3)), 1),
        ("structural zero", lambda x: x + jnp.concatenate([jnp.zeros(2), jnp.zeros(4)])[1:4].reshape(3, 1)[:, 0].T, 0),
        ("select const pred", lambda x: jnp.where(jnp.ones(3) > 0, x, jnp.sin(x)), 0),
        ("select same", lambda x: jax.lax.select(x > 0, jnp.sin(x), jnp.sin(x)), 1),
        ("slice(concat)", lambda x: jnp.concatenate([jnp.sin(x), jnp.cos(x), jnp.tan(x)])[3:5], 2),
        ("slice(slice)", lambda x: jnp.sin(jnp.concatenate([x, x]))[1:5][1:3], 3),
        ("squeeze(slice(concat))", lambda x: jnp.concatenate([jnp.sin(x), jnp.cos(x)])[4], 3),
        ("reshape(reshape)", lambda x: jnp.sin(x).reshape(3, 1).reshape(1, 3), 2),
        (
            "concat of covering slices",
            lambda x: jnp.sin(jnp.concatenate([jnp.sin(x[0:1]), jnp.sin(x)[1:3]])) + jnp.concatenate([x[0:2], x[2:3]]),
            7,
        ),
        ("integer_pow 1", lambda x: jax.lax.integer_pow(x, 1) + x**2, 2),
        ("nested jit", lambda x: jax.jit(lambda y: y * 0.0 + jnp.sin(y))(x) + jax.jit(lambda y: jnp.sin(y))(x), 2),
    ],
)
def test_rewrite_exact_and_smaller(name, fun, bound):
    before, after = _check(fun, X, max_eqns=bound)
    assert after <= before


def test_constant_outputs_and_pytrees():
    fun = lambda x, y: {"a": jnp.zeros(3) * x, "b": (x + y, jnp.ones((2, 2)) * 2.0)}
    g = compact(fun, X, X)
    out, ref = g(X, 2 * X), fun(X, 2 * X)
    assert jax.tree_util.tree_structure(out) == jax.tree_util.tree_structure(ref)
    jax.tree_util.tree_map(_close, out, ref)
    # and the compacted function still jits, vmaps and differentiates
    jax.tree_util.tree_map(_close, jax.jit(g)(X, X), fun(X, X))
    _close(jax.vmap(lambda a: g(a, a)["b"][0])(jnp.stack([X, 2 * X])), jnp.stack([2 * X, 4 * X]))
    _close(jax.grad(lambda a: g(a, a)["b"][0].sum())(X), 2 * jnp.ones(3))


def test_taylor_mode_zero_series_folded():
    """A jet with explicit zero higher coefficients shrinks a lot and stays exact."""
    fun = lambda x: jet.jet(lambda y: jnp.sin(y) * jnp.exp(y), (x,), ([x, jnp.zeros(3), jnp.zeros(3), jnp.zeros(3)],))
    before, after = _check(fun, X)
    assert after < 0.6 * before, (before, after)


def test_a_failing_rewrite_warns_once_and_runs_unsimplified(monkeypatch):
    """A rewrite failure is reported (once per function and error) and the trace runs unsimplified;
    an error that is not a rewrite failure propagates."""
    fun = lambda x: jnp.sin(x) * 0.0

    def broken(*a, **k):
        raise TypeError("unexpected parameter layout")

    monkeypatch.setattr(_simplify, "simplify_jaxpr", broken)
    monkeypatch.setattr(_simplify, "_WARNED", set())
    with pytest.warns(C.SimplifyWarning, match="unexpected parameter layout"):
        g = compact(fun, X)
    _close(g(X), fun(X))
    assert count_eqns(g, X) == count_eqns(fun, X)  # unsimplified
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        compact(fun, X)  # the same failure again: no second warning

    def bug(*a, **k):
        raise RuntimeError("a simplifier bug")

    monkeypatch.setattr(_simplify, "simplify_jaxpr", bug)
    with pytest.raises(RuntimeError, match="simplifier bug"):
        compact(fun, X)


def test_numpy_interpreter_equals_jax():
    """``.numpy`` (the NumPy interpreter of the simplified jaxpr) equals the JAX evaluation."""
    fun = lambda x, A: (jnp.tanh(A @ x) * jnp.exp(-x) + jnp.where(x > 0, x, -x) ** 3, jnp.prod(x) + jnp.max(A))
    A = jnp.asarray(np.random.default_rng(4).normal(size=(3, 3)))
    g = compact(fun, X, A)
    got, want = g.numpy(np.asarray(X), np.asarray(A)), fun(X, A)
    assert len(got) == len(want) == 2
    for a, b in zip(got, want):
        assert isinstance(a, np.ndarray) or np.isscalar(a)  # NumPy, not a JAX array
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-14 * max(1.0, float(np.max(np.abs(b)))))


# ----------------------------------------------------------------------------------------------
# the slung-load QSF series (the graph this module exists for)


@pytest.fixture(scope="module")
def sls_qsf():
    from jaxaero.control import qsfa as Q
    from jaxaero.models import sls

    p = dataclasses.replace(sls.SLSParams.table_3_1(), m_C=0.0)
    f = lambda x: sls.full_vector_fields(x, p)[0]
    g = lambda x: sls.full_vector_fields(x, p)[1]
    h = lambda x: jnp.concatenate([x[0:3], x[7:8]])

    def make():
        return Q.QuasiStaticFeedback(
            f, g, h, Q.QSFAStructure((), (), 0, np.eye(4), 1e-9), [2, 3], [0, 1], [2, 2, 2, 2], [4, 4], [0, 1]
        )

    return Q, make


def test_sls_lin_series_compacted_equals_the_plain_trace(sls_qsf, monkeypatch):
    """Order-2 SLS linearised series: the compacted trace == the plain trace (1e-12), far fewer eqns."""
    Q, make = sls_qsf
    rng = np.random.default_rng(0)
    x0 = jnp.zeros(16) + 0.01
    V0 = jnp.zeros((2, 1)) + 0.1
    pts = [(x0, V0)] + [
        (x0 + 0.3 * jnp.asarray(rng.normal(size=16)), jnp.asarray(rng.normal(size=(2, 1)))) for _ in range(1)
    ]

    def compiled_and_count(fun):
        """One trace of ``fun`` (the compaction runs at trace time) for both the equation count (that of
        ``count_eqns``: the top-level jaxpr) and the compiled program (fast options: large graphs)."""
        traced = jax.jit(fun).trace(x0, V0)
        return traced.lower().compile(), len(traced.jaxpr.jaxpr.eqns)

    qs = make()
    f_jit, n_folded = compiled_and_count(lambda a, b: qs.lin_series(a, b, 2))
    folded = [f_jit(a, b) for a, b in pts]

    monkeypatch.setattr(Q, "compact", lambda fun, *a: fun)
    qs0 = make()
    # the plain trace (~30k eqns) is evaluated by the NumPy interpreter, an evaluator independent of XLA's
    # (tested against JAX above), in a fraction of the time XLA takes to compile that graph
    plain_trace = jax.jit(lambda a, b: qs0.lin_series(a, b, 2)).trace(x0, V0).jaxpr
    n_plain = len(plain_trace.jaxpr.eqns)
    tree = jax.tree_util.tree_structure(folded[0])
    plain = [
        jax.tree_util.tree_unflatten(tree, C.eval_jaxpr_numpy(plain_trace.jaxpr, plain_trace.consts, a, b))
        for a, b in pts
    ]
    for (Y, dY), (Y0, dY0) in zip(folded, plain):
        _close(Y, Y0)
        _close(dY, dY0)
    assert n_folded < 4000 and n_folded < 0.3 * n_plain, (n_folded, n_plain)


def test_primitive_table_numpy_equals_lax():
    """Every entry of the shared elementwise table: its NumPy function equals its lax function (the
    simplifier's and the C DAG's constant folding agree with what the GPU kernel and XLA compute)."""
    rng = np.random.default_rng(7)
    a = rng.uniform(0.1, 0.9, size=64)  # inside every domain (asin, acos, log, sqrt, ...)
    b = rng.uniform(0.1, 0.9, size=64)
    for name, e in C.ELEMENTWISE.items():
        if name in ("and", "or", "not"):
            x, y = rng.integers(-9, 9, size=64), rng.integers(-9, 9, size=64)
            args = (x,) if e.arity == 1 else (x, y)
            np.testing.assert_array_equal(
                e.numpy(*args), np.asarray(e.lax(*[jnp.asarray(v) for v in args])), err_msg=name
            )
            continue
        args = (a,) if e.arity == 1 else (a, b)
        ref = np.asarray(e.lax(*[jnp.asarray(v) for v in args]))
        got = np.asarray(e.numpy(*args))
        assert got.dtype == ref.dtype, name
        np.testing.assert_allclose(got, ref, rtol=1e-14, atol=0, err_msg=name)
    assert C.UNARY | C.BINARY == set(C.ELEMENTWISE) and not (C.UNARY & C.BINARY)
