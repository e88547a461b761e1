"""Weighted sums of squared residuals: cost = sum_i w_i * 0.5 * ||r_i||^2 per knot.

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
from ..multibody.kinematics import KinematicsRequest
from .residuals import Residual
from ..validation import as_float

__all__ = ["CostTerm", "CostSum", "CostData"]


@dataclasses.dataclass
class CostTerm:
    name: str
    residual: Residual
    weight: float
    active: bool = True

    def __setattr__(self, key, value):  # `term.weight = w` is checked like `set_weight`
        if key == "weight":
            value = _weight(value, self.name)
        object.__setattr__(self, key, value)


def _weight(value, name) -> float:
    return as_float(value, f"cost {name!r}: weight", low=0.0)


class CostData:
    """cost: (N,); Lx (N, ndx); Lu (N, nu) or None (terminal); Lxx (N, ndx, ndx);
    Lxu (N, ndx, nu); Luu (N, nu, nu); residual data per term name."""

    def __init__(self, costs: "CostSum", N: int, terminal: bool):
        ndx, nu = costs.state.ndx, costs.nu
        self.cost = np.zeros(N)
        self.Lx = np.zeros((N, ndx))
        self.Lxx = np.zeros((N, ndx, ndx))
        self.Lu = None if terminal else np.zeros((N, nu))
        self.Luu = None if terminal else np.zeros((N, nu, nu))
        self.Lxu = None if terminal else np.zeros((N, ndx, nu))
        self.residuals = {t.name: t.residual.create_data(N) for t in costs.terms.values()}


class CostSum:
    """Named cost terms over one state and control dimension nu."""

    def __init__(self, state, nu: int):
        self.state, self.nu = state, nu
        self.terms: dict[str, CostTerm] = {}

    def add(self, name: str, residual: Residual, weight: float = 1.0, active: bool = True) -> CostTerm:
        if not isinstance(name, str) or not name:
            raise InputError(f"a cost term name must be a non-empty string, got {name!r}")
        if name in self.terms:
            raise InputError(f"a cost term named {name!r} exists already; terms: {names_list(self.terms)}")
        if not isinstance(residual, Residual):
            raise InputError(f"cost {name!r}: residual must be a Residual, got {type(residual).__name__}")
        if residual.state.nx != self.state.nx or residual.nu != self.nu:
            raise InputError(f"cost {name!r}: the residual was built for nx = {residual.state.nx}, "
                             f"nu = {residual.nu}; the cost sum has nx = {self.state.nx}, nu = {self.nu}")
        term = CostTerm(name, residual, _weight(weight, name), bool(active))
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

    def _active(self):
        return [t for t in self.terms.values() if t.active and t.weight > 0]

    def calc(self, data: CostData, kin, X, U, scale: float = 1.0) -> np.ndarray:
        """data.cost = scale * sum_i w_i |r_i|^2 / 2 (scale: dt at a running knot)."""
        data.cost[:] = 0.0
        for term in self._active():
            rd = data.residuals[term.name]
            term.residual.calc(rd, kin, X, U)
            data.cost += (0.5 * term.weight * scale) * np.einsum("nr,nr->n", rd.r, rd.r)
        return data.cost

    def calc_diff(self, data: CostData, kin, X, U, scale: float = 1.0) -> None:
        """The cost and its Gauss-Newton derivatives, all times scale (the weights carry it:
        no pass over the stacks afterwards)."""
        data.cost[:] = 0.0
        data.Lx[:] = 0.0
        data.Lxx[:] = 0.0
        if data.Lu is not None:
            data.Lu[:] = 0.0
            data.Luu[:] = 0.0
            data.Lxu[:] = 0.0
        for term in self._active():
            rd = data.residuals[term.name]
            term.residual.calc_diff(rd, kin, X, U)
            w = term.weight * scale
            data.cost += (0.5 * w) * np.einsum("nr,nr->n", rd.r, rd.r)
            term.residual.add_gauss_newton(rd, w, data)
