"""StateMultibody: diff / integrate and their Jacobians against Pinocchio and finite
differences on the manifold, on vector-space arms, kinova (nq != nv), a chain of unaligned
revolute / prismatic / continuous joints (numpy path, tangent_identity) and a free flyer."""
import functools

import numpy as np
import pinocchio as pin
import pytest

from _core_helpers import assert_jacobian, humanoid_model, random_states, robot, state_diff
import pinddp
from pinddp import InputError, StateMultibody

MODELS = ["talos_arm", "kinova", "unaligned", "humanoid"]

_LINK = ('<link name="{}"><inertial><mass value="1"/>'
         '<inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>')
# (URDF joint type, axis): continuous joints with unaligned axes become
# JointModelRevoluteUnboundedUnaligned, "1 0 0" JointModelRUBX
_CHAIN = [("continuous", "0.267 0.535 0.802"), ("revolute", "0.3 -1 0.2"), ("prismatic", "1 1 0"),
          ("continuous", "1 0 0"), ("revolute", "0 1 0"), ("continuous", "-0.6 0 0.8")]


@functools.lru_cache(maxsize=None)
def unaligned_model(extra: str = "") -> pin.Model:
    """A 6-joint chain (nq 9, nv 6) of unaligned continuous / revolute / prismatic joints;
    extra: one more joint type at the end ("floating", "planar")."""
    chain = _CHAIN + ([(extra, "0 0 1")] if extra else [])
    body = _LINK.format("l0")
    for i, (kind, axis) in enumerate(chain):
        limit = '<limit lower="-2" upper="2" effort="10" velocity="5"/>' if kind in ("revolute", "prismatic") else ""
        body += _LINK.format(f"l{i + 1}") + (
            f'<joint name="j{i}" type="{kind}"><parent link="l{i}"/><child link="l{i + 1}"/>'
            f'<origin xyz="0 0 0.1" rpy="0.1 0.2 0.3"/><axis xyz="{axis}"/>{limit}</joint>')
    return pin.buildModelFromXML(f'<robot name="chain">{body}</robot>')


def _state(name):
    if name == "humanoid":
        return StateMultibody(humanoid_model())
    if name == "unaligned":
        return StateMultibody(unaligned_model())
    return StateMultibody(robot(name).model)


@pytest.mark.parametrize("name, vector_space, tangent_identity", [
    ("talos_arm", True, True), ("ur5", True, True), ("kinova", False, True), ("unaligned", False, True),
    ("humanoid", False, False)])
def test_vector_space_detection(name, vector_space, tangent_identity):
    st = _state(name)
    assert st.vector_space is vector_space
    assert st.tangent_identity is tangent_identity
    assert st.nx == st.nq + st.nv and st.ndx == 2 * st.nv


def test_unaligned_model_has_the_joint_kinds_meant():
    kinds = [j.shortname() for j in unaligned_model().joints[1:]]
    assert kinds == ["JointModelRevoluteUnboundedUnaligned", "JointModelRevoluteUnaligned",
                     "JointModelPrismaticUnaligned", "JointModelRUBX", "JointModelRY",
                     "JointModelRevoluteUnboundedUnaligned"]


@pytest.mark.parametrize("extra", ["floating", "planar"])
def test_lie_groups_beyond_so2_keep_the_pinocchio_path(extra):
    st = StateMultibody(unaligned_model(extra))
    assert not st.vector_space and not st.tangent_identity
    rng = np.random.default_rng(7)
    X0, X1 = random_states(st, 3, rng), random_states(st, 3, rng)
    J0, J1 = st.Jdifference_q(X0[:, : st.nq], X1[:, : st.nq])
    for t in range(3):  # the state calls Pinocchio itself on these joints: the same code path, bit-identical
        np.testing.assert_array_equal(J1[t], pin.dDifference(st.model, X0[t, : st.nq], X1[t, : st.nq], pin.ARG1))
        np.testing.assert_array_equal(st.diff(X0, X1)[t, : st.nv],
                                      pin.difference(st.model, X0[t, : st.nq], X1[t, : st.nq]))


@pytest.mark.parametrize("name, lie_nv", [("talos_arm", 0), ("unaligned", 0), ("humanoid", 6),
                                          ("anymal", 6), ("floating", 12), ("planar", 9)])
def test_the_lead_block_holds_every_jacobian_entry_that_is_not_the_identity(name, lie_nv):
    """A free-flyer root over joints of identity Jacobians: Pinocchio's full Jacobians are
    diag(the root model's block, +-I); a Lie group deeper in the chain: the whole nv."""
    if name in ("floating", "planar"):
        st = StateMultibody(unaligned_model(name))
    elif name == "anymal":
        st = StateMultibody(pinddp.load_robot("anymal").model)
    else:
        st = _state(name)
    assert st.lie_nv == lie_nv
    if not lie_nv:
        assert st.Jintegrate_lead(np.zeros((1, st.nq)), np.zeros((1, st.nv))) == (None, None)
        return
    rng = np.random.default_rng(11)
    X0, X1 = random_states(st, 3, rng), random_states(st, 3, rng)
    dq = 3.0 * rng.standard_normal((3, st.nv))
    c, cq = lie_nv, st.lead_nq
    Jq, Jdq = st.Jintegrate_lead(X0[:, :st.nq], dq)
    for t in range(3):
        q0, q1 = X0[t, :st.nq], X1[t, :st.nq]
        for full, block, sign in (
                (pin.dIntegrate(st.model, q0, dq[t], pin.ARG0), Jq[t], 1.0),
                (pin.dIntegrate(st.model, q0, dq[t], pin.ARG1), Jdq[t], 1.0),
                (pin.dDifference(st.model, q0, q1, pin.ARG1),
                 pin.dDifference(st.lead_model, q0[:cq], q1[:cq], pin.ARG1), 1.0),
                (pin.dDifference(st.model, q0, q1, pin.ARG0),
                 pin.dDifference(st.lead_model, q0[:cq], q1[:cq], pin.ARG0), -1.0)):
            expected = sign * np.eye(st.nv)
            expected[:c, :c] = block
            np.testing.assert_allclose(full, expected, rtol=0, atol=1e-12 * max(1.0, np.abs(full).max()))


def _unit_angles(st, Q, angles):
    """Q with the (cos, sin) pairs of every unbounded revolute joint set to those angles."""
    Q = Q.copy()
    k = 0
    for j in st.model.joints[1:]:
        if j.nq == 2:
            Q[:, j.idx_q], Q[:, j.idx_q + 1] = np.cos(angles[:, k]), np.sin(angles[:, k])
            k += 1
    return Q


def _pin_rows(fun, model, A, B):
    return np.stack([fun(model, a, b) for a, b in zip(A, B)])


@pytest.mark.parametrize("name", ["kinova", "unaligned"])
def test_numpy_integrate_difference_match_pinocchio(name):
    """The numpy SO(2) formulas against pin.integrate / pin.difference knot by knot, incl.
    steps of several turns, angles and differences near +-pi, differences below 1e-8 rad
    (Pinocchio's acos / asin / 0 branches) and exactly antipodal pairs."""
    st = _state(name)
    model, nq, nv = st.model, st.nq, st.nv
    rng = np.random.default_rng(11)
    N = 200
    Q = random_states(st, N, rng)[:, :nq]
    m = sum(j.nq == 2 for j in model.joints[1:])
    assert m == 3
    near_pi = np.pi - rng.uniform(0, 1e-7, (N, m)) * rng.choice([-1, 1], (N, m))
    Q = np.concatenate([Q, _unit_angles(st, Q, near_pi * rng.choice([-1, 1], (N, m)))])
    # (cos, sin) pairs off the unit circle by 1e-5 (state.check accepts 1e-4): Pinocchio's
    # first-order renormalization in integrate and its asin / acos choice show there
    pairs = [i for j in model.joints[1:] if j.nq == 2 for i in (j.idx_q, j.idx_q + 1)]
    Qoff = Q[:N].copy()
    Qoff[:, pairs] *= 1.0 + 1e-5 * rng.choice([-1, 1], (N, 1))
    Q = np.concatenate([Q, Qoff])
    n = Q.shape[0]
    close = dict(rtol=1e-15, atol=1e-30)  # relative: tiny differences are compared too
    for scale in (1e-13, 1e-9, 1e-3, 0.5, np.pi, 20.0):
        DQ = scale * rng.uniform(-1, 1, (n, nv))
        Q1 = st.integrate_q(Q, DQ)
        np.testing.assert_allclose(Q1, ref := _pin_rows(pin.integrate, model, Q, DQ), rtol=0,
                                   atol=1e-15 * max(1.0, np.abs(ref).max()))
        np.testing.assert_allclose(st.difference_q(Q, Q1), _pin_rows(pin.difference, model, Q, Q1), **close)
        np.testing.assert_allclose(st.difference_q(Q1, Q), _pin_rows(pin.difference, model, Q1, Q), **close)
    # differences of exactly / almost +-pi, and antipodal pairs with a -0.0 cross product
    ang0 = rng.uniform(-np.pi, np.pi, (N, m))
    Q0 = _unit_angles(st, Q[:N], ang0)
    for d in (np.pi, -np.pi, np.pi - 1e-12, np.pi + 1e-12, 0.0):
        Q1 = _unit_angles(st, Q[N : 2 * N], ang0 + d)
        np.testing.assert_allclose(st.difference_q(Q0, Q1), _pin_rows(pin.difference, model, Q0, Q1),
                                   rtol=1e-15, atol=1e-30)
    Qa = _unit_angles(st, Q[:2], np.array([[np.pi] * m, [0.0] * m]))
    Qa[0, [j.idx_q + 1 for j in model.joints[1:] if j.nq == 2]] = 0.0  # (-1, 0) against (1, 0)
    Qb = Qa[::-1].copy()
    Qa, Qb = np.tile(Qa, (8, 1)), np.tile(Qb, (8, 1))  # 16 rows: the numpy path (fewer go to Pinocchio)
    # +-pi: the sign is what is checked, relative round-off allowed
    np.testing.assert_allclose(st.difference_q(Qa, Qb), _pin_rows(pin.difference, model, Qa, Qb),
                               rtol=1e-15, atol=1e-30)


@pytest.mark.parametrize("N", [5, 20])  # short stacks go to Pinocchio per knot, long ones to numpy
@pytest.mark.parametrize("name", ["kinova", "unaligned"])
def test_numpy_path_shapes_out_and_aliasing(name, N):
    st = _state(name)
    model, nq, nv = st.model, st.nq, st.nv
    rng = np.random.default_rng(12)
    Q = random_states(st, N, rng)[:, :nq]
    DQ = rng.uniform(-3, 3, (N, nv))
    ref = _pin_rows(pin.integrate, model, Q, DQ)
    tol = dict(rtol=0, atol=1e-15 * max(1.0, np.abs(ref).max()))  # round-off relative to the largest entry
    np.testing.assert_allclose(st.integrate_q(Q[0], DQ[0]), ref[0], **tol)  # (nq,)
    assert st.integrate_q(Q[0], DQ[0]).shape == (nq,) and st.difference_q(Q[0], ref[0]).shape == (nv,)
    # one q over a stack of dq, a stack of q with one dq
    np.testing.assert_allclose(st.integrate_q(Q[0], DQ), _pin_rows(pin.integrate, model, [Q[0]] * N, DQ),
                               **tol)
    np.testing.assert_allclose(st.integrate_q(Q, DQ[0]), _pin_rows(pin.integrate, model, Q, [DQ[0]] * N),
                               **tol)
    np.testing.assert_allclose(st.difference_q(Q[0], ref), _pin_rows(pin.difference, model, [Q[0]] * N, ref),
                               **tol)
    # out=, in place over q, and a non-contiguous out (the q block of a state stack)
    X = np.zeros((N, st.nx))
    assert st.integrate_q(Q, DQ, out=X[:, :nq]) is not None
    np.testing.assert_allclose(X[:, :nq], ref, **tol)
    Qc = Q.copy()
    st.integrate_q(Qc, DQ, out=Qc)
    np.testing.assert_allclose(Qc, ref, **tol)
    out1 = np.empty(nq)
    st.integrate_q(Q[1], DQ[1], out=out1)
    np.testing.assert_allclose(out1, ref[1], **tol)
    D = np.zeros((N, st.ndx))
    st.difference_q(Q, ref, out=D[:, :nv])
    np.testing.assert_allclose(D[:, :nv], _pin_rows(pin.difference, model, Q, ref), **tol)


@pytest.mark.parametrize("name", ["kinova", "unaligned"])
def test_tangent_jacobians_are_the_identity(name):
    """The fact tangent_identity rests on, checked against Pinocchio: dIntegrate = I, I and
    dDifference = -I, I for revolute, prismatic and unbounded revolute joints; the state's
    Jacobians are then None (identity) and Jdiff / Jintegrate the +-I blocks."""
    st = _state(name)
    model, nq, nv = st.model, st.nq, st.nv
    rng = np.random.default_rng(13)
    X0, X1 = random_states(st, 4, rng), random_states(st, 4, rng)
    dX = 5.0 * rng.standard_normal((4, st.ndx))
    assert st.Jintegrate_q(X0[:, :nq], dX[:, :nv]) == (None, None)
    assert st.Jdifference_q(X0[:, :nq], X1[:, :nq]) == (None, None)
    A, B = st.Jdiff(X0, X1)
    C, E = st.Jintegrate(X0, dX)
    for t in range(4):  # entries are 0 and +-1: 1e-15 is relative to 1
        q0, q1, dq = X0[t, :nq], X1[t, :nq], dX[t, :nv]
        np.testing.assert_allclose(A[t, :nv, :nv], pin.dDifference(model, q0, q1, pin.ARG0), rtol=0, atol=1e-15)
        np.testing.assert_allclose(B[t, :nv, :nv], pin.dDifference(model, q0, q1, pin.ARG1), rtol=0, atol=1e-15)
        np.testing.assert_allclose(C[t, :nv, :nv], pin.dIntegrate(model, q0, dq, pin.ARG0), rtol=0, atol=1e-15)
        np.testing.assert_allclose(E[t, :nv, :nv], pin.dIntegrate(model, q0, dq, pin.ARG1), rtol=0, atol=1e-15)


@pytest.mark.parametrize("name", MODELS)
def test_diff_integrate_match_pinocchio_and_invert(name):
    st = _state(name)
    rng = np.random.default_rng(1)
    X0, X1 = random_states(st, 4, rng), random_states(st, 4, rng)
    D = st.diff(X0, X1)
    nq, nv = st.nq, st.nv
    for t in range(4):
        np.testing.assert_allclose(D[t, :nv], pin.difference(st.model, X0[t, :nq], X1[t, :nq]), atol=1e-12)
        np.testing.assert_allclose(D[t, nv:], X1[t, nq:] - X0[t, nq:], atol=1e-12)
        np.testing.assert_allclose(st.diff(X0[t], X1[t]), D[t], atol=1e-12)  # one state == its row
    Y = st.integrate(X0, D)
    np.testing.assert_allclose(st.diff(Y, X1), 0, atol=1e-9 * max(1.0, np.abs(X1).max()))
    dx = rng.standard_normal((4, st.ndx)) * 0.3
    np.testing.assert_allclose(st.diff(X0, st.integrate(X0, dx)), dx, atol=1e-10)
    for t in range(4):
        np.testing.assert_allclose(st.integrate(X0[t], dx[t])[:nq], pin.integrate(st.model, X0[t, :nq], dx[t, :nv]),
                                   atol=1e-12)


@pytest.mark.parametrize("name", MODELS)
def test_Jdiff_finite_differences(name):
    st = _state(name)
    rng = np.random.default_rng(2)
    N, eps = 3, 1e-6
    X0, X1 = random_states(st, N, rng), random_states(st, N, rng)
    A, B = st.Jdiff(X0, X1)
    FA = np.zeros_like(A)
    FB = np.zeros_like(B)
    for j in range(st.ndx):
        e = np.zeros(st.ndx)
        e[j] = eps
        FA[:, :, j] = (st.diff(st.integrate(X0, e), X1) - st.diff(st.integrate(X0, -e), X1)) / (2 * eps)
        FB[:, :, j] = (st.diff(X0, st.integrate(X1, e)) - st.diff(X0, st.integrate(X1, -e))) / (2 * eps)
    assert_jacobian(A, FA, what="d diff / dx0")
    assert_jacobian(B, FB, what="d diff / dx1")


@pytest.mark.parametrize("name", MODELS)
def test_Jintegrate_finite_differences(name):
    st = _state(name)
    rng = np.random.default_rng(3)
    N, eps = 3, 1e-6
    X = random_states(st, N, rng)
    dX = 0.5 * rng.standard_normal((N, st.ndx))
    Y = st.integrate(X, dX)
    A, B = st.Jintegrate(X, dX)
    FA = np.zeros_like(A)
    FB = np.zeros_like(B)
    for j in range(st.ndx):
        e = np.zeros(st.ndx)
        e[j] = eps
        # output tangent at Y; perturb x on the manifold, dx in the vector space
        FA[:, :, j] = (state_diff(st, Y, st.integrate(st.integrate(X, e), dX))
                       - state_diff(st, Y, st.integrate(st.integrate(X, -e), dX))) / (2 * eps)
        FB[:, :, j] = (state_diff(st, Y, st.integrate(X, dX + e))
                       - state_diff(st, Y, st.integrate(X, dX - e))) / (2 * eps)
    assert_jacobian(A, FA, what="d integrate / dx")
    assert_jacobian(B, FB, what="d integrate / d dx")


def test_free_flyer_quaternion_stays_normalized():
    st = _state("humanoid")
    rng = np.random.default_rng(4)
    X = random_states(st, 3, rng)
    Y = st.integrate(X, 2.0 * rng.standard_normal((3, st.ndx)))
    np.testing.assert_allclose(np.linalg.norm(Y[:, 3:7], axis=1), 1.0, atol=1e-12)
    # a plain + would not do: the difference is not the coordinate difference
    assert not np.allclose(st.diff(X, Y)[:, : st.nv][:, :6], (Y - X)[:, :6])


def test_zero_and_check():
    st = _state("kinova")
    z = st.zero()
    np.testing.assert_array_equal(z[: st.nq], pin.neutral(st.model))
    np.testing.assert_array_equal(z[st.nq:], 0)
    with pytest.raises(InputError, match=r"\(15,\)"):
        st.check(np.zeros(14))
    with pytest.raises(InputError, match="non-finite"):
        st.check(np.full(st.nx, np.nan))


def test_helper_diff_agrees_with_pinocchio_away_from_zero():
    """state_diff (used by the finite differences) only differs from pin.difference in
    the < 1e-8 rad regime where Pinocchio 4.0.0 rounds unbounded-revolute differences to 0."""
    st = _state("kinova")
    rng = np.random.default_rng(5)
    X0, X1 = random_states(st, 4, rng), random_states(st, 4, rng)
    np.testing.assert_allclose(state_diff(st, X0, X1), st.diff(X0, X1), atol=1e-12)
