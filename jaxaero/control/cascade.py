"""Multi-rate cascades: an outer loop that sends set points to an inner loop, each at its own rate.

The thesis's Chapter 4 controller is such a cascade: the outer-loop QSF (4.24)-(4.29) runs at 50 Hz and
returns a force, which the PX4 attitude and rate loops track at 250 Hz (Section 4.3.1); the SITL
studies fly the same structure on the MJX plant. :func:`cascade` composes any outer loop with any
inner loop into one :class:`jaxaero.sim.Controller` that runs at the inner rate:

* the **outer loop** is a :class:`jaxaero.sim.Controller` (``init(y0) -> state``,
  ``update(t, y, state) -> (setpoint, state, aux)``); it is called on every ``n``-th inner period,
  ``n = outer_dt / inner_dt``, starting with the first, and its set point is held in between
  (zero-order hold);
* the **inner loop** is an :class:`InnerLoop` (``init(y0) -> state``,
  ``update(t, y, setpoint, state) -> (u, state, aux)``): it takes the held set point as an input, so
  no set point travels through a callback or a closure written during tracing.

:func:`with_setpoint_map` adapts an inner loop to a set point of another kind, converted at the inner
rate (for example the outer loop's force, turned into an attitude set point at the current attitude
by :func:`jaxaero.control.px4.force_setpoint_map`).

Everything is a pure function of its arguments, so the cascade works under ``jit``, ``vmap`` (the
outer update becomes a select under a batch) and ``grad``.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from jaxaero import sim

__all__ = ["InnerLoop", "cascade", "with_setpoint_map", "rate_ratio"]


class InnerLoop(NamedTuple):
    """A loop that tracks a set point given as an input.

    ``init(y0) -> state``; ``update(t, y, setpoint, state) -> (u, state, aux)`` with ``aux`` a dict of
    diagnostics (recorded by :func:`jaxaero.sim.simulate`).
    """

    init: Callable[[jax.Array], Any]
    update: Callable[[Any, jax.Array, Any, Any], tuple]


def rate_ratio(outer_dt: float, inner_dt: float) -> int:
    """``outer_dt / inner_dt`` as an integer; ``ValueError`` naming both if it is not one (or not positive)."""
    outer_dt, inner_dt = float(outer_dt), float(inner_dt)
    if not inner_dt > 0.0:
        raise ValueError(f"inner_dt = {inner_dt} is invalid: must be > 0")
    n = int(round(outer_dt / inner_dt))
    if n < 1 or abs(n * inner_dt - outer_dt) > 1e-9 * max(1.0, outer_dt):
        raise ValueError(
            f"outer_dt = {outer_dt} is invalid: must be a positive integer multiple of inner_dt = {inner_dt}"
        )
    return n


def _flag(aux: Any) -> Optional[jax.Array]:
    """The ``singular`` flag of a loop's diagnostics (a dict key or an attribute), or None."""
    if isinstance(aux, dict):
        return aux.get("singular")
    return getattr(aux, "singular", None)


def cascade(
    outer: sim.Controller,
    inner: InnerLoop,
    *,
    outer_dt: float,
    inner_dt: float,
    measure: Optional[Callable[[jax.Array], jax.Array]] = None,
) -> sim.Controller:
    """The two loops as one :class:`jaxaero.sim.Controller`; simulate it with ``control_dt = inner_dt``.

    Args:
      outer: the outer loop (a ``sim.Controller``), called every ``outer_dt`` [s].
      inner: the inner loop, called every ``inner_dt`` [s] with the held outer output as its set point.
      outer_dt, inner_dt: the two periods; ``outer_dt`` must be an integer multiple of ``inner_dt``.
      measure: optional map from the measured plant state to the state both loops see (e.g. an MJX
        state to the analytic 16-state of :mod:`jaxaero.models.sls`), applied once per inner period.

    Returns:
      A controller whose ``aux`` is the inner loop's dict plus ``setpoint`` (the held outer output) and
      ``singular`` (the inner flag OR the outer flag of the last outer update, where either has one).
    """
    n = rate_ratio(outer_dt, inner_dt)
    see = (lambda y: y) if measure is None else measure

    def init(x0: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
        y0 = see(x0)
        ocs = outer.init(y0)
        sp, _, oaux = outer.update(0.0, y0, ocs)  # the held value before the first update (shapes)
        flag = _flag(oaux)
        flag = jnp.asarray(False) if flag is None else jnp.asarray(flag)
        return (jnp.zeros((), jnp.int32), ocs, sp, flag, inner.init(y0))

    def update(
        t: ArrayLike, y: jax.Array, state: jax.Array
    ) -> tuple[Any, tuple[Any, Any, Any, Any, Any], dict[str, Any]]:
        k, ocs, sp, flag, ics = state
        yy = see(y)

        def refresh(_: Any) -> tuple[jax.Array, jax.Array, jax.Array]:
            sp2, ocs2, oaux = outer.update(t, yy, ocs)
            f2 = _flag(oaux)
            return sp2, ocs2, (flag if f2 is None else jnp.asarray(f2))

        sp, ocs, flag = jax.lax.cond(k % n == 0, refresh, lambda _: (sp, ocs, flag), None)
        u, ics, iaux = inner.update(t, yy, sp, ics)
        aux = dict(iaux, setpoint=sp)
        inner_flag = _flag(iaux)
        aux["singular"] = flag if inner_flag is None else (flag | inner_flag)
        return u, (k + 1, ocs, sp, flag, ics), aux

    return sim.Controller(init=init, update=update)


def with_setpoint_map(inner: InnerLoop, setpoint_map: Callable[[Any, jax.Array, Any], Any]) -> InnerLoop:
    """``inner`` fed with ``setpoint_map(t, y, s)`` where ``s`` is the set point it receives: the
    conversion runs at the inner rate, on the current measurement."""

    def update(t: ArrayLike, y: jax.Array, s: jax.Array, state: jax.Array) -> tuple[Any, ...]:
        return inner.update(t, y, setpoint_map(t, y, s), state)

    return InnerLoop(init=inner.init, update=update)
