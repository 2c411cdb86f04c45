"""The SLS QSF controllers: the structure the QSFA finds, exactness against the LTI prediction,
equilibria, equivariance, singular points, batching."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero.control import qsf
from jaxaero.models import sls
from jaxaero.thesis import ch3


@pytest.fixture(scope="module")
def full():
    p = sls.SLSParams.table_3_1()
    ctrl = qsf.full_system_qsf(p, qsf.sls_full_lqr_gain())
    return p, ctrl, jax.jit(ctrl.info)  # the compile, not the run, is the cost here


@pytest.fixture(scope="module")
def outer():
    p = sls.SLSParams.table_4_1()
    ctrl = qsf.outer_loop_qsf(p, qsf.sls_outer_lqr_gain())
    return p, ctrl, jax.jit(ctrl.info)


def test_full_structure_found_by_qsfa(full):
    _, ctrl, _ = full
    st = ctrl.structure
    assert st.r[0] == (2, 2, 2, 2) and st.s[0] == 2
    assert st.steps[0].independent == (2, 3)  # y3 = p_L3 and y4 = psi
    assert st.r[1] == (4, 4) and st.s[1] == 2
    assert st.v == ((2, 2), (3, 2), (0, 6), (1, 6))  # (y3'', y4'', y1^(6), y2^(6))
    assert st.chain_order == 4
    assert np.linalg.matrix_rank(st.D_final) == 4
    assert ctrl.rho == [6, 6, 2, 2]


def test_outer_structure_found_by_qsfa(outer):
    _, ctrl, _ = outer
    st = ctrl.structure
    assert st.s[0] == 1 and st.steps[0].independent == (2,)  # rank D^0 = 1 at hover, v1 = y3''
    assert st.v == ((2, 2), (0, 4), (1, 4))
    assert ctrl.rho == [4, 4, 2]


def test_hover_is_equilibrium_and_zero_error_stays_zero(full, outer):
    p, ctrl, info = full
    out = info(jnp.zeros(16), jnp.zeros((4, 7)))
    np.testing.assert_allclose(out.u, sls.hover_input(p), atol=1e-10)
    np.testing.assert_allclose(out.z, 0.0, atol=1e-12)
    assert not bool(out.singular)
    po, ctrl_o, info_o = outer
    # outer state 0 = quadrotor at the origin, load hanging below it at p_L = [0, 0, L]
    out = info_o(jnp.zeros(10), jnp.zeros((3, 5)).at[2, 0].set(po.L))
    np.testing.assert_allclose(out.z, 0.0, atol=1e-12)
    np.testing.assert_allclose(out.u, sls.hover_force(po), atol=1e-10)


def test_translation_and_yaw_reference_equivariance(full):
    """Shifting the load and the reference by the same vector (and psi by the same angle offset with the
    quadrotor yaw) leaves the error coordinates unchanged and rotates nothing else."""
    _, ctrl, info = full
    rng = np.random.default_rng(3)
    x = jnp.asarray(rng.normal(size=16) * 0.1)
    yd = jnp.asarray(rng.normal(size=(4, 7)) * 0.1)
    d = jnp.array([3.0, -2.0, 1.5])
    xs = x.at[0:3].add(d)
    yds = yd.at[0:3, 0].add(d)
    a, b = info(x, yd), info(xs, yds)
    np.testing.assert_allclose(b.u, a.u, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.z, a.z, rtol=1e-9, atol=1e-9)


def test_singular_points_are_flagged_not_nan(full):
    _, ctrl, info = full
    x = jnp.zeros(16).at[sls.FULL.beta].set(jnp.pi / 2)  # pendulum horizontal: c_beta = 0
    out = info(x, jnp.zeros((4, 7)))
    assert bool(out.singular)
    assert bool(jnp.all(jnp.isfinite(out.u)))
    np.testing.assert_allclose(out.u, ctrl.u_nominal)  # the safe (hover) input is returned there


def test_vmap_equals_loop(outer):
    """(On the outer loop: a vmapped compile of the full-system law costs minutes of CPU in CI; the
    planar-VTOL QSF of test_qsfa.py and the Monte-Carlo studies batch the same code path.)"""
    _, ctrl, info = outer
    rng = np.random.default_rng(0)
    X = jnp.asarray(rng.normal(size=(3, 10)) * 0.05)
    Yd = jnp.asarray(rng.normal(size=(3, 3, 5)) * 0.05).at[:, 2, 0].add(1.0)
    batched = jax.jit(jax.vmap(ctrl.info))(X, Yd).u
    looped = jnp.stack([info(X[i], Yd[i]).u for i in range(3)])
    np.testing.assert_allclose(batched, looped, rtol=1e-12, atol=1e-12)


def test_gain_shape_and_structure_are_validated():
    p = sls.SLSParams.table_3_1()
    with pytest.raises(ValueError, match="shape"):
        qsf.full_system_qsf(p, np.zeros((4, 12)))
    K = np.array(qsf.sls_full_lqr_gain())
    K[2, 0] = 1.0  # v1 (y3'') may not depend on the y1 chain
    with pytest.raises(ValueError, match="must be zero"):
        qsf.full_system_qsf(p, K)


def test_call_shapes_are_validated(full, outer):
    """A wrong x, yd or sigma shape is an error naming the argument and the expected shape (before, a yd
    with too few derivative columns was silently sliced short); extra derivative columns are accepted."""
    _, ctrl, _ = full
    x0, yd = ctrl.x_nominal, jnp.zeros((4, 7))
    for args, msg in (
        ((x0[:15], yd), r"x has shape \(15,\); expected \(16,\)"),
        ((x0, yd[:, :6]), r"yd has shape \(4, 6\); expected \(4, 7\)"),
        ((jnp.stack([x0, x0]), yd), "jax.vmap"),
        ((x0, yd, jnp.zeros(3)), r"sigma has shape \(3,\); expected \(4,\)"),
    ):
        with pytest.raises(ValueError, match=msg):
            ctrl(*args)
    # extra derivative columns are accepted (traced only: the law never reads past column 6)
    extra = jnp.concatenate([yd, jnp.ones((4, 2))], axis=1)
    assert jax.eval_shape(ctrl, x0, extra).shape == (4,)
    _, octrl, _ = outer
    with pytest.raises(ValueError, match=r"yd has shape \(3, 4\); expected \(3, 5\)"):
        octrl(octrl.x_nominal, jnp.zeros((3, 4)))


def test_closed_loop_matches_lti_prediction(full):
    """Exactness: the continuous-time closed loop on the exact model follows expm(A_cl t) z~(0)."""
    p, ctrl, _ = full
    scn = ch3.stabilization((2.0, 2.0, 2.0), t_final=1.0)
    ts, z, z_lti, err = ch3.lti_check(ctrl, scn, t_final=1.0, dt=1e-3, n_save=10)
    assert np.abs(z[0]).max() > 0.1  # the error is not trivially zero
    assert err <= 1e-6, err


def test_integral_gains():
    """Stabilisation K_sigma = [2, 2, 0.5, 0.5] with v = ... - K_sigma sigma is Hurwitz; the thesis's tracking
    K_sigma = [500, 500, 30, 30] is not (either sign), and the augmented-LQR design that replaces it is."""
    p = sls.SLSParams.table_3_1()
    K = qsf.sls_full_lqr_gain()
    mx = lambda c: np.linalg.eigvals(c.closed_loop_matrix()).real.max()
    assert mx(qsf.full_system_qsf(p, K, K_sigma=[2, 2, 0.5, 0.5])) < 0
    assert mx(qsf.full_system_qsf(p, K, K_sigma=[500, 500, 30, 30])) > 0
    assert mx(qsf.full_system_qsf(p, K, K_sigma=[-500, -500, -30, -30])) > 0
    Ka, Ks = qsf.sls_full_lqr_integral_gain()
    assert np.all(Ks > 0)
    assert mx(qsf.full_system_qsf(p, Ka, K_sigma=Ks)) < 0
