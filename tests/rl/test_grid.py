"""The Section 6.3.3 grid: 27 combinations, one vmapped program, classification."""

import jax
import numpy as np

from jaxaero.rl import ppo
from jaxaero.rl.grid import grid_hparams, run_grid
from jaxaero.thesis import ch6


def test_grid_is_the_thesis_grid():
    g = ch6.grid()
    assert len(g) == 27 and len(set(g)) == 27
    assert {x[0] for x in g} == {0.35, 0.65, 0.95} and {x[1] for x in g} == {0.1, 0.2, 0.3}
    assert {(x[2], x[3]) for x in g} == {(3e-3, 1e-2), (3e-4, 1e-3), (3e-5, 1e-4)}
    assert set(ch6.TABLE_6_1) <= set(g)


def test_run_grid_matches_a_separate_run():
    cfg = ppo.preset("tiny", "rc", num_iterations=2)
    combos = [ch6.grid()[0], ch6.grid()[26]]
    res = run_grid(cfg, combos, seeds=2, hover_n=3)
    assert res["v_avg"].shape == (2, 2, 2) and res["hover_rate"].shape == (2, 2)
    assert res["combo_success"].shape == (2,)
    # combination 1, seed 1 run on its own
    hp = jax.tree_util.tree_map(lambda x: x[1], grid_hparams(cfg, combos))
    single = jax.jit(ppo.make_train(cfg))(jax.random.PRNGKey(1), hp)
    np.testing.assert_allclose(res["v_avg"][1, 1], single["metrics"]["v_avg"], rtol=2e-5, atol=1e-4)
