"""LQR / CARE benchmarks: accuracy and time of ``jaxaero.control.lqr`` against python-control's ``control.lqr``.

The reference is ``control.lqr`` (scipy ``solve_continuous_are`` backend) in float64 on the same data (for
float32 runs: the float32-rounded data, so the reference is the exact answer to the problem jaxaero was
given). ``relerr`` is ``||K - K_ref||_F / ||K_ref||_F``; ``residual`` the scaled Riccati residual
``||A^T S + S A - S B R^-1 B^T S + Q||_F / max(||Q||_F, ||S||_F ||A||_F)`` evaluated in float64.

``lqr_chain6_{f64,f32}_relerr``       the thesis 6-state chain (Brunovsky order 6, Q = diag(100,100,100,1,1,1), R = 0.1)
``lqr_random50_{f64,f32}_relerr_{median,max}``  50 random stabilisable systems (n in {4, 8, 12}, m = 1..3, seed 0)
``lqr_random50_{f64,f32}_failed``     count of solves with ``info["ok"] = False`` (their K is NaN)
``lqr_random50_{f64,f32}_residual_max``, ``control_random50_residual_max``
``lqr_ill_{f64,f32}_relerr_max``, ``lqr_ill_f64_residual_max``, ``control_ill_residual_max``, ``lqr_ill_cond_S_min``:
                                      the ill-conditioned family (n = 12, m = 2, cond(S) ~ 1e10; 5 seeds)
``lqr_batch1000_f32_relerr_{median,max}``, ``lqr_batch1000_f32_failed``: 1000 random systems (n = 8, m = 2)
                                      solved by one ``jit(vmap(lqr))`` call in float32
``lqr_batch1000_{f32,f64}_time``, ``control_batch1000_time``: the same batch, jaxaero vmapped vs a loop of control.lqr
``lqr_eager_{chain6,n12}_f64_time``, ``control_{chain6,n12}_time``: one eager call (no outer jit), best of repeats
"""

from __future__ import annotations

import time

import jax
import numpy as np
from benchmarks._util import QUICK, block

from jaxaero.control.lqr import ill_conditioned_system, random_system


def random_family(seed=0, count=50):
    rng = np.random.default_rng(seed)
    return [random_system(rng, int(rng.choice([4, 8, 12])), int(rng.integers(1, 4))) for _ in range(count)]


def chain6():
    from jaxaero.control.lqr import brunovsky

    A, B = brunovsky([6], dtype=np.float64) if jax.config.jax_enable_x64 else brunovsky([6])
    return np.asarray(A, float), np.asarray(B, float), np.diag([100.0, 100, 100, 1, 1, 1]), 0.1 * np.eye(1)


def _ref(A, B, Q, R):
    import control

    K, S, _ = control.lqr(A, B, Q, R)
    return np.asarray(K), np.asarray(S)


def _residual(A, B, Q, R, S):
    A, B, Q, R, S = (np.asarray(M, np.float64) for M in (A, B, Q, R, S))
    res = A.T @ S + S @ A - S @ B @ np.linalg.solve(R, B.T) @ S + Q
    return float(np.linalg.norm(res) / max(np.linalg.norm(Q), np.linalg.norm(S) * np.linalg.norm(A)))


def _relerr(K, K_ref):
    return float(np.linalg.norm(np.asarray(K, np.float64) - K_ref) / np.linalg.norm(K_ref))


def _solve_all(systems, dtype):
    """jaxaero on each system (jitted with return_info, grouped by shape so each shape compiles once)."""
    from jaxaero.control import lqr as L

    f = jax.jit(lambda *a: L.lqr(*a, eigvals=False, return_info=True))
    out = []
    for A, B, Q, R in systems:
        K, S, _, info = f(*(np.asarray(M, dtype) for M in (A, B, Q, R)))
        out.append((np.asarray(K), np.asarray(S), bool(info["ok"])))
    return out


def _accuracy(tag, systems, dtype, *, residual=True):
    rows = []
    data = [tuple(np.asarray(np.asarray(M, dtype), np.float64) for M in s) for s in systems]
    refs = [_ref(*d) for d in data]
    sols = _solve_all(systems, dtype)
    err = np.array([_relerr(K, Kr) if ok else np.nan for (K, _, ok), (Kr, _) in zip(sols, refs)])
    name = "f64" if dtype == np.float64 else "f32"
    good = err[np.isfinite(err)]
    rows += [
        (f"lqr_{tag}_{name}_relerr_median", float(np.median(good)) if good.size else np.nan, "ratio"),
        (f"lqr_{tag}_{name}_relerr_max", float(np.max(good)) if good.size else np.nan, "ratio"),
        (f"lqr_{tag}_{name}_failed", float(np.sum(~np.isfinite(err))), "count"),
    ]
    if residual:
        rows.append(
            (
                f"lqr_{tag}_{name}_residual_max",
                max(_residual(*d, S) for d, (_, S, ok) in zip(data, sols) if ok),
                "ratio",
            )
        )
        if dtype == np.float64:
            rows.append(
                (f"control_{tag}_residual_max", max(_residual(*d, Sr) for d, (_, Sr) in zip(data, refs)), "ratio")
            )
    return rows


def _best(fn, repeat):
    fn()
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_lqr_accuracy_f64():
    jax.config.update("jax_enable_x64", True)
    rows = []
    A, B, Q, R = chain6()
    K, _, _ = __import__("jaxaero.control.lqr", fromlist=["lqr"]).lqr(A, B, Q, R)
    rows.append(("lqr_chain6_f64_relerr", _relerr(K, _ref(A, B, Q, R)[0]), "ratio"))
    rows += _accuracy("random50", random_family(count=10 if QUICK else 50), np.float64)
    ill = [ill_conditioned_system(s) for s in range(2 if QUICK else 5)]
    rows += _accuracy("ill", ill, np.float64)
    rows.append(("lqr_ill_cond_S_min", min(float(np.linalg.cond(_ref(*s)[1])) for s in ill), "ratio"))
    return rows


def bench_lqr_accuracy_f32():
    jax.config.update("jax_enable_x64", True)  # float64 only for the reference data; the solves get float32
    from jaxaero.control import lqr as L

    rows = []
    A, B, Q, R = chain6()
    K, _, _ = L.lqr(*(M.astype(np.float32) for M in (A, B, Q, R)))
    rows.append(("lqr_chain6_f32_relerr", _relerr(K, _ref(A, B, Q, R)[0]), "ratio"))
    rows += _accuracy("random50", random_family(count=10 if QUICK else 50), np.float32)
    rows += _accuracy("ill", [ill_conditioned_system(s) for s in range(2 if QUICK else 5)], np.float32, residual=False)
    return rows


def bench_lqr_batch():
    jax.config.update("jax_enable_x64", True)
    import control

    from jaxaero.control import lqr as L

    count = 100 if QUICK else 1000
    rng = np.random.default_rng(7)
    sys_ = [random_system(rng, 8, 2) for _ in range(count)]
    stacked = [np.stack([s[i] for s in sys_]) for i in range(4)]
    f = jax.jit(jax.vmap(lambda *a: L.lqr(*a, eigvals=False, return_info=True)))
    rows = []
    for dtype, name in ((np.float32, "f32"), (np.float64, "f64")):
        args = [M.astype(dtype) for M in stacked]
        K, _, _, info = block(f(*args))
        t = _best(lambda: block(f(*args)), 3)
        rows.append((f"lqr_batch{count}_{name}_time", t, "s"))
        if name == "f32":
            data = [tuple(M[i].astype(np.float64) for M in args) for i in range(count)]
            err = np.array([_relerr(K[i], _ref(*d)[0]) for i, d in enumerate(data)])
            ok = np.asarray(info["ok"])
            rows += [
                (f"lqr_batch{count}_f32_relerr_median", float(np.median(err[ok])), "ratio"),
                (f"lqr_batch{count}_f32_relerr_max", float(np.max(err[ok])), "ratio"),
                (f"lqr_batch{count}_f32_failed", float(np.sum(~ok)), "count"),
            ]
    t = _best(lambda: [control.lqr(*s) for s in sys_], 1)
    rows.append((f"control_batch{count}_time", t, "s"))
    return rows


def bench_lqr_eager():
    jax.config.update("jax_enable_x64", True)
    import control

    from jaxaero.control import lqr as L

    rows = []
    repeat = 20 if QUICK else 200
    for tag, (A, B, Q, R) in (("chain6", chain6()), ("n12", random_system(np.random.default_rng(3), 12, 3))):
        rows.append((f"lqr_eager_{tag}_f64_time", _best(lambda: block(L.lqr(A, B, Q, R)[0]), repeat), "s"))
        rows.append((f"control_{tag}_time", _best(lambda: control.lqr(A, B, Q, R), repeat), "s"))
    return rows


def _goal(name: str) -> str:
    if name.startswith("lqr_eager"):
        return "python-control's control.lqr, side by side (control_* rows)"
    if name.endswith("_relerr_median") or name.endswith("_relerr_max") or name.endswith("_relerr"):
        return "K relative error vs python-control: <= 1e-6 (f32), <= 1e-8 (f64)"
    if name.endswith("_residual_max"):
        return "scaled Riccati residual: <= 1e-10 (f64), <= 1e-3 (f32)"
    return ""


class _Goals(dict):
    def get(self, key, default=""):
        return _goal(key) or default


#: the goal column of BENCHMARKS.md (by row-name pattern)
GOALS = _Goals()
