"""Deep RL for the Chapter 6 quadrotor: Brax-API environment, PPO (Section 6.2), evaluation, CLI.

* :mod:`jaxaero.rl.envs` -- ``QuadrotorEnv`` (Brax ``Env`` API, rewards (6.25)-(6.28)) and ``State``.
* :mod:`jaxaero.rl.networks` -- tanh MLP actor/critic (6.7)-(6.13), Gaussian policy (6.10).
* :mod:`jaxaero.rl.ppo` -- ``make_train(config)`` -> pure ``train(key)``, presets ``thesis``/``fast``.
* :mod:`jaxaero.rl.grid` -- the Section 6.3.3 hyperparameter grid as one program.
* :mod:`jaxaero.rl.evaluate` -- hover test, figure-8 against the PD (6.29), figures.
* :mod:`jaxaero.rl.training` -- ``train(run_dir, config, seed=...)``: chunks, checkpoints, resume, hover
  checks, the log; progress through ``progress_fn`` (``jaxaero train`` is a thin layer over it).
* :mod:`jaxaero.rl.checkpoint` -- atomic exact checkpoints and the run directory's identity; :func:`load_policy`.
"""

from __future__ import annotations

import os
from typing import Any, Callable

__all__ = ["load_policy"]


def load_policy(run_dir: str | os.PathLike[str]) -> Callable[..., Any]:
    """A jittable deterministic ``policy(s) -> a`` from a ``jaxaero train`` run directory.

    ``s = [p, eta, v, omega] (12,)`` in the frames of (6.23) (NED, body FRD, ZYX Euler, SI units);
    ``a = [u N, tau1, tau2, tau3 N m]`` (the mean of the trained Gaussian mapped to the physical
    bounds of the env). The policy was trained to act every ``config.env.dt * action_repeat`` s
    (``policy.control_dt``) and to hold the origin: feed ``s`` relative to a set point to move it.
    """
    from jaxaero.rl import checkpoint as ck  # noqa: PLC0415
    from jaxaero.rl.envs import thesis_env  # noqa: PLC0415
    from jaxaero.rl.evaluate import make_policy  # noqa: PLC0415

    config, rs, _, _ = ck.load(run_dir)
    env = thesis_env(config.env, f"the run in {run_dir}")
    policy: Any = make_policy(rs.params, env)  # a function that carries its period and config
    policy.control_dt = config.env.dt * config.env.action_repeat
    policy.config = config
    return policy
