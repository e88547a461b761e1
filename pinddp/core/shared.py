"""Cost terms that several action models of a problem share, evaluated once for all their knots.

A problem of several segments (a gait: support, swing, flight and impulse knots) evaluates
each segment's cost sum on its own knots, and every term pays its fixed numpy set-up
(some twenty calls) once per segment. When the models carry one and the same residual and
activation object (a gait's state and control regularizations: the gait builders of
pinddp.multibody.gaits build them once), `SharedTerms` evaluates that pair once over the
knots lo..hi its models cover, with a weight per knot: the term's weight times its
model's cost scale (dt, or 1 at an impulse or terminal knot), 0 where the term is
inactive or another model's knot lies between. The segments skip those terms, and the
problem adds the shared ones to its stacks after collecting the segments' results
(`ShootingProblem._evaluate`).

Members may weight the residual's entries differently (WeightedQuadratic activations of
their own: a gait's impulse knots regularize the state with weights of theirs); the
shared term then weights each knot's entries by its model's weights.

Only residuals that read nothing but the knots' x and u are shared (`Residual.xu_only`):
their values do not depend on which model's kinematics or dynamics data they see. The
membership (which models carry which shared term under which name) is fixed when the
problem is built; weights and `active` flags are read at each evaluation, so
`set_weight` / `set_active` between solves act as they do on unshared terms.
"""
from __future__ import annotations

import numpy as np

from .activations import WeightedQuadratic

__all__ = ["SharedTerms", "SharedTerm"]


class SharedTerm:
    """One (residual, activation) pair and its members (model, term name, a, b): the knot
    ranges a..b (the terminal knot: T..T+1) of the models that carry it."""

    def __init__(self, residual, activation, members, T: int):
        self.residual, self.members = residual, list(members)
        self.lo = min(a for _, _, a, _ in self.members)
        self.hi = max(b for _, _, _, b in self.members)
        self.running = self.hi <= T  # no terminal knot: the control rows exist
        acts = {id(m.costs.terms[name].activation): m.costs.terms[name].activation for m, name, _, _ in self.members}
        if len(acts) > 1 and not activation.is_quadratic:  # WeightedQuadratic ones (_key): each member's weights
            W = np.zeros((self.hi - self.lo, residual.nr))
            for model, name, a, b in self.members:
                W[a - self.lo:b - self.lo] = model.costs.terms[name].activation.weights
            activation = _KnotWeightedQuadratic(W)
        self.activation = activation

    def weights(self, w: np.ndarray) -> np.ndarray:
        """w (hi - lo,): each member knot's weight times its model's cost scale, 0 elsewhere."""
        w[:] = 0.0
        lo = self.lo
        for model, name, a, b in self.members:
            term = model.costs.terms[name]
            if term.active and term.weight > 0:
                w[a - lo:b - lo] = term.weight * model.cost_scale
        return w


class _Stacks:
    """The problem's derivative stacks on knots lo..hi (views): what a residual's
    Gauss-Newton terms add to (Lx, Lxx; Lu, Lxu, Luu when the knots are running ones)."""

    def __init__(self, pdata, lo: int, hi: int, running: bool):
        self.Lx, self.Lxx = pdata.Lx[lo:hi], pdata.Lxx[lo:hi]
        self.Lu = pdata.Lu[lo:hi] if running else None
        self.Lxu = pdata.Lxu[lo:hi] if running else None
        self.Luu = pdata.Luu[lo:hi] if running else None


class _TermData:
    def __init__(self, term: SharedTerm, pdata):
        n = term.hi - term.lo
        nr = term.residual.nr
        self.residual = term.residual.create_data(n)
        self.activation = term.activation.create_data(n, nr)
        self.w = np.zeros(n)
        self.Ar = np.zeros((n, nr))  # the activation's gradient and curvature times w
        self.Arr = np.zeros((n, nr))
        self.stacks = _Stacks(pdata, term.lo, term.hi, term.running)


class _KnotWeightedQuadratic(WeightedQuadratic):
    """WeightedQuadratic with a row of weights per knot, W (n, nr) (WeightedQuadratic's
    operations broadcast over them)."""

    def __init__(self, W):
        self.weights = W
        self.nr = W.shape[1]


def _key(term):
    """What a term must share with another to be evaluated with it: its residual object and
    its activation (every Quadratic is the same function; WeightedQuadratic terms differ by
    their weights only, which the shared term applies per knot; others by identity)."""
    act = term.activation
    kind = None if act.is_quadratic else "weighted" if type(act) is WeightedQuadratic else id(act)
    return id(term.residual), kind


# a run of shared knots steps over at most this many knots of other models (evaluated
# with weight 0); a wider hole splits it. Measured on talos_legs, a state residual's
# derivatives cost about 42 us per evaluation plus 4 us per knot (values 16 + 1.2),
# a control residual's 17 + 0.2: a step over g knots pays while g * 4 < 42
MAX_GAP = 4


class SharedTerms:
    """The shared terms of a problem (`terms`, one per run of nearby knots) and, per
    segment (by its first knot; the terminal: T), the names of its terms evaluated here
    (`skip`). A pair carried by one segment only stays with that segment."""

    def __init__(self, problem):
        T = problem.T
        groups: dict = {}
        for model, a, b in [*problem.segments, (problem.terminal_model, T, T + 1)]:
            for name, term in model.costs.terms.items():
                if term.residual.xu_only:
                    groups.setdefault(_key(term), (term.residual, term.activation, []))[2].append((model, name, a, b))
        self.terms = []
        for residual, activation, members in groups.values():
            run = members[:1]  # members come in knot order
            for member in members[1:] + [None]:
                if member is not None and member[2] - run[-1][3] <= MAX_GAP:
                    run.append(member)
                    continue
                if len(run) > 1:
                    self.terms.append(SharedTerm(residual, activation, run, T))
                run = [member]
        skip: dict = {}
        for term in self.terms:
            for _, name, a, _ in term.members:
                skip.setdefault(a, set()).add(name)
        self.skip = {a: frozenset(names) for a, names in skip.items()}

    def skipped(self, start: int) -> frozenset:
        """The names of the terms of the segment starting at knot `start` (the terminal
        knot: T) that are evaluated here, not by the segment."""
        return self.skip.get(start, frozenset())

    def create_data(self, pdata) -> list:
        """Buffers for each shared term, and views of the ProblemData `pdata`'s stacks."""
        return [_TermData(term, pdata) for term in self.terms]

    def add(self, datas, pdata, xs, us, derivatives: bool) -> None:
        """Add the shared terms' costs (and Gauss-Newton derivatives) at (xs, us) to
        pdata's stacks, which hold the segments' own already."""
        for term, d in zip(self.terms, datas):
            lo, hi = term.lo, term.hi
            X, U = xs[lo:hi], (us[lo:hi] if term.running else None)
            w = term.weights(d.w)
            res, act, rd, ad = term.residual, term.activation, d.residual, d.activation
            if not derivatives:
                res.calc(rd, None, X, U)
                pdata.cost[lo:hi] += w * act.calc(ad, rd.r)
                continue
            res.calc_diff(rd, None, X, U)
            act.calc_diff(ad, rd.r)
            pdata.cost[lo:hi] += w * ad.a
            wc = w[:, None]
            np.multiply(ad.Ar, wc, out=d.Ar)
            np.multiply(ad.Arr, wc, out=d.Arr)
            res.add_activation_gauss_newton(rd, 1.0, d.Ar, d.Arr, d.stacks)
