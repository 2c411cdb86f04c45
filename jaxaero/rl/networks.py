"""Actor and critic networks of Section 6.2.1 in plain JAX (parameters are dicts of arrays).

Actor (6.7)-(6.10): ``h1 = tanh(W1 s + b1)``, ``h2 = tanh(W2 h1 + b2)``, ``mu = W3 h2 + b3`` (m = 4)
and a diagonal Gaussian ``pi(a|s) = N(mu(s), diag(sigma^2))`` with ``sigma = exp(log_std)``, a
constant (``learn_sigma=False``) or a trained parameter. The thesis prints the normalisation of (6.10)
as ``1/sqrt(2 pi sigma)``; the density of an m-dimensional isotropic Gaussian is
``(2 pi sigma^2)^(-m/2)`` (the printed form drops the square on sigma and the power m/2 of the
m-dimensional normalisation, a slip in the thesis), which :func:`log_prob` implements (per-dimension sigma).

Critic (6.11)-(6.13): same trunk, scalar output ``v(s)``.

Weights are stored as ``W (in, out)`` so ``x @ W`` is ``theta^T x`` of the thesis. Initialisation
follows PureJaxRL/CleanRL (orthogonal, gain sqrt(2) in the trunk, 0.01 on the policy mean, 1 on the
value head, zero biases), so the initial policy commands the hover thrust with small spread; or
brax's lecun-uniform with the same gains (``kind="lecun"``, no QR decomposition); or PyTorch's
``nn.Linear`` default (``kind="torch"``: weights and biases uniform in ``+-1/sqrt(fan_in)``, every layer
alike), the networks of Spinning Up that the Chapter 6 code trained.
An optional fixed ``obs_scale (12,)`` divides the input (not trained, default ones: raw state).
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike, DTypeLike

INITS = ("lecun", "orthogonal", "torch")

#: one MLP: a list of layers ``{"W": (in, out), "b": (out,)}``
Layers = list[dict[str, jax.Array]]
#: the actor-critic parameters of :func:`init_actor_critic` (a pytree)
Params = dict[str, Any]

__all__ = ["INITS", "init_mlp", "mlp", "init_actor_critic", "actor_mean", "critic", "log_prob", "entropy", "sample"]


def _orth(key: jax.Array, shape: tuple[int, ...], gain: ArrayLike, dtype: DTypeLike) -> jax.Array:
    return jax.nn.initializers.orthogonal(gain)(key, shape, dtype)


def _lecun(key: jax.Array, shape: tuple[int, ...], gain: ArrayLike, dtype: DTypeLike) -> jax.Array:
    # brax's default kernel init (lecun_uniform: variance 1/fan_in), times the same gains as above
    lim = gain * math.sqrt(3.0 / shape[0])
    return jax.random.uniform(key, shape, dtype, -lim, lim)


def init_mlp(
    key: jax.Array, sizes: list[int], out_gain: ArrayLike, dtype: DTypeLike = jnp.float32, kind: str = "orthogonal"
) -> Layers:
    """Parameters of a tanh MLP with layer sizes ``sizes`` (e.g. [12, 64, 64, 4]).

    ``kind``: ``"orthogonal"`` (gain sqrt(2) in the trunk, ``out_gain`` on the last layer) or
    ``"lecun"`` (uniform with variance ``gain^2 / fan_in``, same gains; no QR decomposition, which
    dominates the compile time of the orthogonal init on CPU), or ``"torch"`` (``W`` and ``b``
    uniform in ``+-1/sqrt(fan_in)``, ``out_gain`` ignored: PyTorch's ``nn.Linear`` default).
    """
    if kind not in INITS:
        raise ValueError(f"init kind = {kind!r} is invalid: must be one of {INITS}")
    keys = jax.random.split(key, len(sizes) - 1)
    if kind == "torch":
        layers = []
        for k, a, b in zip(keys, sizes[:-1], sizes[1:]):
            kw, kb = jax.random.split(k)
            lim = 1.0 / math.sqrt(a)
            layers.append(
                {
                    "W": jax.random.uniform(kw, (a, b), dtype, -lim, lim),
                    "b": jax.random.uniform(kb, (b,), dtype, -lim, lim),
                }
            )
        return layers
    draw = {"orthogonal": _orth, "lecun": _lecun}[kind]
    layers = []
    for i, (k, a, b) in enumerate(zip(keys, sizes[:-1], sizes[1:])):
        gain = out_gain if i == len(sizes) - 2 else (math.sqrt(2.0) if kind == "orthogonal" else 1.0)
        layers.append({"W": draw(k, (a, b), gain, dtype), "b": jnp.zeros((b,), dtype)})
    return layers


def mlp(layers: Layers, x: jax.Array) -> jax.Array:
    """Apply a tanh MLP (last layer linear): (6.7)-(6.9) / (6.11)-(6.13)."""
    for layer in layers[:-1]:
        x = jnp.tanh(x @ layer["W"] + layer["b"])
    return x @ layers[-1]["W"] + layers[-1]["b"]


def init_actor_critic(
    key: jax.Array,
    obs_size: int = 12,
    action_size: int = 4,
    hidden: int = 64,
    log_std_init: ArrayLike = -0.5,
    dtype: DTypeLike = jnp.float32,
    obs_scale: ArrayLike | tuple[float, ...] | None = None,
    kind: str = "lecun",
) -> Params:
    """``{"actor": layers, "log_std": (m,), "critic": layers, "obs_scale": (n,)}``.

    ``obs_scale`` is stored with the parameters so a checkpoint is self-contained; it is excluded from
    gradients by the trainer.
    """
    ka, kc = jax.random.split(key)
    scale = jnp.ones((obs_size,), dtype) if obs_scale is None else jnp.asarray(obs_scale, dtype)
    return {
        "actor": init_mlp(ka, [obs_size, hidden, hidden, action_size], 0.01, dtype, kind),
        "log_std": jnp.full((action_size,), log_std_init, dtype),
        "critic": init_mlp(kc, [obs_size, hidden, hidden, 1], 1.0, dtype, kind),
        "obs_scale": scale,
    }


def actor_mean(params: Params, obs: ArrayLike) -> jax.Array:
    """``mu(s)`` of (6.9), shape ``(..., m)``."""
    return mlp(params["actor"], obs / params["obs_scale"])


def critic(params: Params, obs: ArrayLike) -> jax.Array:
    """``v_zeta(s)`` of (6.13), shape ``(...)``."""
    return mlp(params["critic"], obs / params["obs_scale"])[..., 0]


def log_prob(mu: jax.Array, log_std: jax.Array, a: jax.Array) -> jax.Array:
    """``log pi(a|s)`` of the diagonal Gaussian (6.10) (correct normalisation, see module docstring)."""
    z = (a - mu) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z * z - log_std - 0.5 * math.log(2.0 * math.pi), axis=-1)


def entropy(log_std: jax.Array) -> jax.Array:
    """Entropy of the diagonal Gaussian [nats]."""
    return jnp.sum(log_std + 0.5 * math.log(2.0 * math.pi * math.e), axis=-1)


def sample(key: jax.Array, mu: jax.Array, log_std: jax.Array) -> jax.Array:
    """Draw ``a ~ N(mu, diag(exp(log_std)^2))``."""
    return mu + jnp.exp(log_std) * jax.random.normal(key, mu.shape, mu.dtype)
