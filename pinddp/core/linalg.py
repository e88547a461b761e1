"""Small dense linear algebra for the per-knot loops: LAPACK's dposv when scipy is there.

From Python, numpy.linalg costs several times more per call than a 7x7 Cholesky solve
itself (docs/benchmarks.md); scipy's f2py wrapper of LAPACK's dposv costs about a third.
scipy is optional (the `fast` extra): without it `dposv` is None and callers take numpy.
"""
from __future__ import annotations

import math

import numpy as np

try:
    from scipy.linalg.lapack import dposv
except ImportError:  # pragma: no cover - scipy is optional
    dposv = None

__all__ = ["dposv", "cholesky_solve", "matvec", "vecmat", "dot", "all_finite"]

# np.dot without its __array_function__ dispatcher (a Python call on every use: 0.81 against
# 0.56 us for a (12, 36) @ (36,) product, the same result): the per-knot loops call it
# a few times a knot; any numpy without the attribute keeps np.dot
dot = getattr(np.dot, "_implementation", np.dot)


def all_finite(a: np.ndarray) -> bool:
    """Whether every entry of a is finite: a.a first (one BLAS call, about half the time of a
    sum), the entries only when that is not finite. a.a overflows past 1e154, with numpy's
    floating-point warning unless the caller silences it (np.errstate)."""
    flat = a.reshape(-1)
    return math.isfinite(float(dot(flat, flat))) or bool(np.isfinite(flat).all())


def matvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """M[t] @ v[t] of stacks M (N, m, n), v (N, n): (N, m), one batched matmul (einsum's
    Python set-up costs 5-9 us a call)."""
    return np.matmul(M, v[..., None])[..., 0]


def vecmat(v: np.ndarray, M: np.ndarray) -> np.ndarray:
    """v[t] @ M[t] of stacks v (N, m), M (N, m, n): (N, n), one batched matmul."""
    return np.matmul(v[..., None, :], M)[..., 0, :]


def cholesky_solve(A: np.ndarray, B: np.ndarray):
    """Solve A X = B for symmetric positive definite A; returns X or None if A is not PD."""
    if dposv is not None:
        _, X, info = dposv(A, B, lower=0, overwrite_a=1, overwrite_b=0)
        return X if info == 0 else None
    try:
        L = np.linalg.cholesky(A)
    except np.linalg.LinAlgError:
        return None
    return np.linalg.solve(L.T, np.linalg.solve(L, B))
