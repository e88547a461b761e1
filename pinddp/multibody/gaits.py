"""Gait problems of legged robots: the knots, costs, weights and contact gains of Crocoddyl
3.2.1's `SimpleQuadrupedalGaitProblem` (walking, trotting, pacing, bounding, jumping on
four point feet) and `SimpleBipedGaitProblem` (walking, jumping on two 6D soles).

Every builder returns a `ShootingProblem` whose x0 is the given state; its default initial
guess (`initial_guess`: `xs = [x0] * (T+1)`, quasi-static controls) is Crocoddyl's
`quasiStatic` guess. A gait is a sequence of knots (time step dt [s]):

- support / swing / flight knots: contact dynamics on the supporting feet (Baumgarte
  Kp = 0, Kd = 50 for the quadruped's points, 30 for the biped's soles; no foot: free
  dynamics), costs `comTrack` (1e6, the centre of mass to its reference), per support
  foot a soft friction cone (`<foot>_frictionCone`, quadruped) or wrench cone
  (`<foot>_wrenchCone`, biped) as a quadratic barrier (1e1), per swing foot
  `<foot>_footTrack` (1e6: quadruped the foot's position, biped its placement with
  identity rotation), `stateReg` (1e1, weighted towards the robot's reference posture,
  the weights squared), `ctrlReg` (1e-1) and, quadruped only, `stateBounds` (1e3, a
  barrier on the joint position and velocity limits);
- impulse knots where swinging feet touch down: `<foot>_footTrack` (1e7 quadruped, 1e8
  biped) and `stateReg`, evaluated at the pre-impact state, not scaled by dt.

A step of N knots moves each swinging foot by L forward on the profile
`dz = h k / (N/2)` up, `h (1 - (k - N/2) / (N/2))` down (k = 0..N-1), starting from the
foot's height, and the centre-of-mass reference by `L (k + 1) / N` times the fraction of
swinging feet; the step ends with the impulse knot (targets of the last swing knot).
Crocoddyl's generator objects halve the first steps of their first walking, trotting or
pacing call (`firstStep`); here that is the explicit `first_step` argument.

With `inverse_dynamics=True` (Crocoddyl's generators' `fwddyn=False`) the support, swing
and flight knots are contact inverse dynamics (pinddp.multibody.contact_invdyn): the
controls are u = [a; f] (nu = nv + the forces of all feet, every knot the same width:
spare slots held at 0), the dynamics are the equality constraints of the knot (imposed by
SOLVERS["al"]), `ctrlReg` is the joint effort (1e-1, the actuated rows of RNEA - Jc^T f)
and the cones read the forces from u; the impulse knots stay as they are.

Where Crocoddyl makes a model per knot (moving targets), the knots of one phase here share
one model whose foot and CoM targets are per-knot stacks (N, 3) (pinddp.multibody.
residuals): the phase is one segment of the problem, evaluated as one batch.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from ..core.action import ActionModel
from ..core.activations import QuadraticBarrier, WeightedQuadratic
from ..core.costs import CostSum
from ..core.problem import ShootingProblem
from ..errors import InputError, names_list
from ..validation import as_float, as_int, as_vector
from .contact_invdyn import ContactInvDynamics, ImpulseInvDynamics
from .contact_residuals import CoMPositionResidual, FrictionConeResidual, WrenchConeResidual
from .contacts import Contact3D, Contact6D, ContactDynamics, frame_index
from .dynamics import Actuation
from .effort import JointEffortResidual
from .impulses import Impulse3D, Impulse6D, ImpulseDynamics
from .residuals import ControlResidual, FramePlacementResidual, FrameTranslationResidual, StateResidual
from .state import StateMultibody

__all__ = ["QuadrupedGait", "BipedGait", "Phase", "phases_horizon", "reference_state"]

MU = 0.7  # friction coefficient of the cones (Crocoddyl's generators)


def reference_state(state: StateMultibody, name: str) -> np.ndarray:
    """(q_ref, 0) (nx,) from the robot's reference configuration `name` (SRDF)."""
    refs = {e.key(): np.array(e.data()) for e in state.model.referenceConfigurations}  # pin 4: entries
    if name not in refs:
        raise InputError(f"{state.model.name} has no reference configuration {name!r}; "
                         f"it has: {names_list(refs) if refs else 'none'}")
    return np.r_[refs[name], np.zeros(state.nv)]


@dataclasses.dataclass(frozen=True)
class Phase:
    """One phase of a hand-written contact sequence (`_Gait.phases`).

    knots: its knots (>= 1); contacts: the feet (frame names) on the ground; swing:
    {foot in the air: displacement (3,) [m]} reached at the phase's last knot (a foot in
    the air without one steps in place); height: the apex [m] of the swing profile; com:
    the CoM reference's displacement (3,) [m] over the phase (None: in a phase with feet in
    the air the mean of all feet's displacements, as the generators; in a support phase
    no CoM cost)."""

    knots: int
    contacts: tuple
    swing: dict = dataclasses.field(default_factory=dict)
    height: float = 0.0
    com: np.ndarray | None = None


def phases_horizon(phases, feet) -> int:
    """The running knots T of `_Gait.phases`: every phase's knots, one impulse knot per
    touch-down between phases, minus the terminal knot when the last phase is a support
    phase (with feet in the air, their touch-down is the terminal knot)."""
    T = sum(p.knots for p in phases)
    for now, nxt in zip(phases, phases[1:]):
        T += any(f not in now.contacts and f in nxt.contacts for f in feet)
    return T - (set(feet) <= set(phases[-1].contacts))


class _Gait:
    """The knot builders both robots share; subclasses set the contact kind and weights."""

    contact, impulse = Contact3D, Impulse3D
    kd = 50.0
    reference_name = "standing"
    impulse_track_weight = 1e7
    n_feet = 4

    def __init__(self, state: StateMultibody, feet, reference: str | None = None, inverse_dynamics: bool = False):
        self.state = state
        self.actuation = Actuation.floating_base(state)  # InputError without a free-flyer root
        self.inverse = bool(inverse_dynamics)
        # inverse dynamics: u = [a; the forces of all feet] at every knot (spare slots at 0)
        self.nu = state.nv + self.n_feet * self.contact.nc if self.inverse else self.actuation.nu
        feet = list(feet)
        if len(feet) != self.n_feet:
            raise InputError(f"{type(self).__name__} needs {self.n_feet} foot frames, got {len(feet)}: {feet}")
        ids = [frame_index(state, f) for f in feet]  # FrameNotFound lists the foot-like frames
        self.feet = tuple(state.model.frames[i].name for i in ids)
        if len(set(self.feet)) != len(self.feet):
            raise InputError(f"the foot frames must differ, got {list(self.feet)}")
        self.foot_ids = dict(zip(self.feet, ids))
        self.x_ref = reference_state(state, reference or self.reference_name)
        self.x_ref.flags.writeable = False
        nv = state.nv
        w = np.r_[[0.0] * 3, [500.0] * 3, [0.01] * (nv - 6), self.velocity_weights(nv)]
        self.state_weights = w ** 2
        self.impulse_weights = self.impulse_state_weights(nv) ** 2
        # one residual and activation object per regularization, shared by the models of
        # every knot that carries it: the problem evaluates each once over all those knots
        # (pinddp.core.shared); changing one model's reference changes them all
        # (the impulse knots' regularization: the same residual under weights of its own)
        self.state_reg = (StateResidual(state, self.nu, self.x_ref), WeightedQuadratic(self.state_weights))
        self.impulse_reg = (self.state_reg[0], WeightedQuadratic(self.impulse_weights))
        self.ctrl_reg = (JointEffortResidual(state, self.nu, na=self.actuation.nu) if self.inverse
                         else ControlResidual(state, self.nu))

    @property
    def x0(self) -> np.ndarray:
        """The reference posture at rest (nx,): the usual initial state."""
        return self.x_ref.copy()

    # -- knots -------------------------------------------------------------------------
    def _dynamics(self, cache, support):
        key = tuple(sorted(support))
        if key not in cache:
            contacts = [self.contact(self.state, f, (0.0, self.kd)) for f in key]
            if self.inverse:
                cache[key] = ContactInvDynamics(self.state, self.actuation, contacts, nf=self.nu - self.state.nv)
            else:
                cache[key] = ContactDynamics(self.state, self.actuation, contacts)
        return cache[key]

    def knot(self, cache, dt, support, com=None, swing=(), terminal=False) -> ActionModel:
        """A support / swing / flight knot: contacts on `support` (foot names), the CoM to
        `com` (3,) if given, each (foot, target (3,)) of `swing` tracked; a target (N, 3)
        (com too) makes the model one of N consecutive knots, row i for knot i."""
        state, nu = self.state, self.nu
        dyn = self._dynamics(cache, support)
        costs = CostSum(state, nu)
        if com is not None:
            costs.add("comTrack", CoMPositionResidual(state, nu, com), 1e6)
        if not terminal:  # cones and controls contribute 0 at Crocoddyl's terminal knot
            for f in support:
                # one cone object per (dynamics, foot): the support phases of one dynamics
                # share it, and the problem evaluates it once over all their knots
                # (pinddp.core.shared)
                key = ("cone", id(dyn), f)
                if key not in cache:
                    cache[key] = self.cone(dyn, f)
                name, cone, barrier = cache[key]
                costs.add(name, cone, 1e1, activation=barrier)
        for f, target in swing:
            costs.add(f"{f}_footTrack", self.foot_residual(f, target), 1e6)
        costs.add("stateReg", self.state_reg[0], 1e1, activation=self.state_reg[1])
        if not terminal:
            costs.add("ctrlReg", self.ctrl_reg, 1e-1)
        self.add_bounds(costs)
        # inverse dynamics: the dynamics are the running knots' equalities (none at the terminal)
        constraints = [dyn.equality()] if self.inverse and not terminal else []
        return ActionModel(dyn, costs, dt, constraints=constraints, terminal=terminal)

    def impulse_knot(self, feet, swing, terminal=False) -> ActionModel:
        """The touch-down of `feet`, each (foot, target) of `swing` tracked."""
        state, nu = self.state, self.nu
        impulses = [self.impulse(state, f) for f in feet]
        dyn = ImpulseInvDynamics(state, impulses, nu) if self.inverse else ImpulseDynamics(state, impulses, nu=nu)
        costs = CostSum(state, nu)
        for f, target in swing:
            costs.add(f"{f}_footTrack", self.foot_residual(f, target), self.impulse_track_weight)
        costs.add("stateReg", self.impulse_reg[0], 1e1, activation=self.impulse_reg[1])
        return ActionModel(dyn, costs, integrator="impulse", terminal=terminal)

    def swing(self, cache, com, feet_pos, moves, height, dt, knots, com_move=None) -> tuple:
        """`knots` knots on the feet not in `moves` ({foot: displacement (3,) [m]}), each
        moving foot tracked from feet_pos[foot] to feet_pos[foot] + displacement on the step
        profile of apex `height` [m]; the CoM reference moves by com_move (3,) (None: the
        mean of all feet's displacements). com and feet_pos are advanced in place.
        Returns (models, the last knot's foot targets [(foot, (3,))]): one model repeated
        `knots` times, its targets per-knot stacks (knots, 3) (one segment of the problem,
        evaluated in one batch; pinddp.multibody.residuals' docstring)."""
        support = [f for f in self.feet if f not in moves]
        half = knots / 2
        feet_rows, com_rows = {f: [] for f in moves}, []
        for k in range(knots):
            if k < half:
                dz = height * k / half
            elif k == half:
                dz = height
            else:
                dz = height * (1 - (k - half) / half)
            offsets = {f: np.asarray(d) * (k + 1) / knots for f, d in moves.items()}
            for f in moves:
                feet_rows[f].append(feet_pos[f] + (offsets[f] + np.array([0.0, 0.0, dz])))
            dc = sum(offsets.values(), np.zeros(3)) / self.n_feet if com_move is None else com_move * (k + 1) / knots
            com_rows.append(com + dc)
        stacks = [(f, np.array(rows)) for f, rows in feet_rows.items()]
        models = [self.knot(cache, dt, support, np.array(com_rows), stacks)] * knots
        com += sum(moves.values(), np.zeros(3)) / self.n_feet if com_move is None else com_move
        for f, d in moves.items():
            feet_pos[f] += d
        return models, [(f, rows[-1]) for f, rows in feet_rows.items()]

    def step(self, cache, com, feet_pos, length, height, dt, knots, swing) -> list:
        """`knots` swing knots of the feet `swing` (each moved by `length` [m] along x) and
        their impulse knot. com (3,) and feet_pos {foot: (3,)} are advanced in place."""
        moves = {f: np.array([length, 0.0, 0.0]) for f in swing}
        models, targets = self.swing(cache, com, feet_pos, moves, height, dt, knots)
        return models + [self.impulse_knot(swing, targets)]

    def phases(self, x0, phases, dt) -> ShootingProblem:
        """A hand-written contact sequence: `phases` (Phase list) of knots of dt [s] from x0,
        with the generators' knots, costs and weights. Where feet in the air at the end of a
        phase are on the ground in the next one, their impulse knot follows (targets of the
        phase's last knot); at the end of the last phase the feet in the air touch down and
        that impulse knot is the terminal knot, else the last phase's last knot is."""
        dt = _dt(dt)
        phases = [self._checked(i, p) for i, p in enumerate(list(phases))]
        if not phases:
            raise InputError("phases must hold at least one Phase")
        x0, pos, com = self.start(x0)
        cache, running = {}, []
        for i, ph in enumerate(phases):
            air = [f for f in self.feet if f not in ph.contacts]
            landing = air if i + 1 == len(phases) else [f for f in air if f in phases[i + 1].contacts]
            if air:
                moves = {f: ph.swing.get(f, np.zeros(3)) for f in air}
                models, targets = self.swing(cache, com, pos, moves, ph.height, dt, ph.knots, ph.com)
                running += models
            else:
                running += self._support(cache, com, ph, dt)
            if landing:
                running.append(self.impulse_knot(landing, [(f, t) for f, t in targets if f in landing]))
        last = running.pop()
        if air:
            terminal = ActionModel(last.dynamics, last.costs, integrator="impulse", terminal=True)
        else:
            terminal = self.knot(cache, dt, list(self.feet), None if phases[-1].com is None else com, terminal=True)
        return ShootingProblem(x0, running, terminal)

    def _support(self, cache, com, ph, dt) -> list:
        """The knots of a support phase (all feet down): one shared knot, without a CoM
        cost or with the CoM reference moved linearly by ph.com (per-knot rows; com
        advanced in place)."""
        if ph.com is None:
            return [self.knot(cache, dt, list(self.feet))] * ph.knots
        start = com.copy()
        com += ph.com
        rows = np.array([start + ph.com * (k + 1) / ph.knots for k in range(ph.knots)])
        return [self.knot(cache, dt, list(self.feet), rows)] * ph.knots

    def _checked(self, i, p) -> Phase:
        """Phase #i+1 with its names and numbers checked (InputError)."""
        where = f"phase #{i + 1}"
        if not isinstance(p, Phase):
            raise InputError(f"{where} must be a Phase, got {type(p).__name__}")
        unknown = [f for f in [*p.contacts, *p.swing] if f not in self.feet]
        if unknown:
            raise InputError(f"{where} names {unknown[0]!r}, not one of the feet {list(self.feet)}")
        down = [f for f in p.swing if f in p.contacts]
        if down:
            raise InputError(f"{where}: swing foot {down[0]!r} is in contact; a swing target is for a foot in the air")
        swing = {f: as_vector(d, f"{where} swing {f}", 3) for f, d in p.swing.items()}
        com = None if p.com is None else as_vector(p.com, f"{where} com", 3)
        return Phase(as_int(p.knots, f"{where} knots", low=1), tuple(p.contacts), swing,
                     as_float(p.height, f"{where} height", low=0.0), com)

    def start(self, x0):
        """x0 checked, the feet's world positions {foot: (3,)} at x0 and the CoM
        reference (the feet's mean, at the CoM's height)."""
        x0 = self.state.check(x0, "x0")
        model = self.state.model
        data = model.createData()
        q0 = x0[:model.nq]
        pin.framesForwardKinematics(model, data, q0)
        pos = {f: data.oMf[i].translation.copy() for f, i in self.foot_ids.items()}
        com = sum(pos.values()) / self.n_feet
        com[2] = pin.centerOfMass(model, data, q0)[2]
        return x0, pos, com

    def jumping(self, x0, jump_height, jump_length, dt, ground_knots, flying_knots,
                landed_knots=None) -> ShootingProblem:
        """Take off on all feet (ground_knots), fly up with the CoM to half the jump plus
        jump_height [m] (flying_knots), fly down (flying_knots), land with the feet at
        their start (height 0) plus jump_length (3,) [m], stand (landed_knots, the
        last one terminal) with the CoM moved by the jump."""
        dt, height = _dt(dt), as_float(jump_height, "jump_height")
        jump = as_vector(jump_length, "jump_length", 3)
        G, F = as_int(ground_knots, "ground_knots", low=1), as_int(flying_knots, "flying_knots", low=1)
        x0, pos, _ = self.start(x0)
        first = self.feet[1] if self.n_feet == 4 else self.feet[0]  # Crocoddyl's rfFoot / rightFoot
        df = jump[2] - pos[first][2]
        for p in pos.values():
            p[2] = 0.0
        com = sum(pos.values()) / self.n_feet
        com[2] = pin.centerOfMass(self.state.model, self.state.model.createData(), x0[:self.state.nq])[2]
        cache, feet = {}, list(self.feet)
        ground = self.knot(cache, dt, feet)
        up = np.array([jump[0] / 2, jump[1] / 2, jump[2] / 2 + height])
        flying = [self.knot(cache, dt, [], np.array([up * (k + 1) / F + com for k in range(F)]))] * F
        down = self.knot(cache, dt, [])
        landing = self.impulse_knot(feet, [(f, pos[f] + jump) for f in feet])
        land_com = com + np.array([jump[0], jump[1], df])
        landed = self.knot(cache, dt, feet, land_com)
        n = G if landed_knots is None else landed_knots
        running = [ground] * G + flying + [down] * F + [landing] + [landed] * (n - 1)
        return ShootingProblem(x0, running, self.knot(cache, dt, feet, land_com, terminal=True))

    # -- robot-specific parts ------------------------------------------------------------
    def velocity_weights(self, nv):  # pragma: no cover - set by subclasses
        raise NotImplementedError

    def cone(self, dyn, foot):  # pragma: no cover - set by subclasses
        raise NotImplementedError

    def foot_residual(self, foot, target):  # pragma: no cover - set by subclasses
        raise NotImplementedError

    def add_bounds(self, costs):
        """No state bounds (the biped's knots)."""


def _dt(dt):
    return as_float(dt, "dt (the time step) [s]", low=0.0, low_open=True)


def _knots(steps, support):
    return (as_int(steps, "step_knots", low=1), as_int(support, "support_knots", low=1))


class QuadrupedGait(_Gait):
    """Crocoddyl 3.2.1's SimpleQuadrupedalGaitProblem. state: a floating-base robot; feet:
    the frames (LF, RF, LH, RH); reference: the reference configuration of the posture
    the state regularization pulls to (default 'standing'); inverse_dynamics: Crocoddyl's
    fwddyn=False (module docstring)."""

    def __init__(self, state: StateMultibody, feet, reference: str | None = None, inverse_dynamics: bool = False):
        super().__init__(state, feet, reference, inverse_dynamics)
        if state.nq != state.nv + 1:
            raise InputError(f"the quadruped gaits' state bounds need nq = nv + 1 (a free-flyer and 1-dof "
                             f"joints); {state.model.name} has nq = {state.nq}, nv = {state.nv}")
        lower, upper = _state_bounds(state.model)
        self.bounds = (StateResidual(state, self.nu), QuadraticBarrier(lower, upper))  # shared, as state_reg

    def velocity_weights(self, nv):
        return np.r_[[10.0] * 6, [1.0] * (nv - 6)]

    def impulse_state_weights(self, nv):
        return np.r_[[1.0] * 6, [10.0] * (nv - 6), [10.0] * nv]

    def cone(self, dyn, foot):
        """(term name, residual, activation) of the soft friction cone of `foot` under `dyn`."""
        cone = FrictionConeResidual(self.state, self.nu, dyn, f"{foot}_contact", mu=MU, nf=4, inner=False)
        return f"{foot}_frictionCone", cone, QuadraticBarrier(cone.lower, cone.upper)

    def foot_residual(self, foot, target):
        return FrameTranslationResidual(self.state, self.nu, self.foot_ids[foot], target)

    def add_bounds(self, costs):
        costs.add("stateBounds", self.bounds[0], 1e3, activation=self.bounds[1])

    def _two_phases(self, x0, length, height, dt, step_knots, support_knots, first, second, first_length):
        """Support, the steps `first` (each a tuple of swinging feet), support, the steps
        `second`; terminal: a support knot."""
        dt, N, S = _dt(dt), *_knots(step_knots, support_knots)
        length, height = as_float(length, "step_length"), as_float(height, "step_height")
        x0, pos, com = self.start(x0)
        cache, feet = {}, list(self.feet)
        ds = [self.knot(cache, dt, feet)] * S
        running = list(ds)
        for swing in first:
            running += self.step(cache, com, pos, first_length * length, height, dt, N, swing)
        running += ds
        for swing in second:
            running += self.step(cache, com, pos, length, height, dt, N, swing)
        return ShootingProblem(x0, running, self.knot(cache, dt, feet, terminal=True))

    def walking(self, x0, step_length, step_height, dt, step_knots, support_knots, first_step=True):
        """Support, RH then RF steps (halved if first_step), support, LH then LF steps."""
        lf, rf, lh, rh = self.feet
        return self._two_phases(x0, step_length, step_height, dt, step_knots, support_knots,
                                [(rh,), (rf,)], [(lh,), (lf,)], 0.5 if first_step else 1.0)

    def trotting(self, x0, step_length, step_height, dt, step_knots, support_knots, first_step=True):
        """Support, RF + LH step (halved if first_step), support, LF + RH step."""
        lf, rf, lh, rh = self.feet
        return self._two_phases(x0, step_length, step_height, dt, step_knots, support_knots,
                                [(rf, lh)], [(lf, rh)], 0.5 if first_step else 1.0)

    def pacing(self, x0, step_length, step_height, dt, step_knots, support_knots, first_step=True):
        """Support, RF + RH step (halved if first_step), support, LF + LH step."""
        lf, rf, lh, rh = self.feet
        return self._two_phases(x0, step_length, step_height, dt, step_knots, support_knots,
                                [(rf, rh)], [(lf, lh)], 0.5 if first_step else 1.0)

    def bounding(self, x0, step_length, step_height, dt, step_knots, support_knots):
        """Support, LF + RF step, support, LH + RH step (never halved)."""
        lf, rf, lh, rh = self.feet
        return self._two_phases(x0, step_length, step_height, dt, step_knots, support_knots,
                                [(lf, rf)], [(lh, rh)], 1.0)


def _state_bounds(model: pin.Model):
    """Crocoddyl's quadruped stateBounds: the bounds (2 nv,) on x (-) (neutral, 0): the q
    limits shifted by one (q indices 1..nv onto the tangent, the free-flyer's entries
    unbounded), then -/+ the velocity limits; every non-finite limit unbounded."""
    nq0 = model.joints[1].nq
    lq, uq = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    lq[:nq0], uq[:nq0] = -np.inf, np.inf
    nv = model.nv
    lower = np.r_[lq[1:nv + 1], -model.velocityLimit]
    upper = np.r_[uq[1:nv + 1], model.velocityLimit]
    lower[~np.isfinite(lower)] = -np.inf
    upper[~np.isfinite(upper)] = np.inf
    return lower, upper


class BipedGait(_Gait):
    """Crocoddyl 3.2.1's SimpleBipedGaitProblem. state: a floating-base robot; feet: the
    sole frames (right, left); reference: default 'half_sitting'; inverse_dynamics: as
    QuadrupedGait's."""

    contact, impulse = Contact6D, Impulse6D
    kd = 30.0
    reference_name = "half_sitting"
    impulse_track_weight = 1e8
    n_feet = 2

    def velocity_weights(self, nv):
        return np.full(nv, 10.0)

    def impulse_state_weights(self, nv):
        return np.r_[[1.0] * 6, [0.1] * (nv - 6), [10.0] * nv]

    def cone(self, dyn, foot):
        """(term name, residual, activation) of the soft wrench cone of the sole `foot` under `dyn`."""
        cone = WrenchConeResidual(self.state, self.nu, dyn, f"{foot}_contact", mu=MU, box=(0.1, 0.05))
        return f"{foot}_wrenchCone", cone, QuadraticBarrier(cone.lower, cone.upper)

    def foot_residual(self, foot, target):
        return FramePlacementResidual(self.state, self.nu, self.foot_ids[foot], target)

    def walking(self, x0, step_length, step_height, dt, step_knots, support_knots, first_step=True):
        """Support, a right step (halved if first_step) on the left foot, support, a left
        step on the right foot; the left foot's touch-down is the terminal knot."""
        dt, N, S = _dt(dt), *_knots(step_knots, support_knots)
        length, height = as_float(step_length, "step_length"), as_float(step_height, "step_height")
        x0, pos, com = self.start(x0)
        right, left = self.feet
        cache = {}
        ds = [self.knot(cache, dt, [right, left])] * S
        running = ds + self.step(cache, com, pos, (0.5 if first_step else 1.0) * length, height, dt, N, (right,))
        running += ds + self.step(cache, com, pos, length, height, dt, N, (left,))
        last = running.pop()
        terminal = ActionModel(last.dynamics, last.costs, integrator="impulse", terminal=True)
        return ShootingProblem(x0, running, terminal)

    def jumping(self, x0, jump_height, jump_length, dt, ground_knots, flying_knots, landed_knots=None):
        """The quadruped's jump on two soles; landed_knots default int(ground_knots / 2)."""
        G = as_int(ground_knots, "ground_knots", low=1)
        n = int(G / 2) if landed_knots is None else landed_knots
        return super().jumping(x0, jump_height, jump_length, dt, G, flying_knots, n)
