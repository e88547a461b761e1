"""Crocoddyl / mim_solvers oracle: build the *same* problem natively and solve it.

This module is optional.  Crocoddyl and mim_solvers are imported lazily inside the
functions, so ``import pinddp.bench.oracle`` works without them; :func:`available` says
whether they can be used.  (They need pinocchio 4.0.0: see docs/design.md section 6.)

Conventions are those of docs/design.md section 1, realised with Crocoddyl 3.2.1 classes:

* forward dynamics: ``DifferentialActionModelFreeFwdDynamics`` + ``ActuationModelFull``.
  Crocoddyl calls ``pinocchio.aba`` / ``computeABADerivatives`` on the model, and
  Pinocchio 4 ABA/CRBA/RNEA already include ``model.armature`` (talos_arm has
  armature 0.1 on six joints).  So ``model.armature`` is honoured exactly once; we do
  NOT call Crocoddyl's own ``set_armature`` (that would add it a second time).
* inverse dynamics: ``DifferentialActionModelFreeInvDynamics`` + ``ActuationModelFull``:
  ``nu = nv``, the control IS the joint acceleration ``u = a``; torques
  ``tau = RNEA(q, v, a)`` (armature included).  With full actuation there is no
  residual constraint (the "tau" equality only exists for under-actuated models).
  Cost kinds act on that control: ``control`` is ``r = a - a_ref`` and
  ``control_gravity`` is Crocoddyl's ``r = tau_RNEA(q, v, a) - g(q)``.
* integrators: ``IntegratedActionModelEuler`` (symplectic: v+ = v + dt a,
  q+ = q (+) dt v+; running cost = dt * l(x, u)) and ``IntegratedActionModelRK`` with
  ``RKType.four``.  NOTE: Crocoddyl's RK4 integrates the cost over the stages:
  cost = dt/6 (l(y0,u) + 2 l(y1,u) + 2 l(y2,u) + l(y3,u)) with
  y0 = x, y_i = x (+) dt c_i k_{i-1}, c = (0, 1/2, 1/2, 1), k_i = (v_i, a_i); the control
  is held constant over the interval.  It is NOT dt * l(x, u) at the knot.
* terminal model: the same differential model with the terminal cost sum, integrated
  with dt = 0: the terminal cost is the plain sum of w_T * 0.5 ||r||^2 (not scaled by
  dt).  Crocoddyl evaluates control-dependent terminal terms without u:
  ``control`` gives r = 0, ``control_gravity`` gives r = -g(q).
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import InputError

__all__ = [
    "available",
    "build_crocoddyl_problem",
    "solve_fddp",
    "solve_csqp_joint_limits",
    "problem_calc",
    "default_initial_guess",
]


def _import():
    """Import pinocchio first (required before mim_solvers), then crocoddyl."""
    import pinocchio  # noqa: F401  (must come first)
    import crocoddyl

    return crocoddyl


def available() -> bool:
    """True when crocoddyl and mim_solvers can both be imported."""
    try:
        _import()
        import mim_solvers  # noqa: F401
    except Exception:  # pragma: no cover - depends on the environment
        return False
    return True


# --------------------------------------------------------------------------- #
# Problem construction
# --------------------------------------------------------------------------- #
def _rotation(model, x0, frame_id, rot):
    import pinocchio as pin

    if rot is None:
        return np.eye(3)
    if isinstance(rot, str):
        if rot != "initial":
            raise InputError(f"rotation must be 'initial', None or a 3x3 list, got {rot!r}")
        data = model.createData()
        pin.framesForwardKinematics(model, data, np.asarray(x0)[: model.nq])
        return data.oMf[frame_id].rotation.copy()
    R = np.asarray(rot, dtype=float)
    if R.shape != (3, 3):
        raise InputError(f"rotation must be 3x3, got shape {R.shape}")
    return R


def _frame_id(model, spec):
    name = spec.get("frame")
    if name is None:
        raise InputError(f"cost {spec.get('kind')!r} needs a 'frame'")
    if not model.existFrame(name):
        raise InputError(f"unknown frame {name!r}")
    return model.getFrameId(name)


def _make_residual(croc, state, model, x0, spec, nu, dynamics):
    import pinocchio as pin

    kind = spec["kind"]
    if kind == "frame_placement":
        fid = _frame_id(model, spec)
        R = _rotation(model, x0, fid, spec.get("rotation"))
        p = np.asarray(spec.get("translation", np.zeros(3)), dtype=float)
        return croc.ResidualModelFramePlacement(state, fid, pin.SE3(R, p), nu)
    if kind == "frame_translation":
        fid = _frame_id(model, spec)
        p = np.asarray(spec.get("translation", np.zeros(3)), dtype=float)
        return croc.ResidualModelFrameTranslation(state, fid, p, nu)
    if kind == "frame_rotation":
        fid = _frame_id(model, spec)
        R = _rotation(model, x0, fid, spec.get("rotation"))
        return croc.ResidualModelFrameRotation(state, fid, R, nu)
    if kind == "frame_velocity":
        fid = _frame_id(model, spec)
        vref = np.asarray(spec.get("velocity", np.zeros(6)), dtype=float)
        return croc.ResidualModelFrameVelocity(
            state, fid, pin.Motion(vref), pin.ReferenceFrame.LOCAL, nu
        )
    if kind == "state":
        ref = spec.get("reference")
        xref = np.asarray(x0 if ref is None else ref, dtype=float)
        return croc.ResidualModelState(state, xref, nu)
    if kind == "control":
        ref = spec.get("reference")
        uref = np.zeros(nu) if ref is None else np.asarray(ref, dtype=float)
        return croc.ResidualModelControl(state, uref)
    if kind == "control_gravity":
        return croc.ResidualModelControlGrav(state, nu)
    raise InputError(
        f"unknown cost kind {kind!r}; allowed: frame_placement, frame_translation, "
        "frame_rotation, frame_velocity, state, control, control_gravity"
    )


def _cost_sums(croc, state, model, x0, costs, nu, dynamics):
    running = croc.CostModelSum(state, nu)
    terminal = croc.CostModelSum(state, nu)
    for i, spec in enumerate(costs):
        w = float(spec.get("weight", 0.0) or 0.0)
        wT = float(spec.get("terminal_weight", 0.0) or 0.0)
        name = f"{i}_{spec['kind']}"
        if w != 0.0:
            res = _make_residual(croc, state, model, x0, spec, nu, dynamics)
            running.addCost(name, croc.CostModelResidual(state, res), w)
        if wT != 0.0:
            res = _make_residual(croc, state, model, x0, spec, nu, dynamics)
            terminal.addCost(name, croc.CostModelResidual(state, res), wT)
    return running, terminal


def _differential(croc, state, actuation, cost_sum, dynamics, constraints=None):
    if dynamics == "forward":
        if constraints is None:
            return croc.DifferentialActionModelFreeFwdDynamics(state, actuation, cost_sum)
        return croc.DifferentialActionModelFreeFwdDynamics(
            state, actuation, cost_sum, constraints
        )
    if dynamics == "inverse":
        if constraints is None:
            return croc.DifferentialActionModelFreeInvDynamics(state, actuation, cost_sum)
        return croc.DifferentialActionModelFreeInvDynamics(
            state, actuation, cost_sum, constraints
        )
    raise InputError(f"dynamics must be 'forward' or 'inverse', got {dynamics!r}")


def _integrate(croc, dam, dt, integrator):
    if integrator == "euler":
        return croc.IntegratedActionModelEuler(dam, dt)
    if integrator == "rk4":
        return croc.IntegratedActionModelRK(dam, croc.RKType.four, dt)
    raise InputError(f"integrator must be 'euler' or 'rk4', got {integrator!r}")


def _build(model, x0, T, dt, costs, integrator, dynamics, constraints_factory=None, nthreads=1):
    croc = _import()
    x0 = np.asarray(x0, dtype=float).copy()
    if x0.shape != (model.nq + model.nv,):
        raise InputError(f"x0 must have nq + nv = {model.nq + model.nv} entries, got {x0.shape}")
    state = croc.StateMultibody(model)
    actuation = croc.ActuationModelFull(state)
    nu = model.nv  # full actuation (forward: torques, inverse: accelerations)
    running_costs, terminal_costs = _cost_sums(croc, state, model, x0, costs, nu, dynamics)
    rc = tc = None
    if constraints_factory is not None:
        rc, tc = constraints_factory(croc, state, nu)
    running_dam = _differential(croc, state, actuation, running_costs, dynamics, rc)
    terminal_dam = _differential(croc, state, actuation, terminal_costs, dynamics, tc)
    running = _integrate(croc, running_dam, dt, integrator)
    terminal = _integrate(croc, terminal_dam, 0.0, integrator)
    problem = croc.ShootingProblem(x0, [running] * int(T), terminal)
    if nthreads is not None:
        problem.nthreads = int(nthreads)
    return problem


def build_crocoddyl_problem(
    model, x0, T, dt, costs, integrator="euler", dynamics="forward", nthreads=1
):
    """Build the Crocoddyl ``ShootingProblem`` equivalent to a pinddp problem.

    ``costs`` is a list of dicts in the task-file format (docs/design.md section 2); a term
    with ``weight`` != 0 is a running term, one with ``terminal_weight`` != 0 a
    terminal term.  All ``T`` running knots share one action model (as in
    Crocoddyl's examples: the datas are still distinct per knot).

    ``nthreads`` sets ``problem.nthreads`` (Crocoddyl's OpenMP threads; its default is
    2).  The default 1 gives a fair single-thread reference and avoids the 10x
    slow-down from oversubscription on a loaded 2-core machine; ``None`` keeps
    Crocoddyl's default.
    """
    return _build(model, x0, T, dt, costs, integrator, dynamics, nthreads=nthreads)


# --------------------------------------------------------------------------- #
# Solving / evaluating
# --------------------------------------------------------------------------- #
def default_initial_guess(problem):
    """The default guess (docs/design.md section 1): xs = [x0] * (T + 1), us = quasi-static controls at x0.

    For forward dynamics Crocoddyl's quasiStatic gives g(q0) (v = 0, a = 0), for
    inverse dynamics it gives a = 0.
    """
    x0 = np.array(problem.x0)
    T = problem.T
    xs = [x0.copy() for _ in range(T + 1)]
    us = [np.array(u) for u in problem.quasiStatic([x0.copy() for _ in range(T)])]
    return xs, us


def _as_lists(init_xs, init_us, problem):
    if init_xs is None or init_us is None:
        dxs, dus = default_initial_guess(problem)
        init_xs = dxs if init_xs is None else init_xs
        init_us = dus if init_us is None else init_us
    return [np.asarray(x, float).copy() for x in init_xs], [np.asarray(u, float).copy() for u in init_us]


def solve_fddp(problem, max_iter=200, th_stop=None, init_xs=None, init_us=None, is_feasible=False):
    """Solve with Crocoddyl's native SolverFDDP (default settings except th_stop).

    Returns dict(xs (T+1, nx), us (T, nu), cost, iterations, time_s, converged,
    stop, max_gap).  ``iterations`` is Crocoddyl's iteration count as reported by
    its callbacks (one per backward pass + line search); with convergence at
    iteration index k the count is k + 1.  ``time_s`` times ``solve()`` only.
    """
    croc = _import()
    solver = croc.SolverFDDP(problem)
    if th_stop is not None:
        solver.th_stop = float(th_stop)
    xs0, us0 = _as_lists(init_xs, init_us, problem)
    counter = _IterCounter(croc)
    solver.setCallbacks([counter])
    t0 = time.perf_counter()
    converged = bool(solver.solve(xs0, us0, int(max_iter), bool(is_feasible)))
    elapsed = time.perf_counter() - t0
    xs = np.array(solver.xs)
    us = np.array(solver.us)
    cost, gaps = problem_calc(problem, xs, us)
    return dict(
        xs=xs,
        us=us,
        cost=float(cost),
        solver_cost=float(solver.cost),
        iterations=counter.n,
        time_s=elapsed,
        converged=converged,
        stop=float(solver.stop),
        max_gap=float(np.abs(gaps).max()) if gaps.size else 0.0,
        history=counter.history,
    )



def _IterCounter(croc):
    class IterCounter(croc.CallbackAbstract):
        def __init__(self):
            croc.CallbackAbstract.__init__(self)
            self.n = 0
            self.history = []

        def __call__(self, solver):
            self.n += 1
            self.history.append(
                dict(
                    iter=int(solver.iter),
                    cost=float(solver.cost),
                    stop=float(solver.stop),
                    step=float(solver.stepLength),
                    preg=float(solver.preg),
                    feasible=bool(solver.isFeasible),
                )
            )

    return IterCounter()


def problem_calc(problem, xs, us):
    """Cost and gaps of a trajectory, computed by Crocoddyl.

    Runs ``ShootingProblem.calc(xs, us)`` and returns (total_cost, gaps) with gaps
    shaped (T + 1, ndx): gaps[0] = x0 (-) xs[0], gaps[t+1] = f(xs[t], us[t]) (-) xs[t+1]
    (``a (-) b`` = ``state.diff(b, a)``, the tangent vector taking b to a), which is the
    sign used by Crocoddyl's FDDP for ``fs``.
    """
    xs = [np.asarray(x, float).copy() for x in xs]
    us = [np.asarray(u, float).copy() for u in us]
    T = problem.T
    if len(xs) != T + 1 or len(us) != T:
        raise InputError(f"need T + 1 = {T + 1} states and T = {T} controls")
    cost = problem.calc(xs, us)
    models = problem.runningModels
    datas = problem.runningDatas
    state = problem.terminalModel.state
    gaps = np.zeros((T + 1, state.ndx))
    gaps[0] = state.diff(xs[0], np.array(problem.x0))
    for t in range(T):
        gaps[t + 1] = models[t].state.diff(xs[t + 1], np.array(datas[t].xnext))
    return float(cost), gaps


def _joint_limit_bounds(model, q_lower, q_upper):
    """Bounds on r = x (-) x_neutral (size ndx) enforcing q_lower <= q <= q_upper.

    For 1-dof joints with nq == nv (revolute, prismatic) the tangent coordinate of
    x (-) neutral is q itself; other joints (continuous, free-flyer, spherical) and
    the velocity half are unbounded.
    """
    ndx = 2 * model.nv
    lb = np.full(ndx, -np.inf)
    ub = np.full(ndx, np.inf)
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq == 1 and jm.nv == 1:
            lb[jm.idx_v] = q_lower[jm.idx_q]
            ub[jm.idx_v] = q_upper[jm.idx_q]
    return lb, ub


def solve_csqp_joint_limits(
    model,
    x0,
    T,
    dt,
    costs,
    integrator="euler",
    dynamics="forward",
    q_lower=None,
    q_upper=None,
    max_iter=200,
    init_xs=None,
    init_us=None,
):
    """Solve with mim_solvers SolverCSQP (default settings) under hard joint limits.

    The constraint ``q_lower <= q <= q_upper`` (defaults: the model's
    ``lowerPositionLimit`` / ``upperPositionLimit``) is a
    ``ConstraintModelResidual(ResidualModelState(x_neutral))`` on every running knot
    and on the terminal knot; only 1-dof revolute/prismatic joints get finite bounds.
    Returns dict(xs, us, cost, iterations, time_s, converged, max_violation, KKT,
    constraint_norm, gap_norm, qp_iters).
    """
    import pinocchio as pin

    croc = _import()
    import mim_solvers

    q_lower = np.asarray(model.lowerPositionLimit if q_lower is None else q_lower, float)
    q_upper = np.asarray(model.upperPositionLimit if q_upper is None else q_upper, float)
    lb, ub = _joint_limit_bounds(model, q_lower, q_upper)
    x_neutral = np.concatenate([pin.neutral(model), np.zeros(model.nv)])

    def factory(croc_, state, nu):
        mgrs = []
        for _ in range(2):
            mgr = croc_.ConstraintModelManager(state, nu)
            res = croc_.ResidualModelState(state, x_neutral, nu)
            mgr.addConstraint("joint_limits", croc_.ConstraintModelResidual(state, res, lb, ub))
            mgrs.append(mgr)
        return mgrs[0], mgrs[1]

    problem = _build(model, x0, T, dt, costs, integrator, dynamics, factory)
    solver = mim_solvers.SolverCSQP(problem)
    xs0, us0 = _as_lists(init_xs, init_us, problem)
    t0 = time.perf_counter()
    converged = bool(solver.solve(xs0, us0, int(max_iter), False))
    elapsed = time.perf_counter() - t0
    xs = np.array(solver.xs)
    us = np.array(solver.us)
    cost, gaps = problem_calc(problem, xs, us)
    q = xs[:, : model.nq]
    viol = 0.0
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq == 1 and jm.nv == 1:
            i = jm.idx_q
            viol = max(viol, float(np.max(q_lower[i] - q[:, i])), float(np.max(q[:, i] - q_upper[i])))
    return dict(
        xs=xs,
        us=us,
        cost=float(cost),
        iterations=int(solver.iter),
        time_s=elapsed,
        converged=converged,
        max_violation=max(viol, 0.0),
        max_gap=float(np.abs(gaps).max()),
        KKT=float(solver.KKT),
        constraint_norm=float(solver.constraint_norm),
        gap_norm=float(solver.gap_norm),
        qp_iters=int(solver.qp_iters),
        problem=problem,
    )
