"""Hard friction cones ([[constraint]] kind = "friction_cone" / "wrench_cone" on a [gait] task,
pinddp.tasks.constraints.contact_constraints) and the contact-force outputs
(pinddp.multibody.contact_forces; --save forces_FOOT, --json max_cone_violation).

The solved forces are checked OUTSIDE pinddp: Pinocchio's constraintDynamics on the saved
(xs, us), with the gait's contact frames and Baumgarte gains (Kp 0, Kd 50) and the trot's
contact schedule written out here by hand."""
from __future__ import annotations

import copy
import json

import numpy as np
import pinocchio as pin
import pytest

from _core_helpers import ANYMAL_FEET
from pinddp.cli import main
from pinddp.core.action import ActionModel
from pinddp.core.costs import CostSum
from pinddp.errors import TaskError
from pinddp.multibody.contact_forces import (FrictionConeConstraint, cone_violation, force_arrays, knot_forces,
                                             max_cone_violation)
from pinddp.multibody.contacts import Contact3D, ContactDynamics
from pinddp.tasks.loader import load_task

LF, RF, LH, RH = ANYMAL_FEET
MU = 0.7
# a short trot: support S knots, RF + LH swing N knots, impulse, support S, LF + RH swing N, impulse
S, N = 2, 15
GAIT = {"kind": "trotting", "feet": list(ANYMAL_FEET), "dt": 0.01, "step_length": 0.1, "step_height": 0.1,
        "step_knots": N, "support_knots": S}
SOFT = {"name": "trot", "robot": {"model": "anymal", "q0": "standing"}, "gait": GAIT,
        "solver": {"name": "fddp", "max_iter": 100}}
HARD = {**SOFT, "name": "trot_hard", "constraint": [{"kind": "friction_cone", "mu": MU}]}


def schedule():
    """[(feet in contact, impulse?)] per running knot of the trot above (T = 2 S + 2 (N + 1))."""
    four = (list(ANYMAL_FEET), False)
    return ([four] * S + [([LF, RH], False)] * N + [([RF, LH], True)] + [four] * S
            + [([RF, LH], False)] * N + [([LF, RH], True)])


def solve_cli(doc, tmp_path, name):
    path = tmp_path / f"{name}.toml"
    path.write_text(_toml(doc))
    npz, js = tmp_path / f"{name}.npz", tmp_path / f"{name}.json"
    code = main(["solve", str(path), "--save", str(npz), "--json", str(js), "--quiet"])
    return code, dict(np.load(npz)), json.loads(js.read_text())


def _toml(doc) -> str:
    def value(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)
    lines = [f"name = {value(doc['name'])}"]
    for table in ("robot", "gait", "solver"):
        lines += [f"[{table}]"] + [f"{k} = {value(v)}" for k, v in doc[table].items()]
    for c in doc.get("constraint", []):
        lines += ["[[constraint]]"] + [f"{k} = {value(v)}" for k, v in c.items()]
    return "\n".join(lines) + "\n"


def pinocchio_forces(model, xs, us):
    """Per contact knot {foot: force (3,)}: pin.constraintDynamics with the gait's 3D contacts
    (LOCAL_WORLD_ALIGNED, Kp = 0, Kd = 50), tau = [0_6; u]; None at impulse knots."""
    data = model.createData()
    out = []
    for t, (feet, impulse) in enumerate(schedule()):
        if impulse:
            out.append(None)
            continue
        cms, cds = pin.StdVec_RigidConstraintModel(), pin.StdVec_RigidConstraintData()
        for foot in feet:
            frame = model.frames[model.getFrameId(foot)]
            cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, model, frame.parentJoint, frame.placement,
                                          pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            gains = cm.m_baumgarte_parameters
            gains.Kp, gains.Kd = 0.0, 50.0
            cm.setBaumgarteCorrectorParameters(gains)
            cms.append(cm)
            cds.append(cm.createData())
        pin.initConstraintDynamics(model, data, cms, cds)
        q, v = xs[t, :model.nq], xs[t, model.nq:]
        pin.constraintDynamics(model, data, q, v, np.r_[np.zeros(6), us[t]], cms, cds, pin.ProximalSettings(1e-12, 0.0, 1))
        out.append({foot: data.lambda_c[3 * i:3 * i + 3].copy() for i, foot in enumerate(feet)})
    return out


def true_cone_violation(f, mu):
    """max(0, ||f_t|| - mu f_z, -f_z) of a world-axes force (3,), written out again."""
    return max(0.0, float(np.hypot(f[0], f[1])) - mu * f[2], -f[2])


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cones")
    soft = solve_cli(SOFT, tmp, "soft")
    hard = solve_cli(HARD, tmp, "hard")
    return soft, hard


def test_hard_cone_trot_converges_inside_the_true_cone(solved, anymal):
    _, (code, saved, doc) = solved
    assert code == 0 and doc["converged"] and doc["solver"] == "al-fddp"
    assert doc["max_cone_violation"] is not None and doc["max_cone_violation"] <= 1e-4
    state, _ = anymal
    worst, checked = 0.0, 0
    for t, forces in enumerate(pinocchio_forces(state.model, saved["xs"], saved["us"])):
        for foot, f in (forces or {}).items():
            worst = max(worst, true_cone_violation(f, MU))
            # --save wrote the same force (NaN at every other knot of the foot)
            np.testing.assert_allclose(saved[f"forces_{foot}"][t], f, rtol=1e-9, atol=1e-9 * np.abs(f).max())
            checked += 1
    assert checked == 4 * 2 * S + 2 * 2 * N
    assert worst <= 1e-4, f"a contact force leaves the true cone by {worst} N"


def test_soft_cone_trot_leaves_the_true_cone(solved, anymal):
    """Crocoddyl's soft cone (a barrier cost) lets the forces out: measured 2.70 N here."""
    (code, saved, doc), (_, hard, hard_doc) = solved
    assert code == 0 and doc["converged"]
    state, _ = anymal
    worst = max(true_cone_violation(f, MU) for forces in pinocchio_forces(state.model, saved["xs"], saved["us"])
                if forces for f in forces.values())
    assert worst > 1.0
    assert doc["max_cone_violation"] == pytest.approx(worst, rel=1e-9)
    assert hard_doc["cost"] > doc["cost"]  # the hard cone costs something


def test_saved_forces_nan_outside_contact(solved):
    _, (_, saved, _) = solved
    for t, (feet, impulse) in enumerate(schedule()):
        for foot in ANYMAL_FEET:
            in_contact = foot in feet and not impulse
            assert np.isfinite(saved[f"forces_{foot}"][t]).all() == in_contact
            impact = foot in feet and impulse
            if f"impulses_{foot}" in saved:
                assert np.isfinite(saved[f"impulses_{foot}"][t]).all() == impact


def test_knot_forces_shapes_and_marks(anymal):
    task = load_task(SOFT)
    problem = task.build_problem()
    xs, us = problem.initial_guess()
    kf = knot_forces(problem, xs, us)
    assert len(kf) == problem.T
    for k, (feet, impulse) in zip(kf, schedule()):
        assert k.impulse == impulse
        assert sorted(k.frames[n] for n in k) == sorted(feet)
        assert all(f.shape == (3,) for f in k.values())
    # the quasi-static guess holds the robot up: total normal force = m g on the supports
    mass = sum(inertia.mass for inertia in anymal[0].model.inertias)
    assert sum(f[2] for f in kf[0].values()) == pytest.approx(mass * 9.81, rel=1e-6)
    arrays = force_arrays(problem, xs, us)
    assert arrays[f"forces_{LF}"].shape == (problem.T, 3)


def test_cone_violation_by_hand():
    assert cone_violation([3.0, 4.0, 10.0], 0.5) == 0.0            # ||f_t|| = 5 = mu f_n
    assert cone_violation([3.0, 4.0, 10.0], 0.4) == pytest.approx(1.0)
    assert cone_violation([0.0, 0.0, -2.0], 0.5) == pytest.approx(2.0)
    assert cone_violation([1.0, 0.0, 0.0], 0.5, normal=(1, 0, 0)) == 0.0
    assert cone_violation(np.r_[0.0, 0.0, 1.0, 5.0, 5.0, 5.0], 0.5) == 0.0  # a wrench: its force part


def test_no_contacts_no_cone_violation():
    problem = load_task("panda").build_problem()
    xs, us = problem.initial_guess()
    assert max_cone_violation(problem, xs, us) is None
    assert all(k == {} for k in knot_forces(problem, xs, us))


def test_exact_cone_constraint_jacobians_by_finite_differences(anymal):
    state, q = anymal
    rng = np.random.default_rng(3)
    dyn = ContactDynamics(state, contacts=[Contact3D(state, f, (0.0, 50.0)) for f in ANYMAL_FEET])
    cone = FrictionConeConstraint(state, dyn.nu, dyn, f"{LF}_contact", mu=0.3)
    am = ActionModel(dyn, CostSum(state, dyn.nu), 0.01, constraints=[cone])
    x = np.r_[q, 0.3 * rng.standard_normal(state.nv)]
    u = dyn.quasi_static(x) + 5.0 * rng.standard_normal(dyn.nu)

    def g(X, U):
        ad = am.create_data(1)
        am.calc(ad, X[None], U[None])
        cone.calc(ad.constraints[0], ad, X[None], U[None])
        return ad.constraints[0].g[0].copy()

    ad = am.create_data(1)
    am.calc_diff(ad, x[None], u[None])
    cd = ad.constraints[0]
    cone.calc_diff(cd, ad, x[None], u[None])
    h = 1e-6
    Gx = np.array([(g(state.integrate(x, h * e), u) - g(state.integrate(x, -h * e), u)) / (2 * h)
                   for e in np.eye(state.ndx)]).T
    Gu = np.array([(g(x, u + h * e) - g(x, u - h * e)) / (2 * h) for e in np.eye(dyn.nu)]).T
    scale = np.abs(Gx).max()
    np.testing.assert_allclose(cd.Gx[0], Gx, atol=1e-5 * scale)
    np.testing.assert_allclose(cd.Gu[0], Gu, atol=1e-5 * np.abs(Gu).max())
    # g <= 0 exactly where the force leaves the exact cone (its value: mu f_n - ||f_t|| up to eps)
    f = ad.dyn.f[0, dyn.contact_slice(f"{LF}_contact")]
    assert cd.g[0, 0] == pytest.approx(0.3 * f[2] - np.hypot(f[0], f[1]), abs=1e-9)


def test_pyramid_and_constraint_names():
    doc = copy.deepcopy(HARD)
    doc["constraint"] = [{"kind": "friction_cone", "mu": 0.5, "nf": 8, "feet": [LF]},
                         {"kind": "friction_cone", "name": "rest"}]
    problem = load_task(doc).build_problem()
    names = {c.name: c.nc for m in problem.running_models for c in m.constraints}
    assert names == {f"friction_cone_{LF}": 9, f"rest_{LF}": 1, f"rest_{RF}": 1, f"rest_{LH}": 1, f"rest_{RH}": 1}
    for m, (feet, impulse) in zip(problem.running_models, schedule()):
        on = sorted(c.name.split("_", 1)[1] for c in m.constraints if c.name.startswith("rest_"))
        assert on == ([] if impulse else sorted(feet))
    assert not problem.terminal_model.constraints
    # knots sharing a model still share one: the constrained copies are as few as the originals
    plain = load_task(SOFT).build_problem()
    assert len(problem.segments) == len(plain.segments)


@pytest.mark.parametrize("table, match", [
    ({"kind": "friction_cone", "mu": 0.0}, r"\(friction_cone\)\.mu must be > 0, got 0\.0"),
    ({"kind": "friction_cone", "mu": -0.5}, r"\.mu must be > 0, got -0\.5"),
    ({"kind": "friction_cone", "feet": ["base"]}, r"\.feet: 'base' is in contact at no knot.*LF_FOOT"),
    ({"kind": "friction_cone", "feet": ["LF_FOT"]}, r"did you mean 'LF_FOOT'"),
    ({"kind": "friction_cone", "nf": 5}, r"\.nf: .* must be even"),
    ({"kind": "friction_cone", "knots": "all"}, r"\.knots: .*use knots = \"running\""),
    ({"kind": "wrench_cone"}, r"wrench cone needs a 6D \(sole\) contact; 'LF_FOOT' is a point contact"),
    ({"kind": "joint_position_limits"}, r"a \[gait\] task .* takes only the contact-force constraints"),
])
def test_bad_cone_tables(table, match):
    doc = copy.deepcopy(SOFT)
    doc["constraint"] = [table]
    with pytest.raises(TaskError, match=match) as err:
        load_task(doc)
    assert "\n" not in str(err.value)


def test_friction_cone_on_a_fixed_base_task():
    doc = {"name": "arm", "robot": {"model": "panda", "q0": "default"}, "problem": {"T": 5, "dt": 0.01},
           "cost": [{"kind": "control", "weight": 1.0}], "constraint": [{"kind": "friction_cone", "mu": 0.5}]}
    with pytest.raises(TaskError, match=r"friction_cone constrains contact forces.*\[gait\] task.*'forward'"):
        load_task(doc)


def test_wrench_cone_rows_on_talos_soles_match_crocoddyl():
    """The hard wrench cone on a short talos walk: one bound set per sole at every contact
    knot, g = the finite rows of A w - lb, ub - A w with Crocoddyl's WrenchCone A, lb, ub.
    (A solve converges too, measured: step_knots 6, 60 iterations in 7 AL rounds, the exact
    cone kept to 2.5e-7 N; not run here, too slow for the suite.)"""
    croc = pytest.importorskip("crocoddyl")
    right, left = "right_sole_link", "left_sole_link"
    doc = {"name": "walk", "robot": {"model": "talos_legs", "q0": "half_sitting"},
           "gait": {"kind": "biped_walking", "feet": [right, left], "dt": 0.03, "step_length": 0.3,
                    "step_height": 0.05, "step_knots": 6, "support_knots": 2},
           "constraint": [{"kind": "wrench_cone", "mu": 0.6, "box": [0.2, 0.1]}]}
    problem = load_task(doc).build_problem()
    xs, us = problem.initial_guess()
    cone = croc.WrenchCone(np.eye(3), 0.6, np.array([0.2, 0.1]), 4, True, 0.0, np.inf)
    lo, hi = np.isfinite(cone.lb), np.isfinite(cone.ub)
    checked = 0
    for t, m in enumerate(problem.running_models):
        if not m.constraints:
            continue
        ad = problem.knot_data(t)
        m.calc(ad, xs[t:t + 1], us[t:t + 1])
        assert sorted(c.name for c in m.constraints) == sorted(
            f"wrench_cone_{problem.state.model.frames[c.frame_id].name}" for c in m.dynamics.contacts)
        for c, cd in zip(m.constraints, ad.constraints):
            c.calc(cd, ad, xs[t:t + 1], us[t:t + 1])
            w = ad.dyn.f[0, m.dynamics.contact_slice(c.residual.contact)]
            Aw = cone.A @ w
            np.testing.assert_allclose(cd.g[0], np.r_[Aw[lo] - cone.lb[lo], cone.ub[hi] - Aw[hi]],
                                       atol=1e-9 * np.abs(w).max())
            checked += 1
    assert checked == 2 * 2 * 2 + 2 * 6  # double supports (2 feet) and single supports (1 foot)
