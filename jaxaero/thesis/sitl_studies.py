"""Every SITL study as table rows: the runs of Sections 3.3 and 4.3.1, the robustness batch, the LTI
diagnosis and the noise / delay diagnostic (the tables of docs/results/mjx.md)."""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING, Any, Callable, Optional, Sequence

import jax
import numpy as np

from jaxaero import io
from jaxaero.thesis.sitl_control import _chain_closed_loop, _design_params
from jaxaero.thesis.sitl_control import integral_preset_ratios, rotor_fit_design_params
from jaxaero.thesis.sitl_drag import drag_along_trajectory, lumped_vs_per_rotor_drag
from jaxaero.thesis.sitl_push import hexarotor_push
from jaxaero.thesis.sitl_run import metrics, run, run_full_batch
from jaxaero.thesis.sitl_scenarios import NOISE_STD, scenario
from jaxaero.thesis.sitl_tables import _fmt

if TYPE_CHECKING:
    from jaxaero import sim

__all__ = [
    "run_all",
    "lti_checks",
    "ROBUSTNESS",
    "run_robustness",
    "NOISE_CHANNELS",
    "noise_delay_diagnostic",
    "compact_runs",
]


def _push_rows(t_push: float, progress: Callable, arrays: dict) -> list:
    """The I&I hexarotor on the plane (wrench and rotor actuation): one row each; trajectories into ``arrays``."""
    push = []
    for act, lam_d in (("wrench", 5.0), ("rotors", 2.0)):
        t0 = time.time()
        progress(f"hexarotor push ({act}, lambda_d = {lam_d} N, {t_push:g} s) ...")
        tr, inf = hexarotor_push(lam_d=lam_d, t_final=t_push, actuation=act)
        t = np.asarray(tr.t)
        last = t >= t[-1] - 1.0
        lam = inf["lam"]
        r = dict(
            actuation=act,
            lam_d=lam_d,
            lam_mean=float(lam[last].mean()),
            lam_err=float(lam[last].mean() - lam_d),
            lam_ripple=float(lam[last].std()),
            f_norm=float(np.linalg.norm(inf["f_c"][last], axis=1).mean()),
            f_norm_d=lam_d * float(np.linalg.norm([1.0, float(inf["plane"].A1), float(inf["plane"].A2)])),
            e_final=np.abs(inf["e"][last]).mean(axis=0),
            contact_frac=float(np.mean(inf["mode"][last] == 1)),
            sat_frac=float(np.mean(inf["saturated"])),
            diverged=bool(tr.diverged),
        )
        push.append(r)
        progress(
            f"  done in {time.time() - t0:.0f} s: "
            + " ".join(f"{k}={_fmt(v) if not isinstance(v, str) else v}" for k, v in r.items())
        )
        arrays[f"push_{act}/t"], arrays[f"push_{act}/lam"], arrays[f"push_{act}/e"] = t, lam, inf["e"]
    return push


#: the batches of :func:`run_all` on the QSF_0/QSF_1 rotor-fit design (``t_full``), the QSF_2 design
#: (``t_full``) and the Table 3.1 design (``t_table31``)
_FULL_BATCH = (
    "stab_qsf0",
    "stab_qsf0_lqr",
    "stab_qsf1",
    "stab_qsf0_far",
    "wind_qsf0",
    "wind_qsf0_lqr",
    "wind_qsf1",
    "fig8_qsf0",
    "fig8_qsf0_lqr",
)


def _qsf_runs(t_full: float, t_outer: float, t_table31: float, progress: Callable) -> dict:
    """name -> ``(traj, xa, info)`` of the full-QSF batches and the outer-loop runs of :func:`run_all`."""
    groups = [
        [scenario(n, t_final=t_full) for n in _FULL_BATCH],
        [scenario("fig8_qsf2", t_final=t_full)],
        [scenario(n, t_final=t_table31) for n in ("stab_qsf0_table31", "fig8_qsf0_table31")],
    ]
    results = {}
    for g in groups:
        t0 = time.time()
        progress(f"batch {[s.name for s in g]} ({g[0].t_final:g} s) ...")
        for s, (tr, xa, info) in zip(g, run_full_batch(g)):
            results[s.name] = (tr, xa, info)
        progress(f"  done in {time.time() - t0:.0f} s")
    for name in ("outer_stab", "outer_stab_q1"):
        t0 = time.time()
        s = scenario(name, t_final=t_outer)
        progress(f"{name} ({t_outer:g} s) ...")
        tr, xa, info = run(s)
        info["scenario"] = s
        results[s.name] = (tr, xa, info)
        progress(f"  done in {time.time() - t0:.0f} s")
    return results


def _drag_rows(tr: sim.Trajectory, info: dict[str, Any], progress: Callable, arrays: dict[str, Any]) -> dict:
    """Lumped against per-rotor drag along one run (what the plant applied against what the QSF compensated),
    for Table 3.1's and the rotor-fit lumped model; the drag trajectories into ``arrays``."""
    drag = {}
    for dname, dp in (("table_3_1", None), ("rotor_fit", rotor_fit_design_params(info["plant"].rotors))):
        d = drag_along_trajectory(info["plant"], tr.x, dp)
        dF = np.asarray(d["F_rotor"] - d["F_lumped"])
        drag[dname] = dict(
            F_rotor_rms=np.sqrt(np.mean(np.asarray(d["F_rotor"]) ** 2, axis=0)),
            F_lumped_rms=np.sqrt(np.mean(np.asarray(d["F_lumped"]) ** 2, axis=0)),
            dF_rms=np.sqrt(np.mean(dF**2, axis=0)),
            dF_max=np.max(np.abs(dF), axis=0),
            tau_rotor_rms=np.sqrt(np.mean(np.asarray(d["tau_rotor"]) ** 2, axis=0)),
            tau_lumped_rms=np.sqrt(np.mean(np.asarray(d["tau_lumped"]) ** 2, axis=0)),
        )
        progress(
            f"drag along fig8_qsf0, lumped = {dname}: " + " ".join(f"{k}={_fmt(v)}" for k, v in drag[dname].items())
        )
        for k, v in d.items():
            arrays[f"drag/{k}" if dname == "table_3_1" else f"drag/{k}_fit"] = np.asarray(v)
    return drag


def run_all(
    t_full: float = 32.0,
    t_outer: float = 15.0,
    t_push: float = 4.0,
    t_table31: float = 6.0,
    save: Optional[str] = None,
    progress: Callable = print,
) -> dict:
    """Every SITL study on MJX (CPU-sized: batch of 5 + 3 single programs), as table rows.

    Groups (one compiled program each): the QSF_0/QSF_1 design with the rotor-fit drag (stabilisation,
    wind and figure-8 with both integral designs, and the far start; ``t_full`` s), the QSF_2 design
    (fig8_qsf2), the QSF_0 design on Table 3.1's drag (stab and figure-8, ``t_table31`` s: they
    diverge), the outer-loop QSF with the PX4 attitude loop (outer_stab, ``t_outer`` s), and the I&I
    hexarotor push (``t_push`` s; wrench and rotor actuation). Also the lumped-vs-per-rotor drag along the
    QSF_0 figure-8. ``save``: an ``.npz`` path for the trajectories (for plotting).
    """
    rows: list[dict[str, Any]] = []
    arrays: dict[str, Any] = {}
    push = _push_rows(t_push, progress, arrays)
    results = _qsf_runs(t_full, t_outer, t_table31, progress)
    for name, (tr, xa, info) in results.items():
        m = metrics(info["scenario"], tr, xa, info["plant"])
        rows.append(m)
        progress("  " + " ".join(f"{k}={_fmt(v) if not isinstance(v, str) else v}" for k, v in m.items()))
        arrays[f"{name}/t"], arrays[f"{name}/xa"], arrays[f"{name}/u"] = (
            np.asarray(tr.t),
            np.asarray(xa),
            np.asarray(tr.u),
        )
        arrays[f"{name}/Omega"] = np.asarray(tr.x[:, 17:21])
        arrays[f"{name}/yd"] = np.asarray(jax.vmap(info["reference"])(tr.t))
    tr, _, info = results["fig8_qsf0"]
    drag = _drag_rows(tr, info, progress, arrays)
    if save:
        io.save_npz(save, **arrays)
    return dict(rows=rows, drag=drag, push=push, static_drag=lumped_vs_per_rotor_drag(), arrays=arrays)


def lti_checks(progress: Callable = print) -> dict:
    """The LTI numbers behind docs/results/mjx.md's the MJX page's diagnosis (numpy, a few seconds).

    * set-point transient of the integral-augmented p_L1 and p_L3 chains (Section 3.2 K) from rest,
      against ``K_sigma`` (thesis 2 / 0.5, a sweep, the augmented LQR of
      :func:`jaxaero.control.qsf.sls_full_lqr_integral_gain` over ``q_sigma``) and with the preset;
    * the p_L2 chain with Table 3.1's roll damping ``B_11 / J_1`` added as positive rate feedback;
    * the QSF_1 steady offset per newton of constant horizontal force on the drone (hover linearisation).
    """
    import scipy.linalg  # noqa: PLC0415

    from jaxaero.control import qsf  # noqa: PLC0415

    K = qsf.sls_full_lqr_gain()
    kx, kz = K[0, :6], K[2, 12:14]
    dt, T = 0.01, 60.0
    ts = np.arange(0.0, T, dt)

    def resp(k, ks, e0, s0=0.0):
        A = _chain_closed_loop(k, ks)
        Phi = scipy.linalg.expm(A * dt)
        x = np.zeros(len(k) + 1)
        x[0], x[-1] = e0, s0
        out = np.empty(ts.size)
        for i in range(ts.size):
            out[i] = x[0]
            x = Phi @ x
        return out

    def settle(en, tol=0.05):
        bad = np.nonzero(np.abs(en) > tol)[0]
        return float(ts[min(bad[-1] + 1, ts.size - 1)]) if bad.size else 0.0

    at = lambda e: [float(e[int(round(t / dt))]) for t in (5.0, 10.0, 20.0)]  # noqa: E731
    out: dict[str, Any] = {}
    P = integral_preset_ratios(K)
    out["preset_P"] = P
    for name, ks, s0 in (("thesis", 2.0, 0.0), ("none", 0.0, 0.0), ("preset", 2.0, P[0])):
        e = resp(kx, ks, 1.0, s0)
        out[f"x_{name}"] = dict(e_at=at(e), settle=settle(e), overshoot=float(-e.min()))
    out["x_ks_sweep"] = {}
    for ks in (0.5, 1.0, 2.0, 5.0, 10.0):
        e = resp(kx, ks, 1.0)
        out["x_ks_sweep"][ks] = dict(
            settle=settle(e),
            overshoot=float(-e.min()),
            slowest=float(np.max(np.linalg.eigvals(_chain_closed_loop(kx, ks)).real)),
        )
    out["x_lqr_sweep"] = {}
    for q in (0.1, 1.0, 10.0, 100.0):
        Ka, Ksa = qsf.sls_full_lqr_integral_gain(q_sigma=(q, q, 10.0, 10.0))
        e = resp(Ka[0, :6], Ksa[0], 1.0)
        out["x_lqr_sweep"][q] = dict(K_sigma=float(Ksa[0]), settle=settle(e), overshoot=float(-e.min()))
    for name, ksx, ksz, px, pz in (("thesis", 2.0, 0.5, 0.0, 0.0), ("preset", 2.0, 0.5, P[0], P[2])):
        ex, ez = resp(kx, ksx, 1.0, px * 1.0), resp(kz, ksz, -0.2, pz * -0.2)
        en = np.sqrt(2 * ex**2 + ez**2)
        out[f"start_{name}"] = dict(e_at=at(en), settle=settle(en))
    # Table 3.1's B on the p_L2 chain: y^(6) = v + b (y^(5) + a y^(3)), b = B_11 / J_1, a = g M / (L m_Q)
    dp = _design_params()
    M, mQ, g, L = float(dp.m_Q + dp.m_L), float(dp.m_Q), float(dp.g), float(dp.L)
    a, b = g * M / (L * mQ), 0.9 / 0.03
    c = np.r_[1.0, kx[::-1]]
    c[1] -= b
    c[3] -= b * a
    out["table31_B_poles"] = np.sort_complex(np.roots(c))
    out["m_per_N"] = (kx[4] - a) * g / (L * mQ * kx[0])
    for k, v in out.items():
        progress(f"{k}: {v}")
    return out


#: the robustness batch (one compiled program): references, integrator preset, state noise, input delay
ROBUSTNESS = (
    "stab_qsf0",
    "stab_qsf0_preset",
    "stab_qsf0_noise",
    "stab_qsf0_delay1",
    "wind_qsf0_preset",
    "fig8_qsf0",
    "fig8_qsf0_noise",
    "fig8_qsf0_delay1",
    "fig8_qsf0_delay2",
)


def run_robustness(t_full: float = 32.0, save: Optional[str] = None, progress: Callable = print) -> dict:
    """The QSF_0 robustness batch (:data:`ROBUSTNESS`, ``t_full`` s, one vmapped program):
    the thesis-gain QSF_0 with the integrator preset, with state noise :data:`NOISE_STD` and with 1-2
    control periods (20-40 ms) of input delay, next to the nominal ``stab_qsf0`` / ``fig8_qsf0``.
    Returns ``dict(rows=[metrics...], arrays=...)`` (``save``: an ``.npz`` of the trajectories)."""
    g = [scenario(n, t_final=t_full) for n in ROBUSTNESS]
    t0 = time.time()
    progress(f"batch {[s.name for s in g]} ({t_full:g} s) ...")
    res = run_full_batch(g)
    progress(f"  done in {time.time() - t0:.0f} s")
    rows: list[dict[str, Any]] = []
    arrays: dict[str, Any] = {}
    for s, (tr, xa, info) in zip(g, res):
        m = metrics(s, tr, xa, info["plant"])
        t = np.asarray(tr.t)
        en = np.linalg.norm(np.asarray(xa[:, :3]) - np.asarray(jax.vmap(s.ref())(tr.t))[:, :3], axis=1)
        m["e_at"] = {tt: float(en[np.searchsorted(t, tt)]) for tt in (5.0, 10.0, 20.0) if tt < t[-1]}
        m["rms_last"] = float(np.sqrt(np.mean(en[t >= t[-1] - 5.0] ** 2)))
        rows.append(m)
        progress("  " + " ".join(f"{k}={_fmt(v) if not isinstance(v, (str, dict)) else v}" for k, v in m.items()))
        arrays[f"{s.name}/t"], arrays[f"{s.name}/xa"], arrays[f"{s.name}/u"] = t, np.asarray(xa), np.asarray(tr.u)
        arrays[f"{s.name}/yd"] = np.asarray(jax.vmap(s.ref())(tr.t))
    if save:
        io.save_npz(save, **arrays)
    return dict(rows=rows, arrays=arrays)


#: state-vector slices of the 21-state MJX plant state, per noise channel (:func:`noise_delay_diagnostic`)
NOISE_CHANNELS = {
    "pos": [0, 1, 2],
    "att": [3, 4, 5, 6],
    "joint": [7, 8],
    "vel": [9, 10, 11],
    "rate": [12, 13, 14],
    "jrate": [15, 16],
}


def noise_delay_diagnostic(t_full: float = 32.0, delays: Sequence[int] = (5, 10), progress: Callable = print) -> list:
    """Which noise channel of :data:`NOISE_STD` drives the ``stab_qsf0`` error (one channel at a time),
    and longer input delays (``delays`` control periods on ``stab_qsf0`` and ``fig8_qsf0``); one batch.
    Returns the metrics rows (with ``rms_last`` and ``u_std_last``: std of ``u`` over the last 5 s)."""
    N = np.asarray(NOISE_STD)
    g = []
    for k, idx in NOISE_CHANNELS.items():
        only = np.zeros(N.size)
        only[idx] = N[idx]
        g.append(
            dataclasses.replace(scenario("stab_qsf0", t_final=t_full), name=f"stab_noise_{k}", noise_std=tuple(only))
        )
    for base in ("stab_qsf0", "fig8_qsf0"):
        g += [
            dataclasses.replace(scenario(base, t_final=t_full), name=f"{base}_delay{d}", delay_steps=d) for d in delays
        ]
    rows = []
    for s, (tr, xa, info) in zip(g, run_full_batch(g)):
        m = metrics(s, tr, xa, info["plant"])
        t = np.asarray(tr.t)
        last = t >= t[-1] - 5.0
        en = np.linalg.norm(np.asarray(xa[:, :3]) - np.asarray(jax.vmap(s.ref())(tr.t))[:, :3], axis=1)
        m["rms_last"] = float(np.sqrt(np.mean(en[last] ** 2)))
        m["u_std_last"] = np.asarray(tr.u)[last].std(axis=0)
        rows.append(m)
        progress(
            f"{s.name}: steady {_fmt(m['steady'])} max/rms last 5 s {m['steady_max']:.3f}/{m['rms_last']:.3f} "
            f"settle {m['settle']:.2f} sat {100 * m['sat_frac']:.1f}% std u last 5 s {_fmt(m['u_std_last'], 4)} "
            f"diverged {m['diverged']}"
        )
    return rows


def compact_runs(src: str, dst: str, hz: float = 10.0) -> None:
    """Copy the ``.npz`` of :func:`run_all` to ``dst`` at ``hz`` samples per second in float32 (for the
    notebook's plots)."""
    d = dict(np.load(src))
    out = {}
    for k, v in d.items():
        group = k.split("/")[0]
        t = d.get("fig8_qsf0/t") if group == "drag" else d.get(group + "/t")
        if t is not None and v.shape[:1] == t.shape and t.size > 1:
            step = max(1, int(round(1.0 / (hz * float(t[1] - t[0])))))
            v = v[::step]
        out[k] = v.astype(np.float32) if v.dtype.kind == "f" else v
    io.save_npz(dst, compressed=True, **out)
