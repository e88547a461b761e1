"""One-step optimal (lookahead) control of an end-effector position: potentials and the law.

The controller picks the task-space acceleration `u = xdd` that minimizes, over a
lookahead horizon `h` [s] (a parameter of its own, not the control period), the
second-order model of

    psi(x + h xd + h^2/2 u) + lam/2 |u|^2,          x = p - p_goal  [m]

Writing `d = h xd + h^2/2 u`, `g = grad psi(x)`, `H = hess psi(x)`, the model minimized is
exactly

    m(u) = psi(x) + g.d + 1/2 d^T H d + lam/2 |u|^2.

Setting `dm/du = h^2/2 (g + H d) + lam u = 0` and multiplying by `2/h^2` gives

    u = -A^-1 (g + h H xd),      A = h^2/2 H + 2 lam/h^2 I.

So the constants `2 lam / h^2` follow from the model as written, with `lam` the plain
weight of `lam/2 |u|^2` (no rescaling of lam). A potential that also depends on the
velocity, `psi(x, xd)`, is expanded jointly in `(d, e)` with `e = h u` (`xd+ = xd + h u`),
including the velocity gradient, Hessian and cross terms (`quadratic_model`).

Behaviour that follows from the formula (no tuning changes it):

- far from the goal a distance-like potential is nearly linear along the goal direction,
  so the radial acceleration is about `h^2/(2 lam)` [m/s^2] with almost no radial
  damping; only the orthogonal velocity is damped (through the curvature `H`);
- near the goal of a potential with curvature `k I` the law is a PD with
  `Kp = k / (h^2 k/2 + 2 lam/h^2)`, `Kd = h Kp`: damping ratio `h sqrt(Kp)/2 < 1/sqrt(2)`,
  i.e. always underdamped.

`CartesianPD` is the critically damped PD it is compared with. The arm bench that runs
both (operational-space computed torque, the fair gain rule, the measures) is
pinddp.bench.reaching, which builds on this module (never the other way round).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import InputError
from ..validation import as_float, as_vector

__all__ = [
    "SmoothDistance",
    "Distance",
    "DistanceSpeed",
    "QuadraticModel",
    "quadratic_model",
    "lookahead_acceleration",
    "LookaheadLaw",
    "CartesianPD",
    "DEFAULT_HORIZON",
    "DEFAULT_LAMBDA",
    "DEFAULT_LENGTH_SCALE",
]

#: Default tuning of the lookahead law: h [s], lam [s^4/m] (psi in m, |u|^2 in m^2/s^4),
#: L [m]. h^2/(2 lam) = 10 m/s^2 is the far-field acceleration; L = 0.1 m makes psi
#: quadratic over the last decimetre (near-field Kp = 33 1/s^2, Kd = h Kp, damping ratio
#: 0.58). Chosen once, before any PD run, as the fastest 1 mm settling from 0.2 m at rest
#: of a coarse grid (h in {0.2, 0.3, 0.5} s, h^2/(2 lam) in {2, 5, 10} m/s^2,
#: L in {0.1, 0.2, 0.4} m) on the task-space double integrator.
DEFAULT_HORIZON = 0.2
DEFAULT_LAMBDA = 0.002
DEFAULT_LENGTH_SCALE = 0.1


# --------------------------------------------------------------------------- potentials


class SmoothDistance:
    """`psi(x) = L log(e^{|x|/L} + e^{-|x|/L})`: |x| far away, `L log 2 + |x|^2/(2L)` near 0.

    length_scale L [m]. grad = tanh(r/L) x^; hess = sech^2(r/L)/L x^x^T +
    tanh(r/L)/r (I - x^x^T), which tends to I/L at x = 0 (smooth there).
    """

    uses_velocity = False

    def __init__(self, length_scale: float = DEFAULT_LENGTH_SCALE):
        self.length_scale = as_float(length_scale, "length_scale", low=0.0, low_open=True)

    def value(self, x) -> float:
        r = float(np.linalg.norm(x)) / self.length_scale
        # log(e^r + e^-r) = r + log(1 + e^-2r), stable for large r.
        return self.length_scale * (r + math.log1p(math.exp(-2.0 * r)))

    def grad(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        r = float(np.linalg.norm(x))
        if r == 0.0:
            return np.zeros_like(x)
        return math.tanh(r / self.length_scale) * x / r

    def hess(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        L, n, r = self.length_scale, x.size, float(np.linalg.norm(x))
        if r < 1e-8 * L:  # tanh(r/L)/r -> 1/L; the radial term tends to 1/L too
            return np.eye(n) / L
        t = math.tanh(r / L)
        xh = x / r
        P = np.outer(xh, xh)
        return (1.0 - t * t) / L * P + t / r * (np.eye(n) - P)


class Distance:
    """`psi(x) = sqrt(|x|^2 + eps^2)`; with the default eps = 0 it is exactly `|x|`.

    grad = x / s, hess = (I - x x^T / s^2) / s with s = sqrt(|x|^2 + eps^2): for eps = 0,
    `(I - x^x^T)/|x|`, so velocity damping acts only orthogonal to the goal direction and
    grows as 1/|x|. The gradient and Hessian do not exist at x = 0 when eps = 0.
    """

    uses_velocity = False

    def __init__(self, eps: float = 0.0):
        self.eps = as_float(eps, "eps", low=0.0)

    def _s(self, x, what="x") -> float:
        s = math.sqrt(float(np.dot(x, x)) + self.eps**2)
        if s == 0.0:
            raise InputError(
                f"|{what}| is not differentiable at {what} = 0; pass eps > 0 to smooth it"
            )
        return s

    def value(self, x) -> float:
        return math.sqrt(float(np.dot(x, x)) + self.eps**2)

    def grad(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return x / self._s(x)

    def hess(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        s = self._s(x)
        return (np.eye(x.size) - np.outer(x, x) / s**2) / s


class DistanceSpeed:
    """`psi(x, xd) = |x| + gamma |xd|` (both norms smoothed by eps, default exact).

    Depends on the velocity: grad and hess are over the stacked `z = (x, xd)`:
    grad (2n,), hess (2n, 2n) block-diagonal. gamma [s].

    The speed term brakes along the velocity with `2 gamma / h` (normalized as in the
    module docstring) against the pull `|grad_x| = 1` of `|x|`, so the lookahead law moves
    toward the goal only if `gamma < h / 2`; at larger gamma it stalls where it starts.
    """

    uses_velocity = True

    def __init__(self, gamma: float, eps: float = 0.0):
        self.gamma = as_float(gamma, "gamma", low=0.0, low_open=True)
        self._norm = Distance(eps)

    @property
    def eps(self) -> float:
        return self._norm.eps

    def _split(self, x, xd):
        x = np.asarray(x, dtype=float)
        xd = np.asarray(xd, dtype=float)
        if x.shape != xd.shape:
            raise InputError(f"x and xd must have the same shape, got {x.shape} and {xd.shape}")
        return x, xd

    def value(self, x, xd) -> float:
        x, xd = self._split(x, xd)
        return self._norm.value(x) + self.gamma * self._norm.value(xd)

    def grad(self, x, xd) -> np.ndarray:
        x, xd = self._split(x, xd)
        if not np.any(xd) and self.eps == 0.0:
            raise InputError("|xd| is not differentiable at xd = 0; pass eps > 0 to smooth it")
        return np.concatenate([self._norm.grad(x), self.gamma * self._norm.grad(xd)])

    def hess(self, x, xd) -> np.ndarray:
        x, xd = self._split(x, xd)
        if not np.any(xd) and self.eps == 0.0:
            raise InputError("|xd| is not differentiable at xd = 0; pass eps > 0 to smooth it")
        n = x.size
        H = np.zeros((2 * n, 2 * n))
        H[:n, :n] = self._norm.hess(x)
        H[n:, n:] = self.gamma * self._norm.hess(xd)
        return H


# --------------------------------------------------------------------- the one-step law


@dataclasses.dataclass
class QuadraticModel:
    """`m(u) = c + b.u + 1/2 u^T Q u`, the model of one lookahead step. b: (n,), Q: (n, n)."""

    c: float
    b: np.ndarray
    Q: np.ndarray

    def value(self, u) -> float:
        u = np.asarray(u, dtype=float)
        return float(self.c + self.b @ u + 0.5 * u @ self.Q @ u)

    def grad(self, u) -> np.ndarray:
        return self.b + self.Q @ np.asarray(u, dtype=float)

    def minimizer(self) -> np.ndarray:
        """`-Q^-1 b`; InputError if Q is not positive definite (a non-convex model)."""
        try:
            C = np.linalg.cholesky(self.Q)
        except np.linalg.LinAlgError:
            raise InputError(
                "the lookahead model is not convex (Q not positive definite); "
                "raise lam or use a convex potential"
            ) from None
        return -np.linalg.solve(C.T, np.linalg.solve(C, self.b))


def quadratic_model(potential, x, xd, h: float, lam: float) -> QuadraticModel:
    """The second-order model, in `u = xdd`, of `psi(x+, xd+) + lam/2 |u|^2`.

    x, xd: (n,) position error [m] and its velocity [m/s]; h: lookahead horizon [s] > 0;
    lam > 0. With `d = h xd + h^2/2 u` and (velocity potentials) `e = h u`,
    `z = (d, e)`, `g`, `H` the gradient and Hessian of psi at (x, xd):

        m(u) = psi + g.z + 1/2 z^T H z + lam/2 |u|^2

    (for a position-only potential `z = d`). Returned as `c + b.u + 1/2 u^T Q u`.
    """
    h = as_float(h, "h", low=0.0, low_open=True)
    lam = as_float(lam, "lam", low=0.0, low_open=True)
    x = as_vector(x, "x")
    xd = as_vector(xd, "xd", x.size)
    n = x.size
    eye = np.eye(n)
    if potential.uses_velocity:
        value, g, H = potential.value(x, xd), potential.grad(x, xd), potential.hess(x, xd)
        M = np.vstack([0.5 * h * h * eye, h * eye])  # dz/du
        z0 = np.concatenate([h * xd, np.zeros(n)])  # z at u = 0
    else:
        value, g, H = potential.value(x), potential.grad(x), potential.hess(x)
        M = 0.5 * h * h * eye
        z0 = h * xd
    Hz0 = H @ z0
    return QuadraticModel(
        c=float(value + g @ z0 + 0.5 * z0 @ Hz0),
        b=M.T @ (g + Hz0),
        Q=M.T @ H @ M + lam * eye,
    )


def lookahead_acceleration(potential, x, xd, h: float, lam: float) -> np.ndarray:
    """The minimizer `xdd` (n,) [m/s^2] of `quadratic_model(potential, x, xd, h, lam)`.

    For a position-only potential this is `-A^-1 (g + h H xd)`, `A = h^2/2 H + 2 lam/h^2 I`.
    """
    return quadratic_model(potential, x, xd, h, lam).minimizer()


class LookaheadLaw:
    """Task-space law `xdd = lookahead_acceleration(potential, x, xd, h, lam)`.

    Defaults: SmoothDistance(0.1 m), h = 0.2 s, lam = 0.002 (see DEFAULT_*).
    """

    def __init__(self, potential=None, h: float = DEFAULT_HORIZON, lam: float = DEFAULT_LAMBDA):
        self.potential = SmoothDistance() if potential is None else potential
        self.h = as_float(h, "h", low=0.0, low_open=True)
        self.lam = as_float(lam, "lam", low=0.0, low_open=True)

    def __call__(self, x, xd) -> np.ndarray:
        return lookahead_acceleration(self.potential, x, xd, self.h, self.lam)

    def __repr__(self) -> str:
        return f"LookaheadLaw({type(self.potential).__name__}, h={self.h}, lam={self.lam})"


class CartesianPD:
    """`xdd = -kp x - kd xd`; kd defaults to critical damping `2 sqrt(kp)`. kp [1/s^2]."""

    def __init__(self, kp: float, kd: float | None = None):
        self.kp = as_float(kp, "kp", low=0.0, low_open=True)
        self.kd = 2.0 * math.sqrt(self.kp) if kd is None else as_float(kd, "kd", low=0.0, low_open=True)

    def __call__(self, x, xd) -> np.ndarray:
        return -self.kp * np.asarray(x, dtype=float) - self.kd * np.asarray(xd, dtype=float)

    def __repr__(self) -> str:
        return f"CartesianPD(kp={self.kp:.4g}, kd={self.kd:.4g})"
