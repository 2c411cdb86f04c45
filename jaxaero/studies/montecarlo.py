"""Vectorised Monte-Carlo robustness studies of closed loops.

A :class:`Scenario` is data: how to build the plant ``f(t, x, u)`` and the controller from one
random *sample* (params, disturbances, initial state, noise level), the reference ``y_d(t)``, the
output map ``y(x)`` compared with it, the horizon and step sizes, and the metric definitions.
A *sampler* ``sampler(key) -> sample`` draws one sample (any pytree; :func:`independent` builds one
from per-field distributions). :func:`montecarlo` runs ``n`` rollouts with ``jax.vmap`` over the
samples, in chunks of bounded size (one compiled program for all chunks), optionally sharded over
devices (:mod:`jaxaero.studies.sharding`), with a tqdm progress bar, and saves every finished chunk
atomically so an interrupted study resumes where it stopped.

Compilation: each :func:`montecarlo` call traces and compiles its batched rollout once; all chunks of
the call share that program (the last chunk is padded). A new call (another scenario, a resumed study
in a new process) compiles again -- for the SLS QSF closed loops that is minutes on a 2-core CPU.

Determinism: rollout ``i`` uses ``jax.random.fold_in(key, i)``, so its sample and noise do not depend
on the chunk size, on the number of devices, or on which chunks were computed in an earlier
(interrupted) run. A resumed study is bit-identical to an uninterrupted one (same program); another
chunk size or device count compiles another XLA program whose fusions (FMA contraction, reduction
order) may change results by rounding, never by more.

Per-rollout metrics (all computed from the error ``e(t) = y(x(t)) - y_d(t)`` at the control rate):

==================  =============================================================================
``rmse``            ``sqrt(mean_t |e(t)|^2)`` (Euclidean norm over the output components)
``peak_error``      ``max_t |e(t)|``
``ss_error``        mean of ``|e(t)|`` over the last ``ss_window`` fraction of the horizon
``settling_time``   first time after which ``|e(t)| <= settle_tol`` holds to the end [s]; ``inf`` if
                    it never settles
``peak_input``      ``max_t |u_j(t)|`` per input channel, shape ``(m,)``
``diverged``        the state became non-finite or exceeded ``max_abs_state`` (see ``sim.simulate``)
``singular``        the controller reported ``aux["singular"]`` or ``scenario.singular(x)`` held at
                    some sample time
==================  =============================================================================

A diverged rollout's state is frozen by ``sim.simulate``, so its error metrics would be finite but
meaningless: they are set to ``+inf`` (explicit, never NaN) and the flags say why. Scenario-specific
metrics are added through ``Scenario.metrics``.

The scenario and one rollout (:mod:`jaxaero.studies.scenario`), the samplers
(:mod:`jaxaero.studies.samplers`), the results and their tables and figures (:mod:`jaxaero.studies.results`),
the fingerprints (:mod:`jaxaero.studies.fingerprint`) and the study directory's checks
(:mod:`jaxaero.studies.store`) live in modules of their own; their public names are importable from here too.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import time
from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import DTypeLike

from jaxaero import io as jio
from jaxaero.studies.fingerprint import callable_name, fingerprint
from jaxaero.studies.results import ERROR_METRICS, MCResult, plot_cdfs, plot_histograms, summary_table
from jaxaero.studies import store
from jaxaero.studies.samplers import constant, independent, normal, scaled, uniform
from jaxaero.studies.scenario import Scenario, rollout, rollout_metrics, trajectory_metrics
from jaxaero.studies.store import write_text_atomic

__all__ = [
    "Scenario",
    "MCResult",
    "montecarlo",
    "rollout",
    "rollout_metrics",
    "trajectory_metrics",
    "independent",
    "uniform",
    "normal",
    "scaled",
    "constant",
    "summary_table",
    "plot_cdfs",
    "plot_histograms",
    "ERROR_METRICS",
    "fingerprint",
    "callable_name",
    "write_text_atomic",
]

Array = jax.Array
Sample = Any


def _flat(tree: Any) -> dict[str, np.ndarray]:
    leaves, _ = jax.tree_util.tree_flatten_with_path(tree)
    return {jax.tree_util.keystr(p): np.asarray(v) for p, v in leaves}


def montecarlo(
    scenario: Scenario,
    sampler: Callable[..., Sample],
    n: int,
    key: Array,
    *,
    chunk: int = 1024,
    out: str | os.PathLike[str] | None = None,
    devices: Any = None,
    progress: bool = True,
    on_chunk: Optional[Callable[[int, dict], None]] = None,
    dtype: DTypeLike | None = None,
    indexed: bool = False,
    controller_name: Optional[str] = None,
    controller_params: Any = None,
) -> MCResult:
    """Run ``n`` rollouts of ``scenario`` with samples ``sampler(fold_in(key, i))``.

    Args:
      scenario: the :class:`Scenario`.
      sampler: ``sampler(key) -> sample`` (one draw; vmapped here).
      n: number of rollouts (>= 1).
      key: PRNG key of the study.
      chunk: rollouts per compiled batch (bounds memory: one chunk's trajectories live at a time).
        The last chunk is padded to this size, so every chunk runs the same compiled program.
      out: directory for partial results. Each finished chunk ``k`` is written atomically to
        ``out/chunk_<k>.npz`` (:mod:`jaxaero.io`: a temporary name unique to the writer, then
        ``os.replace``), and ``out/meta.json`` records what the study ran: ``scenario.name``, ``n``,
        ``chunk``, ``key``, the scenario's data fields (``t_final``, ``dt``, ``control_dt``,
        ``settle_tol``, ``ss_window``, ``integrator``, ``max_abs_state``, ``backend``), ``dtype``, and
        the identity of the controller (``controller_name``, a :func:`fingerprint` of the scenario's
        controller factory with the gains it closes over, of ``controller_params``), of the sampler
        (name and fingerprint) and of the scenario's other callables. A later call with the same ``out``
        and the same study loads the finished chunks and computes only the missing ones (resume after an
        interruption); anything else raises ``ValueError`` naming the field (a resume never mixes two
        studies), and so does a saved chunk whose samples differ from the ones this call's ``sampler``
        draws. A truncated or corrupt chunk or ``meta.json`` raises :class:`jaxaero.io.DamagedFileError`
        naming the file. One process at a time writes into ``out`` (a lock; a second study there fails).
      devices: None (default device), ``"all"`` (every local device), an int (the first that many) or a
        sequence of devices: the chunk's batch is split over them with ``shard_map``
        (:mod:`jaxaero.studies.sharding`); ``chunk`` is rounded up to a multiple of the device count.
        Results do not depend on it (to rounding: another per-device batch is another program).
      progress: show a tqdm progress bar (process 0 of a multi-process run only).
      on_chunk: optional ``on_chunk(k, metrics_of_chunk)`` called after chunk ``k`` is computed and saved
        (by the process that computed it).
      dtype: optional float dtype for the samples (e.g. ``jnp.float32`` for throughput runs).
      indexed: call ``sampler(i, key)`` with the rollout index ``i`` (deterministic designs such as
        the grids of :mod:`jaxaero.studies.roa`) instead of ``sampler(key)``.
      controller_name: a name for the controller, recorded in ``meta.json`` and checked on resume
        (default: the factory's ``module.qualname``).
      controller_params: optional pytree of the controller's parameters (gains, weights) recorded by
        fingerprint and checked on resume, for parameters the factory reads from elsewhere.

    Multiple processes (:mod:`jaxaero.studies.distributed`): after ``jax.distributed`` is initialised,
    the same call in every process splits the chunks over the processes (chunk ``k`` on process
    ``k mod P``, which alone computes and writes it, with the program a single process would use), then
    exchanges the chunks' results; every process returns the complete :class:`MCResult`, bit-identical
    to a one-process run on the same backend. ``out`` may be shared by all processes or local to each.

    Returns:
      :class:`MCResult` with metrics and samples for all ``n`` rollouts, in rollout order
      (``computed_chunks``: the chunks computed by all processes in this call).
    """
    from jaxaero.studies import distributed as dist  # noqa: PLC0415

    n, chunk, mesh = _batch_layout(n, chunk, devices)
    n_chunks = -(-n // chunk)
    draw = _drawer(sampler, key, indexed, dtype)

    def one(i: Array) -> tuple[dict[str, Array], Sample]:
        s, k_noise = draw(i)
        return rollout_metrics(scenario, s, k_noise), s

    batched = jax.vmap(one)
    with contextlib.ExitStack() as stack:
        outdir = None if out is None else pathlib.Path(out)
        if outdir is not None:
            meta = store.study_meta(
                scenario, sampler, n, chunk, key, dtype, indexed, controller_name, controller_params
            )
            store.open_study_dir(outdir, meta, stack, dist)
        t0 = time.perf_counter()
        local, computed, error = _run_chunks(
            scenario.name, batched, mesh, draw, n, chunk, outdir, progress, on_chunk, dist
        )
        wall = time.perf_counter() - t0
        if jax.process_count() == 1:
            parts = [local[c] for c in range(n_chunks)]
        else:
            dist.all_ok(error, f"montecarlo {scenario.name}")
            computed = int(sum(dist.allgather_sizes(computed)))
            parts = _exchange_chunks(local, n_chunks, chunk, n, batched, dist)

    cat = {k: np.concatenate([p[k] for p in parts], axis=0) for k in parts[0]}
    metrics = {k[2:]: v for k, v in cat.items() if k.startswith("m:")}
    samples = {k[2:]: v for k, v in cat.items() if k.startswith("s:")}
    return MCResult(scenario=scenario.name, metrics=metrics, samples=samples, wall_s=wall, computed_chunks=computed)


def _batch_layout(n: int, chunk: int, devices: Any) -> tuple[int, int, Any]:
    """``(n, chunk, mesh)`` checked: ``chunk`` at most ``n`` and a multiple of the device count of the
    batch mesh of ``devices`` (None: one device, no mesh)."""
    from jaxaero.studies import sharding  # noqa: PLC0415

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n = {n!r} is invalid: n must be an int >= 1")
    n = int(n)
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ValueError(f"chunk = {chunk!r} is invalid: chunk must be an int >= 1")
    chunk = int(min(chunk, n))
    mesh = sharding.batch_mesh(devices, local=True) if devices is not None else None
    if mesh is not None:
        nd = mesh.devices.size
        chunk = -(-chunk // nd) * nd
    return n, chunk, mesh


def _drawer(
    sampler: Callable[..., Sample], key: Array, indexed: bool, dtype: DTypeLike | None
) -> Callable[[Array], tuple[Sample, Array]]:
    """``draw(i) -> (sample, noise key)`` of rollout ``i``: both from ``fold_in(key, i)``, so a rollout's
    draw depends on its index only (module docstring, determinism)."""

    def draw(i: Array) -> tuple[Sample, Array]:
        k = jax.random.fold_in(key, i)
        k_sample, k_noise = jax.random.split(k)
        s = sampler(i, k_sample) if indexed else sampler(k_sample)
        if dtype is not None:
            s = jax.tree_util.tree_map(lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, s)
        return s, k_noise

    return draw


def _run_chunks(
    name: str,
    batched: Callable,
    mesh: Any,
    draw: Callable[[Array], tuple[Sample, Array]],
    n: int,
    chunk: int,
    outdir: Optional[pathlib.Path],
    progress: bool,
    on_chunk: Optional[Callable[[int, dict], None]],
    dist: Any,
) -> tuple[dict[int, dict[str, np.ndarray]], int, Optional[BaseException]]:
    """This process's chunks (``k mod P``), each loaded from ``outdir`` when saved there (its samples
    checked against ``draw``'s) or computed by ``batched`` (padded to ``chunk``: one program for all) and
    saved. Returns ``(data by chunk, chunks computed, the error of a multi-process run)``: one process
    raises at once; of several, each reports its error after the others are told."""
    from jaxaero import _xla  # noqa: PLC0415
    from jaxaero.studies import sharding  # noqa: PLC0415

    run = sharding.shard_batch(batched, mesh) if mesh is not None else _xla.jit(batched)
    redraw = None  # the samples alone (cheap): checks that a saved chunk was drawn the same way
    n_proc, n_chunks = jax.process_count(), -(-n // chunk)
    bar = None
    if progress and jax.process_index() == 0:
        from tqdm.auto import tqdm  # noqa: PLC0415

        desc = f"montecarlo {name}" + (f" (process 0 of {n_proc})" if n_proc > 1 else "")
        bar = tqdm(total=n if n_proc == 1 else len(dist.owned_items(n_chunks)) * chunk, desc=desc, unit="rollout")
    local = {}
    computed = 0
    try:
        for c in dist.owned_items(n_chunks):
            lo, hi = c * chunk, min((c + 1) * chunk, n)
            path = outdir / f"chunk_{c:05d}.npz" if outdir is not None else None
            if path is not None and path.exists():
                data = jio.load_npz(
                    path,
                    "Monte-Carlo chunk",
                    "delete it to have the chunk computed again, or use another out directory",
                )
                if redraw is None:
                    redraw = jax.jit(jax.vmap(lambda i: draw(i)[0]))
                store.check_saved_samples(
                    path, data, _flat(jax.device_get(redraw(jnp.arange(lo, lo + chunk)))), hi - lo
                )
            else:
                m, smp = jax.device_get(run(jnp.arange(lo, lo + chunk)))  # padded to the full chunk
                data = {"m:" + k: np.asarray(v)[: hi - lo] for k, v in m.items()}
                data.update({"s:" + k: np.asarray(v)[: hi - lo] for k, v in _flat(smp).items()})
                if path is not None:
                    jio.save_npz(path, **data)  # only its owner writes a chunk, once
                computed += 1
                if on_chunk is not None:
                    on_chunk(c, {k[2:]: v for k, v in data.items() if k.startswith("m:")})
            local[c] = data
            if bar is not None:
                bar.update(hi - lo)
    except Exception as exc:  # noqa: BLE001 - re-raised by the caller, after the other processes are told
        if n_proc == 1:
            raise
        return local, computed, exc
    finally:
        if bar is not None:
            bar.close()
    return local, computed, None


def _exchange_chunks(local: dict, n_chunks: int, chunk: int, n: int, batched: Callable, dist: Any) -> list:
    """Every chunk's data on every process: each owner's chunks padded to ``chunk`` rows, one all-gather."""
    m_shape, s_shape = jax.eval_shape(batched, jax.ShapeDtypeStruct((chunk,), jnp.arange(1).dtype))
    template = {"m:" + k: v for k, v in m_shape.items()}
    template.update({"s:" + jax.tree_util.keystr(p): v for p, v in jax.tree_util.tree_flatten_with_path(s_shape)[0]})

    def padded(c: Array, data: dict) -> dict[Any, np.ndarray]:
        if sorted(data) != sorted(template):
            raise ValueError(
                f"montecarlo: chunk {c} holds the fields {sorted(data)}, this study makes {sorted(template)}"
            )
        out = {}
        for k, t in template.items():
            a = np.asarray(data[k])
            if a.dtype != t.dtype or a.shape[1:] != tuple(t.shape[1:]):
                raise ValueError(
                    f"montecarlo: chunk {c} field {k} has {a.dtype}{a.shape}, this study makes {t.dtype}{t.shape}"
                )
            out[k] = np.concatenate([a, np.zeros((chunk - a.shape[0],) + a.shape[1:], a.dtype)])
        return out

    error, mine = None, {}
    try:
        mine = {c: padded(c, d) for c, d in local.items()}
    except Exception as exc:  # noqa: BLE001 - re-raised by all_ok on this process, reported on the others
        error = exc
    dist.all_ok(error, "montecarlo")
    parts = dist.gather_items(n_chunks, mine, template)
    return [{k: v[: min((c + 1) * chunk, n) - c * chunk] for k, v in p.items()} for c, p in enumerate(parts)]
