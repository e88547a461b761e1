"""The arm reaching bench for the one-step lookahead law (pinddp.control.lookahead).

Operational-space computed torque on a Pinocchio arm (`simulate_reaching`), the Panda
setup and seeded starts, the measures (`ReachingMetrics`), the fair gain rule that tunes
the critically damped Cartesian PD to the lookahead law's peak acceleration
(`match_pd_gain`) and the side-by-side run (`compare_controllers`, `Comparison`).
"""
from __future__ import annotations

import dataclasses
import logging
import math
from typing import Callable, Sequence

import example_robot_data
import numpy as np
import pinocchio as pin

from ..errors import FrameNotFound, InputError, closest, names_list
from ..control.lookahead import CartesianPD, LookaheadLaw
from ..validation import as_float, as_int, as_vector

__all__ = [
    "ReachingSetup",
    "panda_setup",
    "random_starts",
    "ReachingMetrics",
    "Reaching",
    "simulate_reaching",
    "reaching_metrics",
    "match_pd_gain",
    "Comparison",
    "compare_controllers",
]

log = logging.getLogger(__name__)


@dataclasses.dataclass
class ReachingSetup:
    """Arm, end-effector frame and goal. q_ref: (nq,) posture; p_goal: (3,) [m] world."""

    model: pin.Model
    visual_model: pin.GeometryModel | None
    frame: str
    frame_id: int
    q_ref: np.ndarray
    p_goal: np.ndarray


def panda_setup(p_goal=None, frame: str = "panda_hand_tcp") -> ReachingSetup:
    """Panda from example-robot-data with both fingers locked (7 dof).

    p_goal defaults to the frame's position at the reference posture `q_ref` (the SRDF
    default), well inside the workspace.
    """
    robot = example_robot_data.load("panda")
    locked = [robot.model.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
    model, visual = pin.buildReducedModel(robot.model, robot.visual_model, locked, robot.q0)
    if not model.existFrame(frame):
        valid = [f.name for f in model.frames]
        raise FrameNotFound(
            f"panda has no frame {frame!r}{closest(frame, valid)}; valid frames: {names_list(valid)}"
        )
    fid = model.getFrameId(frame)
    q_ref = robot.q0[: model.nq].copy()
    if p_goal is None:
        data = model.createData()
        pin.framesForwardKinematics(model, data, q_ref)
        p_goal = data.oMf[fid].translation.copy()
    return ReachingSetup(model, visual, frame, fid, q_ref, as_vector(p_goal, "p_goal", 3))


def random_starts(
    setup: ReachingSetup,
    n: int = 8,
    seed: int = 0,
    spread: float = 0.5,
    distance=(0.1, 0.3),
    joint_speed: float = 0.3,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """`n` seeded starting states (q, v): q = q_ref + U(-spread, spread) [rad] inside the
    joint limits, kept when the frame is `distance` [m] (min, max) from the goal;
    v ~ N(0, joint_speed^2) [rad/s] per joint."""
    n = as_int(n, "n", low=1)
    model, lo, hi = setup.model, setup.model.lowerPositionLimit, setup.model.upperPositionLimit
    data = model.createData()
    rng = np.random.default_rng(seed)
    starts = []
    for _ in range(10000):
        q = np.clip(setup.q_ref + rng.uniform(-spread, spread, model.nq), lo + 0.05, hi - 0.05)
        pin.framesForwardKinematics(model, data, q)
        r = np.linalg.norm(data.oMf[setup.frame_id].translation - setup.p_goal)
        if distance[0] <= r <= distance[1]:
            starts.append((q, joint_speed * rng.standard_normal(model.nv)))
            if len(starts) == n:
                return starts
    raise InputError(f"could not find {n} starts {distance} m from the goal; widen spread")


@dataclasses.dataclass
class ReachingMetrics:
    """final_error [m]; time_to_1mm [s] (from then on the error stays <= 1 mm; inf if it
    does not by the end); first_time_1mm [s] (first time the error is <= 1 mm, inf if
    never); max_line_deviation [m] (distance from the straight line start-goal);
    overshoot [m] (largest travel past the goal along that line); peak_acceleration [m/s^2]
    (largest realized end-effector acceleration); saturated_steps (steps with a clipped torque)."""

    final_error: float
    time_to_1mm: float
    first_time_1mm: float
    max_line_deviation: float
    overshoot: float
    peak_acceleration: float
    saturated_steps: int


@dataclasses.dataclass
class Reaching:
    """A closed-loop run. ts: (N+1,) [s]; qs: (N+1, nq); vs: (N+1, nv); ps: (N+1, 3) frame
    positions [m]; accs: (N, 3) realized frame accelerations [m/s^2]; taus: (N, nv) [N m]."""

    ts: np.ndarray
    qs: np.ndarray
    vs: np.ndarray
    ps: np.ndarray
    accs: np.ndarray
    taus: np.ndarray
    p_goal: np.ndarray
    metrics: ReachingMetrics


def reaching_metrics(ts, ps, p_goal, accs, saturated_steps=0, tol=1e-3) -> ReachingMetrics:
    """The measures of `ReachingMetrics` from positions ps (N+1, 3) and accelerations."""
    ps = np.asarray(ps, dtype=float)
    err = np.linalg.norm(ps - p_goal, axis=1)
    outside = np.nonzero(err > tol)[0]
    if outside.size == 0:
        t_tol = float(ts[0])
    elif outside[-1] == len(err) - 1:
        t_tol = math.inf
    else:
        t_tol = float(ts[outside[-1] + 1])
    line = p_goal - ps[0]
    length = float(np.linalg.norm(line))
    if length > 0.0:
        w = line / length
        rel = ps - ps[0]
        along = rel @ w
        lateral = np.linalg.norm(rel - np.outer(along, w), axis=1)
        overshoot = max(0.0, float(along.max()) - length)
    else:
        lateral, overshoot = err, 0.0
    return ReachingMetrics(
        final_error=float(err[-1]),
        time_to_1mm=t_tol,
        first_time_1mm=float(ts[np.argmax(err <= tol)]) if np.any(err <= tol) else math.inf,
        max_line_deviation=float(lateral.max()),
        overshoot=overshoot,
        peak_acceleration=float(np.linalg.norm(accs, axis=1).max()) if len(accs) else 0.0,
        saturated_steps=int(saturated_steps),
    )


def simulate_reaching(
    setup: ReachingSetup,
    law: Callable[[np.ndarray, np.ndarray], np.ndarray],
    q0,
    v0=None,
    dt: float = 1e-3,
    duration: float = 3.0,
    damping: float = 1e-3,
    posture_gain: float = 25.0,
    clip_torques: bool = True,
) -> Reaching:
    """Operational-space computed torque on the arm, simulated with Pinocchio dynamics.

    Each step of dt [s] (the control period): `x = p - p_goal`, `xd = J v` (translation rows
    of the LOCAL_WORLD_ALIGNED frame Jacobian), `xdd* = law(x, xd)`, then
    `qdd* = J# (xdd* - Jdot v) + (I - J# J) qdd_post` with the damped least-squares
    inverse `J# = J^T (J J^T + damping^2 I)^-1` [m] and a critically damped posture
    acceleration `qdd_post = -kq (q - q_ref) - 2 sqrt(kq) v` (kq = posture_gain [1/s^2]);
    `Jdot v` is the frame's classical acceleration at zero ddq. The torque
    `tau = rnea(q, v, qdd*)` is clipped to the model's effort limits (clip_torques) and
    the arm advanced by `qdd = aba(q, v, tau)` and semi-implicit Euler
    `v+ = v + dt qdd`, `q+ = q (+) dt v+`.
    """
    model, fid = setup.model, setup.frame_id
    dt = as_float(dt, "dt", low=0.0, low_open=True)
    duration = as_float(duration, "duration", low=0.0, low_open=True)
    damping = as_float(damping, "damping", low=0.0, low_open=True)
    kq = as_float(posture_gain, "posture_gain", low=0.0, low_open=True)
    dq = 2.0 * math.sqrt(kq)
    q = as_vector(q0, "q0", model.nq)
    v = np.zeros(model.nv) if v0 is None else as_vector(v0, "v0", model.nv)
    data = model.createData()
    steps = int(round(duration / dt))
    zero = np.zeros(model.nv)
    limit = model.effortLimit
    eye_v = np.eye(model.nv)
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    qs, vs, ps = [q.copy()], [v.copy()], []
    accs, taus = np.empty((steps, 3)), np.empty((steps, model.nv))
    saturated = 0
    for k in range(steps + 1):
        pin.computeJointJacobians(model, data, q)
        pin.forwardKinematics(model, data, q, v, zero)
        pin.updateFramePlacements(model, data)
        p = data.oMf[fid].translation.copy()
        ps.append(p)
        if k == steps:
            break
        J = pin.getFrameJacobian(model, data, fid, lwa)[:3]
        drift = pin.getFrameClassicalAcceleration(model, data, fid, lwa).linear
        xdd = np.asarray(law(p - setup.p_goal, J @ v), dtype=float)
        Jp = J.T @ np.linalg.inv(J @ J.T + damping**2 * np.eye(3))
        post = -kq * pin.difference(model, setup.q_ref, q) - dq * v
        qdd_des = Jp @ (xdd - drift) + (eye_v - Jp @ J) @ post
        tau = pin.rnea(model, data, q, v, qdd_des)
        if clip_torques and np.any(np.abs(tau) > limit):
            saturated += 1
            tau = np.clip(tau, -limit, limit)
        qdd = pin.aba(model, data, q, v, tau)
        accs[k] = J @ qdd + drift
        taus[k] = tau
        v = v + dt * qdd
        q = pin.integrate(model, q, dt * v)
        qs.append(q.copy())
        vs.append(v.copy())
    ts = dt * np.arange(steps + 1)
    ps = np.array(ps)
    return Reaching(
        ts, np.array(qs), np.array(vs), ps, accs, taus, setup.p_goal.copy(),
        reaching_metrics(ts, ps, setup.p_goal, accs, saturated),
    )


def _pd_peak(kp: float, x0s, xd0s, dt: float, duration: float) -> float:
    """Largest |xdd| of CartesianPD(kp) on the task-space double integrator, all starts at
    once (x0s, xd0s: (S, 3)); semi-implicit Euler with step dt [s], as on the arm."""
    pd = CartesianPD(kp)
    x, xd = np.array(x0s, dtype=float), np.array(xd0s, dtype=float)
    peak = 0.0
    for _ in range(int(round(duration / dt))):
        a = pd(x, xd)
        peak = max(peak, float(np.sqrt((a * a).sum(axis=1)).max()))
        xd = xd + dt * a
        x = x + dt * xd
    return peak


def match_pd_gain(peak: float, x0s, xd0s, dt: float = 1e-3, duration: float = 3.0) -> float:
    """The kp for which the critically damped CartesianPD(kp) has, over the starts, the
    given peak acceleration [m/s^2] on the task-space double integrator (bisection on log kp).

    x0s, xd0s: (S, 3) initial task-space errors and velocities. The computed-torque loop
    makes the arm's frame follow that double integrator (up to the DLS damping and torque
    clipping), so the arm runs report the realized peaks of both controllers. The PD peak
    comes within its first time constants; the search simulates min(duration, 1 s).
    """
    peak = as_float(peak, "peak", low=0.0, low_open=True)
    horizon = min(duration, 1.0)
    lo, hi = 1e-2, 1e5
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        if _pd_peak(mid, x0s, xd0s, dt, horizon) > peak:
            hi = mid
        else:
            lo = mid
        if hi / lo < 1.0 + 1e-4:
            break
    return math.sqrt(lo * hi)


@dataclasses.dataclass
class Comparison:
    """Lookahead vs PD over the same starts. lookahead / pd: one Reaching per start."""

    lookahead_law: LookaheadLaw
    pd_law: CartesianPD
    starts: list
    lookahead: list
    pd: list

    def summary(self) -> dict:
        """Per measure: mean and worst (max) over the starts, for each controller."""
        out = {}
        for name, runs in (("lookahead", self.lookahead), ("pd", self.pd)):
            rows = [dataclasses.asdict(r.metrics) for r in runs]
            out[name] = {
                key: {"mean": float(np.mean([r[key] for r in rows])),
                      "max": float(np.max([r[key] for r in rows]))}
                for key in rows[0]
            }
        return out


def compare_controllers(
    setup: ReachingSetup,
    lookahead_law: LookaheadLaw | None = None,
    starts: Sequence | None = None,
    dt: float = 1e-3,
    duration: float = 3.0,
    **sim_options,
) -> Comparison:
    """Run the lookahead law from every start, tune the PD by the fair rule, run it too.

    Fair rule: the PD is critically damped (kd = 2 sqrt(kp)) and kp is chosen so that its
    peak end-effector acceleration over the start set equals the peak the lookahead law
    realized on the arm over the same starts (`match_pd_gain`). Nothing else is tuned.
    """
    law = LookaheadLaw() if lookahead_law is None else lookahead_law
    starts = random_starts(setup) if starts is None else list(starts)
    la_runs = [simulate_reaching(setup, law, q, v, dt, duration, **sim_options) for q, v in starts]
    peak = max(r.metrics.peak_acceleration for r in la_runs)
    data = setup.model.createData()
    x0s, xd0s = [], []
    for q, v in starts:
        pin.computeJointJacobians(setup.model, data, q)
        pin.updateFramePlacements(setup.model, data)
        J = pin.getFrameJacobian(setup.model, data, setup.frame_id,
                                 pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
        x0s.append(data.oMf[setup.frame_id].translation - setup.p_goal)
        xd0s.append(J @ v)
    pd = CartesianPD(match_pd_gain(peak, x0s, xd0s, dt, duration))
    log.info("lookahead peak %.4g m/s^2 -> %r", peak, pd)
    pd_runs = [simulate_reaching(setup, pd, q, v, dt, duration, **sim_options) for q, v in starts]
    return Comparison(law, pd, starts, la_runs, pd_runs)
