"""Samplers of the Monte-Carlo studies: ``sampler(key) -> sample`` draws one sample (any pytree).

:func:`independent` builds a sampler of a dict of independent fields from per-field distributions
(:func:`uniform`, :func:`normal`, :func:`scaled`, :func:`constant` or any ``dist(key)``); all are
re-exported by :mod:`jaxaero.studies.montecarlo`.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

__all__ = ["constant", "uniform", "normal", "scaled", "independent"]

Array = jax.Array


def constant(value: Any) -> Callable[[Array], Array]:
    """A degenerate distribution."""
    v = jnp.asarray(value, dtype=jnp.result_type(float))
    return lambda key: v


def uniform(lo: ArrayLike, hi: ArrayLike) -> Callable[[Array], Array]:
    """Uniform on ``[lo, hi]`` (element-wise; shape from broadcasting ``lo``, ``hi``)."""
    lo = jnp.asarray(lo, dtype=jnp.result_type(float))
    hi = jnp.asarray(hi, dtype=jnp.result_type(float))
    if not (np.all(np.isfinite(np.asarray(lo))) and np.all(np.isfinite(np.asarray(hi)))):
        raise ValueError(f"uniform: lo = {lo}, hi = {hi} is invalid: the bounds must be finite")
    if np.any(np.asarray(hi) < np.asarray(lo)):
        raise ValueError(f"uniform: hi = {hi} is invalid: hi must be >= lo = {lo}")
    shape = jnp.broadcast_shapes(lo.shape, hi.shape)
    return lambda key: lo + (hi - lo) * jax.random.uniform(key, shape, lo.dtype)


def normal(mean: ArrayLike, std: ArrayLike) -> Callable[[Array], Array]:
    """Gaussian with element-wise ``mean`` and ``std >= 0``."""
    mean = jnp.asarray(mean, dtype=jnp.result_type(float))
    std = jnp.asarray(std, dtype=jnp.result_type(float))
    if not (
        np.all(np.asarray(std) >= 0) and np.all(np.isfinite(np.asarray(std))) and np.all(np.isfinite(np.asarray(mean)))
    ):
        raise ValueError(f"normal: mean = {mean}, std = {std} is invalid: mean must be finite, std finite and >= 0")
    shape = jnp.broadcast_shapes(mean.shape, std.shape)
    return lambda key: mean + std * jax.random.normal(key, shape, mean.dtype)


def scaled(nominal: ArrayLike, rel: float) -> Callable[[Array], Array]:
    """``nominal * (1 + U[-rel, rel])``: a relative (e.g. +-20 %) parameter uncertainty."""
    if not 0 <= rel < 1:
        raise ValueError(f"scaled: rel = {rel} is invalid: rel must be in [0, 1)")
    nominal = jnp.asarray(nominal, dtype=jnp.result_type(float))
    u = uniform(jnp.full(nominal.shape, -rel), jnp.full(nominal.shape, rel))
    return lambda key: nominal * (1 + u(key))


def independent(**fields: Any) -> Callable[[Array], dict[str, Array]]:
    """A sampler drawing a dict of independent fields; each value is a distribution ``dist(key)``
    (:func:`uniform`, :func:`normal`, :func:`scaled`, any callable) or a constant."""
    names = sorted(fields)

    def sampler(key: Array) -> dict[str, Array]:
        keys = jax.random.split(key, len(names))
        out = {}
        for k, name in zip(keys, names):
            d = fields[name]
            out[name] = d(k) if callable(d) else jnp.asarray(d, dtype=jnp.result_type(float))
        return out

    return sampler
