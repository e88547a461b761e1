"""Task files: TOML (or a dict) -> validated `Task` -> pinddp problem and solver.

The format is docs/design.md section 2. Everything a task names is checked by `load_task` before
any solve: unknown keys (with the closest valid one), types, lengths, finiteness, signs,
and the names the robot must know (frames, joints, reference configurations). Errors are
`TaskError` (or the more precise `RobotNotFound` / `FrameNotFound` / `JointNotFound`),
each message starting with where the problem is (`panda.toml: [[cost]] #2 ...`).

    task = load_task("panda")                 # a bundled robot, a path, or a dict
    problem, solver = task.build()            # fresh objects, ready to solve
    result = solve_task(task, solver="ddp")   # TaskResult: xs, us, cost, converged, ...

pinddp.tasks.schema checks the tables into the fields of a `Task`; this module builds the
API objects (problem, solver) from them and solves, so it is only the translation from
the file format to the Python API.
"""
from __future__ import annotations

import dataclasses
import logging
import pathlib
import tomllib
from typing import Any, Callable, Sequence

import numpy as np

from ..core.action import ActionModel
from ..core.constraints import start_infeasibility
from ..core.costs import CostSum
from ..core.problem import ShootingProblem
from ..errors import InputError, TaskError, closest, names_list
from ..multibody.contact_forces import force_arrays, knot_forces, max_cone_violation
from ..multibody.dynamics import ForwardDynamics, InverseDynamics
from ..multibody.limit_report import limit_excess
from ..multibody.residuals import (ControlGravityResidual, ControlResidual, FramePlacementResidual,
                                   FrameRotationResidual, FrameTranslationResidual, FrameVelocityResidual,
                                   StateResidual)
from ..multibody.robots import Robot, load_robot
from ..multibody.state import StateMultibody
from ..solvers import SOLVERS, ALOptions, SolverOptions
from .catalogue import bundled_tasks
from .constraints import build_constraints, contact_constraints
from .gaits import GaitSpec, build_gait, require_floating_base
from .initial_guess import solve_with_guess
from .schema import CostSpec, parse_task

__all__ = ["Task", "TaskResult", "load_task", "solve_task", "jsonable"]

log = logging.getLogger(__name__)


# -- the validated task ------------------------------------------------------------------
@dataclasses.dataclass
class Task:
    """A validated task (docs/design.md section 2). `robot` is loaded on first use and cached.

    model / urdf: robot source; q0: SRDF name or (nq,) list; T: knots; dt: [s];
    costs: CostSpec list; constraints: the [[constraint]] tables (pinddp.tasks.constraints
    checks them against the robot); solver: "ddp" | "fddp"; max_iter: iteration budget of the whole solve.
    """

    name: str
    source: str
    model: str | None
    urdf: str | None
    package_dirs: tuple
    locked_joints: tuple
    q0: Any
    T: int
    dt: float
    integrator: str
    dynamics: str
    costs: list[CostSpec]
    constraints: list
    solver: str = "fddp"
    max_iter: int = 100
    second_order: bool = False
    th_stop: float | None = None
    initial_guess: str = "static"  # pinddp.tasks.initial_guess.GUESSES
    al_options: dict = dataclasses.field(default_factory=dict)
    description: str = ""
    tables: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)  # as read
    gait: GaitSpec | None = None  # a [gait] task (pinddp.tasks.gaits): no costs of its own
    _robot: Robot | None = dataclasses.field(default=None, repr=False, compare=False)

    # -- the robot ------------------------------------------------------------------------
    @property
    def robot(self) -> Robot:
        if self._robot is None:
            try:
                self._robot = load_robot(self.model, urdf=self.urdf, package_dirs=self.package_dirs,
                                         locked_joints=self.locked_joints)
            except TaskError:
                raise
            except InputError as exc:  # RobotNotFound, JointNotFound, URDF problems: keep the class
                raise type(exc)(f"{self.source}: [robot]: {exc}") from None
        return self._robot

    @property
    def x0(self) -> np.ndarray:
        robot = self.robot
        try:
            q0 = robot.configuration(self.q0)
        except InputError as exc:
            raise TaskError(f"{self.source}: [robot].q0: {exc}") from None
        return np.concatenate([q0, np.zeros(robot.model.nv)])

    # -- building ------------------------------------------------------------------------
    def build_problem(self) -> ShootingProblem:
        """A fresh ShootingProblem (its models carry the constraints, if any)."""
        robot = self.robot
        if self.gait is not None:
            require_floating_base(self.gait, robot)  # before x0: a fixed base is what is wrong first
            problem = build_gait(self.gait, robot, self.x0)
            try:  # the [[constraint]] tables of a gait: its contact-force constraints
                specs = [dict(c) for c in self.constraints]
                return contact_constraints(problem, specs) if specs else problem
            except TaskError as exc:
                raise TaskError(f"{self.source}: {exc}") from None
        state = StateMultibody(robot.model)
        x0 = self.x0
        dyn = ForwardDynamics(state) if self.dynamics == "forward" else InverseDynamics(state)
        running, terminal = CostSum(state, dyn.nu), CostSum(state, dyn.nu)
        for spec in self.costs:
            self._add_cost(spec, robot, state, dyn.nu, x0, running, terminal)
        c_run, c_term = self._constraints(robot, state, dyn, x0)
        run = ActionModel(dyn, running, self.dt, self.integrator, constraints=c_run)
        term = ActionModel(dyn, terminal, terminal=True, constraints=c_term)
        problem = ShootingProblem(x0, run, term, self.T)
        why = start_infeasibility(problem, self.al_options.get("tol_violation", ALOptions.tol_violation))
        if why:  # x0 is fixed: refused now rather than after the AL rounds find it out
            raise TaskError(f"{self.source}: {why}")
        return problem

    def _constraints(self, robot, state, dyn, x0):
        if not self.constraints:
            return [], []
        try:
            running, terminal = build_constraints(robot, state, dyn, [dict(c) for c in self.constraints], x0=x0)
        except TaskError as exc:
            raise TaskError(f"{self.source}: {exc}") from None
        except InputError as exc:
            raise type(exc)(f"{self.source}: [[constraint]]: {exc}") from None
        return list(running), list(terminal)

    def _add_cost(self, spec: CostSpec, robot, state, nu, x0, running, terminal):
        where, p = spec.where, spec.params
        if spec.kind.startswith("frame_"):
            try:
                fid = robot.frame_id(p["frame"])
            except InputError as exc:
                raise type(exc)(f"{where}.frame: {exc}") from None
        if spec.kind in ("frame_placement", "frame_rotation"):
            rot = p.get("rotation", "initial")
            if isinstance(rot, str):  # "initial": the frame's orientation at q0
                rot = robot.frame_placement(fid, x0[: state.nq]).rotation
        if spec.kind == "frame_placement":
            make = lambda: FramePlacementResidual(state, nu, fid, p["translation"], rot)
        elif spec.kind == "frame_translation":
            make = lambda: FrameTranslationResidual(state, nu, fid, p["translation"])
        elif spec.kind == "frame_rotation":
            make = lambda: FrameRotationResidual(state, nu, fid, rot)
        elif spec.kind == "frame_velocity":
            make = lambda: FrameVelocityResidual(state, nu, fid, p.get("velocity", np.zeros(6)))
        elif spec.kind == "state":
            ref = p.get("reference")
            if ref is not None and ref.shape != (state.nx,):
                raise TaskError(f"{where}.reference must have nx = nq + nv = {state.nx} entries "
                                f"for robot {robot.name!r}, got {ref.size}")
            make = lambda: StateResidual(state, nu, x0 if ref is None else ref)
        elif spec.kind == "control":
            ref = p.get("reference")
            if ref is not None and ref.shape != (nu,):
                raise TaskError(f"{where}.reference must have nu = {nu} entries for robot "
                                f"{robot.name!r}, got {ref.size}")
            make = lambda: ControlResidual(state, nu, ref)
        else:  # control_gravity
            if self.dynamics != "forward":
                raise TaskError(f"{where}: control_gravity compares torques with g(q); with "
                                "dynamics = \"inverse\" the controls are accelerations: use kind = \"control\"")
            make = lambda: ControlGravityResidual(state, nu)
        try:
            if spec.weight > 0:
                running.add(spec.name, make(), spec.weight)
            if spec.terminal_weight > 0:
                terminal.add(spec.name, make(), spec.terminal_weight)
        except TaskError:
            raise
        except InputError as exc:
            raise TaskError(f"{where}: {exc}") from None

    def make_solver(self, problem: ShootingProblem, solver: str | None = None,
                    max_iter: int | None = None, callbacks: Sequence[Callable] = ()):
        """The solver of this task for `problem`: DDP/FDDP, wrapped in the Augmented
        Lagrangian loop when the problem has constraints."""
        name = self.solver if solver is None else solver
        if name not in SOLVERS:
            raise TaskError(f"unknown solver {name!r}{closest(name, SOLVERS)}; valid: {names_list(SOLVERS)}")
        budget = self.max_iter if max_iter is None else max_iter
        if not isinstance(budget, int) or isinstance(budget, bool) or budget < 0:
            raise TaskError(f"max_iter must be an integer >= 0, got {budget!r}")
        opts = {"max_iter": budget}
        if self.th_stop is not None:
            opts["th_stop"] = self.th_stop
        extra = {"second_order": True} if (self.second_order and name == "ddp") else {}
        if self.constraints and name != "al":  # the Augmented Lagrangian around the named solver
            extra["inner"], name = name, "al"
        if name == "al":
            extra.update(self.al_options)
        return SOLVERS[name](problem, SolverOptions(**opts), list(callbacks), **extra)

    def build(self, solver: str | None = None, max_iter: int | None = None,
              callbacks: Sequence[Callable] = ()):
        """(problem, solver), freshly built; `solver.solve()` runs the task."""
        problem = self.build_problem()
        return problem, self.make_solver(problem, solver, max_iter, callbacks)


def _read_toml(path: pathlib.Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise TaskError(f"{path.name}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise TaskError(f"cannot read task file {str(path)!r}: {exc.strerror or exc}") from None


def load_task(task, validate: bool = True) -> Task:
    """A Task from a path, a bundled robot name (`pinddp robots`), a dict, or a Task.

    validate: also load the robot and build the problem once, so that frame, joint,
    configuration and constraint errors surface now rather than at solve time.
    """
    if isinstance(task, Task):
        return task
    if isinstance(task, dict):
        src, name, doc, base = "task", str(task.get("name", "task")), task, None
    elif isinstance(task, (str, pathlib.Path)):
        path = pathlib.Path(task).expanduser()
        if path.is_file():
            src, name, base = path.name, path.stem, path.resolve().parent
            doc = _read_toml(path)
        else:
            text = str(task)
            bundled = bundled_tasks()
            looks_like_name = not (text.endswith(".toml") or "/" in text or "\\" in text)
            if looks_like_name and text in bundled:
                path = bundled[text]
                src, name, base = path.name, text, path.parent
                doc = _read_toml(path)
            elif path.is_dir():
                raise TaskError(f"{text!r} is a directory, not a task file: give a .toml file or a bundled robot name")
            elif looks_like_name:
                raise TaskError(f"unknown task {text!r}{closest(text, bundled)}: give a task file path "
                                f"or a bundled robot: {names_list(bundled, limit=100)}")
            else:
                raise TaskError(f"task file not found: {text!r}")
    else:
        raise TaskError(f"a task is a file path, a bundled robot name or a dict, got {type(task).__name__}")
    t = Task(**parse_task(doc, src, name, base), tables=doc)
    if validate:
        t.build_problem()
    return t


# -- solving -----------------------------------------------------------------------------
@dataclasses.dataclass
class TaskResult:
    """The outcome of `solve_task`. xs (T+1, nx), us (T, nu); cost: docs/design.md section 1 cost
    of (xs, us); max_violation: largest constraint violation (0 without constraints);
    multipliers: the AL multipliers (None without constraints); raw: the solver's result;
    limit_excess: the URDF-limit excess of (xs, us) (pinddp.multibody.limit_report.limit_excess)."""

    task: str
    robot: str
    solver: str
    converged: bool
    status: str
    iterations: int
    cost: float
    max_gap: float
    max_violation: float
    solve_time_s: float
    xs: np.ndarray
    us: np.ndarray
    history: list
    multipliers: Any = None
    message: str = ""
    raw: Any = dataclasses.field(default=None, repr=False)
    # the largest friction-cone violation [N] of the contact forces (None: no contacts) and the
    # forces by foot (pinddp.multibody.contact_forces: max_cone_violation, force_arrays)
    max_cone_violation: float | None = None
    contact_forces: dict | None = dataclasses.field(default=None, repr=False)
    limit_excess: dict | None = None
    initial_guess: str = "static"  # the guess the result came from: static | ik | init (a warm start)

    def to_json(self) -> dict:
        """The --json document (docs/design.md section 3)."""
        return {
            "task": self.task, "robot": self.robot, "solver": self.solver,
            "converged": bool(self.converged), "status": self.status,
            "iterations": int(self.iterations), "cost": float(self.cost),
            "max_gap": float(self.max_gap), "max_violation": float(self.max_violation),
            "solve_time_s": float(self.solve_time_s), "message": self.message, "initial_guess": self.initial_guess,
            "max_cone_violation": None if self.max_cone_violation is None else float(self.max_cone_violation),
            **({} if self.limit_excess is None else {"limit_excess": jsonable(self.limit_excess)}),
            "history": [jsonable(h) for h in self.history],
        }


def jsonable(v):
    """v with numpy scalars/arrays as Python values; non-finite floats stay floats (the
    writers make strict JSON of them: pinddp.tasks.outputs.strict, null plus a flag)."""
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    return v


def solve_task(task, solver: str | None = None, max_iter: int | None = None,
               callbacks: Sequence[Callable] = (), xs=None, us=None, multipliers=None) -> TaskResult:
    """Load (if needed), build and solve a task from the default guess (docs/design.md section 1).

    solver / max_iter override the task's [solver] table; callbacks: `cb(solver, record)`
    called after every iteration with the iteration's history record; xs (T+1, nx), us
    (T, nu): a warm start instead of the task's initial_guess (pinddp.tasks.results.load_init);
    multipliers: with it, the AL's multipliers to start from (pinddp.tasks.results.load_warm_start; a solver
    without constraints has none to start).
    """
    t = load_task(task)
    problem, s = t.build(solver, max_iter, callbacks)
    if xs is None and us is None:
        res, guess = solve_with_guess(s, problem, t.initial_guess)
    elif multipliers and isinstance(s, SOLVERS["al"]):
        res, guess = s.solve(xs, us, multipliers=multipliers), "init"
    else:
        res, guess = s.solve(xs, us), "init"
    forces = knot_forces(problem, res.xs, res.us)  # once, for both contact outputs
    return TaskResult(
        task=t.name, robot=t.robot.name, solver=getattr(res, "solver", solver or t.solver),
        converged=bool(res.converged), status=res.status, iterations=int(res.iterations),
        cost=float(res.cost), max_gap=float(res.max_gap),
        max_violation=float(getattr(res, "max_violation", 0.0)), solve_time_s=float(res.solve_time_s),
        xs=np.asarray(res.xs), us=np.asarray(res.us), history=list(res.history),
        multipliers=getattr(res, "multipliers", None), message=getattr(res, "message", ""), raw=res,
        max_cone_violation=max_cone_violation(problem, res.xs, res.us, forces=forces),
        contact_forces=force_arrays(problem, res.xs, res.us, forces=forces) or None,
        limit_excess=limit_excess(problem.state.model, problem.running_models[0].dynamics, res.xs, res.us),
        initial_guess=guess,
    )
