"""Joint identification of masses, drag and a constant external wrench from noisy SLS records.

Extends :func:`jaxaero.thesis.sls_studies.identify_params` (masses and drag from one noise-free record) to

* unknown constant disturbances: the force ``f_e`` (3,) [N] and, optionally, the torque ``tau_e`` (3,)
  [N m] of (2.16), estimated jointly with ``log m_Q, log m_L, log drag`` (drag scales Table 3.1's
  ``D, A, B``; ``L, m_C, J, g`` known);
* records with *input noise* (the plant receives ``u_k + w_k``, the log holds the commanded ``u_k``) and
  *state noise* (the log holds ``x_k + n_k``);
* several records with different excitation fitted jointly (the loss is vmapped over records).

Plant and records (:func:`simulate_records`): the full 16-state SLS (Table 3.1 with the true masses,
drag and disturbance) in closed loop with the GC of [3] designed on the nominal Table 3.1 model and
seeing the true state, tracking a sinusoidal load reference (:data:`EXCITATIONS`: figure-8, vertical,
lateral + yaw, offset step, pure hover), RK4 at ``dt``; the controller's command is the logged
("known") input sequence. Noise: ``w_k ~ N(0, (in_level * rms_u)^2)`` per input channel and
``n_k ~ N(0, (state_level * std_x)^2)`` per state, with ``rms_u`` and ``std_x`` of the noise-free records.

Estimator (:func:`loss`, :func:`fit`): least squares on the one-step RK4 prediction error
``(Phi_dt(x_k, u_k; theta) - x_{k+1}) / (scale dt)`` averaged over samples and records, minimised by
L-BFGS (optax, zoom line search, Jacobi-preconditioned by the Gauss-Newton diagonal at the prior; the
loop is one ``lax.while_loop`` that stops when the loss stalls, vmapped over noise seeds).

Checks independent of the optimiser (:func:`analyse`):

* the Gauss-Newton Hessian ``H = 2/n J^T J`` of the residual Jacobian ``J`` (``jax.jacfwd``): its
  condition number after normalising to unit diagonal (scale-free) and the weakest direction say what the
  records make observable;
* the linearised ("sandwich") covariance of this estimator, ``H^-1 S H^-1``, ``S = M_x Sigma_n M_x^T +
  M_u Sigma_w M_u^T`` with ``M_x = d grad / d x_record``, ``M_u = d grad / d u_record`` (input noise acts on
  the residual as ``-(d Phi / d u) w``, i.e. as a perturbation of the logged input): the first-order
  prediction of the spread over noise seeds, compared with the measured spread. It is not a Cramer-Rao
  bound: equal-weight one-step least squares is not the maximum-likelihood estimator here (the residual is
  correlated in time under state noise and has rank 4 per step under input noise alone);
* the "naive" iid estimate ``sigma_r^2 (J^T J)^-1`` (what a Gauss-Newton fit would print), for contrast;
* one Gauss-Newton step from the L-BFGS estimate, in units of the predicted std (convergence check).

Command line::

    jaxaero identify sweep --seeds 8 --out /tmp/h20/ident_sweep.json
    jaxaero identify observability --out /tmp/h20/ident_obs.json

Results: ``docs/results/studies.md`` section 4.
"""

from __future__ import annotations

import argparse
import functools
from typing import TYPE_CHECKING, Any, Callable, Literal, Mapping, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxaero import trajectories as tr
from jaxaero.thesis.sls_mc import nominal_params, perturbed_params

if TYPE_CHECKING:
    from jaxaero.models.sls import SLSParams

__all__ = [
    "TRUTH",
    "EXCITATIONS",
    "PARAM_NAMES",
    "param_names",
    "truth_vector",
    "prior_vector",
    "unpack",
    "excitations",
    "simulate_records",
    "noise_scales",
    "add_noise",
    "residuals",
    "loss",
    "record_losses",
    "fit",
    "analyse",
    "sweep",
    "observability",
]

#: True plant of the studies (Table 3.1 otherwise): masses, drag scale, constant disturbance (2.16).
TRUTH: dict[str, Any] = {"m_Q": 1.75, "m_L": 0.2, "drag": 1.4, "f_e": (0.6, -0.4, 1.2), "tau_e": (0.03, -0.02, 0.01)}

PARAM_NAMES = ("log_m_Q", "log_m_L", "log_drag", "f_e_x", "f_e_y", "f_e_z", "tau_e_x", "tau_e_y", "tau_e_z")

#: Load references ``y_d(t) = c + a sin(w t + phi)`` (``[p_L (3) m NED, psi rad]``) and the initial load
#: offset ``dp0`` from ``y_d(0)`` (rest, hanging load, level). ``hover`` has no excitation but the
#: disturbance transient: it shows what a hover record cannot separate.
EXCITATIONS: dict[str, dict[str, tuple[float, ...]]] = {
    "figure8": dict(
        a=(1.5, 0.75, 0.3, 0.0), w=(np.pi / 4, np.pi / 2, np.pi / 4, 0.0), phi=(0, 0, 0, 0), dp0=(0.3, -0.3, 0.2)
    ),
    "vertical": dict(a=(0.2, 0.0, 0.8, 0.3), w=(1.0, 0.0, 2.5, 1.0), phi=(0, 0, 0, 0), dp0=(0.0, 0.0, 0.3)),
    "lateral": dict(a=(0.0, 1.2, 0.2, 0.0), w=(0.0, 1.5, 3.0, 0.0), phi=(0, 0, np.pi / 2, 0), dp0=(-0.3, 0.0, 0.0)),
    "step": dict(a=(0.0, 0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0, 0.0), phi=(0, 0, 0, 0), dp0=(0.5, -0.5, 0.3)),
    "hover": dict(a=(0.0, 0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0, 0.0), phi=(0, 0, 0, 0), dp0=(0.0, 0.0, 0.0)),
}
JOINT = ("figure8", "vertical", "lateral", "step")
CENTRE = (0.0, 0.0, -9.0, 0.0)


def param_names(fit_tau_e: bool = True) -> tuple[str, ...]:
    return PARAM_NAMES if fit_tau_e else PARAM_NAMES[:6]


def _nominal() -> SLSParams:
    from jaxaero.thesis import sls_mc as S  # noqa: PLC0415

    return S.nominal_params()


def truth_vector(truth: Mapping[str, Any] | None = None, fit_tau_e: bool = True) -> np.ndarray:
    """``theta`` of ``truth`` (default :data:`TRUTH`): ``[log m_Q, log m_L, log drag, f_e, (tau_e)]``."""
    t = TRUTH if truth is None else truth
    v = [np.log(t["m_Q"]), np.log(t["m_L"]), np.log(t["drag"]), *t["f_e"]]
    return np.asarray(v + (list(t["tau_e"]) if fit_tau_e else []), float)


def prior_vector(fit_tau_e: bool = True) -> np.ndarray:
    """The initial guess: Table 3.1 masses, nominal drag, no disturbance."""
    p = _nominal()
    return truth_vector(
        {"m_Q": float(p.m_Q), "m_L": float(p.m_L), "drag": 1.0, "f_e": (0, 0, 0), "tau_e": (0, 0, 0)}, fit_tau_e
    )


def unpack(theta: jax.Array, p: SLSParams | None = None) -> tuple[SLSParams, jax.Array, jax.Array | None]:
    """``(SLSParams, f_e, tau_e or None)`` of a parameter vector (6 or 9 entries)."""
    from jaxaero.thesis import sls_mc as S  # noqa: PLC0415

    p = _nominal() if p is None else p
    s = {
        "m_Q": jnp.exp(theta[0]),
        "m_L": jnp.exp(theta[1]),
        "L": jnp.asarray(p.L, theta.dtype),
        "drag": jnp.exp(theta[2]),
    }
    return S.perturbed_params(p, s), theta[3:6], (theta[6:9] if theta.shape[0] > 6 else None)


def excitations(names: Sequence[str] = JOINT) -> dict[str, jax.Array]:
    """The references of ``names`` stacked: ``dict(c, a, w, phi (K, 4), dp0 (K, 3))`` (vmappable)."""
    bad = [n for n in names if n not in EXCITATIONS]
    if bad or not len(names):
        raise ValueError(f"records {list(bad) or list(names)} is invalid: choose one or more of {sorted(EXCITATIONS)}")
    out: dict[str, list[Sequence[float]]] = {k: [] for k in ("c", "a", "w", "phi", "dp0")}
    for n in names:
        e = EXCITATIONS[n]
        out["c"].append(CENTRE)
        for k in ("a", "w", "phi", "dp0"):
            out[k].append(e[k])
    return {k: jnp.asarray(np.asarray(v, float)) for k, v in out.items()}


def _ref_derivatives(e: Mapping[str, jax.Array], t: ArrayLike, order: int = 6) -> jax.Array:
    """``Y (4, order + 1)`` of ``c + a sin(w t + phi)`` (analytic: vmappable over the excitation)."""
    k = jnp.arange(order + 1)
    th = e["w"] * t + e["phi"]
    Y = e["a"][:, None] * e["w"][:, None] ** k * jnp.sin(th[:, None] + k * (jnp.pi / 2))
    return Y.at[:, 0].add(e["c"])


class Records(NamedTuple):
    """``K`` records of ``N`` samples: times (N,), true states (K, N, 16), commanded (logged) inputs
    (K, N, 4), applied inputs (K, N, 4), finite (K,)."""

    t: jax.Array
    x: jax.Array
    u: jax.Array
    u_applied: jax.Array
    ok: jax.Array


def simulate_records(
    exc: Mapping[str, jax.Array],
    w: jax.Array | None = None,
    *,
    truth: Mapping[str, Any] | None = None,
    t_final: float = 4.0,
    dt: float = 4e-3,
) -> Records:
    """Closed-loop GC records of the true plant for stacked excitations ``exc`` (:func:`excitations`).

    ``w`` (K, N, 4): input noise added to the command before the plant (default none). Jittable; vmap
    over a leading axis of ``w`` for several noise seeds."""
    from jaxaero import sim  # noqa: PLC0415
    from jaxaero.control import geometric as G  # noqa: PLC0415
    from jaxaero.models import sls  # noqa: PLC0415
    from jaxaero.thesis import ch3_gc  # noqa: PLC0415

    p = _nominal()
    n = int(round(t_final / dt))
    K = exc["a"].shape[0]
    pt, fe, te = unpack(jnp.asarray(truth_vector(truth)), p)
    model, gains = ch3_gc.gc_model(p), ch3_gc.gc_gains(params=p)
    w = jnp.zeros((K, n, 4)) if w is None else jnp.asarray(w)
    f = lambda t, x, u: sls.full_dynamics(x, u, pt, fe, te)  # noqa: E731

    def one(e: Mapping[str, jax.Array], wk: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
        x0 = jnp.zeros(16).at[0:3].set(_ref_derivatives(e, 0.0)[:3, 0] + e["dp0"])

        def body(x: jax.Array, k: jax.Array) -> tuple[jax.Array, tuple[jax.Array, jax.Array, jax.Array]]:
            t = k * dt
            u, _ = G.sls_gc_law(x, G.sls_flat_reference(model, _ref_derivatives(e, t)), model, gains)
            ua = u + wk[k]
            return sim.rk4_step(f, t, x, ua, dt), (x, u, ua)

        _, ys = jax.lax.scan(body, x0, jnp.arange(n))
        xs, us, ua = ys
        return xs, us, ua, jnp.all(jnp.isfinite(xs)) & jnp.all(jnp.abs(xs) < 1e3)

    xs, us, ua, ok = jax.vmap(one)(exc, w)
    return Records(t=dt * jnp.arange(n), x=xs, u=us, u_applied=ua, ok=ok)


def noise_scales(rec: Records) -> tuple[jax.Array, jax.Array]:
    """``(std_x (16,), rms_u (4,))`` pooled over a (noise-free) set of records: the noise units."""
    x = rec.x.reshape(-1, rec.x.shape[-1])
    u = rec.u.reshape(-1, rec.u.shape[-1])
    return jnp.std(x, axis=0), jnp.sqrt(jnp.mean(u**2, axis=0))


def add_noise(
    key: jax.Array,
    shape_x: Sequence[int],
    shape_u: Sequence[int],
    std_x: jax.Array,
    rms_u: jax.Array,
    state_level: float,
    input_level: float,
) -> tuple[jax.Array, jax.Array]:
    """``(n (.., 16), w (.., 4))``: state and input noise of the given levels (common random numbers:
    the same key gives the same standard normals at every level)."""
    kx, ku = jax.random.split(key)
    n = state_level * std_x * jax.random.normal(kx, shape_x)
    w = input_level * rms_u * jax.random.normal(ku, shape_u)
    return n, w


def data_scale(xs: jax.Array) -> jax.Array:
    """Per-state normalisation of the residual: the std over all samples of all records (floored)."""
    x = xs.reshape(-1, xs.shape[-1])
    return jnp.maximum(jnp.std(x, axis=0), 1e-3 * (jnp.max(jnp.abs(x)) + 1e-12))


def residuals(theta: jax.Array, xs: jax.Array, us: jax.Array, scale: float, dt: float) -> jax.Array:
    """One-step RK4 prediction errors of one record ``(N - 1, 16)``, normalised by ``scale * dt``."""
    from jaxaero import sim  # noqa: PLC0415
    from jaxaero.models import sls  # noqa: PLC0415

    p, fe, te = unpack(theta)
    f = lambda t, x, u: sls.full_dynamics(x, u, p, fe, te)  # noqa: E731
    pred = jax.vmap(lambda x, u: sim.rk4_step(f, 0.0, x, u, dt))(xs[:-1], us[:-1])
    return (pred - xs[1:]) / (scale * dt)


def record_losses(theta: jax.Array, xs: jax.Array, us: jax.Array, scale: float, dt: float) -> jax.Array:
    """``(K,)`` mean squared normalised one-step error of each record (vmapped over records)."""
    return jax.vmap(lambda x, u: jnp.mean(residuals(theta, x, u, scale, dt) ** 2))(xs, us)


def loss(theta: jax.Array, xs: jax.Array, us: jax.Array, scale: float, dt: float) -> jax.Array:
    """The joint identification loss: mean of :func:`record_losses` over the ``K`` records."""
    return jnp.mean(record_losses(theta, xs, us, scale, dt))


@functools.partial(jax.jit, static_argnames=("dt", "steps"))
def fit(
    theta0: jax.Array, xs: jax.Array, us: jax.Array, scale: float, dt: float, steps: int = 60
) -> tuple[jax.Array, jax.Array]:
    """L-BFGS (optax, zoom line search) on :func:`loss` from ``theta0``; at most ``steps`` iterations in
    one ``lax.while_loop``. Returns ``(theta, history (steps + 1,))``: the loss before each iteration and
    after the last, NaN past the stop. Vmap over the records' leading axis for seeds."""
    import optax  # noqa: PLC0415

    # Jacobi preconditioning: optimise z with theta = theta0 + z / d, d = sqrt(diag H(theta0)) of the
    # Gauss-Newton Hessian (the sensitivities of tau_e and log m_L differ by ~1e3: without it L-BFGS
    # crawls, loss 6e-4 after 80 iterations on the noise-free joint fit)
    def rflat(th: jax.Array) -> jax.Array:
        return jax.vmap(lambda x, u: residuals(th, x, u, scale, dt))(xs, us).reshape(-1)

    Jc = jax.jacfwd(rflat)(theta0)
    d = jnp.sqrt(jnp.sum(Jc**2, axis=0) / Jc.shape[0]) + 1e-12
    f = lambda z: loss(theta0 + z / d, xs, us, scale, dt)  # noqa: E731
    opt = optax.lbfgs()
    vg = optax.value_and_grad_from_state(f)

    # a while loop that stops once the loss stalls (relative decrease < 1e-13 after 5 iterations): at the
    # noise floor (or at rounding) every further iteration would run the full zoom line search for nothing
    def cond(c: tuple[Any, ...]) -> jax.Array:
        k, _, _, v, vprev, _ = c
        return (k < steps) & ((k < 5) | (vprev - v > 1e-13 * jnp.abs(vprev)))

    def body(c: tuple[Any, ...]) -> tuple[Any, ...]:
        k, th, st, v, _, hist = c
        vk, g = vg(th, state=st)
        upd, st2 = opt.update(g, st, th, value=vk, grad=g, value_fn=f)
        th2 = optax.apply_updates(th, upd)
        good = jnp.all(jnp.isfinite(th2))  # a line search at the rounding floor may return NaN
        th2 = jnp.where(good, th2, th)
        st2 = jax.tree_util.tree_map(lambda a, b: jnp.where(good, a, b), st2, st)
        v2 = optax.tree_utils.tree_get(st2, "value")
        v2 = jnp.where(jnp.isfinite(v2), v2, vk)
        return k + 1, th2, st2, jnp.minimum(v2, vk), vk, hist.at[k].set(vk)

    z0 = jnp.zeros_like(theta0)
    v0 = f(z0)
    c0 = (jnp.asarray(0), z0, opt.init(z0), v0, jnp.inf * v0, jnp.full((steps + 1,), jnp.nan, v0.dtype))
    k, z, _, _, _, hist = jax.lax.while_loop(cond, body, c0)
    return theta0 + z / d, hist.at[k].set(f(z))


@functools.partial(jax.jit, static_argnames=("dt",))
def analyse(
    theta: jax.Array,
    xs: jax.Array,
    us: jax.Array,
    scale: float,
    std_x: jax.Array,
    rms_u: jax.Array,
    state_level: float,
    input_level: float,
    dt: float,
) -> dict[str, Any]:
    """Conditioning and predicted covariance at ``theta`` for the records ``xs, us`` (see module doc).

    Returns a dict: ``H`` (Gauss-Newton Hessian of :func:`loss`), ``cond`` (of ``H`` normalised to unit
    diagonal), ``eig`` / ``weak`` (its eigenvalues and weakest eigenvector), ``cov`` (sandwich),
    ``cov_naive`` (iid), ``grad`` (at ``theta``), ``gn_step`` (one Gauss-Newton step)."""

    def rflat(th: jax.Array) -> jax.Array:
        return jax.vmap(lambda x, u: residuals(th, x, u, scale, dt))(xs, us).reshape(-1)

    r = rflat(theta)
    J = jax.jacfwd(rflat)(theta)
    n = r.shape[0]
    H = 2.0 / n * J.T @ J
    d = jnp.sqrt(jnp.diag(H))
    Hn = H / d[:, None] / d[None, :]
    ev, evec = jnp.linalg.eigh(Hn)
    Hi = jnp.linalg.inv(H)
    g_fn = jax.grad(loss)
    g = g_fn(theta, xs, us, scale, dt)
    Mx, Mu = jax.jacrev(g_fn, argnums=(1, 2))(theta, xs, us, scale, dt)
    sx2 = (state_level * std_x) ** 2
    su2 = (input_level * rms_u) ** 2
    S = jnp.einsum("pknj,qknj,j->pq", Mx, Mx, sx2) + jnp.einsum("pknj,qknj,j->pq", Mu, Mu, su2)
    cov = Hi @ S @ Hi
    p = theta.shape[0]
    s2 = jnp.sum(r**2) / (n - p)
    cov_naive = s2 * jnp.linalg.inv(J.T @ J)
    gn_step = -jnp.linalg.solve(J.T @ J, J.T @ r)
    return {
        "H": H,
        "cond": ev[-1] / ev[0],
        "eig": ev,
        "weak": evec[:, 0],
        "cov": cov,
        "cov_naive": cov_naive,
        "grad": g,
        "gn_step": gn_step,
        "loss": jnp.mean(r**2),
    }


def _total_mass_stats(theta: np.ndarray, cov: np.ndarray) -> tuple[float, float]:
    """std of the total mass ``M = m_Q + m_L + m_C`` and its correlation with ``f_e_z`` (delta method)."""
    c = np.zeros(theta.shape[0])
    c[0], c[1] = np.exp(theta[0]), np.exp(theta[1])
    vM = c @ cov @ c
    cMf = c @ cov[:, 5]
    den = np.sqrt(vM * cov[5, 5])
    return float(np.sqrt(vM)), (float(cMf / den) if den > 0 else float("nan"))


def _summ(th_true: np.ndarray, est: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """Per-parameter errors: relative (exp(log) - 1) for the log-parameters, absolute otherwise."""
    err = est - th_true[None]
    rel = np.where(np.array([n.startswith("log_") for n in names])[None], np.exp(err) - 1, err)
    return rel


def _sweep_row(
    sl: float,
    il: float,
    ok: np.ndarray,
    th: np.ndarray,
    hist: jax.Array,
    an: Mapping[str, jax.Array],
    th_true: np.ndarray,
    names_p: Sequence[str],
) -> dict[str, Any]:
    """One noise level of :func:`sweep` over its seeds: the estimates ``th`` (seeds, p) against the truth,
    the predicted std of :func:`analyse` (``an``, vmapped over seeds) and the fits' histories."""
    seeds = th.shape[0]
    err = _summ(th_true, th, names_p)
    sd_pred = np.sqrt(np.maximum(np.asarray(jax.vmap(jnp.diag)(an["cov"])), 0))
    sd_naive = np.sqrt(np.maximum(np.asarray(jax.vmap(jnp.diag)(an["cov_naive"])), 0))
    gn = (
        np.max(np.abs(np.asarray(an["gn_step"])) / np.maximum(sd_pred, 1e-300), axis=1)
        if (sl or il)
        else np.max(np.abs(np.asarray(an["gn_step"])), axis=1)
    )
    mstats = [_total_mass_stats(th[i], np.asarray(an["cov"][i])) for i in range(seeds)]
    return {
        "state_level": sl,
        "input_level": il,
        "all_finite": bool(ok.all()),
        "err_mean": dict(zip(names_p, err.mean(0))),
        "err_std": dict(zip(names_p, err.std(0, ddof=1))),
        "err_rms": dict(zip(names_p, np.sqrt((err**2).mean(0)))),
        "sd_pred": dict(zip(names_p, sd_pred.mean(0))),
        "sd_naive": dict(zip(names_p, sd_naive.mean(0))),
        "estimates": th,
        "loss_first": np.asarray(hist[:, 0]),
        "loss_last": np.array([h[np.isfinite(h)][-1] for h in np.asarray(hist)]),
        "iterations": np.sum(np.isfinite(np.asarray(hist)), axis=1) - 1,
        "max_gn_step": float(gn.max()),
        "cond": float(np.mean(np.asarray(an["cond"]))),
        "sd_total_mass": float(np.mean([m[0] for m in mstats])),
        "corr_total_mass_f_e_z": float(np.mean([m[1] for m in mstats])),
        "max_grad": float(np.max(np.abs(np.asarray(an["grad"])))),
    }


def sweep(
    *,
    seeds: int = 8,
    state_levels: Sequence[float] = (0.0, 0.01),
    input_levels: Sequence[float] = (0.0, 0.01, 0.05),
    names: Sequence[str] = JOINT,
    t_final: float = 4.0,
    dt: float = 4e-3,
    steps: int = 80,
    fit_tau_e: bool = True,
    log: Callable[[str], Any] | None = print,
) -> dict[str, Any]:
    """Identification over noise levels x seeds; per level the mean / std of the parameter errors over
    seeds, the mean predicted (sandwich and naive) std and the largest Gauss-Newton step / predicted std."""
    import time  # noqa: PLC0415

    if not int(seeds) >= 2:
        raise ValueError(f"seeds = {seeds} is invalid: seeds must be >= 2 (the spread over seeds is reported)")
    if not int(steps) >= 0:
        raise ValueError(f"steps = {steps} is invalid: steps must be >= 0")
    names_p = param_names(fit_tau_e)
    exc = excitations(names)
    th_true = truth_vector(None, fit_tau_e)
    th0 = jnp.asarray(prior_vector(fit_tau_e))
    t0, c0 = time.perf_counter(), time.process_time()
    clean = jax.jit(functools.partial(simulate_records, t_final=t_final, dt=dt))(exc)
    assert bool(jnp.all(clean.ok)), "a noise-free record diverged"
    std_x, rms_u = noise_scales(clean)
    K, N = clean.x.shape[:2]
    gen = jax.jit(jax.vmap(functools.partial(simulate_records, exc, t_final=t_final, dt=dt)))
    fit_v = jax.vmap(fit, in_axes=(None, 0, 0, 0, None, None))
    ana_v = jax.vmap(analyse, in_axes=(0, 0, 0, 0, None, None, None, None, None))
    rows = []
    for sl in state_levels:
        for il in input_levels:
            t1, c1 = time.perf_counter(), time.process_time()
            keys = jax.vmap(lambda s: jax.random.PRNGKey(s))(jnp.arange(seeds))
            nn, ww = jax.vmap(lambda k: add_noise(k, (K, N, 16), (K, N, 4), std_x, rms_u, sl, il))(keys)
            rec = gen(ww)
            ok = np.asarray(jnp.all(rec.ok, axis=1))
            xs = rec.x + nn
            us = rec.u
            scale = jax.vmap(data_scale)(xs)
            th, hist = fit_v(th0, xs, us, scale, dt, steps)
            an = ana_v(th, xs, us, scale, std_x, rms_u, sl, il, dt)
            row = _sweep_row(sl, il, ok, np.asarray(th), hist, an, th_true, names_p)
            row["wall_s"] = time.perf_counter() - t1
            row["cpu_s"] = time.process_time() - c1
            rows.append(row)
            if log is not None:
                log(
                    f"state {sl:g} input {il:g}: "
                    + " ".join(
                        f"{k}={row['err_mean'][k]:+.2e}+-{row['err_std'][k]:.1e}(pred {row['sd_pred'][k]:.1e})"
                        for k in names_p
                    )
                    + f"  gn {row['max_gn_step']:.1e}  {row['wall_s']:.1f} s"
                )
    return {
        "truth": TRUTH,
        "param_names": names_p,
        "records": list(names),
        "seeds": seeds,
        "t_final": t_final,
        "dt": dt,
        "steps": steps,
        "std_x": std_x,
        "rms_u": rms_u,
        "rows": rows,
        "wall_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,
    }


def observability(
    *,
    sets: Mapping[str, Sequence[str]] | None = None,
    t_final: float = 4.0,
    dt: float = 4e-3,
    state_level: float = 0.01,
    input_level: float = 0.01,
    fit_tau_e: bool = True,
) -> dict[str, Any]:
    """At the true parameters on noise-free records: condition number of the normalised Gauss-Newton
    Hessian, weakest direction, predicted std (sandwich, at the given noise levels) and the total-mass /
    ``f_e_z`` correlation, for each single record and for sets of records fitted jointly."""
    sets = {**{n: (n,) for n in EXCITATIONS}, "joint4": JOINT} if sets is None else sets
    names_p = param_names(fit_tau_e)
    allnames = tuple(EXCITATIONS)
    recs = jax.jit(functools.partial(simulate_records, t_final=t_final, dt=dt))(excitations(allnames))
    std_x, rms_u = noise_scales(
        jax.tree_util.tree_map(lambda a: a[np.array([allnames.index(n) for n in JOINT])] if a.ndim > 1 else a, recs)
    )
    th = jnp.asarray(truth_vector(None, fit_tau_e))
    out: dict[str, Any] = {}
    for key, ns in sets.items():
        idx = np.array([allnames.index(n) for n in ns])
        xs, us = recs.x[idx], recs.u[idx]
        an = analyse(th, xs, us, data_scale(xs), std_x, rms_u, state_level, input_level, dt)
        cov = np.asarray(an["cov"])
        sM, cMf = _total_mass_stats(np.asarray(th), cov)
        corr = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
        out[key] = {
            "records": list(ns),
            "cond": float(an["cond"]),
            "eig": np.asarray(an["eig"]),
            "weak": dict(zip(names_p, np.asarray(an["weak"]))),
            "sd_pred": dict(zip(names_p, np.sqrt(np.diag(cov)))),
            "sd_total_mass": sM,
            "corr_total_mass_f_e_z": cMf,
            "corr": corr,
            "thrust_std_over_mean": float(np.std(np.asarray(us[..., 0])) / np.mean(np.asarray(us[..., 0]))),
            "a_z_std": float(np.std(np.diff(np.asarray(xs[..., 10]), axis=-1) / dt)),
        }
    return {"param_names": names_p, "state_level": state_level, "input_level": input_level, "sets": out}


# ----------------------------------------------------------------------------------------------
# mass and drag from one closed-loop record of the GC


def identify_params(
    ts: jax.Array,
    xs: jax.Array,
    us: jax.Array,
    *,
    params: SLSParams | None = None,
    f_e: jax.Array | None = None,
    tau_e: jax.Array | None = None,
    steps: int = 60,
    method: Literal["one_step", "rollout"] = "one_step",
    optimizer: str = "lbfgs",
) -> tuple[dict[str, float], np.ndarray]:
    """Identify ``m_Q``, ``m_L`` and the drag scale (multiplying Table 3.1's ``D, A, B``) from a recorded
    full-state trajectory by gradient (:func:`jaxaero.studies.tuning.identify` on
    ``sls.full_dynamics``; log-parameters, L-BFGS by default -- the split of the total mass between
    quadrotor and load is weakly conditioned and Adam crawls along it). ``L``, ``m_C``, ``J`` are known.

    Args:
      ts (N,), xs (N, 16), us (N, 4): the record (inputs held between samples, e.g. a ``Trajectory``).
      params: the prior model (default Table 3.1); its values are the initial guess.

    Returns:
      ``(estimates, history)``, ``estimates = {"m_Q": kg, "m_L": kg, "drag": scale}``.
    """
    from jaxaero.models import sls  # noqa: PLC0415
    from jaxaero.studies import tuning  # noqa: PLC0415

    p = nominal_params() if params is None else params

    def f(th: Mapping[str, jax.Array], x: jax.Array, u: jax.Array) -> jax.Array:
        s = {
            "m_Q": jnp.exp(th["log_m_Q"]),
            "m_L": jnp.exp(th["log_m_L"]),
            "L": jnp.asarray(p.L),
            "drag": jnp.exp(th["log_drag"]),
        }
        return sls.full_dynamics(x, u, perturbed_params(p, s), f_e, tau_e)

    th0 = {
        "log_m_Q": jnp.log(jnp.asarray(p.m_Q, float)),
        "log_m_L": jnp.log(jnp.asarray(p.m_L, float)),
        "log_drag": jnp.asarray(0.0),
    }
    th, hist = tuning.identify(f, th0, ts, xs, us, method=method, steps=steps, optimizer=optimizer)
    return {
        "m_Q": float(jnp.exp(th["log_m_Q"])),
        "m_L": float(jnp.exp(th["log_m_L"])),
        "drag": float(jnp.exp(th["log_drag"])),
    }, hist


def identify_demo(
    truth: Mapping[str, float] | None = None,
    *,
    t_final: float = 4.0,
    dt: float = 4e-3,
    noise_std: float = 0.0,
    seed: int = 0,
    steps: int = 40,
) -> dict[str, Any]:
    """Record a GC figure-8 closed loop of a plant whose ``m_Q, m_L`` and drag scale are off Table 3.1
    (default truth ``m_Q = 1.75 kg, m_L = 0.2 kg, drag x1.4``), optionally add Gaussian noise of
    ``noise_std`` (relative to each state's std) to the recorded states, and identify them by gradient
    (:func:`identify_params`). Returns ``dict(truth, prior, estimate, rel_error, loss)``."""
    from jaxaero import sim  # noqa: PLC0415
    from jaxaero.control import geometric as G  # noqa: PLC0415
    from jaxaero.models import sls  # noqa: PLC0415
    from jaxaero.thesis import ch3_gc  # noqa: PLC0415

    p = nominal_params()
    truth = {"m_Q": 1.75, "m_L": 0.2, "drag": 1.4} if truth is None else dict(truth)
    pt = perturbed_params(
        p,
        {
            "m_Q": jnp.asarray(truth["m_Q"]),
            "m_L": jnp.asarray(truth["m_L"]),
            "L": jnp.asarray(p.L),
            "drag": jnp.asarray(truth["drag"]),
        },
    )
    ctrl = G.sls_geometric_controller(ch3_gc.gc_model(p), ch3_gc.gc_gains(params=p), tr.figure8_sls)
    x0 = jnp.zeros(16).at[0:3].set(tr.figure8_sls(0.0)[:3] + jnp.array([0.5, -0.5, 0.3]))
    tj = jax.jit(lambda: sim.simulate(lambda t, x, u: sls.full_dynamics(x, u, pt), ctrl, x0, t_final, dt))()
    xs = tj.x
    if noise_std > 0:
        xs = xs + noise_std * jnp.std(xs, axis=0) * jax.random.normal(jax.random.PRNGKey(seed), xs.shape)
    est, hist = identify_params(tj.t, xs, tj.u, params=p, steps=steps)
    prior = {"m_Q": float(p.m_Q), "m_L": float(p.m_L), "drag": 1.0}
    return {
        "truth": truth,
        "prior": prior,
        "estimate": est,
        "noise_std": noise_std,
        "diverged": bool(tj.diverged),
        "rel_error": {k: est[k] / truth[k] - 1 for k in truth},
        "loss_first": float(hist[0]),
        "loss_last": float(hist[-1]),
    }


def configure_sweep(sw: argparse.ArgumentParser) -> None:
    """The arguments of ``jaxaero identify sweep``."""
    sw.add_argument("--seeds", type=int, default=8)
    sw.add_argument("--state-levels", default="0,0.01")
    sw.add_argument("--input-levels", default="0,0.01,0.05")
    sw.add_argument("--records", default=",".join(JOINT))
    sw.add_argument("--t-final", type=float, default=4.0)
    sw.add_argument("--dt", type=float, default=4e-3)
    sw.add_argument("--steps", type=int, default=80)
    sw.add_argument("--out", default=None)
    sw.set_defaults(cmd="sweep")


def configure_observability(ob: argparse.ArgumentParser) -> None:
    """The arguments of ``jaxaero identify observability``."""
    ob.add_argument("--t-final", type=float, default=4.0)
    ob.add_argument("--dt", type=float, default=4e-3)
    ob.add_argument("--out", default=None)
    ob.set_defaults(cmd="observability")


def configure(ap: argparse.ArgumentParser) -> None:
    """Add the ``sweep`` and ``observability`` commands to the parser ``ap``."""
    sub = ap.add_subparsers(dest="cmd", required=True)
    configure_sweep(sub.add_parser("sweep", help="joint identification over noise levels x seeds"))
    configure_observability(sub.add_parser("observability", help="Gauss-Newton conditioning per record and jointly"))


def run(a: argparse.Namespace) -> int:
    """Run ``sweep`` or ``observability`` with the parsed arguments ``a``; print the JSON result and, with
    ``--out``, write it there atomically."""
    import json  # noqa: PLC0415
    import pathlib  # noqa: PLC0415

    from jaxaero import io  # noqa: PLC0415

    jax.config.update("jax_enable_x64", True)
    fl = lambda s: tuple(float(v) for v in s.split(","))  # noqa: E731
    if a.cmd == "sweep":
        res = sweep(
            seeds=a.seeds,
            state_levels=fl(a.state_levels),
            input_levels=fl(a.input_levels),
            names=tuple(a.records.split(",")),
            t_final=a.t_final,
            dt=a.dt,
            steps=a.steps,
        )
    else:
        res = observability(t_final=a.t_final, dt=a.dt)
    txt = json.dumps(res, indent=1, default=lambda o: np.asarray(o).tolist())
    if a.out:
        pathlib.Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        io.write_text(a.out, txt + "\n")
    else:
        print(txt)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``jaxaero identify`` with the command-line arguments ``argv``."""
    ap = argparse.ArgumentParser(prog="jaxaero identify", description=__doc__.splitlines()[0])
    configure(ap)
    return run(ap.parse_args(argv))
