"""SE(3)/SO(3) logarithm and its Jacobian for stacks of N poses, in numpy.

The same values as Pinocchio's `log3`, `Jlog3`, `log6` (linear first, angular second)
and `Jlog6`, computed for a whole stack with a few dozen numpy calls instead of a few
Pinocchio calls per pose (the residuals need them at every knot). With theta the
rotation angle, w = theta n the rotation vector and p the translation:

    log3(R)  = w,                      theta = atan2(|R - R^T| / 2, (tr R - 1) / 2)
    Jlog3(R) = A = c I + [w]x / 2 + beta w w^T
    log6(H)  = (v, w),                 v = A^T p
    Jlog6(H) = [[A, M A], [0, A]],     M = beta (w.p) I + [p]x / 2 + beta w p^T
                                            + (bdot (w.p) w - (theta^2 bdot + 2 beta) p) w^T

    c = theta/2 cot(theta/2),  beta = (1 - c) / theta^2,  bdot = beta'(theta) / theta.

Below theta = `_SMALL` the three coefficients use their Taylor series (the closed forms
are 0/0 at theta = 0 and lose digits to cancellation near it). Near theta = pi the axis
read from the skew part of R is ill-conditioned: for the rare poses with cos(theta)
below Pinocchio's own switch (-1 + eps^(1/3), i.e. theta > pi - 3.5e-3) the rotation
vector comes from `pin.log3`, one call per such pose; the rest stays vectorized.

Accuracy: atan2 keeps theta accurate at every angle and the half-angle forms avoid
1 - cos(theta), so where Pinocchio's own closed forms lose digits (its Jlog6 for theta in
1e-4 .. 1e-2, its acos-based angle for theta in pi - 1e-1 .. pi - 3.5e-3) these values
are the closer ones (tests/test_se3.py checks them against exp and its derivative).
Inputs are taken to be proper rotations, as Pinocchio's kinematics produce them; unlike
Pinocchio, R is not re-orthonormalized first. Stacks of fewer than `_PER_POSE_BELOW`
poses (a terminal knot) go to Pinocchio pose by pose, which is cheaper there.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ["log3", "Jlog3", "log3_and_jacobian", "log6", "Jlog6", "log6_and_jacobian"]

_EPS = np.finfo(float).eps
_COS2_NEAR_PI = -2.0 + 2.0 * _EPS ** (1.0 / 3.0)  # tr R - 1 = 2 cos(theta) below: near pi
_PER_POSE_BELOW = 16  # smaller stacks go to Pinocchio pose by pose (cheaper; see _per_pose)
_SMALL = 1e-2  # theta below: Taylor series for c, beta, bdot (truncation < 1e-20 there)
# Taylor coefficients of c, beta, bdot (rows) in theta^0, theta^2, theta^4, theta^6.
_TAYLOR = np.array([
    [1.0, -1 / 12, -1 / 720, -1 / 30240],
    [1 / 12, 1 / 720, 1 / 30240, 1 / 1209600],
    [1 / 360, 1 / 7560, 1 / 201600, 0.0],
])
_POWERS = np.arange(0.0, 8.0, 2.0)[:, None]

# The algebra runs on component rows, (3, N) not (N, 3): numpy's per-call cost is what
# counts, and an elementwise call is cheap only when its innermost loop runs over N.
# _EXTRACT @ H.reshape(N, 16).T = rows (2 sin(theta) n, 2 cos(theta), p):
# R21 - R12, R02 - R20, R10 - R01, tr R - H33 (H33 = 1), H03, H13, H23.
_EXTRACT = np.zeros((7, 16))
_EXTRACT[[0, 1, 2, 3, 3, 3, 3, 4, 5, 6], [9, 2, 4, 0, 5, 10, 15, 3, 7, 11]] = 1, 1, 1, 1, 1, 1, -1, 1, 1, 1
_EXTRACT[[0, 1, 2], [6, 8, 1]] = -1.0
_EXTRACT9 = _EXTRACT[:4, [0, 1, 2, 4, 5, 6, 8, 9, 10]]  # the same on a flat 3x3 R: tr R
# _SKEW @ u = [u]x flattened row-major, (9, N) ([u]x[i, j] = -eps_ijk u_k).
_SKEW = np.zeros((9, 3))
_SKEW[[7, 5, 2, 6, 3, 1], [0, 0, 1, 1, 2, 2]] = 1, -1, 1, -1, 1, -1
_OI, _OJ = np.repeat(np.arange(3), 3), np.tile(np.arange(3), 3)  # u[_OI] v[_OJ]: flat u v^T
_NEXT, _PREV = np.array([1, 2, 0]), np.array([2, 0, 1])  # w x p = w[_NEXT] p[_PREV] - w[_PREV] p[_NEXT]


def _rotation_vector(R, x):
    """w (3, N) and theta (N,) in [0, pi] for R (N, 3, 3), given rows x[:3] = 2 sin(theta) n
    and x[3] = 2 cos(theta); w is written into x[:3]."""
    a, cos2 = x[:3], x[3]
    s = np.sqrt((a * a).sum(0))  # 2 sin(theta)
    theta = np.arctan2(s, cos2)
    a *= theta / np.maximum(s, 1e-300)  # theta = 0 -> w = 0
    near_pi = cos2 < _COS2_NEAR_PI
    if near_pi.any():  # rare: Pinocchio's symmetric-part axis, pose by pose
        for i in np.flatnonzero(near_pi):
            a[:, i] = pin.log3(R[i])
            theta[i] = np.sqrt(a[:, i] @ a[:, i])
    return a, theta


def _rotation(R):
    """w (3, N), theta (N,) for R (N, 3, 3)."""
    x = _EXTRACT9 @ R.reshape(R.shape[0], 9).T
    x[3] -= 1.0
    return _rotation_vector(R, x)


def _pose(H):
    """w (3, N), theta (N,), p (3, N) for homogeneous H (N, 4, 4)."""
    x = _EXTRACT @ H.reshape(H.shape[0], 16).T
    return (*_rotation_vector(H[:, :3, :3], x), x[4:])


def _coefficients(theta, bdot=True):
    """(3, N): rows c, beta, bdot at each theta (module docstring); row bdot is left
    unset unless asked for."""
    t = np.maximum(theta, _SMALL)  # closed forms where they are accurate
    t2 = t * t
    h = 0.5 * t
    sh = np.sin(h)
    k = np.empty((3, theta.shape[0]))
    c, beta = k[0], k[1]
    np.multiply(h, np.cos(h) / sh, out=c)
    np.divide(1.0 - c, t2, out=beta)
    # bdot = beta'(t) / t = (1 / (4 sin^2(t/2)) - c / t^2 - 2 beta) / t^2
    if bdot:
        np.divide(0.25 / (sh * sh) - (c / t2 + 2.0 * beta), t2, out=k[2])
    small = theta < _SMALL
    if small.any():
        np.copyto(k, _TAYLOR @ theta ** _POWERS, where=small)
    return k


def _jlog3(w, k):
    """A = Jlog3 = c I + [w]x / 2 + beta w w^T, flat (9, N), from w (3, N) and k (3, N)."""
    A = (k[1] * w)[_OI] * w[_OJ]
    A += _SKEW @ (0.5 * w)
    A[::4] += k[0]
    return A


def _stack(rows):
    """(9, N) component rows -> (N, 3, 3) view."""
    return rows.reshape(3, 3, -1).transpose(2, 0, 1)


def _output(value, out):
    if out is None:
        return np.ascontiguousarray(value)
    out[...] = value
    return out


def _per_pose(M, out_r, nr, out_J=None, log=None, jlog=None):
    """Small stacks: Pinocchio, one call per pose (below _PER_POSE_BELOW poses the ~50
    numpy calls of the stacked path cost more, e.g. at a terminal knot)."""
    N = M.shape[0]
    r = np.empty((N, nr)) if out_r is None else out_r
    J = np.empty((N, nr, nr)) if out_J is None and jlog else out_J
    for t, m in enumerate(M):
        r[t] = log(m)
        if jlog:
            J[t] = jlog(m)
    return (r, J) if jlog else r


def log3(R, out=None):
    """Rotation vectors (N, 3) of rotations R (N, 3, 3)."""
    R = np.ascontiguousarray(R, dtype=float)
    if R.shape[0] < _PER_POSE_BELOW:
        return _per_pose(R, out, 3, log=pin.log3)
    return _output(_rotation(R)[0].T, out)


def log3_and_jacobian(R, out_r=None, out_J=None):
    """log3(R) (N, 3) and Jlog3(R) (N, 3, 3), written into out_r / out_J when given."""
    R = np.ascontiguousarray(R, dtype=float)
    if R.shape[0] < _PER_POSE_BELOW:
        return _per_pose(R, out_r, 3, out_J, pin.log3, pin.Jlog3)
    w, theta = _rotation(R)
    A = _jlog3(w, _coefficients(theta, bdot=False))
    return _output(w.T, out_r), _output(_stack(A), out_J)


def Jlog3(R):
    """Jacobians (N, 3, 3) of log3 at R (N, 3, 3)."""
    return log3_and_jacobian(R)[1]


def log6(H, out=None):
    """Spatial logarithms (N, 6), linear then angular, of homogeneous H (N, 4, 4)."""
    H = np.ascontiguousarray(H, dtype=float)
    if H.shape[0] < _PER_POSE_BELOW:
        return _per_pose(H, out, 6, log=lambda h: pin.log6(h).vector)
    w, theta, p = _pose(H)
    k = _coefficients(theta, bdot=False)
    # v = A^T p = c p + beta (w.p) w - w x p / 2
    v = k[0] * p + (k[1] * (w * p).sum(0)) * w
    v -= 0.5 * (w[_NEXT] * p[_PREV] - w[_PREV] * p[_NEXT])
    return _output(np.concatenate((v, w)).T, out)


def log6_and_jacobian(H, out_r=None, out_J=None):
    """log6(H) (N, 6) and Jlog6(H) (N, 6, 6), written into out_r / out_J when given.

    M A is formed as (beta (w.p) I + [p]x / 2) A + v3 w^T + beta w v^T, using
    w^T A = w^T and p^T A = v^T (v3 = bdot (w.p) w - (theta^2 bdot + 2 beta) p)."""
    H = np.ascontiguousarray(H, dtype=float)
    if H.shape[0] < _PER_POSE_BELOW:
        return _per_pose(H, out_r, 6, out_J, lambda h: pin.log6(h).vector, lambda h: pin.Jlog6(pin.SE3(h)))
    w, theta, p = _pose(H)
    N = theta.shape[0]
    c, beta, bdot = _coefficients(theta)
    A9 = _jlog3(w, (c, beta))
    A = A9.reshape(3, 3, N)
    v = (p[:, None] * A).sum(0)
    wp = (w * p).sum(0)
    beta_wp = beta * wp
    v3 = (bdot * wp) * w - (theta * theta * bdot + 2.0 * beta) * p
    P = _SKEW @ (0.5 * p)
    P[::4] += beta_wp
    B = v3[_OI] * w[_OJ] + (beta * w)[_OI] * v[_OJ]
    B += np.einsum("ikn,kjn->ijn", P.reshape(3, 3, N), A).reshape(9, N)
    r = np.empty((N, 6)) if out_r is None else out_r
    J = np.empty((N, 6, 6)) if out_J is None else out_J
    r[:, :3] = v.T
    r[:, 3:] = w.T
    A = _stack(A9)
    J[:, :3, :3] = A
    J[:, :3, 3:] = _stack(B)
    J[:, 3:, :3] = 0.0
    J[:, 3:, 3:] = A
    return r, J


def Jlog6(H):
    """Jacobians (N, 6, 6) of log6 at homogeneous H (N, 4, 4)."""
    return log6_and_jacobian(H)[1]
