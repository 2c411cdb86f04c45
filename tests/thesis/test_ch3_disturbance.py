"""The Section 3.2 constant disturbance with the time-scaled gain set (docs/results/ch3.md, "What it takes").

With the printed LQR weights no QSF_0 rejects f_e = [5, 5, 10] N, tau_e = [1, 0, 0] N m; with the x/y
chains twice as fast (``ch3.SCALED_GAIN_SET``) QSF_0 converges while QSF_1 keeps the steady error the
error-chain equilibrium predicts (``ch3.disturbed_equilibrium``).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import sim
from jaxaero.control import qsf
from jaxaero.models import sls
from jaxaero.thesis import ch3


@pytest.mark.parametrize("scale", [0.5, 2.0, 3.0])
def test_time_scaled_gain_is_the_lqr_gain_with_scaled_weights(scale):
    # for y^(6) = v, the weights q_j scale^(2 (6 - j)) on y^(j) and the same r give the time-scaled gain
    q = np.array([100.0, 100.0, 100.0, 1.0, 1.0, 1.0])
    K = qsf.sls_full_time_scaled_gain(scale)
    K_lqr = qsf.sls_full_lqr_gain(tuple(q * scale ** (2 * (6 - np.arange(6)))))
    np.testing.assert_allclose(K[:2], K_lqr[:2], rtol=1e-7)
    np.testing.assert_array_equal(K[2:], qsf.sls_full_lqr_gain()[2:])  # z and psi chains as printed
    # the closed-loop poles of the x/y chains (with the integrator) are the printed ones times scale
    K0, ks0 = qsf.sls_full_lqr_gain(), np.array([2.0, 2.0, 0.5, 0.5])
    Ks, kss = qsf.sls_full_time_scaled_gain(scale, ks0)
    np.testing.assert_allclose(kss, [2 * scale**7, 2 * scale**7, 0.5, 0.5])

    def poles(K, ks):  # p_L1 chain with its integrator: [z~_1..6, sigma_1]
        A, B = qsf.brunovsky([6, 6, 2, 2])
        a = np.zeros((7, 7))
        a[:6, :6] = (A - B @ K)[:6, :6]
        a[5, 6] = -ks[0]
        a[6, 0] = 1.0
        return np.sort_complex(np.linalg.eigvals(a))

    np.testing.assert_allclose(poles(Ks, kss), np.sort_complex(scale * poles(K0, ks0)), rtol=1e-6, atol=1e-9)
    with pytest.raises(ValueError, match="scale"):
        qsf.sls_full_time_scaled_gain(0.0)


def test_scaled_qsf0_rejects_the_disturbance_and_qsf1_keeps_the_predicted_offset():
    # one vmapped program: QSF_0 (scaled K, K_sigma) and QSF_1 (scaled K) from p_L(0) = [2, 2, 2] under the
    # Section 3.2 disturbance, 15 s, QSF every 10 ms, RK4 5 ms (docs: 20 s at 4 ms / 2 ms, the same picture)
    p = sls.SLSParams.table_3_1()
    scn = dataclasses.replace(ch3.disturbed_stabilization(15.0), control_dt=0.01, dt=5e-3)
    K, ks = qsf.sls_full_time_scaled_gain(**ch3.SCALED_GAIN_SET)
    pred = ch3.disturbed_equilibrium(K, scn.f_e, scn.tau_e, p)
    assert pred["residual"] < 1e-9
    # the LTI chains' steady state: metres, not the tens of metres of the printed gains (77 / 115 m)
    np.testing.assert_allclose(pred["e"], [-3.175, -3.783, -1.747], atol=2e-3)

    def one(ksv):
        c = qsf.full_system_qsf(p, K, ksv)
        f = lambda t, x, u: sls.full_dynamics(x, u, p, scn.f_e, scn.tau_e)  # noqa: E731
        return sim.simulate(
            f, c.controller(scn.reference, scn.control_dt), scn.x0, scn.t_final, scn.dt, control_dt=scn.control_dt
        )

    trs = jax.jit(jax.vmap(one))(jnp.stack([jnp.asarray(ks), jnp.zeros(4)]))
    m0, m1 = (ch3.metrics(scn, jax.tree_util.tree_map(lambda a, i=i: a[i], trs)) for i in range(2))
    assert not m0["diverged"] and not m1["diverged"] and not m0["singular"] and not m1["singular"]
    # QSF_0 converges: mean |error| over the last quarter (11.25-15 s) below 5 cm in p_L (measured ~2 cm)
    assert np.all(m0["steady"][:3] < 0.05), m0["steady"]
    # QSF_1 settles at the predicted offset (mean |error| over the last quarter within 3 %)
    np.testing.assert_allclose(m1["steady"][:3], np.abs(pred["e"]), rtol=0.03)
    # the final state of QSF_1 is the predicted equilibrium: at rest, cable vertical, 42 deg tilt
    xf = np.asarray(trs.x_final[1])
    np.testing.assert_allclose(xf[0:3], pred["e"], rtol=0.03)
    np.testing.assert_allclose(xf[5:7], pred["x_eq"][5:7], atol=0.03)
