"""Activations a(r): how a cost term turns its residual r (nr,) into a scalar, over a stack
of knots (Crocoddyl's activation models; docs/design.md section 1).

A cost term costs w * a(r) (times dt at a running knot). Every activation here is
separable, a(r) = sum_i a_i(r_i), so its Hessian is diagonal: `calc_diff` writes the
gradient Ar (N, nr) and the Hessian's diagonal Arr (N, nr), and the cost sum adds the
Gauss-Newton terms w Rx^T Ar and w Rx^T diag(Arr) Rx.

- `Quadratic`: a = 1/2 |r|^2 (the default; the cost sum keeps its own fast path for it).
- `WeightedQuadratic(weights)`: a = 1/2 r^T W r, W = diag(weights).
- `QuadraticBarrier(lower, upper)`: a = 1/2 |max(lower - r, 0)|^2 + 1/2 |max(r - upper, 0)|^2,
  zero inside the box; a bound may be -inf / +inf (no bound on that side).
- `WeightedQuadraticBarrier(lower, upper, weights)`: the barrier with each row's term times
  its weight, so that lower = upper = 0 gives `WeightedQuadratic(weights)`.

Arr on a bound's edge (r_i = lower_i or upper_i) is 1 (times the weight): the curvature of
the outside, as Crocoddyl. Activations are immutable (their arrays are read-only); a calc
writes only into the ActivationData.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..validation import as_array

__all__ = ["Activation", "ActivationData", "Quadratic", "WeightedQuadratic", "QuadraticBarrier",
           "WeightedQuadraticBarrier"]


class ActivationData:
    """a: (N,) activation values; Ar: (N, nr) gradients; Arr: (N, nr) diagonals of the Hessians."""

    def __init__(self, N: int, nr: int):
        self.a = np.zeros(N)
        self.Ar = np.zeros((N, nr))
        self.Arr = np.zeros((N, nr))


class Activation:
    """Base: `calc(data, r)` writes data.a (N,) from r (N, nr) and returns it; `calc_diff(data, r)`
    writes data.a, data.Ar and data.Arr (one call serves the cost and its derivatives).
    `nr` is the residual size the activation was built for (None: any)."""

    nr: int | None = None
    is_quadratic = False  # True only for Quadratic: the cost sum's hard-wired path

    def create_data(self, N: int, nr: int) -> ActivationData:
        if self.nr is not None and nr != self.nr:
            raise InputError(f"{type(self).__name__} was built for residuals of size {self.nr}, "
                             f"got nr = {nr}")
        return ActivationData(N, nr)

    def calc(self, data: ActivationData, r: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def calc_diff(self, data: ActivationData, r: np.ndarray) -> None:  # pragma: no cover - interface
        raise NotImplementedError


class Quadratic(Activation):
    """a = 1/2 |r|^2, Ar = r, Arr = 1."""

    is_quadratic = True

    def calc(self, data, r):
        data.a[:] = 0.5 * np.vecdot(r, r)
        return data.a

    def calc_diff(self, data, r):
        self.calc(data, r)
        data.Ar[:] = r
        data.Arr[:] = 1.0

    def __repr__(self):
        return "Quadratic()"


class WeightedQuadratic(Activation):
    """a = 1/2 sum_i w_i r_i^2, Ar = w * r, Arr = w (weights (nr,), >= 0)."""

    def __init__(self, weights):
        self.weights = _weights(weights, None, type(self).__name__)
        self.nr = self.weights.size

    def calc(self, data, r):  # the same operations as calc_diff: the same value to the bit
        data.a[:] = 0.5 * np.vecdot(r, r * self.weights)
        return data.a

    def calc_diff(self, data, r):
        np.multiply(r, self.weights, out=data.Ar)
        data.a[:] = 0.5 * np.vecdot(r, data.Ar)
        data.Arr[:] = self.weights

    def __repr__(self):
        return f"WeightedQuadratic(weights={_short(self.weights)})"


class QuadraticBarrier(Activation):
    """a = 1/2 sum_i e_i^2 with e = min(r - lower, 0) + max(r - upper, 0) (the violation);
    Ar = e, Arr = 1 where r <= lower or r >= upper, else 0. lower, upper: (nr,), lower <= upper,
    -inf / +inf for no bound."""

    def __init__(self, lower, upper):
        self.lower, self.upper = _bounds(lower, upper, type(self).__name__)
        self.nr = self.lower.size

    def _violation(self, r, out=None):
        # r - clip(r, lower, upper): r - lower below, r - upper above, exactly 0 between
        # (three calls, where min(r - lower, 0) + max(r - upper, 0) takes five)
        e = np.maximum(r, self.lower, out=out)
        np.minimum(e, self.upper, out=e)
        return np.subtract(r, e, out=e)

    def calc(self, data, r):
        e = self._violation(r)
        data.a[:] = 0.5 * np.vecdot(e, e)
        return data.a

    def calc_diff(self, data, r):
        self._violation(r, data.Ar)
        data.a[:] = 0.5 * np.vecdot(data.Ar, data.Ar)
        data.Arr[:] = (r <= self.lower) | (r >= self.upper)

    def __repr__(self):
        return f"QuadraticBarrier(lower={_short(self.lower)}, upper={_short(self.upper)})"


class WeightedQuadraticBarrier(QuadraticBarrier):
    """a = 1/2 sum_i w_i e_i^2 (e the barrier's violation); Ar = w * e, Arr = w where r <= lower
    or r >= upper, else 0. Crocoddyl's ActivationModelWeightedQuadraticBarrier weights
    the value and gradient by w^2 but its Hessian by w; here all three use w, consistently
    with WeightedQuadratic (a Crocoddyl term with weights c is this one with weights c^2,
    except for Crocoddyl's Hessian)."""

    def __init__(self, lower, upper, weights):
        super().__init__(lower, upper)
        self.weights = _weights(weights, self.nr, type(self).__name__)

    def calc(self, data, r):
        e = self._violation(r)
        data.a[:] = 0.5 * np.vecdot(e, e * self.weights)
        return data.a

    def calc_diff(self, data, r):
        e = self._violation(r)
        np.multiply(e, self.weights, out=data.Ar)
        data.a[:] = 0.5 * np.vecdot(e, data.Ar)
        np.multiply((r <= self.lower) | (r >= self.upper), self.weights, out=data.Arr)

    def __repr__(self):
        return (f"WeightedQuadraticBarrier(lower={_short(self.lower)}, upper={_short(self.upper)}, "
                f"weights={_short(self.weights)})")


def _short(a: np.ndarray) -> str:
    return np.array2string(a, separator=", ", threshold=8, edgeitems=3)


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)  # a copy: the caller's array may change later
    a.flags.writeable = False
    return a


def _weights(value, nr, who) -> np.ndarray:
    w = as_array(value, f"{who}: weights", (None,) if nr is None else (nr,),
                 shape_text="(nr,)" if nr is None else f"({nr},) like the bounds")
    if w.size == 0:
        raise InputError(f"{who}: weights must have at least one entry, got an empty array")
    if (w < 0).any():
        i = int(np.flatnonzero(w < 0)[0])
        raise InputError(f"{who}: weights must be >= 0, got {float(w[i])!r} at index {i}")
    return _frozen(w)


def _bounds(lower, upper, who):
    lb = as_array(lower, f"{who}: lower", (None,), finite=False, shape_text="(nr,)")
    ub = as_array(upper, f"{who}: upper", (None,), finite=False, shape_text="(nr,)")
    if lb.size != ub.size:
        raise InputError(f"{who}: lower and upper must have the same length, got {lb.size} and {ub.size}")
    if lb.size == 0:
        raise InputError(f"{who}: the bounds must have at least one entry, got empty arrays")
    for name, b, bad in (("lower", lb, np.isnan(lb) | (lb == np.inf)),
                         ("upper", ub, np.isnan(ub) | (ub == -np.inf))):
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(f"{who}: {name} has {float(b[i])!r} at index {i}; a bound is a number, "
                             f"{'-inf' if name == 'lower' else '+inf'} for none")
    if (lb > ub).any():
        i = int(np.flatnonzero(lb > ub)[0])
        raise InputError(f"{who}: lower must be <= upper, got lower = {float(lb[i])!r} > "
                         f"upper = {float(ub[i])!r} at index {i}")
    return _frozen(lb), _frozen(ub)
