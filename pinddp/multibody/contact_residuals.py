"""Residuals of legged-robot problems: centre of mass, contact forces, friction and wrench
cones (Crocoddyl's ResidualModelCoMPosition, ResidualModelContactForce,
ResidualModelContactFrictionCone, ResidualModelContactWrenchCone), over a stack of knots.

Force residuals read the forces of their knot's dynamics (`kin.dynamics`: the data of a
`ContactDynamics` or `ImpulseDynamics`, pinddp.multibody.contacts / impulses): f (N, nc)
in world axes, df_dx (N, nc, ndx), df_du (N, nc, nu). They are built for one dynamics
model and one of its contacts (by name) and depend on the control (df_du; zero at an
impulse knot), so a terminal knot cannot carry them: Crocoddyl's cones contribute 0 there.

A cone residual is r = A f with bounds `lower` <= r <= `upper` (the inequality holds inside
the cone); give them to a QuadraticBarrier activation (the gaits' soft cone) or to a
bounded constraint (a hard cone).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..core.constraints import ResidualConstraint
from ..core.linalg import matvec
from ..core.residuals import Residual, ResidualData
from ..errors import InputError
from ..validation import as_float, as_int, as_rotation, as_vector
from .contacts import ContactDynamics
from .residuals import as_point_reference, knot_reference

__all__ = ["CoMPositionResidual", "ContactForceResidual", "FrictionConeResidual", "WrenchConeResidual",
           "friction_cone", "wrench_cone", "ResidualBounds"]


class CoMPositionResidual(Residual):
    """r = c(q) - c_ref (3, world) the whole-body centre of mass; Rq = its Jacobian (3, nv).
    Evaluated from q with a Pinocchio data of its own (pin.centerOfMass, jacobianCenterOfMass).
    reference: c_ref (3,) or per-knot (N, 3) [m], row i for knot i of the model's segment
    (pinddp.multibody.residuals' docstring)."""

    kind = "com_position"
    uses_q = True

    def __init__(self, state, nu: int, reference=(0, 0, 0)):
        super().__init__(state, nu, 3)
        self.reference = reference

    @property
    def reference(self) -> np.ndarray:
        return self._reference

    @reference.setter
    def reference(self, value) -> None:
        self._reference = as_point_reference(value, "centre-of-mass reference")

    def create_data(self, N):
        data = super().create_data(N)
        data.pin = self.state.model.createData()
        return data

    def calc(self, data, kin, X, U):
        model, pd, nq = self.state.model, data.pin, self.state.nq
        for t in range(X.shape[0]):
            data.r[t] = pin.centerOfMass(model, pd, X[t, :nq])
        data.r -= knot_reference(self._reference, kin, X.shape[0], self)

    def calc_diff(self, data, kin, X, U):
        model, pd, nq = self.state.model, data.pin, self.state.nq
        for t in range(X.shape[0]):
            data.Rq[t] = pin.jacobianCenterOfMass(model, pd, X[t, :nq])
            data.r[t] = pd.com[0]
        data.r -= knot_reference(self._reference, kin, X.shape[0], self)


class ContactForceResidual(Residual):
    """r = A f_c - b for the force f_c of contact `contact` (by name) of `dynamics`
    (a ContactDynamics or ImpulseDynamics); the base r = f_c - f_ref (A = I). Rows: nr."""

    kind = "contact_force"
    uses_q = uses_v = uses_u = True
    dynamics_fields, dynamics_jacobian_fields = ("f",), ("df",)

    def __init__(self, state, nu: int, dynamics, contact: str, reference=None, rows=None):
        if not isinstance(dynamics, ContactDynamics):
            raise InputError(f"a force residual needs a ContactDynamics or ImpulseDynamics, got {type(dynamics).__name__}")
        if dynamics.state is not state or dynamics.nu != nu:
            raise InputError("the force residual's dynamics were built for another state or control dimension")
        self.dynamics = dynamics
        self.contact = contact
        self.cols = dynamics.contact_slice(contact)
        nc = self.cols.stop - self.cols.start
        self.A = np.eye(nc) if rows is None else np.array(rows, dtype=float)
        self.A.flags.writeable = False
        # the outer products of A's rows (nr, nc * nc): A^T diag(c) A = (c @ AA) for each knot
        self.AA = np.einsum("ri,rj->rij", self.A, self.A).reshape(self.A.shape[0], nc * nc)
        self.AA.flags.writeable = False
        super().__init__(state, nu, self.A.shape[0])
        self.reference = np.zeros(nc) if reference is None else reference

    @property
    def reference(self) -> np.ndarray:
        """The reference force f_ref (nc,) [N; N m]."""
        return self._reference

    @reference.setter
    def reference(self, value) -> None:
        nc = self.cols.stop - self.cols.start
        self._reference = as_vector(value, f"contact {self.contact!r}: force reference", nc)
        self._offset = self.A @ self._reference

    def _dynamics(self, kin):
        dyn = getattr(kin, "dynamics", None)
        if dyn is None or getattr(dyn, "f", None) is None or dyn.f.shape[1] != self.dynamics.nc:
            raise InputError(f"{self.kind} residual of contact {self.contact!r}: its knot has no such contact "
                             "forces (use it at a knot of the dynamics it was built for, not at the terminal knot)")
        return dyn

    def calc(self, data, kin, X, U):
        f = self._dynamics(kin).f[:, self.cols]
        np.matmul(f, self.A.T, out=data.r)
        data.r -= self._offset

    def create_data(self, N):
        return _ForceResidualData(self, N)

    def calc_diff(self, data, kin, X, U):
        dyn = self._dynamics(kin)
        self.calc(data, kin, X, U)
        data.D = dyn.df  # (N, nc, ndx + nu), all the contacts' forces: the Gauss-Newton terms read it
        data.df = dyn.df[:, self.cols]
        data.stale = True  # R = A df when read (the Gauss-Newton terms read df only)

    def add_gauss_newton(self, data, w: float, L):
        self.add_activation_gauss_newton(data, w, data.r, np.ones_like(data.r), L)

    def add_activation_gauss_newton(self, data, w: float, Ar, Arr, L):
        """The Gauss-Newton terms (see Residual) through the contact's force Jacobian
        D = data.df (R = A D): g = D^T A^T (w Ar), H = D^T (A^T diag(w Arr) A) D
        (N, ndx + nu, ndx + nu), split into Lxx, Lxu, Luu. In a cost sum the force-space factors A^T (w Ar) and
        A^T diag(w Arr) A of all the force terms of one dynamics are summed first
        (`ForceSpaceTerms`), then multiplied by D once; elsewhere (no `deferred` on L) at once."""
        deferred = getattr(L, "deferred", None)
        if deferred is None:
            acc = ForceSpaceTerms(Ar.shape[0], self.dynamics.nc)
            acc.add(self, data, w, Ar, Arr)
            acc.flush(L)
            return
        acc = deferred.get(id(self.dynamics))
        if acc is None:
            acc = deferred[id(self.dynamics)] = ForceSpaceTerms(Ar.shape[0], self.dynamics.nc)
        acc.add(self, data, w, Ar, Arr)


class _ForceResidualData(ResidualData):
    """r (N, nr), and the Jacobian R (N, nr, ndx + nu) = A df with its views Rq, Rv, Ru,
    formed when first read after `calc_diff` (a constraint reads them; a cost's
    Gauss-Newton terms go through df in force space and never do)."""

    def __init__(self, residual: ContactForceResidual, N: int):
        nv, nr = residual.nv, residual.nr
        self.r = np.zeros((N, nr))
        self._R = np.zeros((N, nr, 2 * nv + residual.nu))
        self._views = self._R[:, :, :nv], self._R[:, :, nv:2 * nv], self._R[:, :, 2 * nv:]
        self.A, self.df, self.D, self.stale = residual.A, None, None, False

    @property
    def R(self) -> np.ndarray:
        if self.stale:
            np.matmul(self.A, self.df, out=self._R)
            self.stale = False
        return self._R

    def _block(self, i: int) -> np.ndarray:
        self.R  # (formed if stale)
        return self._views[i]

    Rq = property(lambda self: self._block(0))
    Rv = property(lambda self: self._block(1))
    Ru = property(lambda self: self._block(2))


class ForceSpaceTerms:
    """The Gauss-Newton terms of the force residuals of one dynamics at N knots, summed in
    force space: g (N, nc) = sum A^T (w Ar), H (N, nc, nc) = sum A^T diag(w Arr) A over the
    terms (each on its contact's columns), then `flush` adds D^T g and D^T H D, D = df
    (N, nc, ndx + nu) the forces' Jacobian, to the cost derivatives: one product for all
    the terms (the feet's cones of a support phase). Only the knots where some term is
    not flat are multiplied (a cone's barrier is flat inside the cone)."""

    def __init__(self, N: int, nc: int):
        self.g = np.zeros((N, nc))
        self.H = np.zeros((N, nc, nc))
        self.D = None  # the forces' Jacobian, set by the first term of a linearization

    def clear(self) -> None:
        """Forget the terms added so far (the next `add` starts from zero)."""
        self.D = None

    def add(self, residual, data, w: float, Ar, Arr) -> None:
        if not np.count_nonzero(Arr) and not np.count_nonzero(Ar):  # (a fifth of ndarray.any's cost)
            return
        if self.D is None:
            self.g[:] = 0.0
            self.H[:] = 0.0
            self.D = data.D
        cols, A = residual.cols, residual.A
        nc = A.shape[1]
        self.g[:, cols] += np.matmul(w * Ar, A)
        self.H[:, cols, cols] += np.matmul(w * Arr, residual.AA).reshape(-1, nc, nc)

    def flush(self, L) -> None:
        """Add the summed terms to L (Lx, Lxx and, at running knots, Lu, Lxu, Luu), to its
        N rows, or when L has `rows` (N,) (the problem's stacks under terms that several
        segments share, pinddp.core.shared) to those rows: by its `blocks` [(rows of the N,
        rows of L)] (slices, one per segment) or, for some knots only, by index; clear."""
        D, g, H = self.D, self.g, self.H
        if D is None:
            return
        self.D = None
        N, nc = g.shape
        ndx = L.Lxx.shape[1]
        index = getattr(L, "rows", None)
        live = g.any(axis=1) | H.reshape(N, nc * nc).any(axis=1)
        if np.count_nonzero(live) < N // 2:  # most knots inside the cones (a trot's): the others only
            rows = np.flatnonzero(live)
            D, g, H = D[rows], g[rows], H[rows]
            targets = [(slice(None), rows if index is None else index[rows])]
        else:  # (slices: a fancy-indexed += copies its rows out and back)
            targets = [(slice(None), slice(None))] if index is None else L.blocks
        Dt = np.ascontiguousarray(D.transpose(0, 2, 1))  # (numpy's matmul loops in C on strided operands)
        gz = matvec(Dt, g)
        Hz = np.matmul(Dt, np.matmul(H, D))
        for src, dst in targets:
            L.Lx[dst] += gz[src, :ndx]
            L.Lxx[dst] += Hz[src, :ndx, :ndx]
            if L.Lu is not None:
                L.Lu[dst] += gz[src, ndx:]
                L.Lxu[dst] += Hz[src, :ndx, ndx:]
                L.Luu[dst] += Hz[src, ndx:, ndx:]


def friction_cone(mu: float = 0.7, nf: int = 4, rotation=None, inner: bool = False,
                  min_force: float = 0.0, max_force: float = np.inf):
    """Crocoddyl's linearized friction cone (FrictionCone(R, mu, nf, inner_appr, min, max)):
    A (nf + 1, 3) and bounds lower, upper (nf + 1,) with lower <= A f <= upper inside the
    cone; R's third column is the surface normal (world axes); inner: the facets inside
    the circular cone (mu cos(pi / nf))."""
    mu = as_float(mu, "friction coefficient mu", low=0.0, low_open=True)
    nf = as_int(nf, "number of friction-cone facets nf", low=2)
    if nf % 2:
        raise InputError(f"the number of friction-cone facets nf must be even, got {nf}")
    R = np.eye(3) if rotation is None else as_rotation(rotation, "cone rotation")
    lo = as_float(min_force, "min_force", low=0.0)
    hi = as_float(max_force, "max_force", low=lo, finite=False)
    theta = 2.0 * np.pi / nf
    mu_ = mu * np.cos(theta / 2.0) if inner else mu
    A = np.zeros((nf + 1, 3))
    for i in range(nf // 2):
        t = np.array([np.cos(theta * i), np.sin(theta * i), 0.0])
        n = np.array([0.0, 0.0, -mu_])
        A[2 * i] = (n + t) @ R.T
        A[2 * i + 1] = (n - t) @ R.T
    A[nf] = R.T[2]
    lower, upper = np.full(nf + 1, -np.inf), np.zeros(nf + 1)
    lower[nf], upper[nf] = lo, hi
    return A, lower, upper


def wrench_cone(mu: float = 0.7, box=(0.1, 0.05), nf: int = 4, rotation=None, inner: bool = True,
                min_force: float = 0.0, max_force: float = np.inf):
    """Crocoddyl's wrench cone of a rectangular sole (WrenchCone(R, mu, box, nf, inner_appr,
    min, max)): A (nf + 13, 6) on the wrench (force; torque) and bounds: friction facets,
    normal force, centre of pressure inside the box (length, width) [m], yaw torque."""
    Af, lower_f, upper_f = friction_cone(mu, nf, rotation, inner, min_force, max_force)
    b = as_vector(box, "sole box (length, width)", 2)
    if (b <= 0).any():
        raise InputError(f"the sole box (length, width) must be > 0, got {b.tolist()}")
    R = np.eye(3) if rotation is None else as_rotation(rotation, "cone rotation")
    Rt = R.T
    mu_ = mu * np.cos(np.pi / nf) if inner else mu
    L, W = b[0] / 2.0, b[1] / 2.0
    A = np.zeros((nf + 13, 6))
    A[:nf + 1, :3] = Af
    A[nf + 1] = np.r_[-W * Rt[2], Rt[0]]
    A[nf + 2] = np.r_[-W * Rt[2], -Rt[0]]
    A[nf + 3] = np.r_[-L * Rt[2], Rt[1]]
    A[nf + 4] = np.r_[-L * Rt[2], -Rt[1]]
    mu_lw = -mu_ * (L + W)
    for k, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        left = np.array([sx * W, sy * L, mu_lw]) @ Rt
        right = np.array([-sx * mu_, -sy * mu_, -1.0]) @ Rt
        A[nf + 5 + k] = np.r_[left, right]
        A[nf + 9 + k] = np.r_[left, -right]
    lower, upper = np.full(nf + 13, -np.inf), np.zeros(nf + 13)
    lower[:nf + 1], upper[:nf + 1] = lower_f, upper_f
    return A, lower, upper


class FrictionConeResidual(ContactForceResidual):
    """r = A f_c (nf + 1) on the force of contact `contact`, A from `friction_cone` (its
    arguments as keywords); `lower`, `upper`: the cone's bounds (r inside them: in the cone)."""

    kind = "friction_cone"

    def __init__(self, state, nu: int, dynamics, contact: str, **cone):
        A, self.lower, self.upper = friction_cone(**cone)
        cols = dynamics.contact_slice(contact) if isinstance(dynamics, ContactDynamics) else None
        if cols is not None and cols.stop - cols.start == 6:
            A = np.hstack([A, np.zeros((A.shape[0], 3))])  # the force part of a 6D contact
        super().__init__(state, nu, dynamics, contact, rows=A)
        self.cone = dict(cone)


class WrenchConeResidual(ContactForceResidual):
    """r = A w_c (nf + 13) on the wrench (force; torque) of the 6D contact `contact`, A from
    `wrench_cone` (its arguments as keywords); `lower`, `upper`: the cone's bounds."""

    kind = "wrench_cone"

    def __init__(self, state, nu: int, dynamics, contact: str, **cone):
        A, self.lower, self.upper = wrench_cone(**cone)
        if isinstance(dynamics, ContactDynamics):
            cols = dynamics.contact_slice(contact)
            if cols.stop - cols.start != 6:
                raise InputError(f"a wrench cone needs a 6D contact; {contact!r} is a point (3D) contact")
        super().__init__(state, nu, dynamics, contact, rows=A)
        self.cone = dict(cone)


class ResidualBounds(ResidualConstraint):
    """The hard version of a bounded residual: lower <= r(x, u) <= upper as inequalities
    g >= 0 (one row per finite bound: r - lower, then upper - r), for the Augmented
    Lagrangian. Default bounds: the residual's own `lower`, `upper` (a cone: the hard
    friction or wrench cone)."""

    kind = "residual_bounds"

    def __init__(self, residual, lower=None, upper=None, name=None):
        lower = getattr(residual, "lower", None) if lower is None else lower
        upper = getattr(residual, "upper", None) if upper is None else upper
        if lower is None or upper is None:
            raise InputError(f"ResidualBounds of a {residual.kind} residual: give lower and upper ({residual.nr},)")
        lo = as_vector(lower, "lower bounds", residual.nr, allow_inf=True)
        hi = as_vector(upper, "upper bounds", residual.nr, allow_inf=True)
        if (lo > hi).any():
            raise InputError(f"lower bounds must be <= upper bounds, got {lo.tolist()} and {hi.tolist()}")
        self.low_rows, self.high_rows = np.flatnonzero(np.isfinite(lo)), np.flatnonzero(np.isfinite(hi))
        self.lower, self.upper = lo, hi
        super().__init__(residual, self.low_rows.size + self.high_rows.size, name or f"{residual.kind}_bounds")

    def _values(self, data, r):
        k = self.low_rows.size
        data.g[:, :k] = r[:, self.low_rows] - self.lower[self.low_rows]
        data.g[:, k:] = self.upper[self.high_rows] - r[:, self.high_rows]

    def calc(self, data, ad, X, U=None):
        self.residual.calc(data.res, ad.kin, X, U)
        self._values(data, data.res.r)

    def calc_diff(self, data, ad, X, U=None):
        rd = data.res
        self.residual.calc_diff(rd, ad.kin, X, U)
        self._values(data, rd.r)
        k, nv = self.low_rows.size, self.state.nv
        x_blocks = ((rd.Rq, slice(0, nv)), (rd.Rv, slice(nv, 2 * nv)))
        for G, blocks in ((data.Gx, x_blocks), (data.Gu, ((rd.Ru, slice(None)),))):
            if G is None:
                continue
            G[:] = 0.0
            for B, cols in blocks:
                if B is not None:
                    G[:, :k, cols] = B[:, self.low_rows]
                    G[:, k:, cols] = -B[:, self.high_rows]
