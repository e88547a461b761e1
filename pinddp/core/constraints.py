"""Hard constraints g(x, u) >= 0 (inequalities) or h(x, u) = 0 (equalities), batched over knots:
the Constraint base and the constraints built on residuals or user functions.

A constraint model is like a residual: `create_data(N)` allocates, `calc(data, ad, X, U)`
fills `data.g` (N, nc) and `calc_diff` also the analytic Jacobians `data.Gx` (N, nc, ndx)
(tangent space: [d/dq, d/dv]) and `data.Gu` (N, nc, nu). `ad` is the knot's ActionData,
whose `kin` holds the frames requested through `request()` and whose `dyn` holds the
inverse-dynamics torques. `U=None` marks the terminal knot. The solvers never see these
models directly: `pinddp.solvers.al.AugmentedLagrangian` turns them into a penalty on the cost.

Here: `ResidualEquality`: h = r(x, u) for any residual (terminal frame
translation/placement); `PythonConstraint`: user functions g(x, u) and their Jacobians,
per knot. The multibody constraints are in pinddp.multibody.limits (`JointPositionLimits`,
`JointVelocityLimits`, `TorqueLimits`, `FrameBox`) and pinddp.multibody.obstacles
(`ObstacleAvoidance`, `FrameSpheresObstacle`); pinddp.tasks.constraints parses the
[[constraint]] task-file tables into them.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from .request import KinematicsRequest

__all__ = [
    "Constraint", "ConstraintData", "ResidualConstraint", "ResidualEquality", "PythonConstraint",
    "violation", "start_infeasibility",
]


def violation(constraint, g) -> np.ndarray:
    """Per-entry violation of g (N, nc): |h| for equalities, max(0, -g) for inequalities.
    A NaN entry (a constraint that could not be evaluated) is an infinite violation: the
    largest violation then reports it as non-finite, never as 0 (max(0.0, nan) is 0.0)."""
    v = np.abs(g) if constraint.equality else np.maximum(-g, 0.0)
    nan = np.isnan(v)
    if nan.any():
        v[nan] = np.inf
    return v


def start_infeasibility(problem, tol: float = 1e-6) -> str:
    """Why no solve can satisfy problem's constraints, known before solving, or "":
    the first inequality of knot 0 that depends on the state only (joint limits, obstacles,
    frame boxes) and that x0 violates by more than tol. x0 is fixed, so such a violation
    stays whatever the controls (a solve would only find it out after its AL rounds)."""
    model = problem.running_models[0]
    hard = [(i, c) for i, c in enumerate(model.constraints) if not (c.equality or c.uses_u)]
    if not hard:
        return ""
    X, U = np.asarray(problem.x0, dtype=float)[None, :], np.zeros((1, model.nu))
    ad = model.create_data(1)
    model.calc(ad, X, U)  # the kinematics the constraints read
    for i, c in hard:
        c.calc(ad.constraints[i], ad, X, U)
        g = ad.constraints[i].g[0]
        if g.size and not np.nanmin(g) >= -tol:
            row = int(np.argmin(np.where(np.isnan(g), -np.inf, g)))
            return (f"constraint {c.name!r} cannot hold at the start state x0, which is fixed (no solve can "
                    f"satisfy it): {c.describe(row, float(g[row]))}")
    return ""


class ConstraintData:
    """g: (N, nc); Gx: (N, nc, ndx) or None (no state dependence); Gu: (N, nc, nu) or None."""

    def __init__(self, c: "Constraint", N: int):
        self.g = np.zeros((N, c.nc))
        self.Gx = np.zeros((N, c.nc, c.state.ndx)) if c.uses_x else None
        self.Gu = np.zeros((N, c.nc, c.nu)) if c.uses_u else None


class Constraint:
    """Base. Subclasses set nc, equality, uses_x, uses_u and fill g (and Gx, Gu)."""

    kind = ""
    equality = False
    uses_x = True
    uses_u = False

    def __init__(self, state, nu: int, nc: int, name: str | None = None):
        self.state, self.nu, self.nc = state, int(nu), int(nc)
        self.name = name or self.kind

    def request(self) -> KinematicsRequest:
        return KinematicsRequest()

    def create_data(self, N: int) -> ConstraintData:
        return ConstraintData(self, N)

    def calc(self, data, ad, X, U=None):  # pragma: no cover - interface
        raise NotImplementedError

    def calc_diff(self, data, ad, X, U=None):  # pragma: no cover - interface
        raise NotImplementedError

    def describe(self, row: int, g: float) -> str:
        """What a violated value g of row `row` means, for messages (subclasses name the
        joint, geometry, ... and the amount)."""
        return f"row {row} has g = {g:.6g}, {'|g|' if self.equality else '-g'} = {abs(g):.3g} too large"

    def __repr__(self):
        return f"{type(self).__name__}({self.name!r}, nc={self.nc})"


class ResidualConstraint(Constraint):
    """Base of the constraints on a residual's values: the residual is evaluated into
    `data.res` (its ResidualData) and the constraint rows are made from it."""

    def __init__(self, residual, nc: int, name=None):
        super().__init__(residual.state, residual.nu, nc, name)
        self.residual = residual
        self.uses_x = residual.uses_q or residual.uses_v
        self.uses_u = residual.uses_u

    def request(self):
        return self.residual.request()

    def create_data(self, N):
        d = super().create_data(N)
        d.res = self.residual.create_data(N)
        return d


class ResidualEquality(ResidualConstraint):
    """h(x, u) = r(x, u) = 0 for a residual (pinddp.multibody.residuals), e.g. a terminal frame
    translation (`FrameTranslationResidual`) or placement (`FramePlacementResidual`)."""

    equality = True

    def __init__(self, residual, name=None, kind=None):
        self.kind = kind or f"{residual.kind}_equality"
        super().__init__(residual, residual.nr, name)

    def calc(self, data, ad, X, U=None):
        self.residual.calc(data.res, ad.kin, X, U)
        data.g[:] = data.res.r

    def calc_diff(self, data, ad, X, U=None):
        rd = data.res
        self.residual.calc_diff(rd, ad.kin, X, U)
        data.g[:] = rd.r
        nv = self.state.nv
        if data.Gx is not None:
            data.Gx[:] = 0.0
            if rd.Rq is not None:
                data.Gx[:, :, :nv] = rd.Rq
            if rd.Rv is not None:
                data.Gx[:, :, nv:] = rd.Rv
        if data.Gu is not None:
            data.Gu[:] = rd.Ru


class PythonConstraint(Constraint):
    """A user constraint, evaluated knot by knot.

    fn(x, u) -> (nc,) values (u is None at the terminal knot); jac(x, u) -> (Gx (nc, ndx),
    Gu (nc, nu) or None) on the tangent space (perturb q through pin.integrate);
    equality: h = fn = 0, else g = fn >= 0."""

    kind = "python"

    def __init__(self, state, nu, nc, fn, jac, equality=False, uses_u=False, name=None):
        super().__init__(state, nu, nc, name or "python")
        if not callable(fn) or not callable(jac):
            raise InputError("PythonConstraint needs callables fn(x, u) and jac(x, u)")
        self.fn, self.jac = fn, jac
        self.equality, self.uses_u = bool(equality), bool(uses_u)

    def _u(self, U, t):
        return None if U is None else U[t]

    def calc(self, data, ad, X, U=None):
        for t in range(X.shape[0]):
            data.g[t] = np.asarray(self.fn(X[t], self._u(U, t)), float).reshape(self.nc)

    def calc_diff(self, data, ad, X, U=None):
        for t in range(X.shape[0]):
            u = self._u(U, t)
            data.g[t] = np.asarray(self.fn(X[t], u), float).reshape(self.nc)
            Gx, Gu = self.jac(X[t], u)
            data.Gx[t] = np.asarray(Gx, float).reshape(self.nc, self.state.ndx)
            if data.Gu is not None and u is not None:
                data.Gu[t] = np.asarray(Gu, float).reshape(self.nc, self.nu)
