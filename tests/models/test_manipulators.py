"""Chapter 5 manipulators: constraint forces, the arm's dynamics against its Lagrangian, energy, batching."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero.models import manipulators as man


def test_cartesian_contact_keeps_line_acceleration_zero():
    key = jax.random.PRNGKey(0)
    for A in (-2.0, 0.3, 1.0, 5.0):
        p = man.CartesianLineParams(A=A, b=0.7)
        for u in jax.random.normal(key, (20, 2)) * 3:
            a = man.cartesian_accel(u, p)
            lam, f = man.cartesian_contact(u, p)
            assert abs(float(a[0] + A * a[1])) < 1e-12
            # the constraint force is normal to the line (does no work along it)
            assert abs(float(f @ jnp.array([-A, 1.0]))) < 1e-12
            assert float(f[0]) == pytest.approx(float(lam))


def test_cartesian_step_stays_on_line_and_q_roundtrip():
    p = man.CartesianLineParams.section_5_2()
    x = man.cartesian_state(0.0, 0.3, p)
    u = jnp.array([0.4, -1.2])
    for k in range(1000):
        x = man.cartesian_step(0.0, x, u * math.sin(k * 0.01), 1e-3, p)
    r0, r1 = man.cartesian_constraint(x, p)
    assert abs(float(r0)) < 1e-12 and abs(float(r1)) < 1e-12
    q = man.cartesian_to_q(x[:2], p)
    assert abs(float(q[0])) < 1e-12
    np.testing.assert_allclose(man.q_to_cartesian(q, p), x[:2], atol=1e-14)


def test_invalid_params_raise():
    with pytest.raises(ValueError, match="CartesianLineParams.A"):
        man.CartesianLineParams(A=float("nan"))
    with pytest.raises(ValueError, match="ArmParams.m1"):
        man.ArmParams(m1=-1.0)
    with pytest.raises(ValueError, match="ArmParams.L2"):
        man.ArmParams(L2=0.0)
    with pytest.raises(ValueError, match="ArmParams.g"):
        man.ArmParams(g=-9.81)


def _lagrangian_terms(th, thd, p):
    """M, C thd + G from T - U by autodiff (independent of (5.76)-(5.78))."""

    def T(q, qd):
        J = jax.jacfwd(lambda qq: jnp.stack([p.L1 * jnp.cos(qq[0]), p.L1 * jnp.sin(qq[0])]))(q)
        v1 = J @ qd
        v2 = jax.jacfwd(lambda qq: man.arm_fk(qq, p))(q) @ qd
        return 0.5 * p.m1 * v1 @ v1 + 0.5 * p.m2 * v2 @ v2

    def U(q):
        return p.m1 * p.g * p.L1 * jnp.sin(q[0]) + p.m2 * p.g * man.arm_fk(q, p)[1]

    M = jax.hessian(T, argnums=1)(th, thd)
    dMdq_qd = jax.jacfwd(lambda q: jax.grad(T, argnums=1)(q, thd))(th) @ thd
    h = dMdq_qd - jax.grad(T, argnums=0)(th, thd) + jax.grad(U)(th)
    return M, h, jax.grad(U)(th)


def test_arm_dynamics_match_lagrangian():
    p = man.ArmParams(m1=0.7, m2=1.3, L1=0.9, L2=0.6, g=9.81)
    rng = np.random.default_rng(1)
    th, thd = jnp.asarray(rng.uniform(-3, 3, (20, 2))), jnp.asarray(rng.uniform(-2, 2, (20, 2)))

    @jax.jit
    @jax.vmap
    def both(q, qd):
        M, h, G = _lagrangian_terms(q, qd, p)
        mine = (
            man.arm_mass_matrix(q, p),
            man.arm_gravity(q, p),
            man.arm_coriolis(q, qd, p) @ qd + man.arm_gravity(q, p),
            man.arm_jacobian(q, p),
        )
        return (M, G, h, jax.jacfwd(lambda qq: man.arm_fk(qq, p))(q)), mine

    ref, mine = both(th, thd)
    for r, m_ in zip(ref, mine):
        np.testing.assert_allclose(m_, r, atol=1e-11)


def test_printed_gravity_5_78_drops_first_link_mass():
    p = man.ArmParams(m1=2.0, m2=1.0)
    th = jnp.array([0.3, 0.4])
    printed = p.m2 * p.g * (p.L1 * jnp.cos(th[0]) + p.L2 * jnp.cos(th[0] + th[1]))
    assert float(man.arm_gravity(th, p)[0] - printed) == pytest.approx(float(p.m1 * p.g * p.L1 * jnp.cos(th[0])))


def test_arm_task_space_inverts_to_joint_dynamics():
    p = man.ArmParams.section_5_2_3()
    th, thd = jnp.array([0.5, -1.0]), jnp.array([0.3, -0.2])
    tau = jnp.array([3.0, -1.0])
    acc, ft = man.arm_accel(th, thd, tau, p)
    Lam, eta, J, _ = man.arm_task_space(th, thd, p)
    xdd = J @ acc + man.arm_jacobian_dot(th, thd, p) @ thd
    # (5.69) with tau_e on the right-hand side of (5.68): Lambda X_ddot + eta = J^-T tau + f_tip
    np.testing.assert_allclose(Lam @ xdd + eta, jnp.linalg.solve(J.T, tau) + ft, atol=1e-10)
    # the constraint holds at the acceleration level
    assert abs(float(xdd[0] + p.a * xdd[1])) < 1e-10


def test_arm_constrained_energy_is_conserved_and_constraint_holds():
    p = man.ArmParams.section_5_2_3()
    x = man.arm_state((math.pi / 6, -math.pi / 3), p)
    e0 = man.arm_energy(x, p)
    step = jax.jit(lambda x: man.arm_step(0.0, x, jnp.zeros(2), 1e-3, p))

    def body(x, _):
        return step(x), None

    xf, _ = jax.lax.scan(body, x, None, length=600)
    assert float(jnp.abs(xf[2:4]).max()) > 0.1  # it did move (falls along the line)
    assert abs(float(man.arm_energy(xf, p) - e0)) < 1e-8
    r0, r1 = man.arm_constraint(xf, p)
    assert abs(float(r0)) < 1e-9 and abs(float(r1)) < 1e-9


def test_arm_ik_roundtrip_and_reach_error():
    p = man.ArmParams.section_5_2_3()
    th = jnp.array([math.pi / 6, -math.pi / 3])
    np.testing.assert_allclose(man.arm_ik(man.arm_fk(th, p), p), th, atol=1e-12)
    with pytest.raises(ValueError, match="within reach"):
        man.arm_ik(jnp.array([3.0, 0.0]), p)


def test_arm_step_vmap_equals_loop_and_jit_equals_eager():
    p = man.ArmParams.section_5_2_3()
    xs = jnp.stack([man.arm_state((0.5 + 0.1 * i, -1.0 + 0.05 * i), p, (0.1 * i, 0.0)) for i in range(4)])
    us = jnp.stack([jnp.array([1.0 * i, -0.5]) for i in range(4)])
    batched = jax.vmap(lambda x, u: man.arm_step(0.0, x, u, 1e-3, p))(xs, us)
    loop = jnp.stack([man.arm_step(0.0, x, u, 1e-3, p) for x, u in zip(xs, us)])
    np.testing.assert_allclose(batched, loop, rtol=1e-12, atol=1e-12)
    jitted = jax.jit(lambda x, u: man.arm_step(0.0, x, u, 1e-3, p))(xs[1], us[1])
    np.testing.assert_allclose(jitted, loop[1], rtol=1e-12, atol=1e-12)


def test_arm_dynamics_gradients_match_finite_differences():
    from jax.test_util import check_grads

    p = man.ArmParams.section_5_2_3()
    f = lambda th, thd, tau: man.arm_accel(th, thd, tau, p)[0]
    check_grads(
        f,
        (jnp.array([0.5, -1.0]), jnp.array([0.2, -0.3]), jnp.array([1.0, 2.0])),
        order=1,
        modes=("fwd", "rev"),
        atol=1e-6,
        rtol=1e-6,
    )
    g = lambda u: man.cartesian_step(
        0.0, jnp.array([-1.0, 0.0, 0.1, -0.1, 0.0, 0.0]), u, 1e-2, man.CartesianLineParams.section_5_2()
    )
    check_grads(g, (jnp.array([0.3, -0.7]),), order=2, atol=1e-6, rtol=1e-6)


def test_batched_arm_params_validate_elementwise():
    """A batch of parameters (for vmap) is checked element by element, and a bad entry names the field."""
    p = man.ArmParams(g=jnp.array([9.81, 0.0, 1.62]))
    assert p.g.shape == (3,)
    with pytest.raises(ValueError, match="ArmParams.g"):
        man.ArmParams(g=jnp.array([9.81, -1.0]))
