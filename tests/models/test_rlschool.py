"""The voltage-driven quadrotor against a separate NumPy implementation, step by step, and its parameter checks."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero.models import rlschool as rs

jax.config.update("jax_enable_x64", True)


class _NumpyQuad:
    """A plain-NumPy, rotor-by-rotor implementation of the simulator's equations, written from the
    equations (loops, np.cross, np.linalg.inv), sharing no code with jaxaero.models.rlschool."""

    def __init__(self, cfg):
        self.h = cfg["precision"]
        self.m = cfg["quality"]
        i = cfg["inertia"]
        self.J = np.array([[i["xx"], i["xy"], i["xz"]], [i["xy"], i["yy"], i["yz"]], [i["xz"], i["yz"], i["zz"]]])
        self.Jinv = np.linalg.inv(self.J)
        d = cfg["drag"]
        self.Dm = np.diag([d["m_xx"], d["m_yy"], d["m_zz"]])
        self.Df = np.diag([d["f_xx"], d["f_yy"], d["f_zz"]])
        t = cfg["thrust"]
        self.c = [float(x) for x in t["CT"]]
        self.mm, self.jm, self.ra, self.phi = float(t["Mm"]), float(t["Jm"]), float(t["RA"]), float(t["phi"])
        self.r = np.array([[q["x"], q["y"], q["z"]] for q in cfg["propeller"]])
        self.umin, self.umax = cfg["electric"]["min_voltage"], cfg["electric"]["max_voltage"]
        self.g = 9.80
        self.p, self.v, self.w = np.zeros(3), np.zeros(3), np.zeros(3)
        self.R, self.wr, self.power, self.tau = np.eye(3), np.zeros(4), 0.0, np.zeros(3)

    def step(self, act):
        to_body = np.linalg.inv(self.R)
        force, torque, me, pw = np.zeros(3), np.zeros(3), np.zeros(4), np.zeros(4)
        for k in range(4):
            u = min(max(act[k], self.umin), self.umax)
            me[k] = self.phi / self.ra * (u - self.phi * self.wr[k])
            pw[k] = abs(me[k] / self.phi * u)
            wm = self.wr[k] + self.h * (me[k] - self.mm) / self.jm
            vb = to_body @ self.v
            vin = vb[2] + np.cross(self.w, self.r[k])[2] * np.linalg.norm(self.r[k])
            T = self.c[0] * wm**2 + self.c[1] * wm * vin + self.c[2] * vin**2 * (1.0 if vin > 0 else -1.0)
            self.wr[k] = wm
            force[2] += T
            torque += np.cross(self.r[k], np.array([0.0, 0.0, T]))
        torque[2] += -me[0] + me[1] - me[2] + me[3]
        self.tau = torque.copy()
        fd = -np.linalg.norm(self.v) * (self.Df @ (to_body @ self.v))
        td = -np.linalg.norm(self.w) * (self.Dm @ self.w)
        fg = to_body @ np.array([0.0, 0.0, -self.g]) * self.m
        F, M = force + fg + fd, torque + td
        a = self.R @ (F / self.m)
        self.p = self.p + self.v * self.h + 0.5 * self.h**2 * a
        self.v = self.v + self.h * a
        self.power = pw.sum()
        wh = self.w + 0.5 * self.h * (self.Jinv @ M)
        S = np.array([[0.0, -wh[2], wh[1]], [wh[2], 0.0, -wh[0]], [-wh[1], wh[0], 0.0]])
        self.R = self.R + self.h * (self.R @ S)
        self.w = self.w + self.h * (self.Jinv @ M)


def _voltages(n, seed=0):
    """A voltage sequence that excites every mode: a hover level plus per-motor steps every 10 ms,
    with excursions past both ends of the range (exercising the clip)."""
    rng = np.random.default_rng(seed)
    base = 5.2 + rng.normal(0.0, 0.6, size=(n // 10 + 1, 4))
    base[3] = [16.0, -1.0, 5.0, 5.0]
    return np.repeat(base, 10, axis=0)[:n]


def test_port_matches_the_numpy_reference_over_1000_steps():
    ref = _NumpyQuad(rs.CONFIG)
    params = rs.RLSchoolParams.from_config(rs.CONFIG)
    U = _voltages(1000)
    step = jax.jit(lambda x, u: rs.substep(x, u, params))
    x = rs.at_rest(jnp.float64)
    moved = 0.0
    for k in range(1000):
        ref.step(U[k])
        x = step(x, jnp.asarray(U[k]))
        for name, a, b in (
            ("p", x.p, ref.p),
            ("v", x.v, ref.v),
            ("R", x.R, ref.R),
            ("omega", x.omega, ref.w),
            ("w_r", x.w_r, ref.wr),
            ("power", x.power, ref.power),
            ("tau_prop", x.tau_prop, ref.tau),
        ):
            np.testing.assert_allclose(np.asarray(a), b, rtol=1e-9, atol=1e-11, err_msg=f"{name} at step {k}")
    moved = np.linalg.norm(ref.w) + np.linalg.norm(ref.v)
    # the sequence must have excited the vehicle (a test at rest would prove nothing)
    assert moved > 1.0 and abs(np.arccos(np.clip(ref.R[2, 2], -1, 1))) > 0.05


def test_advance_is_the_substeps_in_sequence_and_jit_equals_eager():
    params = rs.RLSchoolParams()
    u = jnp.asarray([5.0, 5.1, 4.9, 5.05])
    x = rs.at_rest(jnp.float64)
    y = x
    for _ in range(9):
        y = rs.substep(y, u, params)
    z = jax.jit(lambda s: rs.advance(s, u, params, 9, unroll=True))(x)
    for a, b in zip(jax.tree_util.tree_leaves(y), jax.tree_util.tree_leaves(z)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)


def test_hover_voltage_holds_the_vehicle():
    params = rs.RLSchoolParams()
    u = rs.hover_voltage(params)
    assert 4.9 < float(u) < 5.1
    # spin the rotors up, then the vehicle should neither climb nor fall much in 1 s at the steady state
    x = rs.at_rest(jnp.float64)
    x = x.__class__(**{**x.__dict__, "w_r": jnp.full(4, jnp.sqrt(params.m * params.g / (4 * params.ct[0])))})
    y = jax.jit(lambda s: rs.advance(s, jnp.full(4, u), params, 1000))(x)
    assert abs(float(y.p[2])) < 1e-6 and float(jnp.abs(y.w_r - x.w_r).max()) < 1e-6
    np.testing.assert_allclose(y.power, 4 * params.m_m / params.k_phi * u, rtol=1e-9)


def test_voltage_map_and_failure_bounds():
    params = rs.RLSchoolParams()
    np.testing.assert_allclose(
        rs.voltage_from_action(jnp.array([-1.0, 0.0, 1.0, 2.0]), params), [0.1, 7.55, 15.0, 15.0], rtol=1e-12
    )
    x = rs.at_rest(jnp.float64)
    assert not bool(rs.failed(x, params))
    for field, val in (
        ("p", [0.0, 0.0, 1000.5]),
        ("v", [0.0, 100.5, 0.0]),
        ("omega", [1000.5, 0.0, 0.0]),
        ("v", [np.nan, 0.0, 0.0]),
    ):
        assert bool(rs.failed(x.__class__(**{**x.__dict__, field: jnp.asarray(val)}), params)), field


def test_from_config_file_and_bad_parameters(tmp_path):
    f = tmp_path / "config.json"
    f.write_text(json.dumps(rs.CONFIG))
    a, b = rs.RLSchoolParams.from_config(str(f)), rs.RLSchoolParams()
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_allclose(x, y)
    with pytest.raises(ValueError, match="m"):
        rs.RLSchoolParams(m=-1.0)
    with pytest.raises(ValueError, match="J"):
        rs.RLSchoolParams(J=np.diag([0.01, -0.01, 0.02]))
    with pytest.raises(ValueError, match="u_max"):
        rs.RLSchoolParams(u_min=5.0, u_max=1.0)
    with pytest.raises(ValueError, match="rotors"):
        rs.RLSchoolParams(rotors=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="quality"):
        rs.RLSchoolParams.from_config({k: v for k, v in rs.CONFIG.items() if k != "quality"})
    with pytest.raises(ValueError, match="n_substeps"):
        rs.advance(rs.at_rest(), jnp.ones(4), b, 0)
