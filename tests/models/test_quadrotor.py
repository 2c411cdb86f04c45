"""Tests of the Chapter 6 quadrotor (6.23)/(6.24) against independent computations."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero.models import quadrotor as quad
from jaxaero.models.rotations import euler_rate_matrix, euler_to_R, skew

P = quad.QuadParams.section_6_3_1()


def _random_states(key, n):
    k1, k2 = jax.random.split(key)
    s = jax.random.uniform(k1, (n, 12), minval=-1.0, maxval=1.0)
    u = jnp.concatenate(
        [jax.random.uniform(k2, (n, 1), minval=0.0, maxval=10.0), 0.1 * jax.random.normal(k2, (n, 3))], axis=1
    )
    return s, u


def _reference_dynamics(s, u):
    """(6.23) written with matrices: R from rotations.euler_to_R, W from euler_rate_matrix."""
    _p, eta, v, w = s[:3], s[3:6], s[6:9], s[9:]
    R = euler_to_R(eta)
    J = jnp.diag(P.J)
    n3 = jnp.array([0.0, 0.0, 1.0])
    v_dot = P.g * n3 - u[0] / P.m * R @ n3
    w_dot = jnp.linalg.solve(J, -skew(w) @ J @ w + u[1:])
    return jnp.concatenate([v, euler_rate_matrix(eta) @ w, v_dot, w_dot]), v_dot, w_dot


def test_preset_values():
    assert float(P.m) == 0.5 and float(P.g) == 9.81
    np.testing.assert_allclose(P.J, [0.0135, 0.0135, 0.024])


@pytest.mark.parametrize("field,val", [("m", -1.0), ("g", 0.0), ("J", (0.01, -0.01, 0.02)), ("J", (0.01, 0.02))])
def test_invalid_params_raise(field, val):
    with pytest.raises(ValueError, match=field):
        quad.QuadParams(**{field: val})


def test_dynamics_matches_matrix_form():
    s, u = _random_states(jax.random.PRNGKey(0), 200)
    got = jax.vmap(lambda a, b: quad.dynamics(a, b, P))(s, u)
    ref = jax.vmap(lambda a, b: _reference_dynamics(a, b)[0])(s, u)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


def test_step_is_624():
    """(6.24) written out term by term from the matrix-form derivatives."""
    s, u = _random_states(jax.random.PRNGKey(1), 100)
    dt = 1e-3

    def ref_step(s, u):
        _, v_dot, w_dot = _reference_dynamics(s, u)
        W = euler_rate_matrix(s[3:6])
        return jnp.concatenate(
            [
                s[:3] + s[6:9] * dt + 0.5 * v_dot * dt**2,
                s[3:6] + W @ s[9:] * dt + 0.5 * W @ w_dot * dt**2,
                s[6:9] + v_dot * dt,
                s[9:] + w_dot * dt,
            ]
        )

    got = jax.vmap(lambda a, b: quad.step(a, b, P, dt))(s, u)
    np.testing.assert_allclose(got, jax.vmap(ref_step)(s, u), rtol=1e-12, atol=1e-13)


def test_state_major_equals_vmap_and_jit_equals_eager():
    s, u = _random_states(jax.random.PRNGKey(2), 16)
    a = jax.vmap(lambda x, y: quad.step(x, y, P))(s, u)
    b = quad.step(s.T, u.T, P).T
    c = jax.jit(lambda x, y: quad.step(x, y, P))(s[3], u[3])
    np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(c, a[3], rtol=1e-14, atol=1e-15)


def test_hover_is_equilibrium_and_free_fall():
    s = jnp.zeros(12).at[:3].set([1.0, -2.0, 0.5]).at[5].set(0.7)
    np.testing.assert_allclose(quad.dynamics(s, quad.hover_input(P), P), 0.0, atol=1e-14)
    xs = quad.rollout(jnp.zeros(12), jnp.zeros(4), P, 1000)
    # constant acceleration g along n3 is integrated exactly by (6.24c)
    np.testing.assert_allclose(xs[-1, 2], 0.5 * 9.81 * 1.0**2, rtol=1e-12)
    np.testing.assert_allclose(xs[-1, 8], 9.81, rtol=1e-12)


def test_first_order_convergence_to_the_ode():
    """(6.24) is a consistent first-order scheme: halving dt halves the error vs an accurate RK4 solution."""
    from jaxaero.sim import integrate

    s0 = jnp.array([0, 0, 0, 0.3, -0.2, 0.5, 1.0, 0.0, -0.5, 1.0, -2.0, 3.0])
    u = jnp.array([6.0, 0.01, -0.02, 0.005])
    _, ref = integrate(lambda t, x, uu: quad.dynamics(x, uu, P), s0, lambda t: u, 0.5, 1e-4)
    errs = []
    for dt in (4e-3, 2e-3, 1e-3):
        xs = quad.rollout(s0, u, P, int(round(0.5 / dt)), dt)
        errs.append(float(jnp.max(jnp.abs(xs[-1] - ref[-1]))))
    assert errs[0] / errs[1] == pytest.approx(2.0, rel=0.1)
    assert errs[1] / errs[2] == pytest.approx(2.0, rel=0.1)


def test_float32_throughput_path_is_exact_to_rounding():
    """The fused state-major float32 path agrees with a float64 reference over 1 s (1000 steps)."""
    s, u = _random_states(jax.random.PRNGKey(3), 64)
    s = s * 0.3
    u = u.at[:, 0].set(4.9).at[:, 1:].multiply(0.01)
    S32 = quad.rollout_state_major(s.T.astype(jnp.float32), u.T.astype(jnp.float32), P, 1000, fuse=10)
    S64 = quad.rollout_state_major(s.T, u.T, P, 1000, fuse=1)
    ref = jax.vmap(lambda a, b: quad.rollout(a, b, P, 1000)[-1])(s, u).T
    np.testing.assert_allclose(S64, ref, rtol=1e-12, atol=1e-12)
    err = np.max(np.abs(np.asarray(S32, np.float64) - np.asarray(ref)) / (1 + np.abs(np.asarray(ref))))
    assert err < 1e-4, err


def test_gradients():
    from jax.test_util import check_grads

    s, u = _random_states(jax.random.PRNGKey(4), 1)
    check_grads(lambda a, b: quad.step(a, b, P), (s[0], u[0]), order=1, modes=["fwd", "rev"])


def test_singular_flag():
    s = jnp.zeros(12).at[4].set(jnp.pi / 2)
    assert bool(quad.is_singular(s)) and not bool(quad.is_singular(jnp.zeros(12)))


def test_sincos_poly_float32_accuracy():
    x64 = np.linspace(-200.0, 200.0, 400001)
    s, c = quad.sincos_poly(jnp.asarray(x64, jnp.float32))
    xs = np.asarray(jnp.asarray(x64, jnp.float32), np.float64)
    assert np.max(np.abs(np.asarray(s, np.float64) - np.sin(xs))) < 5e-7
    assert np.max(np.abs(np.asarray(c, np.float64) - np.cos(xs))) < 5e-7


def test_step_and_rollout_argument_checks():
    """dt <= 0 and fuse < 1 are clear ValueErrors naming the argument (fuse = 0 was a bare
    ZeroDivisionError); concrete checks run at trace time, so jitted calls with a traced dt still work."""
    s, u = jnp.zeros(12), quad.hover_input(P)
    for dt in (0.0, -1e-3, float("nan")):
        with pytest.raises(ValueError, match="quadrotor.step.dt"):
            quad.step(s, u, P, dt)
        with pytest.raises(ValueError, match="quadrotor.step.dt"):
            jax.jit(lambda x: quad.step(x, u, P, dt))(s)
    with pytest.raises(ValueError, match="rollout_state_major: fuse = 0 is invalid"):
        quad.rollout_state_major(s[:, None], u[:, None], P, 10, fuse=0)
    with pytest.raises(ValueError, match="rollout_state_major: fuse = -2"):
        quad.rollout_state_major(s[:, None], u[:, None], P, 10, fuse=-2)
    with pytest.raises(ValueError, match="rollout_state_major: n_steps = 2.5"):
        quad.rollout_state_major(s[:, None], u[:, None], P, 2.5, fuse=1)
    with pytest.raises(ValueError, match="dt"):
        quad.rollout_state_major(s[:, None], u[:, None], P, 10, 0.0, fuse=1)
    # valid arguments unchanged; a traced dt is not checked (no runtime cost) and steps as before
    np.testing.assert_allclose(jax.jit(lambda h: quad.step(s, u, P, h))(1e-3), quad.step(s, u, P, 1e-3))
    np.testing.assert_allclose(quad.rollout_state_major(s[:, None], u[:, None], P, 4, fuse=2)[:, 0], s, atol=1e-12)
