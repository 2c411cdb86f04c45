"""The rollout engine: plant + controller (own rate, zero-order hold) + sensor noise + delay.

A closed loop is one ``lax.scan`` over control periods with an inner ``lax.scan`` over plant steps,
so :func:`simulate` works under ``jit``, ``vmap`` (batches of initial states, parameters, gains) and
``grad`` (tuning through rollouts).

Interfaces
----------
plant
    Either a continuous-time vector field ``f(t, x, u) -> xdot`` (integrated by ``integrator``), or a
    :class:`DiscretePlant` whose ``step(t, x, u, dt) -> x_next`` advances one plant step (the
    discretisation (6.24), an MJX step, ...). Disturbances are part of the plant (close over them).
controller
    Either a stateless function ``c(t, y) -> u`` or a :class:`Controller` with
    ``init(x0) -> cstate`` and ``update(t, y, cstate) -> (u, cstate, aux)``, called every
    ``control_dt`` with the measured state ``y`` (state plus optional noise). ``aux`` is any pytree of
    diagnostics (e.g. a ``singular`` flag) and is recorded in the :class:`Trajectory`.

A diverging or non-finite state never propagates NaNs: from the first bad step on, the state is frozen
at its last finite value and ``Trajectory.valid`` turns False; a blow-up in the last control period (no
sample after it) shows in ``Trajectory.valid_final`` (``Trajectory.diverged`` summarises both). An
initial state that is already non-finite or out of bounds is flagged at once (``valid[0]`` False) and
kept as given: the plant never advances it.

Batches: ``jax.vmap`` over :func:`simulate` gives a batched :class:`Trajectory` (leading batch axes on
every field); ``Trajectory.diverged`` reduces over the time axis only, so it is one flag per rollout,
and ``jnp.any(traj.diverged)`` (or ``jnp.mean``) is the batch summary.

Arguments are checked before tracing: a ``dt``, ``t_final``, ``control_dt``, ``x0``, ``max_abs_state``,
``noise_std`` or ``integrator`` out of range raises ``ValueError`` naming the argument and the allowed
range (values traced under ``jit``/``vmap``/``grad`` -- a vmapped noise level, a differentiated bound
-- are not known then and are not checked).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Optional

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxaero._pytree import is_concrete, pytree_dataclass

__all__ = [
    "Controller",
    "DiscretePlant",
    "Trajectory",
    "simulate",
    "rk4_step",
    "rk4_step_scan",
    "euler_step",
    "stateless",
    "integrate",
    "solve_ode",
]

Array = jax.Array


# ----------------------------------------------------------------------------------------------
# integrators


def rk4_step(f: Callable, t: ArrayLike, x: Array, u: Array, dt: float) -> Array:
    """One classical Runge-Kutta step of ``xdot = f(t, x, u)`` with ``u`` held constant."""
    k1 = f(t, x, u)
    k2 = f(t + dt / 2, x + dt / 2 * k1, u)
    k3 = f(t + dt / 2, x + dt / 2 * k2, u)
    k4 = f(t + dt, x + dt * k3, u)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def rk4_step_scan(f: Callable, t: ArrayLike, x: Array, u: Array, dt: float) -> Array:
    """The same RK4 step with the four stages as a ``lax.scan``: ``f`` is traced once instead of four
    times (for very large fields, e.g. a closed loop with a QSF inside, where compile time matters)."""
    cs = jnp.array([0.0, 0.5, 0.5, 1.0], dtype=jnp.result_type(x))
    ws = jnp.array([1.0, 2.0, 2.0, 1.0], dtype=jnp.result_type(x)) / 6.0

    def stage(carry: tuple[Array, Array], cw: tuple[Array, Array]) -> tuple[tuple[Array, Array], None]:
        k_prev, acc = carry
        c, w = cw
        k = f(t + c * dt, x + (c * dt) * k_prev, u)
        return (k, acc + w * k), None

    z = jnp.zeros_like(x)
    (_, acc), _ = jax.lax.scan(stage, (z, z), (cs, ws))
    return x + dt * acc


def euler_step(f: Callable, t: ArrayLike, x: Array, u: Array, dt: float) -> Array:
    """One explicit Euler step (the scheme of (6.24) for a state ``[p, eta, v, omega]``)."""
    return x + dt * f(t, x, u)


_INTEGRATORS = {"rk4": rk4_step, "rk4_scan": rk4_step_scan, "euler": euler_step}


class DiscretePlant(NamedTuple):
    """A plant given by its one-step map ``step(t, x, u, dt) -> x_next``."""

    step: Callable[[Any, Array, Array, Any], Array]


# a plant is a vector field f(t, x, u) -> xdot or a DiscretePlant
PlantLike = Callable[..., Array] | DiscretePlant


class Controller(NamedTuple):
    """A controller with internal state (integrators, estimates, filters).

    ``init(x0) -> cstate``; ``update(t, y, cstate) -> (u, cstate, aux)``.
    """

    init: Callable[[Array], Any]
    update: Callable[[Any, Array, Any], tuple]


# a controller is a stateless c(t, y) -> u or a Controller
ControllerLike = Callable[..., Array] | Controller


def stateless(fn: Callable[[Any, Array], Array]) -> Controller:
    """Wrap ``fn(t, y) -> u`` as a :class:`Controller` with no state and no diagnostics."""
    return Controller(init=lambda x0: (), update=lambda t, y, c: (fn(t, y), c, ()))


def _as_controller(c: ControllerLike) -> Controller:
    return c if isinstance(c, Controller) else stateless(c)


def _check_integrator(integrator: Any) -> None:
    if not isinstance(integrator, str) or integrator not in _INTEGRATORS:
        raise ValueError(f"integrator = {integrator!r} is invalid: must be one of {sorted(_INTEGRATORS)}")


def _as_step(plant: PlantLike, integrator: str) -> Callable[..., Array]:
    if isinstance(plant, DiscretePlant):
        return plant.step
    _check_integrator(integrator)
    stepper = _INTEGRATORS[integrator]
    return lambda t, x, u, dt: stepper(plant, t, x, u, dt)


# ----------------------------------------------------------------------------------------------
# trajectory


@pytree_dataclass
class Trajectory:
    """A closed-loop rollout sampled at the control rate.

    Attributes:
      t: (N,) times of the samples [s].
      x: (N, n) plant state at ``t`` (before the control update at ``t``).
      u: (N, m) input applied on ``[t, t + control_dt)``.
      aux: controller diagnostics, each leaf with leading dimension N.
      valid: (N,) ``valid[k]``: the state has stayed finite and bounded up to ``t[k]``. A blow-up in
        the period ``[t[k], t[k] + control_dt)`` makes ``valid[k + 1:]`` False (``x[k + 1:]`` is then
        the frozen ``x[k]``), so the first False sample is the end of the diverging period.
      x_final: (n,) state at ``t_final``; after a divergence, the frozen last good state.
      valid_final: () the state has stayed finite and bounded up to ``t_final`` (the flag of the
        sample after the last one: a blow-up in the last period turns only this False). ``None`` for
        a hand-built trajectory (then :attr:`diverged` reads ``valid`` alone).
    """

    t: Array
    x: Array
    u: Array
    aux: Any
    valid: Array
    x_final: Array
    valid_final: Any = None

    @property
    def diverged(self) -> Array:
        """True if the state became non-finite or exceeded the bound at any time up to ``t_final``.

        Reduced over the time axis (the last axis of ``valid``) only: shape ``()`` for one rollout,
        ``(B,)`` for a trajectory batched by ``jax.vmap`` (one flag per rollout). The batch summary is
        ``jnp.any(traj.diverged)`` (any rollout diverged) or ``jnp.mean(traj.diverged)`` (the rate).
        """
        bad = ~jnp.all(self.valid, axis=-1)
        return bad if self.valid_final is None else bad | ~jnp.asarray(self.valid_final)


def _bad(x: Array, bound: ArrayLike) -> Array:
    return ~jnp.all(jnp.isfinite(x)) | (jnp.max(jnp.abs(x)) > bound)


def _static_positive(name: str, value: Any) -> float:
    """A static step size or horizon: a finite real number > 0 (``ValueError`` naming it otherwise)."""
    try:
        v = float(value)
    except (TypeError, ValueError, jax.errors.ConcretizationTypeError):
        raise ValueError(
            f"{name} = {value!r} is invalid: {name} must be a finite number > 0 [s] "
            "(a static Python float, not a traced value)"
        ) from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} = {value!r} is invalid: {name} must be a finite number > 0 [s]")
    return v


def _check_bound(name: str, value: Any, allowed: str, ok: Callable[[np.ndarray], bool]) -> None:
    """Check a concrete (not traced) numeric argument; ``ok`` gets it as a float array."""
    if value is None or not is_concrete(value):
        return
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is invalid: {name} must be {allowed}") from None
    if np.any(np.isnan(arr)) or not ok(arr):
        shown = repr(float(arr)) if arr.ndim == 0 else np.array2string(arr, precision=6)
        raise ValueError(f"{name} = {shown} is invalid: {name} must be {allowed}")


def _check_x0(x0: Array) -> None:
    if x0.ndim != 1 or x0.shape[0] < 1:
        raise ValueError(
            f"x0 has shape {x0.shape}; expected (n,) with n >= 1 (one initial state; jax.vmap for a batch)"
        )
    if not jnp.issubdtype(x0.dtype, jnp.floating):
        raise ValueError(
            f"x0 has dtype {x0.dtype}; expected a floating-point state (the plant integrates "
            "it): pass e.g. jnp.asarray(x0, float)"
        )


def simulate(
    plant: PlantLike,
    controller: ControllerLike,
    x0: ArrayLike,
    t_final: float,
    dt: float,
    *,
    control_dt: Optional[float] = None,
    integrator: str = "rk4",
    noise_std: Any = None,
    key: Optional[Array] = None,
    delay_steps: int = 0,
    u0: Optional[Array] = None,
    cstate0: Any = None,
    t0: float = 0.0,
    max_abs_state: float = 1e6,
    remat: bool = False,
    backend: str = "xla",
) -> Trajectory:
    """Roll out a closed loop.

    Args:
      plant: ``f(t, x, u) -> xdot`` or a :class:`DiscretePlant`.
      controller: ``c(t, y) -> u`` or a :class:`Controller`.
      x0: (n,) initial state.
      t_final: horizon [s] (static), finite and >= ``control_dt``; it is rounded to the nearest whole number of
        control periods, ``N = round(t_final / control_dt)``.
      dt: plant step [s] (static), finite and > 0.
      control_dt: controller period [s], an integer multiple of ``dt`` (default ``dt``); the input
        is held constant between updates (zero-order hold).
      integrator: ``"rk4"``, ``"rk4_scan"`` or ``"euler"`` for a continuous-time plant.
      noise_std: optional (n,) or scalar standard deviation (>= 0) of additive Gaussian measurement
        noise on the state the controller sees; needs ``key``.
      key: PRNG key for the noise.
      delay_steps: the input computed at a control update is applied ``delay_steps`` control
        periods later (computational/communication delay); before that ``u0`` is applied.
      u0: (m,) input applied during the initial delay (default zeros).
      cstate0: initial controller state (default ``controller.init(x0)``).
      t0: initial time.
      max_abs_state: a state component beyond this magnitude counts as divergence (> 0; ``inf``: no bound).
      remat: wrap each control period in ``jax.checkpoint``: reverse mode then stores only the scan
        carry per period and recomputes the period's controller and plant steps on the way back
        (bounded memory for gradients through long rollouts); no effect on values or forward mode.
      backend: ``"xla"`` (default), or ``"c"``: the controller update and the period's plant steps
        (unrolled) become one C function generated from their trace (:mod:`jaxaero.codegen`), called
        once per period; the scan, the divergence test and the recording stay in JAX. The same loop to
        rounding, several times faster on a CPU for small programs such as one QSF closed loop.
        Traced values the plant or controller close over (parameters under ``vmap``, gains under
        ``grad``) become inputs of the C code; the period's trace must have no control flow, so pass
        the plain (not ``.compiled()``) controller. Derivatives are those of the XLA loop.

    Returns:
      :class:`Trajectory` with ``N = round(t_final / control_dt)`` samples; ``valid (N,)``, ``diverged ()``
      per rollout (batched by ``vmap``: ``(B, N)``, ``(B,)``).
    """
    dt = _static_positive("dt", dt)
    t_final = _static_positive("t_final", t_final)
    control_dt = dt if control_dt is None else _static_positive("control_dt", control_dt)
    n_sub = int(round(control_dt / dt))
    if n_sub < 1 or abs(n_sub * dt - control_dt) > 1e-9 * max(1.0, control_dt):
        raise ValueError(f"control_dt = {control_dt} is invalid: must be a positive integer multiple of dt = {dt}")
    n_ctrl = int(round(t_final / control_dt))
    if n_ctrl < 1:
        raise ValueError(f"t_final = {t_final} is invalid: must be >= control_dt = {control_dt}")
    if isinstance(delay_steps, bool) or not isinstance(delay_steps, (int, np.integer)) or delay_steps < 0:
        raise ValueError(f"delay_steps = {delay_steps!r} is invalid: must be an int >= 0")
    if not isinstance(plant, DiscretePlant):
        _check_integrator(integrator)
    _check_bound("max_abs_state", max_abs_state, "> 0 (inf: no bound)", lambda a: bool(np.all(a > 0)))
    _check_bound("noise_std", noise_std, ">= 0 and finite", lambda a: bool(np.all((a >= 0) & np.isfinite(a))))
    if noise_std is not None and key is None:
        raise ValueError("noise_std is set but key is None: pass a PRNG key for the sensor noise")

    ctrl = _as_controller(controller)
    step = _as_step(plant, integrator)
    x0 = jnp.asarray(x0)
    _check_x0(x0)
    cstate = ctrl.init(x0) if cstate0 is None else cstate0
    key = jax.random.PRNGKey(0) if key is None else key

    # probe the input shape/dtype once (abstractly) so the delay buffer can be allocated; a state the
    # controller or the plant cannot take (wrong length) is reported as a bad x0, not deep inside them
    try:
        u_shape = jax.eval_shape(lambda: ctrl.update(jnp.asarray(t0, x0.dtype), x0, cstate)[0])
    except (TypeError, ValueError, IndexError) as exc:
        raise ValueError(
            f"x0 has shape {x0.shape}: the controller cannot take it ({type(exc).__name__}: {exc})"
        ) from exc
    try:
        x1_shape = jax.eval_shape(
            lambda: step(jnp.asarray(t0, x0.dtype), x0, jnp.zeros(u_shape.shape, u_shape.dtype), dt)
        )
    except (TypeError, ValueError, IndexError) as exc:
        raise ValueError(f"x0 has shape {x0.shape}: the plant cannot take it ({type(exc).__name__}: {exc})") from exc
    if tuple(x1_shape.shape) != tuple(x0.shape):
        raise ValueError(
            f"x0 has shape {x0.shape}, but the plant returns a state of shape {x1_shape.shape}: "
            "x0 must have the plant's state length"
        )
    u_init = jnp.zeros(u_shape.shape, u_shape.dtype) if u0 is None else jnp.asarray(u0, u_shape.dtype)
    buf0 = jnp.broadcast_to(u_init, (delay_steps,) + u_shape.shape)

    if backend not in ("xla", "c"):
        raise ValueError(f"backend = {backend!r} is invalid: must be 'xla' or 'c'")

    def period_core(
        t: ArrayLike, y: Array, x: Array, cs: Array, buf: Array, unroll: bool
    ) -> tuple[Array, Array, Array, Array, Array]:
        """Controller update on ``y``, the delay buffer, and the period's plant steps from ``x``."""
        u_new, cs_new, aux = ctrl.update(t, y, cs)
        if delay_steps > 0:
            u_apply = buf[0]
            buf = jnp.concatenate([buf[1:], u_new[None]], axis=0)
        else:
            u_apply = u_new
        if unroll:
            x_next = x
            for j in range(n_sub):
                x_next = step(t + j * dt, x_next, u_apply, dt)
        else:

            def plant_step(xc: Array, j: Array) -> tuple[Array, None]:
                return step(t + j * dt, xc, u_apply, dt), None

            x_next, _ = jax.lax.scan(plant_step, x, jnp.arange(n_sub))
        return x_next, cs_new, buf, u_apply, aux

    core: Callable[..., tuple[Array, Any, Array, Array, Any]] = functools.partial(period_core, unroll=False)
    if backend == "c":
        from jaxaero import codegen  # noqa: PLC0415

        sds = lambda a: jax.ShapeDtypeStruct(jnp.shape(a), jnp.result_type(a))  # noqa: E731
        ex: tuple[Any, ...] = (
            jax.ShapeDtypeStruct((), x0.dtype),
            sds(x0),
            sds(x0),
            jax.tree_util.tree_map(sds, cstate),
            sds(buf0),
        )
        # values the plant or controller close over that are traced (a sample's parameters under vmap, a
        # gain under grad) become inputs of the C code (lift_tracers), so one C function serves every
        # sample of a vmapped study and derivatives with respect to them are JAX's
        core = codegen.c_function(
            lambda t, y, x, cs, buf: period_core(t, y, x, cs, buf, True), *ex, name="jaxaero_period", lift_tracers=True
        )

    def control_period(
        carry: tuple[Array, Any, Array, Array, Array], k: Array
    ) -> tuple[tuple[Array, Any, Array, Array, Array], tuple[Array, Array, Array, Any, Array]]:
        x, cs, buf, ok, key = carry
        t = t0 + k * control_dt
        if noise_std is None:
            y = x
        else:
            key, sub = jax.random.split(key)
            y = x + jnp.asarray(noise_std, x.dtype) * jax.random.normal(sub, x.shape, x.dtype)
        x_next, cs_new, buf, u_apply, aux = core(jnp.asarray(t, x.dtype) if backend == "c" else t, y, x, cs, buf)
        bad = _bad(x_next, max_abs_state)
        ok_next = ok & ~bad
        # freeze the state at its last good value instead of propagating NaN/inf
        x_next = jnp.where(ok_next, x_next, x)
        cs_new = jax.tree_util.tree_map(lambda a, b: jnp.where(ok_next, a, b), cs_new, cs)
        return (x_next, cs_new, buf, ok_next, key), (t, x, u_apply, aux, ok)

    # an initial state that is already non-finite or out of bounds is flagged at once and never advanced
    carry0 = (x0, cstate, buf0, ~_bad(x0, max_abs_state), key)
    body = jax.checkpoint(control_period) if remat else control_period
    (xf, _, _, ok_f, _), (ts, xs, us, auxs, oks) = jax.lax.scan(body, carry0, jnp.arange(n_ctrl))
    return Trajectory(t=ts, x=xs, u=us, aux=auxs, valid=oks, x_final=xf, valid_final=ok_f)


def integrate(
    f: Callable, x0: Array, u_fn: Callable, t_final: float, dt: float, *, integrator: str = "rk4", t0: float = 0.0
) -> tuple[Array, Array]:
    """Open-loop integration of ``xdot = f(t, x, u_fn(t))``; returns ``(ts (N+1,), xs (N+1, n))``,
    ``N = round(t_final / dt)`` (``dt``, ``t_final`` finite and > 0)."""
    _check_integrator(integrator)
    stepper = _INTEGRATORS[integrator]
    n = int(round(_static_positive("t_final", t_final) / _static_positive("dt", dt)))
    if n < 1:
        raise ValueError(f"t_final = {t_final} is invalid: must be >= dt = {dt}")

    def body(x: Array, k: Array) -> tuple[Array, Array]:
        t = t0 + k * dt
        xn = stepper(f, t, x, u_fn(t), dt)
        return xn, xn

    _, xs = jax.lax.scan(body, jnp.asarray(x0), jnp.arange(n))
    ts = t0 + dt * jnp.arange(n + 1)
    return ts, jnp.concatenate([jnp.asarray(x0)[None], xs], axis=0)


def solve_ode(
    f: Callable,
    x0: Array,
    t_final: float,
    *,
    u_fn: Callable = lambda t: 0.0,
    ts: Optional[Array] = None,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    t0: float = 0.0,
    max_steps: int = 1_000_000,
) -> tuple[Array, Array]:
    """Adaptive-step integration with diffrax (Dopri8), for reference solutions.

    ``diffrax`` is imported here so that ``import jaxaero`` does not need it.
    """
    import diffrax  # noqa: PLC0415

    term = diffrax.ODETerm(lambda t, x, args: f(t, x, u_fn(t)))
    saveat = diffrax.SaveAt(ts=ts) if ts is not None else diffrax.SaveAt(t1=True)
    sol = diffrax.diffeqsolve(
        term,
        diffrax.Dopri8(),
        t0,
        t_final,
        None,
        jnp.asarray(x0),
        saveat=saveat,
        stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
        max_steps=max_steps,
    )
    return sol.ts, sol.ys
