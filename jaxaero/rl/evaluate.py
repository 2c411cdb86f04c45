"""Closed-loop evaluation of trained policies (and of the PD baseline): hover test, figure-8, metrics.

A *policy* here is a deterministic ``policy(s) -> u`` with ``s = [p, eta, v, omega] (12,)`` and
``u = [thrust N, tau N m (3)]`` (what :func:`jaxaero.rl.load_policy` returns). Closed loops use
:func:`jaxaero.sim.simulate` with the plant (6.24) at 1 ms and the policy at its own period
(``control_dt = dt * action_repeat``, zero-order hold), so a diverging run is frozen and flagged.

Tracking (figure-8): the policy was trained to regulate the origin, so it is fed the state relative to
the reference, ``s - [p_r(t), 0, v_r(t), 0]`` (``v_r`` by ``jax.jvp``); at a constant reference
this is exactly the hover task shifted. The thesis feeds the networks the state ``s`` only (6.7),
so the reference can enter only through this shift; the velocity error is clipped to the range
the policy was trained on (:data:`TRACK_VEL_ERR_CLIP`, see :func:`tracking`).

Metrics (Figs. 6.7-6.11):
* steady-state position error: mean of ``|p|`` over the last 2 s of the 10 s hover test;
* input oscillation (:func:`input_oscillation`): the RMS change of the torque (and thrust) from one
  control period to the next over the whole 10 s (transient included), the spread of the inputs
  over the test, and half the peak-to-peak over the last 2 s; for the deterministic or the
  stochastic policy (:func:`hover_rollout`); medians over the 100 runs (:func:`hover_metrics`);
* tracking RMSE: ``sqrt(mean_t |p(t) - p_r(t)|^2)`` over the figure-8.

The batched functions (:func:`hover_rollout`, :func:`hover_metrics`, :func:`tracking_rmse`) are pure
in the network parameters, so all seeds of a study evaluate in one vmapped program
(:mod:`jaxaero.thesis.ch6_study`).
"""

from __future__ import annotations

import os
from typing import Any, Callable

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from jaxaero import sim
from jaxaero.models import quadrotor as quad
from jaxaero.rl import networks as nets
from jaxaero.rl.envs import EnvConfig, QuadrotorEnv, action_to_input, thesis_env
from jaxaero.rl import tasks

__all__ = [
    "make_policy",
    "closed_loop",
    "hover_test",
    "hover_success_fast",
    "make_hover_rate",
    "tight_hover_metrics",
    "make_hover_check",
    "summarize_tight_hover",
    "tracking",
    "summarize_hover",
    "SS_WINDOW",
    "network_input",
    "hover_rollout",
    "input_oscillation",
    "hover_metrics",
    "tracking_rmse",
    "OSC_METRICS",
    "TRACK_VEL_ERR_CLIP",
]

SS_WINDOW = 2.0  # s, the steady-state window at the end of the hover test


def _hold_action(env, env_config, s, left, u):
    """Hold ``u`` for one control period (``action_repeat`` physics steps of (6.24)); ``left`` accumulates
    leaving the flight volume; a non-finite state is replaced by zeros so that no NaN reaches the batch."""

    def sub(c2, _):
        x, lft = c2
        x = quad.step(x, u, env.params, env_config.dt)
        return (x, lft | env.out_of_volume(x)), None

    (s, left), _ = jax.lax.scan(sub, (s, left), None, length=env_config.action_repeat, unroll=env_config.physics_unroll)
    return jnp.where(jnp.all(jnp.isfinite(s)), s, jnp.zeros_like(s)), left


def make_policy(
    params: nets.Params, env_config: EnvConfig, quad_params: quad.QuadParams | None = None
) -> Callable[..., jax.Array]:
    """Deterministic policy ``s -> u`` (mean of the Gaussian (6.10), mapped to N and N m)."""
    qp = quad_params or quad.QuadParams.section_6_3_1()

    def policy(s):
        s = jnp.asarray(s, jnp.float32)
        if s.ndim == 0 or s.shape[-1] != 12:
            raise ValueError(f"s has shape {s.shape}; expected (12,) = [p, eta, v, omega] in the frames of (6.23)")
        a = nets.actor_mean(params, s)
        return action_to_input(a, qp, env_config)

    return policy


def _plant(qp: quad.QuadParams) -> sim.DiscretePlant:
    return sim.DiscretePlant(lambda t, x, u, dt: quad.step(x, u, qp, dt))


def closed_loop(
    controller: Any,
    s0: ArrayLike,
    t_final: float,
    *,
    control_dt: float,
    dt: float = 1e-3,
    quad_params: quad.QuadParams | None = None,
) -> sim.Trajectory:
    """Simulate the quadrotor (6.24) under ``controller`` (``c(t, y)`` or a ``sim.Controller``)."""
    qp = quad_params or quad.QuadParams.section_6_3_1()
    plant: Any = _plant(qp)  # sim.simulate takes any plant of its protocol; its annotation names Array
    return sim.simulate(plant, controller, jnp.asarray(s0), t_final, dt, control_dt=control_dt)


def hover_test(
    controller: Any,
    env_config: EnvConfig,
    s0s: ArrayLike | None = None,
    *,
    t_final: float = tasks.HOVER_T,
    control_dt: float | None = None,
) -> dict[str, jax.Array]:
    """The hover test of :mod:`jaxaero.thesis.ch6` for one controller over ``s0s (n, 12)``.

    Returns a dict of arrays: ``success (n,)``, ``left_volume (n,)``, ``final_pos_err``,
    ``final_speed``, ``final_tilt``, ``ss_pos_err``, ``osc_amp (n, 4)``, ``s_final (n, 12)``, and the trajectories
    ``t (N,)``, ``x (n, N, 12)``, ``u (n, N, 4)``.
    """
    env = QuadrotorEnv(env_config)
    s0s = tasks.hover_initial_states() if s0s is None else s0s
    cdt = env.dt if control_dt is None else control_dt

    def one(s0):
        tr = closed_loop(controller, s0, t_final, control_dt=cdt, dt=env_config.dt)
        left = jnp.any(jax.vmap(env.out_of_volume)(tr.x)) | env.out_of_volume(tr.x_final) | tr.diverged
        return tr, left

    tr, left = jax.jit(jax.vmap(one))(s0s)
    n_ss = max(1, int(round(SS_WINDOW / cdt)))
    x_ss, u_ss = tr.x[:, -n_ss:], tr.u[:, -n_ss:]
    xf = tr.x_final
    return {
        "success": tasks.hover_success(xf, left),
        "left_volume": left,
        "final_pos_err": jnp.linalg.norm(xf[:, 0:3], axis=-1),
        "final_speed": jnp.linalg.norm(xf[:, 6:9], axis=-1),
        "final_tilt": jnp.max(jnp.abs(xf[:, 3:5]), axis=-1),
        "ss_pos_err": jnp.mean(jnp.linalg.norm(x_ss[..., 0:3], axis=-1), axis=-1),
        "osc_amp": 0.5 * (jnp.max(u_ss, axis=1) - jnp.min(u_ss, axis=1)),
        "s_final": xf,
        "t": tr.t[0],
        "x": tr.x,
        "u": tr.u,
    }


def hover_success_fast(
    policy: Callable[..., jax.Array],
    env_config: EnvConfig,
    s0s: ArrayLike,
    *,
    t_final: float = tasks.HOVER_T,
    quad_params: quad.QuadParams | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The hover test's success flags without trajectories: ``(success (n,), left (n,), s_final (n, 12))``.

    Same closed loop and criteria as :func:`hover_test` for a stateless ``policy(s) -> u`` held
    for ``action_repeat`` physics steps (the flight volume is checked at every 1 ms step), but it
    keeps no trajectory, so it compiles in about a second and runs 100 x 10 s in ~0.1 s on CPU:
    the trainer's hover check (``jaxaero train --hover-check``) and the grid classification use it.
    Pure and vmappable (e.g. over the parameters inside ``policy``).
    """
    env = QuadrotorEnv(env_config, quad_params)
    n_ctrl = int(round(t_final / env.dt))

    def one(s0):
        def body(c, _):
            s, left = c
            u = policy(s)

            s, left = _hold_action(env, env_config, s, left, u)
            return (s, left), None

        (sf, left), _ = jax.lax.scan(body, (s0, env.out_of_volume(s0)), None, length=n_ctrl)
        return sf, left

    sf, left = jax.vmap(one)(jnp.asarray(s0s))
    return tasks.hover_success(sf, left), left, sf


def make_hover_rate(env_config: EnvConfig, s0s: ArrayLike | None = None) -> jax.stages.Wrapped:
    """A jitted ``rate(params) -> success rate`` of the network policy on the hover test (fast form)."""
    s0s = tasks.hover_initial_states() if s0s is None else s0s

    def rate(params):
        ok, _, _ = hover_success_fast(make_policy(params, env_config), env_config, s0s)
        return jnp.mean(ok.astype(jnp.float32))

    return jax.jit(rate)


def tight_hover_metrics(
    params: nets.Params, env_config: EnvConfig, s0s: ArrayLike | None = None, *, t_final: float = tasks.HOVER_T
) -> dict[str, jax.Array]:
    """The tight hover (:func:`jaxaero.rl.tasks.tight_hover`) of the deterministic network policy.

    Same closed loop as :func:`hover_success_fast` (the plant (6.24) at 1 ms, the policy's mean action
    held for ``action_repeat`` steps) from ``s0s (n, 12)`` (default the hover test's 100 starts) for
    ``t_final`` s. Returns :func:`jaxaero.rl.tasks.tight_hover`'s dict plus ``success_rate`` (the hover
    test's). Pure in ``params``: jit or vmap it over seeds.
    """
    s0s = tasks.hover_initial_states() if s0s is None else s0s
    ok, left, sf = hover_success_fast(make_policy(params, env_config), env_config, s0s, t_final=t_final)
    return {**tasks.tight_hover(sf, left), "success_rate": jnp.mean(ok.astype(jnp.float32))}


def make_hover_check(env_config: EnvConfig, s0s: ArrayLike | None = None) -> jax.stages.Wrapped:
    """A jitted ``check(params) -> dict`` of :func:`tight_hover_metrics` (the hover test's success rate and
    the tight-hover figures in one closed loop): the trainer's hover check."""
    return jax.jit(lambda params: tight_hover_metrics(params, env_config, s0s))


def summarize_tight_hover(metrics: dict[str, Any]) -> dict[str, Any]:
    """:func:`jaxaero.rl.tasks.tight_hover`'s dict as JSON-ready numbers: errors in m, speed in m/s, tilt in
    degrees, counts as ints, ``passed`` as a bool."""
    f = lambda k: float(metrics[k])  # noqa: E731
    return {
        "passed": bool(metrics["passed"]),
        "median_pos_err_m": f("median_pos_err"),
        "max_pos_err_m": f("max_pos_err"),
        "max_speed_m_s": f("max_speed"),
        "max_tilt_deg": f("max_tilt") * 180.0 / 3.141592653589793,
        "n_outside": int(metrics["n_outside"]),
        "n_left": int(metrics["n_left"]),
    }


def summarize_hover(res: dict[str, Any]) -> dict[str, Any]:
    """Scalars of :func:`hover_test`: success rate and medians of the metrics."""
    med = lambda a: float(jnp.median(a))  # noqa: E731
    amp = jnp.median(res["osc_amp"], axis=0)
    return {
        "success_rate": float(jnp.mean(res["success"])),
        "left_volume": int(jnp.sum(res["left_volume"])),
        "final_pos_err_median": med(res["final_pos_err"]),
        "ss_pos_err_median": med(res["ss_pos_err"]),
        "final_speed_median": med(res["final_speed"]),
        "final_tilt_deg_median": med(res["final_tilt"]) * 180.0 / 3.141592653589793,
        "osc_amp_u_N": float(amp[0]),
        "osc_amp_tau_Nm": [float(a) for a in amp[1:]],
    }


# m/s, per axis: the velocity error a policy is fed on the figure-8. Chosen by
# ``jaxaero reproduce ch6 --parts fig8`` among CLIP_CANDIDATES on the selection
# seeds 10..15 only (lowest median RMSE; no position clip), and reported on seeds 20..25
# (docs/results/ch6.md).
TRACK_VEL_ERR_CLIP = 0.5


def tracking(
    controller_kind: str,
    controller: Any,
    env_config: EnvConfig,
    *,
    t_final: float = tasks.FIG8_T,
    ref: Callable[..., jax.Array] = tasks.figure8,
    control_dt: float | None = None,
    vel_err_clip: float | None = TRACK_VEL_ERR_CLIP,
) -> dict[str, Any]:
    """Figure-8 of Section 6.3.3 with a policy (``"policy"``, fed the relative state) or a
    ``sim.Controller`` (``"controller"``, e.g. the PD (6.29) which takes the reference itself).

    ``vel_err_clip`` (policies only): the velocity error ``v - v_r`` fed to the policy is clipped
    per axis to this bound (None: unclipped). The hover policies were trained from starts with
    ``|v_i| <= 0.2`` m/s and fly at most about 1 m/s, while the figure-8 reference moves at up to
    4 m/s; fed raw, the tanh networks extrapolate far outside their training states and the
    vehicle flies off. The default bound (:data:`TRACK_VEL_ERR_CLIP`) was chosen on training seeds
    that are not the ones reported (docs/results/ch6.md). The PD takes the raw reference.

    Returns ``{"t", "x", "u", "p_r", "err (N,)", "rmse", "diverged"}``.
    """
    cdt = env_config.dt * env_config.action_repeat if control_dt is None else control_dt
    s0 = tasks.figure8_initial_state()
    if controller_kind == "policy":

        def c(t, y):
            t = jnp.asarray(t, y.dtype)
            p_r, v_r = jax.jvp(ref, (t,), (jnp.ones_like(t),))
            rel = y.at[0:3].add(-p_r).at[6:9].add(-v_r)
            if vel_err_clip is not None:
                rel = rel.at[6:9].set(jnp.clip(rel[6:9], -vel_err_clip, vel_err_clip))
            return controller(rel)

        ctrl = c
    elif controller_kind == "controller":
        ctrl = controller
    else:
        raise ValueError(f"controller_kind = {controller_kind!r} is invalid: must be 'policy' or 'controller'")
    tr = jax.jit(lambda s: closed_loop(ctrl, s, t_final, control_dt=cdt, dt=env_config.dt))(s0)
    p_r = jax.vmap(ref)(tr.t.astype(s0.dtype))
    err = jnp.linalg.norm(tr.x[:, 0:3] - p_r, axis=-1)
    return {
        "t": tr.t,
        "x": tr.x,
        "u": tr.u,
        "p_r": p_r,
        "err": err,
        "rmse": float(jnp.sqrt(jnp.mean(err**2))),
        "diverged": bool(tr.diverged),
    }


def pd_baseline(env_config: EnvConfig | None = None) -> tuple[Any, Any]:
    """The PD (6.29) with the thesis gains as ``(controller for the hover test, for the figure-8)``."""
    from jaxaero.control.pd import PDGains, pd_controller  # noqa: PLC0415

    env_config = env_config or EnvConfig()
    qp = quad.QuadParams.section_6_3_1()
    origin = lambda t: jnp.zeros(3, jnp.asarray(t).dtype) + 0.0 * t  # noqa: E731
    hover = pd_controller(PDGains.thesis(), qp, origin, env_config.dt)
    fig8 = pd_controller(PDGains.thesis(), qp, tasks.figure8, env_config.dt)
    return hover, fig8


def evaluate_run(run_dir: str | os.PathLike[str], figures: bool = True, hover_n: int | None = None) -> dict[str, Any]:
    """Everything ``jaxaero eval DIR`` reports: hover test (policy and PD), figure-8 RMSE, curves.

    Writes ``eval.json`` and, with ``figures``, ``hover.png``, ``figure8.png``, ``training.png``, each
    atomically (:mod:`jaxaero.io`).
    ``hover_n`` (default 100) initial states of the hover test (fewer for smoke tests).
    """
    import pathlib  # noqa: PLC0415

    from jaxaero import io  # noqa: PLC0415
    from jaxaero.rl import checkpoint as ck  # noqa: PLC0415

    run_dir = pathlib.Path(run_dir)
    # config and checkpoint checked to belong to one run; a damaged file raises io.DamagedFileError
    config, rs, history, meta = ck.load(run_dir)
    env = thesis_env(config.env, f"the run in {run_dir}")
    pol = make_policy(rs.params, env)
    s0s = tasks.hover_initial_states(tasks.HOVER_N if hover_n is None else hover_n)
    hov = hover_test(lambda t, y: pol(y), env, s0s)
    pd_hover, pd_fig8 = pd_baseline(env)
    hov_pd = hover_test(pd_hover, env, s0s, control_dt=env.dt)
    tr_rl = tracking("policy", pol, env)
    tr_pd = tracking("controller", pd_fig8, env, control_dt=env.dt)
    summary = {
        "reward": meta.get("reward"),
        "preset": meta.get("preset"),
        "seed": meta.get("seed"),
        "iteration": int(rs.iteration),
        "hover_n": int(s0s.shape[0]),
        "hover_policy": summarize_hover(hov),
        "hover_pd": summarize_hover(hov_pd),
        "tight_hover_policy": summarize_tight_hover(tasks.tight_hover(hov["s_final"], hov["left_volume"])),
        "tight_hover_pd": summarize_tight_hover(tasks.tight_hover(hov_pd["s_final"], hov_pd["left_volume"])),
        "figure8_rmse_policy_m": tr_rl["rmse"],
        "figure8_rmse_pd_m": tr_pd["rmse"],
        "figure8_policy_diverged": tr_rl["diverged"],
        "figure8_pd_diverged": tr_pd["diverged"],
        "v_avg_last": float(history["v_avg"][-1]) if "v_avg" in history else None,
    }
    io.write_json(run_dir / "eval.json", summary)  # atomic: a reader never sees half a summary
    if figures:
        plot_run(run_dir, hov, hov_pd, tr_rl, tr_pd, history)
    return summary


def plot_run(
    run_dir: str | os.PathLike[str],
    hov: dict[str, Any],
    hov_pd: dict[str, Any],
    tr_rl: dict[str, Any],
    tr_pd: dict[str, Any],
    history: dict[str, Any],
) -> None:
    """Figures 6.5/6.7-6.11 for one run (matplotlib imported here)."""
    import pathlib  # noqa: PLC0415

    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    from jaxaero import io  # noqa: PLC0415

    run_dir = pathlib.Path(run_dir)
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    for name, res, ls in (("policy", hov, "-"), ("PD (6.29)", hov_pd, "--")):
        x, u = np.asarray(res["x"][0]), np.asarray(res["u"][0])
        tt = np.asarray(res["t"])
        for i, c in enumerate("rgb"):
            ax[0, 0].plot(tt, x[:, i], c + ls, label=f"p{i + 1} {name}")
            ax[0, 1].plot(tt, np.degrees(x[:, 3 + i]), c + ls, label=f"eta{i + 1} {name}")
            ax[1, 1].plot(tt, u[:, 1 + i], c + ls, label=f"tau{i + 1} {name}")
        ax[1, 0].plot(tt, u[:, 0], "k" + ls, label=f"u {name}")
    for a, yl in zip(ax.flat, ["p [m]", "eta [deg]", "thrust u [N]", "tau [N m]"]):
        a.set_xlabel("t [s]")
        a.set_ylabel(yl)
        a.grid(True)
        a.legend(fontsize=6)
    fig.suptitle("Hover from p(0) ~ [1, 1, 0] (first of the 100 test states)")
    fig.tight_layout()
    io.save_figure(fig, run_dir / "hover.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(np.asarray(tr_pd["t"]), np.asarray(tr_pd["err"]), label=f"PD (6.29), RMSE {tr_pd['rmse']:.3f} m")
    ax.plot(np.asarray(tr_rl["t"]), np.asarray(tr_rl["err"]), label=f"RL policy, RMSE {tr_rl['rmse']:.3f} m")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|p - p_r| [m]")
    ax.grid(True)
    ax.legend()
    ax.set_title("Figure-8 tracking error (Fig. 6.11)")
    fig.tight_layout()
    io.save_figure(fig, run_dir / "figure8.png", dpi=110)
    plt.close(fig)

    if "v_avg" in history:
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.plot(np.arange(1, len(history["v_avg"]) + 1), np.asarray(history["v_avg"]))
        ax.set_xlabel("iteration")
        ax.set_ylabel("V_avg")
        ax.grid(True)
        ax.set_title("Training progress (Fig. 6.5)")
        fig.tight_layout()
        io.save_figure(fig, run_dir / "training.png", dpi=110)
        plt.close(fig)


# ----------------------------------------------------------------------------------------------
# batched evaluation (pure in the network parameters, so one program covers all seeds)


def network_input(
    params: nets.Params,
    env_config: EnvConfig,
    s: jax.Array,
    key: jax.Array | None = None,
    quad_params: quad.QuadParams | None = None,
    sigma: ArrayLike | None = None,
) -> jax.Array:
    """Physical input ``[u N, tau N m]`` of the network policy at state ``s``.

    ``key=None``: the deterministic policy (mean of the Gaussian (6.10)); otherwise one draw of the
    stochastic policy ``a ~ N(mu(s), diag(sigma^2))`` as during training (clipped to [-1, 1] by the
    action map, as in the env), with the learned sigma or, if given, ``sigma`` (scalar or (4,),
    in action units) instead: the same noise for every policy, to compare their closed loops.
    """
    qp = quad_params or quad.QuadParams.section_6_3_1()
    mu = nets.actor_mean(params, s)
    log_std = params["log_std"] if sigma is None else jnp.log(jnp.broadcast_to(jnp.asarray(sigma, mu.dtype), mu.shape))
    a = mu if key is None else nets.sample(key, mu, log_std)
    return action_to_input(a, qp, env_config)


def hover_rollout(
    params: nets.Params,
    env_config: EnvConfig,
    s0s: ArrayLike,
    *,
    key: jax.Array | None = None,
    t_final: float = tasks.HOVER_T,
    quad_params: quad.QuadParams | None = None,
    sigma: ArrayLike | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The hover test's closed loop of the network policy, recording every control period.

    Same plant, hold and flight-volume check as :func:`hover_success_fast` (the policy acts every
    ``action_repeat`` physics steps and its input is held in between); with ``key`` the stochastic
    policy (a fresh draw every control period, independent over the initial states; ``sigma``: a
    given standard deviation instead of the learned one, see :func:`network_input`).
    Returns ``u (n, K, 4)`` (the input applied in control period k), ``s (n, K + 1, 12)`` (the state
    at the start of each period and the final state) and ``left (n,)``; ``K = t_final / control_dt``.
    Pure in ``params``: vmap it over seeds.
    """
    env = QuadrotorEnv(env_config, quad_params)
    n_ctrl = int(round(t_final / env.dt))
    s0s = jnp.asarray(s0s)
    keys = jax.random.split(jax.random.PRNGKey(0) if key is None else key, s0s.shape[0])

    def one(s0, k0):
        def body(c, k):
            s, left = c
            u = network_input(
                params, env_config, s, None if key is None else jax.random.fold_in(k0, k), env.params, sigma
            )

            sn, left = _hold_action(env, env_config, s, left, u)
            return (sn, left), (s, u)

        (sf, left), (ss, us) = jax.lax.scan(body, (s0, env.out_of_volume(s0)), jnp.arange(n_ctrl))
        return us, jnp.concatenate([ss, sf[None]], axis=0), left

    return jax.vmap(one)(s0s, keys)


def input_oscillation(
    u: jax.Array, s: jax.Array, control_dt: float, ss_window: float = SS_WINDOW
) -> dict[str, jax.Array]:
    """Input-oscillation and steady-state metrics of :func:`hover_rollout` output (per run).

    With ``tau = u[..., 1:4]`` and k the control periods of the whole test (10 s, transient included):

    * ``incr_rms_tau`` [N m]: ``sqrt(mean_k |tau_{k+1} - tau_k|^2)``, the RMS change of the torque
      vector from one control period to the next (zero for a constant input; chatter and
      oscillation at the control rate make it large). ``incr_rms_u`` [N]: the same for the thrust.
    * ``std_tau`` [N m]: ``sqrt(sum_i var_k tau_i)``, the spread of the torque over the whole test;
      ``std_u`` [N] likewise.
    * ``ss_p2p_tau`` [N m]: the largest channel's half peak-to-peak over the last ``ss_window`` s
      (the metric of :func:`hover_test`); ``ss_p2p_u`` [N].
    * ``ss_tilt_std`` [rad]: ``sqrt(var(phi) + var(theta))`` over the last ``ss_window`` s
      (the roll/pitch oscillation of Fig. 6.10).
    * ``ss_pos_err`` [m]: mean ``|p|`` over the last ``ss_window`` s (control-period samples).

    ``u (n, K, 4)``, ``s (n, K + 1, 12)``; returns a dict of ``(n,)`` arrays.
    """
    n_ss = max(1, int(round(ss_window / control_dt)))
    tau, thr = u[..., 1:4], u[..., 0]
    d_tau, d_u = jnp.diff(tau, axis=1), jnp.diff(thr, axis=1)
    tau_ss, u_ss, s_ss = tau[:, -n_ss:], thr[:, -n_ss:], s[:, -n_ss:]
    return {
        "incr_rms_tau": jnp.sqrt(jnp.mean(jnp.sum(d_tau**2, axis=-1), axis=1)),
        "incr_rms_u": jnp.sqrt(jnp.mean(d_u**2, axis=1)),
        "std_tau": jnp.sqrt(jnp.sum(jnp.var(tau, axis=1), axis=-1)),
        "std_u": jnp.std(thr, axis=1),
        "ss_p2p_tau": jnp.max(0.5 * (jnp.max(tau_ss, axis=1) - jnp.min(tau_ss, axis=1)), axis=-1),
        "ss_p2p_u": 0.5 * (jnp.max(u_ss, axis=1) - jnp.min(u_ss, axis=1)),
        "ss_tilt_std": jnp.sqrt(jnp.sum(jnp.var(s_ss[..., 3:5], axis=1), axis=-1)),
        "ss_pos_err": jnp.mean(jnp.linalg.norm(s_ss[..., 0:3], axis=-1), axis=1),
    }


OSC_METRICS = ("incr_rms_tau", "incr_rms_u", "std_tau", "std_u", "ss_p2p_tau", "ss_p2p_u", "ss_tilt_std", "ss_pos_err")


def hover_metrics(params: nets.Params, env_config: EnvConfig, s0s: ArrayLike, **rollout: Any) -> dict[str, jax.Array]:
    """Success rate and the medians over the initial states of :func:`input_oscillation` for one
    policy flown by :func:`hover_rollout` (``rollout``: its keywords ``key`` for the stochastic policy,
    ``t_final``, ``quad_params``, ``sigma`` as in :func:`network_input`). Pure in ``params``:
    ``jax.vmap`` it over seeds."""
    u, s, left = hover_rollout(params, env_config, s0s, **rollout)
    m = input_oscillation(u, s, env_config.dt * env_config.action_repeat)
    out = {k: jnp.median(v) for k, v in m.items()}
    out["success_rate"] = jnp.mean(tasks.hover_success(s[:, -1], left).astype(jnp.float32))
    return out


def tracking_rmse(
    params: nets.Params,
    env_config: EnvConfig,
    vel_clip: ArrayLike,
    pos_clip: ArrayLike,
    *,
    t_final: float = tasks.FIG8_T,
    ref: Callable[..., jax.Array] = tasks.figure8,
    quad_params: quad.QuadParams | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Figure-8 RMSE of the network policy fed the relative state, pure in all arguments.

    Same closed loop as :func:`tracking` (``"policy"``): the policy sees ``s - [p_r, 0, v_r, 0]``
    with the position error clipped per axis to ``+-pos_clip`` m and the velocity error to
    ``+-vel_clip`` m/s (``jnp.inf``: unclipped), the error is sampled at the control periods.
    Returns ``(rmse, err (K,), diverged)``; vmap it over seeds and clip candidates.
    """
    env = QuadrotorEnv(env_config, quad_params)
    cdt = env.dt
    n_ctrl = int(round(t_final / cdt))
    s0 = tasks.figure8_initial_state()
    dtype = s0.dtype

    def body(c, k):
        x, ok = c
        t = (k * cdt).astype(dtype)
        p_r, v_r = jax.jvp(ref, (t,), (jnp.ones_like(t),))
        e_p = jnp.clip(x[0:3] - p_r, -pos_clip, pos_clip)
        e_v = jnp.clip(x[6:9] - v_r, -vel_clip, vel_clip)
        u = network_input(params, env_config, x.at[0:3].set(e_p).at[6:9].set(e_v), None, env.params)

        def sub(xc, _):
            return quad.step(xc, u, env.params, env_config.dt), None

        xn, _ = jax.lax.scan(sub, x, None, length=env_config.action_repeat)
        ok_n = ok & jnp.all(jnp.isfinite(xn)) & jnp.all(jnp.abs(xn) < 1e6)
        xn = jnp.where(ok_n, xn, x)
        return (xn, ok_n), jnp.linalg.norm(x[0:3] - p_r)

    (_, ok), err = jax.lax.scan(body, (s0, jnp.array(True)), jnp.arange(n_ctrl))
    return jnp.sqrt(jnp.mean(err**2)), err, ~ok
