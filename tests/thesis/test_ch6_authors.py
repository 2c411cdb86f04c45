"""The Fig. 6.5 runner of the authors' protocol: vmapped rewards equal separate runs, stop and resume, outputs."""

import jax
import numpy as np
import pytest

from jaxaero import io
from jaxaero.rl import ppo
from jaxaero.thesis import ch6_authors as ca


def test_runner_vmaps_rewards_stops_resumes_and_writes_results(tmp_path):
    cfg = ppo.preset("authors", "rb", num_iterations=2, num_steps=48, env_episode_actions=15)
    # stopped by the wall limit after the first chunk, then continued by the same call
    runs0 = ca.study_runs(("ra", "rc"), (3,))
    runs, log, info = ca.train(cfg, runs0, tmp_path / "a", chunk=1, wall_limit=0.0)
    assert not info["complete"] and info["epochs_done"] == 1 and log["v_avg"].shape == (2, 1)
    runs, log, info = ca.train(cfg, runs0, tmp_path / "a", chunk=1)
    assert info["complete"] and runs == [("ra", 3, 0), ("rc", 3, 0)] and log["v_avg"].shape == (2, 2)
    # the same as one uninterrupted call
    _, log_b, _ = ca.train(cfg, runs0, tmp_path / "b", chunk=2)
    np.testing.assert_allclose(log["v_avg"], log_b["v_avg"], rtol=1e-5)
    # each row is the separately compiled run with its static reward
    for i, r in enumerate(("ra", "rc")):
        single = jax.jit(
            ppo.make_train(ppo.preset("authors", r, num_iterations=2, num_steps=48, env_episode_actions=15))
        )(jax.random.PRNGKey(3))
        np.testing.assert_allclose(single["metrics"]["v_avg"], log["v_avg"][i], rtol=1e-4, atol=1e-3)
    s = ca.summarise(runs, log)
    assert [x["reward"] for x in s["runs"]] == ["ra", "rc"] and s["per_reward"]["ra"]["n_runs"] == 1
    assert s["runs"][0]["start"] == float(log["v_avg"][0, 0])
    p = ca.plot(runs, log, tmp_path / "fig.png")
    assert p.stat().st_size > 1000
    assert io.read_json(tmp_path / "a" / "meta.json")["epochs_done"] == 2


def test_table6_1_runs_carry_their_grid_hyperparameters_and_load_restores_the_policies(tmp_path):
    """A grid run (reward, seed, set k) trains with the k-th combination of Section 6.3.3: in the vmapped
    program it equals the separately compiled run given that HParams; load() gives back the same policies."""
    from jaxaero.thesis import ch6

    kw = {"num_steps": 48, "env_episode_actions": 15}
    cfg = ppo.preset("authors", "rb", num_iterations=2, **kw)
    runs = [("rb", 1, 0), ("rc", 1, 7), ("rc", 2, 27)]
    _, log, _ = ca.train(cfg, runs, tmp_path / "g", chunk=2, preset=None)
    for i, (r, s, k) in enumerate(runs):
        c1 = ppo.preset("authors", r, num_iterations=2, **kw)
        hp = ca.run_hparams(c1, [k])
        h = ppo.HParams(*(x[0] for x in hp))
        if k:
            assert (float(h.gae_lambda), float(h.clip_eps)) == tuple(np.float32(ch6.grid()[k - 1][:2]))
        single = jax.jit(ppo.make_train(c1))(jax.random.PRNGKey(s), h)
        np.testing.assert_allclose(single["metrics"]["v_avg"], log["v_avg"][i], rtol=1e-4, atol=1e-3)
    s = ca.summarise(runs, log)
    t = s["table6_1"]["sets"]
    assert [x["set"] for x in t] == [7, 27] and list(s["per_reward"]) == ["rb"]
    assert [x["thesis_set"] for x in t] == [None, 2]  # 27: lambda 0.95, eps 0.3, alpha 3e-5, beta 1e-4
    assert all(x["seeds"] == 1 and x["success"] == (x["end_median"] > ca.GRID_SUCCESS["above"]) for x in t)
    assert ca.plot_table(runs, log, s, tmp_path / "fig66.png").stat().st_size > 1000


def test_the_thesis_numbers_five_grid_combinations_all_with_lambda_095():
    from jaxaero.thesis import ch6

    numbered = {k: ca.thesis_set(k) for k in range(1, 28) if ca.thesis_set(k)}
    assert sorted(numbered.values()) == [1, 2, 3, 4, 5]
    assert all(ch6.grid()[k - 1][0] == 0.95 for k in numbered)
    # Table 6.1's set 3 (the fastest there): lambda 0.95, eps 0.2, alpha 3e-4, beta 1e-3
    (k3,) = [k for k, v in numbered.items() if v == 3]
    assert tuple(ch6.grid()[k3 - 1]) == pytest.approx((0.95, 0.2, 3e-4, 1e-3))


def test_load_rebuilds_the_study_and_its_policies_from_the_run_directory(tmp_path):
    preset = {"epochs": 2, "plant": "rlschool", "substeps": 9, "rollout_unroll": 1, "num_steps": 48}
    preset["env_episode_actions"] = 15
    runs = [("ra", 0, 0), ("rc", 4, 3)]
    _, log, _ = ca.train(ca.config(**preset), runs, tmp_path / "r", chunk=2, preset=preset)
    cfg, runs_l, rs, log_l = ca.load(tmp_path / "r")
    assert runs_l == runs and cfg == ca.config(**preset) and int(rs.iteration[1]) == 2
    np.testing.assert_array_equal(log_l["v_avg"], log["v_avg"])
    # run 1's stored policy is the one a separate training of (rc, seed 4, set 3) ends with
    c1 = ppo.preset("authors", "rc", num_iterations=2, num_steps=48, env_episode_actions=15)
    h = ppo.HParams(*(x[0] for x in ca.run_hparams(c1, [3])))
    single = jax.jit(ppo.make_train(c1))(jax.random.PRNGKey(4), h)["runner_state"].params
    for a, b in zip(jax.tree_util.tree_leaves(single), jax.tree_util.tree_leaves(rs.params)):
        np.testing.assert_allclose(a, b[1], rtol=1e-4, atol=1e-5)
    (tmp_path / "r" / "meta.json").write_text('{"ident": {}, "runs": [], "preset": {"epochs": 0}}')
    with np.testing.assert_raises(ValueError):
        ca.load(tmp_path / "r")
