"""The tight hover (median final |p| < 5 cm, every start within 0.2 m, slow and level) against hand
computations on synthetic final states, and its network-policy form against the hover test's closed loop."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero.rl import evaluate as ev
from jaxaero.rl import networks as nets
from jaxaero.rl import ppo, tasks


def _final_states(pos, speed, tilt):
    """Final states with |p| = pos (along a fixed unit direction), |v| = speed, phi = tilt [rad]."""
    n = len(pos)
    s = np.zeros((n, 12))
    d = np.array([2.0, -1.0, 2.0]) / 3.0  # a unit vector: |p| is exactly pos
    s[:, 0:3] = np.asarray(pos)[:, None] * d
    s[:, 6:9] = np.asarray(speed)[:, None] * np.array([0.0, 0.6, -0.8])
    s[:, 3] = tilt
    s[:, 4] = -0.5 * np.asarray(tilt)  # theta smaller in size: the tilt is |phi|
    s[:, 9:12] = 0.3  # rates are not part of the criterion
    return s


def _by_hand(pos, speed, tilt, left):
    med = float(np.median(pos))
    return {
        "median_pos_err": med,
        "max_pos_err": max(pos),
        "max_speed": max(speed),
        "max_tilt": max(abs(t) for t in tilt),
        "n_outside": sum(p >= 0.2 for p in pos),
        "n_left": sum(left),
        "passed": med < 0.05 and max(pos) < 0.2 and max(speed) < 0.1 and max(map(abs, tilt)) < math.radians(5)
        and not any(left),
    }


POS_OK = [0.01, 0.03, 0.04, 0.045, 0.19]  # median 0.04, all inside 0.2
CASES = {
    "passes": (POS_OK, [0.02] * 5, [0.01] * 5, [False] * 5),
    "median too large": ([0.01, 0.03, 0.06, 0.07, 0.08], [0.02] * 5, [0.01] * 5, [False] * 5),
    "one start outside 0.2 m": ([0.01, 0.02, 0.03, 0.04, 0.21], [0.02] * 5, [0.01] * 5, [False] * 5),
    "one start too fast": (POS_OK, [0.02, 0.02, 0.12, 0.02, 0.02], [0.01] * 5, [False] * 5),
    "one start tilted": (POS_OK, [0.02] * 5, [0.01, 0.01, 0.01, -0.1, 0.01], [False] * 5),
    "one start left the volume": (POS_OK, [0.02] * 5, [0.01] * 5, [False, False, True, False, False]),
    "even count: median of the middle two": ([0.01, 0.04, 0.058, 0.19], [0.02] * 4, [0.01] * 4, [False] * 4),
}


@pytest.mark.parametrize("name", list(CASES))
def test_tight_hover_matches_a_hand_computation(name):
    pos, speed, tilt, left = CASES[name]
    s = _final_states(pos, speed, tilt)
    want = _by_hand(pos, speed, tilt, left)
    got = tasks.tight_hover(jnp.asarray(s), jnp.asarray(left))
    jitted = jax.jit(tasks.tight_hover)(jnp.asarray(s), jnp.asarray(left))
    for k, v in want.items():
        assert got[k] == pytest.approx(v, rel=1e-12, abs=1e-12), k
        assert jitted[k] == got[k], k
    assert bool(got["passed"]) is name.startswith(("passes", "even"))
    if name.startswith("even"):
        assert float(got["median_pos_err"]) == pytest.approx(0.049, rel=1e-12)  # (0.04 + 0.058) / 2: passes the median


def test_summary_is_in_degrees_and_plain_python():
    pos, speed, tilt, left = CASES["one start tilted"]
    out = ev.summarize_tight_hover(tasks.tight_hover(_final_states(pos, speed, tilt), jnp.asarray(left)))
    assert out["passed"] is False and isinstance(out["n_outside"], int) and isinstance(out["n_left"], int)
    assert out["max_tilt_deg"] == pytest.approx(math.degrees(0.1), rel=1e-9)
    assert out["median_pos_err_m"] == pytest.approx(0.04, rel=1e-9)
    assert out["max_speed_m_s"] == pytest.approx(0.02, rel=1e-9)


def test_bad_shapes_raise_naming_the_argument():
    with pytest.raises(ValueError, match="s_final"):
        tasks.tight_hover(jnp.zeros((5, 11)), jnp.zeros((5,), bool))
    with pytest.raises(ValueError, match="s_final"):
        tasks.tight_hover(jnp.zeros((0, 12)), jnp.zeros((0,), bool))
    with pytest.raises(ValueError, match="left_volume"):
        tasks.tight_hover(jnp.zeros((5, 12)), jnp.zeros((4,), bool))


def test_policy_form_is_the_hover_test_closed_loop():
    """tight_hover_metrics of a network equals tight_hover on hover_success_fast's final states, and its
    success rate is the hover check's."""
    cfg = ppo.preset("fast", "rc")
    p = nets.init_actor_critic(jax.random.PRNGKey(3), 12, 4, 16, -1.5, obs_scale=ppo.FAST_OBS_SCALE, kind="lecun")
    s0s = tasks.hover_initial_states(6)
    got = jax.jit(lambda q: ev.tight_hover_metrics(q, cfg.env, s0s, t_final=1.2))(p)
    ok, left, sf = ev.hover_success_fast(ev.make_policy(p, cfg.env), cfg.env, s0s, t_final=1.2)
    want = tasks.tight_hover(sf, left)
    for k in want:
        np.testing.assert_allclose(np.asarray(got[k]), np.asarray(want[k]), rtol=1e-5, atol=1e-6)
    assert float(got["success_rate"]) == pytest.approx(float(jnp.mean(ok)))
    assert float(got["max_pos_err"]) > 0.5  # an untrained network after 1.2 s: far from the target, not passed
    assert not bool(got["passed"])
