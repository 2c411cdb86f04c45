"""Test configuration: control math is tested in float64; throughput paths cast to float32 explicitly.

Every process of the suite compiles with fast XLA:CPU code generation (:func:`_suite_xla_flags`) and shares
one persistent compilation cache (:func:`_suite_compilation_cache`): the suite is compile-bound.

The tests of the reproduction layer (``tests/thesis``) and the notebooks (``tests/test_notebooks.py``) carry
the ``reproduction`` marker; the two selections split the suite (each test is in exactly one)::

    python3 -m pytest tests -q -n 2 -m "not reproduction"   # the library tests alone
    python3 -m pytest tests -q -n 2 -m reproduction         # the thesis's results and the notebooks
"""

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import pathlib  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import warnings  # noqa: E402

#: XLA:CPU compile options of the whole suite (tests compile large programs only to check their values, not
#: their speed): LLVM optimisation off and the legacy fusion emitters (as jaxaero._xla does for the studies). Code
#: generation only: the same values to rounding, in a fraction of the compile time (the full-SLS QSF vmapped:
#: 13 -> 4.5 s)
FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_cpu_use_fusion_emitters": False}
#: the same two options as XLA_FLAGS, set for every process of the suite (the notebook kernels inherit them)
FAST_XLA_FLAGS = " ".join(f"--{k}={str(v).lower()}" for k, v in FAST_COMPILE.items())
#: XLA's own defaults for the two options, for the tests that compare jaxaero's options with jax.jit's defaults
XLA_DEFAULT_CODEGEN = {"xla_backend_optimization_level": 3, "xla_cpu_use_fusion_emitters": True}


def _suite_xla_flags() -> None:
    """The suite is compile-bound (hundreds of programs, most run for milliseconds), so every process of it
    compiles with :data:`FAST_XLA_FLAGS`: the full suite on the 2-core machine 1195 -> 763 s, same 0 failures,
    the training and rollout tests no slower. Code generation only;
    ``JAXAERO_TEST_XLA_DEFAULTS=1`` runs the suite with XLA's default code generation instead, and a user's
    XLA_FLAGS come last (they win). XLA aborts the process on an unknown flag, so the flags are first tried in
    a child process once (the result travels to the xdist workers in the environment); a jaxlib without
    them runs the suite with its defaults and a warning."""
    if os.environ.get("JAXAERO_TEST_XLA_DEFAULTS") == "1":
        return
    ok = os.environ.get("_JAXAERO_TEST_FAST_XLA_FLAGS_OK")
    if ok is None:
        probe = "import jax; jax.jit(lambda x: x + 1)(1.0).block_until_ready()"
        env = dict(os.environ, XLA_FLAGS=FAST_XLA_FLAGS, JAX_PLATFORMS="cpu")
        ok = "1" if subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True).returncode == 0 else "0"
        os.environ["_JAXAERO_TEST_FAST_XLA_FLAGS_OK"] = ok
    if ok == "1":
        if FAST_XLA_FLAGS in os.environ.get("XLA_FLAGS", ""):  # an xdist worker: inherited from the controller
            return
        os.environ["XLA_FLAGS"] = " ".join(filter(None, [FAST_XLA_FLAGS, os.environ.get("XLA_FLAGS")]))
    else:
        warnings.warn(f"this jaxlib rejects XLA_FLAGS={FAST_XLA_FLAGS!r}: the suite compiles with XLA's defaults")


_suite_xla_flags()


def _suite_compilation_cache() -> None:
    """One persistent XLA compilation cache for every process of the run (the xdist workers, the notebook
    kernels, the command-line tests' child processes inherit it through the environment): a program compiled
    again, by a fresh ``jax.jit`` of the same function, by a module's fixture on the other worker or by a
    notebook that builds a test's QSF controller, is loaded instead of compiled. ``.ci/run`` names the
    directory (JAX_COMPILATION_CACHE_DIR); without one the run gets a temporary directory, removed at the end.
    Every program is cached (JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=0; JAX's default caches only those
    compiling in over 1 s, and most of the suite's compile in less); a user's value wins. Loading an
    executable gives the program XLA compiled, so no value changes."""
    if not os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        # the controller (or a run without xdist) makes the directory; the workers inherit its name
        os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxaero-tests-xla-cache-")
        _OWN_CACHE_DIR.append(os.environ["JAX_COMPILATION_CACHE_DIR"])
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")


#: the cache directory this process made (removed in :func:`pytest_unconfigure`), if any
_OWN_CACHE_DIR: list[str] = []
_suite_compilation_cache()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
# jax reads its environment when it is first imported, which a plugin may have done before this file ran
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update(
    "jax_persistent_cache_min_compile_time_secs", float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"])
)


import pytest  # noqa: E402


@pytest.fixture(scope="session")
def default_codegen_jit():
    """``default_codegen_jit(fun, **jit_kwargs)``: ``jax.jit`` with XLA's default code generation
    (:data:`XLA_DEFAULT_CODEGEN`, overriding the suite's XLA_FLAGS for this program), for a test whose
    reference must be what a user's plain ``jax.jit`` compiles."""

    def jit(fun, **kw):
        return jax.jit(fun, compiler_options=dict(XLA_DEFAULT_CODEGEN), **kw)

    return jit


@pytest.fixture(autouse=True)
def _x64_stays_on():
    """Every test must leave float64 on: a test that turns it off (even in a ``finally``) silently
    runs every later test of its xdist worker in float32, where the control-math tolerances fail far
    from the culprit.  Restore it and fail the test that leaked."""
    yield
    if not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)
        pytest.fail("this test left jax_enable_x64 off; restore the previous value instead")


def pytest_sessionfinish(session, exitstatus):
    """Free XLA's compiled programs and collect garbage before an xdist worker reports that it is done.

    execnet sends a SIGINT to a worker still running 5 s after the controller shuts it down. Without this hook
    full runs ended with the ``KeyboardInterrupt`` landing in jax's gc callback (``_xla_gc_callback``, which
    frees XLA's buffers and programs) after the last test (rc 0, every test passed): the worker's final garbage
    collections, after it had reported, outlasted those 5 s. xdist's worker hook wraps this one and sends its
    report after it, so here the same work happens while the controller still waits."""
    import gc  # noqa: PLC0415

    jax.clear_caches()
    gc.collect()


_REPRODUCTION = ("thesis", "test_notebooks.py")


def pytest_collection_modifyitems(config, items):
    """Tests of the reproduction layer (``tests/thesis``) and the notebooks carry the ``reproduction``
    marker: ``-m "not reproduction"`` runs the fast library tests alone."""
    for item in items:
        rel = pathlib.Path(str(item.fspath)).relative_to(pathlib.Path(__file__).parent)
        if rel.parts[0] in _REPRODUCTION:
            item.add_marker(pytest.mark.reproduction)


def pytest_unconfigure(config):
    """Remove the temporary compilation cache this process made (none where ``.ci/run`` or the user named one;
    an xdist worker only inherits the controller's)."""
    import shutil  # noqa: PLC0415

    for d in _OWN_CACHE_DIR:
        shutil.rmtree(d, ignore_errors=True)
