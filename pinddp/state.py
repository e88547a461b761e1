"""The multibody state x = (q, v) on the configuration Lie group.

`nx = nq + nv` coordinates, `ndx = 2 nv` tangent directions. Configurations combine only
through `pin.integrate` / `pin.difference` (DESIGN section 1). Every operation accepts one
state `(nx,)` or a stack of knots `(N, nx)`; when every joint is a vector space (revolute,
prismatic: `q (+) dq = q + dq` exactly) the stack is handled with plain numpy, otherwise
Pinocchio is called per knot.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from .errors import InputError

__all__ = ["StateMultibody"]


def _is_vector_space(model: pin.Model) -> bool:
    """True when integrate/difference on q are + and - (checked numerically, not by joint type)."""
    if model.nq != model.nv:
        return False
    rng = np.random.default_rng(0)
    q = pin.neutral(model) + rng.uniform(-1, 1, model.nq)
    dq = rng.uniform(-1, 1, model.nv)
    return bool(np.allclose(pin.integrate(model, q, dq), q + dq, atol=1e-12))


class StateMultibody:
    """State of a Pinocchio model. Shapes: x (nx,) or (N, nx); dx (ndx,) or (N, ndx)."""

    def __init__(self, model: pin.Model):
        self.model = model
        self.nq, self.nv = model.nq, model.nv
        self.nx = self.nq + self.nv
        self.ndx = 2 * self.nv
        self.vector_space = _is_vector_space(model)

    # -- construction ---------------------------------------------------------------
    def zero(self) -> np.ndarray:
        """Neutral configuration, zero velocity."""
        return np.concatenate([pin.neutral(self.model), np.zeros(self.nv)])

    def rand(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """A random state: random in-limit configuration (finite limits), velocity N(0, 1)."""
        rng = rng or np.random.default_rng()
        lo = np.where(np.isfinite(self.model.lowerPositionLimit), self.model.lowerPositionLimit, -np.pi)
        hi = np.where(np.isfinite(self.model.upperPositionLimit), self.model.upperPositionLimit, np.pi)
        q = pin.randomConfiguration(self.model, np.maximum(lo, -10), np.minimum(hi, 10))
        pin.normalize(self.model, q)  # with explicit bounds the unit complex / quaternion parts may not be
        return np.concatenate([q, rng.standard_normal(self.nv)])

    def check(self, x, name: str = "x") -> np.ndarray:
        """x as a float array of shape (nx,), finite, q on the configuration manifold
        (unit quaternions / unit complex numbers); InputError otherwise."""
        from .validation import as_array

        x = as_array(x, name, (self.nx,), shape_text=f"({self.nx},) = (nq + nv,)")
        if not self.vector_space and not pin.isNormalized(self.model, x[: self.nq], 1e-4):
            raise InputError(f"{name}: the configuration q = {np.round(x[: self.nq], 6).tolist()} is not on "
                             "the manifold (quaternion / continuous-joint (cos, sin) entries must have unit norm)")
        return x

    # -- configuration-level operations (stacks (N, nq) / (N, nv)) ---------------------
    def integrate_q(self, q, dq, out=None):
        """q (+) dq."""
        if self.vector_space:
            return np.add(q, dq, out=out)
        q2, dq2 = np.atleast_2d(q), np.atleast_2d(dq)
        n = max(q2.shape[0], dq2.shape[0])  # one q or one dq broadcasts over a stack
        q2 = np.broadcast_to(q2, (n, self.nq))
        dq2 = np.broadcast_to(dq2, (n, self.nv))
        res = np.empty((n, self.nq)) if out is None else out.reshape(n, self.nq)
        for t in range(n):
            res[t] = pin.integrate(self.model, q2[t], dq2[t])
        if out is not None:
            return out
        return res.reshape(-1) if (np.ndim(q) == 1 and np.ndim(dq) == 1) else res

    def difference_q(self, q0, q1, out=None):
        """q1 (-) q0, the tangent vector taking q0 to q1."""
        if self.vector_space:
            return np.subtract(q1, q0, out=out)
        a, b = np.atleast_2d(q0), np.atleast_2d(q1)
        n = max(a.shape[0], b.shape[0])
        a = np.broadcast_to(a, (n, self.nq))
        b = np.broadcast_to(b, (n, self.nq))
        res = np.empty((n, self.nv)) if out is None else out.reshape(n, self.nv)
        for t in range(n):
            res[t] = pin.difference(self.model, a[t], b[t])
        return res.reshape(-1) if (np.ndim(q0) == 1 and np.ndim(q1) == 1 and out is None) else res

    def Jintegrate_q(self, q, dq):
        """(d(q (+) dq)/dq, d(q (+) dq)/d dq), each (N, nv, nv); None when the identity."""
        if self.vector_space:
            return None, None
        q2, dq2 = np.atleast_2d(q), np.atleast_2d(dq)
        n = q2.shape[0]
        J0 = np.empty((n, self.nv, self.nv))
        J1 = np.empty((n, self.nv, self.nv))
        for t in range(n):
            J0[t] = pin.dIntegrate(self.model, q2[t], dq2[t], pin.ARG0)
            J1[t] = pin.dIntegrate(self.model, q2[t], dq2[t], pin.ARG1)
        return J0, J1

    def Jdifference_q(self, q0, q1):
        """(d(q1 (-) q0)/dq0, d(q1 (-) q0)/dq1), each (N, nv, nv); None when -I / I."""
        if self.vector_space:
            return None, None
        a, b = np.atleast_2d(q0), np.atleast_2d(q1)
        n = max(a.shape[0], b.shape[0])
        a = np.broadcast_to(a, (n, self.nq))
        b = np.broadcast_to(b, (n, self.nq))
        J0 = np.empty((n, self.nv, self.nv))
        J1 = np.empty((n, self.nv, self.nv))
        for t in range(n):
            J0[t] = pin.dDifference(self.model, a[t], b[t], pin.ARG0)
            J1[t] = pin.dDifference(self.model, a[t], b[t], pin.ARG1)
        return J0, J1

    # -- state-level operations ------------------------------------------------------
    def diff(self, x0, x1):
        """x1 (-) x0: (..., ndx)."""
        x0, x1 = np.asarray(x0, float), np.asarray(x1, float)
        nq = self.nq
        dq = self.difference_q(x0[..., :nq], x1[..., :nq])
        dv = x1[..., nq:] - x0[..., nq:]
        return np.concatenate([np.reshape(dq, dv.shape), dv], axis=-1)

    def integrate(self, x, dx):
        """x (+) dx: (..., nx)."""
        x, dx = np.asarray(x, float), np.asarray(dx, float)
        nq, nv = self.nq, self.nv
        q = self.integrate_q(x[..., :nq], dx[..., :nv])
        v = x[..., nq:] + dx[..., nv:]
        return np.concatenate([np.reshape(q, v.shape[:-1] + (nq,)), v], axis=-1)

    def Jdiff(self, x0, x1):
        """(d(x1 (-) x0)/dx0, d(x1 (-) x0)/dx1), each (N, ndx, ndx) (or (ndx, ndx) for one state)."""
        x0, x1 = np.atleast_2d(x0), np.atleast_2d(x1)
        n, nv = max(x0.shape[0], x1.shape[0]), self.nv
        A = np.zeros((n, self.ndx, self.ndx))
        B = np.zeros((n, self.ndx, self.ndx))
        J0, J1 = self.Jdifference_q(x0[:, : self.nq], x1[:, : self.nq])
        A[:, :nv, :nv] = -np.eye(nv) if J0 is None else J0
        B[:, :nv, :nv] = np.eye(nv) if J1 is None else J1
        A[:, nv:, nv:] = -np.eye(nv)
        B[:, nv:, nv:] = np.eye(nv)
        return A, B

    def Jintegrate(self, x, dx):
        """(d(x (+) dx)/dx, d(x (+) dx)/d dx), each (N, ndx, ndx)."""
        x, dx = np.atleast_2d(x), np.atleast_2d(dx)
        n, nv = x.shape[0], self.nv
        A = np.zeros((n, self.ndx, self.ndx))
        B = np.zeros((n, self.ndx, self.ndx))
        J0, J1 = self.Jintegrate_q(x[:, : self.nq], dx[:, :nv])
        A[:, :nv, :nv] = np.eye(nv) if J0 is None else J0
        B[:, :nv, :nv] = np.eye(nv) if J1 is None else J1
        A[:, nv:, nv:] = np.eye(nv)
        B[:, nv:, nv:] = np.eye(nv)
        return A, B
