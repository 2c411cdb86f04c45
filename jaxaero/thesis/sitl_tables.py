"""The SITL results as Markdown tables (docs/results/mjx.md)."""

from __future__ import annotations

import numpy as np

from jaxaero.thesis.sitl_scenarios import SCENARIOS

__all__ = ["markdown_table", "robustness_table"]


def _fmt(v, nd=3):
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(f"{float(a):+.{nd}f}" for a in np.asarray(v).ravel()) + "]"
    if isinstance(v, bool):
        return str(v)
    return f"{float(v):.{nd}g}"


def robustness_table(res: dict) -> str:
    """:func:`run_robustness` as a markdown table."""
    out = [
        "| study | noise | delay [periods] | integral | steady-state error p_L [m] (mean, last 5 s) | "
        "max / RMS |e| last 5 s [m] | |e| at 5 / 10 / 20 s [m] | settling (5 cm) [s] | overshoot [m] | "
        "peak rotor [rad/s] | saturated [%] | diverged |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in res["rows"]:
        s = SCENARIOS[m["name"]]
        ea = " / ".join(f"{v:.3f}" for v in m["e_at"].values())
        out.append(
            f"| {m['name']} | {'yes' if s.noise_std is not None else '-'} | {s.delay_steps} | {s.integral} | "
            f"{_fmt(m['steady'])} | {m['steady_max']:.3f} / {m['rms_last']:.3f} | {ea} | {m['settle']:.2f} | "
            f"{m['overshoot']:.3f} | {m['peak_rotor']:.0f} | {100 * m['sat_frac']:.1f} | {m['diverged']} |"
        )
    return "\n".join(out)


def markdown_table(res: dict) -> str:
    """The results of :func:`run_all` as markdown tables."""
    out = [
        "| study | fig. | ctrl | steady-state error p_L [m] (mean, last 5 s) | max |e| last 5 s [m] | "
        "settling (5 cm) [s] | overshoot [m] | peak rotor [rad/s] | saturated [%] | max u_bar [N] | diverged |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in res["rows"]:
        out.append(
            f"| {m['name']} | {m['figure']} | {m['controller']} | {_fmt(m['steady'])} | "
            f"{m['steady_max']:.3f} | {m['settle']:.2f} | {m['overshoot']:.3f} | {m['peak_rotor']:.0f} | "
            f"{100 * m['sat_frac']:.1f} | {m['u_max']:.2f} | {m['diverged']} |"
        )
    out += [
        "",
        "| hexarotor push | lambda_d [N] | measured lambda [N] (mean, last 1 s) | error [N] | ripple (std) [N] | "
        "|f_c| [N] (wanted) | tangential error [m] | in contact [%] | rotor saturated [%] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["push"]:
        out.append(
            f"| {r['actuation']} | {r['lam_d']:g} | {r['lam_mean']:.3f} | {r['lam_err']:+.3f} | "
            f"{r['lam_ripple']:.3f} | {r['f_norm']:.2f} ({r['f_norm_d']:.2f}) | {_fmt(r['e_final'])} | "
            f"{100 * r['contact_frac']:.0f} | {100 * r['sat_frac']:.1f} |"
        )
    out += ["", "| drag along fig8_qsf0 | lumped model | n1 / b1 | n2 / b2 | n3 / b3 |", "|---|---|---|---|---|"]
    for dname, d in res["drag"].items():
        for k in ("F_rotor_rms", "F_lumped_rms", "dF_rms", "dF_max"):
            out.append(f"| {k} [N] (N frame) | {dname} | " + " | ".join(f"{float(v):.4f}" for v in d[k]) + " |")
        for k in ("tau_rotor_rms", "tau_lumped_rms"):
            out.append(f"| {k} [N m] (B frame) | {dname} | " + " | ".join(f"{float(v):.4f}" for v in d[k]) + " |")
    s = res["static_drag"]
    out += [
        "",
        f"Hover (Omega_h = {s['Omega_hover']:.1f} rad/s, Table 3.1 masses): per-rotor drag acts as "
        f"D_eq = 4 Omega_h C_D = {s['D_eq']:.4f} kg/s on b1 and b2; Table 3.1 has D = {np.asarray(s['D_lumped'])}.",
        "",
        "| steady case | lumped (Table 3.1) | per-rotor (RotorS) |",
        "|---|---|---|",
    ]
    for k, v in s.items():
        if isinstance(v, tuple):
            out.append(f"| {k} | {_fmt(v[0], 4)} | {_fmt(v[1], 4)} |")
    return "\n".join(out)
