"""Weighted sums of activated residuals: cost = sum_i w_i a_i(r_i) per knot, a_i = 1/2 |r_i|^2
unless the term was given another activation (pinddp.core.activations).

`CostSum` holds named terms that can be switched on and off and re-weighted between
solves; residual references are changed through the term's residual (e.g.
`costs["goal"].residual.translation = p`), nothing is rebuilt. Its data holds the cost
and its Gauss-Newton derivatives for a stack of knots; the dt scaling of running knots
is the action model's business (docs/design.md section 1).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import InputError, closest, names_list
from .activations import Activation, ActivationData, Quadratic
from .request import KinematicsRequest
from .residuals import Residual
from ..validation import as_float

__all__ = ["CostTerm", "CostSum", "CostData"]


@dataclasses.dataclass
class CostTerm:
    """One term w * a(r): residual r (nr,) per knot, weight w >= 0, activation a (nr,) -> scalar
    (Quadratic: a = 1/2 |r|^2). The activation is fixed when the term is added (the cost
    data holds its ActivationData); weight and active may change between solves."""

    name: str
    residual: Residual
    weight: float
    active: bool = True
    activation: Activation = dataclasses.field(default_factory=Quadratic)

    # a fresh token at every change of any term's weight or active flag: what reads them at
    # every evaluation may keep what it derived from them while the token is the same object
    # (pinddp.core.shared; an object, not a count, so that no copy from a pickle matches it)
    revision = object()

    def __setattr__(self, key, value):  # `term.weight = w` is checked like `set_weight`
        if key == "weight":
            value = _weight(value, self.name)
        elif key == "activation" and "activation" in self.__dict__:
            raise InputError(f"cost {self.name!r}: the activation is fixed when the term is added; "
                             "add a new term to use another one")
        if key in ("weight", "active"):
            CostTerm.revision = object()
        object.__setattr__(self, key, value)


def _weight(value, name) -> float:
    return as_float(value, f"cost {name!r}: weight", low=0.0)


def _activation(activation, name, residual) -> Activation:
    if activation is None:
        return Quadratic()
    if not isinstance(activation, Activation):
        raise InputError(f"cost {name!r}: activation must be an Activation (Quadratic, WeightedQuadratic, "
                         f"QuadraticBarrier, WeightedQuadraticBarrier) or None, got {type(activation).__name__}")
    if activation.nr is not None and activation.nr != residual.nr:
        raise InputError(f"cost {name!r}: the activation {type(activation).__name__} has size {activation.nr}; "
                         f"the residual ({residual.kind or type(residual).__name__}) has nr = {residual.nr}")
    return activation


class CostData:
    """cost: (N,); Lx (N, ndx); Lu (N, nu) or None (terminal); Lxx (N, ndx, ndx);
    Lxu (N, ndx, nu); Luu (N, nu, nu); residual data per term name; ActivationData (a (N,),
    Ar, Arr (N, nr)) per name of a term whose activation is not Quadratic (that path needs none).
    The cost and its derivatives are contiguous views of one buffer, `sums`, which a
    linearization clears in one call.

    deferred: accumulators, by key, of Gauss-Newton terms whose Jacobians share a factor
    (the force residuals of one dynamics: R = A df); a residual adds its term there, and
    `CostSum.calc_diff` multiplies each accumulator by its factor once, after the terms
    (`flush(data)`), so that two cones cost one product, not two."""

    def __init__(self, costs: "CostSum", N: int, terminal: bool):
        ndx, nu = costs.state.ndx, costs.nu
        shapes = [(N,), (N, ndx), (N, ndx, ndx)] + ([] if terminal else [(N, nu), (N, nu, nu), (N, ndx, nu)])
        sizes = [int(np.prod(s)) for s in shapes]
        self.sums = np.zeros(sum(sizes))
        ends = np.cumsum(sizes)
        views = [self.sums[e - n:e].reshape(s) for s, n, e in zip(shapes, sizes, ends)]
        self.cost, self.Lx, self.Lxx = views[:3]
        self.Lu, self.Luu, self.Lxu = (None, None, None) if terminal else views[3:]
        self.residuals = {t.name: t.residual.create_data(N) for t in costs.terms.values()}
        self.activations: dict[str, ActivationData] = {
            t.name: t.activation.create_data(N, t.residual.nr) for t in costs.terms.values()
            if not t.activation.is_quadratic}
        self.deferred: dict = {}


class CostSum:
    """Named cost terms over one state and control dimension nu: cost = sum_i w_i a_i(r_i)
    (times dt at a running knot). Derivatives are Gauss-Newton: Lx = sum_i w_i Rx^T Ar,
    Lxx = sum_i w_i Rx^T diag(Arr) Rx (and the u blocks), Ar (N, nr) and Arr (N, nr) the
    activation's gradient and diagonal Hessian; for Quadratic, Ar = r and Arr = 1."""

    def __init__(self, state, nu: int):
        self.state, self.nu = state, nu
        self.terms: dict[str, CostTerm] = {}

    def add(self, name: str, residual: Residual, weight: float = 1.0, active: bool = True,
            activation: Activation | None = None) -> CostTerm:
        """A term weight * activation(residual); activation None: Quadratic (1/2 |r|^2)."""
        if not isinstance(name, str) or not name:
            raise InputError(f"a cost term name must be a non-empty string, got {name!r}")
        if name in self.terms:
            raise InputError(f"a cost term named {name!r} exists already; terms: {names_list(self.terms)}")
        if not isinstance(residual, Residual):
            raise InputError(f"cost {name!r}: residual must be a Residual, got {type(residual).__name__}")
        if residual.state.nx != self.state.nx or residual.nu != self.nu:
            raise InputError(f"cost {name!r}: the residual was built for nx = {residual.state.nx}, "
                             f"nu = {residual.nu}; the cost sum has nx = {self.state.nx}, nu = {self.nu}")
        term = CostTerm(name, residual, _weight(weight, name), bool(active), _activation(activation, name, residual))
        self.terms[name] = term
        return term

    def __getitem__(self, name: str) -> CostTerm:
        if name not in self.terms:
            raise InputError(f"no cost term {name!r}{closest(name, self.terms)}; terms: {names_list(self.terms)}")
        return self.terms[name]

    def __contains__(self, name) -> bool:
        return name in self.terms

    def set_active(self, name: str, active: bool) -> None:
        self[name].active = bool(active)

    def set_weight(self, name: str, weight: float) -> None:
        self[name].weight = weight  # checked by CostTerm

    def request(self) -> KinematicsRequest:
        req = KinematicsRequest()
        for term in self.terms.values():
            req.merge(term.residual.request())
        return req

    def create_data(self, N: int, terminal: bool = False) -> CostData:
        if terminal:
            for term in self.terms.values():
                if term.residual.uses_u:
                    raise InputError(f"cost {term.name!r} ({term.residual.kind}) depends on the control: not allowed at the terminal knot")
        return CostData(self, N, terminal)

    def _active(self, skip=()):
        return [t for t in self.terms.values() if t.active and t.weight > 0 and t.name not in skip]

    def calc(self, data: CostData, kin, X, U, scale: float = 1.0, skip=()) -> np.ndarray:
        """data.cost = scale * sum_i w_i a_i(r_i) (scale: dt at a running knot); the terms
        named in `skip` left out (the problem evaluates them: pinddp.core.shared)."""
        data.cost[:] = 0.0
        for term in self._active(skip):
            rd = data.residuals[term.name]
            term.residual.calc(rd, kin, X, U)
            if term.activation.is_quadratic:
                data.cost += (0.5 * term.weight * scale) * np.vecdot(rd.r, rd.r)
            else:
                data.cost += (term.weight * scale) * term.activation.calc(data.activations[term.name], rd.r)
        return data.cost

    def calc_diff(self, data: CostData, kin, X, U, scale: float = 1.0, skip=()) -> None:
        """The cost and its Gauss-Newton derivatives, all times scale (the weights carry it:
        no pass over the stacks afterwards); `skip` as in calc."""
        data.sums[:] = 0.0  # cost, Lx, Lxx, Lu, Luu, Lxu
        for acc in data.deferred.values():  # (nothing left over from an evaluation that raised)
            acc.clear()
        for term in self._active(skip):
            rd = data.residuals[term.name]
            term.residual.calc_diff(rd, kin, X, U)
            w = term.weight * scale
            if term.activation.is_quadratic:
                data.cost += (0.5 * w) * np.vecdot(rd.r, rd.r)
                term.residual.add_gauss_newton(rd, w, data)
            else:
                ad = data.activations[term.name]
                term.activation.calc_diff(ad, rd.r)
                data.cost += w * ad.a
                term.residual.add_activation_gauss_newton(rd, w, ad.Ar, ad.Arr, data)
        for acc in data.deferred.values():  # terms gathered through a shared factor (see CostData)
            acc.flush(data)
