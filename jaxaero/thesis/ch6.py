"""Chapter 6 as data: the hyperparameter grid of Section 6.3.3 and Table 6.1.

The hover test and the figure-8 are the library's evaluation tasks (:mod:`jaxaero.rl.tasks`,
re-exported here); the grid is lambda x epsilon x (alpha, beta), 27 combinations, and Table 6.1's five
successful sets.
"""

from __future__ import annotations

import itertools

from jaxaero.rl import tasks
from jaxaero.rl.tasks import *  # noqa: F403

# the evaluation tasks live in jaxaero.rl.tasks (the RL layer uses them); re-exported here with the grid
__all__ = [*tasks.__all__, "GRID_LAMBDA", "GRID_EPS", "GRID_LR", "grid", "TABLE_6_1"]

GRID_LAMBDA = (0.35, 0.65, 0.95)
GRID_EPS = (0.1, 0.2, 0.3)
GRID_LR = ((3e-3, 1e-2), (3e-4, 1e-3), (3e-5, 1e-4))
# Table 6.1: {lambda, eps, alpha, beta} of the five sets that trained successfully
TABLE_6_1 = (
    (0.95, 0.3, 3e-4, 1e-3),
    (0.95, 0.3, 3e-5, 1e-4),
    (0.95, 0.2, 3e-4, 1e-3),
    (0.95, 0.2, 3e-5, 1e-4),
    (0.95, 0.1, 3e-4, 1e-3),
)


def grid() -> list[tuple[float, float, float, float]]:
    """The 27 combinations ``(lambda, eps, alpha, beta)`` of Section 6.3.3, lambda slowest."""
    return [(lam, eps, a, b) for lam, eps, (a, b) in itertools.product(GRID_LAMBDA, GRID_EPS, GRID_LR)]
