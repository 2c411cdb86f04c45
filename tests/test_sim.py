"""The rollout engine and the references: ZOH, delay, noise, divergence flags, vmap/jit/grad; Taylor-mode
reference derivatives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from jaxaero import sim, trajectories as tr

A = jnp.array([[0.0, 1.0], [0.0, 0.0]])
B = jnp.array([0.0, 1.0])
f_lin = lambda t, x, u: A @ x + B * u[0]
K = jnp.array([2.0, 3.0])
ctrl = lambda t, y: -jnp.array([K @ y])


def test_zero_order_hold_matches_exact_discretisation():
    """Linear plant, linear feedback at control_dt with ZOH: the sampled state equals the exact
    discrete-time closed loop x+ = (Ad - Bd K) x (RK4 at a fine step is exact to ~1e-12 here)."""
    dt, cdt, T = 1e-3, 0.05, 2.0
    traj = sim.simulate(f_lin, ctrl, jnp.array([1.0, 0.0]), T, dt, control_dt=cdt)
    M = scipy.linalg.expm(np.block([[np.asarray(A), np.asarray(B)[:, None]], [np.zeros((1, 3))]]) * cdt)
    Ad, Bd = M[:2, :2], M[:2, 2]
    x = np.array([1.0, 0.0])
    ref = []
    for _ in range(traj.t.shape[0]):
        ref.append(x)
        x = Ad @ x - Bd * (np.asarray(K) @ x)
    np.testing.assert_allclose(np.asarray(traj.x), np.stack(ref), atol=1e-10)
    np.testing.assert_allclose(traj.t, np.arange(traj.t.shape[0]) * cdt, atol=1e-12)


def test_delay_shifts_the_input_sequence():
    x0 = jnp.array([1.0, 0.0])
    a = sim.simulate(f_lin, ctrl, x0, 1.0, 1e-3, control_dt=0.01)
    b = sim.simulate(f_lin, ctrl, x0, 1.0, 1e-3, control_dt=0.01, delay_steps=2)
    np.testing.assert_allclose(b.u[:2], 0.0)
    assert not np.allclose(a.x[-1], b.x[-1])  # the delay changes the closed loop
    # a pure open-loop (state-independent) controller is shifted exactly
    ol = lambda t, y: jnp.array([jnp.sin(t)])
    c = sim.simulate(f_lin, ol, x0, 1.0, 1e-3, control_dt=0.01)
    d = sim.simulate(f_lin, ol, x0, 1.0, 1e-3, control_dt=0.01, delay_steps=3)
    np.testing.assert_allclose(d.u[3:], c.u[:-3], atol=1e-15)


def test_divergence_is_flagged_and_state_frozen_not_nan():
    f = lambda t, x, u: x**2  # finite-time blow-up
    traj = sim.simulate(f, lambda t, y: jnp.zeros(1), jnp.array([1.0]), 2.0, 1e-2)
    assert bool(traj.diverged)
    assert bool(jnp.all(jnp.isfinite(traj.x)))
    assert not bool(traj.valid[-1]) and bool(traj.valid[0])


@pytest.mark.parametrize("backend", ["xla", "c"])
def test_blow_up_in_last_control_period_is_flagged(backend):
    """A state that turns NaN (or leaves max_abs_state) inside the last control period has no sample
    after it: valid stays all True (every recorded x is genuine), valid_final and diverged say so, and
    x_final is the frozen last good state, exactly as the same blow-up in a rollout one period longer."""
    from jaxaero import codegen

    if backend == "c" and not codegen.compiler_available():
        pytest.skip("no C compiler on this machine")
    zero = sim.stateless(lambda t, y: jnp.zeros(1))
    dt, cdt = 0.01, 0.05  # 5 plant steps per period
    nan_from = lambda k0: sim.DiscretePlant(step=lambda t, x, u, dt: jnp.where(t >= (k0 - 0.5) * dt, jnp.nan, x + 1.0))
    run = lambda n, k0: sim.simulate(nan_from(k0), zero, jnp.array([0.0]), n * cdt, dt, control_dt=cdt, backend=backend)
    last, longer, ok = run(3, 12), run(4, 12), run(3, 15)  # NaN at plant step 12 (in period 2 of 0..2)
    assert bool(last.diverged) and not bool(last.valid_final) and bool(jnp.all(last.valid))
    assert bool(longer.diverged) and not bool(longer.valid[-1])  # the first bad sample: t = 3 cdt
    np.testing.assert_array_equal(last.x, longer.x[:3])
    np.testing.assert_array_equal(last.x_final, longer.x_final)  # frozen at x(2 cdt), not NaN
    np.testing.assert_array_equal(last.x_final, last.x[-1])
    assert not bool(ok.diverged) and bool(ok.valid_final) and float(ok.x_final[0]) == 15.0
    # bound exceeded in the only (first = last) period; and a blow-up in the first of several
    f = lambda t, x, u: 900.0 * x  # Euler: x -> 10 x per step
    one = sim.simulate(f, zero, jnp.array([1.0]), dt, dt, integrator="euler", max_abs_state=5.0, backend=backend)
    assert bool(one.diverged) and bool(one.valid[0]) and float(one.x_final[0]) == 1.0
    first = sim.simulate(f, zero, jnp.array([1.0]), 3 * dt, dt, integrator="euler", max_abs_state=5.0, backend=backend)
    assert bool(first.diverged) and np.array_equal(first.valid, [True, False, False]) and float(first.x_final[0]) == 1.0


def test_noise_is_reproducible_and_seed_dependent():
    x0 = jnp.array([1.0, 0.0])
    run = lambda k: sim.simulate(f_lin, ctrl, x0, 0.5, 1e-3, control_dt=0.01, noise_std=0.1, key=k).x
    a, b, c = run(jax.random.PRNGKey(1)), run(jax.random.PRNGKey(1)), run(jax.random.PRNGKey(2))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    with pytest.raises(ValueError, match="key"):
        sim.simulate(f_lin, ctrl, x0, 0.5, 1e-3, noise_std=0.1)


def test_bad_rates_raise():
    with pytest.raises(ValueError, match="control_dt"):
        sim.simulate(f_lin, ctrl, jnp.zeros(2), 1.0, 1e-3, control_dt=1.5e-3)
    with pytest.raises(ValueError, match="t_final"):
        sim.simulate(f_lin, ctrl, jnp.zeros(2), 1e-4, 1e-3)
    with pytest.raises(ValueError, match="integrator"):
        sim.simulate(f_lin, ctrl, jnp.zeros(2), 1.0, 1e-3, integrator="rk45")


def test_stateful_controller_and_discrete_plant():
    # integral controller on a discrete integrator plant: x+ = x + dt u
    plant = sim.DiscretePlant(step=lambda t, x, u, dt: x + dt * u)

    def update(t, y, s):
        e = 1.0 - y[0]
        return jnp.array([2.0 * e + s]), s + 0.01 * e, dict(err=e)

    c = sim.Controller(init=lambda x0: jnp.array(0.0), update=update)
    traj = sim.simulate(plant, c, jnp.array([0.0]), 20.0, 0.01)
    assert abs(float(traj.x_final[0]) - 1.0) < 1e-3
    assert traj.aux["err"].shape == traj.t.shape


def test_vmap_jit_grad():
    run = lambda x0, k: sim.simulate(f_lin, lambda t, y: -jnp.array([k @ y]), x0, 1.0, 1e-2).x_final
    X0 = jnp.array([[1.0, 0.0], [0.5, -0.3], [-1.0, 2.0]])
    batched = jax.vmap(run, in_axes=(0, None))(X0, K)
    looped = jnp.stack([run(x, K) for x in X0])
    np.testing.assert_allclose(batched, looped, atol=1e-13)
    np.testing.assert_allclose(jax.jit(run)(X0[1], K), run(X0[1], K), atol=1e-13)
    cost = lambda k: jnp.sum(run(X0[1], k) ** 2)
    g = jax.grad(cost)(K)
    eps = 1e-6
    fd = jnp.array([(cost(K + eps * e) - cost(K - eps * e)) / (2 * eps) for e in jnp.eye(2)])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-9)


def test_rk4_scan_equals_rk4():
    f = lambda t, x, u: jnp.array([x[1], -jnp.sin(x[0]) + 0.3 * t])
    x = jnp.array([0.4, -0.2])
    np.testing.assert_allclose(
        sim.rk4_step_scan(f, 0.3, x, None, 0.01), sim.rk4_step(f, 0.3, x, None, 0.01), atol=1e-15
    )


def test_solve_ode_matches_closed_form():
    pytest.importorskip("diffrax")
    f = lambda t, x, u: jnp.array([x[1], -x[0]])
    ts, xs = sim.solve_ode(f, jnp.array([1.0, 0.0]), 3.0, ts=jnp.linspace(0, 3, 7))
    np.testing.assert_allclose(xs[:, 0], np.cos(np.linspace(0, 3, 7)), atol=1e-8)


def test_reference_derivatives_taylor_equals_jvp_and_closed_form():
    t = 1.3
    d_jet = tr.derivatives(tr.figure8_sls, t, 6)
    d_jvp = tr.derivatives_jvp(tr.figure8_sls, t, 6)
    np.testing.assert_allclose(d_jet, d_jvp, rtol=1e-12, atol=1e-12)
    w = np.pi / 8
    exact = [3 * w**k * np.sin(w * t + k * np.pi / 2) for k in range(7)]
    np.testing.assert_allclose(d_jet[0], exact, rtol=1e-12)
    np.testing.assert_allclose(d_jet[3], [0.02 * t, 0.02, 0, 0, 0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(tr.derivatives(tr.setpoint([1.0, 2.0]), 0.5, 3), [[1, 0, 0, 0], [2, 0, 0, 0]])


def test_smooth_step_is_monotone_and_flat_at_ends():
    ts = jnp.linspace(-1, 2, 301)
    s = jax.vmap(lambda t: tr.smooth_step(t, 0.0, 1.0))(ts)
    assert float(s[0]) == 0.0 and float(s[-1]) == 1.0
    assert bool(jnp.all(jnp.diff(s) >= -1e-15))
    d = tr.derivatives(lambda t: jnp.atleast_1d(tr.smooth_step(t, 0.0, 1.0)), 1e-3, 3)
    assert bool(jnp.all(jnp.abs(d[0, 1:]) < 1e-6))


# ----------------------------------------------------------------------------------------------
# batches: one divergence flag per rollout; bad initial states; argument checks

f_blow = lambda t, x, u: x**2 + 0.0 * u[0]  # finite-time blow-up from x0 > 0, decay from x0 < 0
zero_u = lambda t, y: jnp.zeros(1)


def test_vmapped_diverged_is_per_rollout_and_equals_the_loop():
    xs = jnp.array([[-1.0], [2.0], [-0.5], [0.8]])
    run = lambda x0: sim.simulate(f_blow, zero_u, x0, 2.0, 1e-2)
    batch = jax.vmap(run)(xs)
    assert batch.diverged.shape == (4,)
    loop = np.array([bool(run(x0).diverged) for x0 in xs])
    np.testing.assert_array_equal(np.asarray(batch.diverged), loop)
    assert loop.tolist() == [False, True, False, True]
    # the documented batch summaries
    assert bool(jnp.any(batch.diverged)) and float(jnp.mean(batch.diverged)) == 0.5
    # jit == eager
    np.testing.assert_array_equal(np.asarray(jax.jit(jax.vmap(run))(xs).diverged), loop)
    # nested batches: the flag keeps every batch axis and drops time only
    nested = jax.vmap(jax.vmap(run))(xs.reshape(2, 2, 1))
    np.testing.assert_array_equal(np.asarray(nested.diverged), loop.reshape(2, 2))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 2e6])
def test_non_finite_or_out_of_bounds_initial_state_is_frozen_and_flagged(bad):
    x0 = jnp.array([1.0, bad])
    traj = sim.simulate(f_lin, ctrl, x0, 0.5, 1e-2, control_dt=0.05)
    assert bool(traj.diverged) and not bool(traj.valid[0]) and not bool(jnp.any(traj.valid))
    # never advanced: every sample and the final state are the initial state as given
    np.testing.assert_array_equal(np.asarray(traj.x), np.tile(np.asarray(x0), (traj.t.shape[0], 1)))
    np.testing.assert_array_equal(np.asarray(traj.x_final), np.asarray(x0))
    # in a batch it flags only its own rollout
    batch = jax.vmap(lambda x: sim.simulate(f_lin, ctrl, x, 0.5, 1e-2, control_dt=0.05))(
        jnp.stack([x0, jnp.array([1.0, 0.0])])
    )
    assert np.asarray(batch.diverged).tolist() == [True, False]
    assert bool(jnp.all(batch.valid[1])) and bool(jnp.all(jnp.isfinite(batch.x[1])))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(dt=0.0), r"dt = 0.0 is invalid: dt must be a finite number > 0"),
        (dict(dt=-1e-3), r"dt = -0.001 is invalid"),
        (dict(dt=float("nan")), r"dt = nan is invalid"),
        (dict(t_final=float("nan")), r"t_final = nan is invalid"),
        (dict(t_final=float("inf")), r"t_final = inf is invalid"),
        (dict(t_final=-1.0), r"t_final = -1.0 is invalid"),
        (dict(control_dt=0.0), r"control_dt = 0.0 is invalid"),
        (dict(control_dt=0.015), r"control_dt = 0.015 is invalid: must be a positive integer multiple of dt"),
        (dict(x0=jnp.zeros(3)), r"x0 has shape \(3,\)"),
        (dict(x0=jnp.zeros((2, 2))), r"x0 has shape \(2, 2\); expected \(n,\)"),
        (dict(x0=jnp.array([1, 0])), r"x0 has dtype int"),
        (dict(max_abs_state=float("nan")), r"max_abs_state = nan is invalid: max_abs_state must be > 0"),
        (dict(max_abs_state=0.0), r"max_abs_state = 0.0 is invalid"),
        (dict(noise_std=-0.1, key=jax.random.PRNGKey(0)), r"noise_std = -0.1 is invalid: noise_std must be >= 0"),
        (dict(noise_std=jnp.array([0.1, jnp.nan]), key=jax.random.PRNGKey(0)), r"noise_std = .* is invalid"),
        (dict(integrator="rk5"), r"integrator = 'rk5' is invalid: must be one of \['euler', 'rk4', 'rk4_scan'\]"),
        (dict(delay_steps=-1), r"delay_steps = -1 is invalid"),
    ],
)
def test_invalid_arguments_name_the_argument_and_the_range(kwargs, match):
    args = dict(x0=jnp.array([1.0, 0.0]), t_final=1.0, dt=1e-2)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        sim.simulate(f_lin, ctrl, args.pop("x0"), args.pop("t_final"), args.pop("dt"), **args)


def test_integrate_checks_its_integrator_and_steps():
    with pytest.raises(ValueError, match="integrator = 'rk5'"):
        sim.integrate(f_lin, jnp.zeros(2), lambda t: jnp.zeros(1), 1.0, 0.1, integrator="rk5")
    with pytest.raises(ValueError, match="dt = 0"):
        sim.integrate(f_lin, jnp.zeros(2), lambda t: jnp.zeros(1), 1.0, 0)


def test_traced_bounds_and_noise_levels_skip_the_check_and_still_work():
    """Under vmap the bound and the noise level are traced (unknown at trace time): no check, and each
    rollout uses its own value (a bound below |x0| flags that rollout at once)."""
    x0 = jnp.array([1.0, 0.0])
    run = lambda b, s: sim.simulate(f_lin, ctrl, x0, 0.5, 1e-2, max_abs_state=b, noise_std=s, key=jax.random.PRNGKey(1))
    tr_ = jax.vmap(run)(jnp.array([10.0, 0.5]), jnp.array([0.0, 0.0]))
    assert np.asarray(tr_.diverged).tolist() == [False, True]
    ref = sim.simulate(f_lin, ctrl, x0, 0.5, 1e-2)
    np.testing.assert_allclose(tr_.x[0], ref.x, atol=1e-14)
