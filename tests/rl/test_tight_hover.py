"""The tight hover (median final |p| < 5 cm, every start within 0.2 m, slow and level) against hand
computations on synthetic final states, its network-policy form against the hover test's closed loop, and
the two pieces of the fast preset that it takes: the hover bonus and the annealed actor step size.

Training the fast preset (600 iterations, about 30 s of CPU with XLA's default code generation, more under
this suite's reduced one) is left to the command line::

    jaxaero train --preset fast --reward rc --seed 0 --out runs/fast_rc_0 --hover-check
    jaxaero eval runs/fast_rc_0

``train_log.json`` holds ``time_to_tight_hover_s`` (and every check's figures under ``tight``), and
``eval.json`` the final policy's ``tight_hover_policy`` (``passed``, median and largest final error).
"""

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
        "passed": med < 0.05
        and max(pos) < 0.2
        and max(speed) < 0.1
        and max(map(abs, tilt)) < math.radians(5)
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


def test_hover_bonus_adds_the_gaussian_of_the_position_after_the_step():
    """EnvConfig.hover_bonus b adds b exp(-|p'|^2 / r^2) (p' the position after the step) to the reward of the
    same step without it, by hand in float64: near the target, at the target (b itself) and far from it (nothing)."""
    from jaxaero.rl.envs import EnvConfig, QuadrotorEnv

    b, r = 0.7, 0.25
    plain = QuadrotorEnv(EnvConfig(reward="rc", action_repeat=5, hover_bonus=0.0))
    bonus = QuadrotorEnv(EnvConfig(reward="rc", action_repeat=5, hover_bonus=b, hover_bonus_radius=r))
    a = jnp.array([0.02, 0.1, -0.2, 0.05], jnp.float64)
    for p0 in ([0.0, 0.0, 0.0], [0.12, -0.05, 0.03], [2.0, 1.0, 0.4]):
        s0 = jnp.zeros(12, jnp.float64).at[0:3].set(jnp.array(p0, jnp.float64))
        s1, s2 = plain.step(plain.reset_to(s0), a), bonus.step(bonus.reset_to(s0), a)
        assert s2.reward.dtype == jnp.float64
        np.testing.assert_array_equal(np.asarray(s1.obs), np.asarray(s2.obs))  # only the reward changes
        p = np.asarray(s1.obs[0:3])
        want = b * math.exp(-float(p @ p) / r**2)
        assert float(s2.reward) - float(s1.reward) == pytest.approx(want, rel=1e-12, abs=1e-12), p0
    assert want < 1e-30  # the last start, 2.2 m away: no bonus to speak of
    rest = jnp.zeros(12, jnp.float64)  # at rest on the target with the hover thrust: it stays there
    gain = float(
        bonus.step(bonus.reset_to(rest), jnp.zeros(4)).reward - plain.step(plain.reset_to(rest), jnp.zeros(4)).reward
    )
    assert gain == pytest.approx(b, rel=1e-12)


def test_actor_step_size_anneals_linearly_from_anneal_start():
    """actor_lr_factor against a hand computation: 1 before anneal_start, linear to anneal_final at
    num_iterations, held there after; constant 1 without annealing; bad settings name the field."""
    cfg = ppo.preset("tiny", num_iterations=100, anneal_start=60, anneal_final=0.2)
    for i, want in ((0, 1.0), (59, 1.0), (60, 1.0), (70, 1.0 - 0.8 * 10 / 40), (90, 1.0 - 0.8 * 30 / 40), (100, 0.2)):
        assert float(ppo.actor_lr_factor(cfg, i)) == pytest.approx(want, rel=1e-6), i
    assert float(ppo.actor_lr_factor(cfg, 150)) == pytest.approx(0.2, rel=1e-6)  # a run extended past its end
    assert float(ppo.actor_lr_factor(ppo.preset("tiny", anneal_start=None), 10**6)) == 1.0
    with pytest.raises(ValueError, match="anneal_start"):
        ppo.preset("tiny", anneal_start=-1)
    with pytest.raises(ValueError, match="anneal_final"):
        ppo.preset("tiny", anneal_start=0, anneal_final=1.5)


def test_annealing_scales_the_actor_step_only():
    """An annealed run equals the constant-step run until anneal_start, and with anneal_final = 0 from the end
    of the schedule on its actor no longer moves (the critic still learns)."""
    base = ppo.preset("tiny", num_iterations=3)
    frozen = ppo.preset("tiny", num_iterations=3, anneal_start=2, anneal_final=0.0)
    t0, t1 = ppo.make_train(base), ppo.make_train(frozen)
    key = jax.random.PRNGKey(4)
    r0, r1 = jax.jit(t0.init)(key), jax.jit(t1.init)(key)
    for _ in range(2):  # iterations 0 and 1: factor 1
        r0, r1 = jax.jit(t0.update)(r0)[0], jax.jit(t1.update)(r1)[0]
    leaves = lambda p: jax.tree_util.tree_leaves(p)  # noqa: E731
    for x, y in zip(leaves(r0.params), leaves(r1.params)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    r2 = jax.jit(t1.update)(r1)[0]  # iteration 2 = num_iterations - 1: factor 1 - 1 * (2 - 2) / 1 = 1
    r3 = jax.jit(t1.update)(r2)[0]  # iteration 3: factor 0, the actor stays
    for part in ("actor", "log_std"):
        for x, y in zip(leaves(r2.params[part]), leaves(r3.params[part])):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert any(not np.array_equal(x, y) for x, y in zip(leaves(r2.params["critic"]), leaves(r3.params["critic"])))
