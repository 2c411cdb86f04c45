"""A closed-loop experiment as data (:class:`Scenario`) and one rollout of it with its metrics.

:func:`rollout` simulates the scenario's closed loop for one sample, :func:`trajectory_metrics` computes
the per-rollout metrics of the :mod:`jaxaero.studies.montecarlo` docstring from the trajectory, and
:func:`rollout_metrics` does both (what :func:`jaxaero.studies.montecarlo.montecarlo` vmaps). All are
re-exported by :mod:`jaxaero.studies.montecarlo`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping, Optional

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero import sim

__all__ = ["Scenario", "rollout", "trajectory_metrics", "rollout_metrics"]

Array = jax.Array
Sample = Any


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


def trajectory_metrics(scenario: Scenario, traj: sim.Trajectory, sample: Sample = None) -> dict[str, Array]:
    """The per-rollout metrics (the :mod:`jaxaero.studies.montecarlo` docstring) of one trajectory."""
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


def rollout_metrics(scenario: Scenario, sample: Sample, key: Array) -> dict[str, Array]:
    """:func:`rollout` followed by :func:`trajectory_metrics` (what :func:`montecarlo` vmaps)."""
    return trajectory_metrics(scenario, rollout(scenario, sample, key), sample)
