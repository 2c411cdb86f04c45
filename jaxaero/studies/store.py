"""A Monte-Carlo study's directory: what it ran, its lock, and the checks that let it resume.

:func:`jaxaero.studies.montecarlo.montecarlo` with ``out`` writes every finished chunk there and a
``meta.json`` that records the study (:func:`study_meta`: the scenario's settings, the dtype, the key and
the fingerprints of the controller, the sampler and the scenario's callables). A later call on the same
directory checks ``meta.json`` (:func:`open_study_dir`) and every saved chunk's samples
(:func:`check_saved_samples`) before it uses them, so a resume never mixes two studies.
:func:`write_text_atomic` writes the study's text files.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import pathlib
from typing import TYPE_CHECKING, Any, Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import DTypeLike

from jaxaero import io as jio
from jaxaero.studies.fingerprint import callable_name, fingerprint

if TYPE_CHECKING:
    from jaxaero.studies.scenario import Scenario

__all__ = ["study_meta", "open_study_dir", "check_saved_samples", "write_text_atomic"]

Array = jax.Array


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically, as :func:`jaxaero.io.write_text` does: a temporary file
    beside it under a name unique to the call (the naming of :mod:`jaxaero.io`, so
    ``jaxaero.io.remove_stale_temporaries`` knows it), flushed, then ``os.replace``; removed on any
    exception. The temporary is written through ``open`` in text mode (what the reproduction layer's
    interruption tests intercept)."""
    import tempfile  # noqa: PLC0415

    path = pathlib.Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name + ".", suffix=".tmp")
    os.close(fd)
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _study_identity(
    scenario: Scenario, sampler: Callable, indexed: bool, controller_name: Optional[str], controller_params: Any
) -> dict:
    """What ``meta.json`` records about the controller, the plant and the sampler of a study."""
    callables = {
        name: fingerprint(getattr(scenario, name))
        for name in ("plant", "x0", "reference", "output", "noise_std", "singular")
    }
    callables["metrics"] = fingerprint(dict(scenario.metrics))
    return {
        "controller": {
            "name": controller_name if controller_name is not None else callable_name(scenario.controller),
            "fingerprint": fingerprint(scenario.controller),
            "params": None if controller_params is None else fingerprint(controller_params),
        },
        "sampler": {"name": callable_name(sampler), "fingerprint": fingerprint(sampler), "indexed": bool(indexed)},
        "scenario_callables": callables,
    }


_META_V1 = ("scenario", "n", "chunk", "key")


def _scenario_settings(scenario: Scenario) -> dict:
    """The scenario's data fields that change results (its callables cannot be compared)."""
    return {
        "t_final": float(scenario.t_final),
        "dt": float(scenario.dt),
        "control_dt": None if scenario.control_dt is None else float(scenario.control_dt),
        "settle_tol": float(scenario.settle_tol),
        "ss_window": float(scenario.ss_window),
        "integrator": scenario.integrator,
        "max_abs_state": float(scenario.max_abs_state),
        "backend": scenario.backend,
    }


def check_saved_samples(path: pathlib.Path, data: dict, fresh: dict, m: int) -> None:
    """Refuse a saved chunk whose samples are not the ones this call draws (another sampler, grid,
    base sample or dtype under the same ``out``): resuming would silently mix two studies."""
    saved = {k[2:]: v for k, v in data.items() if k.startswith("s:")}
    bad = sorted(set(saved) ^ set(fresh))
    for k in sorted(set(saved) & set(fresh)):
        a, b = saved[k], np.asarray(fresh[k])[:m]
        if a.shape != b.shape or a.dtype != b.dtype:
            bad.append(k)
        elif np.issubdtype(a.dtype, np.floating):
            # the same draw in another compiled program may differ by rounding (FMA contraction)
            tol = 1e3 * np.finfo(a.dtype).eps
            scale = float(np.max(np.abs(a), initial=0.0))
            if not np.allclose(b, a, rtol=tol, atol=tol * max(scale, 1e-300), equal_nan=True):
                bad.append(k)
        elif not np.array_equal(a, b):
            bad.append(k)
    if bad:
        raise ValueError(
            f"montecarlo: {str(path)!r} holds other samples {bad} than this call draws (another "
            "sampler, grid, base sample or dtype): use another out directory or the same "
            "arguments to resume"
        )


def _key_data(key: jax.Array) -> list:
    k = jax.random.key_data(key) if jnp.issubdtype(key.dtype, jax.dtypes.prng_key) else key
    return np.asarray(k).astype(np.uint64).tolist()


def study_meta(
    scenario: Scenario,
    sampler: Callable[..., Any],
    n: int,
    chunk: int,
    key: Array,
    dtype: DTypeLike | None,
    indexed: bool,
    controller_name: Optional[str],
    controller_params: Any,
) -> dict:
    """What ``meta.json`` records of a study (:func:`montecarlo`'s ``out``), checked on resume."""
    return {
        "scenario": scenario.name,
        "n": n,
        "chunk": chunk,
        "key": _key_data(key),
        **_scenario_settings(scenario),
        "dtype": None if dtype is None else str(np.dtype(dtype)),
        "x64": bool(jax.config.read("jax_enable_x64")),
        **_study_identity(scenario, sampler, indexed, controller_name, controller_params),
    }


def open_study_dir(outdir: pathlib.Path, meta: dict, stack: contextlib.ExitStack, dist: Any) -> None:
    """Check ``outdir/meta.json`` against ``meta`` (or write it) on every process, and lock the directory.

    Every process checks the existing ``meta.json`` (a shared directory or its own), then all agree
    (one failure stops all), then process 0 writes a missing ``meta.json`` and the others write theirs
    if they still see none (a directory local to each host). Process 0 holds the lock.
    """
    mpath = outdir / "meta.json"
    error: Optional[BaseException] = None
    try:
        outdir.mkdir(parents=True, exist_ok=True)
        if jax.process_index() == 0:
            stack.enter_context(jio.directory_lock(outdir))
        if mpath.exists():
            _check_meta(
                outdir,
                jio.read_json(mpath, "Monte-Carlo meta.json", "delete the directory to start the study again"),
                meta,
            )
    except Exception as exc:  # noqa: BLE001 - re-raised below (on every process)
        if jax.process_count() == 1:
            raise
        error = exc
    if jax.process_count() > 1:
        dist.all_ok(error, "montecarlo")
        # every process must be running the same study (same chunk: the same local device count)
        digest = int(hashlib.sha256(json.dumps(meta, sort_keys=True).encode()).hexdigest()[:7], 16)
        if len(set(dist.allgather_sizes(digest))) != 1:
            raise ValueError(
                "montecarlo: the processes run different studies (arguments, chunk or local "
                "device counts differ): every process must make the same call"
            )
    if jax.process_index() == 0 and not mpath.exists():
        jio.write_json(mpath, meta)
    dist.barrier("jaxaero.montecarlo.meta")
    if jax.process_index() != 0 and not mpath.exists():
        jio.write_json(mpath, meta)


def _check_meta(outdir: pathlib.Path, old: Any, meta: dict) -> None:
    if not isinstance(old, dict):
        raise jio.DamagedFileError(
            outdir / "meta.json",
            "Monte-Carlo meta.json is not a JSON object",
            "delete the directory to start the study again",
        )
    for field in meta:
        # fields after the first four were added later: a meta.json written before them is not
        # checked on them (the saved chunks are still checked against their samples)
        if (field in old or field in _META_V1) and old.get(field) != meta[field]:
            raise ValueError(
                f"montecarlo: out = {str(outdir)!r} holds a study with {field} = "
                f"{old.get(field)!r}, not {meta[field]!r}: use another out directory "
                "or the same settings to resume"
            )
