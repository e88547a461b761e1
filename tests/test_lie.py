"""pinddp.lie against Pinocchio (elementwise), a 50-digit oracle, and finite differences."""
from __future__ import annotations

from decimal import Decimal as D, localcontext

import numpy as np
import pinocchio as pin
import pytest

from pinddp import lie
from pinddp.errors import InputError

TOL = 1e-12
AXES = [
    np.array([1.0, 0.0, 0.0]),
    np.array([0.0, 1.0, 0.0]),
    np.array([0.0, 0.0, 1.0]),
    np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0),
    np.array([1.0, 1.0, 1.0]) / np.sqrt(3.0),
    np.array([-1.0, 2.0, -3.0]) / np.sqrt(14.0),
]
# Angles where pin switches formula or is singular; the band 1e-4 .. 1e-1 is tested apart.
EDGE_ANGLES = [0.0, 1e-12, 1e-9, 1e-5, 1e-4, 0.5, np.pi - 1e-3, np.pi - 1e-6, np.pi - 1e-9, np.pi]


def random_rotations(rng, n):
    """Haar-distributed rotations from random unit quaternions."""
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return np.array([pin.Quaternion(*qi).toRotationMatrix() for qi in q])  # (w, x, y, z)


def edge_rotations(rng):
    axes = AXES + [a / np.linalg.norm(a) for a in rng.normal(size=(4, 3))]
    return np.array([pin.exp3(t * a) for t in EDGE_ANGLES for a in axes] + [np.eye(3)])


@pytest.fixture(scope="module")
def rotations():
    rng = np.random.default_rng(0)
    return np.concatenate([random_rotations(rng, 300), edge_rotations(rng)])


@pytest.fixture(scope="module")
def translations(rotations):
    return np.random.default_rng(1).normal(size=(len(rotations), 3))


def test_skew_exp3(rotations):
    rng = np.random.default_rng(2)
    w = np.concatenate([rng.normal(size=(50, 3)), 1e-9 * rng.normal(size=(5, 3)), np.zeros((1, 3))])
    S = lie.skew(w)
    v = rng.normal(size=w.shape)
    np.testing.assert_allclose(np.einsum("kij,kj->ki", S, v), np.cross(w, v), atol=1e-15)
    np.testing.assert_allclose(lie.exp3(w), [pin.exp3(x) for x in w], rtol=0, atol=TOL)
    out = np.empty((len(w), 3, 3))
    assert lie.exp3(w, out=out) is out


def test_log3_matches_pin(rotations):
    w = lie.log3(rotations)
    np.testing.assert_allclose(w, [pin.log3(R) for R in rotations], rtol=0, atol=TOL)
    assert np.all(np.linalg.norm(w, axis=1) <= np.pi + 1e-15)
    # Just short of theta = pi - 3.5e-3 (pin's switch to its singular formula) pin's log3,
    # hence ours, is only good to ~eps / sin(theta)^2, about 4e-11.
    np.testing.assert_allclose(lie.exp3(w), rotations, rtol=0, atol=1e-10)


def test_log3_exactly_pi_is_a_valid_log():
    R = np.array([pin.exp3(np.pi * a) for a in AXES])
    w = lie.log3(R)
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), np.pi, atol=1e-15)
    np.testing.assert_allclose(lie.exp3(w), R, atol=1e-14)


def test_Jlog3_matches_pin(rotations):
    w, theta = lie.log3(rotations, return_theta=True)
    Jp = np.array([pin.Jlog3(R) for R in rotations])
    np.testing.assert_allclose(lie.Jlog3(w, theta), Jp, rtol=0, atol=TOL)
    small = np.linalg.norm(w, axis=1) < 3.0  # away from pi |w| is theta to round-off
    np.testing.assert_allclose(lie.Jlog3(w[small]), Jp[small], rtol=0, atol=TOL)


def test_log6_Jlog6_match_pin(rotations, translations):
    Ms = [pin.SE3(R, p) for R, p in zip(rotations, translations)]
    np.testing.assert_allclose(
        lie.log6(rotations, translations), [pin.log6(M).vector for M in Ms], rtol=0, atol=TOL
    )
    np.testing.assert_allclose(
        lie.Jlog6(rotations, translations), [pin.Jlog6(M) for M in Ms], rtol=0, atol=TOL
    )
    l6, J6 = lie.log6_Jlog6(rotations, translations)
    np.testing.assert_array_equal(l6, lie.log6(rotations, translations))
    np.testing.assert_array_equal(J6, lie.Jlog6(rotations, translations))


# --------------------------------------------------------------- 50-digit oracle


def _dsincos(x: D):
    s, c, term, k = D(0), D(0), D(1), 0
    while True:  # term = x^k / k!
        if k % 4 == 0:
            c += term
        elif k % 4 == 1:
            s += term
        elif k % 4 == 2:
            c -= term
        else:
            s -= term
        k += 1
        term = term * x / k
        if abs(term) < D("1e-60"):
            return s, c


def _oracle(w, p):
    """pin's closed forms of log6 (linear part), Jlog3 and Jlog6, evaluated in 50 digits."""
    with localcontext() as ctx:
        ctx.prec = 50
        w = [D(float(x)) for x in w]
        p = [D(float(x)) for x in p]
        t = sum(x * x for x in w).sqrt()
        st, ct = _dsincos(t)
        st_1mct = st / (1 - ct)
        a = 1 / (t * t) - st_1mct / (2 * t)
        d = t * st_1mct / 2
        sk = lambda v: [[D(0), -v[2], v[1]], [v[2], D(0), -v[0]], [-v[1], v[0], D(0)]]  # noqa: E731
        eye = [[D(int(i == j)) for j in range(3)] for i in range(3)]
        sw, sp = sk(w), sk(p)
        A = [[a * w[i] * w[j] + d * eye[i][j] + sw[i][j] / 2 for j in range(3)] for i in range(3)]
        beta = 1 / (t * t) - st / (2 * t * (1 - ct))
        bdot = -2 / t**4 + (1 + st / t) / (t * t * 2 * (1 - ct))
        wTp = sum(x * y for x, y in zip(w, p))
        v3 = [bdot * wTp * w[i] - (t * t * bdot + 2 * beta) * p[i] for i in range(3)]
        C = [
            [v3[i] * w[j] + beta * w[i] * p[j] + wTp * beta * eye[i][j] + sp[i][j] / 2 for j in range(3)]
            for i in range(3)
        ]
        B = [[sum(C[i][k] * A[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
        J6 = np.zeros((6, 6))
        J6[:3, :3] = J6[3:, 3:] = np.array(A, dtype=float)
        J6[:3, 3:] = np.array(B, dtype=float)
        wxp = [w[1] * p[2] - w[2] * p[1], w[2] * p[0] - w[0] * p[2], w[0] * p[1] - w[1] * p[0]]
        lin = [t * st_1mct / 2 * p[i] - wxp[i] / 2 + beta * wTp * w[i] for i in range(3)]
        return np.array(lin, dtype=float), np.array(A, dtype=float), J6


def test_small_angle_band_against_oracle():
    """1e-4 < theta < 1e-1: pin's 1 - cos(theta) and -2/theta^4 cancel (errors up to ~1e-5 in
    Jlog6); pinddp stays at round-off.  Wherever pinddp and pin differ, pin is the one off."""
    rng = np.random.default_rng(3)
    angles = [1.3e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 0.099, 0.11, 0.3]
    w_gen = np.array([t * a / np.linalg.norm(a) for t in angles for a in rng.normal(size=(3, 3))])
    R = lie.exp3(w_gen)
    p = rng.normal(size=(len(R), 3))
    w, theta = lie.log3(R, return_theta=True)
    l6, J6 = lie.log6_Jlog6(R, p)
    J3 = lie.Jlog3(w, theta)
    for k in range(len(R)):
        lin_o, J3_o, J6_o = _oracle(w[k], p[k])
        M = pin.SE3(R[k], p[k])
        ours = [l6[k, :3] - lin_o, J3[k] - J3_o, J6[k] - J6_o]
        pins = [pin.log6(M).linear - lin_o, pin.Jlog3(R[k]) - J3_o, pin.Jlog6(M) - J6_o]
        for e_ours, e_pin in zip(ours, pins):
            assert np.abs(e_ours).max() < 1e-13, (angles[k // 3], np.abs(e_ours).max())
            assert np.abs(e_ours - e_pin).max() <= np.abs(e_pin).max() + 1e-13


# --------------------------------------------------------------- finite differences


@pytest.mark.parametrize("angle", [0.0, 1e-5, 0.7, 2.5, np.pi - 1e-3])
def test_Jlog6_finite_differences(angle):
    """d log6(M exp6(eps e_i)) / d eps, central differences through pin.exp6."""
    rng = np.random.default_rng(4)
    a = rng.normal(size=3)
    M = pin.SE3(pin.exp3(angle * a / np.linalg.norm(a)), rng.normal(size=3))
    h = 1e-6
    Mp = [M * pin.exp6(h * e) for e in np.eye(6)] + [M * pin.exp6(-h * e) for e in np.eye(6)]
    l6 = lie.log6(np.array([X.rotation for X in Mp]), np.array([X.translation for X in Mp]))
    J_fd = (l6[:6] - l6[6:]).T / (2 * h)
    J = lie.Jlog6(M.rotation[None], M.translation[None])[0]
    np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-7)


# --------------------------------------------------------------- relative placement, API


def test_se3_act_inv(rotations, translations):
    Mref = pin.SE3.Random()
    R_rel, p_rel = lie.se3_act_inv(Mref.rotation, Mref.translation, rotations, translations)
    for R, p, Rr, pr in zip(rotations, translations, R_rel, p_rel):
        Mr = Mref.actInv(pin.SE3(R, p))
        np.testing.assert_allclose(Rr, Mr.rotation, atol=1e-14)
        np.testing.assert_allclose(pr, Mr.translation, atol=1e-14)


def test_out_arguments_and_shape_errors(rotations, translations):
    n = len(rotations)
    out_l, out_J = np.empty((n, 6)), np.empty((n, 6, 6))
    l6, J6 = lie.log6_Jlog6(rotations, translations, out_log=out_l, out_J=out_J)
    assert l6 is out_l and J6 is out_J
    assert lie.Jlog6(rotations, translations, out=out_J) is out_J
    with pytest.raises(InputError, match=r"shape \(N, 3, 3\)"):
        lie.log3(np.eye(3))
    with pytest.raises(InputError, match="same number of knots"):
        lie.log6(rotations, translations[:-1])
    with pytest.raises(InputError, match="out for log6"):
        lie.log6(rotations, translations, out=np.empty((n, 3)))
