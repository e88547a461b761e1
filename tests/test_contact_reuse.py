"""The linearization at an accepted trial reuses the forward pass's constraintDynamics
(pinddp.multibody.contacts.ContactData.holds) and, at a touch-down knot, its
impulseDynamics: the same derivatives as a fresh linearization, to the last bit, and
only at the inputs the forward pass ran."""
import numpy as np

from pinddp.bench.gaits import QUICK_GAITS, build
from pinddp.solvers.fddp import FDDP

# (xnext: the next states the forward pass left; fs: the gaps formed from them)
FIELDS = ("Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu", "cost", "xnext", "fs")


def _trot():
    problem = build(QUICK_GAITS["anymal_trotting"], with_croc=False)[0]
    solver = FDDP(problem, th_stop=1e-9)
    solver.solve(*problem.initial_guess(), max_iter=2)
    return problem, solver


def _fresh(problem, xs, us):
    data = problem.create_data()
    problem.calc_diff(data, xs, us)
    return data


def test_accepted_trial_reuses_the_rollout_bit_for_bit():
    problem, solver = _trot()
    R = solver.riccati
    solver.rollout(solver.xs, solver.us, R.K, R.k, 0.5, problem.x0, None)
    xs, us = solver.xs_try.copy(), solver.us_try.copy()
    kinds = [m.dynamics.kind for m, _, _, _ in solver.data.segments]
    assert "contact" in kinds and "impulse" in kinds
    held = [d.dyn.holds(xs[a:b], us[a:b]) for m, a, b, d in solver.data.segments]
    assert all(held)
    problem.calc_diff(solver.data, xs, us)
    assert all(d.dyn.reused for _, _, _, d in solver.data.segments)
    ref = _fresh(problem, xs, us)
    for name in FIELDS:
        assert np.array_equal(getattr(solver.data, name), getattr(ref, name)), name


def test_other_inputs_are_computed_afresh():
    problem, solver = _trot()
    R = solver.riccati
    solver.rollout(solver.xs, solver.us, R.K, R.k, 0.5, problem.x0, None)
    xs, us = solver.xs_try.copy(), solver.us_try.copy()
    us[3] += 1e-3  # not what the rollout ran
    touchdown = next(a for m, a, _, _ in solver.data.segments if m.dynamics.kind == "impulse")
    xs[touchdown, -1] += 1e-3
    problem.calc_diff(solver.data, xs, us)
    assert not any(d.dyn.reused for _, a, b, d in solver.data.segments if a <= 3 < b or a == touchdown)
    ref = _fresh(problem, xs, us)
    for name in FIELDS:
        assert np.array_equal(getattr(solver.data, name), getattr(ref, name)), name
