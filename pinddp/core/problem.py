"""The shooting problem: x0, T running knots and a terminal knot, apart from any solver.

`ShootingProblem(x0, running, terminal, T)` takes one running `ActionModel` used at
every knot, or a list of T models (knots that share a model object are evaluated
together, so a list of one repeated model costs the same as the single model).
`ProblemData` holds the stacked arrays the solvers read:

    xnext (T, nx)       f(xs[t], us[t])
    fs    (T+1, ndx)    gaps: fs[0] = x0 (-) xs[0], fs[t+1] = f(xs[t], us[t]) (-) xs[t+1]
    Fx (T, ndx, ndx), Fu (T, ndx, nu)
    cost (T+1,)         running costs (already times dt) and the terminal cost
    Lx (T+1, ndx), Lxx (T+1, ndx, ndx), Lu (T, nu), Lxu (T, ndx, nu), Luu (T, nu, nu)
"""
from __future__ import annotations

import numpy as np

from .action import ActionModel
from .shared import SharedTerms
from ..errors import InputError
from ..validation import as_array, as_int

__all__ = ["ShootingProblem", "ProblemData"]


class ProblemData:
    def __init__(self, problem: "ShootingProblem"):
        T, nx, ndx, nu = problem.T, problem.state.nx, problem.state.ndx, problem.nu
        self.segments = [(m, a, b, m.create_data(b - a)) for m, a, b in problem.segments]
        self.terminal = problem.terminal_model.create_data(1)
        self.single = len(self.segments) == 1
        if self.single:  # the stacks are the segment's own buffers: no copies
            d = self.segments[0][3]
            self.xnext, self.Fx, self.Fu = d.xnext, d.Fx, d.Fu
            self.Lu, self.Lxu, self.Luu = d.Lu, d.Lxu, d.Luu
        else:  # stacks over all running knots, filled from the segments by `collect`
            shapes = {"xnext": (nx,), "Fx": (ndx, ndx), "Fu": (ndx, nu), "Lu": (nu,), "Lxu": (ndx, nu),
                      "Luu": (nu, nu)}
            for name, shape in shapes.items():
                setattr(self, name, np.zeros((T, *shape)))
        self.cost = np.zeros(T + 1)
        self.Lx = np.zeros((T + 1, ndx))
        self.Lxx = np.zeros((T + 1, ndx, ndx))
        self.fs = np.zeros((T + 1, ndx))
        self.shared = problem.shared.create_data(self)
        self.runs = [] if self.single else [_TimedRun(self, members, holes)
                                            for members, holes in _timed_runs(self.segments)]
        self.in_run = {i for run in self.runs for i in run.members}
        self.in_hole = {i for run in self.runs for i in run.holes}

    def collect(self, derivatives: bool) -> None:
        """Copy the segments' results into the stacks (running) and the terminal row (the
        Fx, Fu of segments in a `_TimedRun` are formed in the stacks: `form_runs`)."""
        for i, (_, a, b, d) in enumerate(self.segments):
            self.cost[a:b] = d.cost
            if not self.single:
                self.xnext[a:b] = d.xnext
            if derivatives:
                self.Lx[a:b] = d.Lx
                self.Lxx[a:b] = d.Lxx
                if not self.single:
                    if i not in self.in_run and i not in self.in_hole:  # (a hole's: after its run's pass)
                        self.Fx[a:b], self.Fu[a:b] = d.Fx, d.Fu
                    self.Lu[a:b], self.Lxu[a:b], self.Luu[a:b] = d.Lu, d.Lxu, d.Luu
        dT = self.terminal
        self.cost[-1] = dT.cost[0]
        if derivatives:
            self.Lx[-1] = dT.Lx[0]
            self.Lxx[-1] = dT.Lxx[0]

    def form_runs(self, xs) -> None:
        """Fx, Fu of the knots of every `_TimedRun`, once collected (xnext in the stacks)."""
        for run in self.runs:
            run.form(self, xs)


# a run steps over at most this many knots of other integrators (a gait's touch-down
# knot): formed with the run (3-4 us a knot) and then overwritten by their own, against
# the 30-45 us of fixed set-up a separate pass costs (the talos jump's landed phase)
MAX_HOLE = 2


def _timed_runs(segments) -> list:
    """The runs (member segment indices, hole segment indices) of two or more segments
    whose integrators can form their Jacobians over a stack (`jacobians`: symplectic
    Euler) with one class and dt, adjacent or apart by holes: segments of other
    integrators of at most MAX_HOLE knots in all between two members."""
    runs, run, holes, pending = [], [], [], []
    for i, (m, a, b, _) in enumerate(segments):  # (segments are running knots: each has an integrator)
        fits = hasattr(m.integrator, "jacobians")
        if run and fits:
            m0 = segments[run[-1]][0]
            if type(m.integrator) is type(m0.integrator) and m.dt == m0.dt:
                run.append(i)
                holes += pending
                pending = []
                continue
        if run and not fits and sum(segments[j][2] - segments[j][1] for j in pending) + b - a <= MAX_HOLE:
            pending.append(i)  # a hole, if a member follows
            continue
        if len(run) > 1:
            runs.append((run, holes))
        run, holes, pending = ([i] if fits else []), [], []
    if len(run) > 1:
        runs.append((run, holes))
    return runs


class _TimedRun:
    """Segments (adjacent, or apart by holes) whose integrator's Jacobians (Fx, Fu) are
    formed in one pass over all their knots lo..hi, into the problem's stacks: each segment's pass pays a fixed
    numpy set-up (on the talos jump's three first segments, 217 us as three passes, 128
    as one). The accelerations' derivatives are gathered by copy into buffers of the run.
    Holes (short segments of other integrators between members, `_timed_runs`) are formed
    with the run, then their own Fx, Fu overwrite those rows."""

    def __init__(self, pdata: ProblemData, members, holes=()):
        self.members, self.holes = members, list(holes)
        first, last = pdata.segments[members[0]], pdata.segments[members[-1]]
        self.model, self.lo, self.hi = first[0], first[1], last[2]
        n, dyn = self.hi - self.lo, first[3].integ.dyn
        self.da_dx = np.zeros((n, *dyn.da_dx.shape[1:]))
        self.da_du = np.zeros((n, *dyn.da_du.shape[1:]))

    def form(self, pdata: ProblemData, xs) -> None:
        lo, hi, m = self.lo, self.hi, self.model
        for i in self.members:
            _, a, b, d = pdata.segments[i]
            self.da_dx[a - lo:b - lo] = d.integ.dyn.da_dx
            self.da_du[a - lo:b - lo] = d.integ.dyn.da_du
        nq = m.state.nq
        m.integrator.jacobians(pdata.Fx[lo:hi], pdata.Fu[lo:hi], self.da_dx, self.da_du, xs[lo:hi],
                               pdata.xnext[lo:hi, nq:], m.state, m.dt)
        for i in self.holes:  # their rows were formed with the run's scheme (zero da there): their own
            _, a, b, d = pdata.segments[i]
            pdata.Fx[a:b], pdata.Fu[a:b] = d.Fx, d.Fu


MAX_BYTES = 4 << 30  # the solver's per-knot buffers must fit in a few GiB


def _check_size(T: int, ndx: int, nu: int, constrained: bool = False) -> None:
    """InputError when the stacked buffers of T knots (derivatives, Riccati) would need
    more than MAX_BYTES: a typo such as T = 1e9 fails here, not in the allocator."""
    # Measured (tracemalloc peak of build + a 2-iteration solve, T = 2500 minus T = 500):
    # FDDP ur5 (ndx 12, nu 6) 28.0 kB/knot, panda (14, 7) 35.8, tiago_dual (28, 14) 124.8,
    # double_pendulum (4, 2) 6.6; with the URDF joint/torque limits (the AL's two more
    # problem datas and the constraint stacks) ur5 60.0, panda 78.7, tiago_dual 290.5.
    # Fitted: words * 2.1 (x 5 constrained) + 4.6 kB, words = the buffers' 8-byte entries.
    words = 6 * ndx * ndx + 4 * ndx * nu + 3 * nu * nu + 8 * (ndx + nu)
    per_knot = int(8 * words * (5.0 if constrained else 2.1)) + 4600
    need = per_knot * (T + 1)
    if need > MAX_BYTES:
        raise InputError(f"the horizon T = {T} needs about {need / 2**30:.3g} GiB of solver buffers "
                         f"(ndx = {ndx}, nu = {nu}); allowed: at most {MAX_BYTES / 2**30:.0f} GiB, "
                         f"i.e. T <= {MAX_BYTES // per_knot - 1}")


class ShootingProblem:
    """x0: (nx,); running: ActionModel or list of T ActionModels; terminal: ActionModel."""

    def __init__(self, x0, running, terminal: ActionModel, T: int | None = None):
        if T is not None:
            T = as_int(T, "the horizon T (number of running knots)", low=1)
            if isinstance(terminal, ActionModel) and isinstance(running, ActionModel):
                _check_size(T, terminal.state.ndx, running.nu,  # before a list of T models
                            bool(running.constraints or terminal.constraints))
        if isinstance(running, ActionModel):
            if T is None:
                raise InputError("give the horizon T with a single running model")
            models = [running] * T
        elif isinstance(running, (list, tuple)):
            models = list(running)
            if T is not None and T != len(models):
                raise InputError(f"T = {T} but {len(models)} running models were given")
        else:
            raise InputError(f"running must be an ActionModel or a list of T ActionModels, got {type(running).__name__}")
        if len(models) < 1:
            raise InputError(f"the horizon T must be >= 1, got {len(models)} running models")
        bad = [type(m).__name__ for m in [*models, terminal] if not isinstance(m, ActionModel)]
        if bad:
            raise InputError(f"running and terminal models must be ActionModel instances, got {bad[0]}")
        _check_size(len(models), terminal.state.ndx, models[0].nu)
        if not terminal.terminal:
            raise InputError("the terminal model must be built with terminal=True")
        self.state = terminal.state
        self.nu = models[0].nu
        for m in models:
            if m.state is not self.state or m.nu != self.nu or m.terminal:
                raise InputError("running models must share the terminal model's state and nu, and not be terminal")
        self.T = len(models)
        self.running_models = models
        self.terminal_model = terminal
        self.x0 = x0  # checked by the property
        self.segments = []  # (model, start, end) runs of knots sharing one model object
        start = 0
        for t in range(1, self.T + 1):
            if t == self.T or models[t] is not models[start]:
                self.segments.append((models[start], start, t))
                start = t
        # cost terms whose residual and activation objects several segments carry: evaluated
        # once over all their knots (pinddp.core.shared), skipped by the segments
        self.shared = SharedTerms(self)

    @property
    def x0(self) -> np.ndarray:
        """The initial state (nx,); assigning it (MPC) runs the same checks as the constructor."""
        return self._x0

    @x0.setter
    def x0(self, value) -> None:
        self._x0 = self.state.check(value, "x0").copy()

    def create_data(self) -> ProblemData:
        return ProblemData(self)

    # -- guesses ---------------------------------------------------------------------
    def check_trajectory(self, xs, us, what: str = "warm start"):
        """(xs, us) as float arrays of shapes (T+1, nx), (T, nu); InputError naming `what`
        and the shapes otherwise."""
        T, nx, nu = self.T, self.state.nx, self.nu
        xs = as_array(xs, f"{what} xs", (T + 1, nx), shape_text=f"(T+1, nx) = ({T + 1}, {nx})")
        us = as_array(us, f"{what} us", (T, nu), shape_text=f"(T, nu) = ({T}, {nu})")
        return xs, us

    def _trajectory(self, xs, us):
        """(xs, us) for an evaluation: arrays of the right shapes pass at the cost of a
        shape comparison (the solvers call this every iteration); anything else goes
        through `check_trajectory` (a clear error, not numpy's broadcasting one)."""
        if (type(xs) is np.ndarray and type(us) is np.ndarray and xs.shape == (self.T + 1, self.state.nx)
                and us.shape == (self.T, self.nu)):
            return xs, us
        return self.check_trajectory(xs, us, "trajectory")

    def warm_start(self, xs=None, us=None):
        """Checked copies of a warm start; a missing part comes from `initial_guess`."""
        if xs is None or us is None:
            gx, gu = self.initial_guess()
            xs = gx if xs is None else xs
            us = gu if us is None else us
        xs, us = self.check_trajectory(xs, us)
        return xs.copy(), us.copy()

    def quasi_static(self, x=None) -> np.ndarray:
        """Controls (nu,) that keep x (x0 by default) at zero acceleration, as the first
        knot's dynamics define them (`quasi_static`: e.g. the gravity torques)."""
        return self.running_models[0].dynamics.quasi_static(self.x0 if x is None else self.state.check(x, "x"))

    def initial_guess(self):
        """docs/design.md section 1: xs = [x0] * (T+1), us[t] = the quasi-static controls at x0
        of knot t's dynamics (the gravity torques; zeros at an impulse knot)."""
        xs = np.tile(self.x0, (self.T + 1, 1))
        if len(self.segments) == 1:
            return xs, np.tile(self.quasi_static(), (self.T, 1))
        us = np.empty((self.T, self.nu))
        known = {}  # one quasi-static solve per dynamics model
        for m, a, b in self.segments:
            if id(m.dynamics) not in known:
                known[id(m.dynamics)] = m.dynamics.quasi_static(self.x0)
            us[a:b] = known[id(m.dynamics)]
        return xs, us

    # -- evaluation --------------------------------------------------------------------
    def _gaps(self, data: ProblemData, xs) -> None:
        st = self.state
        if st.vector_space:  # two subtractions (state.diff's general set-up costs more)
            np.subtract(self.x0, xs[0], out=data.fs[0])
            np.subtract(data.xnext, xs[1:], out=data.fs[1:])
            return
        data.fs[0] = st.diff(xs[0], self.x0)
        data.fs[1:] = st.diff(xs[1:], data.xnext)

    def _evaluate(self, data: ProblemData, xs, us, derivatives: bool, dynamics_ready: bool = False,
                  gaps: bool = True) -> float:
        xs, us = self._trajectory(xs, us)
        skipped = self.shared.skipped
        in_run = data.in_run
        for i, (m, a, b, d) in enumerate(data.segments):
            if derivatives:
                m.calc_diff(d, xs[a:b], us[a:b], dynamics_ready, skip=skipped(a), jacobians=i not in in_run)
            else:
                m.calc(d, xs[a:b], us[a:b], skip=skipped(a))
        terminal = self.terminal_model
        (terminal.calc_diff if derivatives else terminal.calc)(data.terminal, xs[-1:], skip=skipped(self.T))
        data.collect(derivatives)
        if derivatives:
            data.form_runs(xs)
        self.shared.add(data.shared, data, xs, us, derivatives)
        if gaps:
            self._gaps(data, xs)
        return float(data.cost.sum())

    def calc(self, data: ProblemData, xs, us) -> float:
        """Total cost of (xs, us) and the gaps data.fs. xs: (T+1, nx), us: (T, nu)."""
        return self._evaluate(data, xs, us, False)

    def calc_diff(self, data: ProblemData, xs, us, dynamics_ready: bool = False, gaps: bool = True) -> float:
        """Values, gaps and derivatives of every knot at (xs, us); returns the total cost.
        dynamics_ready: the running knots' dynamics derivatives and frames at (xs, us) are
        in data already (the solver's accepted forward pass computed them); gaps=False:
        data.fs is left as it is (the caller knows the gaps: a rollout that closed them)."""
        return self._evaluate(data, xs, us, True, dynamics_ready, gaps)

    def step(self, data: ProblemData, xs, us, t: int) -> np.ndarray:
        """f(xs[t], us[t]) for knot t alone (frames for its cost gathered on the way)."""
        for m, a, b, d in data.segments:
            if a <= t < b:
                return m.step(d, xs[a:b], us[a:b], t - a)
        raise InputError(f"knot t = {t} outside the running knots 0 .. {self.T - 1}")

    def knot_data(self, t: int):
        """An ActionData of running knot t alone (N = 1) for its model, with t's position in
        its segment as `rows` (per-knot references take that row; evaluate it with
        xs[t:t+1], us[t:t+1])."""
        for m, a, b in self.segments:
            if a <= t < b:
                return m.create_data(1, rows=[t - a])
        raise InputError(f"knot t = {t} outside the running knots 0 .. {self.T - 1}")

    def costs_after_steps(self, data: ProblemData, xs, us) -> float:
        """Total cost once `step` has run every knot of (xs, us)."""
        xs, us = self._trajectory(xs, us)
        skipped = self.shared.skipped
        for m, a, b, d in data.segments:
            m.calc_costs(d, xs[a:b], us[a:b], skip=skipped(a))
        self.terminal_model.calc(data.terminal, xs[-1:], skip=skipped(self.T))
        data.collect(False)
        self.shared.add(data.shared, data, xs, us, False)
        return float(data.cost.sum())

    def rollout(self, us, data: ProblemData | None = None) -> np.ndarray:
        """xs (T+1, nx) of the dynamics from x0 under the controls us (T, nu)."""
        data = data or self.create_data()
        us = as_array(us, "controls us", (self.T, self.nu), shape_text=f"(T, nu) = ({self.T}, {self.nu})")
        xs = np.zeros((self.T + 1, self.state.nx))
        xs[0] = self.x0
        for t in range(self.T):
            xs[t + 1] = self.step(data, xs, us, t)
        return xs
