"""jaxaero: nonlinear control of aerial robots in pure JAX.

Models (``jaxaero.models``), controllers (``jaxaero.control``), the rollout engine
(``jaxaero.sim``), references (``jaxaero.trajectories``), reinforcement learning (``jaxaero.rl``),
studies (``jaxaero.studies``); the thesis's experiments are the reproduction layer, ``jaxaero.thesis``.

``import jaxaero`` needs only jax, numpy and optax; mujoco, brax and matplotlib are imported by
the modules that use them.
"""

from jaxaero._version import __version__

from jaxaero import sim, trajectories  # noqa: E402,F401

__all__ = ["sim", "trajectories", "__version__"]
