"""Batched SO(3) / SE(3) helpers over stacks of knots, in Pinocchio's conventions.

Every function takes a leading knot axis N and does the work of N Pinocchio calls in a
fixed number of numpy calls (per-knot Python calls are what costs; see PERF_NOTES).

Conventions are Pinocchio's, to round-off:

- motions are ``[linear; angular]``;
- ``log3`` returns ``theta * axis`` with ``theta`` in ``[0, pi]``, renormalising ``R``
  first and switching to Pinocchio's axis-from-diagonal formula near ``pi``;
- ``Jlog3`` / ``Jlog6`` are *right* Jacobians:
  ``log6(M * exp6(d)) ~= log6(M) + Jlog6(M) @ d``.

Branch thresholds are Pinocchio's ``TaylorSeriesExpansion<double>::precision<k>()``,
``eps ** (1 / (k + 1))``, so results switch formula at the same inputs as ``pin``.
Deliberate differences, all where Pinocchio's closed forms cancel for small angles
(``1.2e-4 < theta < 0.1``, i.e. just above its Taylor switch): ``sin/(1 - cos)`` is
computed as ``cot(theta/2)`` (pin: up to ~1e-8 off in Jlog3 and ~1e-11 in log6), and
Jlog6's ``beta`` and ``beta'/theta`` use their series below ``theta = 0.1`` (pin: up to
~1e-5 off).  There pinddp is exact to round-off and pin is not; elsewhere they agree to
~1e-14.
"""
from __future__ import annotations

import numpy as np

from pinddp.errors import InputError

__all__ = [
    "skew",
    "exp3",
    "log3",
    "Jlog3",
    "log6",
    "Jlog6",
    "log6_Jlog6",
    "se3_act_inv",
]

_EPS = np.finfo(float).eps
_PREC2 = _EPS ** (1.0 / 3.0)  # pin TaylorSeriesExpansion precision<2>
_PREC3 = _EPS ** (1.0 / 4.0)  # pin TaylorSeriesExpansion precision<3>
# Below this angle Jlog6 uses series for beta(t) and beta'(t)/t (their closed forms cancel).
_SERIES = 0.1

# Flat (row-major) positions of the off-diagonal entries of a 3x3 skew matrix, the
# component of w that goes there, and its sign: [w]x = [[0,-z,y],[z,0,-x],[-y,x,0]].
_SKEW_FLAT = np.array([1, 2, 3, 5, 6, 7])
_SKEW_SRC = np.array([2, 1, 2, 0, 1, 0])
_SKEW_SIGN = np.array([-1.0, 1.0, 1.0, -1.0, -1.0, 1.0])
_DIAG_FLAT = np.array([0, 4, 8])
# Index permutations for a cross product a x b = a[P1] b[P2] - a[P2] b[P1] (Eigen's order).
_P1 = np.array([1, 2, 0])
_P2 = np.array([2, 0, 1])


# --------------------------------------------------------------------------- helpers


def _stack(x, trailing: tuple, name: str) -> np.ndarray:
    """`x` as a float array of shape (N, *trailing), or an InputError saying what came."""
    x = np.asarray(x, dtype=float)
    if x.ndim != len(trailing) + 1 or x.shape[1:] != trailing:
        want = ", ".join(["N"] + [str(t) for t in trailing])
        raise InputError(
            f"{name} must have shape ({want}) (a stack of knots; use x[None] for one), "
            f"got shape {x.shape}"
        )
    return x


def _out(out, shape: tuple, name: str) -> np.ndarray:
    if out is None:
        return np.empty(shape)
    if not isinstance(out, np.ndarray) or out.shape != shape or out.dtype != float:
        got = out.shape if isinstance(out, np.ndarray) else type(out).__name__
        raise InputError(f"out for {name} must be a float64 array of shape {shape}, got {got}")
    return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N,3) stacks (cheaper than np.cross for small N)."""
    return a[:, _P1] * b[:, _P2] - a[:, _P2] * b[:, _P1]


def _add_skew(w: np.ndarray, M: np.ndarray) -> None:
    """M[k] += [w[k]]x in place; M: (N,3,3) C-contiguous, w: (N,3)."""
    flat = M.reshape(len(M), 9)
    flat[:, _SKEW_FLAT] += w[:, _SKEW_SRC] * _SKEW_SIGN


def _add_diag(d: np.ndarray, M: np.ndarray) -> None:
    """M[k] += d[k] * I in place; M: (N,3,3) C-contiguous, d: (N,)."""
    flat = M.reshape(len(M), 9)
    flat[:, _DIAG_FLAT] += d[:, None]


def _unskew(R: np.ndarray) -> np.ndarray:
    """Pinocchio's unSkew: 0.5 * (R21 - R12, R02 - R20, R10 - R01), (N,3)."""
    flat = R.reshape(len(R), 9)
    return 0.5 * (flat[:, [7, 2, 3]] - flat[:, [5, 6, 1]])


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)


def _trace(R: np.ndarray) -> np.ndarray:
    # Eigen's order, R00 + (R11 + R22): near theta = pi, acos(trace) amplifies one ulp of
    # the trace to ~1e-11 in log3, so the order decides whether we agree with pin there.
    return R[:, 0, 0] + (R[:, 1, 1] + R[:, 2, 2])


# --------------------------------------------------------------------------- SO(3)


def skew(w, out=None) -> np.ndarray:
    """Skew matrices [w]x, so that [w]x @ v = w x v.  w: (N,3) -> (N,3,3)."""
    w = _stack(w, (3,), "w")
    out = _out(out, (len(w), 3, 3), "skew")
    out.fill(0.0)
    _add_skew(w, out)
    return out


def exp3(w, out=None) -> np.ndarray:
    """Rotation matrices exp([w]x) (Rodrigues), as ``pin.exp3``.  w: (N,3) [rad] -> (N,3,3)."""
    w = _stack(w, (3,), "w")
    out = _out(out, (len(w), 3, 3), "exp3")
    t2 = _dot(w, w) + _EPS * _EPS
    t = np.sqrt(t2)
    st, ct = np.sin(t), np.cos(t)
    a_wwT = (1.0 - ct) / t2
    a_w = st / t
    small = t <= _PREC3
    if small.any():
        a_wwT[small] = 0.5 - t2[small] / 24.0
        a_w[small] = 1.0 - t2[small] / 6.0
        ct[small] = 1.0 - t2[small] / 2.0
    np.multiply(w[:, :, None], (a_wwT[:, None] * w)[:, None, :], out=out)
    _add_skew(a_w[:, None] * w, out)
    _add_diag(ct, out)
    return out


def _log3(R: np.ndarray):
    """(w (N,3), theta (N,)) of a validated (N,3,3) stack, as pin.log3(R, theta)."""
    # Renormalise like pinocchio.renormalize_rotation_matrix (columns 0 and 1 kept).
    c0 = R[:, :, 0] / np.sqrt(_dot(R[:, :, 0], R[:, :, 0]))[:, None]
    c1 = R[:, :, 1] / np.sqrt(_dot(R[:, :, 1], R[:, :, 1]))[:, None]
    c2 = _cross(c0, c1)
    Rn = np.stack((_cross(c1, c2), c1, c2), axis=2)

    tr = _trace(Rn)
    cos = (tr - 1.0) / 2.0
    # Near 0, acos(cos) loses half the digits: Pinocchio uses sqrt(2 (1 - cos)).
    theta = np.arccos(np.clip(cos, -1.0, 1.0))
    near0 = tr > 3.0 - _PREC2
    if near0.any():
        theta[near0] = np.sqrt(2.0 * (1.0 - cos[near0]) + _EPS * _EPS)

    a = _unskew(Rn)  # = sin(theta) * axis
    t = theta / np.sin(np.where(theta >= _PREC2, theta, 1.0))
    small = theta < _PREC2
    if small.any():
        n2 = _dot(a[small], a[small])
        t[small] = 1.0 + n2 / 6.0 + n2 * n2 * (3.0 / 40.0)
    w = t[:, None] * a

    # Near pi, sin(theta) -> 0 and the antisymmetric part carries no axis: take the axis
    # from the largest diagonal entry instead (Pinocchio's compute_theta_axis).
    sing = np.flatnonzero(cos < -1.0 + _PREC2)
    if sing.size:
        Rs, trs = Rn[sing], tr[sing]
        val = 2.0 * np.einsum("kii->ki", Rs) - trs[:, None] + 1.0
        i0 = np.argmax(val, axis=1)  # first maximum, as pin's if_then_else chain
        i1, i2 = (i0 + 1) % 3, (i0 + 2) % 3
        k = np.arange(sing.size)
        sign = np.where(Rs[k, i2, i1] >= Rs[k, i1, i2], 1.0, -1.0)
        s = np.sqrt(val[k, i0] + _EPS + _EPS * _EPS) * sign
        inv2s = 1.0 / (2.0 * s)
        axis = np.empty((sing.size, 3))
        axis[k, i0] = s / 2.0
        axis[k, i1] = inv2s * (Rs[k, i1, i0] + Rs[k, i0, i1])
        axis[k, i2] = inv2s * (Rs[k, i2, i0] + Rs[k, i0, i2])
        c = inv2s * (Rs[k, i2, i1] - Rs[k, i1, i2])
        n = np.sqrt(axis[:, 0] ** 2 + (axis[:, 1] ** 2 + axis[:, 2] ** 2))
        th = 2.0 * np.arctan2(n, c)
        theta[sing] = th
        w[sing] = (th / n)[:, None] * axis
    return w, theta


def log3(R, out=None, return_theta: bool = False):
    """Rotation vectors theta * axis, theta in [0, pi], as ``pin.log3``.  R: (N,3,3) -> (N,3).

    With ``return_theta`` also returns theta (N,) [rad] as ``pin.log3(R, theta)`` does.  For
    pin's formula |w| == theta only to ~eps / sin(theta)^2: pass this theta to Jlog3 to
    reproduce ``pin.Jlog3(R)`` near theta = pi.
    """
    R = _stack(R, (3, 3), "R")
    w, theta = _log3(R)
    if out is not None:
        out = _out(out, w.shape, "log3")
        out[...] = w
        w = out
    return (w, theta) if return_theta else w


def _jlog3(theta: np.ndarray, w: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Right Jacobian of log3 into out (N,3,3), from pin's Jlog3(theta, log, J)."""
    small = theta < _PREC3
    th = np.where(small, 1.0, theta)  # keeps the unused closed form finite
    cot_h = 1.0 / np.tan(0.5 * th)  # = sin/(1 - cos), without pin's cancellation in 1 - cos
    alpha = 1.0 / (th * th) - cot_h / (2.0 * th)
    diag = 0.5 * (th * cot_h)
    if small.any():
        t2 = theta[small] ** 2
        alpha[small] = 1.0 / 12.0 + t2 / 720.0
        diag[small] = 0.5 * (2.0 - t2 / 6.0)
    np.multiply(w[:, :, None], (alpha[:, None] * w)[:, None, :], out=out)
    _add_diag(diag, out)
    _add_skew(0.5 * w, out)
    return out


def Jlog3(w, theta=None, out=None) -> np.ndarray:
    """Right Jacobian of log3 at R = exp3(w): ``Jlog3(*log3(R, return_theta=True))`` equals
    ``pin.Jlog3(R)``.

    w: (N,3) rotation vectors (outputs of log3); theta: (N,) [rad], defaults to |w|.
    Returns (N,3,3) with log3(R exp3(d)) ~= w + J @ d.
    """
    w = _stack(w, (3,), "w")
    theta = np.sqrt(_dot(w, w)) if theta is None else _stack(np.reshape(theta, (-1,)), (), "theta")
    if len(theta) != len(w):
        raise InputError(f"theta must have shape ({len(w)},) like w, got {theta.shape}")
    return _jlog3(theta, w, _out(out, (len(w), 3, 3), "Jlog3"))


# --------------------------------------------------------------------------- SE(3)


def _log6(R: np.ndarray, p: np.ndarray, w: np.ndarray, theta: np.ndarray, out: np.ndarray):
    """pin.log6 linear/angular into out (N,6), given w, theta = _log3(R)."""
    a = _unskew(R)
    t2 = _dot(a, a)  # sin(theta)^2, from R itself as in pin
    near0 = _trace(R) >= 3.0 - _PREC2
    th = np.where(near0, 1.0, theta)
    cot_h = 1.0 / np.tan(0.5 * th)  # = sin/(1 - cos), without pin's cancellation in 1 - cos
    alpha = 0.5 * th * cot_h
    beta = 1.0 / (th * th) - cot_h / (2.0 * th)
    if near0.any():
        t2s = t2[near0]
        alpha[near0] = 1.0 - t2s / 12.0 - t2s * t2s / 720.0
        beta[near0] = 1.0 / 12.0 + t2s / 720.0
    out[:, :3] = alpha[:, None] * p - 0.5 * _cross(w, p) + (beta * _dot(w, p))[:, None] * w
    out[:, 3:] = w
    return out


def _jlog6(p: np.ndarray, w: np.ndarray, t: np.ndarray, out: np.ndarray):
    """pin.Jlog6 into out (N,6,6), given w, t = _log3(R)."""
    A = _jlog3(t, w, np.empty((len(p), 3, 3)))

    # beta = 1/t^2 - cot(t/2)/(2t) and bdot = beta'(t)/t in closed form cancel ~1/t^2 and
    # ~1/t^4 against themselves (pin keeps them down to t = 1.2e-4: errors up to 1e-5 in
    # Jlog6); below t = 0.1 their series are exact to round-off instead:
    # beta = 1/12 + t^2/720 + t^4/30240 + t^6/1209600 + t^8/47900160 + ...
    series = t < _SERIES
    ts = np.where(series, 1.0, t)  # keeps the unused closed forms finite
    sh, ch = np.sin(0.5 * ts), np.cos(0.5 * ts)
    tinv = 1.0 / ts
    t2inv = tinv * tinv
    inv_2_2ct = 0.25 / (sh * sh)  # = 1 / (2 (1 - cos t)), without cancellation
    beta = t2inv - 2.0 * sh * ch * tinv * inv_2_2ct
    bdot = -2.0 * t2inv * t2inv + (1.0 + 2.0 * sh * ch * tinv) * t2inv * inv_2_2ct
    if series.any():
        s2 = t[series] ** 2
        beta[series] = 1.0 / 12.0 + s2 * (
            1.0 / 720.0 + s2 * (1.0 / 30240.0 + s2 * (1.0 / 1209600.0 + s2 / 47900160.0))
        )
        bdot[series] = 1.0 / 360.0 + s2 * (1.0 / 7560.0 + s2 * (1.0 / 201600.0 + s2 / 5987520.0))

    wTp = _dot(w, p)
    v3 = (bdot * wTp)[:, None] * w - (t * t * bdot + 2.0 * beta)[:, None] * p
    C = v3[:, :, None] * w[:, None, :] + (beta[:, None] * w)[:, :, None] * p[:, None, :]
    _add_diag(wTp * beta, C)
    _add_skew(0.5 * p, C)

    out[:, :3, :3] = A
    np.matmul(C, A, out=out[:, :3, 3:])
    out[:, 3:, :3] = 0.0
    out[:, 3:, 3:] = A
    return out


def _placement(R, p):
    R = _stack(R, (3, 3), "R")
    p = _stack(p, (3,), "p")
    if len(p) != len(R):
        raise InputError(f"R and p must hold the same number of knots, got {len(R)} and {len(p)}")
    return R, p


def log6(R, p, out=None) -> np.ndarray:
    """Twists [v; w] of placements (R, p), as ``pin.log6(pin.SE3(R, p)).vector``.

    R: (N,3,3), p: (N,3) [m] -> (N,6) [linear [m]; angular [rad]].
    """
    R, p = _placement(R, p)
    w, theta = _log3(R)
    return _log6(R, p, w, theta, _out(out, (len(R), 6), "log6"))


def Jlog6(R, p, out=None) -> np.ndarray:
    """Right Jacobians of log6, as ``pin.Jlog6(pin.SE3(R, p))``.  R: (N,3,3), p: (N,3) -> (N,6,6).

    log6(M exp6(d)) ~= log6(M) + J @ d, d = [linear; angular].
    """
    R, p = _placement(R, p)
    w, theta = _log3(R)
    return _jlog6(p, w, theta, _out(out, (len(R), 6, 6), "Jlog6"))


def log6_Jlog6(R, p, out_log=None, out_J=None):
    """``(log6(R, p), Jlog6(R, p))`` sharing one log3: (N,6), (N,6,6)."""
    R, p = _placement(R, p)
    w, theta = _log3(R)
    n = len(R)
    return (
        _log6(R, p, w, theta, _out(out_log, (n, 6), "log6")),
        _jlog6(p, w, theta, _out(out_J, (n, 6, 6), "Jlog6")),
    )


def se3_act_inv(R_ref, p_ref, R, p, out_R=None, out_p=None):
    """Relative placements Mref^-1 * M[k], as ``Mref.actInv(M[k])``.

    R_ref: (3,3), p_ref: (3,) [m] one fixed placement; R: (N,3,3), p: (N,3) [m] stacked.
    Returns (R_rel (N,3,3), p_rel (N,3)) with R_rel = R_ref^T R, p_rel = R_ref^T (p - p_ref).
    """
    R, p = _placement(R, p)
    R_ref = np.asarray(R_ref, dtype=float)
    p_ref = np.asarray(p_ref, dtype=float)
    if R_ref.shape != (3, 3) or p_ref.shape != (3,):
        raise InputError(
            f"R_ref must have shape (3, 3) and p_ref (3,), got {R_ref.shape} and {p_ref.shape}"
        )
    n = len(R)
    out_R = _out(out_R, (n, 3, 3), "se3_act_inv rotation")
    out_p = _out(out_p, (n, 3), "se3_act_inv translation")
    np.matmul(R_ref.T, R, out=out_R)
    np.matmul(p - p_ref, R_ref, out=out_p)  # rows: (R_ref^T (p - p_ref))^T
    return out_R, out_p
