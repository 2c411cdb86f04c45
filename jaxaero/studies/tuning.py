"""Gradient-based tuning through closed-loop rollouts and parameter identification.

Tuning: a parameter vector ``theta`` (any pytree: gains, log LQR weights, ...) is mapped to controller
gains by ``gains_fn(theta)`` -- e.g. an LQR solve through the differentiable CARE of
:mod:`jaxaero.control.lqr` -- and merged into every sample (``{**sample, **gains_fn(theta)}``), so the
scenario's controller factory reads them. The cost is the mean over a batch of training scenarios of a
differentiable closed-loop cost (default :func:`tracking_cost`: integrated squared output error plus a
weighted squared input); ``jax.grad`` goes through ``sim.simulate`` (two nested ``lax.scan``) and the
CARE (implicit differentiation). :func:`optimize` runs optax; :func:`evaluate` compares on held-out
scenarios.

Identification: :func:`identify` fits physical parameters (mass, drag, ...) of a model
``f(theta, x, u)`` to a recorded trajectory ``(x_k, u_k)`` by gradient descent, either on the one-step
prediction error of an RK4 step (``method="one_step"``, well conditioned, the default) or on the
simulation error of the whole open-loop replay (``method="rollout"``).
"""

from __future__ import annotations

from typing import Any, Callable, Literal, Mapping, Optional

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxaero import sim
from jaxaero.studies.montecarlo import Scenario, rollout, trajectory_metrics

__all__ = ["tracking_cost", "closed_loop_cost", "value_and_grad", "optimize", "evaluate", "identify", "draw_samples"]


def tracking_cost(
    scenario: Scenario,
    traj: sim.Trajectory,
    input_weight: float = 0.0,
    u_ref: ArrayLike | None = None,
    divergence_penalty: float = 1e3,
    max_error: Optional[float] = None,
) -> jax.Array:
    """``mean_t |y(x) - y_d|^2 + input_weight mean_t |u - u_ref|^2`` (+ a penalty if it diverged).

    Differentiable; a diverged rollout (frozen state) adds ``divergence_penalty`` so the optimiser is
    pushed away from it instead of seeing a flat cost. ``max_error``: clip ``|e(t)|`` at this value,
    so that one rollout that ran away (frozen near ``max_abs_state``) does not dominate the batch
    mean by orders of magnitude (its clipped samples carry no gradient).
    """
    yd = jax.vmap(scenario.reference)(traj.t)
    e = jax.vmap(scenario.output)(traj.x) - yd
    e2 = jnp.sum(e**2, axis=-1)
    if max_error is not None:
        e2 = jnp.minimum(e2, jnp.asarray(max_error, e2.dtype) ** 2)
    J = jnp.mean(e2)
    if input_weight:
        du = traj.u if u_ref is None else traj.u - jnp.asarray(u_ref, traj.u.dtype)
        J = J + input_weight * jnp.mean(jnp.sum(du**2, axis=-1))
    return J + divergence_penalty * (1.0 - jnp.mean(traj.valid.astype(J.dtype)))


def draw_samples(sampler: Callable[[jax.Array], Any], n: int, key: jax.Array) -> tuple[Any, jax.Array]:
    """``n`` samples (batched pytree) and noise keys, the same way :func:`montecarlo` draws them."""
    if not int(n) >= 1:
        raise ValueError(f"n = {n} is invalid: n must be >= 1 (an empty batch has a NaN mean cost)")

    def one(i: jax.Array) -> tuple[Any, jax.Array]:
        k = jax.random.fold_in(key, i)
        ks, kn = jax.random.split(k)
        return sampler(ks), kn

    return jax.vmap(one)(jnp.arange(n))


def closed_loop_cost(
    scenario: Scenario,
    gains_fn: Callable[[Any], Mapping[str, Any]],
    cost: Optional[Callable[..., jax.Array]] = None,
    *,
    remat: bool = False,
) -> Callable[..., jax.Array]:
    """``J(theta, samples, keys)``: mean closed-loop cost over a batch of samples.

    ``gains_fn(theta) -> dict`` is evaluated once per call (outside the vmap, so an LQR solve is not
    repeated per rollout) and merged into each sample. ``cost(scenario, traj, sample)`` defaults to
    :func:`tracking_cost`. ``remat``: checkpoint each control period of the rollouts (reverse mode
    stores only the scan carry; see :func:`optimize`'s ``grad``).
    """
    cost = (lambda sc, tj, s: tracking_cost(sc, tj)) if cost is None else cost

    def J(theta: Any, samples: Any, keys: jax.Array) -> jax.Array:
        gains = gains_fn(theta)

        def one(sample: Mapping[str, Any], k: jax.Array) -> jax.Array:
            s = {**sample, **gains}
            return cost(scenario, rollout(scenario, s, k, remat=remat), s)

        return jnp.mean(jax.vmap(one)(samples, keys))

    return J


GRAD_MODES = ("reverse", "forward")


def value_and_grad(loss: Callable[..., jax.Array], mode: str = "reverse") -> Callable[..., tuple[jax.Array, Any]]:
    """``(value, gradient)`` of ``loss(theta, *args)`` w.r.t. ``theta`` by ``mode``:

    * ``"reverse"``: ``jax.value_and_grad`` (one backward pass; stores the rollouts' residuals unless
      the rollouts are checkpointed, ``closed_loop_cost(remat=True)``);
    * ``"forward"``: ``jax.jacfwd`` (one forward pass carrying ``dim(theta)`` tangents, vmapped; no
      stored trajectory, memory independent of the horizon). For a handful of parameters and long
      closed loops of a large control law this compiles in a fraction of the reverse-mode time and
      memory (the full-SLS QSF's figures for both modes are on the studies results page).
    """
    if mode not in GRAD_MODES:
        raise ValueError(f"mode = {mode!r} is invalid: must be one of {GRAD_MODES}")
    if mode == "reverse":
        return jax.value_and_grad(loss)

    def vg(theta: Any, *a: Any) -> tuple[jax.Array, Any]:
        def f(th: Any) -> tuple[jax.Array, jax.Array]:
            v = loss(th, *a)
            return v, v  # the primal rides along as aux (computed once, unbatched)

        g, v = jax.jacfwd(f, has_aux=True)(theta)
        return v, g

    return vg


def optimize(
    loss: Callable[..., jax.Array],
    theta0: Any,
    *,
    optimizer: Any | None = None,
    steps: int = 100,
    args: tuple[Any, ...] = (),
    callback: Optional[Callable[[int, Any, float], Any]] = None,
    progress: bool = False,
    grad: str = "reverse",
    keep_best: bool = False,
) -> tuple[Any, np.ndarray]:
    """Minimise ``loss(theta, *args)`` with optax (default Adam, lr 0.05); the step is jitted.

    ``grad``: ``"reverse"`` or ``"forward"`` mode (:func:`value_and_grad`). Returns ``(theta, history)``
    with ``history`` the loss before each step and after the last (``steps + 1`` values);
    ``keep_best``: return the iterate with the lowest loss in ``history`` instead of the last (for
    losses that jump when a training rollout starts to diverge). Non-finite
    gradients are skipped (``optax.apply_if_finite``), so a singular rollout cannot poison the
    parameters.
    """
    import optax  # noqa: PLC0415

    if steps < 0:
        raise ValueError(f"steps = {steps} is invalid: steps must be >= 0")
    vg_fn = value_and_grad(loss, grad)
    opt = optax.adam(0.05) if optimizer is None else optimizer
    opt = optax.apply_if_finite(opt, max_consecutive_errors=5)
    # strong dtypes: a weakly typed leaf (jnp.asarray(0.1)) comes back strong from the update, and the
    # changed signature would recompile the step (minutes for closed-loop QSF rollouts)
    theta0 = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype=jnp.asarray(a).dtype), theta0)
    state = opt.init(theta0)

    @jax.jit
    def step(theta: Any, state: Any, *a: Any) -> tuple[Any, Any, jax.Array]:
        val, g = vg_fn(theta, *a)
        upd, state = opt.update(g, state, theta)
        return optax.apply_updates(theta, upd), state, val

    theta = theta0
    hist = []
    it = range(steps)
    if progress:
        from tqdm.auto import tqdm  # noqa: PLC0415

        it = tqdm(it, desc="optimize")
    best = (np.inf, theta0)
    for k in it:
        prev = theta
        theta, state, val = step(theta, state, *args)
        hist.append(float(val))
        if hist[-1] < best[0]:
            best = (hist[-1], prev)  # val is the loss of the iterate before the update
        if callback is not None:
            callback(k, theta, float(val))
    # the final loss from the same compiled step (its update is discarded): no second compile
    hist.append(float(step(theta, state, *args)[2]))
    if keep_best and not hist[-1] <= best[0]:
        return best[1], np.asarray(hist)
    return theta, np.asarray(hist)


def evaluate(
    scenario: Scenario,
    gains: Mapping[str, Any],
    samples: Any,
    keys: jax.Array,
    cost: Optional[Callable[..., jax.Array]] = None,
    *,
    chunk: Optional[int] = None,
) -> dict[str, np.ndarray]:
    """Per-rollout cost and metrics of fixed ``gains`` on a batch of (held-out) samples (numpy dict).

    ``samples``: a batched pytree (leading axis B), ``keys (B, ...)`` the noise keys (e.g. from
    :func:`draw_samples`). ``chunk``: rollouts per compiled batch (default: all B in one); the last chunk
    is padded. In a ``jax.distributed`` program (:mod:`jaxaero.studies.distributed`) chunk ``k`` is
    evaluated by process ``k mod P`` and every process returns all B rows, bit-identical to one process
    with the same ``chunk``.
    """
    from jaxaero.studies import distributed as dist  # noqa: PLC0415

    cost = (lambda sc, tj, s: tracking_cost(sc, tj)) if cost is None else cost
    n = int(jax.tree_util.tree_leaves(keys)[0].shape[0])
    chunk = n if chunk is None else chunk
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ValueError(f"chunk = {chunk!r} is invalid: chunk must be an int >= 1")
    chunk = int(min(chunk, n))
    n_chunks = -(-n // chunk)

    # gains are an argument, not a constant: the thesis and the tuned gains share one program
    @jax.jit
    def run(gains: Mapping[str, Any], samples: Any, keys: jax.Array) -> dict[str, jax.Array]:
        def one(sample: Mapping[str, Any], k: jax.Array) -> dict[str, jax.Array]:
            s = {**sample, **gains}
            tj = rollout(scenario, s, k)
            m = trajectory_metrics(scenario, tj, s)
            m["cost"] = cost(scenario, tj, s)
            return m

        return jax.vmap(one)(samples, keys)

    def rows(c: int) -> tuple[Any, Any]:
        idx = np.minimum(np.arange(c * chunk, (c + 1) * chunk), n - 1)  # the last chunk padded
        return jax.tree_util.tree_map(lambda a: jnp.asarray(a)[idx], (samples, keys))

    local = {c: {k: np.asarray(v) for k, v in run(gains, *rows(c)).items()} for c in dist.owned_items(n_chunks)}
    if jax.process_count() > 1:
        parts = dist.gather_items(n_chunks, local, jax.eval_shape(run, gains, *rows(0)))
    else:
        parts = [local[c] for c in range(n_chunks)]
    return {k: np.concatenate([p[k] for p in parts])[:n] for k in parts[0]}


def identify(
    f: Callable[..., jax.Array],
    theta0: Any,
    ts: ArrayLike,
    xs: ArrayLike,
    us: ArrayLike,
    *,
    method: Literal["one_step", "rollout"] = "one_step",
    steps: int = 300,
    optimizer: Any | None = None,
    scale: ArrayLike | None = None,
    integrator: Literal["rk4", "euler"] = "rk4",
) -> tuple[Any, np.ndarray]:
    """Fit parameters ``theta`` of ``xdot = f(theta, x, u)`` to a recorded trajectory by gradient.

    Args:
      f: model vector field; ``theta`` any pytree (use log-parameters to keep masses/drags positive).
      theta0: initial guess.
      ts: (N,) sample times [s], uniformly spaced (dt = ts[1] - ts[0]).
      xs: (N, n) measured states; us: (N, m) inputs held on ``[t_k, t_k+1)``.
      method: ``"one_step"`` -- mean squared one-step RK4 prediction error
        ``|x_{k+1} - Phi_dt(x_k, u_k)|^2``; ``"rollout"`` -- open-loop replay from ``x_0`` with the
        recorded inputs, mean squared state error.
      scale: (n,) per-state normalisation (default: the std of each state over the record, floored).
      steps, optimizer: as for :func:`optimize` (default Adam, lr 0.05); ``optimizer="lbfgs"`` uses
        optax's L-BFGS with line search (better on ill-conditioned fits such as a mass split).

    Returns:
      ``(theta, history)``.
    """
    if method not in ("one_step", "rollout"):
        raise ValueError(f"method = {method!r} is invalid: must be 'one_step' or 'rollout'")
    xs = jnp.asarray(xs)
    us = jnp.asarray(us)
    ts = jnp.asarray(ts)
    if xs.shape[0] != us.shape[0] or xs.shape[0] != ts.shape[0] or xs.shape[0] < 2:
        raise ValueError(f"ts {ts.shape}, xs {xs.shape}, us {us.shape} must share a leading length N >= 2")
    dt = float(ts[1] - ts[0])
    tn = np.asarray(ts)
    ulp = 8 * np.finfo(tn.dtype if np.issubdtype(tn.dtype, np.floating) else float).eps * np.max(np.abs(tn))
    if not (np.isfinite(dt) and dt > 0) or not np.allclose(np.diff(tn), dt, rtol=1e-6, atol=ulp):
        raise ValueError(f"ts is invalid: sample times must be increasing and uniformly spaced (ts[1] - ts[0] = {dt})")
    if integrator not in ("rk4", "euler"):
        raise ValueError(f"integrator = {integrator!r} is invalid: must be 'rk4' or 'euler'")
    if steps < 0:
        raise ValueError(f"steps = {steps} is invalid: steps must be >= 0")
    stepper = {"rk4": sim.rk4_step, "euler": sim.euler_step}[integrator]
    if scale is None:
        scale = jnp.maximum(jnp.std(xs, axis=0), 1e-3 * (jnp.max(jnp.abs(xs)) + 1e-12))
    sc = jnp.asarray(scale, xs.dtype)

    if method == "one_step":

        def loss(theta: Any) -> jax.Array:
            fx = lambda t, x, u: f(theta, x, u)
            pred = jax.vmap(lambda t, x, u: stepper(fx, t, x, u, dt))(ts[:-1], xs[:-1], us[:-1])
            # normalise by the state's per-step change so residuals of all components count; dt^2
            # keeps the loss O(1) for one-step errors that scale with dt
            return jnp.mean(((pred - xs[1:]) / (sc * dt)) ** 2)
    else:

        def loss(theta: Any) -> jax.Array:
            fx = lambda t, x, u: f(theta, x, u)

            def body(x: jax.Array, k: jax.Array) -> tuple[jax.Array, jax.Array]:
                xn = stepper(fx, ts[k], x, us[k], dt)
                return xn, xn

            _, pred = jax.lax.scan(body, xs[0], jnp.arange(xs.shape[0] - 1))
            return jnp.mean(((pred - xs[1:]) / sc) ** 2)

    if optimizer == "lbfgs":
        return _lbfgs(loss, theta0, steps)
    return optimize(loss, theta0, optimizer=optimizer, steps=steps)


def _lbfgs(loss: Callable[..., jax.Array], theta0: Any, steps: int) -> tuple[Any, np.ndarray]:
    """L-BFGS with zoom line search (optax), for the smooth, often ill-conditioned identification losses."""
    import optax  # noqa: PLC0415

    opt = optax.lbfgs()
    vg = optax.value_and_grad_from_state(loss)

    @jax.jit
    def step(theta: Any, state: Any) -> tuple[Any, Any, jax.Array]:
        val, g = vg(theta, state=state)
        upd, state = opt.update(g, state, theta, value=val, grad=g, value_fn=loss)
        return optax.apply_updates(theta, upd), state, val

    # strong dtypes, as in :func:`optimize`: a weakly typed leaf of theta0 (jnp.asarray(0.0)) or of optax's
    # initial state (its line-search info, the stored params) comes back strong from the step, and each
    # changed signature recompiled the step (three compiles of the whole loss and its gradient)
    strong = lambda tree: jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype=jnp.asarray(a).dtype), tree)  # noqa: E731
    theta0 = strong(theta0)
    theta, state, hist = theta0, strong(opt.init(theta0)), []
    for _ in range(steps):
        theta, state, val = step(theta, state)
        hist.append(float(val))
    hist.append(float(jax.jit(loss)(theta)))
    return theta, np.asarray(hist)
