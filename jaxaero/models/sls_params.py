"""The slung-load system's parameters and state layouts (:class:`SLSParams`, :data:`FULL`, :data:`OUTER`).

The model itself (the full dynamics (2.14)-(2.17), the outer-loop model (4.11), energies and
singularities, and the thesis's slips it corrects) is :mod:`jaxaero.models.sls`, which re-exports these
names.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import DTypeLike

from jaxaero._pytree import check, check_nonnegative, check_numeric, check_positive, check_shape, pytree_dataclass

__all__ = ["SLSParams", "FULL", "OUTER"]


class _FullLayout:
    """Index map of the full state (16,) and input (4,). Scalars are ints, vectors slices (read-only)."""

    __slots__ = ()

    p_L = slice(0, 3)
    alpha = 3
    beta = 4
    angles = slice(3, 5)  # [alpha, beta]
    eta = slice(5, 8)
    phi = 5
    theta = 6
    psi = 7
    v_L = slice(8, 11)
    g_alpha = 11
    g_beta = 12
    gammas = slice(11, 13)  # [gamma_alpha, gamma_beta]
    omega = slice(13, 16)
    n = 16
    # input u = [ubar, tau]
    u_thrust = 0
    u_tau = slice(1, 4)
    n_u = 4


class _OuterLayout:
    """Index map of the outer-loop state (10,) and input (3,)."""

    __slots__ = ()

    p_Q = slice(0, 3)
    alpha = 3
    beta = 4
    angles = slice(3, 5)
    v_Q = slice(5, 8)
    g_alpha = 8
    g_beta = 9
    gammas = slice(8, 10)
    n = 10
    n_u = 3


FULL = _FullLayout()
OUTER = _OuterLayout()


@pytree_dataclass
class SLSParams:
    """Slung-load system parameters (pytree; every field may be batched for vmap).

    Defaults are the Table 3.1 masses and inertias without drag; use :meth:`table_3_1` /
    :meth:`table_4_1` for the thesis presets. Validation runs on concrete values only (not on tracers).

    Attributes:
      m_Q: quadrotor mass [kg], > 0 (Table 3.1's ``m``).
      m_L: load mass [kg], > 0 (Table 3.1's ``m_p``).
      m_C: rod mass [kg], >= 0.
      L: rod length [m], > 0.
      g: gravity [m/s^2], >= 0.
      J: (3,) principal inertias of the quadrotor [kg m^2], > 0.
      D: (3,) rotor-drag force coefficients ``D = diag(d_x, d_y, d_z)`` [kg/s], >= 0 (2.3b).
      A: (3, 3) drag-moment coefficient [N s] (2.3d).
      B: (3, 3) rotational damping [N m s] (2.3d); its symmetric part must be positive semidefinite.
    """

    m_Q: Any = 1.6
    m_L: Any = 0.16
    m_C: Any = 0.05
    L: Any = 1.0
    g: Any = 9.81
    J: Any = (0.03, 0.03, 0.05)
    D: Any = (0.0, 0.0, 0.0)
    A: Any = ((0.0, 0.0, 0.0),) * 3
    B: Any = ((0.0, 0.0, 0.0),) * 3

    def __post_init__(self) -> None:
        # pytree unflattening bypasses __init__ (jaxaero._pytree), so every field here is a user's value:
        # a non-numeric one (None, a string) is refused by name instead of switching the checks off
        for name in ("J", "D", "A", "B"):
            v = getattr(self, name)
            if isinstance(v, (tuple, list)):
                try:
                    object.__setattr__(self, name, np.asarray(v, dtype=float))
                except (TypeError, ValueError):
                    raise ValueError(f"SLSParams.{name} = {v!r} is invalid: {name} must be a real array") from None
        for name in ("m_Q", "m_L", "m_C", "L", "g", "J", "D", "A", "B"):
            check_numeric("SLSParams", name, getattr(self, name))
        o = "SLSParams"
        for name in ("J", "D", "A", "B"):
            check_shape(o, name, getattr(self, name), (3, 3) if name in ("A", "B") else (3,))
        for name in ("m_Q", "m_L", "L", "J"):
            check_positive(o, name, getattr(self, name))
        for name in ("m_C", "g", "D"):
            check_nonnegative(o, name, getattr(self, name))
        check(o, "A", self.A, lambda a: True, "finite")
        check(
            o,
            "B",
            self.B,
            lambda b: bool(np.all(np.linalg.eigvalsh((b + np.swapaxes(b, -1, -2)) / 2) >= -1e-12)),
            "a (3, 3) matrix with positive semidefinite symmetric part (dissipative)",
        )

    @classmethod
    def table_3_1(cls) -> "SLSParams":
        """Table 3.1: m_Q = 1.6 kg ("m"), m_L = 0.16 kg ("m_p"), m_C = 0.05 kg, L = 1 m,
        J = diag(0.03, 0.03, 0.05) kg m^2, D = diag(0.49, 0.24, 0) (printed 1/s; used as the force
        coefficient of (2.3b), i.e. kg/s, see :mod:`jaxaero.models.sls`), A = S([0.01, 0, 0]) N s,
        B = diag(0.9, 0.9, 0.01) N m s, g = 9.81 m/s^2."""
        return cls(
            m_Q=1.6,
            m_L=0.16,
            m_C=0.05,
            L=1.0,
            g=9.81,
            J=np.array([0.03, 0.03, 0.05]),
            D=np.array([0.49, 0.24, 0.0]),
            A=np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -0.01], [0.0, 0.01, 0.0]]),  # S([0.01,0,0]), numpy: jit-safe
            B=np.diag([0.9, 0.9, 0.01]),
        )

    @classmethod
    def table_4_1(cls, drag: bool = True) -> "SLSParams":
        """Table 4.1: m_Q = 1.412 kg, m_L = 0.08 kg, L = 1 m, J = diag(0.03, 0.03, 0.05) kg m^2, m_C = 0.

        Table 4.1 prints no drag. Section 3.2 says its simulations use Table 4.1 with D from [123] and
        A, B from [115], the values printed in Table 3.1, so ``drag=True`` (default) takes
        D = diag(0.49, 0.24, 0), A = S([0.01, 0, 0]), B = diag(0.9, 0.9, 0.01); ``drag=False`` zeros them.
        """
        t = cls.table_3_1()
        z3 = np.zeros(3)
        return cls(
            m_Q=1.412,
            m_L=0.08,
            m_C=0.0,
            L=1.0,
            g=9.81,
            J=np.array([0.03, 0.03, 0.05]),
            D=t.D if drag else z3,
            A=t.A if drag else np.zeros((3, 3)),
            B=t.B if drag else np.zeros((3, 3)),
        )

    def without_drag(self) -> "SLSParams":
        """The same system with D = 0, A = 0, B = 0."""
        return dataclasses.replace(self, D=np.zeros(3), A=np.zeros((3, 3)), B=np.zeros((3, 3)))

    def astype(self, dtype: DTypeLike) -> "SLSParams":
        """All leaves cast to ``dtype`` (e.g. float32 for throughput runs with x64 enabled)."""
        return jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype=dtype), self)
