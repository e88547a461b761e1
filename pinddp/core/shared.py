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

Only residuals that read nothing but the knots' x and u are shared over knot ranges
(`Residual.xu_only`): their values do not depend on which model's kinematics or dynamics
data they see.

Residuals that read their knots' dynamics data (`Residual.dynamics_fields`: the contact
forces of a cone) are shared by models with one and the same dynamics object (a gait's
support phases before and after a flight or a step), however far apart their knots lie:
`SharedForces` gathers those fields of the members' knots into one stack (a copy), the
terms of one group are evaluated on it, and their Gauss-Newton terms go to the problem's
rows of those knots by index (`L.rows`: the force residuals sum them in force space and
add them once). On the talos jump the take-off and landed phases' two cones, one
evaluation instead of two: the linearization 3 % faster, each trial's costs 1 %.

The membership (which models carry which shared term under which name) is fixed when the
problem is built; weights and `active` flags are read again at the first evaluation after
any term's changed (`CostTerm.revision`), so `set_weight` / `set_active` between solves
act as they do on unshared terms.
"""
from __future__ import annotations

import types

import numpy as np

from .activations import WeightedQuadratic
from .costs import CostTerm

__all__ = ["SharedTerms", "SharedTerm", "SharedForces"]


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
        self.revision = None  # the CostTerm.revision w was filled at
        self.Ar = np.zeros((n, nr))  # the activation's gradient and curvature times w
        self.Arr = np.zeros((n, nr))
        self.stacks = _Stacks(pdata, term.lo, term.hi, term.running)


class SharedForces:
    """Terms whose residuals read the dynamics data of their knots (`Residual.dynamics_fields`),
    carried by the same knots of models with one dynamics object: `members` (model, a, b)
    in knot order (any distance apart), `terms` [(residual, activation, names)] with
    names[i] the term's name in member i's cost sum. `knots` (n,): the problem's rows of
    the members' knots, in that order (the gathered stack's rows); `spans`: per member,
    (its slice of the n, its slice of the problem's rows)."""

    def __init__(self, members, terms):
        self.members, self.terms = list(members), list(terms)
        self.knots = np.concatenate([np.arange(a, b) for _, a, b in self.members])
        ends = np.cumsum([b - a for _, a, b in self.members])
        self.spans = [(slice(int(e) - (b - a), int(e)), slice(a, b)) for (_, a, b), e in zip(self.members, ends)]
        self.fields = tuple(dict.fromkeys(f for res, _, _ in self.terms for f in res.dynamics_fields))
        self.jacobian_fields = tuple(dict.fromkeys(f for res, _, _ in self.terms for f in res.dynamics_jacobian_fields))

    def weights(self, w: np.ndarray, names) -> np.ndarray:
        """w (n,): each member knot's weight of the term (`names` per member) times its
        model's cost scale (0 where the term is inactive)."""
        for (model, _, _), (rows, _), name in zip(self.members, self.spans, names):
            term = model.costs.terms[name]
            w[rows] = term.weight * model.cost_scale if term.active and term.weight > 0 else 0.0
        return w


class _Gathered:
    """What a shared force term's residual reads: `dynamics`, the members' dynamics-data
    fields stacked in the group's knot order (buffers of the group's own, filled by copy)."""

    def __init__(self, group: SharedForces, pdata):
        by_start = {a: d for _, a, _, d in pdata.segments}
        self.sources = [(by_start[a].kin.dynamics, rows) for (_, a, _), (rows, _) in zip(group.members, group.spans)]
        first = self.sources[0][0]
        n = len(group.knots)
        self.dynamics = types.SimpleNamespace(**{f: np.zeros((n, *getattr(first, f).shape[1:]))
                                                 for f in group.fields + group.jacobian_fields})
        self.rows = None  # (a plain kinematics' rows: the gathered knots take no per-knot references)

    def gather(self, fields) -> None:
        for f in fields:
            out = getattr(self.dynamics, f)
            for src, rows in self.sources:
                out[rows] = getattr(src, f)


class _IndexedStacks:
    """The problem's derivative stacks with the rows of a gathered stack: `rows` (n,) the
    problem's row of each, `blocks` the group's `spans` (slices, one per member). The
    shared force terms' Gauss-Newton terms are gathered in force space (`deferred`, as in
    a cost sum) and added to those rows once."""

    def __init__(self, pdata, group: SharedForces):
        self.Lx, self.Lxx, self.Lu, self.Lxu, self.Luu = pdata.Lx, pdata.Lxx, pdata.Lu, pdata.Lxu, pdata.Luu
        self.rows, self.blocks = group.knots, group.spans
        self.deferred = {}


class _ForcesData:
    def __init__(self, group: SharedForces, pdata):
        n = len(group.knots)
        self.kin = _Gathered(group, pdata)
        self.stacks = _IndexedStacks(pdata, group)
        self.terms = [(res.create_data(n), act.create_data(n, res.nr), np.zeros(n)) for res, act, _ in group.terms]
        self.revision = None  # the CostTerm.revision the terms' weights were filled at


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
        self.forces = _force_groups(problem)
        skip: dict = {}
        for term in self.terms:
            for _, name, a, _ in term.members:
                skip.setdefault(a, set()).add(name)
        for group in self.forces:
            for _, _, names in group.terms:
                for (_, a, _), name in zip(group.members, names):
                    skip.setdefault(a, set()).add(name)
        self.skip = {a: frozenset(names) for a, names in skip.items()}

    def skipped(self, start: int) -> frozenset:
        """The names of the terms of the segment starting at knot `start` (the terminal
        knot: T) that are evaluated here, not by the segment."""
        return self.skip.get(start, frozenset())

    def create_data(self, pdata) -> tuple:
        """Buffers for each shared term and force group, and views of the ProblemData
        `pdata`'s stacks."""
        return [_TermData(term, pdata) for term in self.terms], [_ForcesData(g, pdata) for g in self.forces]

    def add(self, datas, pdata, xs, us, derivatives: bool) -> None:
        """Add the shared terms' costs (and Gauss-Newton derivatives) at (xs, us) to
        pdata's stacks, which hold the segments' own already."""
        datas, force_datas = datas
        revision = CostTerm.revision  # the weights are filled again only after a weight or flag changed
        for group, d in zip(self.forces, force_datas):
            _add_forces(group, d, pdata, xs, us, derivatives, revision)
        for term, d in zip(self.terms, datas):
            lo, hi = term.lo, term.hi
            X, U = xs[lo:hi], (us[lo:hi] if term.running else None)
            if d.revision is not revision:
                term.weights(d.w)
                d.revision = revision
            w = d.w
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


def _force_groups(problem) -> list:
    """The `SharedForces` groups of a problem: the terms with a residual that reads the
    dynamics data, carried by two or more segments of one dynamics object, grouped by
    that object and the segments that carry them."""
    terms: dict = {}
    for model, a, b in problem.segments:
        for name, term in model.costs.terms.items():
            if term.residual.dynamics_fields:
                key = _key(term) + (id(model.dynamics),)
                terms.setdefault(key, (term.residual, term.activation, []))[2].append((model, name, a, b))
    groups: dict = {}
    for residual, activation, members in terms.values():
        if len(members) > 1:
            where = tuple((m, a, b) for m, _, a, b in members)
            key = (id(members[0][0].dynamics), tuple((a, b) for _, a, b in where))
            groups.setdefault(key, (where, []))[1].append((residual, activation, [n for _, n, _, _ in members]))
    return [SharedForces(where, terms) for where, terms in groups.values()]


def _add_forces(group: SharedForces, d: _ForcesData, pdata, xs, us, derivatives: bool, revision) -> None:
    """One force group's costs (and Gauss-Newton terms) at (xs, us) added to pdata (the
    terms' weights filled again unless d holds them for `revision`)."""
    kin, knots = d.kin, group.knots
    if d.revision is not revision:
        for (_, _, names), (_, _, w) in zip(group.terms, d.terms):
            group.weights(w, names)
        d.revision = revision
    kin.gather(group.fields + group.jacobian_fields if derivatives else group.fields)
    X, U = xs[knots], us[knots]
    stacks = d.stacks
    if derivatives:
        for acc in stacks.deferred.values():  # (nothing left over from an evaluation that raised)
            acc.clear()
    for (res, act, _), (rd, ad, w) in zip(group.terms, d.terms):
        if not derivatives:
            res.calc(rd, kin, X, U)
            pdata.cost[knots] += w * act.calc(ad, rd.r)
            continue
        res.calc_diff(rd, kin, X, U)
        act.calc_diff(ad, rd.r)
        pdata.cost[knots] += w * ad.a
        wc = w[:, None]
        res.add_activation_gauss_newton(rd, 1.0, ad.Ar * wc, ad.Arr * wc, stacks)
    if derivatives:
        for acc in stacks.deferred.values():
            acc.flush(stacks)
