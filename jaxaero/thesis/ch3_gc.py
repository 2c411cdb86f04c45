"""Section 3.2 as data: the GC of [3] against the QSF on the full 16-state SLS (same plant, same references).

Studies (Section 3.2.1-3.2.2; NED, SLS parameters of Table 3.1 with rod mass and rotor drag in the plant):

=====================  ===========================  ======================  ====================
name                   initial state                reference               disturbance
=====================  ===========================  ======================  ====================
``stab_222``           p_L = [2, 2, 2], rest        x = 0 (y_d = 0)         none (Fig. 3.1-3.2)
``stab_m05``           p_L = [-0.5, 1.5, 0], rest   x = 0                   none (Fig. 3.3)
``stab_222_dist``      p_L = [2, 2, 2], rest        x = 0                   f_e, tau_e (Fig. 3.4)
``fig8``               on y_d(0), rest              figure-8 (3.52)         none (Fig. 3.6-3.8)
``fig8_dist``          on y_d(0), rest              figure-8 (3.52)         f_e, tau_e (Fig. 3.9)
=====================  ===========================  ======================  ====================

with ``f_e = [5, 5, 10] N``, ``tau_e = [1, 0, 0] N m`` applied as in (2.16) (``-f_e`` on the quadrotor CoM,
``-tau_e`` on its body). The thesis does not print the initial state of the tracking runs; here the
SLS starts at rest at the reference's initial point (``p_L = y_d(0)``, hanging load, level, yaw 0).
These are the studies of :func:`jaxaero.thesis.ch3.section_3_2_studies` (same data, checked in
``tests/thesis/test_ch3_scenarios.py``); :func:`gc_vs_qsf` puts the GC and QSF_0/QSF_0_th/QSF_1/QSF_2
rows side by side (QSF rows from :func:`jaxaero.thesis.ch3.section_3_2_runs`), and
``docs/results/ch3.md`` has the tables, one per study, with the analysis.

GC gains. The thesis tuned its GC "by trial and error in an effort to match the transient performance
of the QSF" and does not print the gains. Here the match is made explicit: :func:`tune_gc` fits the
loop bandwidths/damping of :class:`jaxaero.control.geometric.SLSGCGains` by gradient descent through
the rollout (jax.grad of ``simulate``) so that the GC's ``p_L(t)`` from ``[2, 2, 2]`` follows the QSF's
LTI error response (the Brunovsky chains closed by the Section 3.2.1 LQR gain, which the QSF realises
exactly); :data:`GC_TUNED` stores the result (see its docstring for how it was obtained).

Results (GC side; 2-core CPU, float64, RK4 dt 2 ms, control 4 ms, ``jaxaero reproduce ch3-gc``)
--------------------------------------------------------------------------------------------------
GC = :data:`GC_TUNED` (fitted to the QSF transient), GC_sep = :data:`GC_BANDWIDTH` (hand design, wide
time-scale separation). ``|e|`` is the load position error [m]; "osc" the peak-to-peak of ``|e|`` over
the last quarter of the run (0 = settled).

=============  ==========================================  ==========================================
study          GC (fitted)                                 GC_sep
=============  ==========================================  ==========================================
stab_222       settles in 11.1 s (5 cm); offset 0.046 m    offset 0.086 m; max tau 4.3 N m
stab_m05       peak dev. p_L3 0.046 m; offset 0.046 m      peak dev. p_L3 0.094 m
stab_222_dist  oscillates, not convergent: RMS 15.8 m,     converges to an offset of 1.80 m
               osc 9.5 m over the last 5 s                 (no integral action), max tau 11 N m
fig8           oscillates: RMS 0.32 m, osc 0.47 m          RMS 0.11 m, osc 0.05 m
fig8_dist      oscillates/diverges: RMS 3.5 m, osc 2.5 m   RMS 1.78 m, osc 0.26 m, max u 55 N
=============  ==========================================  ==========================================

* Offsets without disturbance: the GC has no integral action and does not model the rod, so its
  weight ``m_C g = 0.49 N`` leaves ``0.49 / k_x3`` of vertical error (0.046 m and 0.086 m above).
* The thesis's claims "under disturbance the GC is highly oscillatory and not convergent" and "on the
  figure-8 the GC oscillates or diverges" hold for the GC fitted to the QSF transient; they do not hold
  for the hand design with wide loop separation, which stays stable everywhere (offsets, no
  divergence) at the price of large torques. The fit lowers the attitude bandwidth to 10.5 rad/s, close
  to the cable loop (4.2 rad/s), which is what makes the fitted GC fragile.
* The thesis reports a 0.8 m peak deviation of p_L3 from [-0.5, 1.5, 0]. Not reproduced: 0.046 m
  (fitted), 0.094 m (hand design). Over 128 gain sets drawn log-uniformly within a factor e^(+-0.5) of
  :data:`GC_TUNED` (:func:`gain_sensitivity`), the peak stays below 0.123 m for every set that settles;
  peaks above 0.5 m (13 % of the sets) occur only with gains whose closed loop oscillates or diverges.
  The thesis's gains are not printed, so we cannot tell which its GC had.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Callable, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike, DTypeLike

from jaxaero import sim, trajectories as tr
from jaxaero.control import geometric as G

if TYPE_CHECKING:
    from jaxaero.models.sls import SLSParams

__all__ = [
    "Study",
    "STUDIES",
    "F_E",
    "TAU_E",
    "K_SIGMA_STAB",
    "K_SIGMA_TRACK",
    "initial_state",
    "sls_params",
    "gc_model",
    "GC_TUNED",
    "GC_BANDWIDTH",
    "gc_gains",
    "plant",
    "run_gc",
    "qsf_target_response",
    "tune_gc",
    "metrics",
    "qsf_controller",
    "run_qsf",
    "run_batch",
    "comparison_table",
    "format_table",
    "gain_sensitivity",
    "gc_vs_qsf",
    "markdown_tables",
    "CH3_ORDER",
    "bandwidth_sweep",
]

F_E = (5.0, 5.0, 10.0)  # N, (2.16a), Section 3.2.1
TAU_E = (1.0, 0.0, 0.0)  # N m, (2.16b)


@dataclasses.dataclass(frozen=True)
class Study:
    """One Section 3.2 experiment: initial load position, reference, disturbance, horizon [s]."""

    name: str
    p_L0: Optional[tuple[float, ...]]  # None: start at the reference's initial point
    reference: Callable
    disturbed: bool
    t_final: float
    figure: str


_ORIGIN = tr.setpoint([0.0, 0.0, 0.0, 0.0])

STUDIES = {
    "stab_222": Study("stab_222", (2.0, 2.0, 2.0), _ORIGIN, False, 20.0, "Fig. 3.1-3.2"),
    "stab_m05": Study("stab_m05", (-0.5, 1.5, 0.0), _ORIGIN, False, 20.0, "Fig. 3.3"),
    "stab_222_dist": Study("stab_222_dist", (2.0, 2.0, 2.0), _ORIGIN, True, 20.0, "Fig. 3.4-3.5"),
    "fig8": Study("fig8", None, tr.figure8_sls, False, 40.0, "Fig. 3.6-3.8"),
    "fig8_dist": Study("fig8_dist", None, tr.figure8_sls, True, 40.0, "Fig. 3.9-3.11"),
}


def sls_params() -> SLSParams:
    """Table 3.1 (with rod mass m_C = 0.05 kg and rotor drag D, A, B): the plant of Section 3.2."""
    from jaxaero.models import sls  # noqa: PLC0415

    return sls.SLSParams.table_3_1()


def gc_model(params: SLSParams | None = None) -> G.SLSGCModel:
    """The GC's model of the plant: m_Q, m_L, L, J, g only (rod mass and drag unmodelled, as in [3])."""
    return G.SLSGCModel.from_sls(sls_params() if params is None else params)


#: Per-loop ``(w_x horizontal, zeta_x, w_z vertical, zeta_z, w_q, zeta_q, w_R, zeta_R)`` [rad/s, -]:
#: a hand design with time-scale separation (position ~1 rad/s, cable 5, attitude 25).
GC_BANDWIDTH = (1.2, 0.9, 1.8, 0.9, 5.0, 0.9, 25.0, 0.9)

#: Loop bandwidths fitted by :func:`tune_gc` to the QSF transient (``stab_222``, 20 s horizon, dt 4 ms,
#: swing weight 10, 60 Adam steps, lr 0.03, from :data:`GC_BANDWIDTH`; loss 0.207 -> 0.0075), produced
#: by ``jaxaero reproduce ch3-gc tune`` on the 2-core CPU (float64). The fit lowers the
#: horizontal bandwidth (the QSF's 6-chain starts slowly) and the attitude bandwidth (10.5 rad/s, heavily
#: damped), i.e. it gives up most of the time-scale separation the cascade relies on.
GC_TUNED = (0.623, 0.786, 2.4712, 1.4841, 4.1521, 1.0117, 10.4798, 2.3006)


def gc_gains(bw: Sequence[ArrayLike] | None = None, params: SLSParams | None = None) -> G.SLSGCGains:
    """:class:`SLSGCGains` from loop bandwidths ``(w_x, z_x, w_z, z_z, w_q, z_q, w_R, z_R)``.

    Linearised per-loop designs: ``(m_Q + m_L) e'' = -k_x e - k_v e'`` (horizontal axes 1-2 with
    ``w_x``, vertical axis 3 with ``w_z``), ``m_Q L e_q'' = -k_q e_q - k_w e_q'``, ``J e_R'' = -k_R e_R - k_W e_R'``.
    """
    bw = GC_TUNED if bw is None else bw
    wx, zx, wz, zz, wq, zq, wR, zR = [jnp.asarray(b) for b in bw]
    m = gc_model(params)
    mt = m.m_Q + m.m_L
    mql = m.m_Q * m.L
    k_x = mt * jnp.stack([wx**2, wx**2, wz**2])
    k_v = 2 * mt * jnp.stack([zx * wx, zx * wx, zz * wz])
    one = jnp.ones(3)
    return G.SLSGCGains(
        k_x=k_x, k_v=k_v, k_q=mql * wq**2 * one, k_w=2 * zq * wq * mql * one, k_R=m.J * wR**2, k_W=2 * zR * wR * m.J
    )


def plant(params: SLSParams | None = None, disturbed: bool = False) -> Callable[[Any, jax.Array, jax.Array], jax.Array]:
    """Continuous-time plant ``f(t, x, u)``: ``jaxaero.models.sls.full_dynamics`` with (2.16) disturbances."""
    from jaxaero.models import sls  # noqa: PLC0415

    p = sls_params() if params is None else params
    fe = jnp.asarray(F_E) if disturbed else None
    te = jnp.asarray(TAU_E) if disturbed else None
    return lambda t, x, u: sls.full_dynamics(x, u, p, fe, te)


def initial_state(study: Study, dtype: DTypeLike | None = None) -> jax.Array:
    """Rest state (16,) at ``study.p_L0`` (or at the reference's initial point), load hanging, level."""
    dtype = dtype or jnp.result_type(float)
    p0 = study.reference(jnp.asarray(0.0, dtype))[:3] if study.p_L0 is None else jnp.asarray(study.p_L0, dtype)
    return jnp.zeros(16, dtype).at[0:3].set(p0)


def run_gc(
    study: Study | str,
    gains: Optional[G.SLSGCGains] = None,
    *,
    params: SLSParams | None = None,
    dt: float = 2e-3,
    control_dt: float = 4e-3,
    t_final: Optional[float] = None,
    x0: jax.Array | None = None,
) -> sim.Trajectory:
    """Roll out the GC on the full plant for one study (RK4, plant step ``dt``, controller ZOH ``control_dt``)."""
    study = STUDIES[study] if isinstance(study, str) else study
    p = sls_params() if params is None else params
    gains = gc_gains(params=p) if gains is None else gains
    ctrl = G.sls_geometric_controller(gc_model(p), gains, study.reference)
    x0 = initial_state(study) if x0 is None else x0
    return sim.simulate(
        plant(p, study.disturbed), ctrl, x0, study.t_final if t_final is None else t_final, dt, control_dt=control_dt
    )


# ----------------------------------------------------------------------------------------------
# the QSF's target transient and the GC fit


def _lqr_chain(n, q_diag, r=0.1):
    import scipy.linalg as sl  # noqa: PLC0415

    A = np.diag(np.ones(n - 1), 1)
    B = np.zeros((n, 1))
    B[-1] = 1.0
    S = sl.solve_continuous_are(A, B, np.diag(q_diag), np.array([[r]]))
    K = (B.T @ S) / r
    return A - B @ K


def _start(study: Study) -> tuple[float, ...]:
    """The initial load position of a set-point study (one that does not start on its reference)."""
    if study.p_L0 is None:
        raise ValueError(f"study {study.name!r}: p_L0 is None (it starts on its reference): no set-point transient")
    return study.p_L0


def qsf_target_response(p_L0: Sequence[float], t: ArrayLike) -> np.ndarray:
    """The QSF's closed-loop ``p_L(t)`` (N, 3) from rest at ``p_L0`` towards 0 with no disturbance.

    The QSF makes the error dynamics LTI (3.48): ``p_L1, p_L2`` are 6-chains, ``p_L3`` (and psi) 2-chains,
    closed by the Section 3.2.1 LQR gain (Q_1 = Q_2 = diag(100, 100, 100, 1, 1, 1), Q_3 = Q_4 = I_2,
    R = 0.1). Starting at rest the higher derivatives of the error are zero. (Integral action does not
    act without disturbance.) Uses scipy (imported here).
    """
    import scipy.linalg as sl  # noqa: PLC0415

    t = np.asarray(t, float)
    A6 = _lqr_chain(6, [100, 100, 100, 1, 1, 1])
    A2 = _lqr_chain(2, [1, 1])
    out = np.zeros((t.size, 3))
    for i in range(3):
        A = A6 if i < 2 else A2
        z0 = np.zeros(A.shape[0])
        z0[0] = p_L0[i]
        out[:, i] = [(sl.expm(A * ti) @ z0)[0] for ti in t]
    return out


def tune_gc(
    bw0: Sequence[float] = GC_BANDWIDTH,
    *,
    steps: int = 60,
    lr: float = 0.03,
    t_final: float = 20.0,
    dt: float = 4e-3,
    swing_weight: float = 10.0,
    verbose: bool = True,
) -> tuple[np.ndarray, list[float]]:
    """Fit the GC's loop bandwidths so its ``stab_222`` transient matches the QSF's (gradient descent).

    Loss: mean over time of ``|p_L^GC(t) - p_L^QSF(t)|^2`` (the QSF's LTI response,
    :func:`qsf_target_response`) plus ``0.1 psi^2`` plus ``swing_weight`` times the mean residual cable
    swing ``alpha^2 + beta^2 + 0.1 (gamma_alpha^2 + gamma_beta^2)`` over the last 40 % of the horizon
    (without it the fit trades a slowly growing cable oscillation for a closer early transient, over a
    short horizon); parameters are optimised in log space (positive)
    with Adam (optax), gradients by reverse mode through :func:`jaxaero.sim.simulate`. Returns
    ``(bw (8,) numpy, loss history)``.
    """
    import optax  # noqa: PLC0415

    study = STUDIES["stab_222"]
    p = sls_params()
    t = np.arange(int(round(t_final / dt))) * dt
    target = jnp.asarray(qsf_target_response(_start(study), t))
    x0 = initial_state(study)
    pl = plant(p, False)

    def loss(logbw):
        gains = gc_gains(tuple(jnp.exp(logbw)), p)
        ctrl = G.sls_geometric_controller(gc_model(p), gains, study.reference)
        traj = sim.simulate(pl, ctrl, x0, t_final, dt, control_dt=dt)
        e = traj.x[:, 0:3] - target
        tail = traj.x[int(0.6 * traj.x.shape[0]) :]
        # the QSF's cable also comes to rest: penalise residual swing (angles, rates) over the last 40 %
        swing = jnp.mean(jnp.sum(tail[:, 3:5] ** 2, axis=1) + 0.1 * jnp.sum(tail[:, 11:13] ** 2, axis=1))
        return (
            jnp.mean(jnp.sum(e * e, axis=1))
            + 0.1 * jnp.mean(traj.x[:, 7] ** 2)
            + swing_weight * swing
            + 10.0 * traj.diverged
        )

    vg = jax.jit(jax.value_and_grad(loss))
    opt = optax.adam(lr)
    theta = jnp.log(jnp.asarray(bw0, float))
    state = opt.init(theta)
    hist = []
    for k in range(steps):
        val, g = vg(theta)
        g = jnp.where(jnp.isfinite(g), g, 0.0)
        upd, state = opt.update(g, state)
        theta = theta + upd
        hist.append(float(val))
        if verbose and (k % 10 == 0 or k == steps - 1):
            print(f"tune_gc step {k:3d} loss {float(val):.5f} bw {np.round(np.exp(np.asarray(theta)), 3)}", flush=True)
    return np.exp(np.asarray(theta)), hist


def _gc_rollouts(
    bw: jax.Array, p: SLSParams, pl: Callable, x0s: Sequence[jax.Array], t_final: float, dt: float
) -> list[sim.Trajectory]:
    """The GC with loop bandwidths ``bw`` (8,) on the stab_222 reference, one rollout per initial state."""
    ctrl = G.sls_geometric_controller(
        gc_model(p), gc_gains(tuple(bw[i] for i in range(8)), p), STUDIES["stab_222"].reference
    )
    return [sim.simulate(pl, ctrl, x0, t_final, dt, control_dt=dt) for x0 in x0s]


def _tail_oscillation(traj):
    """Peak-to-peak of ``|p_L|`` over the last quarter of ``traj``."""
    en = jnp.linalg.norm(traj.x[-(traj.x.shape[0] // 4) :, 0:3], axis=1)
    return jnp.max(en) - jnp.min(en)


def gain_sensitivity(
    n: int = 256,
    *,
    spread: float = 0.5,
    seed: int = 0,
    t_final: float = 20.0,
    dt: float = 4e-3,
    center: Sequence[float] | None = None,
) -> dict[str, np.ndarray]:
    """How much the GC's transient depends on its gains: ``n`` gain sets, all in one ``vmap``.

    Loop bandwidths are drawn log-uniformly within a factor ``exp(+-spread)`` of ``center`` (default
    :data:`GC_TUNED`); for each set the ``stab_222`` and ``stab_m05`` studies are rolled out.
    Returns a dict of numpy arrays: ``bw (n, 8)``, ``fit (n,)`` (the :func:`tune_gc` position loss on
    ``stab_222`` without the swing term), ``peak_e3_m05 (n,)`` (max ``|p_L3|`` from ``[-0.5, 1.5, 0]``),
    ``final_err_222 (n,)``, ``osc_222 (n,)`` (peak-to-peak of ``|p_L|`` over the last quarter) and
    ``diverged (n, 2)``.
    """
    p = sls_params()
    c = np.log(np.asarray(GC_TUNED if center is None else center, float))
    rng = np.random.default_rng(seed)
    bw = np.exp(c + rng.uniform(-spread, spread, size=(n, 8)))
    s222, sm05 = STUDIES["stab_222"], STUDIES["stab_m05"]
    t = np.arange(int(round(t_final / dt))) * dt
    target = jnp.asarray(qsf_target_response(_start(s222), t))
    pl = plant(p, False)
    x222, xm05 = initial_state(s222), initial_state(sm05)

    def one(b):
        a, b_ = _gc_rollouts(b, p, pl, (x222, xm05), t_final, dt)
        e = a.x[:, 0:3] - target
        return dict(
            fit=jnp.mean(jnp.sum(e * e, axis=1)),
            peak_e3_m05=jnp.max(jnp.abs(b_.x[:, 2])),
            final_err_222=jnp.linalg.norm(a.x_final[0:3]),
            osc_222=_tail_oscillation(a),
            diverged=jnp.stack([a.diverged, b_.diverged]),
        )

    out = jax.jit(jax.vmap(one))(jnp.asarray(bw))
    res = {k: np.asarray(v) for k, v in out.items()}
    res["bw"] = bw
    return res


def bandwidth_sweep(
    w_x: Sequence[float] = (0.6, 1.0, 1.5, 2.0, 3.0),
    w_q: Sequence[float] = (2.0, 4.0, 8.0),
    *,
    base: Sequence[float] | None = None,
    t_final: float = 20.0,
    dt: float = 4e-3,
    params: SLSParams | None = None,
) -> dict[str, np.ndarray]:
    """Peak ``p_L3`` deviation from ``[-0.5, 1.5, 0]`` (``stab_m05``) over a grid of the GC's horizontal
    position bandwidth ``w_x`` and cable bandwidth ``w_q`` (the other loop parameters from ``base``,
    default :data:`GC_TUNED`), all in one ``vmap``; also whether ``stab_222`` settles.

    Returns a dict of numpy arrays of shape ``(len(w_x), len(w_q))``: ``peak_e3_m05`` [m],
    ``peak_e3_222`` [m] (beyond the initial 2 m), ``osc_222`` (peak-to-peak of ``|p_L|`` over the last
    quarter, m), ``diverged`` (either study).
    """
    p = sls_params() if params is None else params
    b = np.asarray(GC_TUNED if base is None else base, float)
    grid = np.array([[wx, b[1], b[2], b[3], wq, b[5], b[6], b[7]] for wx in w_x for wq in w_q])
    s222, sm05 = STUDIES["stab_222"], STUDIES["stab_m05"]
    pl = plant(p, False)
    x222, xm05 = initial_state(s222), initial_state(sm05)

    def one(bw):
        a, c = _gc_rollouts(bw, p, pl, (x222, xm05), t_final, dt)
        return dict(
            peak_e3_m05=jnp.max(jnp.abs(c.x[:, 2])),
            peak_e3_222=jnp.maximum(jnp.max(jnp.abs(a.x[:, 2])) - 2.0, 0.0),
            osc_222=_tail_oscillation(a),
            diverged=a.diverged | c.diverged,
        )

    out = jax.jit(jax.vmap(one))(jnp.asarray(grid))
    shp = (len(w_x), len(w_q))
    return {k: np.asarray(v).reshape(shp) for k, v in out.items()}


# ----------------------------------------------------------------------------------------------
# metrics and the comparison table


def metrics(traj: sim.Trajectory, study: Study, settle_tol: float = 0.05) -> dict[str, Any]:
    """Scalar summary of a rollout against its reference.

    Keys: ``peak_dev`` (3,) max over the run of ``|p_L,i - y_d,i|`` [m]; ``peak_dev3_beyond_start`` max of ``|p_L3 - y_d3|`` exceeding its initial value [m];
    ``final_err`` (3,) [m] and ``final_psi_err`` [rad] at the end; ``rms_last`` RMS of ``|p_L - y_d|``
    over the last quarter [m]; ``osc_last`` peak-to-peak of ``|p_L - y_d|`` over the last quarter [m]
    (0 when converged, large when oscillating); ``settle`` time after which ``|p_L - y_d|`` stays
    below ``settle_tol`` [s] (inf if never); ``u_max`` (4,) max ``|u|``; ``diverged``; ``singular``.
    """
    t = np.asarray(traj.t)
    x = np.asarray(traj.x)
    yd = np.asarray(jax.vmap(study.reference)(jnp.asarray(traj.t)))
    e = x[:, 0:3] - yd[:, 0:3]
    en = np.linalg.norm(e, axis=1)
    epsi = np.angle(np.exp(1j * (x[:, 7] - yd[:, 3])))
    q = len(t) // 4
    above = np.where(en > settle_tol)[0]
    settle = 0.0 if above.size == 0 else (float("inf") if above[-1] == len(t) - 1 else float(t[above[-1] + 1]))
    sing = traj.aux.get("singular") if isinstance(traj.aux, dict) else None
    return dict(
        peak_dev=np.abs(e).max(0),
        peak_dev3_beyond_start=float(max(0.0, np.abs(e[:, 2]).max() - abs(e[0, 2]))),
        final_err=e[-1],
        final_psi_err=float(epsi[-1]),
        rms_last=float(np.sqrt(np.mean(en[-q:] ** 2))),
        osc_last=float(np.ptp(en[-q:])),
        settle=settle,
        u_max=np.abs(np.asarray(traj.u)).max(0),
        diverged=bool(traj.diverged),
        singular=bool(np.any(np.asarray(sing))) if sing is not None else False,
    )


from jaxaero.thesis.constants import K_SIGMA_STAB, K_SIGMA_TRACK  # noqa: E402


def _qsf_gains(variant: int) -> tuple[Any, Any]:
    """``(K, K_sigma or None)`` of QSF_variant, as in :mod:`jaxaero.thesis.ch3`: QSF_0 takes ``K`` and
    ``K_sigma`` from the augmented LQR (:func:`jaxaero.control.qsf.sls_full_lqr_integral_gain`, the
    thesis's ``K_sigma`` being too slow or unstable, see ch3's docstring), QSF_1/QSF_2 the Section 3.2 LQR
    gain without integral action."""
    from jaxaero.control import qsf  # noqa: PLC0415
    from jaxaero.thesis import ch3  # noqa: PLC0415

    if variant == 0:
        K, ks = qsf.sls_full_lqr_integral_gain(ch3.SLSScenario.q_sigma)
        return K, ks
    return qsf.sls_full_lqr_gain(), None


def qsf_controller(
    study: Study, variant: int = 0, params: SLSParams | None = None, control_dt: float = 4e-3
) -> sim.Controller:
    """QSF_0/1/2 of Section 3.2 for a study (a :class:`jaxaero.sim.Controller`).

    QSF_0: integral action + drag compensation; QSF_1: drag compensation only; QSF_2: neither
    (Section 3.2.1); gains :func:`_qsf_gains`.
    """
    from jaxaero.control import qsf  # noqa: PLC0415

    p = sls_params() if params is None else params
    K, ks = _qsf_gains(variant)
    return qsf.full_system_qsf(p, K, ks, drag=variant in (0, 1)).controller(study.reference, control_dt)


def run_qsf(
    study: Study | str, variant: int = 0, *, params: SLSParams | None = None, dt: float = 2e-3, control_dt: float = 4e-3
) -> Optional[sim.Trajectory]:
    """Roll out QSF_variant on the same plant as :func:`run_gc` (jitted here: the QSF is built from
    concrete parameters, outside jit)."""
    study = STUDIES[study] if isinstance(study, str) else study
    p = sls_params() if params is None else params
    ctrl = qsf_controller(study, variant, p, control_dt)
    x0 = initial_state(study)
    return jax.jit(
        lambda: sim.simulate(plant(p, study.disturbed), ctrl, x0, study.t_final, dt, control_dt=control_dt)
    )()


def run_batch(
    controller: str = "GC",
    variant: int = 0,
    *,
    params: SLSParams | None = None,
    studies: Sequence[str | Study] = tuple(STUDIES),
    gains: G.SLSGCGains | None = None,
    dt: float = 2e-3,
    control_dt: float = 4e-3,
) -> dict[str, sim.Trajectory]:
    """All studies in one jitted ``vmap`` (one compilation per controller): ``{name: Trajectory}``.

    The studies differ only in data (initial state, reference weight ``w`` in ``w * figure8(t)``,
    disturbance on/off, ``K_sigma``), so they batch; each runs ``max(t_final)`` and is cut to its own
    horizon. ``controller``: ``"GC"`` (``gains``, default :func:`gc_gains`) or ``"QSF"`` (QSF_variant with
    the gains of :func:`_qsf_gains`, built inside the batch from the QSFA structure cached on the first,
    concrete build). ``studies``: names of :data:`STUDIES` or :class:`Study` objects. Returns {} if the
    QSF is unavailable.
    """
    from jaxaero.models import sls  # noqa: PLC0415
    from jaxaero.thesis.ch3 import lane_trajectory  # noqa: PLC0415

    p = sls_params() if params is None else params
    sts = [STUDIES[n] if isinstance(n, str) else n for n in studies]
    T = max(st.t_final for st in sts)
    x0 = jnp.stack([initial_state(st) for st in sts])
    w = jnp.asarray([0.0 if st.p_L0 is not None else 1.0 for st in sts])
    dist = jnp.asarray([1.0 if st.disturbed else 0.0 for st in sts])
    if any(st.reference not in (_ORIGIN, tr.figure8_sls) for st in sts):
        raise ValueError("run_batch: studies must use the origin set point or figure8_sls")
    if controller == "QSF":
        try:
            from jaxaero.control import qsf  # noqa: PLC0415

            K, ks0 = _qsf_gains(variant)
            qsf.full_system_qsf(p, K, ks0, drag=variant in (0, 1))  # cache
        except Exception:  # noqa: BLE001 - not importable, or no (6,6,2,2) structure for these params
            return {}
    elif controller != "GC":
        raise ValueError(f"controller = {controller!r} is invalid: must be 'GC' or 'QSF'")
    g0 = gc_gains(params=p) if gains is None else gains
    fe0, te0 = jnp.asarray(F_E), jnp.asarray(TAU_E)

    def one(x0_, w_, d_):
        ref = lambda t: w_ * tr.figure8_sls(t)  # noqa: E731
        pl = lambda t, x, u: sls.full_dynamics(x, u, p, d_ * fe0, d_ * te0)  # noqa: E731
        if controller == "GC":
            ctrl = G.sls_geometric_controller(gc_model(p), g0, ref)
        else:
            ctrl = qsf.full_system_qsf(p, K, ks0, drag=variant in (0, 1)).controller(ref, control_dt)
        return sim.simulate(pl, ctrl, x0_, T, dt, control_dt=control_dt)

    trajs = jax.jit(jax.vmap(one))(x0, w, dist)
    out = {}
    for i, st in enumerate(sts):
        n = int(round(st.t_final / control_dt))
        tj = lane_trajectory(trajs, i, n)
        out[st.name] = tj
    return out


def comparison_table(
    studies: Sequence[str] = tuple(STUDIES),
    gains: G.SLSGCGains | None = None,
    with_qsf: bool = True,
    params: SLSParams | None = None,
    variants: Sequence[int] = (0, 1, 2),
) -> list[dict[str, Any]]:
    """One row per (study, controller): the :func:`metrics` of GC and (if available) QSF_0/1/2.

    ``params``: the plant (and design model) parameters, default Table 3.1 (:func:`sls_params`);
    e.g. ``SLSParams.table_4_1()`` (m_C = 0, which Section 3.2's text names).
    """
    rows = []
    p = sls_params() if params is None else params  # concrete, outside jit
    gains = gc_gains(params=p) if gains is None else gains
    for name in studies:
        st = STUDIES[name]
        tj = jax.jit(lambda: run_gc(st, gains, params=p))()
        rows.append(dict(study=name, controller="GC", **metrics(tj, st)))
        if with_qsf:
            for v in variants:
                tq = run_qsf(st, v, params=p)
                if tq is not None:
                    rows.append(dict(study=name, controller=f"QSF_{v}", **metrics(tq, st)))
    return rows


#: ch3's Section 3.2 studies (:func:`jaxaero.thesis.ch3.section_3_2_studies`) in their order, by name here
CH3_ORDER = {"stab": ("stab_222", "stab_m05", "stab_222_dist"), "track": ("fig8", "fig8_dist")}


def gc_vs_qsf(
    *,
    dt: float = 2e-3,
    control_dt: float = 4e-3,
    params: SLSParams | None = None,
    gains: G.SLSGCGains | None = None,
    t_stab: Optional[float] = None,
    t_track: Optional[float] = None,
    qsf_variants: Sequence[str] | None = None,
    gc_labels: Sequence[tuple[str, Sequence[float] | None]] = (("GC", None),),
    groups: Sequence[str] = ("stab", "track"),
    progress: Callable[[str], Any] = print,
) -> list[dict[str, Any]]:
    """GC against QSF_0/QSF_0_th/QSF_1/QSF_2 on every Section 3.2 study: same plant (``params``, default
    Table 3.1), same references, initial states and disturbances, same RK4 step ``dt`` and controller
    period ``control_dt`` (zero-order hold) for every controller.

    The QSF rows come from :func:`jaxaero.thesis.ch3.section_3_2_runs` (one source for both tables);
    the GC rows from :func:`run_batch`. ``groups``: ``"stab"`` and/or ``"track"`` studies. ``gc_labels``: ``(label, bandwidths or None)`` pairs (None:
    :data:`GC_TUNED`). Returns one row per (study, controller): ``study`` (name in :data:`STUDIES`),
    ``variant`` (controller label), the :func:`jaxaero.thesis.ch3.metrics` keys (peak, steady, rmse per
    output, thrust range, singular/diverged with times), ``gc`` (this module's :func:`metrics`) and
    ``traj`` (the :class:`jaxaero.sim.Trajectory`).
    """
    from jaxaero.thesis import ch3  # noqa: PLC0415

    p = sls_params() if params is None else params
    qsf_variants = ch3.TABLE_VARIANTS if qsf_variants is None else qsf_variants
    scns = ch3.section_3_2_studies(t_stab, t_track)
    by_name = {n: s for g in CH3_ORDER for n, s in zip(CH3_ORDER[g], scns[g])}
    rows = []
    for label, bw in gc_labels:
        g = gc_gains(bw, p) if gains is None or bw is not None else gains
        for gname in groups:
            sts = [dataclasses.replace(STUDIES[n], t_final=by_name[n].t_final) for n in CH3_ORDER[gname]]
            progress(f"{label}: {gname} studies ({sts[0].t_final:g} s) ...")
            res = run_batch("GC", params=p, studies=sts, gains=g, dt=dt, control_dt=control_dt)
            for st in sts:
                tj = res[st.name]
                rows.append(
                    dict(study=st.name, variant=label, gc=metrics(tj, st), traj=tj, **ch3.metrics(by_name[st.name], tj))
                )
    if qsf_variants:
        name_of = {s.name: n for n, s in by_name.items()}
        for r in ch3.section_3_2_runs(
            control_dt, dt, t_stab, t_track, p, groups=groups, variants=qsf_variants, progress=progress
        ):
            n = name_of[r["study"].name]
            rows.append(
                dict(
                    study=n,
                    variant=r["variant"],
                    gc=metrics(r["traj"], STUDIES[n]),
                    traj=r["traj"],
                    **ch3.metrics(r["study"], r["traj"]),
                )
            )
    order = {n: i for i, n in enumerate(STUDIES)}
    rows.sort(key=lambda r: order[r["study"]])
    return rows


def markdown_tables(rows: list[dict[str, Any]]) -> str:
    """One markdown table per study of :func:`gc_vs_qsf` rows (peak, steady-state, RMSE per controller)."""
    from jaxaero.thesis import ch3  # noqa: PLC0415

    out = []
    for n in dict.fromkeys(r["study"] for r in rows):
        st = STUDIES[n]
        out.append(f"### {n} ({st.figure})\n\n" + ch3.markdown_table(rows, n))
        out.append(
            "\npeak p_L3 deviation beyond its initial value [m]: "
            + ", ".join(f"{r['variant']} {r['gc']['peak_dev3_beyond_start']:.3f}" for r in rows if r["study"] == n)
        )
    return "\n\n".join(out)


def format_table(rows: list[dict[str, Any]]) -> str:
    """Plain-text table of :func:`comparison_table` rows."""
    hdr = (
        f"{'study':15s} {'ctrl':6s} {'div':>4s} {'peak|e1|':>8s} {'peak|e2|':>8s} {'peak|e3|':>8s} "
        f"{'final|e|':>8s} {'psi_f':>7s} {'rms_lastQ':>9s} {'osc_lastQ':>9s} {'settle5cm':>9s} "
        f"{'max u':>7s} {'max|tau|':>8s}"
    )
    lines = [hdr]
    for r in rows:
        lines.append(
            f"{r['study']:15s} {r['controller']:6s} {str(r['diverged'])[0]:>4s} {r['peak_dev'][0]:8.3f} "
            f"{r['peak_dev'][1]:8.3f} {r['peak_dev'][2]:8.3f} {np.linalg.norm(r['final_err']):8.3f} "
            f"{r['final_psi_err']:7.3f} {r['rms_last']:9.3f} {r['osc_last']:9.3f} {r['settle']:9.2f} "
            f"{r['u_max'][0]:7.2f} {r['u_max'][1:].max():8.3f}"
        )
    return "\n".join(lines)
