"""pinddp.multibody.se3 (stacked log3 / Jlog3 / log6 / Jlog6) against two independent sources:
Pinocchio, where its own formulas are well conditioned, and everywhere (including the
angle bands where Pinocchio's closed forms lose digits) the exponential map: scipy's expm
for the value and the inverse of its Frechet derivative (the right Jacobian of exp) for
the Jacobian."""
import numpy as np
import pinocchio as pin
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from pinddp.multibody import se3

PI = np.pi
# Angles where Pinocchio's formulas are accurate to ~1e-13: exactly 0, its Taylor regime,
# regular angles, and near pi (where se3 hands the axis extraction to pin.log3).
PIN_ANGLES = [0.0, 1e-12, 1e-10, 1e-8, 1e-6, 1e-5, 0.01, 0.3, 1.0, 2.0, 3.0,
              PI - 1e-3, PI - 1e-5, PI - 1e-7, PI - 1e-9, PI]
# Where Pinocchio itself loses digits (measured against the exp oracle below): its Jlog6
# for theta in 1e-4 .. 1e-2 (1 - cos theta cancellation; off by up to ~1e-5 just above
# 1.2e-4, its Taylor switch), its log6 near pi - 1e-2 (acos-based angle; ~1e-11).
HARD_ANGLES = [1e-4, 1.2e-4, 3e-4, 1e-3, 2.4e-3, 2.5e-3, 3e-3, PI - 0.1, PI - 1e-2, PI - 3.4e-3, PI - 3.6e-3]


def _poses(angles, rng, scale=1.0):
    n = rng.normal(size=(len(angles), 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    H = np.tile(np.eye(4), (len(angles), 1, 1))
    for i, (a, u) in enumerate(zip(angles, n)):
        H[i, :3, :3] = pin.exp3(a * u)
    H[:, :3, 3] = scale * rng.normal(size=(len(angles), 3))
    return H


def _skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def _hat6(xi):
    X = np.zeros((4, 4))
    X[:3, :3], X[:3, 3] = _skew(xi[3:]), xi[:3]
    return X


def _vee6(X):
    return np.r_[X[:3, 3], X[2, 1], X[0, 2], X[1, 0]]


def _jlog_oracle(xi, hat, vee):
    """Inverse of the right Jacobian of exp at xi: exp(xi + d) = exp(xi) exp(Jr d)."""
    X = hat(xi)
    cols = []
    for e in np.eye(len(xi)):
        E, L = scipy.linalg.expm_frechet(X, hat(e))
        cols.append(vee(np.linalg.solve(E, L)))
    return np.linalg.inv(np.array(cols).T)


def _check_against_exp(H, r, J, r3, J3):
    for h, xi, Jl, w, Jl3 in zip(H, r, J, r3, J3):
        # round-off relative to each array's largest entry
        assert np.allclose(scipy.linalg.expm(_hat6(xi)), h, rtol=0, atol=1e-13 * max(1.0, np.abs(h).max()))
        np.testing.assert_allclose(w, xi[3:], rtol=0, atol=1e-15 * max(1.0, np.abs(w).max()))
        ref6, ref3 = _jlog_oracle(xi, _hat6, _vee6), _jlog_oracle(w, _skew, lambda S: np.r_[S[2, 1], S[0, 2], S[1, 0]])
        np.testing.assert_allclose(Jl, ref6, rtol=0, atol=1e-13 * max(1.0, np.abs(ref6).max()))
        np.testing.assert_allclose(Jl3, ref3, rtol=0, atol=1e-13 * max(1.0, np.abs(ref3).max()))


def test_matches_pinocchio_on_random_and_edge_angles():
    rng = np.random.default_rng(0)
    angles = np.r_[PIN_ANGLES, rng.uniform(0.01, PI - 0.1, 200)]
    H = _poses(angles, rng)
    r, J = se3.log6_and_jacobian(H)
    w, J3 = se3.log3_and_jacobian(H[:, :3, :3])
    for ours, ref in ((r, [pin.log6(h).vector for h in H]), (J, [pin.Jlog6(pin.SE3(h)) for h in H]),
                      (w, [pin.log3(h[:3, :3]) for h in H]), (J3, [pin.Jlog3(h[:3, :3]) for h in H])):
        np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12 * max(1.0, np.abs(ref).max()))
    np.testing.assert_allclose(se3.log6(H), r, rtol=0, atol=1e-15 * max(1.0, np.abs(r).max()))  # another formula for v
    # the same code path as log3_and_jacobian / log6_and_jacobian, same input: bit-identical
    np.testing.assert_array_equal(se3.log3(H[:, :3, :3]), w)
    np.testing.assert_array_equal(se3.Jlog6(H), J)
    np.testing.assert_array_equal(se3.Jlog3(H[:, :3, :3]), J3)


@pytest.mark.parametrize("angles", [PIN_ANGLES, HARD_ANGLES], ids=["pinocchio-regimes", "hard-bands"])
def test_inverts_exp_and_its_derivative(angles):
    rng = np.random.default_rng(1)
    H = _poses(np.repeat(angles, 2), rng)  # >= 16 poses: the stacked path
    r, J = se3.log6_and_jacobian(H)
    w, J3 = se3.log3_and_jacobian(H[:, :3, :3])
    assert np.all(np.linalg.norm(w, axis=1) <= PI + 1e-12)
    _check_against_exp(H, r, J, w, J3)


@settings(max_examples=20, deadline=None)
@given(st.lists(st.floats(-12, np.log10(PI)), min_size=se3._PER_POSE_BELOW, max_size=20),
       st.integers(0, 2**32 - 1))
def test_hypothesis_any_angle(log_angles, seed):
    rng = np.random.default_rng(seed)
    H = _poses(np.minimum(10.0 ** np.array(log_angles), PI), rng)
    r, J = se3.log6_and_jacobian(H)
    w, J3 = se3.log3_and_jacobian(H[:, :3, :3])
    _check_against_exp(H, r, J, w, J3)


def test_shapes_and_out_buffers():
    rng = np.random.default_rng(2)
    H = _poses([0.7, 1e-3, PI - 1e-6], rng)
    R = H[:, :3, :3]
    r_out, J_out = np.full((3, 6), np.nan), np.full((3, 6, 6), np.nan)
    r, J = se3.log6_and_jacobian(H, out_r=r_out, out_J=J_out)
    assert r is r_out and J is J_out
    r2, J2 = se3.log6_and_jacobian(H)  # the same computation without out buffers: bit-identical
    np.testing.assert_array_equal(r, r2)
    np.testing.assert_array_equal(J, J2)
    w_out, J3_out = np.empty((3, 3)), np.empty((3, 3, 3))
    w, J3 = se3.log3_and_jacobian(R, out_r=w_out, out_J=J3_out)
    assert w is w_out and J3 is J3_out
    for n in (0, 1):
        assert se3.log6(H[:n]).shape == (n, 6) and se3.Jlog6(H[:n]).shape == (n, 6, 6)
        assert se3.log3(R[:n]).shape == (n, 3) and se3.Jlog3(R[:n]).shape == (n, 3, 3)


def test_small_stacks_agree_with_the_stacked_path():
    """Below _PER_POSE_BELOW poses Pinocchio runs pose by pose: same values as the
    stacked path at regular angles, written where the stacked path writes them."""
    rng = np.random.default_rng(3)
    n = se3._PER_POSE_BELOW
    H = _poses(rng.uniform(0.05, 3.0, n), rng)
    R = H[:, :3, :3]
    for small, big in ((se3.log6(H[:n - 1]), se3.log6(H)), (se3.Jlog6(H[:n - 1]), se3.Jlog6(H)),
                       (se3.log3(R[:n - 1]), se3.log3(R)), (se3.Jlog3(R[:n - 1]), se3.Jlog3(R))):
        np.testing.assert_allclose(small, big[:n - 1], rtol=0, atol=1e-12 * max(1.0, np.abs(big).max()))
