"""sim.simulate(backend="c"): the control period as generated C gives the XLA loop's trajectory."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import codegen, sim

pytestmark = pytest.mark.skipif(not codegen.compiler_available(), reason="no C compiler on this machine")


def pendulum(t, x, u):
    return jnp.array([x[1], -9.81 * jnp.sin(x[0]) - 0.1 * x[1] + u[0] + 0.2 * jnp.cos(3.0 * t)])


def pid():
    def init(x0):
        return jnp.zeros((), x0.dtype)

    def update(t, y, s):
        e = y[0] - 0.3 * jnp.sin(t)
        u = -jnp.array([20.0 * e + 5.0 * y[1] + 4.0 * s])
        return u, s + 0.01 * e, {"e": e, "sat": jnp.abs(u[0]) > 10.0}

    return sim.Controller(init=init, update=update)


@pytest.mark.parametrize("delay,noise", [(0, None), (2, 0.01)])
def test_c_period_equals_xla(delay, noise):
    x0 = jnp.array([1.0, 0.0])
    kw = dict(control_dt=0.01, delay_steps=delay, noise_std=noise, key=jax.random.PRNGKey(3))
    a = jax.jit(lambda x0: sim.simulate(pendulum, pid(), x0, 3.0, 2e-3, backend="c", **kw))(x0)
    b = jax.jit(lambda x0: sim.simulate(pendulum, pid(), x0, 3.0, 2e-3, **kw))(x0)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.u, b.u, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.aux["e"], b.aux["e"], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(a.aux["sat"], b.aux["sat"])
    np.testing.assert_array_equal(a.valid, b.valid)
    assert float(jnp.abs(b.x[-1, 0] - b.x[0, 0])) > 0.1  # the loop moved


def test_divergence_is_flagged_in_c_too():
    unstable = lambda t, x, u: jnp.array([x[1], 50.0 * x[0]])  # noqa: E731
    c = sim.stateless(lambda t, y: jnp.zeros(1))
    tr = sim.simulate(unstable, c, jnp.array([1.0, 0.0]), 5.0, 1e-2, backend="c", max_abs_state=1e3)
    ref = sim.simulate(unstable, c, jnp.array([1.0, 0.0]), 5.0, 1e-2, max_abs_state=1e3)
    assert bool(tr.diverged) and bool(ref.diverged)
    np.testing.assert_array_equal(tr.valid, ref.valid)
    assert np.all(np.isfinite(tr.x))


def test_traced_closures_become_inputs_vmap_and_grad():
    """A gain closed over under vmap / grad is an input of the C period: values and gradients equal XLA's."""

    def roll(gain, backend):
        c = sim.stateless(lambda t, y: -gain * y[:1] - 2.0 * y[1:2])
        return sim.simulate(pendulum, c, jnp.array([1.0, 0.0]), 1.0, 1e-2, backend=backend).x_final[0]

    gains = jnp.array([3.0, 8.0, 20.0])
    a = jax.jit(jax.vmap(lambda g: roll(g, "c")))(gains)
    b = jax.jit(jax.vmap(lambda g: roll(g, "xla")))(gains)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-13)
    assert float(jnp.ptp(a)) > 1e-3  # the gain matters
    ga = jax.grad(lambda g: roll(g, "c"))(5.0)
    gb = jax.grad(lambda g: roll(g, "xla"))(5.0)
    np.testing.assert_allclose(ga, gb, rtol=1e-10)


def test_bad_backend_is_refused():
    with pytest.raises(ValueError, match="backend"):
        sim.simulate(pendulum, pid(), jnp.zeros(2), 0.1, 1e-2, backend="gpu")
