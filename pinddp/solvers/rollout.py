"""The forward pass's closed-loop rollout, one knot after the other.

    u_t = us_t + alpha k_t + K_t (x_t (-) xs_t),   x_{t+1} = F(x_t, u_t) (+) g_{t+1}

with g the fraction of the gaps left open (FDDP, zero when they close). The knots are
sequential, so this loop runs in Python once per knot and trial step length: its cost is
the number of Python-level calls per knot, not flops (docs/benchmarks.md). Per segment
(a run of knots sharing one model) two paths:

- the model's own fast pass, when it has one: `ActionModel.lean_rollout` (e.g. the
  symplectic-Euler pass of a fully actuated ForwardDynamics, pinddp.multibody.euler);
  the rollout asks the model, it never inspects its types;
- generic (any state, integrator, dynamics, kinematics): the model's `stepper`.

The trial buffer W holds one row (x, w, 1) per knot: x the trial state, w an nv scratch
the fast passes may use, 1 for affine terms; xs_try is a view of its x columns.

With derivatives=True a fast pass that offers them (its `derivatives` attribute) also
leaves the dynamics derivatives and frame Jacobians: the solver asks for them on a full
step it expects to be accepted (`ShootingSolver.try_step`), and
`calc_diff(..., dynamics_ready=True)` then skips its pass over the knots (the solver runs
it on the trial itself: an accepted step is then linearized).

Afterwards each segment's data holds the knots' accelerations, next states and frames, so
`ShootingProblem.costs_after_steps` evaluates the costs of the whole trial at once.
"""
from __future__ import annotations

import numpy as np

from ..core.linalg import all_finite, dot

__all__ = ["Rollout"]


def _diverged(x) -> bool:
    """Whether the state x (nx,) has a non-finite entry (`all_finite`: the solvers' forward
    pass silences its overflow warning)."""
    return not all_finite(x)


class Rollout:
    """Set up once per solver (per-knot views into fixed buffers); call once per trial.

    xs_try (T+1, nx) and us_try (T, nu) are the arrays the rollout fills; lean=False
    forces the generic path (the tests compare the two)."""

    def __init__(self, problem, data, lean: bool = True):
        T, st, nu = problem.T, problem.state, problem.nu
        nx, nv = st.nx, st.nv
        self.problem, self.data = problem, data
        # rows (x, w, 1): x the trial state, w scratch for the fast passes, 1 for affine terms
        self.W = np.zeros((T + 1, nx + nv + 1))
        self.W[:, nx + nv] = 1.0
        self.xs_try = self.W[:, :nx]
        self.us_try = np.zeros((T, nu))
        self.segments = [(m, a, b, d, m.lean_rollout(d, self.W[a:b + 1], self.us_try[a:b]) if lean else None)
                         for m, a, b, d in data.segments]
        self.lean = [s[4] is not None for s in self.segments]
        # derivatives on the way only when every segment's fast pass offers them
        self.derivatives = all(s[4] is not None and s[4].derivatives for s in self.segments)

    def __call__(self, xs, us, K, k, alpha: float, x0, gaps=None, derivatives: bool = False) -> bool:
        """Fill xs_try, us_try; gaps (T+1, ndx) or None: the part of the gaps left open.

        derivatives: also leave the dynamics derivatives and frame Jacobians of every knot
        in the segments' data (ABA derivatives in place of ABA, ~6 us more per knot), so
        that `ShootingProblem.calc_diff(..., dynamics_ready=True)` can skip its own pass
        if this trial is accepted. Returns whether it did (every segment's fast pass
        offers them)."""
        xt = self.xs_try
        xt[0] = x0
        derivatives = derivatives and self.derivatives
        for model, a, b, d, lean in self.segments:
            if lean is None:
                self._generic(model, a, b, d, xs, us, K, k, alpha, gaps)
            else:
                lean.run(xs[a:b], us[a:b], K[a:b], k[a:b], alpha, None if gaps is None else gaps[a + 1:b + 1],
                         derivatives)
            # a non-finite state: the line search rejects the trial (xs_try keeps that state), so
            # the knots after it are not rolled out (Crocoddyl's forward pass stops at the first
            # knot whose next state or cost so far is not finite)
            if _diverged(xt[b]):
                break
        return derivatives

    def _generic(self, model, a, b, d, xs, us, K, k, alpha, gaps):
        st = model.state
        xt, ut = self.xs_try, self.us_try
        ubar = us[a:b] + alpha * k[a:b]
        step = model.stepper(d, xt[a:b], ut[a:b])
        # a trial step that diverges overflows to inf / nan on the way: the line search
        # rejects it by its cost, so numpy's RuntimeWarnings would only be noise
        with np.errstate(over="ignore", invalid="ignore"):
            self._steps(st, a, b, xs, ubar, K, gaps, step)

    def _steps(self, st, a, b, xs, ubar, K, gaps, step):
        """The knots a..b-1 of `_generic`: the closed-loop control, the step, the gap."""
        xt, ut = self.xs_try, self.us_try
        vec = st.vector_space
        Kdx = np.empty(K.shape[1])
        add, subtract, difference_q = np.add, np.subtract, st.difference_q
        nq, nv = st.nq, st.nv
        dx = np.empty(st.ndx)
        for t in range(a, b):
            x, xr = xt[t], xs[t]
            if vec:
                subtract(x, xr, out=dx)
            else:  # x (-) xr, per knot (the stack helpers' set-up costs more than the call)
                dx[:nv] = difference_q(xr[:nq], x[:nq])
                subtract(x[nq:], xr[nq:], out=dx[nv:])
            add(ubar[t - a], dot(K[t], dx, out=Kdx), out=ut[t])
            xnext = step(t - a)
            if gaps is None:
                xt[t + 1] = xnext
            elif vec:
                add(xnext, gaps[t + 1], out=xt[t + 1])
            else:
                xt[t + 1] = st.integrate(xnext, gaps[t + 1])
