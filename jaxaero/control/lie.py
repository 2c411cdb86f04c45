"""Lie derivatives by automatic differentiation, by nested jvp and by Taylor mode.

For a vector field ``f`` and an output map ``h`` (vector valued), the Lie derivative is
``L_f h(x) = dh/dx(x) f(x)`` (Section 3.1.1). Two exact implementations:

* :func:`lie_derivative` / :func:`lie_derivatives_jvp`: nested ``jax.jvp`` (``L_f^k h`` as a function,
  composable, any order; the trace grows roughly like ``2^k``),
* :func:`lie_derivatives_taylor`: Taylor-mode propagation (``jax.experimental.jet``): the Taylor
  coefficients of the flow ``x(t)`` of ``xdot = f(x)`` are built order by order, then one jet of ``h``
  along ``x(t)`` gives ``h, L_f h, ..., L_f^K h`` at once (polynomial cost in ``K``).

:func:`flow_taylor` exposes the flow coefficients for time-varying fields ``f(x, t)`` (the auxiliary
input chain of the QSFA is such a time dependence). Both paths are checked against each other and against
closed forms in ``tests/control/test_qsfa.py`` (the ``test_lie_*`` and jet-rule tests);
``benchmarks/bench_qsf.py`` measures them.

Taylor mode has no rules for a few primitives (``tan``, ``asin``, ``acos``, ``atan``, custom-jvp
calls); :func:`_register_extra_jet_rules` adds them, exactly, from their derivatives.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
from jax import lax
from jax.experimental import jet

__all__ = [
    "lie_derivative",
    "lie_derivatives_jvp",
    "lie_derivatives_taylor",
    "lie_bracket",
    "flow_taylor",
    "jet_along",
    "LgLf",
]


# ----------------------------------------------------------------------------------------------
# extra jet rules (exact). Inside jet, rules see *normalised* Taylor coefficients (the k-th entry is
# the coefficient of t^k). For y(t) = F(x(t)) with y' = F'(x) x', matching coefficients gives
# k y_k = sum_{j=1}^{k} j x_j d_{k-j}, where d_i are the coefficients of F'(x(t)), themselves obtained
# by a (public, derivative-convention) jet of the supported expression F'.


def _unary_rule_from_derivative(F: Callable, dF: Callable) -> Any:
    from math import factorial

    def rule(
        primals_in: jax.Array, series_in: jax.Array, **params: jax.Array
    ) -> tuple[Any, list[Any]] | tuple[Any, list[Any | float]]:
        (x,), (xs,) = primals_in, series_in
        K = len(xs)
        y0 = F(x)
        if K == 0:
            return y0, []
        if K > 1:
            d0, ds = jet.jet(dF, (x,), ([xs[i] * factorial(i + 1) for i in range(K - 1)],))
            d = [d0] + [ds[i] / factorial(i + 1) for i in range(K - 1)]
        else:
            d = [dF(x)]
        u = [x] + list(xs)
        ys = []
        for k in range(1, K + 1):
            acc = sum(j * u[j] * d[k - j] for j in range(1, k + 1))
            ys.append(acc / k)
        return y0, ys

    return rule


def _register(prim: Any, F: Callable, dF: Callable) -> None:
    if prim not in jet.jet_rules:
        jet.jet_rules[prim] = _unary_rule_from_derivative(F, dF)


def _register_extra_jet_rules() -> None:
    _register(lax.tan_p, jnp.tan, lambda x: 1.0 / jnp.cos(x) ** 2)
    _register(lax.asin_p, jnp.arcsin, lambda x: lax.rsqrt(1.0 - x * x))
    _register(lax.acos_p, jnp.arccos, lambda x: -lax.rsqrt(1.0 - x * x))
    _register(lax.atan_p, jnp.arctan, lambda x: 1.0 / (1.0 + x * x))


_register_extra_jet_rules()


# ----------------------------------------------------------------------------------------------
# nested jvp


def lie_derivative(h: Callable, f: Callable, k: int = 1) -> Callable:
    """``L_f^k h`` as a function of ``x`` (nested forward mode).

    Args:
      h: output map ``x -> (p,)`` (or scalar).
      f: vector field ``x -> (n,)``.
      k: order (``k = 0`` returns ``h``).
    """
    fun = h
    for _ in range(k):
        prev = fun
        fun = lambda x, prev=prev: jax.jvp(prev, (x,), (f(x),))[1]
    return fun


def lie_derivatives_jvp(h: Callable, f: Callable, x: jax.Array, K: int) -> jax.Array:
    """``[h, L_f h, ..., L_f^K h]`` at ``x`` by nested jvp; shape ``(K + 1, p)``."""
    return jnp.stack([jnp.atleast_1d(lie_derivative(h, f, k)(x)) for k in range(K + 1)])


def LgLf(h: Callable, f: Callable, g: Callable, k: int) -> Callable:
    """``x -> L_g L_f^k h(x)``, shape ``(p, m)`` for ``g(x)`` of shape ``(n, m)``."""
    Lk = lie_derivative(h, f, k)

    def fun(x: jax.Array) -> jax.Array:
        G = g(x)
        return jax.vmap(lambda gi: jnp.atleast_1d(jax.jvp(Lk, (x,), (gi,))[1]), in_axes=1, out_axes=1)(G)

    return fun


def lie_bracket(f: Callable, g: Callable) -> Callable:
    """``[f, g](x) = dg/dx f - df/dx g``."""
    return lambda x: jax.jvp(g, (x,), (f(x),))[1] - jax.jvp(f, (x,), (g(x),))[1]


# ----------------------------------------------------------------------------------------------
# Taylor mode


def flow_taylor(F: Callable, x0: jax.Array, order: int, v_series: Sequence = ()) -> list:
    """Derivatives ``[x(0), x'(0), ..., x^(order)(0)]`` of the solution of ``x' = F(x, v(t))``.

    ``v(t)`` is an exogenous signal given by its derivatives at 0, ``v_series = [v, v', v'', ...]``
    (missing higher derivatives are zero), e.g. the auxiliary input chain of the QSFA. ``F(x, v)``
    with ``v`` a pytree-free array (pass ``v_series = ()`` and ``F(x, None)``-free fields via a
    lambda). Built order by order: ``x^(k+1) = d^k/dt^k F(x(t), v(t))`` by one jet per order.
    """
    x0 = jnp.asarray(x0)
    has_v = len(v_series) > 0
    if has_v:
        v_series = [jnp.asarray(v) for v in v_series]
        zero_v = jnp.zeros_like(v_series[0])

        def vk(k: int) -> jax.Array:
            return v_series[k] if k < len(v_series) else zero_v

    xs = [x0]
    for k in range(order):
        # jet of F with the k known higher coefficients x_1..x_k
        if k == 0:
            xk1 = F(x0, v_series[0]) if has_v else F(x0)
        else:
            if has_v:
                _, s = jet.jet(F, (x0, v_series[0]), (xs[1 : k + 1], [vk(j) for j in range(1, k + 1)]))
            else:
                _, s = jet.jet(F, (x0,), (xs[1 : k + 1],))
            xk1 = s[k - 1]
        xs.append(xk1)
    return xs


def jet_along(h: Callable, xs: Sequence, v_series: Sequence = ()) -> list:
    """Derivatives ``[y, y', ..., y^(K)]`` of ``y(t) = h(x(t)[, v(t)])`` given the series ``xs`` of ``x``."""
    K = len(xs) - 1
    if v_series:
        v_series = [jnp.asarray(v) for v in v_series]
        zero_v = jnp.zeros_like(v_series[0])
        vs = [v_series[k] if k < len(v_series) else zero_v for k in range(1, K + 1)]
        if K == 0:
            return [h(xs[0], v_series[0])]
        p, s = jet.jet(h, (xs[0], v_series[0]), (list(xs[1:]), vs))
    else:
        if K == 0:
            return [h(xs[0])]
        p, s = jet.jet(h, (xs[0],), (list(xs[1:]),))
    return [p] + list(s)


def lie_derivatives_taylor(h: Callable, f: Callable, x: jax.Array, K: int) -> jax.Array:
    """``[h, L_f h, ..., L_f^K h]`` at ``x`` by Taylor mode; shape ``(K + 1, p)``.

    ``L_f^k h(x)`` is the k-th time derivative of ``h`` along the flow of ``f`` through ``x``.
    """
    xs = flow_taylor(f, x, K)
    ys = jet_along(lambda z: jnp.atleast_1d(h(z)), xs)
    return jnp.stack(ys)
