"""The SITL controllers, designed on the analytic model: the full QSFs of Section 3.2, the outer-loop QSF
with the PX4 attitude loop (Section 4.3.1), the integrator preset and an input delay as data."""

from __future__ import annotations

from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero import sim
from jaxaero.thesis.constants import K_SIGMA_STAB as K_SIGMA_QSF0
from jaxaero.thesis.constants import check_variant

__all__ = [
    "K_SIGMA_QSF0",
    "rotor_fit_design_params",
    "full_qsf_controller",
    "outer_qsf_controller",
    "integral_preset_ratios",
]


def _design_params():
    """The design model of the QSFs: Table 3.1 with the rod mass lumped into the drone (m_C = 0).

    With ``m_C > 0`` the load position p_L is not a flat output (see ``jaxaero.models.sls``: the
    centre of oscillation is), and the QSFA finds other structures; the thesis designs on p_L, i.e.
    on the point-load model. So ``m_Q = 1.6 + 0.05 kg``, ``m_C = 0``: the total mass (hover thrust)
    is unchanged, the pendulum inertia differs from the Gazebo plant, which is model error the QSF
    must tolerate, as in the thesis' SITL.
    """
    import dataclasses  # noqa: PLC0415

    from jaxaero.models import sls  # noqa: PLC0415

    t = sls.SLSParams.table_3_1()
    return dataclasses.replace(t, m_Q=float(t.m_Q) + float(t.m_C), m_C=0.0)


def rotor_fit_design_params(rotors: Any = None, params: Any = None) -> Any:
    """The design model of :func:`_design_params` with the lumped drag (2.3b), (2.3d) replaced by the one
    that equals RotorS per-rotor drag at hover (all rotors at Omega_h, rotor plane through the CoM):
    ``D = 4 Omega_h C_D [1, 1, 0]`` kg/s, ``A = 0`` (no drag moment from translation),
    ``B = diag(0, 0, Omega_h C_D sum |l_i|^2)`` (no roll/pitch damping; yaw-rate drag only).

    Table 3.1's ``B = diag(0.9, 0.9, 0.01)`` N m s has no counterpart in the per-rotor model, and a QSF
    that cancels it adds ``+B omega`` to a plant without that damping (``B_11 / J_1 = 30 1/s``): the
    SITL runs designed on Table 3.1 diverge within 1 s (docs/results/mjx.md).
    """
    import dataclasses  # noqa: PLC0415

    from jaxaero.models import rotors as RM  # noqa: PLC0415

    p = _design_params() if params is None else params
    rp = RM.RotorParams.iris() if rotors is None else rotors
    M = float(p.m_Q + p.m_L + p.m_C)
    Om = np.sqrt(M * float(p.g) / (4 * float(rp.C_T)))
    arm = np.asarray(RM.arm_positions(rp))
    d = 4 * Om * float(rp.C_D)
    b3 = Om * float(rp.C_D) * float(np.sum(arm[:, 0] ** 2 + arm[:, 1] ** 2))
    return dataclasses.replace(p, D=np.array([d, d, 0.0]), A=np.zeros((3, 3)), B=np.diag([0.0, 0.0, b3]))


def _full_gain(ctrl):
    """The Section 3.2 LQR gain on the QSF's chains (Q = 100 on the first three, 1 on the rest, R = 0.1)."""
    from jaxaero.control import qsf  # noqa: PLC0415

    if list(ctrl.rho) == [6, 6, 2, 2]:
        return qsf.sls_full_lqr_gain()
    A, B = qsf.brunovsky(ctrl.rho)
    q = []
    for r in ctrl.rho:
        q += [100.0 if (r > 2 and k < 3) else 1.0 for k in range(r)]
    return qsf._lqr(A, B, np.diag(q), 0.1 * np.eye(len(ctrl.rho)))


def full_qsf_controller(
    variant: str, reference: Callable, control_dt: float, params: Any = None
) -> tuple[Any, sim.Controller]:
    """QSF_0 (integral + drag), QSF_1 (drag) or QSF_2 (neither) of Section 3.2, on the analytic 16-state.

    Gains: the Section 3.2 LQR ``K`` and ``K_sigma = [2, 2, 0.5, 0.5]``; design model Table 3.1.
    """
    from jaxaero.control import qsf  # noqa: PLC0415

    check_variant(variant)
    p = _design_params() if params is None else params
    drag = variant != "QSF_2"
    Ks = jnp.array(K_SIGMA_QSF0) if variant == "QSF_0" else None
    try:
        ctrl = qsf.full_system_qsf(p, qsf.sls_full_lqr_gain(), Ks, drag=drag)
    except ValueError:
        # the QSFA found chain lengths other than (6, 6, 2, 2): redo the Section 3.2 LQR on them
        # (the QSFA result is cached per parameter set, so these rebuilds are cheap)
        tmp = None
        for nz in (12, 14, 10, 16, 8):
            try:
                tmp = qsf.full_system_qsf(p, np.zeros((4, nz)), None, drag=drag)
                break
            except ValueError:
                continue
        if tmp is None:
            raise
        ctrl = qsf.full_system_qsf(p, _full_gain(tmp), Ks, drag=drag)
    return ctrl, ctrl.controller(reference, control_dt)


def outer_qsf_controller(
    reference: Callable,
    plant: Any,
    outer_dt: float,
    inner_dt: float,
    params: Any = None,
    gains: Any = None,
    K: Any = None,
) -> tuple[Any, sim.Controller]:
    """Outer-loop QSF (4.24)-(4.29) at ``outer_dt`` + PX4 attitude loop at ``inner_dt``, on the MJX state.

    :func:`jaxaero.control.outer_loop.outer_qsf_px4` with ``measure = plant.to_analytic``: the outer QSF
    sees ``full_to_outer(to_analytic(y))`` and returns the force ``F``, which (4.13) solved for the
    attitude (``thrust="implicit"``, ``psi_d = 0``) turns into an attitude set point held between outer
    updates; the PX4 v1.13 mc_att_control + mc_rate_control loop (``gains`` a
    :class:`jaxaero.control.px4.PX4Gains`) with the plant's rotor chain tracks it. Design model:
    :func:`_design_params` (``params`` overrides). ``K``: the outer LQR gain (default
    :func:`jaxaero.control.qsf.sls_outer_lqr_gain`, Section 4.3.3). Returns ``(outer QSF, controller)``.
    """
    from jaxaero.control import outer_loop, px4, qsf  # noqa: PLC0415

    p = _design_params() if params is None else params
    K = qsf.sls_outer_lqr_gain() if K is None else K
    oq = qsf.outer_loop_qsf(p, K)
    ref3 = lambda t: reference(t)[:3]  # noqa: E731
    chain = px4.QuadRotorChain.from_rotor_params(plant.rotors)
    ctrl = outer_loop.outer_qsf_px4(
        oq,
        ref3,
        params=p,
        outer_dt=outer_dt,
        inner_dt=inner_dt,
        gains=gains,
        chain=chain,
        thrust="implicit",
        measure=lambda y: plant.to_analytic(y)[0],
    )
    return oq, ctrl


def _chain_closed_loop(k, ks):
    """Closed loop of one error chain ``y^(r) = -k z~ - ks sigma``, ``sigma' = z~_1``: the (r+1, r+1)
    matrix on ``[z~ (r), sigma]`` (the block of :meth:`jaxaero.control.qsf.TrackingQSF.closed_loop_matrix`)."""
    k = np.asarray(k, float)
    r = k.size
    A = np.zeros((r + 1, r + 1))
    A[: r - 1, 1:r] = np.eye(r - 1)
    A[r - 1, :r] = -k
    A[r - 1, r] = -float(ks)
    A[r, 0] = 1.0
    return A


def integral_preset_ratios(
    K: Any = None, K_sigma: Sequence[float] = K_SIGMA_QSF0, orders: Sequence[int] = (6, 6, 2, 2)
) -> np.ndarray:
    """``P (4,)``: the integrator preset ``sigma_i(0) = P_i e_i(0)`` that leaves the slowest mode of each
    integral-augmented error chain unexcited by a start at rest with position error ``e(0)``.

    With ``sigma(0) = 0`` and no disturbance, ``sigma`` returns to 0, so ``int_0^inf e dt = 0``: the error
    must change sign and undo the area it built on the way in (about ``e(0) K_2 / K_1 = 2.9 s`` times
    ``e(0)`` for the Section 3.2 gain), and with ``K_sigma = [2, 2, 0.5, 0.5]`` it does so through the
    slowest closed-loop pole (-0.080 rad/s on the p_L1/p_L2 chains). The preset sets ``sigma(0)`` so that
    the left eigenvector ``w`` of that pole is orthogonal to the initial state (``w . [z~(0), sigma(0)] =
    0`` with ``z~(0) = [e(0), 0, ..., 0]`` at rest): the response is then made of the fast modes only.
    A disturbance still drives ``sigma`` at the integral's own rate. ``K`` default: Section 3.2 LQR gain.
    """
    import scipy.linalg  # noqa: PLC0415

    from jaxaero.control import qsf  # noqa: PLC0415

    K = np.asarray(qsf.sls_full_lqr_gain() if K is None else K, float)
    offs = np.concatenate([[0], np.cumsum(orders)]).astype(int)
    P = np.zeros(len(orders))
    for i, r in enumerate(orders):
        if float(K_sigma[i]) == 0.0:
            continue
        A = _chain_closed_loop(K[i, offs[i] : offs[i] + r], K_sigma[i])
        ev, W = scipy.linalg.eig(A, left=True, right=False)
        j = int(np.argmin(np.abs(ev.real)))
        if abs(ev[j].imag) > 1e-9:
            raise ValueError(f"chain {i}: the slowest mode is oscillatory ({ev[j]}); no real preset")
        w = W[:, j].real
        P[i] = -w[0] / w[-1]
    return P


def _delayed(ctrl: sim.Controller, delay: jax.Array, n_max: int, u0: jax.Array) -> sim.Controller:
    """``ctrl`` with its output delayed by ``delay`` control periods (traced, ``0 <= delay <= n_max``;
    the same as :func:`jaxaero.sim.simulate`'s ``delay_steps``, but as data so delays can be vmapped)."""

    def init(x0):
        return ctrl.init(x0), jnp.broadcast_to(jnp.asarray(u0, jnp.asarray(x0).dtype), (n_max, jnp.size(u0)))

    def update(t, y, cs):
        ics, buf = cs
        u, ics, aux = ctrl.update(t, y, ics)
        full = jnp.concatenate([u[None], buf], axis=0)  # full[d] = output of d periods ago
        return full[delay], (ics, full[:-1]), aux

    return sim.Controller(init, update)
