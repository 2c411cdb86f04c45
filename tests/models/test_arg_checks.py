"""Model functions refuse wrongly shaped arguments at trace time, naming the function, the argument and the
expected shape (before: a (5,) input to the SLS or the quadrotor was silently truncated, a (9,) outer
state silently accepted, other mistakes surfaced as broadcasting errors deep inside)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero.models import hexarotor as hexa
from jaxaero.models import quadrotor as quad
from jaxaero.models import sls


@pytest.mark.parametrize(
    "call, msg",
    [
        (
            lambda p: sls.full_dynamics(jnp.zeros(15), jnp.zeros(4), p),
            r"sls.full_dynamics: x has shape \(15,\); expected \(16,\)",
        ),
        (lambda p: sls.full_dynamics(jnp.zeros(16), jnp.zeros(5), p), r"u has shape \(5,\); expected \(4,\)"),
        (lambda p: sls.full_dynamics(jnp.zeros(16), jnp.zeros(4), p, f_e=jnp.zeros(2)), r"f_e has shape \(2,\)"),
        (lambda p: sls.full_dynamics(jnp.zeros((2, 16)), jnp.zeros(4), p), "jax.vmap"),
        (lambda p: sls.full_vector_fields(jnp.zeros(10), p), r"full_vector_fields: x has shape \(10,\)"),
        (
            lambda p: sls.outer_dynamics(jnp.zeros(9), jnp.zeros(3), p),
            r"outer_dynamics: x has shape \(9,\); expected \(10,\)",
        ),
        (lambda p: sls.outer_dynamics(jnp.zeros(10), jnp.zeros(4), p), r"F has shape \(4,\); expected \(3,\)"),
    ],
)
def test_sls_argument_shapes(call, msg):
    with pytest.raises(ValueError, match=msg):
        call(sls.SLSParams.table_3_1())


def test_quadrotor_and_hexarotor_argument_shapes():
    qp = quad.QuadParams.section_6_3_1()
    for s, u, msg in (
        (jnp.zeros(12), jnp.zeros(3), r"quadrotor.step: u has shape \(3,\)"),
        (jnp.zeros(12), jnp.zeros(5), r"u has shape \(5,\)"),
        (jnp.zeros((5, 12)), jnp.zeros((4, 5)), r"transpose to \(12, B\)"),
    ):
        with pytest.raises(ValueError, match=msg):
            quad.step(s, u, qp)
    with pytest.raises(ValueError, match=r"quadrotor.dynamics: s has shape \(11,\)"):
        quad.dynamics(jnp.zeros(11), jnp.zeros(4), qp)
    # the documented state-major batch (12, B) still works, and equals the vmapped per-sample step
    S = jax.random.normal(jax.random.PRNGKey(0), (12, 5)) * 0.1
    U = jnp.tile(quad.hover_input(qp)[:, None], (1, 5))
    np.testing.assert_allclose(
        np.asarray(quad.step(S, U, qp)), np.asarray(jax.vmap(lambda s, u: quad.step(s, u, qp), 1, 1)(S, U)), rtol=1e-6
    )
    hp = hexa.HexarotorParams.tarot680()
    with pytest.raises(ValueError, match=r"hexarotor.dynamics: wrench_body has shape \(4,\); expected \(6,\)"):
        hexa.dynamics(jnp.zeros(12), jnp.zeros(4), hp)
    with pytest.raises(ValueError, match=r"rotor_dynamics: Omega has shape \(4,\)"):
        hexa.rotor_dynamics(jnp.zeros(12), jnp.zeros(4), hp)
    # under jit the check runs at trace time, on the tracer's static shape
    with pytest.raises(ValueError, match=r"sls.full_dynamics: u has shape \(3,\)"):
        jax.jit(lambda x, u: sls.full_dynamics(x, u, sls.SLSParams.table_3_1()))(jnp.zeros(16), jnp.zeros(3))


def test_controller_argument_shapes():
    """The geometric SLS controller, the quadrotor SE(3) law and the hexarotor SE(3) controller check their
    state (and the hexarotor's references) the same way."""
    from jaxaero.control import geometric, se3

    with pytest.raises(ValueError, match=r"geometric.sls_gc_law: x has shape \(12,\); expected \(16,\)"):
        geometric.sls_gc_law(jnp.zeros(12), None, None, None)
    with pytest.raises(ValueError, match=r"geometric.se3_law: s has shape \(16,\); expected \(12,\)"):
        geometric.se3_law(jnp.zeros(16), None, None, None)
    hp = hexa.HexarotorParams.tarot680()
    ctrl = se3.fully_actuated_se3(hp, se3.SE3Gains.table_5_2())
    z3, I3 = jnp.zeros(3), jnp.eye(3)
    w = ctrl(jnp.zeros(12), z3, z3, z3, I3, z3, z3)
    assert w.shape == (6,) and np.allclose(np.asarray(w[:3]), [0.0, 0.0, hp.m * hp.g])
    with pytest.raises(ValueError, match=r"R_d has shape \(3,\); expected \(3, 3\)"):
        ctrl(jnp.zeros(12), z3, z3, z3, z3, z3, z3)
    with pytest.raises(ValueError, match=r"p_d has shape \(2,\)"):
        ctrl(jnp.zeros(12), jnp.zeros(2), z3, z3, I3, z3, z3)


@pytest.mark.parametrize("field", ["m_Q", "m_L", "m_C", "L", "g", "J", "D", "A", "B"])
@pytest.mark.parametrize("value", [None, "1.6", ("a", 1.0, 2.0)])
def test_sls_params_refuse_a_non_numeric_field_by_name(field, value):
    """A None or string leaf used to switch off every check of SLSParams; it is refused, naming the field."""
    import dataclasses

    with pytest.raises(ValueError, match=rf"SLSParams\.{field} = .* is invalid"):
        dataclasses.replace(sls.SLSParams.table_3_1(), **{field: value})


def test_sls_params_still_rebuild_from_jax_placeholders():
    """JAX rebuilds parameter sets from None or placeholder leaves (tree_map, vmap axis specs): that
    bookkeeping bypasses the checks, so batching over parameters keeps working."""
    p = sls.SLSParams.table_3_1()
    axes = jax.tree_util.tree_map(lambda _: None, p)
    assert all(v is None for v in (axes.m_Q, axes.J))
    batch = jax.tree_util.tree_map(lambda a: jnp.stack([jnp.asarray(a), jnp.asarray(a)]), p)
    batch = sls.SLSParams(**{**batch.__dict__, "m_Q": jnp.array([1.6, 2.0])})
    in_axes = jax.tree_util.tree_map(lambda _: 0, p)
    acc = jax.vmap(lambda q: sls.full_dynamics(jnp.zeros(16), jnp.array([20.0, 0, 0, 0]), q), in_axes=(in_axes,))(batch)
    single = [
        sls.full_dynamics(jnp.zeros(16), jnp.array([20.0, 0, 0, 0]), sls.SLSParams(**{**p.__dict__, "m_Q": m}))
        for m in (1.6, 2.0)
    ]
    np.testing.assert_allclose(np.asarray(acc), np.stack(single), rtol=1e-12)


@pytest.mark.parametrize("n_steps", [-1, 2.5, "3", True])
def test_quadrotor_rollout_refuses_a_bad_step_count(n_steps):
    qp = quad.QuadParams.section_6_3_1()
    with pytest.raises(ValueError, match=r"quadrotor.rollout: n_steps = .* must be an int >= 0"):
        quad.rollout(jnp.zeros(12), quad.hover_input(qp), qp, n_steps)


def test_quadrotor_rollout_zero_steps_is_the_initial_state():
    qp = quad.QuadParams.section_6_3_1()
    s0 = jnp.arange(12.0) * 0.01
    np.testing.assert_array_equal(np.asarray(quad.rollout(s0, quad.hover_input(qp), qp, 0)), np.asarray(s0)[None])


@pytest.mark.parametrize("builder, shape", [("full_system_qsf", (4, 16)), ("outer_loop_qsf", (3, 10))])
def test_qsf_builders_refuse_bad_gains(builder, shape):
    """A K with NaN used to be accepted (every call then returned the hover input flagged singular)."""
    from jaxaero.control import qsf

    build = getattr(qsf, builder)
    p = sls.SLSParams.table_3_1()
    K = np.ones(shape)
    Kn = K.copy()
    Kn[1, 2] = np.nan
    with pytest.raises(ValueError, match=rf"(?s){builder}\.K = .* is invalid: K must be a finite"):
        build(p, Kn)
    Ki = K.copy()
    Ki[0, 0] = np.inf
    with pytest.raises(ValueError, match=rf"{builder}\.K = "):
        build(p, Ki)
    with pytest.raises(ValueError, match=rf"{builder}: K has shape \({shape[0]}, {shape[1] - 1}\); expected"):
        build(p, K[:, :-1])
    with pytest.raises(ValueError, match=rf"{builder}\.K = None is invalid"):
        build(p, None)
    with pytest.raises(ValueError, match=rf"(?s){builder}\.K_sigma = .* is invalid"):
        build(p, K, np.full(shape[0], np.nan))
