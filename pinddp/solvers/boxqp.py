"""Box-FDDP: FDDP whose controls stay inside per-knot bounds lb_t <= u_t <= ub_t, the way
Crocoddyl's SolverBoxFDDP keeps them (Tassa, Mansard, Todorov 2014), instead of an
Augmented Lagrangian around the unchanged solver (pinddp.solvers.al).

Two changes to FDDP, both made here around the shared loop of `base.ShootingSolver`:

- backward: at each knot the step k minimizes the Q-function's quadratic model
  k^T Quu k / 2 + Qu^T k over the box lb - u <= k <= ub - u (`box_qp`, projected Newton);
  the feedback K acts on the free controls only (-Quu_ff^-1 Qux_f, rows of clamped
  controls zero), and the value takes the full quadratic form of (K, k):
  Vx = Qx + K^T Qu + Qxu k + K^T Quu k, Vxx = Qxx + K^T Qux + Qxu K + K^T Quu K;
- forward: u = clip(us + alpha k + K (x (-) xs), lb, ub) knot by knot (`ClampedRollout`,
  the models' generic stepper: the lean rollouts do not clamp).

Bounds that are infinite leave that control free. The expected improvement and the stop
test are FDDP's, with the gradient Qu of the controls a bound holds left out (Crocoddyl's
box solvers do the same).

Measured on the suite's box phases (pinddp.suite.box, docs/suite.md): it reaches the AL's
optima without AL rounds, but its per-knot Python backward pass and its clamped re-runs
of the rollout cost more than the AL's rounds on the gaits; it is the faster route on
quadrotor_ubound (20 iterations against the AL's 77).
"""
from __future__ import annotations

import numpy as np

from ..core.linalg import cholesky_solve
from ..errors import InputError
from .fddp import FDDP

__all__ = ["BoxFDDP", "box_qp", "ClampedRollout"]

QP_MAX_ITER = 100
QP_TOL = 1e-9          # on the free part of the QP gradient
QP_ARMIJO = 0.1        # of the projected step's predicted decrease
QP_MIN_STEP = 1e-12
CLAMP_TOL = 1e-9       # [units of u]: a lean trial this far outside the box is clamped


def box_qp(H, q, lb, ub, x):
    """Projected Newton for min x^T H x / 2 + q^T x, lb <= x <= ub (H (n, n) positive
    definite; -inf / inf bounds allowed), from x (n,) (clipped into the box first).
    Returns (x, free (n,) bool: controls not held by a bound, L: Cholesky factor of
    H[free][:, free]); raises numpy.linalg.LinAlgError when that block is not positive
    definite."""
    x = np.clip(x, lb, ub)
    value = 0.5 * x @ H @ x + q @ x
    for _ in range(QP_MAX_ITER):
        g = q + H @ x
        free = ~(((x <= lb) & (g > 0)) | ((x >= ub) & (g < 0)))
        if not free.any():
            break
        L = np.linalg.cholesky(H[np.ix_(free, free)])
        gf = g[free]
        if gf @ gf < QP_TOL ** 2:
            return x, free, L
        step = np.zeros_like(x)
        step[free] = -np.linalg.solve(L.T, np.linalg.solve(L, gf))
        alpha = 1.0
        while alpha > QP_MIN_STEP:  # projected line search (Armijo on the actual move)
            trial = np.clip(x + alpha * step, lb, ub)
            v = 0.5 * trial @ H @ trial + q @ trial
            if value - v >= QP_ARMIJO * (g @ (x - trial)):
                break
            alpha *= 0.5
        else:
            break
        moved = np.abs(trial - x).max()
        x, value = trial, v
        if moved < QP_TOL:
            break
    g = q + H @ x
    free = ~(((x <= lb) & (g > 0)) | ((x >= ub) & (g < 0)))
    return x, free, np.linalg.cholesky(H[np.ix_(free, free)]) if free.any() else np.zeros((0, 0))


class ClampedRollout:
    """The forward pass u_t = clip(us_t + alpha k_t + K_t (x_t (-) xs_t), lb_t, ub_t), the
    solver's `rollout` (same call, same xs_try / us_try). The solver's own (lean) rollout
    runs first; only a trial whose controls leave the box by more than CLAMP_TOL is run
    again knot by knot through each model's stepper, clamped (the lean passes compute u
    inside their loop). Never the derivatives on the way (a discarded lean trial would
    have overwritten the iterate's)."""

    def __init__(self, lean, problem, data, lb, ub):
        self.lean, self.problem, self.data, self.lb, self.ub = lean, problem, data, lb, ub
        self.xs_try, self.us_try = lean.xs_try, lean.us_try
        self.clamped = 0  # trials run again clamped

    def __call__(self, xs, us, K, k, alpha: float, x0, gaps=None, derivatives: bool = False) -> bool:
        self.lean(xs, us, K, k, alpha, x0, gaps, False)
        ut = self.us_try
        if not (np.max(self.lb - ut) > CLAMP_TOL or np.max(ut - self.ub) > CLAMP_TOL):
            return False
        self.clamped += 1
        st, xt = self.problem.state, self.xs_try
        xt[0] = x0
        for model, a, b, d in self.data.segments:
            step = model.stepper(d, xt[a:b], ut[a:b])
            for t in range(a, b):
                u = us[t] + alpha * k[t] + K[t] @ st.diff(xs[t], xt[t])
                np.clip(u, self.lb[t], self.ub[t], out=ut[t])
                xn = step(t - a)
                xt[t + 1] = xn if gaps is None else st.integrate(xn, gaps[t + 1])
        return False


def _box(b, name: str, problem) -> np.ndarray:
    """b broadcast to (T, nu), a copy; InputError for another shape or NaN."""
    shape = (problem.T, problem.nu)
    try:
        out = np.broadcast_to(np.asarray(b, dtype=float), shape).copy()
    except ValueError:
        raise InputError(f"box bound {name} must broadcast to (T, nu) = {shape}, got shape {np.shape(b)}") from None
    if np.isnan(out).any():
        raise InputError(f"box bound {name} has NaN entries; use -inf / inf for an unbounded control")
    return out


class BoxFDDP(FDDP):
    """FDDP with the controls held in [lb, ub] (T, nu) (module docstring).
    `BoxFDDP(problem, lb, ub, max_iter=..., th_stop=...).solve(xs, us)`."""

    name = "box-fddp"

    def __init__(self, problem, lb, ub, options=None, callbacks=(), **kw):
        super().__init__(problem, options, callbacks, **kw)
        lb, ub = _box(lb, "lb", problem), _box(ub, "ub", problem)
        if (lb > ub).any():
            t, i = np.argwhere(lb > ub)[0]
            raise InputError(f"box bounds need lb <= ub; got lb = {lb[t, i]:g} > ub = {ub[t, i]:g} "
                             f"at knot {t}, control {i}")
        self.lb, self.ub = lb, ub
        self.rollout = ClampedRollout(self.rollout, problem, self.data, lb, ub)

    def prepare(self, xs, us):
        return xs, np.clip(us, self.lb, self.ub)  # Crocoddyl's box solvers start inside the box

    def backward(self, fs, hess) -> int:
        """The box-constrained Riccati recursion into self.riccati; -1 or the failing knot."""
        d, R, reg, us = self.data, self.riccati, self.reg, self.us
        T, ndx = self.problem.T, self.problem.state.ndx
        eye_x = reg * np.eye(ndx)
        Vxx = d.Lxx[T] + eye_x
        vx = d.Lx[T].copy()
        R.Vxx[T] = Vxx
        R.Vx[T] = vx + Vxx @ fs[T]
        for t in range(T - 1, -1, -1):
            lam = vx + Vxx @ fs[t + 1]  # the gap-aware value gradient of the next knot
            FxV, FuV = d.Fx[t].T @ Vxx, d.Fu[t].T @ Vxx
            Qx, Qu = d.Lx[t] + d.Fx[t].T @ lam, d.Lu[t] + d.Fu[t].T @ lam
            Qxx, Qxu = d.Lxx[t] + FxV @ d.Fx[t] + eye_x, d.Lxu[t] + FxV @ d.Fu[t]
            Quu = d.Luu[t] + FuV @ d.Fu[t] + reg * np.eye(len(Qu))
            X = cholesky_solve(Quu, np.column_stack([Qu, Qxu.T]))
            if X is None:
                return t
            k, K = -X[:, 0], -X[:, 1:]
            lo, hi = self.lb[t] - us[t], self.ub[t] - us[t]
            if (k < lo).any() or (k > hi).any():  # the Newton step leaves the box: its QP
                try:
                    k, free, L = box_qp(Quu, Qu, lo, hi, R.k[t])
                except np.linalg.LinAlgError:
                    return t
                K = np.zeros((len(Qu), ndx))
                if free.any():
                    K[free] = -np.linalg.solve(L.T, np.linalg.solve(L, Qxu.T[free]))
                # the clamped controls' gradient out of the expected improvement (the stop
                # test), as Crocoddyl's box solvers: anymal walking 26 -> 17 iterations
                Qu = np.where(free, Qu, 0.0)
            QuuK = Quu @ K
            vx = Qx + K.T @ Qu + Qxu @ k + K.T @ (Quu @ k)
            Vxx = Qxx + K.T @ Qxu.T + Qxu @ K + K.T @ QuuK
            Vxx = 0.5 * (Vxx + Vxx.T)
            if not (np.isfinite(vx).all() and np.isfinite(Vxx).all()):
                return t
            R.k[t], R.K[t], R.Qu[t], R.Quu[t], R.Vxx[t] = k, K, Qu, Quu, Vxx
            R.Vx[t] = vx + Vxx @ fs[t]
        return -1
