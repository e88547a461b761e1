"""The Augmented Lagrangian penalty, held by the solver, evaluated in the solver's own data.

The action models keep their constraints (immutable, shared by every knot and every
solve). An AL solve owns its multipliers and penalty weights (`PenaltyState`) and installs
one `ALPenalty` in `ActionData.penalty` of every ActionData it evaluates (its inner
solver's, its own); `ActionModel.calc_costs` / `calc_diff` add it after the cost sum, so
the inner solver sees only a cost:

    inequalities g >= 0:  mu/2  || min(0, g - lambda/mu) ||^2
    equalities   h  = 0:  eta/2 || h - gamma/eta ||^2

with Gauss-Newton Hessians (mu G^T G on the active rows). Another solver of the same
problem, in another thread or at the same time, sees none of it.
"""
from __future__ import annotations

import numpy as np

from ..core.constraints import violation
from ..core.linalg import vecmat
from ..errors import InputError, closest, names_list

__all__ = ["ALPenalty", "PenaltyState"]


class ALPenalty:
    """The penalty of one action model's constraints on the N knots of one ActionData.

    constraints: the model's; mu (n_constraints,): the penalty weight of each (the solve's
    array, shared by every ActionData of the model); lam: per constraint (N, nc), views
    into the solve's multipliers. After calc / calc_diff: value (N,) the penalty of each
    knot, viol the largest violation of these knots."""

    def __init__(self, constraints, mu: np.ndarray, lam: list, N: int):
        self.constraints, self.mu, self.lam = list(constraints), mu, lam
        self.value = np.zeros(N)
        self.viol = 0.0

    def calc(self, ad, X, U=None) -> None:
        self._evaluate(ad, X, U, False)

    def calc_diff(self, ad, X, U=None) -> None:
        self._evaluate(ad, X, U, True)

    def _evaluate(self, ad, X, U, derivatives: bool) -> None:
        """Add the penalty to ad.cost (and with derivatives its gradient and Gauss-Newton
        Hessian to ad.Lx, Lu, Lxx, Lxu, Luu)."""
        self.value[:] = 0.0
        viol = 0.0
        nu_ok = ad.Lu is not None
        for c, cd, lam, mu in zip(self.constraints, ad.constraints, self.lam, self.mu):
            (c.calc_diff if derivatives else c.calc)(cd, ad, X, U)
            shifted = cd.g - lam / mu
            r = shifted if c.equality else np.minimum(shifted, 0.0)
            self.value += 0.5 * mu * np.vecdot(r, r)
            if cd.g.size:
                viol = max(viol, float(violation(c, cd.g).max()))
            if derivatives:
                _add_derivatives(ad, cd, r, mu if c.equality else mu * (r < 0.0), mu, nu_ok)
        self.viol = viol
        ad.cost += self.value


def _add_derivatives(ad, cd, r, w, mu, nu_ok: bool) -> None:
    """Gradient mu G^T r and Gauss-Newton Hessian G^T W G (w: mu on the active rows)."""
    w = np.broadcast_to(w, r.shape)[..., None]
    Gx, Gu = cd.Gx, cd.Gu
    # contiguous transposes: numpy's batched matmul is ~4x slower on transposed views
    GxT = None if Gx is None else np.ascontiguousarray(Gx.transpose(0, 2, 1))
    if Gx is not None:
        ad.Lx += mu * vecmat(r, Gx)
        ad.Lxx += np.matmul(GxT, w * Gx)
    if Gu is not None and nu_ok:
        ad.Lu += mu * vecmat(r, Gu)
        WGu = w * Gu
        ad.Luu += np.matmul(np.ascontiguousarray(Gu.transpose(0, 2, 1)), WGu)
        if Gx is not None:
            ad.Lxu += np.matmul(GxT, WGu)


class PenaltyState:
    """The multipliers and penalty weights of one AL solver, per constrained action model
    (`models`: the distinct ones, running then terminal). lam[id(m)]: per constraint
    (T, nc) indexed by knot for a running model (rows of other models' knots unused),
    (1, nc) for the terminal one; mu[id(m)] (n_constraints,)."""

    def __init__(self, problem):
        self.problem = problem
        seen, models = set(), []
        for m in [*(m for m, _, _ in problem.segments), problem.terminal_model]:
            if m.constraints and id(m) not in seen:
                seen.add(id(m))
                models.append(m)
        self.models = models
        T = problem.T
        self.lam = {id(m): [np.zeros((1 if m.terminal else T, c.nc)) for c in m.constraints] for m in models}
        self.mu = {id(m): np.zeros(len(m.constraints)) for m in models}

    def reset(self, mu_init: float) -> None:
        """Zero multipliers and mu = mu_init: the start of a solve."""
        for m in self.models:
            for L in self.lam[id(m)]:
                L[:] = 0.0
            self.mu[id(m)][:] = mu_init

    def install(self, data) -> None:
        """Set the penalty of every ActionData of a ProblemData (segments and terminal)."""
        for m, a, b, d in data.segments:
            if id(m) in self.lam:
                d.penalty = ALPenalty(m.constraints, self.mu[id(m)], [L[a:b] for L in self.lam[id(m)]], b - a)
        m = self.problem.terminal_model
        if id(m) in self.lam:
            data.terminal.penalty = ALPenalty(m.constraints, self.mu[id(m)], list(self.lam[id(m)]), 1)

    def items(self, data) -> list:
        """(model, ActionData) of every penalized segment of a ProblemData, then the terminal."""
        out = [(m, d) for m, _, _, d in data.segments if d.penalty is not None]
        if data.terminal.penalty is not None:
            out.append((self.problem.terminal_model, data.terminal))
        return out

    def current(self, data):
        """(cost without penalties, largest violation) of the last evaluation of data."""
        pen, viol = 0.0, 0.0
        for _, d in self.items(data):
            pen += float(d.penalty.value.sum())
            viol = max(viol, d.penalty.viol)
        return float(data.cost.sum()) - pen, viol

    def largest_mu(self) -> float:
        return max((float(self.mu[id(m)].max()) for m in self.models), default=0.0)

    def _places(self):
        """(key, constraint, the solve's multiplier rows, knot rows of the (T+1, nc) array)
        of every constraint of every knot stretch: the layout of `multipliers` (a terminal
        constraint whose name or size clashes gets the key name@terminal)."""
        problem, T = self.problem, self.problem.T
        places, width = [], {}
        for m, a, b in problem.segments:
            for c, L in zip(m.constraints, self.lam.get(id(m), [])):
                width.setdefault(c.name, c.nc)
                if width[c.name] == c.nc:
                    places.append((c.name, c, L[a:b], slice(a, b)))
        m = problem.terminal_model
        for c, L in zip(m.constraints, self.lam.get(id(m), [])):
            key = c.name if width.get(c.name, c.nc) == c.nc else f"{c.name}@terminal"
            width.setdefault(key, c.nc)
            places.append((key, c, L, slice(T, T + 1)))
        return places, width

    def multipliers(self) -> dict:
        """name -> (T+1, nc) multipliers, zero at knots where the constraint is absent
        (a terminal constraint whose name or size clashes gets the key name@terminal)."""
        places, width = self._places()
        out = {key: np.zeros((self.problem.T + 1, nc)) for key, nc in width.items()}
        for key, _, L, rows in places:
            out[key][rows] = L
        return out

    def set_multipliers(self, multipliers: dict) -> None:
        """Start from `multipliers` (as `multipliers` returns them, e.g. a saved result's);
        a constraint they do not name keeps zeros. InputError for an unknown name, a shape
        other than (T+1, nc), a non-finite entry or a negative inequality multiplier."""
        places, width = self._places()
        T = self.problem.T
        if not isinstance(multipliers, dict):
            raise InputError(f"multipliers must be a dict name -> (T+1, nc) array, got {type(multipliers).__name__}")
        for key, value in multipliers.items():
            if key not in width:
                raise InputError(f"multipliers: no constraint {key!r}{closest(str(key), width)}; the problem's "
                                 f"constraints: {names_list(width) if width else 'none'}")
            arr = np.asarray(value, dtype=float)
            if arr.shape != (T + 1, width[key]):
                raise InputError(f"multipliers {key!r} must have shape (T+1, nc) = {(T + 1, width[key])}, "
                                 f"got {arr.shape}")
            if not np.isfinite(arr).all():
                raise InputError(f"multipliers {key!r} have non-finite entries")
        writes = [(L, np.asarray(multipliers[key], dtype=float)[rows], key, c)
                  for key, c, L, rows in places if key in multipliers]
        for _, arr, key, c in writes:  # all checked before any is written
            if not c.equality and (arr < 0).any():
                raise InputError(f"multipliers {key!r}: an inequality's multipliers must be >= 0, "
                                 f"got {float(arr.min()):.3g}")
        for L, arr, _, _ in writes:
            L[:] = arr
