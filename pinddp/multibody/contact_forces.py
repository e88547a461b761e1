"""Contact forces of a solved trajectory, their friction-cone violation, and the exact
(second-order) friction cone as a hard constraint.

Reading forces: `knot_forces(problem, xs, us)` evaluates the problem's own knot dynamics
(`ContactDynamics.evaluate`, no re-implementation) on (xs, us) and returns, per running
knot, the forces by contact name; `force_arrays` stacks them by foot frame for saving;
`cone_violation` / `max_cone_violation` measure them against the exact cone
f_n >= 0, ||f_t|| <= mu f_n (normal: world z, flat ground). Units: contact forces [N]
(6D contacts: force [N] then torque [N m]), impulses [N s]; all in LOCAL_WORLD_ALIGNED
axes (world axes at the contact frame), the forces the ground applies on the robot.

Constraining forces: `FrictionConeConstraint` is the exact cone of one contact as one
smooth inequality for the Augmented Lagrangian,

    g = mu f_n - sqrt(||f_t||^2 + eps^2) >= 0        [N]

which implies the exact cone (sqrt(.) >= ||f_t||, and f_n >= eps / mu > 0), is at most
eps more conservative, and is differentiable everywhere (also at f_t = 0). Its AL
violation max(0, -g) bounds the exact-cone violation: a solve to tol_violation is inside
the cone to tol_violation [N].
"""
from __future__ import annotations

import numpy as np

from ..core.constraints import ResidualConstraint
from ..errors import InputError
from ..validation import as_float, as_vector
from .contact_residuals import ContactForceResidual
from .contacts import ContactDynamics
from .impulses import ImpulseDynamics

__all__ = ["KnotForces", "knot_forces", "force_arrays", "cone_violation", "knot_mu", "knot_mus", "max_cone_violation",
           "FrictionConeConstraint", "DEFAULT_MU", "CONE_EPS"]

DEFAULT_MU = 0.7  # the friction coefficient when the problem names none (Crocoddyl's gaits)
CONE_EPS = 1e-6  # [N] the smoothing of the exact cone's tangential norm


class KnotForces(dict):
    """{contact name: force (3,) [N] | wrench (6,) [N, N m]} of one running knot, world axes;
    impulse: True at an impulse knot (the values are impulses [N s]); frames: {contact
    name: foot frame name}. Empty at a knot without contacts (flight, fixed base)."""

    def __init__(self, values=(), impulse: bool = False, frames=None):
        super().__init__(values)
        self.impulse = bool(impulse)
        self.frames = dict(frames or {})


def knot_forces(problem, xs, us) -> list:
    """[KnotForces] (T entries) of (xs (T+1, nx), us (T, nu)), from each knot's own
    dynamics model: contact forces at contact knots, impulses at impulse knots, {} where
    there are no contacts (every knot of a fixed-base problem)."""
    xs, us = problem.check_trajectory(xs, us)
    out = [KnotForces() for _ in range(problem.T)]
    for m, a, b in problem.segments:
        dyn = m.dynamics
        if not isinstance(dyn, ContactDynamics) or not dyn.contacts:
            continue
        data = dyn.evaluate(dyn.create_data(b - a), xs[a:b], us[a:b], derivatives=False)
        frames = {c.name: problem.state.model.frames[c.frame_id].name for c in dyn.contacts}
        impulse = isinstance(dyn, ImpulseDynamics)
        for t in range(a, b):
            out[t] = KnotForces({n: data.f[t - a, s].copy() for n, s in dyn.slices.items()}, impulse, frames)
    return out


def force_arrays(problem, xs, us, forces=None) -> dict:
    """{'forces_<frame>': (T, 3|6) [N], 'impulses_<frame>': (T, 3|6) [N s]} per foot frame:
    the contact forces at the knots where the frame is in contact, the impulses at its
    impulse knots, NaN at every other knot (no such array when never in contact / never
    impacting). Empty for a problem without contacts. forces: knot_forces(problem, xs, us)
    when already computed."""
    out = {}
    for t, kf in enumerate(knot_forces(problem, xs, us) if forces is None else forces):
        prefix = "impulses_" if kf.impulse else "forces_"
        for name, f in kf.items():
            arr = out.setdefault(prefix + kf.frames[name], np.full((problem.T, f.size), np.nan))
            arr[t] = f
    return out


def cone_violation(force, mu: float, normal=(0.0, 0.0, 1.0)) -> float:
    """max(0, ||f_t|| - mu f_n, -f_n) [N] of a force (3,) (or the force part of a wrench
    (6,)): 0 inside the exact friction cone of coefficient mu about the unit `normal`."""
    f = np.asarray(force, dtype=float).reshape(-1)[:3]
    n = _unit(normal)
    fn = float(f @ n)
    ft = float(np.linalg.norm(f - fn * n))
    return max(0.0, ft - mu * fn, -fn)


def _cone_mu(terms, contact):
    """mu of the first friction / wrench cone (constraint or cost residual) on `contact`."""
    for c in terms:
        for obj in (c, getattr(c, "residual", None)):
            if getattr(obj, "contact", None) != contact:
                continue
            if getattr(obj, "mu", None) is not None:
                return float(obj.mu)
            if "mu" in getattr(obj, "cone", {}):
                return float(obj.cone["mu"])
    return None


def knot_mu(model, contact: str):
    """The friction coefficient a knot model sets for `contact`: its hard cone constraint's
    mu, else its soft cone cost's (the gait's FrictionConeResidual / WrenchConeResidual),
    else None."""
    mu = _cone_mu(model.constraints, contact)
    if mu is None:
        mu = _cone_mu([term.residual for term in model.costs.terms.values()], contact)
    return mu


def knot_mus(problem, forces, mu=None) -> list:
    """[{contact name: mu}] (T entries) for the contacts of `forces` (knot_forces of
    `problem`): `mu` for all when given; else each knot's `knot_mu`, else the first
    coefficient any knot sets, else DEFAULT_MU (0.7)."""
    models = problem.running_models
    if mu is None:
        found = (knot_mu(m, n) for m, kf in zip(models, forces) for n in kf)
        fallback = next((v for v in found if v is not None), DEFAULT_MU)
    out = []
    for m, kf in zip(models, forces):
        own = {n: mu for n in kf} if mu is not None else {n: knot_mu(m, n) for n in kf}
        out.append({n: fallback if v is None else v for n, v in own.items()})
    return out


def max_cone_violation(problem, xs, us, mu=None, forces=None):
    """The largest `cone_violation` [N] over every contact force of every contact knot
    (impulse knots excluded: impulses are not forces), or None when the problem has no
    contact knot. mu: one coefficient for all, None: the rule of `knot_mus`. forces:
    knot_forces(problem, xs, us) when already computed."""
    forces = knot_forces(problem, xs, us) if forces is None else forces
    worst = None
    for kf, mus in zip(forces, knot_mus(problem, forces, mu)):
        if kf.impulse:
            continue
        for name, f in kf.items():
            worst = max(worst or 0.0, cone_violation(f, mus[name]))
    return worst


class FrictionConeConstraint(ResidualConstraint):
    """The exact friction cone of contact `contact` (by name) of `dynamics` (a
    ContactDynamics; 6D contacts: their force part) as g = mu f_n - sqrt(||f_t||^2 + eps^2)
    >= 0 (1 row, [N]; the module docstring). mu > 0; normal (3,): the surface normal in
    world axes (default z); eps [N] > 0: the smoothing."""

    kind = "friction_cone"

    def __init__(self, state, nu: int, dynamics, contact: str, mu: float = DEFAULT_MU,
                 normal=(0.0, 0.0, 1.0), eps: float = CONE_EPS, name=None):
        self.mu = as_float(mu, "friction coefficient mu", low=0.0, low_open=True)
        self.eps = as_float(eps, "cone smoothing eps [N]", low=0.0, low_open=True)
        if not isinstance(dynamics, ContactDynamics) or isinstance(dynamics, ImpulseDynamics):
            raise InputError(f"a friction cone needs a knot's ContactDynamics, got {type(dynamics).__name__}")
        cols = dynamics.contact_slice(contact)
        R = _frame_of(_unit(normal))
        rows = np.zeros((3, cols.stop - cols.start))
        rows[:, :3] = R.T  # local components (t1, t2, n) of the force part
        self.contact = contact
        super().__init__(ContactForceResidual(state, nu, dynamics, contact, rows=rows), 1, name)

    def calc(self, data, ad, X, U=None):
        self._cone(data, ad, X, U, False)

    def calc_diff(self, data, ad, X, U=None):
        self._cone(data, ad, X, U, True)

    def _cone(self, data, ad, X, U, derivatives: bool) -> None:
        """g (N, 1) and with derivatives Gx (N, 1, ndx), Gu (N, 1, nu) by the chain rule
        through the local force components r = (f_t1, f_t2, f_n) (N, 3)."""
        rd = data.res
        (self.residual.calc_diff if derivatives else self.residual.calc)(rd, ad.kin, X, U)
        r = rd.r
        s = np.sqrt(r[:, 0] ** 2 + r[:, 1] ** 2 + self.eps ** 2)
        data.g[:, 0] = self.mu * r[:, 2] - s
        if not derivatives:
            return
        dg = np.stack([-r[:, 0] / s, -r[:, 1] / s, np.full(s.shape, self.mu)], axis=1)[:, None, :]
        nv = self.state.nv
        np.matmul(dg, rd.Rq, out=data.Gx[:, :, :nv])
        np.matmul(dg, rd.Rv, out=data.Gx[:, :, nv:])
        np.matmul(dg, rd.Ru, out=data.Gu)


def _unit(normal) -> np.ndarray:
    n = as_vector(normal, "cone normal", 3)
    norm = float(np.linalg.norm(n))
    if norm == 0.0:
        raise InputError("the cone normal must be a non-zero vector (3,), got [0, 0, 0]")
    return n / norm


def _frame_of(n) -> np.ndarray:
    """A rotation (3, 3) whose third column is the unit normal n."""
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = a - (a @ n) * n
    t1 /= np.linalg.norm(t1)
    return np.column_stack([t1, np.cross(n, t1), n])
