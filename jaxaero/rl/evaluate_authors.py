"""Closed-loop evaluation of policies trained under the Chapter 6 code's protocol (:class:`AuthorsEnvConfig`).

The policies of ``jaxaero reproduce ch6-authors`` act every 10 ms on the plant of
:class:`jaxaero.rl.envs.AuthorsHoverEnv`: the voltage-driven quadrotor of :mod:`jaxaero.models.rlschool`
(16 sensor values in, four actions in ``[-1, 1]`` mapped to ``[0.1, 15]`` V out) or, with ``plant="thesis"``,
(6.23) stepped by (6.24) (the state in, ``[u, tau]`` out). This module flies a *deterministic* policy (the
mean action of the Gaussian (6.10)) in exactly that env physics: ``config.n_substeps`` physics steps of
``config.dt`` = 1 ms per action, the action held in between, the env's termination (the ground ``height``
below the reset point, the failure bounds, a non-finite state or action; the state is frozen from then on).
One action lasts ``n_substeps * dt`` of simulated time (9 ms with the training code's 9 substeps), so a
test of ``T`` seconds is ``K = round(T / (n_substeps dt))`` actions.

Policies: :class:`Policy` ``(init() -> carry, apply(obs, carry) -> (action, carry))``; a plain callable
``obs -> action`` is a stateless one (:func:`as_policy`); :func:`mean_policy` is the network's mean action.
Everything here is pure in the policy's parameters: ``jax.vmap(lambda p: hover_test(mean_policy(p), ...))``
evaluates every run of a study in one program.

Hover test (Section 6.3.3, Figs. 6.7-6.10): the target is the reset point (the origin of the plant's frame,
``height`` above the ground). Starts (:func:`hover_starts`) are ``[p, eta, v, omega] (12,)`` vectors read in the
plant's own frames (``eta`` the ZYX Euler angles [roll, pitch, yaw] of the body; z up for ``rlschool``, NED for
``thesis``): the reset itself (at rest at the target), ``p(0) = [1, 1, 0]`` m from it at rest, and the perturbed
starts of the (6.23) hover test (:func:`jaxaero.rl.tasks.hover_initial_states`). The rotors of the voltage
plant start stopped, as at the training reset (``rotor_speed``). Metrics per start (:func:`hover_metrics`):

* ``final_pos_err`` |p(T)| [m] (error to the target at the last sample, ``t = K n_substeps dt``),
* ``max_err_last`` max |p| over the samples of the last ``ss_window`` = 2 s [m],
* ``final_speed`` |v(T)| [m/s], ``final_tilt`` max(|roll|, |pitch|) at T [rad],
* ``stayed_up``: never terminated; ``success``: stayed up and ends inside the (6.23) hover test's success
  box (:func:`jaxaero.rl.tasks.hover_success`: |p| < 0.2 m, |v| < 0.1 m/s, tilt < 5 deg),
* the oscillation metrics of :func:`jaxaero.rl.evaluate.input_oscillation` on the *wrench* ``[T, tau]``
  (total thrust [N], body torque [N m]) of every control period. For ``thesis`` it is the commanded input
  (the plant applies it exactly); for ``rlschool`` it is what the rotors produce, from the plant's own
  equations (:func:`rotor_wrench`: ``T = sum_i T_i`` and ``tau = sum_i r_i x T_i e3 + [0, 0, -M1 + M2 - M3 +
  M4]``), averaged over the period's substeps, so r_a, r_b and r_c are compared on the same quantity on both plants.

Figure-8 (Fig. 6.11, :func:`figure8_tracking`): the reference of :func:`jaxaero.rl.tasks.figure8` (the one
the (6.23) evaluation flies; in the z-up frame of ``rlschool`` its third coordinate is negated, so it keeps
its altitude, 2 to 6 m above the reset point), from rest on the reference at t = 0. A hover policy tracks it
the way the thesis's policy does: it is fed the observation of the state *relative to the moving reference
point*, position minus ``p_r(t)`` and velocity minus ``v_r(t)`` (the latter clipped per axis as in
:func:`jaxaero.rl.evaluate.tracking`), so at a constant reference this is exactly the hover task shifted.
RMSE ``sqrt(mean_k |p_k - p_r(t_k)|^2)`` over the samples before each action (as
:class:`jaxaero.sim.Trajectory`). :func:`pd_figure8` is the baseline PD (6.29) on the same reference on the
(6.23) model (:func:`jaxaero.rl.evaluate.pd_baseline`). For the voltage plant no PD is flown: (6.29) commands
``[u, tau]``, and turning it into voltages needs the rotor mixer inverted through the motor dynamics (a
0.17 s lag the PD's gains were not tuned for), so the RL policy's RMSE there is compared with the PD on (6.23).

Shapes: one start per call of :func:`rollout`; the tests vmap over starts; units SI.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple, Union

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike, DTypeLike

from jaxaero.models import quadrotor as quad
from jaxaero.models import rlschool as rls
from jaxaero.models.rotations import euler_to_R
from jaxaero.rl import evaluate as ev
from jaxaero.rl import networks as nets
from jaxaero.rl import tasks
from jaxaero.rl.envs import P0, AuthorsEnvConfig, AuthorsHoverEnv, EnvConfig, action_to_input

__all__ = [
    "Policy",
    "PolicyLike",
    "as_policy",
    "mean_policy",
    "hover_starts",
    "initial_state",
    "n_actions",
    "rotor_wrench",
    "rollout",
    "hover_metrics",
    "hover_test",
    "plant_reference",
    "figure8_tracking",
    "pd_figure8",
    "SS_WINDOW",
    "METRICS",
]

SS_WINDOW = ev.SS_WINDOW  # s, the last part of the hover test where the steady-state metrics are taken
#: the per-start metrics of :func:`hover_metrics` (each ``(n,)``)
METRICS = ("final_pos_err", "max_err_last", "final_speed", "final_tilt", "stayed_up", "success") + ev.OSC_METRICS


class Policy(NamedTuple):
    """A deterministic policy with an optional carry: ``init() -> carry``, ``apply(obs, carry) -> (action (4,),
    carry)``; actions in ``[-1, 1]^4`` as the env takes them."""

    init: Callable[[], Any]
    apply: Callable[[jax.Array, Any], tuple[jax.Array, Any]]


#: a :class:`Policy` or a stateless ``obs -> action`` callable
PolicyLike = Union[Policy, Callable[[jax.Array], jax.Array]]


def as_policy(policy: PolicyLike) -> Policy:
    """A :class:`Policy` from a stateless ``obs -> action`` callable (a :class:`Policy` is returned as is)."""
    if isinstance(policy, Policy):
        return policy
    if not callable(policy):
        raise ValueError(f"policy = {policy!r} is invalid: must be a Policy or a callable obs -> action")
    return Policy(init=lambda: (), apply=lambda obs, c: (policy(obs), c))


def mean_policy(params: Any) -> Policy:
    """The deterministic policy of the network ``params``: the mean ``mu(obs)`` of the Gaussian (6.10)."""
    return as_policy(lambda obs: nets.actor_mean(params, obs))


def n_actions(config: AuthorsEnvConfig, t_final: float) -> int:
    """Actions in ``t_final`` seconds of simulated time: ``round(t_final / (n_substeps dt))``, at least 1."""
    if not t_final > 0:
        raise ValueError(f"t_final = {t_final} is invalid: must be > 0 s")
    return max(1, int(round(t_final / (config.n_substeps * config.dt))))


def _params(config: AuthorsEnvConfig, plant_params: Any) -> Any:
    return AuthorsHoverEnv(config, params=plant_params).params


def hover_starts(n: int = tasks.HOVER_N, seed: int = tasks.HOVER_SEED, dtype: DTypeLike = jnp.float32) -> jax.Array:
    """The hover-test starts ``(n + 2, 12)`` = ``[p, eta, v, omega]`` relative to the reset point: row 0 the
    reset itself (at rest at the target), row 1 ``p = [1, 1, 0]`` m at rest, then the ``n`` perturbed starts
    of :func:`jaxaero.rl.tasks.hover_initial_states` (``n = 0``: the first two only)."""
    if int(n) != n or n < 0:
        raise ValueError(f"n = {n!r} is invalid: must be an integer >= 0")
    fixed = jnp.zeros((2, 12), dtype).at[1, 0:3].set(jnp.asarray(P0, dtype))
    if n == 0:
        return fixed
    return jnp.concatenate([fixed, tasks.hover_initial_states(int(n), seed, dtype)], axis=0)


def initial_state(
    config: AuthorsEnvConfig, s12: ArrayLike, *, rotor_speed: ArrayLike | None = 0.0, plant_params: Any = None
) -> Any:
    """The plant's state at ``s12 = [p, eta, v, omega] (12,)`` read in its own frames.

    ``thesis``: ``s12`` itself. ``rlschool``: ``R`` from the ZYX angles ``eta``, rotors at ``rotor_speed``
    [rad/s] (0: stopped, as at the training reset; ``None``: the hover speed ``sqrt(m g / (4 c0))``)."""
    s12 = jnp.asarray(s12)
    if s12.shape != (12,):
        raise ValueError(f"s12 has shape {s12.shape}; expected (12,) = [p, eta, v, omega]")
    if config.plant == "thesis":
        return s12
    P = _params(config, plant_params)
    dt_ = s12.dtype
    w = jnp.sqrt(P.m * P.g / (4.0 * P.ct[0])) if rotor_speed is None else rotor_speed
    z3 = jnp.zeros(3, dt_)
    return rls.RLSchoolState(
        p=s12[0:3],
        v=s12[6:9],
        R=euler_to_R(s12[3:6]).astype(dt_),
        omega=s12[9:12],
        w_r=jnp.full(4, w, dt_),
        power=jnp.zeros((), dt_),
        tau_prop=z3,
    )


def rotor_wrench(x: rls.RLSchoolState, x_next: rls.RLSchoolState, params: rls.RLSchoolParams) -> jax.Array:
    """``[T, tau] (4,)`` produced by the rotors in the step ``x -> x_next`` of :func:`jaxaero.models.rlschool.substep`:
    total thrust ``T = sum_i T_i`` [N] with ``T_i = c0 w_i+^2 + c1 w_i+ v1_i + c2 sign(v1_i) v1_i^2`` (the step's
    new rotor speeds and the inflow of the state at its start) and the body torque ``tau_prop`` [N m] of the
    step (thrust moments and motor reactions)."""
    dt_ = x.p.dtype
    ct = jnp.asarray(params.ct, dt_)
    rot = jnp.asarray(params.rotors, dt_)
    v_b = rls._inv3(x.R) @ x.v
    arm = jnp.sqrt(jnp.sum(rot**2, axis=1))
    v1 = v_b[2] + (x.omega[0] * rot[:, 1] - x.omega[1] * rot[:, 0]) * arm
    w = x_next.w_r
    thrust = ct[0] * w * w + ct[1] * w * v1 + ct[2] * v1 * v1 * jnp.where(v1 > 0, 1.0, -1.0).astype(dt_)
    return jnp.concatenate([jnp.sum(thrust)[None], x_next.tau_prop])


def _pose(config: AuthorsEnvConfig, x: Any) -> jax.Array:
    """``[p, eta, v, omega] (12,)`` of a plant state (eta = [roll, pitch, yaw])."""
    if config.plant == "thesis":
        return x
    pitch, roll, yaw = rls.euler_pitch_roll_yaw(x.R)
    return jnp.concatenate([x.p, jnp.stack([roll, pitch, yaw]), x.v, x.omega])


def _shifted(config: AuthorsEnvConfig, x: Any, p_r: jax.Array, v_r: jax.Array) -> Any:
    if config.plant == "thesis":
        return x.at[0:3].add(-p_r).at[6:9].add(-v_r)
    return dataclasses.replace(x, p=x.p - p_r, v=x.v - v_r)


def _obs(config: AuthorsEnvConfig, x: Any, params: Any) -> jax.Array:
    if config.plant == "rlschool":
        return rls.observation(x, params, config.height).astype(x.p.dtype)
    return x


def _leaves_finite(x: Any) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in jax.tree_util.tree_leaves(x)]))


def rollout(
    policy: PolicyLike,
    config: AuthorsEnvConfig,
    x0: Any,
    n: int,
    *,
    plant_params: Any = None,
    ref: Callable[..., jax.Array] | None = None,
    vel_err_clip: float | None = None,
) -> dict:
    """Fly ``policy`` for ``n`` actions from the plant state ``x0`` in the physics of :class:`AuthorsHoverEnv`.

    Each action: observe (relative to ``ref(t)``, a ``(3,)`` position in the plant's frame, when given: position
    minus ``p_r``, velocity minus ``v_r = dp_r/dt`` by ``jax.jvp``, clipped per axis to ``vel_err_clip`` m/s),
    act, hold the action for ``n_substeps`` steps of ``dt``, then the env's termination test; after a
    termination the state is frozen. Returns a dict:

    * ``t (n + 1,)`` [s], ``pose (n + 1, 12)`` ``[p, eta, v, omega]`` at the start of each action and at the end,
    * ``action (n, 4)``, ``wrench (n, 4)`` ``[T N, tau N m]`` mean over each action's substeps (module docstring),
    * ``done (n + 1,)`` terminated by ``t[k]``, ``p_ref (n + 1, 3)`` (zeros without ``ref``), ``x_final``.
    """
    c = config
    pol = as_policy(policy)
    P = _params(c, plant_params)
    dt_ = jax.tree_util.tree_leaves(x0)[0].dtype
    period = c.n_substeps * c.dt
    if int(n) != n or n < 1:
        raise ValueError(f"n = {n!r} is invalid: must be an integer >= 1 (actions)")

    def reference(t):
        if ref is None:
            z = jnp.zeros(3, dt_)
            return z, z
        p_r, v_r = jax.jvp(ref, (t,), (jnp.ones_like(t),))
        return p_r.astype(dt_), v_r.astype(dt_)

    def crashed_of(x):
        if c.plant == "rlschool":
            p, v, om, dz = x.p, x.v, x.omega, x.p[2]
        else:
            p, v, om, dz = x[0:3], x[6:9], x[9:12], -x[2]
        bad = (jnp.linalg.norm(p) > c.fail_range) | (jnp.linalg.norm(v) > c.fail_velocity)
        bad |= jnp.linalg.norm(om) > c.fail_omega
        return bad | (c.height + dz < 0.0)

    def body(carry, k):
        x, done, pc = carry
        t = (k * period).astype(dt_)
        p_r, v_r = reference(t)
        if ref is not None and vel_err_clip is not None:
            v_seen = jnp.clip(_pose(c, x)[6:9] - v_r, -vel_err_clip, vel_err_clip)
            v_r = _pose(c, x)[6:9] - v_seen
        a, pc = pol.apply(_obs(c, _shifted(c, x, p_r, v_r), P), pc)
        a = jnp.asarray(a, dt_)
        finite_in = jnp.all(jnp.isfinite(a))
        a = jnp.where(finite_in, a, 0.0)
        if c.plant == "rlschool":
            U = rls.voltage_from_action(a, P)

            def sub(xs, _):
                xn = rls.substep(xs, U, P)
                return xn, rotor_wrench(xs, xn, P)

            xn, w = jax.lax.scan(sub, x, None, length=c.n_substeps, unroll=c.physics_unroll)
            wrench = jnp.mean(w, axis=0)
        else:
            uin = action_to_input(a, P, c)
            xn = jax.lax.scan(
                lambda s, _: (quad.step(s, uin, P, c.dt), None), x, None, length=c.n_substeps, unroll=c.physics_unroll
            )[0]
            wrench = uin
        finite = _leaves_finite(xn)
        xn = jax.tree_util.tree_map(lambda a_, b_: jnp.where(finite, a_, b_), xn, x)
        now = crashed_of(xn) | ~finite | ~finite_in
        # frozen after a termination: the metrics then describe where the flight ended
        xn = jax.tree_util.tree_map(lambda a_, b_: jnp.where(done, b_, a_), xn, x)
        wrench = jnp.where(done, jnp.zeros_like(wrench), wrench)
        done_n = done | now
        return (xn, done_n, pc), (_pose(c, x), a, wrench, done, p_r)

    init = (x0, jnp.array(False), pol.init())
    (xf, df, _), (poses, acts, wr, dones, prs) = jax.lax.scan(body, init, jnp.arange(int(n)))
    t_end = jnp.asarray(int(n) * period, dt_)
    pf, _ = reference(t_end)
    ts = jnp.arange(int(n) + 1).astype(dt_) * jnp.asarray(period, dt_)
    return {
        "t": ts,
        "pose": jnp.concatenate([poses, _pose(c, xf)[None]], axis=0),
        "action": acts,
        "wrench": wr,
        "done": jnp.concatenate([dones, df[None]]),
        "p_ref": jnp.concatenate([prs, pf[None]], axis=0),
        "x_final": xf,
    }


def hover_metrics(
    pose: jax.Array, wrench: jax.Array, done: jax.Array, control_dt: float, ss_window: float = SS_WINDOW
) -> dict:
    """The hover test's metrics of one flight (module docstring), target the origin.

    ``pose (K + 1, 12)`` ``[p, eta, v, omega]`` at the start of each period and the end, ``wrench (K, 4)``
    ``[T, tau]`` per period, ``done (K + 1,)``, ``control_dt`` [s] the period. The last ``ss_window`` s are the
    last ``round(ss_window / control_dt)`` samples of ``pose`` (the end included). Returns scalars
    (:data:`METRICS`)."""
    if not control_dt > 0:
        raise ValueError(f"control_dt = {control_dt} is invalid: must be > 0 s")
    n_ss = max(1, int(round(ss_window / control_dt)))
    pf = pose[-1]
    err = jnp.linalg.norm(pose[:, 0:3], axis=-1)
    stayed = ~done[-1]
    out = {
        "final_pos_err": err[-1],
        "max_err_last": jnp.max(err[-n_ss:]),
        "final_speed": jnp.linalg.norm(pf[6:9]),
        "final_tilt": jnp.max(jnp.abs(pf[3:5])),
        "stayed_up": stayed,
        "success": tasks.hover_success(pf[None], (~stayed)[None])[0],
    }
    osc = ev.input_oscillation(wrench[None], pose[None], control_dt, ss_window)
    out.update({k: v[0] for k, v in osc.items()})
    return out


def hover_test(
    policy: PolicyLike,
    config: AuthorsEnvConfig,
    starts: ArrayLike | None = None,
    *,
    t_final: float = tasks.HOVER_T,
    rotor_speed: ArrayLike | None = 0.0,
    plant_params: Any = None,
    trajectories: bool = True,
) -> dict:
    """The hover test of ``policy`` from ``starts (n, 12)`` (default :func:`hover_starts`), for ``t_final`` s.

    Returns the :data:`METRICS` as ``(n,)`` arrays and, with ``trajectories``, ``t (K + 1,)``,
    ``pose (n, K + 1, 12)``, ``wrench (n, K, 4)``, ``done (n, K + 1)``. Pure (jit it; vmap it over policies)."""
    starts = hover_starts() if starts is None else jnp.asarray(starts)
    if starts.ndim != 2 or starts.shape[1] != 12:
        raise ValueError(f"starts has shape {starts.shape}; expected (n, 12) = [p, eta, v, omega] per start")
    n = n_actions(config, t_final)
    cdt = config.n_substeps * config.dt

    def one(s12):
        x0 = initial_state(config, s12, rotor_speed=rotor_speed, plant_params=plant_params)
        tr = rollout(policy, config, x0, n, plant_params=plant_params)
        m = hover_metrics(tr["pose"], tr["wrench"], tr["done"], cdt)
        if trajectories:
            m.update({k: tr[k] for k in ("pose", "wrench", "done")})
        return m, tr["t"]

    out, t = jax.vmap(one)(starts)
    if trajectories:
        out["t"] = t[0]
    return out


def plant_reference(
    config: AuthorsEnvConfig, ref: Callable[..., jax.Array] = tasks.figure8
) -> Callable[..., jax.Array]:
    """``ref`` (NED, as the (6.23) evaluation) in the plant's frame: itself for ``thesis``; for ``rlschool``
    (z up) ``[r1, r2, -r3]``, the same curve at the same altitude above the reset point."""
    if config.plant == "thesis":
        return ref
    return lambda t: ref(t) * jnp.asarray([1.0, 1.0, -1.0], jnp.asarray(t).dtype)


def figure8_tracking(
    policy: PolicyLike,
    config: AuthorsEnvConfig,
    *,
    t_final: float = tasks.FIG8_T,
    ref: Callable[..., jax.Array] = tasks.figure8,
    vel_err_clip: float | None = ev.TRACK_VEL_ERR_CLIP,
    rotor_speed: ArrayLike | None = None,
    plant_params: Any = None,
    dtype: DTypeLike = jnp.float32,
) -> dict:
    """Fig. 6.11: ``policy`` fed the observation relative to the moving reference (module docstring) from rest
    on :func:`plant_reference` ``(ref)`` at t = 0 (rotors of the voltage plant at ``rotor_speed``, default the
    hover speed), for ``t_final`` s.

    Returns ``t (K + 1,)``, ``p (K + 1, 3)``, ``p_ref (K + 1, 3)`` (plant frame), ``err (K,)`` = ``|p_k -
    p_r(t_k)|`` before each action, ``rmse`` = ``sqrt(mean err^2)`` [m], ``stayed_up``, ``wrench (K, 4)``.
    Pure (vmap it over policies)."""
    r = plant_reference(config, ref)
    s0 = jnp.zeros(12, dtype).at[0:3].set(r(jnp.asarray(0.0, dtype)).astype(dtype))
    x0 = initial_state(config, s0, rotor_speed=rotor_speed, plant_params=plant_params)
    tr = rollout(
        policy,
        config,
        x0,
        n_actions(config, t_final),
        plant_params=plant_params,
        ref=r,
        vel_err_clip=vel_err_clip,
    )
    err = jnp.linalg.norm(tr["pose"][:-1, 0:3] - tr["p_ref"][:-1], axis=-1)
    return {
        "t": tr["t"],
        "p": tr["pose"][:, 0:3],
        "p_ref": tr["p_ref"],
        "err": err,
        "rmse": jnp.sqrt(jnp.mean(err**2)),
        "stayed_up": ~tr["done"][-1],
        "wrench": tr["wrench"],
    }


def pd_figure8(t_final: float = tasks.FIG8_T) -> dict:
    """The PD (6.29) baseline (:func:`jaxaero.rl.evaluate.pd_baseline`, thesis gains, every 1 ms) on the
    figure-8 of (6.23): ``t``, ``p (N, 3)``, ``p_ref (N, 3)`` (NED), ``err (N,)``, ``rmse`` [m], ``diverged``."""
    env = EnvConfig()
    _, fig8 = ev.pd_baseline(env)
    tr = ev.tracking("controller", fig8, env, t_final=t_final, control_dt=env.dt)
    return {
        "t": tr["t"],
        "p": tr["x"][:, 0:3],
        "p_ref": tr["p_r"],
        "err": tr["err"],
        "rmse": tr["rmse"],
        "diverged": tr["diverged"],
    }
