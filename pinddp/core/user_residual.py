"""A user-written residual r(x, u): Python functions for its value and, optionally, its
Jacobians, the way Crocoddyl users write a custom cost (docs/design.md section 1).

    def value(x, u):                   # x (nx,), u (nu,) or None -> (nr,)
        return np.array([np.sin(x[0]), 1 - np.cos(x[0]), x[2]])
    def jacobian(x, u):                # -> (Rx (nr, ndx), Ru (nr, nu) or None)
        ...
    r = PythonResidual(state, nu, 3, value, jacobian, name="pendulum")
    r.check_jacobians()                # InputError naming the worst entry if jacobian is wrong
    costs.add("goal", r, 1.0)

Jacobians are on the tangent space, Rx = [dr/dq, dr/dv] with dr/dq the derivative along
q (+) dq (`state.integrate`). Without `jacobian`, central finite differences on the
manifold give them (2 (ndx + nu) more evaluations per knot). `batched=True`: value(X, U)
-> (N, nr) and jacobian(X, U) -> ((N, nr, ndx), (N, nr, nu) or None) for a stack of
knots instead (U None at a terminal knot). `check=True` compares the Jacobians with
finite differences at every `calc_diff` (a debugging aid: slow). Needs only the state's
nx, ndx, nv and integrate(X, dX): nothing here calls Pinocchio.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..validation import as_array, as_float, as_int
from .residuals import Residual

__all__ = ["PythonResidual", "FD_STEP"]

FD_STEP = 6e-6  # central differences: ~ cbrt(machine epsilon) balances truncation and rounding


class PythonResidual(Residual):
    """r(x, u) (nr,) from user functions; see the module docstring for the signatures.
    uses_u: whether r depends on u (then Ru is filled; refused at a terminal knot)."""

    kind = "python"
    uses_q = uses_v = True

    def __init__(self, state, nu: int, nr: int, value, jacobian=None, *, uses_u: bool = False,
                 batched: bool = False, check: bool = False, tol: float = 1e-5, name: str | None = None):
        super().__init__(state, as_int(nu, "PythonResidual nu", low=0), as_int(nr, "PythonResidual nr", low=1))
        self.name = name or "python"
        if not callable(value):
            raise InputError(f"residual {self.name!r}: value must be a callable value(x, u) -> (nr,), "
                             f"got {type(value).__name__}")
        if jacobian is not None and not callable(jacobian):
            raise InputError(f"residual {self.name!r}: jacobian must be a callable jacobian(x, u) -> "
                             f"(Rx, Ru) or None (finite differences), got {type(jacobian).__name__}")
        self.value, self.jacobian = value, jacobian
        self.uses_u, self.batched, self.check = bool(uses_u), bool(batched), bool(check)
        self.tol = as_float(tol, f"residual {self.name!r}: tol", low=0.0, low_open=True)

    def __repr__(self):
        return f"PythonResidual({self.name!r}, nr={self.nr})"

    # -- evaluation -------------------------------------------------------------------
    def values(self, X, U=None) -> np.ndarray:
        """r for a stack: X (N, nx), U (N, nu) or None -> (N, nr)."""
        N = X.shape[0]
        U = U if self.uses_u else None
        if self.batched:
            return self._shaped(self.value(X, U), (N, self.nr), "value(X, U)")
        R = np.empty((N, self.nr))
        for t in range(N):
            R[t] = self._shaped(self.value(X[t], None if U is None else U[t]), (self.nr,), "value(x, u)")
        return R

    def jacobians(self, X, U=None):
        """(Rx (N, nr, ndx), Ru (N, nr, nu) or None): the user's, or finite differences."""
        if self.jacobian is None:
            return self.fd_jacobians(X, U)
        N, nr, ndx = X.shape[0], self.nr, self.state.ndx
        U = U if self.uses_u else None
        want_u = U is not None
        if self.batched:
            Rx, Ru = self._pair(self.jacobian(X, U), "jacobian(X, U)")
            return (self._shaped(Rx, (N, nr, ndx), "jacobian(X, U)'s Rx"),
                    self._shaped(Ru, (N, nr, self.nu), "jacobian(X, U)'s Ru") if want_u else None)
        Rx = np.empty((N, nr, ndx))
        Ru = np.empty((N, nr, self.nu)) if want_u else None
        for t in range(N):
            jx, ju = self._pair(self.jacobian(X[t], U[t] if want_u else None), "jacobian(x, u)")
            Rx[t] = self._shaped(jx, (nr, ndx), "jacobian(x, u)'s Rx")
            if want_u:
                Ru[t] = self._shaped(ju, (nr, self.nu), "jacobian(x, u)'s Ru")
        return Rx, Ru

    def fd_jacobians(self, X, U=None, step: float = FD_STEP):
        """Central finite differences of `values`: x along X (+) h e_k (state.integrate),
        u along U + h e_k. (Rx (N, nr, ndx), Ru (N, nr, nu) or None)."""
        N, ndx = X.shape[0], self.state.ndx
        U = U if self.uses_u else None
        Rx = np.empty((N, self.nr, ndx))
        dX = np.zeros((N, ndx))
        for k in range(ndx):
            dX[:, k] = step
            plus = self.values(self.state.integrate(X, dX), U)
            minus = self.values(self.state.integrate(X, -dX), U)
            Rx[:, :, k] = (plus - minus) / (2 * step)
            dX[:, k] = 0.0
        if U is None:
            return Rx, None
        Ru = np.empty((N, self.nr, self.nu))
        for k in range(self.nu):
            dU = np.zeros_like(U)
            dU[:, k] = step
            Ru[:, :, k] = (self.values(X, U + dU) - self.values(X, U - dU)) / (2 * step)
        return Rx, Ru

    # -- the Residual interface -------------------------------------------------------
    def calc(self, data, kin, X, U):
        data.r[:] = self.values(X, U)

    def calc_diff(self, data, kin, X, U):
        data.r[:] = self.values(X, U)
        Rx, Ru = self.jacobians(X, U)
        if self.check and self.jacobian is not None:
            self.compare(X, U, Rx, Ru)
        nv = self.nv
        data.Rq[:] = Rx[:, :, :nv]
        data.Rv[:] = Rx[:, :, nv:]
        if data.Ru is not None:
            if Ru is None:
                data.Ru[:] = 0.0
            else:
                data.Ru[:] = Ru

    # -- checks -----------------------------------------------------------------------
    def check_jacobians(self, X=None, U=None, tol: float | None = None, n: int = 4, seed: int = 0) -> float:
        """Compare the user's Jacobians with central finite differences at states X (nx,)
        or (N, nx) and controls U (default: n random states, `state.rand` (+) N(0, 1), and
        N(0, 1) controls).
        Returns the largest error |J - J_fd| / (1 + |J_fd|); InputError naming the residual
        and the worst entry when it exceeds tol (default: the residual's tol)."""
        if self.jacobian is None:
            raise InputError(f"residual {self.name!r} has no user jacobian to check (it uses finite differences)")
        rng = np.random.default_rng(seed)
        if X is None:  # q moved off state.rand's (limits'-box) draws too: URDFs without limits give 0
            X = np.array([self.state.rand(rng) for _ in range(as_int(n, "n", low=1))])
            X = self.state.integrate(X, rng.standard_normal((X.shape[0], self.state.ndx)))
        X = np.atleast_2d(as_array(X, f"residual {self.name!r}: X"))
        if X.shape[1] != self.state.nx:
            raise InputError(f"residual {self.name!r}: X must have nx = {self.state.nx} columns, got {X.shape}")
        if U is None and self.uses_u:
            U = rng.standard_normal((X.shape[0], self.nu))
        if U is not None:
            U = np.atleast_2d(as_array(U, f"residual {self.name!r}: U"))
            if U.shape != (X.shape[0], self.nu):
                raise InputError(f"residual {self.name!r}: U must have shape ({X.shape[0]}, {self.nu}), got {U.shape}")
        Rx, Ru = self.jacobians(X, U)
        return self.compare(X, U, Rx, Ru, tol)

    def compare(self, X, U, Rx, Ru, tol: float | None = None) -> float:
        """The largest error of (Rx, Ru) against finite differences (see check_jacobians)."""
        tol = self.tol if tol is None else as_float(tol, "tol", low=0.0, low_open=True)
        fx, fu = self.fd_jacobians(X, U)
        worst = (0.0, None)
        for label, J, F in (("Rx", Rx, fx), ("Ru", Ru, fu)):
            if F is None:
                continue
            err = np.abs(J - F) / (1.0 + np.abs(F))
            err[np.isnan(err)] = np.inf
            idx = np.unravel_index(int(np.argmax(err)), err.shape)
            if err[idx] > worst[0] or worst[1] is None:
                worst = (float(err[idx]), (label, idx, float(J[idx]), float(F[idx])))
        error, where = worst
        if where is not None and error > tol:
            label, (t, i, j), given, fd = where
            raise InputError(f"residual {self.name!r}: the jacobian's {label}[{i}, {j}] = {given:.6g} at knot {t} "
                             f"(x = {np.round(X[t], 4).tolist()}), finite differences give {fd:.6g} "
                             f"(error {error:.2g} > tol {tol:g})")
        return error

    def _pair(self, out, what):
        if isinstance(out, tuple) and len(out) == 2:
            return out
        if isinstance(out, tuple):
            raise InputError(f"residual {self.name!r}: {what} must return (Rx, Ru) or Rx, got a tuple of {len(out)}")
        return out, None

    def _shaped(self, value, shape, what) -> np.ndarray:
        if value is None:
            raise InputError(f"residual {self.name!r}: {what} returned None; expected shape {shape}"
                             + (" (the residual depends on u: uses_u=True)" if "Ru" in what else ""))
        a = np.asarray(value, dtype=float)
        if a.shape != shape:
            raise InputError(f"residual {self.name!r}: {what} returned shape {a.shape}; expected {shape}")
        return a
