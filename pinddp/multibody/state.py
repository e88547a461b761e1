"""The multibody state x = (q, v) on the configuration Lie group.

`nx = nq + nv` coordinates, `ndx = 2 nv` tangent directions. Configurations combine only
through `pin.integrate` / `pin.difference` (docs/design.md section 1). Every operation accepts one
state `(nx,)` or a stack of knots `(N, nx)`; when every joint is a vector space (revolute,
prismatic: `q (+) dq = q + dq` exactly) the stack is handled with plain numpy. When every
joint is a vector space or an unbounded revolute joint (q = (cos, sin), nq 2, nv 1) the
Lie-group Jacobians of integrate / difference on the tangent space are still exactly the
identity (`tangent_identity`), and stacks of values are computed with numpy formulas that
reproduce Pinocchio's SO(2) operations. Otherwise (free flyer, spherical, planar, ...)
Pinocchio is called per knot. A floating base is a free-flyer root over such joints: its
Jacobians differ from the identity only on the root's first 6 tangent entries (`lie_nv`),
and those blocks come from a Pinocchio model of the root joint alone (`lead_model`).
"""
from __future__ import annotations

from itertools import repeat

import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..validation import as_array
from .kinematics import KinematicsData

__all__ = ["StateMultibody", "root_joint", "FREE_FLYER"]

FREE_FLYER = "JointModelFreeFlyer"  # the root joint of a floating base


def root_joint(model: pin.Model) -> str:
    """The short name of joint 1, the root under the universe (FREE_FLYER for a
    floating base), "none" for a model without joints."""
    return model.joints[1].shortname() if model.njoints > 1 else "none"


def _is_vector_space(model: pin.Model) -> bool:
    """True when integrate/difference on q are + and - (checked numerically, not by joint type)."""
    if model.nq != model.nv:
        return False
    rng = np.random.default_rng(0)
    q = pin.neutral(model) + rng.uniform(-1, 1, model.nq)
    dq = rng.uniform(-1, 1, model.nv)
    return bool(np.allclose(pin.integrate(model, q, dq), q + dq, atol=1e-12))


class _TangentIdentityLayout:
    """Where q's vector-space coordinates and unit complex numbers (cos, sin) sit.

    vq (k,) q indices of the vector-space coordinates, vv their v indices; cq, sq (m,) the
    q indices of the cos and sin entries of the unbounded revolute joints, rv their v index.
    Pinocchio's SO(2) (pin 4.0.0, liegroup/special-orthogonal.hxx), reproduced here:
    integrate rotates (c, s) by the angle w and then applies the first-order
    renormalization z *= (3 - |z|^2) / 2; difference builds dot = c0 c1 + s0 s1 and
    cross = c0 s1 - s0 c1 and returns 0 if dot > 1, +-pi if dot < -1 (sign of cross,
    + for cross >= 0), asin(cross) if 2 dot > 2 - 1e-2, else +-acos(dot).
    """

    _ASIN_BRANCH = 2.0 - 1e-2  # Pinocchio compares the trace 2 dot with this constant

    def __init__(self, vq, vv, cq, sq, rv):
        ix = lambda a: np.asarray(a, dtype=np.intp)  # noqa: E731
        self.vq, self.vv, self.cq, self.sq, self.rv = ix(vq), ix(vv), ix(cq), ix(sq), ix(rv)
        self.k, self.m = self.vq.size, self.cq.size
        # one gather brings q to [vector part | cos | sin], dq / v to [vector part | angles]
        self.perm_q = np.concatenate([self.vq, self.cq, self.sq])
        self.perm_v = np.concatenate([self.vv, self.rv])

    @classmethod
    def of(cls, model: pin.Model):
        """The layout, or None when some joint is neither nq == nv nor (nq, nv) = (2, 1)."""
        vq, vv, cq, sq, rv = [], [], [], [], []
        for j in model.joints[1:]:
            if j.nq == j.nv:
                vq.extend(range(j.idx_q, j.idx_q + j.nq))
                vv.extend(range(j.idx_v, j.idx_v + j.nv))
            elif j.nq == 2 and j.nv == 1:
                cq.append(j.idx_q)
                sq.append(j.idx_q + 1)
                rv.append(j.idx_v)
            else:
                return None
        covered_q = sorted(vq + cq + sq)
        covered_v = sorted(vv + rv)
        if covered_q != list(range(model.nq)) or covered_v != list(range(model.nv)):
            return None  # joints sharing coordinates (mimic, ...): leave it to Pinocchio
        return cls(vq, vv, cq, sq, rv)

    def integrate(self, q, dq, res):
        """res (n, nq) = q (+) dq for q (n|1, nq), dq (n|1, nv); res may alias q."""
        k, m = self.k, self.m
        Q = q[:, self.perm_q]  # copies: res may alias q
        D = dq[:, self.perm_v]
        c, s, w = Q[:, k : k + m], Q[:, k + m :], D[:, k:]
        cw, sw = np.cos(w), np.sin(w)
        c1 = cw * c
        c1 -= sw * s
        s1 = sw * c
        s1 += cw * s
        f = c1 * c1
        f += s1 * s1
        np.subtract(3.0, f, out=f)
        f /= 2.0  # first-order renormalization, as Pinocchio
        res[:, self.vq] = Q[:, :k] + D[:, :k]
        res[:, self.cq] = c1 * f
        res[:, self.sq] = s1 * f
        return res

    def difference(self, q0, q1, res):
        """res (n, nv) = q1 (-) q0 for q0, q1 (n|1, nq)."""
        k, m = self.k, self.m
        A = q0[:, self.perm_q]
        B = q1[:, self.perm_q]
        c0, s0 = A[:, k : k + m], A[:, k + m :]
        c1, s1 = B[:, k : k + m], B[:, k + m :]
        dot = c0 * c1
        dot += s0 * s1
        cross = c0 * s1
        cross -= s0 * c1
        # the acos branch; the clip only changes |dot| > 1, where Pinocchio returns 0
        # (dot > 1) or +-pi (dot < -1): acos(1) = 0 and acos(-1) = pi, signed below
        theta = np.arccos(np.minimum(np.maximum(dot, -1.0), 1.0))
        cross += 0.0  # -0.0 -> +0.0: Pinocchio takes the + sign when cross >= 0
        np.copysign(theta, cross, out=theta)
        # the asin branch: 2 dot > 2 - 1e-2 (doubling and halving are exact) and dot <= 1
        near = dot > self._ASIN_BRANCH / 2.0
        near &= dot <= 1.0
        if near.any():
            theta[near] = np.arcsin(cross[near])  # |cross| < 0.1 there
        res[:, self.vv] = B[:, :k] - A[:, :k]
        res[:, self.rv] = theta
        return res


def _tangent_identity_layout(model: pin.Model):
    """The layout of a model whose integrate / difference Jacobians are the identity and
    whose values the numpy formulas reproduce (checked numerically against Pinocchio at
    random configurations, several turns and near +-pi); None otherwise."""
    lay = _TangentIdentityLayout.of(model)
    if lay is None:
        return None
    rng = np.random.default_rng(0)
    nq, nv = model.nq, model.nv
    eye = np.eye(nv)
    for scale in (1.0, 20.0):
        q0 = pin.neutral(model) + rng.uniform(-1, 1, nq)
        ang = rng.uniform(-np.pi, np.pi, lay.cq.size)
        ang[:1] = np.pi - 1e-9  # near the branch cut
        q0[lay.cq], q0[lay.sq] = np.cos(ang), np.sin(ang)
        dq = scale * rng.uniform(-1, 1, nv)
        q1 = pin.integrate(model, q0, dq)
        mine = lay.integrate(q0[None], dq[None], np.empty((1, nq)))[0]
        if not np.allclose(mine, q1, rtol=0, atol=1e-12):
            return None
        for a, b in ((q0, q1), (q1, q0)):
            if not np.allclose(lay.difference(a[None], b[None], np.empty((1, nv)))[0],
                               pin.difference(model, a, b), rtol=0, atol=1e-12):
                return None
            for arg, sign in ((pin.ARG0, -1.0), (pin.ARG1, 1.0)):
                if not np.allclose(pin.dDifference(model, a, b, arg), sign * eye, rtol=0, atol=1e-12):
                    return None
        for arg in (pin.ARG0, pin.ARG1):
            if not np.allclose(pin.dIntegrate(model, q0, dq, arg), eye, rtol=0, atol=1e-12):
                return None
    return lay


def _lead_block(model: pin.Model):
    """(c, root model): when the integrate / difference Jacobians of `model` are the
    identity outside the first c tangent entries, which joint 1 (the root) owns, the
    root's c and a Pinocchio model of that joint alone (the same joint code: the same
    blocks); None otherwise. Checked numerically, as _tangent_identity_layout."""
    if model.njoints < 3:
        return None
    root = model.joints[1]
    if root.idx_q != 0 or root.idx_v != 0 or root.nq == root.nv:
        return None
    if any(j.nq != j.nv and (j.nq, j.nv) != (2, 1) for j in model.joints[2:]):
        return None
    lead = pin.Model()
    lead.addJoint(0, root, pin.SE3.Identity(), "root")
    c, cq = root.nv, root.nq
    rng = np.random.default_rng(1)
    for scale in (1.0, 20.0):
        q0 = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
        dq = scale * rng.uniform(-1, 1, model.nv)
        q1 = pin.integrate(model, q0, dq)
        pairs = ((pin.dIntegrate, q0, dq, dq[:c], 1.0), (pin.dDifference, q0, q1, q1[:cq], None),
                 (pin.dDifference, q1, q0, q0[:cq], None))
        for jacobian, a, b, b_lead, sign in pairs:
            for arg in (pin.ARG0, pin.ARG1):
                expected = np.diag(np.full(model.nv, sign or (-1.0 if arg == pin.ARG0 else 1.0)))
                expected[:c, :c] = jacobian(lead, a[:cq], b_lead, arg)
                if not np.allclose(jacobian(model, a, b, arg), expected, rtol=0, atol=1e-12):
                    return None
    return c, lead


def _rows(a, b, n: int):
    """The row pairs of stacks a, b (n|1, ...) broadcast to n knots (views made in C: zip,
    repeat; np.broadcast_to's set-up costs ~5 us)."""
    return zip(repeat(a[0], n) if a.shape[0] == 1 else a, repeat(b[0], n) if b.shape[0] == 1 else b)


def _array(x) -> np.ndarray:
    """x as a float array (arrays pass through: np.asarray's dispatch costs ~1 us a call)."""
    return x if type(x) is np.ndarray else np.asarray(x, dtype=float)


def _stack(x: np.ndarray) -> np.ndarray:
    """A state-level array as a stack (N, n): one row (1, n) for a vector (np.atleast_2d's
    Python set-up costs ~1.5 us)."""
    return x.reshape(1, -1) if x.ndim == 1 else x


def _per_knot(fun, model, a, b, n: int, res) -> None:
    """res[t] = fun(model, a[t], b[t]) for the knots of the broadcast stacks a, b."""
    for t, (x, y) in enumerate(_rows(a, b, n)):
        res[t] = fun(model, x, y)


# below this many knots Pinocchio per knot (0.3 us a call) beats the numpy formulas'
# fixed cost (about 20 calls); the terminal knot and short horizons
_SMALL_STACK = 16


class StateMultibody:
    """State of a Pinocchio model. Shapes: x (nx,) or (N, nx); dx (ndx,) or (N, ndx)."""

    def __init__(self, model: pin.Model):
        self.model = model
        self.nq, self.nv = model.nq, model.nv
        self.nx = self.nq + self.nv
        self.ndx = 2 * self.nv
        self.vector_space = _is_vector_space(model)
        # the tangent-space Jacobians of integrate / difference are exactly I (-I): true for
        # vector spaces and for unbounded revolute joints (SO(2)); _layout: numpy values
        self._layout = None if self.vector_space else _tangent_identity_layout(model)
        self.tangent_identity = self.vector_space or self._layout is not None
        # the Jacobians differ from the identity on the first lie_nv tangent entries only
        # (0: nowhere; a free-flyer root: 6); lead_model computes those blocks
        lead = None if self.tangent_identity else _lead_block(model)
        self.lie_nv, self.lead_model = (0, None) if self.tangent_identity else (
            (self.nv, model) if lead is None else lead)
        self.lead_nq = 0 if self.lead_model is None else self.lead_model.nq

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
        x = as_array(x, name, (self.nx,), shape_text=f"({self.nx},) = (nq + nv,)")
        if not self.vector_space and not pin.isNormalized(self.model, x[: self.nq], 1e-4):
            raise InputError(f"{name}: the configuration q = {np.round(x[: self.nq], 6).tolist()} is not on "
                             "the manifold (quaternion / continuous-joint (cos, sin) entries must have unit norm)")
        return x

    def create_kinematics(self, request, N: int) -> KinematicsData:
        """The buffers of N knots for what `request` (a KinematicsRequest) asks."""
        return KinematicsData(self.model, request, N)

    # -- configuration-level operations (stacks (N, nq) / (N, nv)) ---------------------
    def integrate_q(self, q, dq, out=None):
        """q (+) dq."""
        if self.vector_space:
            return np.add(q, dq, out=out)
        q, dq = _array(q), _array(dq)
        single = q.ndim == 1 and dq.ndim == 1
        if single and out is None:  # one Pinocchio call beats the numpy set-up for one state
            return pin.integrate(self.model, q, dq)
        q2, dq2 = _stack(q), _stack(dq)
        n = max(q2.shape[0], dq2.shape[0])  # one q or one dq broadcasts over a stack
        res = np.empty((n, self.nq)) if out is None else out.reshape(n, self.nq)
        if self._layout is not None:
            self._layout.integrate(q2, dq2, res)
        else:
            _per_knot(pin.integrate, self.model, q2, dq2, n, res)
        if out is not None:
            return out
        return res.reshape(-1) if single else res

    def difference_q(self, q0, q1, out=None):
        """q1 (-) q0, the tangent vector taking q0 to q1."""
        if self.vector_space:
            return np.subtract(q1, q0, out=out)
        q0, q1 = _array(q0), _array(q1)
        single = q0.ndim == 1 and q1.ndim == 1
        if single and out is None:
            return pin.difference(self.model, q0, q1)
        a, b = _stack(q0), _stack(q1)
        n = max(a.shape[0], b.shape[0])
        res = np.empty((n, self.nv)) if out is None else out.reshape(n, self.nv)
        if self._layout is not None and n >= _SMALL_STACK:
            return self._layout.difference(a, b, res)
        _per_knot(pin.difference, self.model, a, b, n, res)
        return res.reshape(-1) if (single and out is None) else res

    def Jintegrate_q(self, q, dq):
        """(d(q (+) dq)/dq, d(q (+) dq)/d dq), each (N, nv, nv); None when the identity."""
        if self.tangent_identity:
            return None, None
        return self._jacobian_pairs(pin.dIntegrate, q, dq)

    def Jdifference_q(self, q0, q1):
        """(d(q1 (-) q0)/dq0, d(q1 (-) q0)/dq1), each (N, nv, nv); None when -I / I."""
        if self.tangent_identity:
            return None, None
        return self._jacobian_pairs(pin.dDifference, q0, q1)

    def Jintegrate_lead(self, q, dq):
        """The blocks (N, c, c) of d(q (+) dq)/dq and d(q (+) dq)/d dq on the first
        c = lie_nv tangent entries; elsewhere both are the identity. None when c = 0."""
        if not self.lie_nv:
            return None, None
        return self._jacobian_pairs(pin.dIntegrate, q[..., :self.lead_nq], dq[..., :self.lie_nv],
                                    self.lead_model)

    def _jacobian_pairs(self, jacobian, a, b, model=None):
        """jacobian(model, a[t], b[t], ARG0 / ARG1) for every knot of the broadcast stacks
        (one call per knot: without an argument Pinocchio returns both)."""
        a, b = _stack(_array(a)), _stack(_array(b))
        n = max(a.shape[0], b.shape[0])
        model = model or self.model
        J = np.empty((2, n, model.nv, model.nv))
        for t, (x, y) in enumerate(_rows(a, b, n)):
            J[:, t] = jacobian(model, x, y)
        return J[0], J[1]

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
