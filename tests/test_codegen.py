"""jaxaero.codegen: C generated from a trace agrees with XLA, under jit/vmap/scan, with JAX's derivatives.

Skipped only where the machine has no C compiler (CI has gcc); the skip says so.
"""

import os
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import codegen

pytestmark = pytest.mark.skipif(not codegen.compiler_available(), reason="no C compiler on this machine")


def _f(x, A):
    y = A @ jnp.sin(x) + jnp.maximum(x, 0.1) ** 3 - jnp.clip(x, -0.2, 0.2) / (1.0 + x * x)
    z = jnp.where(x > 0, jnp.exp(-x), jnp.cos(x) ** -2) + jnp.arctan2(x, 1.0 + x[::-1]) + jnp.sign(x)
    return {
        "y": y,
        "n": jnp.sqrt(jnp.sum(y * y)) + jnp.prod(z),
        "ok": jnp.all(jnp.isfinite(y)) & (y[0] > -1),
        "i": (x > 0).astype(jnp.int32),
    }


@pytest.fixture(scope="module")
def cf():
    x = jnp.array([0.3, -0.2, 0.5])
    A = jnp.arange(9.0).reshape(3, 3) / 7
    return codegen.c_function(_f, x, A), x, A


def test_values_and_dtypes_equal_xla(cf):
    c, x, A = cf
    rng = np.random.default_rng(0)
    for _ in range(5):
        xs = jnp.asarray(rng.normal(size=3))
        a, b = c.numpy(xs, A), _f(xs, A)
        for k in b:
            assert np.asarray(a[k]).dtype == np.asarray(b[k]).dtype, k
            np.testing.assert_allclose(a[k], b[k], rtol=1e-14, atol=1e-14, err_msg=k)


def test_jit_vmap_scan_and_loop_agree(cf):
    c, x, A = cf
    X = jax.random.normal(jax.random.PRNGKey(0), (7, 3))
    loop = np.stack([np.asarray(_f(xi, A)["y"]) for xi in X])
    np.testing.assert_allclose(jax.vmap(c, (0, None))(X, A)["y"], loop, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(jax.jit(jax.vmap(c, (0, None)))(X, A)["y"], loop, rtol=1e-14, atol=1e-15)
    # nested vmap and a batch of matrices too
    XX = X.reshape(7, 1, 3)
    AA = jnp.broadcast_to(A, (7, 1, 3, 3))
    np.testing.assert_allclose(jax.vmap(jax.vmap(c))(XX, AA)["y"][:, 0], loop, rtol=1e-14, atol=1e-15)

    def body(carry, _):
        y = c(carry, A)["y"]
        return 0.5 * jnp.tanh(y), y

    _, ys = jax.lax.scan(body, x, None, length=5)
    _, ys_ref = jax.lax.scan(lambda cr, _: (0.5 * jnp.tanh(_f(cr, A)["y"]), _f(cr, A)["y"]), x, None, length=5)
    np.testing.assert_allclose(ys, ys_ref, rtol=1e-13, atol=1e-14)
    # the host evaluation with a leading batch equals the per-point one
    np.testing.assert_allclose(c.numpy(np.asarray(X), np.asarray(A))["y"], loop, rtol=1e-14, atol=1e-15)


def test_gradients_are_the_jax_graphs(cf):
    c, x, A = cf
    g = jax.grad(lambda x: c(x, A)["n"])(x)
    g_ref = jax.grad(lambda x: _f(x, A)["n"])(x)
    np.testing.assert_allclose(g, g_ref, rtol=1e-13)
    h = 1e-6
    fd = np.array(
        [(float(c.numpy(x + h * e, A)["n"]) - float(c.numpy(x - h * e, A)["n"])) / (2 * h) for e in np.eye(3)]
    )
    np.testing.assert_allclose(g, fd, rtol=1e-6)


def test_float32_and_folding():
    def f(x):
        z = jnp.zeros(4, x.dtype)
        return (
            (z * jnp.exp(x)).sum() + 1.0 * x + 0.0 + jnp.ones(4, x.dtype) @ jnp.outer(x, jnp.eye(4, dtype=x.dtype)[0])
        )

    x = jnp.array([0.1, 0.2, 0.3, 0.4], jnp.float32)
    c = codegen.c_function(f, x)
    assert "double" not in c.source.split("_one(")[1].split("}")[0]  # float32 stays float32
    assert "exp" not in c.source  # 0 * exp(x) folded away
    np.testing.assert_allclose(c.numpy(x), f(x), rtol=1e-6)
    assert c.numpy(x).dtype == np.float32


def test_nan_semantics_match_xla():
    def f(x):
        return jnp.stack([jnp.maximum(x[0], x[1]), jnp.minimum(x[1], x[0]), jnp.sign(x[0]), jnp.abs(x[1])])

    c = codegen.c_function(f, jnp.zeros(2))
    for v in ([np.nan, 1.0], [1.0, np.nan], [-0.0, 2.0], [0.0, -3.0]):
        v = jnp.asarray(v)
        np.testing.assert_array_equal(np.asarray(c.numpy(v)), np.asarray(f(v)))


def test_unsupported_primitive_is_named():
    with pytest.raises(codegen.CodegenError, match="'scan'|'while'"):
        codegen.c_function(lambda x: jax.lax.fori_loop(0, 3, lambda i, c: c * 2.0, x), jnp.zeros(2))
    with pytest.raises(codegen.CodegenError, match="primitive"):
        codegen.c_function(lambda x: jnp.linalg.solve(jnp.eye(2) + x[:, None] * x, x), jnp.ones(2))


def test_constant_index_gather():
    def f(x):
        return x[jnp.array([2, 0, 2])] * 2.0 + x[1:][::-1][0] + jnp.take(x, jnp.array([1, 5, 3]), mode="fill")

    x = jnp.array([1.0, 2.0, 3.0, 4.0])
    c = codegen.c_function(f, x)
    np.testing.assert_array_equal(c.numpy(x), f(x))
    with pytest.raises(codegen.CodegenError, match="gather"):  # a data-dependent index is not C
        codegen.c_function(lambda x: x[jnp.argmax(x)], x)


def test_shape_errors_are_clear(cf):
    c, x, A = cf
    with pytest.raises(ValueError, match="traced shape"):
        c.numpy(np.zeros(4), A)


def test_cached_library_is_reused(cf):
    c, x, A = cf
    c2 = codegen.c_function(_f, x, A)
    assert c2.path == c.path and c2.cc_s == 0.0


def test_pure_callback_path_equals_ffi_path(cf):
    c, x, A = cf
    cb = codegen.c_function(_f, x, A, ffi=False)
    assert not cb.ffi and cb.path != c.path
    X = jax.random.normal(jax.random.PRNGKey(2), (6, 3))
    a = jax.jit(jax.vmap(cb, (0, None)))(X, A)
    b = jax.jit(jax.vmap(c, (0, None)))(X, A)
    for k in a:
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]))
    np.testing.assert_allclose(jax.grad(lambda x: cb(x, A)["n"])(x), jax.grad(lambda x: _f(x, A)["n"])(x), rtol=1e-13)


def test_unusable_cache_dir_falls_back(tmp_path, monkeypatch):
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("a file where the cache directory should be")  # makedirs fails, even for root
    monkeypatch.setenv("JAXAERO_CACHE_DIR", str(blocker))
    c = codegen.c_function(lambda x: x * 2.0, jnp.ones(2))
    assert not c.path.startswith(str(blocker))
    np.testing.assert_array_equal(c.numpy(jnp.ones(2)), [2.0, 2.0])


def _fresh_cache(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv("JAXAERO_CACHE_DIR", str(d))
    return d / "codegen"


def _g(x):
    return jnp.tanh(x) * 3.0 + x[::-1]


@pytest.mark.parametrize("damage", ["truncated library", "empty record", "corrupt record", "foreign library"])
def test_damaged_cache_entry_is_rebuilt(tmp_path, monkeypatch, damage):
    """A cache entry that is not whole is detected and rebuilt (not an error forever)."""
    d = _fresh_cache(tmp_path, monkeypatch)
    x = jnp.array([0.1, -0.4, 2.0])
    c = codegen.c_function(_g, x)
    so = c.path
    assert so.startswith(str(d)) and c.cc_s > 0

    def damage_file(path, data):  # a new file in its place: the loaded library's pages stay valid
        with open(path + ".damaged", "wb") as fh:
            fh.write(data)
        os.replace(path + ".damaged", path)

    if damage == "truncated library":
        damage_file(so, pathlib.Path(so).read_bytes()[:1000])
    elif damage == "empty record":
        damage_file(so + ".json", b"")
    elif damage == "corrupt record":
        damage_file(so + ".json", b'{"ffi": tr')
    else:
        damage_file(so, b"\x7fELF not really a library")
    c2 = codegen.c_function(_g, x)
    assert c2.path == so and c2.cc_s > 0  # rebuilt, same entry
    np.testing.assert_allclose(c2.numpy(x), _g(x), rtol=1e-14)
    c3 = codegen.c_function(_g, x)
    assert c3.cc_s == 0.0  # and whole again: reused
    assert not [p for p in os.listdir(d) if p.startswith(".")]  # no temporary left behind


_CONCURRENT = """
import sys
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
from jaxaero import codegen
def f(x):
    return jnp.sin(x) * jnp.exp(-x) + x @ x
c = codegen.c_function(f, jnp.zeros(5))
x = np.linspace(-1, 1, 5)
np.testing.assert_allclose(c.numpy(x), f(x), rtol=1e-13)
print("ok", c.path)
"""


def test_two_processes_building_one_entry(tmp_path, monkeypatch):
    """Two processes compile the same entry at the same moment: both succeed, one whole entry remains."""
    d = _fresh_cache(tmp_path, monkeypatch)
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=os.getcwd())
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _CONCURRENT], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err[-2000:]
        assert out.startswith("ok")
    paths = {out.split()[1] for out, _ in outs}
    assert len(paths) == 1
    entries = sorted(os.listdir(d))
    assert [e for e in entries if not e.startswith(".")] == [
        os.path.basename(*paths),
        os.path.basename(*paths) + ".json",
    ]
    assert not [e for e in entries if e.startswith(".")]  # no temporary left behind
