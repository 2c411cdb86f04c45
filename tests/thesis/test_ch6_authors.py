"""The Fig. 6.5 runner of the authors' protocol: vmapped rewards equal separate runs, stop and resume, outputs."""

import jax
import numpy as np

from jaxaero import io
from jaxaero.rl import ppo
from jaxaero.thesis import ch6_authors as ca


def test_runner_vmaps_rewards_stops_resumes_and_writes_results(tmp_path):
    cfg = ppo.preset("authors", "rb", num_iterations=2, num_steps=48, env_episode_actions=15)
    # stopped by the wall limit after the first chunk, then continued by the same call
    runs, log, info = ca.train(cfg, ("ra", "rc"), (3,), tmp_path / "a", chunk=1, wall_limit=0.0)
    assert not info["complete"] and info["epochs_done"] == 1 and log["v_avg"].shape == (2, 1)
    runs, log, info = ca.train(cfg, ("ra", "rc"), (3,), tmp_path / "a", chunk=1)
    assert info["complete"] and runs == [("ra", 3), ("rc", 3)] and log["v_avg"].shape == (2, 2)
    # the same as one uninterrupted call
    _, log_b, _ = ca.train(cfg, ("ra", "rc"), (3,), tmp_path / "b", chunk=2)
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
