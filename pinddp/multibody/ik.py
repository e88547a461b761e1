"""Inverse kinematics for warm starts: damped least squares (Levenberg-Marquardt) on frame
targets, inside the joint position limits.

    targets = [FrameTarget(fid, translation=[0.5, 0.2, 0.4])]
    res = solve_ik(model, targets, q_start)     # IKResult: q (nq,), error, iterations

The iterate stays inside the URDF position limits of the one-dof joints (revolute,
prismatic): a step is clipped to them, and a joint at a limit whose descent direction
points outwards leaves the step (its Jacobian column is dropped), so the others keep
moving. Continuous joints (unit complex numbers) and other multi-dof joints are not
limited. The damping starts small and adapts (x3 down on success, x5 up on a rejected
step), so the iterate stays near q_start; at the end each limited revolute joint is moved
by whole turns to the angle nearest q_start inside its limits (`nearest_turn`): the warm
start does not wind a joint that the target does not need wound.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..validation import as_rotation, as_vector

__all__ = ["FrameTarget", "IKResult", "solve_ik", "limited_joints", "nearest_turn", "reach_states"]


@dataclasses.dataclass(frozen=True)
class FrameTarget:
    """A frame target: translation (3,) [m] in the world frame, rotation (3, 3) or None
    (translation only); weight: the residual's scale in the least squares (>= 0)."""

    frame_id: int
    translation: np.ndarray
    rotation: np.ndarray | None = None
    weight: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "translation", as_vector(self.translation, "translation", 3))
        if self.rotation is not None:
            object.__setattr__(self, "rotation", as_rotation(self.rotation, "rotation"))
        if not (np.isfinite(self.weight) and self.weight >= 0):
            raise InputError(f"FrameTarget weight must be finite and >= 0, got {self.weight!r}")

    @property
    def nr(self) -> int:
        return 3 if self.rotation is None else 6


@dataclasses.dataclass
class IKResult:
    """q (nq,): the final configuration; error: the largest residual norm over the targets
    (translation [m], placement: the log6 norm); cost: 1/2 sum w^2 |r|^2; iterations."""

    q: np.ndarray
    error: float
    cost: float
    iterations: int


def limited_joints(model: pin.Model):
    """(q indices, v indices, lower, upper, revolute) of the one-dof joints with finite
    limits lower < upper (a joint whose limits are equal or absent is not limited);
    revolute: a bool mask (the others are prismatic)."""
    iq, iv, rev = [], [], []
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    for j in model.joints[1:]:
        if j.nq == 1 and j.nv == 1 and np.isfinite(lo[j.idx_q]) and np.isfinite(hi[j.idx_q]) \
                and lo[j.idx_q] < hi[j.idx_q]:
            iq.append(j.idx_q)
            iv.append(j.idx_v)
            rev.append(j.shortname().startswith(("JointModelR", "JointModelRevolute")))
    iq, iv = np.array(iq, dtype=int), np.array(iv, dtype=int)
    return iq, iv, lo[iq].copy(), hi[iq].copy(), np.array(rev, dtype=bool)


def _residual(model, data, targets, q, jacobians: bool):
    """The stacked weighted residual (sum nr,) and, if asked, its Jacobian (sum nr, nv)."""
    pin.forwardKinematics(model, data, q)
    if jacobians:
        pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    rs, Js = [], []
    for t in targets:
        oMf = data.oMf[t.frame_id]
        if t.rotation is None:
            rs.append(t.weight * (oMf.translation - t.translation))
            if jacobians:
                J = pin.getFrameJacobian(model, data, t.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
                Js.append(t.weight * J)
        else:
            dM = pin.SE3(t.rotation, t.translation).actInv(oMf)
            rs.append(t.weight * pin.log6(dM).vector)
            if jacobians:
                J = pin.getFrameJacobian(model, data, t.frame_id, pin.LOCAL)
                Js.append(t.weight * (pin.Jlog6(dM) @ J))
    r = np.concatenate(rs)
    return r, (np.vstack(Js) if jacobians else None)


def _errors(targets, r) -> float:
    out, k = 0.0, 0
    for t in targets:
        if t.weight > 0:
            out = max(out, float(np.linalg.norm(r[k: k + t.nr])) / t.weight)
        k += t.nr
    return out


def solve_ik(model: pin.Model, targets, q_start, max_iter: int = 200, tol: float = 1e-6,
             damping: float = 1e-3, restarts: int = 8, seed: int = 0) -> IKResult:
    """Levenberg-Marquardt from q_start (nq,) toward the targets (FrameTarget list), inside
    the joint limits (module docstring). A run stops when every target's error is below
    tol ([m] / log6 norm), the step stalls, or after max_iter iterations. A run that ends
    above 10 tol (a minimum at the limits) is followed by up to `restarts` runs from
    configurations drawn inside the limits (numpy seed `seed`; the unlimited joints keep
    q_start); of the runs that reach 10 tol, the one nearest q_start is kept, else the
    lowest cost. iterations: over all runs."""
    if not targets:
        raise InputError("solve_ik needs at least one FrameTarget")
    data = model.createData()
    limits = limited_joints(model)
    iq, _, lo, hi, revolute = limits
    q_start = np.asarray(q_start, dtype=float)
    turn = iq[revolute]

    def run(q):  # one LM run, its revolute joints then the nearest turn to q_start
        out = _lm(model, data, targets, q, limits, max_iter, tol, damping)
        out.q[turn] = nearest_turn(out.q[turn], q_start[turn], lo[revolute], hi[revolute])
        return out

    best = run(q_start)
    rng, total = np.random.default_rng(seed), best.iterations
    for _ in range(restarts if best.error > 10 * tol else 0):
        q = q_start.copy()
        q[iq] = rng.uniform(lo, hi)
        other = run(q)
        total += other.iterations
        if _better(model, other, best, q_start, 10 * tol):
            best = other
    best.iterations = total
    return best


def _better(model, run: IKResult, best: IKResult, q_start, reached: float) -> bool:
    if (run.error <= reached) != (best.error <= reached):
        return run.error <= reached
    if run.error > reached:
        return run.cost < best.cost
    dist = lambda q: float(np.linalg.norm(pin.difference(model, q_start, q)))
    return dist(run.q) < dist(best.q)


def _lm(model, data, targets, q, limits, max_iter: int, tol: float, damping: float) -> IKResult:
    """One Levenberg-Marquardt run from q inside the limits (limited_joints' tuple)."""
    iq, iv, lo, hi, _ = limits
    q = np.array(q, dtype=float)
    q[iq] = np.clip(q[iq], lo, hi)
    r, J = _residual(model, data, targets, q, True)
    cost, lam, it = 0.5 * float(r @ r), damping, 0
    for it in range(1, max_iter + 1):
        if _errors(targets, r) < tol or lam > 1e10:
            break
        g = J.T @ r
        blocked = np.zeros(model.nv, dtype=bool)  # at a limit, descent (-g) pointing outwards
        blocked[iv] = ((q[iq] <= lo) & (g[iv] > 0)) | ((q[iq] >= hi) & (g[iv] < 0))
        free = ~blocked
        Jf = J[:, free]
        dq = np.zeros(model.nv)
        dq[free] = np.linalg.solve(Jf.T @ Jf + lam * np.eye(Jf.shape[1]), -(Jf.T @ r))
        q_new = pin.integrate(model, q, dq)
        q_new[iq] = np.clip(q_new[iq], lo, hi)
        r_new, _ = _residual(model, data, targets, q_new, False)
        cost_new = 0.5 * float(r_new @ r_new)
        if cost_new < cost:
            q, cost, lam = q_new, cost_new, max(lam / 3.0, 1e-9)
            r, J = _residual(model, data, targets, q, True)
        else:
            lam *= 5.0
    return IKResult(q=q, error=_errors(targets, r), cost=cost, iterations=it)


def nearest_turn(q, q_ref, lo, hi) -> np.ndarray:
    """Revolute angles q (n,) moved by whole turns to the one closest to q_ref (n,) that
    stays in [lo, hi] (the same frame placements, the shortest way from q_ref)."""
    two_pi = 2.0 * np.pi
    near = q_ref + np.remainder(q - q_ref + np.pi, two_pi) - np.pi
    near = np.where(near > hi, near - two_pi, np.where(near < lo, near + two_pi, near))
    return np.where((near >= lo) & (near <= hi), near, q)


def reach_states(model: pin.Model, x0, q_goal, dts) -> np.ndarray:
    """States (T+1, nq+nv) from x0 to (q_goal, 0) over knots of durations dts (T,) [s]:
    q_t = q0 (+) s(tau_t) (q_goal (-) q0) on the minimum-jerk profile s(tau) = 10 tau^3 -
    15 tau^4 + 6 tau^5 (tau: the time fraction), v_{t+1} = (q_{t+1} (-) q_t) / dt_t (the
    velocity the semi-implicit Euler step takes between them); xs[0] = x0."""
    x0 = np.asarray(x0, dtype=float)
    nq = model.nq
    dts = np.asarray(dts, dtype=float)
    times = np.concatenate([[0.0], np.cumsum(dts)])
    tau = times / times[-1] if times[-1] > 0 else np.linspace(0.0, 1.0, times.size)
    s = tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau ** 2)
    dq = pin.difference(model, x0[:nq], q_goal)
    xs = np.empty((times.size, nq + model.nv))
    xs[0] = x0
    for t in range(1, times.size):
        xs[t, :nq] = pin.integrate(model, x0[:nq], s[t] * dq)
        xs[t, nq:] = pin.difference(model, xs[t - 1, :nq], xs[t, :nq]) / dts[t - 1] if dts[t - 1] > 0 else 0.0
    return xs
