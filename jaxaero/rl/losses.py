"""The PPO objective pieces of Section 6.2 that need no network: GAE (6.15)-(6.16), Spinning Up's
rewards-to-go, and the clipped surrogate (6.14) with (6.18). :mod:`jaxaero.rl.ppo` builds its losses from
them (and exports them under its own name)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

__all__ = ["compute_gae", "compute_rewards_to_go", "clipped_surrogate"]


def compute_gae(
    rewards: jax.Array,
    values: jax.Array,
    next_values: jax.Array,
    terminated: jax.Array,
    done: jax.Array,
    gamma: ArrayLike,
    lam: ArrayLike,
) -> tuple[jax.Array, jax.Array]:
    """GAE (6.15)-(6.16) over a time-major rollout ``(T, N)``.

    ``delta_t = r_t + gamma (1 - terminated_t) v(s'_t) - v(s_t)`` where ``s'_t`` is the true next
    state (before any reset); ``A_t = delta_t + gamma lambda (1 - done_t) A_{t+1}`` with ``done =
    terminated | truncated`` cutting the sum at episode ends and ``A_T = 0`` after the last step.
    Returns ``(advantages, returns = advantages + values)``.
    """
    term = terminated.astype(rewards.dtype)
    cont = 1.0 - done.astype(rewards.dtype)
    deltas = rewards + gamma * (1.0 - term) * next_values - values

    def body(acc, x):
        d, c = x
        acc = d + gamma * lam * c * acc
        return acc, acc

    _, adv = jax.lax.scan(body, jnp.zeros_like(rewards[0]), (deltas, cont), reverse=True)
    return adv, adv + values


def compute_rewards_to_go(
    rewards: jax.Array, next_values: jax.Array, terminated: jax.Array, done: jax.Array, gamma: ArrayLike
) -> jax.Array:
    """Discounted rewards-to-go over a time-major rollout ``(T, N)`` (Spinning Up's value targets).

    ``R_t = r_t + gamma R_{t+1}`` inside an episode; where it ends (``done``) or the rollout ends,
    ``R_t = r_t + gamma (1 - terminated_t) v(s'_t)``: zero after a termination, the critic's value of
    the true next state after a truncation or the cut at the rollout's end.
    """
    cut = done.astype(bool).at[-1].set(True)
    boot = (1.0 - terminated.astype(rewards.dtype)) * next_values

    def body(acc, x):
        r, c, b = x
        acc = r + gamma * jnp.where(c, b, acc)
        return acc, acc

    _, ret = jax.lax.scan(body, jnp.zeros_like(rewards[0]), (rewards, cut, boot), reverse=True)
    return ret


def clipped_surrogate(ratio: jax.Array, adv: jax.Array, clip_eps: ArrayLike) -> jax.Array:
    """The PPO objective (6.14) with (6.18), to be *maximised*: ``mean(min(k A, sigma(k) A))``."""
    return jnp.mean(jnp.minimum(ratio * adv, jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps) * adv))
