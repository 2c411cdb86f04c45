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
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import os
import types
import pathlib
import time
from typing import Any, Callable, Mapping, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import DTypeLike

from jaxaero import io as jio
from jaxaero import sim

__all__ = [
    "Scenario",
    "MCResult",
    "montecarlo",
    "rollout",
    "rollout_metrics",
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
]

Array = jax.Array
Sample = Any

ERROR_METRICS = ("rmse", "peak_error", "ss_error", "settling_time")


# ----------------------------------------------------------------------------------------------
# scenario


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A closed-loop experiment as data; every callable receives one sample drawn by the sampler.

    Attributes:
      name: identifier (stored with saved results, checked on resume).
      plant: ``plant(sample) -> f(t, x, u)`` or ``sim.DiscretePlant`` (disturbances close over the sample).
      controller: ``controller(sample) -> c(t, y)`` or ``sim.Controller``.
      x0: ``x0(sample) -> (n,)`` initial state.
      reference: ``y_d(t) -> (p,)`` the reference the output should track.
      output: ``y(x) -> (p,)`` the tracked output (e.g. the load position).
      t_final: horizon [s]; dt: plant step [s]; control_dt: controller period [s] (default dt).
      noise_std: optional ``noise_std(sample) -> (n,) or scalar`` sensor-noise standard deviation.
      settle_tol: error norm below which the output counts as settled [units of y].
      ss_window: fraction of the horizon over which ``ss_error`` is averaged (0 < ss_window <= 1).
      singular: optional ``singular(x) -> bool`` evaluated at every sample (in addition to a
        controller-reported ``aux["singular"]``).
      metrics: extra metrics ``name -> fn(traj, e, sample) -> array`` (``e`` (N, p) the error).
      integrator, max_abs_state: passed to ``sim.simulate``.
      backend: ``sim.simulate``'s backend: ``"xla"``, or ``"c"`` (each control period as generated C,
        the sample's parameters as its inputs; CPU).
    """

    name: str
    plant: Callable[[Sample], Any]
    controller: Callable[[Sample], Any]
    x0: Callable[[Sample], Array]
    reference: Callable[[Array], Array]
    output: Callable[[Array], Array]
    t_final: float
    dt: float
    control_dt: Optional[float] = None
    noise_std: Optional[Callable[[Sample], Any]] = None
    settle_tol: float = 0.05
    ss_window: float = 0.1
    singular: Optional[Callable[[Array], Array]] = None
    metrics: Mapping[str, Callable] = dataclasses.field(default_factory=dict)
    integrator: str = "rk4"
    max_abs_state: float = 1e6
    backend: str = "xla"

    def __post_init__(self) -> None:
        for name in ("t_final", "dt", "settle_tol"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"Scenario.{name} = {v} is invalid: {name} must be > 0 (finite)")
        if self.control_dt is not None and not self.control_dt > 0:
            raise ValueError(f"Scenario.control_dt = {self.control_dt} is invalid: must be > 0 or None")
        if self.backend not in ("xla", "c"):
            raise ValueError(f"Scenario.backend = {self.backend!r} is invalid: must be 'xla' or 'c'")
        if not 0 < self.ss_window <= 1:
            raise ValueError(f"Scenario.ss_window = {self.ss_window} is invalid: must be in (0, 1]")
        clash = set(self.metrics) & {
            "rmse",
            "peak_error",
            "ss_error",
            "settling_time",
            "peak_input",
            "diverged",
            "singular",
        }
        if clash:
            raise ValueError(f"Scenario.metrics names {sorted(clash)} are reserved for the built-in metrics")


def rollout(scenario: Scenario, sample: Sample, key: Array, *, remat: bool = False) -> sim.Trajectory:
    """One closed loop of ``scenario`` for ``sample`` (``key`` drives the sensor noise); ``remat``:
    checkpoint every control period (``sim.simulate(remat=True)``, for reverse-mode gradients)."""
    noise = None if scenario.noise_std is None else scenario.noise_std(sample)
    return sim.simulate(
        scenario.plant(sample),
        scenario.controller(sample),
        scenario.x0(sample),
        scenario.t_final,
        scenario.dt,
        control_dt=scenario.control_dt,
        integrator=scenario.integrator,
        noise_std=noise,
        key=key if noise is not None else None,
        max_abs_state=scenario.max_abs_state,
        remat=remat,
        backend=scenario.backend,
    )


def trajectory_metrics(scenario: Scenario, traj: sim.Trajectory, sample: Sample = None) -> dict:
    """The per-rollout metrics (module docstring) of one trajectory."""
    yd = jax.vmap(scenario.reference)(traj.t)
    y = jax.vmap(scenario.output)(traj.x)
    e = y - yd
    en = jnp.sqrt(jnp.sum(e**2, axis=-1))
    N = en.shape[0]
    diverged = traj.diverged
    rmse = jnp.sqrt(jnp.mean(en**2))
    peak = jnp.max(en)
    n_ss = max(1, int(round(scenario.ss_window * N)))
    ss = jnp.mean(en[N - n_ss :])
    outside = en > scenario.settle_tol
    last_out = jnp.max(jnp.where(outside, jnp.arange(N), -1))
    dt_c = scenario.dt if scenario.control_dt is None else scenario.control_dt
    settle = jnp.where(last_out >= N - 1, jnp.inf, (last_out + 1) * dt_c)
    inf = jnp.asarray(jnp.inf, en.dtype)
    out = {
        "rmse": jnp.where(diverged, inf, rmse),
        "peak_error": jnp.where(diverged, inf, peak),
        "ss_error": jnp.where(diverged, inf, ss),
        "settling_time": jnp.where(diverged, inf, settle).astype(en.dtype),
        # a NaN input (e.g. a controller that failed at the step that diverged) counts as +inf: an
        # explicit value, never a NaN in the metrics or the summary statistics
        "peak_input": jnp.max(jnp.where(jnp.isnan(traj.u), jnp.inf, jnp.abs(traj.u)).reshape(N, -1), axis=0),
        "diverged": diverged,
    }
    sing = jnp.asarray(False)
    if isinstance(traj.aux, Mapping) and "singular" in traj.aux:
        sing = sing | jnp.any(traj.aux["singular"])
    elif getattr(traj.aux, "singular", None) is not None:  # e.g. the QSF's QSFInfo
        sing = sing | jnp.any(traj.aux.singular)
    if scenario.singular is not None:
        sing = sing | jnp.any(jax.vmap(scenario.singular)(traj.x))
    out["singular"] = sing
    for name, fn in scenario.metrics.items():
        out[name] = jnp.asarray(fn(traj, e, sample))
    return out


def rollout_metrics(scenario: Scenario, sample: Sample, key: Array) -> dict:
    """:func:`rollout` followed by :func:`trajectory_metrics` (what :func:`montecarlo` vmaps)."""
    return trajectory_metrics(scenario, rollout(scenario, sample, key), sample)


# ----------------------------------------------------------------------------------------------
# samplers


def constant(value: Any) -> Callable[[Array], Array]:
    """A degenerate distribution."""
    v = jnp.asarray(value, dtype=jnp.result_type(float))
    return lambda key: v


def uniform(lo: Array, hi: Array) -> Callable[[Array], Array]:
    """Uniform on ``[lo, hi]`` (element-wise; shape from broadcasting ``lo``, ``hi``)."""
    lo = jnp.asarray(lo, dtype=jnp.result_type(float))
    hi = jnp.asarray(hi, dtype=jnp.result_type(float))
    if not (np.all(np.isfinite(np.asarray(lo))) and np.all(np.isfinite(np.asarray(hi)))):
        raise ValueError(f"uniform: lo = {lo}, hi = {hi} is invalid: the bounds must be finite")
    if np.any(np.asarray(hi) < np.asarray(lo)):
        raise ValueError(f"uniform: hi = {hi} is invalid: hi must be >= lo = {lo}")
    shape = jnp.broadcast_shapes(lo.shape, hi.shape)
    return lambda key: lo + (hi - lo) * jax.random.uniform(key, shape, lo.dtype)


def normal(mean: Array, std: Array) -> Callable[[Array], Array]:
    """Gaussian with element-wise ``mean`` and ``std >= 0``."""
    mean = jnp.asarray(mean, dtype=jnp.result_type(float))
    std = jnp.asarray(std, dtype=jnp.result_type(float))
    if not (
        np.all(np.asarray(std) >= 0) and np.all(np.isfinite(np.asarray(std))) and np.all(np.isfinite(np.asarray(mean)))
    ):
        raise ValueError(f"normal: mean = {mean}, std = {std} is invalid: mean must be finite, std finite and >= 0")
    shape = jnp.broadcast_shapes(mean.shape, std.shape)
    return lambda key: mean + std * jax.random.normal(key, shape, mean.dtype)


def scaled(nominal: Array, rel: Array) -> Callable[[Array], Array]:
    """``nominal * (1 + U[-rel, rel])``: a relative (e.g. +-20 %) parameter uncertainty."""
    if not 0 <= rel < 1:
        raise ValueError(f"scaled: rel = {rel} is invalid: rel must be in [0, 1)")
    nominal = jnp.asarray(nominal, dtype=jnp.result_type(float))
    u = uniform(jnp.full(nominal.shape, -rel), jnp.full(nominal.shape, rel))
    return lambda key: nominal * (1 + u(key))


def independent(**fields: Array) -> Callable[[Array], Array]:
    """A sampler drawing a dict of independent fields; each value is a distribution ``dist(key)``
    (:func:`uniform`, :func:`normal`, :func:`scaled`, any callable) or a constant."""
    names = sorted(fields)

    def sampler(key: Array) -> dict[str, Any | Array]:
        keys = jax.random.split(key, len(names))
        out = {}
        for k, name in zip(keys, names):
            d = fields[name]
            out[name] = d(k) if callable(d) else jnp.asarray(d, dtype=jnp.result_type(float))
        return out

    return sampler


# ----------------------------------------------------------------------------------------------
# results


def _flat(tree: Array) -> dict[str, np.ndarray]:
    leaves, _ = jax.tree_util.tree_flatten_with_path(tree)
    return {jax.tree_util.keystr(p): np.asarray(v) for p, v in leaves}


@dataclasses.dataclass
class MCResult:
    """Per-rollout metrics (dict name -> (n, ...) numpy array) and the samples that produced them.

    ``samples`` is a flat dict ``keystr(path) -> (n, ...)`` of the sampler's output leaves.
    """

    scenario: str
    metrics: dict
    samples: dict
    wall_s: float = float("nan")
    computed_chunks: int = 0

    @property
    def n(self) -> int:
        return int(len(self.metrics["diverged"]))

    @property
    def success(self) -> np.ndarray:
        """Rollouts that neither diverged nor hit a singularity."""
        return ~self.metrics["diverged"] & ~self.metrics["singular"]

    def summary(self) -> dict:
        """Rates and statistics of each metric over successful rollouts (dict of dicts)."""
        ok = self.success
        rows = {
            "n": self.n,
            "diverged_rate": float(np.mean(self.metrics["diverged"])),
            "singular_rate": float(np.mean(self.metrics["singular"])),
            "metrics": {},
        }
        for name, v in self.metrics.items():
            if name in ("diverged", "singular") or v.dtype == bool:
                continue
            v2 = v.reshape(len(v), -1)
            for j in range(v2.shape[1]):
                col = v2[ok, j]
                key = name if v2.shape[1] == 1 else f"{name}[{j}]"
                fin = col[np.isfinite(col)]
                rows["metrics"][key] = {
                    "mean": float(np.mean(fin)) if fin.size else float("inf"),
                    "std": float(np.std(fin)) if fin.size else float("nan"),
                    # order statistics (no interpolation, so an inf tail stays inf instead of nan)
                    "median": float(np.percentile(col, 50, method="inverted_cdf")) if col.size else float("nan"),
                    "p95": float(np.percentile(col, 95, method="inverted_cdf")) if col.size else float("nan"),
                    "max": float(np.max(col)) if col.size else float("nan"),
                    "inf_rate": float(np.mean(~np.isfinite(col))) if col.size else float("nan"),
                }
        return rows


def summary_table(
    results: Mapping[str, MCResult], metrics: Sequence[str] = ("rmse", "peak_error", "ss_error", "settling_time")
) -> str:
    """A markdown table: one row per labelled result, median / p95 of each metric and failure rates."""
    head = ["controller", "n", "diverged %", "singular %"]
    for m in metrics:
        head += [f"{m} median", f"{m} p95"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, r in results.items():
        s = r.summary()
        row = [label, str(s["n"]), f"{100 * s['diverged_rate']:.2f}", f"{100 * s['singular_rate']:.2f}"]
        for m in metrics:
            st = s["metrics"].get(m, {})
            row += [f"{st.get('median', float('nan')):.4g}", f"{st.get('p95', float('nan')):.4g}"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def plot_cdfs(
    results: Mapping[str, MCResult], metrics: Sequence[str] = ERROR_METRICS, axes: Array | None = None
) -> Array:
    """Empirical CDFs of each metric per labelled result (matplotlib imported here)."""
    import matplotlib.pyplot as plt  # noqa: PLC0415

    if axes is None:
        fig, axes = plt.subplots(1, len(metrics), figsize=(4 * len(metrics), 3.2), squeeze=False)
        axes = axes[0]
    for ax, m in zip(axes, metrics):
        for label, r in results.items():
            v = np.sort(r.metrics[m].reshape(r.n, -1)[:, 0])
            p = np.arange(1, len(v) + 1) / len(v)
            fin = np.isfinite(v)
            ax.step(v[fin], p[fin], where="post", label=label)
        ax.set_xlabel(m)
        ax.set_ylabel("fraction of rollouts <= x")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    return axes[0].figure


def plot_histograms(
    results: Mapping[str, MCResult], metrics: Sequence[str] = ERROR_METRICS, bins: int = 40, axes: Array | None = None
) -> Array:
    """Histograms of each (finite) metric per labelled result."""
    import matplotlib.pyplot as plt  # noqa: PLC0415

    if axes is None:
        fig, axes = plt.subplots(1, len(metrics), figsize=(4 * len(metrics), 3.2), squeeze=False)
        axes = axes[0]
    for ax, m in zip(axes, metrics):
        for label, r in results.items():
            v = r.metrics[m].reshape(r.n, -1)[:, 0]
            ax.hist(v[np.isfinite(v)], bins=bins, alpha=0.5, label=label)
        ax.set_xlabel(m)
        ax.set_ylabel("rollouts")
    axes[0].legend(fontsize=8)
    return axes[0].figure


# ----------------------------------------------------------------------------------------------
# the study loop


def write_text_atomic(path: os.PathLike, text: str) -> None:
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


# ----------------------------------------------------------------------------------------------
# what a study ran: stable fingerprints of its callables and parameters


def callable_name(fn: Any) -> str:
    """``module.qualname`` of a function (through ``functools.partial`` and ``jax.jit`` wrappers), else the
    type's; for the record in ``meta.json``."""
    while isinstance(fn, functools.partial) or (hasattr(fn, "__wrapped__") and not isinstance(fn, type)):
        fn = fn.func if isinstance(fn, functools.partial) else fn.__wrapped__
    target = fn if isinstance(fn, (types.FunctionType, types.BuiltinFunctionType, type)) else type(fn)
    return f"{getattr(target, '__module__', '?')}.{getattr(target, '__qualname__', type(target).__name__)}"


_PLAIN = (bool, int, float, complex, str, bytes, type(None))


def _feed(h: Any, obj: Any, depth: int, seen: set) -> None:
    """Feed ``obj``'s identity into the hash ``h``: values of numbers, strings and arrays (bytes, dtype,
    shape), the code and closure values of functions, the fields of containers, dataclasses and pytrees,
    the public numeric attributes of other objects. Never ``id()`` or ``hash()`` (which change between
    processes), so the same study gives the same fingerprint in every process and every run."""

    def w(tag: str) -> None:
        h.update(tag.encode("utf-8", "backslashreplace") + b"\0")

    if isinstance(obj, _PLAIN):
        w(f"{type(obj).__name__}:{obj!r}")
        return
    if isinstance(obj, jax.core.Tracer):
        w(f"tracer:{obj.dtype}:{obj.shape}")
        return
    if isinstance(obj, (np.ndarray, np.generic, jax.Array)):
        if isinstance(obj, jax.Array) and jnp.issubdtype(obj.dtype, jax.dtypes.prng_key):
            obj = jax.random.key_data(obj)
        a = np.ascontiguousarray(np.asarray(obj))
        w(f"array:{a.dtype.str}:{a.shape}")
        h.update(a.tobytes())
        return
    if depth <= 0:
        w(f"deep:{type(obj).__module__}.{type(obj).__qualname__}")
        return
    if id(obj) in seen:
        w("cycle")
        return
    seen = seen | {id(obj)}
    d = depth - 1
    if isinstance(obj, types.ModuleType):
        w(f"module:{obj.__name__}")
    elif isinstance(obj, functools.partial):
        w("partial")
        _feed(h, obj.func, d, seen)
        _feed(h, obj.args, d, seen)
        _feed(h, dict(obj.keywords), d, seen)
    elif isinstance(obj, types.MethodType):
        w("method")
        _feed(h, obj.__func__, d, seen)
        _feed(h, obj.__self__, d, seen)
    elif isinstance(obj, types.FunctionType):
        w(f"function:{obj.__module__}.{obj.__qualname__}")
        _feed_code(h, obj.__code__, w)
        _feed(h, obj.__defaults__, d, seen)
        _feed(h, obj.__kwdefaults__, d, seen)
        for name, cell in zip(obj.__code__.co_freevars, obj.__closure__ or ()):
            w(f"free:{name}")
            try:
                _feed(h, cell.cell_contents, d, seen)
            except ValueError:  # an empty cell (a name assigned later)
                w("empty")
    elif isinstance(obj, (types.BuiltinFunctionType, type)):
        w(f"named:{getattr(obj, '__module__', '?')}.{getattr(obj, '__qualname__', obj.__name__)}")
    elif hasattr(obj, "__wrapped__"):  # jax.jit and other wrappers: what they wrap
        w(f"wrapper:{type(obj).__qualname__}")
        _feed(h, obj.__wrapped__, d, seen)
    elif isinstance(obj, Mapping):
        w(f"mapping:{type(obj).__qualname__}:{len(obj)}")
        for k in sorted(obj, key=repr):
            _feed(h, k, d, seen)
            _feed(h, obj[k], d, seen)
    elif isinstance(obj, (list, tuple)):
        w(f"seq:{type(obj).__qualname__}:{len(obj)}")
        for v in obj:
            _feed(h, v, d, seen)
    elif dataclasses.is_dataclass(obj):
        w(f"dataclass:{type(obj).__module__}.{type(obj).__qualname__}")
        for f in dataclasses.fields(obj):
            w(f.name)
            _feed(h, getattr(obj, f.name, None), d, seen)
    else:
        leaves, treedef = jax.tree_util.tree_flatten(obj)
        if not (len(leaves) == 1 and leaves[0] is obj):  # a registered pytree node
            w(f"pytree:{type(obj).__module__}.{type(obj).__qualname__}:{treedef.num_leaves}")
            for v in leaves:
                _feed(h, v, d, seen)
            return
        # any other object: its type and its public numbers, strings and arrays (gains, tolerances, names);
        # not its methods, caches or private state, which change as it is used
        w(f"object:{type(obj).__module__}.{type(obj).__qualname__}")
        attrs = getattr(obj, "__dict__", {})
        for name in sorted(attrs):
            v = attrs[name]
            if name.startswith("_"):
                continue
            if isinstance(v, _PLAIN + (np.ndarray, np.generic, jax.Array)) or (
                isinstance(v, (list, tuple)) and all(isinstance(x, _PLAIN) for x in v)
            ):
                w(f"attr:{name}")
                _feed(h, v, d, seen)


def _feed_code(h: Any, code: types.CodeType, w: Callable) -> None:
    h.update(code.co_code)
    w("names:" + ",".join(code.co_names))
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            _feed_code(h, c, w)
        elif isinstance(c, _PLAIN) or isinstance(c, (tuple, frozenset)):
            w(f"const:{c!r}")


def fingerprint(obj: Any, depth: int = 8) -> str:
    """A stable 16-hex-digit fingerprint of ``obj`` -- a pytree of parameters, or a callable with the
    values it closes over (a controller factory and its gains, a sampler and its bounds).

    Equal for equal values in every process and every run of the same code; different when an array
    leaf, a number, a closed-over gain or the function's code differs. ``depth`` bounds how far nested
    closures and containers are followed.
    """
    h = hashlib.sha256()
    _feed(h, obj, int(depth), set())
    return h.hexdigest()[:16]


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


def _check_saved_samples(path: pathlib.Path, data: dict, fresh: dict, m: int) -> None:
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


def _key_data(key: Array) -> list:
    k = jax.random.key_data(key) if jnp.issubdtype(key.dtype, jax.dtypes.prng_key) else key
    return np.asarray(k).astype(np.uint64).tolist()


def montecarlo(
    scenario: Scenario,
    sampler: Callable[[Array], Sample],
    n: int,
    key: Array,
    *,
    chunk: int = 1024,
    out: Optional[os.PathLike] = None,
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
    from jaxaero import _xla  # noqa: PLC0415
    from jaxaero.studies import distributed as dist  # noqa: PLC0415
    from jaxaero.studies import sharding  # noqa: PLC0415

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n = {n!r} is invalid: n must be an int >= 1")
    n = int(n)
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ValueError(f"chunk = {chunk!r} is invalid: chunk must be an int >= 1")
    chunk = int(min(chunk, n))
    n_proc, rank = jax.process_count(), jax.process_index()
    mesh = sharding.batch_mesh(devices, local=True) if devices is not None else None
    if mesh is not None:
        nd = mesh.devices.size
        chunk = -(-chunk // nd) * nd
    n_chunks = -(-n // chunk)

    def draw(i: int) -> tuple[Array, Array]:
        k = jax.random.fold_in(key, i)
        k_sample, k_noise = jax.random.split(k)
        s = sampler(i, k_sample) if indexed else sampler(k_sample)
        if dtype is not None:
            s = jax.tree_util.tree_map(lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, s)
        return s, k_noise

    def one(i: int) -> tuple[dict[Any, Any], Array]:
        s, k_noise = draw(i)
        return rollout_metrics(scenario, s, k_noise), s

    batched = jax.vmap(one)
    run = sharding.shard_batch(batched, mesh) if mesh is not None else _xla.jit(batched)
    redraw = None  # the samples alone (cheap): checks that a saved chunk was drawn the same way

    with contextlib.ExitStack() as stack:
        outdir = None
        if out is not None:
            outdir = pathlib.Path(out)
            meta = {
                "scenario": scenario.name,
                "n": n,
                "chunk": chunk,
                "key": _key_data(key),
                **_scenario_settings(scenario),
                "dtype": None if dtype is None else str(np.dtype(dtype)),
                "x64": bool(jax.config.jax_enable_x64),
                **_study_identity(scenario, sampler, indexed, controller_name, controller_params),
            }
            _open_study_dir(outdir, meta, stack, dist)

        bar = None
        if progress and rank == 0:
            from tqdm.auto import tqdm  # noqa: PLC0415

            desc = f"montecarlo {scenario.name}" + (f" (process 0 of {n_proc})" if n_proc > 1 else "")
            bar = tqdm(total=n if n_proc == 1 else len(dist.owned_items(n_chunks)) * chunk, desc=desc, unit="rollout")

        local = {}
        computed = 0
        error: Optional[BaseException] = None
        t0 = time.perf_counter()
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
                    _check_saved_samples(path, data, _flat(jax.device_get(redraw(jnp.arange(lo, lo + chunk)))), hi - lo)
                else:
                    idx = jnp.arange(lo, lo + chunk)  # padded to the full chunk: one program for all
                    m, smp = run(idx)
                    m, smp = jax.device_get((m, smp))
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
        except Exception as exc:  # noqa: BLE001 - re-raised below, after the other processes are told
            if n_proc == 1:
                raise
            error = exc
        finally:
            if bar is not None:
                bar.close()
        wall = time.perf_counter() - t0

        if n_proc == 1:
            parts = [local[c] for c in range(n_chunks)]
        else:
            dist.all_ok(error, f"montecarlo {scenario.name}")
            computed = int(sum(dist.allgather_sizes(computed)))
            parts = _exchange_chunks(local, n_chunks, chunk, n, batched, dist)

    keys = parts[0].keys()
    cat = {k: np.concatenate([p[k] for p in parts], axis=0) for k in keys}
    metrics = {k[2:]: v for k, v in cat.items() if k.startswith("m:")}
    samples = {k[2:]: v for k, v in cat.items() if k.startswith("s:")}
    return MCResult(scenario=scenario.name, metrics=metrics, samples=samples, wall_s=wall, computed_chunks=computed)


def _open_study_dir(outdir: pathlib.Path, meta: dict, stack: contextlib.ExitStack, dist: Any) -> None:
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
