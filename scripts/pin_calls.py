"""CPU time of the Pinocchio calls a legged robot's knots make, one call repeated from Python.

    python scripts/pin_calls.py [--robot talos_legs] [--reps 20000]

The robot (example-robot-data) stands in its reference posture with every foot of the
bench's gaits in contact (talos_legs: 6D soles; anymal: 3D feet); v and tau are random.
Prints the installed Pinocchio's version and the median over 5 rounds of each call's time
[us]: run it under two venvs to compare two Pinocchio builds (docs/benchmarks.md, eighth
and thirteenth stops: the bench's pin 4.0.0 against 4.1.0).
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import pinocchio as pin
import example_robot_data as erd

FEET = {"talos_legs": (("right_sole_link", "left_sole_link"), pin.ContactType.CONTACT_6D, "half_sitting"),
        "anymal": (("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"), pin.ContactType.CONTACT_3D, "standing")}


def _time(f, reps: int) -> float:
    f()
    best = []
    for _ in range(5):
        t = time.process_time()
        for _ in range(reps):
            f()
        best.append((time.process_time() - t) / reps * 1e6)
    return statistics.median(best)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="talos_legs", choices=sorted(FEET))
    ap.add_argument("--reps", type=int, default=20000)
    a = ap.parse_args(argv)
    feet, kind, posture = FEET[a.robot]
    model = erd.load(a.robot).model
    data = model.createData()
    q = model.referenceConfigurations[posture].copy()
    rng = np.random.default_rng(0)
    v, tau = 0.1 * rng.standard_normal(model.nv), rng.standard_normal(model.nv)
    cms = pin.StdVec_RigidConstraintModel()
    for name in feet:
        frame = model.frames[model.getFrameId(name)]
        cms.append(pin.RigidConstraintModel(kind, model, frame.parentJoint, frame.placement, pin.LOCAL_WORLD_ALIGNED))
    cds = pin.StdVec_RigidConstraintData()
    for cm in cms:
        cds.append(cm.createData())
    pin.initConstraintDynamics(model, data, cms, cds)
    prox = pin.ProximalSettings(1e-12, 0.0, 1)
    pool = pin.ModelPool(model, 1)
    Q, V, TAU, A = q[:, None].copy(), v[:, None].copy(), tau[:, None].copy(), np.zeros((model.nv, 1))
    calls = [
        ("constraintDynamics", lambda: pin.constraintDynamics(model, data, q, v, tau, cms, cds, prox)),
        ("computeConstraintDynamicsDerivatives", lambda: pin.computeConstraintDynamicsDerivatives(model, data, cms, cds, prox)),
        ("impulseDynamics", lambda: pin.impulseDynamics(model, data, q, v, cms, cds, 0.0, prox)),
        ("aba", lambda: pin.aba(model, data, q, v, tau)),
        ("computeMinverse", lambda: pin.computeMinverse(model, data, q)),
        ("computeABADerivatives", lambda: pin.computeABADerivatives(model, data, q, v, tau)),
        ("computeRNEADerivatives", lambda: pin.computeRNEADerivatives(model, data, q, v, tau)),
        ("computeForwardKinematicsDerivatives", lambda: pin.computeForwardKinematicsDerivatives(model, data, q, v, tau)),
        ("computeAllTerms", lambda: pin.computeAllTerms(model, data, q, v)),
        ("rnea", lambda: pin.rnea(model, data, q, v, tau)),
        ("crba", lambda: pin.crba(model, data, q)),
        ("nonLinearEffects", lambda: pin.nonLinearEffects(model, data, q, v)),
        # what pin 4.0.0's bindings add to each call of the algorithms above them in this
        # list: their mimic-joint check copies the whole model first (4.1.0 reads it in place)
        ("pin.Model(model), a copy of the model", lambda: pin.Model(model)),
        ("abaInParallel, one knot (no such check)", lambda: pin.abaInParallel(1, pool, Q, V, TAU, A)),
    ]
    print(f"pinocchio {pin.__version__}, {a.robot} ({len(feet)} contacts), us per call:")
    for name, f in calls:
        print(f"  {name:38s} {_time(f, a.reps):7.2f}")


if __name__ == "__main__":
    main()
