"""Time integrators x+ = F(x, u) with exact chain-rule Jacobians Fx, Fu on the tangent space.

- `Euler` is symplectic: v+ = v + dt a, q+ = q (+) dt v+ (Crocoddyl's IntegratedActionModelEuler).
- `RK4` is classic Runge-Kutta 4 with every stage increment applied at x on the Lie group:
  y1 = x, y(i+1) = x (+) c_i k_i with k_i = (v(y_i), a(y_i, u)), c = (dt/2, dt/2, dt), and
  x+ = x (+) dt/6 (k1 + 2 k2 + 2 k3 + k4) (Crocoddyl's IntegratedActionModelRK4).
Controls are held constant over the step. Costs are not integrated here (docs/design.md section 1:
the action model scales the knot's cost by dt).
"""
from __future__ import annotations

import functools

import numpy as np

from .residuals import diagonals

__all__ = ["Euler", "RK4", "Impulse", "IntegratorData", "INTEGRATORS"]


class IntegratorData:
    """xnext: (N, nx); Fx: (N, ndx, ndx); Fu: (N, ndx, nu); dyn: the dynamics data of the
    first stage (accelerations at the knots); stages: extra stage data (RK4); one: the
    buffers of a single knot for `step` (RK4), else None."""

    def __init__(self, state, dynamics, N: int, n_stages: int):
        self.xnext = np.zeros((N, state.nx))
        self.Fx = np.zeros((N, state.ndx, state.ndx))
        self.Fu = np.zeros((N, state.ndx, dynamics.nu))
        self.dyn = dynamics.create_data(N)
        self.stages = [dynamics.create_data(N) for _ in range(n_stages - 1)]
        self.one = None


def _step(state, X, dX):
    """X (+) dX for stacks, and the Jacobians (d/dX, d/ddX) (None when the identity)."""
    nq, nv = state.nq, state.nv
    Xn = np.empty_like(X)
    Xn[:, :nq] = state.integrate_q(X[:, :nq], dX[:, :nv])
    np.add(X[:, nq:], dX[:, nv:], out=Xn[:, nq:])
    if state.tangent_identity:
        return Xn, None, None
    Ix, Id = state.Jintegrate(X, dX)
    return Xn, Ix, Id


class Euler:
    """Symplectic Euler."""

    name = "euler"
    n_stages = 1
    timed = True  # a step of dt: the knot's cost is scaled by dt

    def create_data(self, state, dynamics, N: int) -> IntegratorData:
        return IntegratorData(state, dynamics, N, 1)

    def calc(self, data: IntegratorData, state, dynamics, X, U, dt: float, on_knot=None):
        dynamics.evaluate(data.dyn, X, U, False, on_knot)
        self._next(data, state, X, dt)

    def _next(self, data, state, X, dt):
        nq = state.nq
        vnext = data.xnext[:, nq:]
        np.multiply(data.dyn.a, dt, out=vnext)
        vnext += X[:, nq:]
        data.xnext[:, :nq] = state.integrate_q(X[:, :nq], dt * vnext)
        return vnext

    def step(self, data: IntegratorData, state, dynamics, X, U, t: int, dt: float, on_knot=None):
        """Next state of knot t alone (the forward pass): data.xnext[t]."""
        dynamics.evaluate(data.dyn, X, U, False, on_knot, rows=range(t, t + 1))
        nq = state.nq
        xn = data.xnext[t]
        vnext = np.add(X[t, nq:], dt * data.dyn.a[t], out=xn[nq:])
        xn[:nq] = state.integrate_q(X[t, :nq], dt * vnext)
        return xn

    def stepper(self, data: IntegratorData, state, dynamics, X, U, dt: float, on_knot=None):
        """step(t) -> data.xnext[t]: `step` with the per-call set-up done once (the forward
        pass steps every knot for every trial step length; Python overhead is its cost)."""
        one = getattr(dynamics, "one", None)
        if one is None:
            return lambda t: self.step(data, state, dynamics, X, U, t, dt, on_knot)
        a_of = one(data.dyn, on_knot)
        nq, xn, vector, integrate = state.nq, data.xnext, state.vector_space, state.integrate_q

        def step(t):
            x, xt = X[t], xn[t]
            q, v = x[:nq], x[nq:]
            vn = xt[nq:]
            np.multiply(a_of(t, q, v, U[t]), dt, out=vn)
            vn += v
            if vector:
                np.add(q, dt * vn, out=xt[:nq])
            else:
                xt[:nq] = integrate(q, dt * vn)
            return xt

        return step

    def lean_rollout(self, data: IntegratorData, kin, state, dynamics, W, U, dt: float):
        """The dynamics' own fast forward pass under this scheme (`euler_rollout`), or None:
        see `ActionModel.lean_rollout`."""
        return dynamics.euler_rollout(data, kin, W, U, dt)

    def calc_diff(self, data: IntegratorData, state, dynamics, X, U, dt: float, on_knot=None,
                  evaluated: bool = False, jacobians: bool = True):
        """evaluated: the dynamics and their derivatives at (X, U), the next states and the
        frames are in data already: a forward pass computed them (pinddp.solvers.rollout).
        jacobians=False: Fx, Fu are left to the caller (a problem forms them for the knots
        of adjacent segments at once: `jacobians`, pinddp.core.problem)."""
        nq = state.nq
        if not evaluated:
            dynamics.evaluate(data.dyn, X, U, True, on_knot)
        if evaluated or getattr(data.dyn, "reused", False):  # the forward pass left the next states too
            vnext = data.xnext[:, nq:]
        else:
            vnext = self._next(data, state, X, dt)
        if jacobians:
            self.jacobians(data.Fx, data.Fu, data.dyn.da_dx, data.dyn.da_du, X, vnext, state, dt)

    @staticmethod
    def jacobians(Fx, Fu, da_dx, da_du, X, vnext, state, dt: float) -> None:
        """Fx (N, ndx, ndx), Fu (N, ndx, nu) of N knots X (N, nx) from the accelerations'
        derivatives da_dx (N, nv, ndx), da_du (N, nv, nu) and the next velocities vnext (N, nv)."""
        nq, nv = state.nq, state.nv
        # velocity rows: d v+ = dt da + dv
        np.multiply(da_dx, dt, out=Fx[:, nv:, :])
        np.multiply(da_du, dt, out=Fu[:, nv:, :])
        np.multiply(Fu[:, nv:, :], dt, out=Fu[:, :nv, :])
        if state.tangent_identity:  # q+ = q (+) dt v+ with identity Jacobians:
            # Fx = [[I, dt I], [0, I]] + [dt^2 da/dx; dt da/dx], the constant added in one pass
            np.multiply(Fx[:, nv:, :], dt, out=Fx[:, :nv, :])
            Fx += _euler_constant(nv, dt)
            return
        # configuration rows: q+ = q (+) dt v+, whose Lie-group Jacobians (free flyers,
        # spherical joints) differ from the identity on the first c tangent entries only
        diagonals(Fx)[:, nv:] += 1.0  # dv+/dv = I + dt da/dv
        np.multiply(Fx[:, nv:, :], dt, out=Fx[:, :nv, :])  # the identity rows; Fu's are set above
        c = state.lie_nv
        Jq, Jdq = state.Jintegrate_lead(X[:, :nq], dt * vnext)
        Fx[:, :c, :] = np.matmul(Jdq, Fx[:, :c, :])
        Fx[:, :c, :c] += Jq
        diagonals(Fx)[:, c:nv] += 1.0
        Fu[:, :c, :] = np.matmul(Jdq, Fu[:, :c, :])


@functools.lru_cache(maxsize=64)
def _euler_constant(nv: int, dt: float) -> np.ndarray:
    """[[I, dt I], [0, I]]: the part of Euler's Fx that does not depend on the dynamics."""
    C = np.eye(2 * nv)
    C[:nv, nv:] = dt * np.eye(nv)
    C.flags.writeable = False
    return C


class RK4:
    """Classic Runge-Kutta 4 on the Lie group (stage increments applied at x)."""

    name = "rk4"
    n_stages = 4
    timed = True

    def create_data(self, state, dynamics, N: int) -> IntegratorData:
        data = IntegratorData(state, dynamics, N, 4)
        data.one = IntegratorData(state, dynamics, 1, 4)  # `step`'s single knot
        return data

    def _run(self, data, state, dynamics, X, U, dt, on_knot, derivatives):
        N, nv, ndx, nu = X.shape[0], state.nv, state.ndx, dynamics.nu
        nq = state.nq
        c = (0.5 * dt, 0.5 * dt, dt)
        stage_data = [data.dyn, *data.stages]
        Y = X
        dY_dx = None  # identity for the first stage
        dY_du = None  # zero for the first stage
        ksum = np.zeros((N, ndx))
        dk_dx_sum = np.zeros((N, ndx, ndx)) if derivatives else None
        dk_du_sum = np.zeros((N, ndx, nu)) if derivatives else None
        for i, (w, sd) in enumerate(zip((1.0, 2.0, 2.0, 1.0), stage_data)):
            dynamics.evaluate(sd, Y, U, derivatives, on_knot if i == 0 else None)
            k = np.concatenate([Y[:, nq:], sd.a], axis=1)
            ksum += w * k
            if derivatives:
                # dk/dy = [[0, I], [da/dq, da/dv]]; dk/du (direct) = [0; da/du]
                Ky = np.zeros((N, ndx, ndx))
                Ky[:, :nv, nv:] = np.eye(nv)
                Ky[:, nv:, :] = sd.da_dx
                dk_dx = Ky if dY_dx is None else np.matmul(Ky, dY_dx)
                dk_du = np.zeros((N, ndx, nu))
                dk_du[:, nv:, :] = sd.da_du
                if dY_du is not None:
                    dk_du += np.matmul(Ky, dY_du)
                dk_dx_sum += w * dk_dx
                dk_du_sum += w * dk_du
            if i < 3:
                Y, Ix, Id = _step(state, X, c[i] * k)
                if derivatives:
                    if Id is None:
                        dY_dx = np.eye(ndx) + c[i] * dk_dx
                        dY_du = c[i] * dk_du
                    else:
                        dY_dx = Ix + c[i] * np.matmul(Id, dk_dx)
                        dY_du = c[i] * np.matmul(Id, dk_du)
        Xn, Ix, Id = _step(state, X, (dt / 6.0) * ksum)
        data.xnext[:] = Xn
        if derivatives:
            if Id is None:
                np.multiply(dk_dx_sum, dt / 6.0, out=data.Fx)
                data.Fx += np.eye(ndx)
                np.multiply(dk_du_sum, dt / 6.0, out=data.Fu)
            else:
                data.Fx[:] = Ix + (dt / 6.0) * np.matmul(Id, dk_dx_sum)
                data.Fu[:] = (dt / 6.0) * np.matmul(Id, dk_du_sum)

    def calc(self, data, state, dynamics, X, U, dt, on_knot=None):
        self._run(data, state, dynamics, X, U, dt, on_knot, False)

    def step(self, data: IntegratorData, state, dynamics, X, U, t: int, dt: float, on_knot=None):
        """Next state of knot t alone (the forward pass): data.xnext[t]."""
        one = data.one
        gather = None if on_knot is None else (lambda _i, *args: on_knot(t, *args))
        self._run(one, state, dynamics, X[t : t + 1], U[t : t + 1], dt, gather, False)
        data.dyn.a[t] = one.dyn.a[0]
        data.dyn.tau[t] = one.dyn.tau[0]
        data.xnext[t] = one.xnext[0]
        return data.xnext[t]

    def lean_rollout(self, data, kin, state, dynamics, W, U, dt):
        """None: RK4 has no fast forward pass (the generic `stepper` runs it)."""
        return None

    def calc_diff(self, data, state, dynamics, X, U, dt, on_knot=None):
        self._run(data, state, dynamics, X, U, dt, on_knot, True)


class Impulse:
    """A velocity jump at an instant (an impact): x+ = (q, v + dv(x)), no time step, the
    controls ignored. The dynamics fill `a` with the jump dv = v+ - v (N, nv) and da_dx with
    its derivatives (pinddp.multibody.impulses); Fx = [[I, 0], [d dv/dq, I + d dv/dv]],
    Fu = 0. The knot keeps the problem's nu: its controls are dummies (docs/design.md
    section 1: the action model gives them an identity curvature, so k = 0 and K = 0)."""

    name = "impulse"
    n_stages = 1
    timed = False  # the knot's cost is not scaled by dt

    def create_data(self, state, dynamics, N: int) -> IntegratorData:
        data = IntegratorData(state, dynamics, N, 1)
        data.Fx[:, :state.nv, :state.nv] = np.eye(state.nv)  # q+ = q: constant rows
        return data

    def _next(self, data, state, X, rows):
        nq = state.nq
        data.xnext[rows, :nq] = X[rows, :nq]
        np.add(X[rows, nq:], data.dyn.a[rows], out=data.xnext[rows, nq:])

    def calc(self, data: IntegratorData, state, dynamics, X, U, dt: float, on_knot=None):
        dynamics.evaluate(data.dyn, X, U, False, on_knot)
        self._next(data, state, X, slice(None))

    def step(self, data: IntegratorData, state, dynamics, X, U, t: int, dt: float, on_knot=None):
        """Next state of knot t alone (the forward pass): data.xnext[t]."""
        dynamics.evaluate(data.dyn, X, U, False, on_knot, rows=range(t, t + 1))
        self._next(data, state, X, slice(t, t + 1))
        return data.xnext[t]

    def lean_rollout(self, data, kin, state, dynamics, W, U, dt):
        """The dynamics' own fast forward pass of impulse knots (`impulse_rollout`), or
        None: the generic `stepper` steps them then."""
        fast = getattr(dynamics, "impulse_rollout", None)
        return None if fast is None else fast(data, kin, W, U)

    def calc_diff(self, data: IntegratorData, state, dynamics, X, U, dt: float, on_knot=None,
                  evaluated: bool = False):
        if not evaluated:
            dynamics.evaluate(data.dyn, X, U, True, on_knot)
            if not getattr(data.dyn, "reused", False):  # (reused: the forward pass left the next states)
                self._next(data, state, X, slice(None))
        nv = state.nv
        data.Fx[:, nv:, :] = data.dyn.da_dx
        diagonals(data.Fx)[:, nv:] += 1.0  # dv+/dv = I + d(dv)/dv (a fresh identity costs 10 us a call)


INTEGRATORS = {"euler": Euler, "rk4": RK4, "impulse": Impulse}
