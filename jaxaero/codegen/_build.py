"""Compile generated C (or CUDA) into a shared library, cached on disk by the hash of what built it.

The cache lives in ``$JAXAERO_CACHE_DIR/codegen`` (default ``~/.cache/jaxaero/codegen``; a private
temporary directory if that cannot be written). An entry is ``<stem>.so`` and ``<stem>.so.json``, the
latter recording how it was built and the SHA-256 and size of the library. An entry is used only if
both files are there, the record parses and the library's hash matches it; anything else (a
truncated library, an empty or corrupt record, a library from a different build) is rebuilt, so a
damaged entry costs one compilation, never an error. Each build runs in a temporary directory of its
own and moves the library into place with ``os.replace`` (the record is written by
:func:`jaxaero.io.write_json`, atomically under a unique temporary name), so processes building the
same entry at once never see each other's partial files.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable
from typing import Any

from jaxaero import io as jio
from jaxaero.codegen._errors import CodegenError

__all__ = ["find_compiler", "compiler_available", "cache_dir", "cached_library", "build_c", "ffi_include"]

_BASE_FLAGS = ["-fPIC", "-shared", "-ffp-contract=off", "-fno-math-errno", "-march=native"]
_LOCK = threading.Lock()  # one build of an entry at a time within a process

_C_COMPILERS = ("cc", "gcc", "clang")
_CXX_COMPILERS = ("c++", "g++", "clang++")


def find_compiler(cc: str | None = None, cxx: bool = False) -> str | None:
    """The compiler to use: ``cc`` if given (a name on the PATH or a path), else the first of
    ``cc``, ``gcc``, ``clang`` (``c++``, ``g++``, ``clang++`` with ``cxx``) found on the PATH."""
    if cc is not None:
        return shutil.which(cc)
    for name in _CXX_COMPILERS if cxx else _C_COMPILERS:
        path = shutil.which(name)
        if path:
            return path
    return None


def compiler_available(cc: str | None = None) -> bool:
    """True if a C compiler is found (``cc``, or ``cc``/``gcc``/``clang`` on the PATH)."""
    return find_compiler(cc) is not None


def cache_dir() -> str:
    """``$JAXAERO_CACHE_DIR/codegen`` (default ``~/.cache/jaxaero/codegen``); a private temporary
    directory if that cannot be created or written (a read-only home, say)."""
    from jaxaero import io  # noqa: PLC0415

    d = str(io.cache_dir("codegen"))
    try:
        os.makedirs(d, exist_ok=True)
        if not os.access(d, os.W_OK):
            raise PermissionError(d)
    except OSError:
        d = os.path.join(tempfile.gettempdir(), f"jaxaero-codegen-{os.getuid() if hasattr(os, 'getuid') else 0}")
        os.makedirs(d, exist_ok=True)
    return d


def ffi_include() -> str | None:
    """jaxlib's XLA FFI header directory, or None where this jax has none."""
    import jax  # noqa: PLC0415

    try:
        inc = jax.ffi.include_dir()
    except (AttributeError, ImportError, OSError):  # a jax without jax.ffi or without its headers
        return None
    return inc if os.path.exists(os.path.join(inc, "xla", "ffi", "api", "ffi.h")) else None


def _host_id() -> str:
    """The CPU the library is built for (``-march=native``): a cache shared between different machines
    (a network home) must not hand one machine's instructions to another."""
    ident = platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith(("model name", "flags", "Features")):
                    ident += "|" + line.strip()
                if line.strip() == "":
                    break
    except OSError:
        ident += "|" + platform.processor()
    return ident


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _valid_entry(so: str) -> dict[str, Any] | None:
    """The build record of the cache entry ``so`` if the entry is whole, else None."""
    meta = so + ".json"
    if not (os.path.isfile(so) and os.path.isfile(meta)):
        return None
    try:
        m = jio.read_json(meta, "codegen cache record")
        ok = isinstance(m, dict) and m.get("size") == os.path.getsize(so) and m.get("sha256") == _sha256(so)
    except (jio.DamagedFileError, OSError):
        return None
    return m if ok else None


def cached_library(
    stem: str, build: Callable[[str, str], dict[str, Any]], force: bool = False
) -> tuple[str, dict[str, Any], bool]:
    """``(path, record, built)`` of the cache entry ``stem``: a whole entry is reused (``built``
    False); otherwise ``build(workdir, out_path)`` writes the library to ``out_path`` inside a fresh
    private ``workdir`` and returns its record, and the entry is installed. ``force`` rebuilds."""
    d = cache_dir()
    so = os.path.join(d, stem + ".so")
    with _LOCK:
        m = None if force else _valid_entry(so)
        if m is not None:
            return so, m, False
        tmp = tempfile.mkdtemp(dir=d, prefix=f".{stem}.", suffix=".build")
        try:
            out = os.path.join(tmp, "lib.so")
            m = dict(build(tmp, out))
            m.update(size=os.path.getsize(out), sha256=_sha256(out))
            os.replace(out, so)  # atomic: never a half-written library
            jio.write_json(so + ".json", m)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return so, m, True


def _variants(
    opt: str, openmp: bool, ffi: bool, cc: str | None, cxx: str | None
) -> list[tuple[str, list[str], bool, bool]]:
    """Build attempts, best first: ``(compiler, flags, ffi, openmp)``."""
    out = []
    inc = ffi_include() if ffi else None
    cxx_path, cc_path = find_compiler(cxx, cxx=True), find_compiler(cc)
    base = [opt] + _BASE_FLAGS
    for omp in [True, False] if openmp else [False]:
        extra = ["-fopenmp"] if omp else []
        if cxx_path and inc:
            out.append((cxx_path, base + extra + ["-std=c++17", "-x", "c++", "-DJX_FFI", f"-I{inc}"], True, omp))
        if cc_path:
            out.append((cc_path, base + extra + ["-std=c99", "-x", "c"], False, omp))
    return out


def build_c(
    src: str,
    opt: str = "-O2",
    openmp: bool = True,
    ffi: bool = True,
    cc: str | None = None,
    cxx: str | None = None,
    force: bool = False,
) -> tuple[str, bool, bool, float]:
    """``(path, ffi, openmp, cc seconds)`` of the shared library for the library source ``src``: the
    first of the build variants (C++ with the XLA FFI handler and OpenMP, ... , plain C) that compiles.
    ``cc``/``cxx`` name the C / C++ compiler (default: found on the PATH). Cached (module docstring);
    ``cc seconds`` is 0 for a cache hit."""
    variants = _variants(opt, openmp, ffi, cc, cxx)
    if not variants:
        raise CodegenError("no C/C++ compiler found (pass cc=..., or install gcc or clang)")
    tag = hashlib.sha256((src + "\0" + repr(variants) + "\0" + _host_id()).encode()).hexdigest()[:24]

    def build(tmp: str, out: str) -> dict[str, Any]:
        c_path = os.path.join(tmp, "k.c")
        jio.write_text(c_path, src)
        errs = []
        for comp, flags, use_ffi, omp in variants:
            t0 = time.perf_counter()
            r = subprocess.run([comp, *flags, c_path, "-o", out, "-lm"], capture_output=True, text=True, check=False)
            if r.returncode == 0:
                return {
                    "ffi": use_ffi,
                    "openmp": omp,
                    "compiler": comp,
                    "flags": flags,
                    "cc_s": time.perf_counter() - t0,
                }
            errs.append(f"{comp} {' '.join(flags)}:\n{r.stderr[-1500:]}")
        raise CodegenError("C compilation failed:\n" + "\n".join(errs))

    path, m, built = cached_library(f"jx_{tag}", build, force)
    return path, bool(m["ffi"]), bool(m["openmp"]), float(m["cc_s"]) if built else 0.0
