"""jaxaero.codegen.export_c: the exported C99 compiles under strict flags, links with -lm alone, and gives the
JAX function's values (float64 to 1e-12 relative, float32 to 1e-5) on a few hundred random inputs, for a
user-defined function and for every kind of `jaxaero export`.

Skipped only where the machine has no C compiler (CI has gcc); the skip says so.
"""

import argparse
import ctypes
import shutil
import subprocess

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import __version__, codegen
from jaxaero import export_cli as cli
from jaxaero.codegen.export import STRICT_CFLAGS, example_main

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on this machine")
N_SAMPLES = 300
TOL = {"float64": 1e-12, "float32": 1e-5}


def _compile(ex, tmp_path, main_src=None):
    """Compile with the strict flags (errors on any warning); link a shared library and, given
    ``main_src``, a program, both with -lm alone. Returns the loaded function."""
    obj = tmp_path / f"{ex.name}.o"
    r = subprocess.run(
        [CC, *STRICT_CFLAGS, "-fPIC", "-c", str(ex.source), "-o", str(obj)], capture_output=True, text=True, check=False
    )
    assert r.returncode == 0, r.stderr[-3000:]
    so = tmp_path / f"lib{ex.name}.so"
    subprocess.run([CC, "-shared", str(obj), "-o", str(so), "-lm"], check=True)
    if main_src is not None:
        main = tmp_path / "example_main.c"
        main.write_text(main_src)
        exe = tmp_path / "example"
        r = subprocess.run(
            [CC, *STRICT_CFLAGS, f"-I{ex.header.parent}", str(main), str(obj), "-lm", "-o", str(exe)],
            capture_output=True,
            text=True,
            check=False,
        )
        assert r.returncode == 0, r.stderr[-3000:]
        run = subprocess.run([str(exe)], capture_output=True, text=True, check=True)
        assert len(run.stdout.splitlines()) == sum(a.size for a in ex.outputs)
    fn = getattr(ctypes.CDLL(str(so)), ex.name)
    fn.restype = None
    fn.argtypes = [ctypes.c_void_p] * (len(ex.inputs) + len(ex.outputs))
    return fn


def _call(cfn, ex, leaves, dt):
    """The C function on one sample: flat input leaves -> flat output leaves."""
    ins = [np.ascontiguousarray(np.asarray(a, dt).reshape(-1)) for a in leaves]
    outs = [np.empty(a.size, dt) for a in ex.outputs]
    cfn(*[a.ctypes.data for a in ins + outs])
    return [o.reshape(a.shape) for o, a in zip(outs, ex.outputs)]


def _check(fn, example_args, sample, tmp_path, dtype, name, **kw):
    """Export, compile, and compare with ``fn`` (in ``dtype``) on ``N_SAMPLES`` inputs from ``sample(rng)``."""
    dt = np.dtype(dtype)
    ex = codegen.export_c(fn, *example_args, name=name, out_dir=tmp_path, dtype=dtype, **kw)
    cfn = _compile(ex, tmp_path, example_main(ex, *example_args))
    rng = np.random.default_rng(0)
    samples = [jax.tree_util.tree_map(lambda a: np.asarray(a, dt), sample(rng)) for _ in range(N_SAMPLES)]
    batch = jax.tree_util.tree_map(lambda *a: np.stack(a), *samples)
    ref = jax.tree_util.tree_leaves(
        jax.jit(jax.vmap(lambda *a: jax.tree_util.tree_map(lambda o: jnp.asarray(o).astype(dt), fn(*a))))(*batch)
    )
    got = [_call(cfn, ex, jax.tree_util.tree_leaves(s), dt) for s in samples]
    assert len(ref) == len(ex.outputs)
    for k, (r, a) in enumerate(zip(ref, ex.outputs)):
        g = np.stack([x[k] for x in got])
        r = np.asarray(r).reshape(g.shape)
        assert np.all(np.isfinite(r)), a.name
        scale = max(1.0, float(np.max(np.abs(r))))
        np.testing.assert_allclose(g, r, rtol=TOL[dtype], atol=TOL[dtype] * scale, err_msg=f"{name}: {a.name}")
    return ex


def _user_fn(x, p):
    A = (jnp.arange(9.0).reshape(3, 3) / 7).astype(x.dtype)
    y = A @ jnp.sin(x) + jnp.maximum(x, 0.1) ** 3 - jnp.clip(x, -0.2, 0.2) / (1.0 + x * x)
    return {
        "y": y * p["gain"],
        "n": jnp.sqrt(jnp.sum(y * y)) + jnp.arctan2(x[0], p["k"][0]),
        "pos": (x > 0).astype(jnp.int32),
        "ok": jnp.all(jnp.isfinite(y)),
    }


def _user_sample(rng):
    return rng.normal(size=3), {"gain": rng.uniform(0.5, 2.0, size=3), "k": rng.uniform(0.5, 2.0, size=(1,))}


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_user_function_matches_jax_and_the_header_documents_it(tmp_path, dtype):
    args = (jnp.zeros(3), {"gain": jnp.ones(3), "k": jnp.ones(1)})
    ex = _check(_user_fn, args, _user_sample, tmp_path, dtype, "user_fn", description="a test function */ with text")
    assert [a.name for a in ex.inputs] == ["x", "p_gain", "p_k"]  # flatten order, dict keys sorted
    assert [a.name for a in ex.outputs] == ["n", "ok", "pos", "y"]
    assert [a.shape for a in ex.outputs] == [(), (), (3,), (3,)]
    h = ex.header.read_text()
    c = ex.source.read_text()
    assert f"jaxaero {__version__}" in h and f"{ex.n_ops} scalar operations" in h and "a test function" in h
    ctype = "double" if dtype == "float64" else "float"
    assert f"void user_fn(const {ctype} *x, const {ctype} *p_gain, const {ctype} *p_k, {ctype} *n," in h
    assert ("double" in c) == (dtype == "float64")  # float stays float
    assert "malloc" not in c and "static" not in c  # no allocation, no state


def test_export_refuses_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="dtype"):
        codegen.export_c(jnp.sin, jnp.zeros(2), name="f", out_dir=tmp_path, dtype="float16")
    with pytest.raises(ValueError, match="name"):
        codegen.export_c(jnp.sin, jnp.zeros(2), name="my-fn", out_dir=tmp_path)
    with jax.enable_x64(False), pytest.raises(ValueError, match="jax_enable_x64"):
        codegen.export_c(jnp.sin, jnp.zeros(2), name="f", out_dir=tmp_path, dtype="float64")
    with pytest.raises(codegen.CodegenError, match="'scan'|'while'"):
        codegen.export_c(
            lambda x: jax.lax.fori_loop(0, 3, lambda i, c: c * 2.0, x), jnp.zeros(2), name="f", out_dir=tmp_path
        )


def test_same_generator_as_the_in_process_library(tmp_path):
    """The exported body is the in-process library's per-call function, with other pointer names."""
    x = jnp.array([0.3, -0.2, 0.5])
    ex = codegen.export_c(lambda x: jnp.tanh(x) * jnp.exp(x[::-1]), x, name="same", out_dir=tmp_path)
    lib = codegen.c_function(lambda x: jnp.tanh(x) * jnp.exp(x[::-1]), x, name="same")
    assert ex.n_ops == lib.n_ops

    def body(text, marker):
        seg = text.split(marker, 1)[1].split("\n}", 1)[0]
        return [ln for ln in seg.splitlines()[1:] if ln.startswith("  const")]

    lib_body = [ln.replace("in0[", "x[") for ln in body(lib.source, "static void same_one(")]
    assert body(ex.source.read_text(), "void same(") == lib_body


def _args(kind, **kw):
    base = dict(kind=kind, params=None, no_drag=False, control_dt=0.001, run=None, dtype="float64")
    base.update(kw)
    return argparse.Namespace(**base)


def _hover_sls(rng, n=16, scale=0.05):
    x = scale * rng.normal(size=n)
    return x


def _state_and_reference(n, yd_shape, cols, scale, x_scale=0.05):
    """A sampler of ``(x (n,) near hover, yd)``: the reference derivatives ``yd`` zero but their first ``cols``
    columns (``scale`` times normal samples)."""

    def sample(rng):
        yd = np.zeros(yd_shape)
        yd[:, :cols] = scale * rng.normal(size=(yd_shape[0], cols))
        return _hover_sls(rng, n, x_scale), yd

    return sample


@pytest.mark.parametrize("dtype", ["float64", "float32"])
@pytest.mark.parametrize(
    "kind, name, n, yd_shape, cols, scale",
    [("gc", "gc", 16, (4, 7), 3, 0.3), ("qsf-outer", "qsf_outer", 10, (3, 5), 2, 0.2)],
)
def test_export_stateless_law(tmp_path, dtype, kind, name, n, yd_shape, cols, scale):
    """The geometric controller and the outer-loop QSF (no integral action in Chapter 4)."""
    fn, ex_args, names, desc = cli.build(_args(kind))
    sample = _state_and_reference(n, yd_shape, cols, scale)
    ex = _check(fn, ex_args, sample, tmp_path, dtype, name, description=desc, arg_names=names)
    # the C signature is the JAX one: the state and the reference derivatives in, the input out, no state
    assert [tuple(a.shape) for a in ex.inputs] == [(n,), yd_shape]
    assert len(ex.outputs) >= 1 and ex.n_ops > 0
    assert not any(a.name.endswith("_next") for a in ex.outputs)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_export_iandi_with_its_estimate_as_state(tmp_path, dtype):
    fn, ex_args, names, desc = cli.build(_args("iandi", control_dt=0.002))

    def sample(rng):
        return (
            rng.normal(size=3),
            rng.normal(size=3),
            rng.uniform(0, 10, size=1),
            rng.normal(size=2),
            rng.normal(size=(2, 3)),
        )

    ex = _check(fn, ex_args, sample, tmp_path, dtype, "iandi", description=desc, arg_names=names)
    assert [a.name for a in ex.inputs] == ["p_E", "v_E", "lam", "A_hat", "ref"]
    assert "A_hat_next" in [a.name for a in ex.outputs]


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_export_full_qsf_with_its_integrators_as_state(tmp_path, dtype):
    fn, ex_args, names, desc = cli.build(_args("qsf-full"))
    state_and_reference = _state_and_reference(16, (4, 7), 2, 0.1, x_scale=0.02)

    def sample(rng):
        return (*state_and_reference(rng), 0.05 * rng.normal(size=4))

    ex = _check(fn, ex_args, sample, tmp_path, dtype, "qsf_full", description=desc, arg_names=names)
    assert [a.name for a in ex.inputs] == ["x", "yd", "sigma"]
    assert [a.name for a in ex.outputs] == ["sigma_next", "singular", "u"]
    assert ex.n_ops > 5000 and "K_sigma" in ex.header.read_text()


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from jaxaero.cli import main

    out = tmp_path_factory.mktemp("ppo") / "run"
    assert main(["train", "--preset", "tiny", "--iterations", "1", "--no-progress", "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_export_ppo_policy(tmp_path, tiny_run, dtype):
    fn, ex_args, names, desc = cli.build(_args("ppo", run=str(tiny_run), dtype=dtype))
    _check(
        fn, ex_args, lambda rng: (rng.normal(size=12),), tmp_path, dtype, "policy", description=desc, arg_names=names
    )
    if dtype == "float32":  # the float32 export is the policy jaxaero.rl.load_policy returns
        from jaxaero.rl import load_policy

        s = jnp.asarray(np.random.default_rng(3).normal(size=(8, 12)), jnp.float32)
        np.testing.assert_array_equal(jax.vmap(fn)(s), jax.vmap(load_policy(tiny_run))(s))


def _export_main(argv):
    """``jaxaero export ...`` through the subcommand's own ``register`` (the command's parser pattern)."""
    parser = argparse.ArgumentParser(prog="jaxaero")
    cli.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli_help_has_an_example(capsys):
    with pytest.raises(SystemExit):
        _export_main(["export", "--help"])
    assert "jaxaero export qsf-full --out" in capsys.readouterr().out


def test_cli_writes_the_pair_and_an_example_main(tmp_path):
    out = tmp_path / "gc"
    assert _export_main(["export", "gc", "--out", str(out), "--name", "gc_law"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["example_main.c", "gc_law.c", "gc_law.h"]
    exe = tmp_path / "example"
    r = subprocess.run(
        [CC, *STRICT_CFLAGS, str(out / "example_main.c"), str(out / "gc_law.c"), "-lm", "-o", str(exe)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    lines = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.splitlines()
    u = [float(ln.split("=")[1]) for ln in lines if ln.startswith("u[")]
    fn, ex_args, _, _ = cli.build(_args("gc"))
    np.testing.assert_allclose(u, fn(*ex_args)["u"], rtol=1e-12)
