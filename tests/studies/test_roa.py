"""Region-of-attraction maps: a saturated inverted pendulum has a bounded, known-shape basin."""

import numpy as np
import pytest

from jaxaero.studies import examples as ex
from jaxaero.studies import roa


def _simulate_np(x0, kp=3.0, kd=1.5, u_max=0.8, T=8.0, dt=0.02):
    x = np.array(x0, float)
    lambda x: np.array([x[1], np.sin(x[0]) - 0.1 * x[1] + np.clip(-kp * x[0] - kd * x[1], -u_max, u_max)])
    thetas = []
    for _ in range(int(round(T / dt))):
        thetas.append(x[0])
        u_held = np.clip(-kp * x[0] - kd * x[1], -u_max, u_max)
        g = lambda z: np.array([z[1], np.sin(z[0]) - 0.1 * z[1] + u_held])
        k1 = g(x)
        k2 = g(x + dt / 2 * k1)
        k3 = g(x + dt / 2 * k2)
        k4 = g(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(thetas)


def test_grid_shapes():
    pts, axes = roa.grid([-1, -2], [1, 2], [3, 5])
    assert pts.shape == (15, 2) and len(axes) == 2
    np.testing.assert_allclose(pts[1], [-1, -1])  # C order: last axis fastest
    with pytest.raises(ValueError, match="num"):
        roa.grid([0], [1], [0])


def test_pendulum_success_map():
    sc = ex.pendulum_scenario()
    pts, axes = roa.grid([-1.6, -1.5], [1.6, 1.5], [9, 7])
    r = roa.success_map(sc, {}, lambda p: p, pts, tol=0.05, axes=axes, chunk=63, progress=False)
    assert r.success.shape == (63,)
    grid = r.as_grid()
    # the origin is inside; with u_max = 0.8 < 1 the static torque balance sin(theta) = u_max bounds the
    # basin to |theta| < asin(0.8) = 0.93 rad (at rest): points beyond cannot be recovered
    assert grid[4, 3]
    at_rest = np.abs(pts[:, 1]) < 1e-12
    beyond = at_rest & (np.abs(pts[:, 0]) > np.arcsin(0.8))
    assert beyond.any() and not r.success[beyond].any()
    assert 0.05 < r.success_rate < 0.95
    # every point agrees with an independent numpy simulation
    for i in range(0, 63, 5):
        th = _simulate_np(pts[i])
        ok_np = np.mean(np.abs(th[-40:])) <= 0.05
        assert ok_np == bool(r.success[i]), (pts[i], th[-1])


def test_plot_and_domain_margin():
    import matplotlib

    matplotlib.use("Agg")
    sc = ex.pendulum_scenario(t_final=2.0)
    pts, axes = roa.grid([-1, -1], [1, 1], [4, 4])
    r = roa.success_map(sc, {}, lambda p: p, pts, axes=axes, chunk=16, progress=False)
    fig = roa.plot_success_map(r, domain=lambda P: 0.5 - np.abs(P[:, 0]))
    assert fig.axes
    # QSF domain margin (Section 3.1.4): positive at hover, negative at beta = 90 deg or theta = 90 deg
    x = np.zeros((3, 16))
    x[1, 4] = np.pi / 2
    x[2, 6] = np.pi / 2
    m = np.asarray(roa.sls_qsf_domain_margin(x))
    assert m[0] > 0.9 and m[1] < 0 and m[2] < 0
    # pendulum perpendicular to the thrust (3.51b): alpha = 90 deg with a level quadrotor
    x4 = np.zeros(16)
    x4[3] = np.pi / 2
    assert float(roa.sls_qsf_domain_margin(x4)) < 0


def test_success_map_resume_refuses_another_grid_of_the_same_size(tmp_path):
    """A rerun with the same out but other initial conditions (same count, same scenario) is refused
    instead of reading the first grid's chunks as the second's."""
    sc = ex.pendulum_scenario(t_final=1.0)
    pts, axes = roa.grid([-1, -1], [1, 1], [3, 3])
    r = roa.success_map(sc, {}, lambda p: p, pts, axes=axes, chunk=9, out=tmp_path, progress=False)
    r2 = roa.success_map(sc, {}, lambda p: p, pts, axes=axes, chunk=9, out=tmp_path, progress=False)
    assert r2.result.computed_chunks == 0
    np.testing.assert_array_equal(r.success, r2.success)
    pts_b, axes_b = roa.grid([-0.5, -0.5], [0.5, 0.5], [3, 3])
    with pytest.raises(ValueError, match="sampler"):  # the grid is part of the sampler's identity
        roa.success_map(sc, {}, lambda p: p, pts_b, axes=axes_b, chunk=9, out=tmp_path, progress=False)
