"""Survey example-robot-data and (re)generate the bundled task catalogue robots/NAME.toml.

Not part of the pinddp package (it only ships the generated *.toml files). Run with

    python robots/_survey.py            # survey + write tasks + Crocoddyl check + README
    python robots/_survey.py --check    # only re-check the existing task files
    python robots/_survey.py --no-pinddp  # skip running `pinddp solve` on each task

Steps:
1. load every example-robot-data robot; classify fixed-base (no free-flyer / planar root
   joint: `model.joints[1].shortname()`) or not; record load failures;
2. for each fixed-base robot record nq, nv, joints, frames, SRDF reference configurations,
   limits (flagging missing / zero / infinite / out-of-limit ones), gravity torque at q0,
   armature;
3. write one task file per fixed-base robot from SPECS below (target = forward kinematics
   of q_target = q0 (+) offsets, recorded in the file);
4. re-read each task file with tomllib, build the same problem in Crocoddyl 3.2.1
   (FreeFwdDynamics + ActuationModelFull + IntegratedActionModelEuler, residual costs,
   running costs scaled by dt), solve with SolverFDDP from the quasi-static guess of
   docs/design.md section 1, and record iterations / cost / final errors in robots/_survey.json
   and the table of robots/README.md.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import pathlib
import sys
import time
import tomllib
import warnings

import numpy as np
import pinocchio as pin  # before crocoddyl

HERE = pathlib.Path(__file__).resolve().parent

# ---------------------------------------------------------------------------------------
# Per-robot task specifications.
#   locked: joints to lock (frozen at the loader's q0, as pinddp.robots does)
#   keep:   alternatively, the joints to keep (every other joint is locked)
#   q0:     SRDF reference name, or list of nq floats of the *reduced* model
#   ee:     [(frame, kind)] kind = frame_placement | frame_translation
#   dq:     {joint: offset} (rad or m) -> q_target = q0 (+) dq (must stay inside limits)
# ---------------------------------------------------------------------------------------
UR_Q0 = [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]
UR_DQ = {"shoulder_pan_joint": 0.5, "shoulder_lift_joint": 0.3, "elbow_joint": -0.4, "wrist_1_joint": 0.3}
PANDA_DQ = {"panda_joint1": 0.4, "panda_joint2": 0.3, "panda_joint4": 0.4, "panda_joint6": -0.3}
BRAVO_DQ = {"joint1": 0.4, "joint2": -0.3, "joint3": 0.3, "joint5": -0.3}
ALEX_DQ = {
    "LeftShoulderPitch": -0.5, "LeftShoulderRoll": 0.3, "LeftElbowPitch": -0.5,
    "RightShoulderPitch": -0.5, "RightShoulderRoll": -0.3, "RightElbowPitch": -0.5,
}
ALEX_NECK = ["NeckYaw", "NeckPitch"]
TIAGO_ARM = [f"arm_{i}_joint" for i in range(1, 8)]
TIAGO_DUAL_ARMS = [f"arm_{s}_{i}_joint" for s in ("left", "right") for i in range(1, 8)]
TIAGO_NOTE = ("only the arm joints are kept: wheels, casters, suspension, head, hand fingers and the "
              "torso lift (prismatic, ~180-300 N of gravity load, 0.07 m/s) are locked at the loader's "
              "neutral configuration")
ALLEGRO_Q0 = [0.0, 0.1, 0.1, 0.1, 0.5, 0.1, 0.1, 0.1, 0.0, 0.1, 0.1, 0.1, 0.0, 0.1, 0.1, 0.1]
ALLEGRO_DQ = {
    "joint_1.0": 0.4, "joint_2.0": 0.4, "joint_5.0": 0.4, "joint_6.0": 0.4,
    "joint_9.0": 0.4, "joint_10.0": 0.4, "joint_13.0": 0.3, "joint_14.0": 0.3,
}
ALLEGRO_TIPS = [(f, "frame_translation") for f in ("link_3.0_tip", "link_7.0_tip", "link_11.0_tip", "link_15.0_tip")]

SPECS = {
    "panda": dict(locked=["panda_finger_joint1", "panda_finger_joint2"], q0="default",
                  ee=[("panda_hand_tcp", "frame_placement")], dq=PANDA_DQ),
    "panda_collision": dict(locked=["panda_finger_joint1", "panda_finger_joint2"],
                            q0=[0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398],
                            ee=[("panda_hand_tcp", "frame_placement")], dq=PANDA_DQ,
                            note="loader drops the SRDF (q0 = neutral, joint 4 outside its limits): "
                                 "q0 is the panda 'default' posture written out"),
    "talos_arm": dict(locked=["gripper_left_joint"], q0="half_sitting",
                      ee=[("gripper_left_base_link", "frame_placement")],
                      # terminal 3e3: with 1e3 the state cost holds the optimum 2.2-2.6 cm off
                      # some random targets of scripts/sweep.py (control weight kept at 1e-2)
                      terminal_weight=3000.0, control_weights=(1e-2,),
                      dq={"arm_left_2_joint": 0.4, "arm_left_3_joint": 0.3, "arm_left_4_joint": -0.4,
                          "arm_left_5_joint": 0.3}),
    "kinova": dict(q0=[1.0, 0.0, 2.617994, 4.712389, -1.0, 0.0, 2.617994, 1.0, 0.0],
                   ee=[("j2s6s200_end_effector", "frame_placement")],
                   dq={"j2s6s200_joint_1": 0.4, "j2s6s200_joint_2": 0.3, "j2s6s200_joint_3": 0.4,
                       "j2s6s200_joint_5": -0.3},
                   note="SRDF 'arm_up' has j2s6s200_joint_3 = -pi/2, outside its URDF limits "
                        "[0.33, 5.95]; q0 is 'arm_up' with joint_3 = 3 pi/2 (same posture, in limits)"),
    "xarm7": dict(q0="home", ee=[("link_eef", "frame_placement")],
                  dq={"joint1": 0.3, "joint2": 0.4, "joint4": 0.5, "joint6": 0.4}),
    "z1": dict(locked=["jointGripper"], q0="arm_up", ee=[("gripperMover", "frame_placement")],
               note="gripperMover (the jaw, rigid once jointGripper is locked) is used because the "
                    "z1 has two frames named gripperStator and pin 4 getFrameId refuses ambiguous names",
               dq={"joint1": 0.4, "joint2": 0.4, "joint3": -0.4, "joint5": 0.3}),
    "bravo7_gripper": dict(locked=["bravo_finger1_joint", "bravo_finger2_joint"], q0="standing",
                           ee=[("grasping_poing", "frame_placement")], dq=BRAVO_DQ),
    "bravo7_no_ee": dict(q0="standing", ee=[("end_effector_ball", "frame_placement")], dq=BRAVO_DQ),
    "baxter": dict(locked=["head_pan", "l_gripper_l_finger_joint", "l_gripper_r_finger_joint",
                           "r_gripper_l_finger_joint", "r_gripper_r_finger_joint"],
                   q0="neutral", ee=[("left_gripper", "frame_placement"), ("right_gripper", "frame_placement")],
                   dq={"left_s0": 0.3, "left_s1": -0.4, "left_e1": 0.5, "left_w1": 0.4,
                       "right_s0": -0.3, "right_s1": -0.4, "right_e1": 0.5, "right_w1": 0.4}),
    "finger_edu": dict(q0="hanging", ee=[("finger_tip_link", "frame_translation")],
                       dq={"finger_base_to_upper_joint": 0.4, "finger_upper_to_middle_joint": 0.4,
                           "finger_middle_to_lower_joint": -0.5}),
    "asr_twodof": dict(q0=[0.0, 0.5], ee=[("Tip", "frame_translation")], dq={"J1": 0.5, "J2": 0.4},
                       note="planar arm in the horizontal plane (both joints about z): gravity does "
                            "no work; a 2-dof arm can only place the tip, hence frame_translation"),
    "allegro_right_hand": dict(q0=ALLEGRO_Q0, ee=ALLEGRO_TIPS, dq=ALLEGRO_DQ,
                               control_weights=(1e-2,),  # 0.1 also converges, in 300 iterations
                               note="neutral has joint_12.0 = 0 below its lower limit 0.263: q0 is an "
                                    "in-limit relaxed open hand"),
    "allegro_left_hand": dict(q0=ALLEGRO_Q0, ee=ALLEGRO_TIPS, dq=ALLEGRO_DQ,
                              control_weights=(1e-2,),  # 0.1 also converges, in 300 iterations
                              note="neutral has joint_12.0 = 0 below its lower limit 0.263: q0 is an "
                                   "in-limit relaxed open hand"),
    "alex_nub_hands": dict(locked=ALEX_NECK, q0=[0.0] * 17,
                           ee=[("leftNub", "frame_placement"), ("rightNub", "frame_placement")], dq=ALEX_DQ),
    "alex_psyonic_hands": dict(
        locked=ALEX_NECK + [f"{s}_{f}_q{i}" for s in ("Left", "Right")
                            for f in ("index", "middle", "pinky", "ring", "thumb") for i in (1, 2)],
        q0="default",
        ee=[("LeftPsyonicAbilityBaseLink", "frame_placement"), ("RightPsyonicAbilityBaseLink", "frame_placement")],
        dq=ALEX_DQ),
    "alex_sake_hands": dict(
        locked=ALEX_NECK + [f"{s}_GRIPPER_X{i}" for s in ("Left", "Right") for i in (1, 2)],
        q0="default", ee=[("LeftSakePalmLink", "frame_placement"), ("RightSakePalmLink", "frame_placement")],
        dq=ALEX_DQ),
    "tiago": dict(keep=TIAGO_ARM, q0=[0.4, 0.3, -1.0, 1.5, 0.0, 0.5, 0.0],
                  ee=[("arm_tool_link", "frame_placement")],
                  dq={"arm_1_joint": 0.4, "arm_2_joint": 0.3, "arm_4_joint": -0.4, "arm_6_joint": -0.3},
                  note=TIAGO_NOTE),
    "tiago_no_hand": dict(keep=TIAGO_ARM, q0=[0.4, 0.3, -1.0, 1.5, 0.0, 0.5, 0.0],
                          ee=[("arm_tool_link", "frame_placement")],
                          dq={"arm_1_joint": 0.4, "arm_2_joint": 0.3, "arm_4_joint": -0.4, "arm_6_joint": -0.3},
                          note=TIAGO_NOTE),
    "tiago_dual": dict(keep=TIAGO_DUAL_ARMS, note=TIAGO_NOTE,
                       q0=[0.0, 0.3, 0.0, 1.0, 0.0, 0.3, 0.0] * 2,
                       ee=[("arm_left_tool_link", "frame_placement"), ("arm_right_tool_link", "frame_placement")],
                       dq={"arm_left_1_joint": 0.4, "arm_left_2_joint": 0.3, "arm_left_4_joint": 0.4,
                           "arm_right_1_joint": 0.4, "arm_right_2_joint": 0.3, "arm_right_4_joint": 0.4}),
    "tiago_pro": dict(keep=TIAGO_DUAL_ARMS, note=TIAGO_NOTE,
                      q0=[0.0, 0.0, 0.0, -0.5, 0.0, 0.0, 0.0] * 2,
                      ee=[("arm_left_tool_link", "frame_placement"), ("arm_right_tool_link", "frame_placement")],
                      dq={"arm_left_1_joint": 0.4, "arm_left_2_joint": -0.3, "arm_left_4_joint": -0.4,
                          "arm_right_1_joint": -0.4, "arm_right_2_joint": -0.3, "arm_right_4_joint": -0.4}),
}
for _n in ("ur3", "ur3_gripper", "ur3_limited", "ur5", "ur5_gripper", "ur5_limited", "ur10", "ur10_limited"):
    SPECS[_n] = dict(q0=UR_Q0, ee=[("tool0", "frame_placement")], dq=UR_DQ,
                     note="no SRDF reference configuration: q0 is the usual UR home "
                          "[0, -pi/2, pi/2, -pi/2, -pi/2, 0] (neutral = stretched, singular)")
SPECS["ur3"]["note"] += "; example-robot-data 5.0.0 maps 'ur3' to UR5Loader, so this is a UR5"

# Pendulums: swing-up from hanging down to upright. q = 0 is upright for all three.
for _n, _q0, _up in (("double_pendulum", [math.pi, 0.0], [0.0] * 4),
                     ("double_pendulum_simple", [math.pi, 0.0], [0.0] * 4),
                     ("double_pendulum_continuous", [-1.0, 0.0, 1.0, 0.0], [1.0, 0.0, 1.0, 0.0, 0.0, 0.0])):
    SPECS[_n] = dict(q0=_q0, swingup=_up, T=150, dt=0.01, control_weights=(1e-3, 1e-4))

CONTROL_WEIGHTS = (0.1, 1e-2, 1e-3, 1e-4)  # tried in order; the largest that passes is kept
MAX_ITER = 400  # slow finishes exist (kinova sweep targets need 200-560 iterations, Crocoddyl too)
TOL_M = 0.01


# ---------------------------------------------------------------------------------------
def quiet_load(name):
    from example_robot_data import robots_loader as rl

    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return rl.loader(name)


def ref_configs(loader, synth=True):
    """SRDF reference configurations (as pinddp.robots resolves them: with synth, the loader's
    q0 is also exposed under the loader's ref_posture name, even without an SRDF)."""
    model = loader.robot.model
    refs = {}
    if loader.srdf_path:
        m = model.copy()
        try:
            pin.loadReferenceConfigurations(m, loader.srdf_path, False)
            refs = {e.key(): np.array(e.data()) for e in m.referenceConfigurations}
        except Exception:
            pass
    if synth:
        refs.setdefault(getattr(loader, "ref_posture", None) or "default", np.array(loader.robot.q0))
    return refs


def limit_flags(model):
    flags = []
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    for j in range(1, model.njoints):
        J = model.joints[j]
        name = model.names[j]
        iq, iv = J.idx_q, J.idx_v
        l, h = lo[iq:iq + J.nq], hi[iq:iq + J.nq]
        v, e = model.velocityLimit[iv:iv + J.nv], model.effortLimit[iv:iv + J.nv]
        if np.all(l == 0) and np.all(h == 0):
            flags.append(f"{name}: position limits are zero (absent from the URDF)")
        elif not np.all(np.isfinite(l)) or not np.all(np.isfinite(h)):
            flags.append(f"{name}: infinite position limits")
        if np.any(v == 0):
            flags.append(f"{name}: velocity limit 0")
        if np.any(~np.isfinite(v)):
            flags.append(f"{name}: velocity limit inf")
        if np.any(e == 0):
            flags.append(f"{name}: effort limit 0")
        if np.any(~np.isfinite(e)):
            flags.append(f"{name}: effort limit inf")
        if np.any((v >= 1000) & np.isfinite(v)) or np.any((e >= 1000) & np.isfinite(e)):
            flags.append(f"{name}: very large (placeholder-looking?) limits (velocity {v.tolist()}, effort {e.tolist()})")
    return flags


def out_of_limits(model, q):
    bad = []
    for j in range(1, model.njoints):
        J = model.joints[j]
        if J.nq != J.nv:  # continuous joints: (cos, sin), limits are meaningless
            continue
        iq = J.idx_q
        l, h = model.lowerPositionLimit[iq:iq + J.nq], model.upperPositionLimit[iq:iq + J.nq]
        if np.all(l == h):
            continue
        qq = q[iq:iq + J.nq]
        if np.any(qq < l - 1e-9) or np.any(qq > h + 1e-9):
            bad.append(f"{model.names[j]} = {float(qq[0]):.4f} not in [{float(l[0]):.4f}, {float(h[0]):.4f}]")
    return bad


def survey_all():
    from example_robot_data import robots_loader as rl

    fixed, excluded, failed = {}, {}, {}
    for name in sorted(rl.ROBOTS):
        try:
            ld = quiet_load(name)
        except Exception as exc:
            failed[name] = f"{type(exc).__name__}: {exc}"
            continue
        model = ld.robot.model
        root = model.joints[1].shortname()
        if root in ("JointModelFreeFlyer", "JointModelPlanar"):
            why = f"root joint {root}"
            if getattr(ld, "free_flyer", False):
                why += " (added by the loader: free_flyer = True)"
            excluded[name] = why
            continue
        data = model.createData()
        q0 = np.array(ld.robot.q0)
        g = pin.rnea(model, data, q0, np.zeros(model.nv), np.zeros(model.nv))
        refs = ref_configs(ld, synth=False)
        joints = []
        for j in range(1, model.njoints):
            J = model.joints[j]
            iq, iv = J.idx_q, J.idx_v
            joints.append(dict(
                name=model.names[j], type=J.shortname(), idx_q=iq, idx_v=iv, nq=J.nq, nv=J.nv,
                lower=model.lowerPositionLimit[iq:iq + J.nq].tolist(),
                upper=model.upperPositionLimit[iq:iq + J.nq].tolist(),
                velocity=model.velocityLimit[iv:iv + J.nv].tolist(),
                effort=model.effortLimit[iv:iv + J.nv].tolist(),
                armature=model.armature[iv:iv + J.nv].tolist(),
                gravity_torque_q0=g[iv:iv + J.nv].tolist(),
            ))
        over = [f"{jj['name']}: |g(q0)| = {abs(jj['gravity_torque_q0'][0]):.2f} > effort {jj['effort'][0]}"
                for jj in joints if jj["nv"] == 1 and abs(jj["gravity_torque_q0"][0]) > jj["effort"][0] > 0]
        fixed[name] = dict(
            loader=type(ld).__name__, description_file=ld.df_path.split("/robots/")[-1],
            srdf=ld.srdf_path.split("/robots/")[-1] if ld.srdf_path else None,
            loader_ref_posture=getattr(ld, "ref_posture", None),
            nq=model.nq, nv=model.nv, mass=float(sum(i.mass for i in model.inertias)),
            root_joint=root, joints=joints,
            frames=[f.name for f in model.frames],
            reference_configurations={k: v.tolist() for k, v in refs.items()},
            q0_loader=q0.tolist(),
            gravity_torque_q0_max=float(np.max(np.abs(g))) if model.nv else 0.0,
            armature_nonzero=bool(np.any(model.armature != 0)),
            limit_flags=limit_flags(model),
            references_out_of_limits={k: out_of_limits(model, v) for k, v in refs.items() if out_of_limits(model, v)},
            gravity_exceeds_effort_at_q0=over,
        )
    return fixed, excluded, failed


# ---------------------------------------------------------------------------------------
def build_robot(name, locked, q0_spec):
    """Load + lock like pinddp.robots: locked joints frozen at the loader's q0."""
    ld = quiet_load(name)
    model, cmodel = ld.robot.model, ld.robot.collision_model
    q_lock = np.array(ld.robot.q0)
    refs = ref_configs(ld)
    keep_idx = np.arange(model.nq)
    if locked:
        ids = [model.getJointId(j) for j in locked]
        assert all(i < model.njoints for i in ids), locked
        drop = set()
        for jid in ids:
            J = model.joints[jid]
            drop.update(range(J.idx_q, J.idx_q + J.nq))
        keep_idx = np.array([i for i in range(model.nq) if i not in drop])
        model, cmodel = pin.buildReducedModel(model, cmodel, ids, q_lock)
    if isinstance(q0_spec, str):
        q0 = refs[q0_spec][keep_idx]
    else:
        q0 = np.array(q0_spec, float)
    assert q0.shape == (model.nq,), (name, q0.shape, model.nq)
    return model, cmodel, q0


def new_collisions(model, cmodel, q0, q1):
    """Collision pairs in contact at q1 but not at q0 (adjacent-link contacts cancel out)."""
    if len(cmodel.geometryObjects) == 0:
        return None
    cm = cmodel.copy()
    cm.addAllCollisionPairs()
    out = []
    sets = []
    for q in (q0, q1):
        d, gd = model.createData(), cm.createData()
        pin.computeCollisions(model, d, cm, gd, q, False)
        s = set()
        for k, cp in enumerate(cm.collisionPairs):
            if gd.collisionResults[k].isCollision():
                s.add((cm.geometryObjects[cp.first].name, cm.geometryObjects[cp.second].name))
        sets.append(s)
    out = sorted(sets[1] - sets[0])
    return out


def fmt(x, nd=6):
    """A TOML list of floats (always with a decimal point or exponent)."""
    return "[" + ", ".join(repr(float(round(v, nd)) + 0.0) for v in x) + "]"


def write_task(name, spec, info, w_u):
    locked = spec.get("locked")
    if "keep" in spec:
        full = quiet_load(name).robot.model
        locked = [full.names[j] for j in range(1, full.njoints) if full.names[j] not in spec["keep"]]
    model, cmodel, q0 = build_robot(name, locked, spec["q0"])
    T, dt = spec.get("T", 100), spec.get("dt", 0.01)
    lines = [f"# pinddp bundled task for example-robot-data robot {name!r} "
             f"(nq = {model.nq}, nv = {model.nv} after locking).",
             "# Generated by robots/_survey.py; see robots/README.md for the Crocoddyl check."]
    if spec.get("note"):
        lines.append(f"# Note: {spec['note']}.")
    costs = []
    if "swingup" in spec:
        lines += ["# Swing-up: start hanging down, reach the upright state (q = 0 is upright: the links",
                  "# point along +z, potential energy maximal). Both joints are actuated (fully actuated",
                  "# double pendulum). A large terminal state weight, a small control weight."]
        if model.nq != model.nv:
            lines.append("# Continuous joints: q = (cos th1, sin th1, cos th2, sin th2); hanging = th1 = pi.")
        costs.append(dict(kind="state", weight=0.01, terminal_weight=1e4, reference=spec["swingup"]))
        costs.append(dict(kind="control", weight=w_u))
        q_target, coll = None, None
    else:
        q_target = q0.copy()
        dv = np.zeros(model.nv)
        for j, off in spec["dq"].items():
            J = model.joints[model.getJointId(j)]
            assert J.nv == 1
            dv[J.idx_v] = off
        q_target = pin.integrate(model, q0, dv)
        bad = out_of_limits(model, q_target)
        assert not bad, (name, bad)
        d = model.createData()
        pin.framesForwardKinematics(model, d, q_target)
        lines.append(f"# Target = forward kinematics at q_target = q0 (+) {json.dumps(spec['dq'])}")
        lines.append(f"#   q_target = {fmt(q_target)}")
        coll = new_collisions(model, cmodel, q0, q_target)
        for frame, kind in spec["ee"]:
            M = d.oMf[model.getFrameId(frame)]
            c = dict(kind=kind, frame=frame, translation=M.translation.tolist(), weight=1.0,
                     terminal_weight=spec.get("terminal_weight", 1000.0))
            if kind == "frame_placement":
                c["rotation"] = M.rotation.tolist()
            costs.append(c)
        costs.append(dict(kind="state", weight=0.1))
        costs.append(dict(kind="control", weight=w_u))
    d0 = model.createData()
    gmax = float(np.max(np.abs(pin.rnea(model, d0, q0, np.zeros(model.nv), np.zeros(model.nv)))))
    ws = list(spec.get("control_weights", CONTROL_WEIGHTS))
    crit = "final state error < 1e-2" if "swingup" in spec else "final error < 1 cm"
    lines.append(f"# Control weight {w_u:g}: largest of {ws} for which Crocoddyl FDDP converges "
                 f"with {crit} (max |g(q0)| = {gmax:.3g} N m).")
    lines.append("")
    lines.append("[robot]")
    lines.append(f'model = "{name}"')
    if locked:
        if len(locked) <= 4:
            lines.append("locked_joints = [" + ", ".join(f'"{j}"' for j in locked) + "]")
        else:
            lines.append("locked_joints = [")
            lines += [f'    "{j}",' for j in locked]
            lines.append("]")
    if isinstance(spec["q0"], str):
        lines.append(f'q0 = "{spec["q0"]}"')
    else:
        if locked:
            lines.append(f"# q0 lists the nq = {model.nq} coordinates of the model after locking")
        lines.append("q0 = " + fmt(spec["q0"]))
    lines += ["", "[problem]", f"T = {T}", f"dt = {dt}", 'integrator = "euler"', 'dynamics = "forward"']
    for c in costs:
        lines += ["", "[[cost]]", f'kind = "{c["kind"]}"']
        if "frame" in c:
            lines.append(f'frame = "{c["frame"]}"')
            lines.append("translation = " + fmt(c["translation"]))
        if "rotation" in c:
            lines.append("rotation = [" + ", ".join(fmt(r, 9) for r in c["rotation"]) + "]")
        if "reference" in c:
            lines.append("reference = " + fmt(c["reference"]))
        lines.append(f"weight = {c['weight']!r}")
        if c.get("terminal_weight"):
            lines.append(f"terminal_weight = {c['terminal_weight']!r}")
    lines += ["", "[solver]", 'name = "fddp"', f"max_iter = {MAX_ITER}", ""]
    text = "\n".join(lines)
    (HERE / f"{name}.toml").write_text(text)
    return dict(q_target=None if q_target is None else q_target.tolist(),
                new_collisions_at_target=coll, locked_joints=locked or [])


# ---------------------------------------------------------------------------------------
def croc_check(path):
    """Build the task file's problem in Crocoddyl and solve it with SolverFDDP."""
    import crocoddyl

    task = tomllib.loads(pathlib.Path(path).read_text())
    rb, pr = task["robot"], task["problem"]
    model, _, q0 = build_robot(rb["model"], rb.get("locked_joints"), rb["q0"])
    T, dt = pr["T"], pr["dt"]
    assert pr["integrator"] == "euler" and pr["dynamics"] == "forward"
    state = crocoddyl.StateMultibody(model)
    actuation = crocoddyl.ActuationModelFull(state)
    nu = actuation.nu
    x0 = np.concatenate([q0, np.zeros(model.nv)])
    run, term = crocoddyl.CostModelSum(state, nu), crocoddyl.CostModelSum(state, nu)
    frames = []
    for i, c in enumerate(task["cost"]):
        k = c["kind"]
        if k == "frame_placement":
            fid = model.getFrameId(c["frame"])
            R = np.array(c["rotation"])
            Mref = pin.SE3(R, np.array(c["translation"]))
            res = crocoddyl.ResidualModelFramePlacement(state, fid, Mref, nu)
            frames.append((fid, np.array(c["translation"]), R))
        elif k == "frame_translation":
            fid = model.getFrameId(c["frame"])
            res = crocoddyl.ResidualModelFrameTranslation(state, fid, np.array(c["translation"]), nu)
            frames.append((fid, np.array(c["translation"]), None))
        elif k == "state":
            xref = np.array(c["reference"]) if "reference" in c else x0
            res = crocoddyl.ResidualModelState(state, xref, nu)
        elif k == "control":
            res = crocoddyl.ResidualModelControl(state, np.array(c.get("reference", np.zeros(nu))))
        else:
            raise ValueError(k)
        cost = crocoddyl.CostModelResidual(state, res)
        if c.get("weight"):
            run.addCost(f"{k}{i}", cost, c["weight"])
        if c.get("terminal_weight"):
            term.addCost(f"{k}{i}", cost, c["terminal_weight"])
    dam_r = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, run)
    dam_t = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, term)
    problem = crocoddyl.ShootingProblem(
        x0, [crocoddyl.IntegratedActionModelEuler(dam_r, dt)] * T, crocoddyl.IntegratedActionModelEuler(dam_t, 0.0))
    solver = crocoddyl.SolverFDDP(problem)
    d = model.createData()
    g0 = pin.rnea(model, d, q0, np.zeros(model.nv), np.zeros(model.nv))
    t0 = time.perf_counter()
    converged = solver.solve([x0] * (T + 1), [g0] * T, task.get("solver", {}).get("max_iter", 100), False)
    elapsed = time.perf_counter() - t0
    xT = solver.xs[-1]
    qT = xT[:model.nq]
    pin.framesForwardKinematics(model, d, qT)
    pos_err, rot_err = [], []
    for fid, p, R in frames:
        pos_err.append(float(np.linalg.norm(d.oMf[fid].translation - p)))
        if R is not None:
            rot_err.append(float(np.linalg.norm(pin.log3(R.T @ d.oMf[fid].rotation))))
    out = dict(converged=bool(converged), iterations=int(solver.iter), cost=float(solver.cost),
               stop=float(solver.stop), solve_time_s=elapsed,
               max_gap=float(max(np.max(np.abs(f)) for f in solver.fs)),
               final_position_error_m=max(pos_err) if pos_err else None,
               final_rotation_error_rad=max(rot_err) if rot_err else None,
               max_abs_torque=float(np.max(np.abs(np.array(solver.us)))),
               final_velocity_norm=float(np.linalg.norm(xT[model.nq:])))
    for c in task["cost"]:
        if c["kind"] == "state" and "reference" in c:
            out["final_state_error"] = float(np.linalg.norm(state.diff(np.array(c["reference"]), xT)))
    return out


def pinddp_check(path):
    """Run `python -m pinddp solve TASK --json` (the repo's own solver) on one task file."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(tmp) / "r.json"
        proc = subprocess.run([sys.executable, "-m", "pinddp", "solve", str(path), "--json", str(out), "--quiet"],
                              cwd=HERE.parent, capture_output=True, text=True, timeout=600)
        if not out.exists():
            return dict(exit_status=proc.returncode, error=proc.stderr.strip()[-500:])
        r = json.loads(out.read_text())
    return dict(exit_status=proc.returncode, converged=r["converged"], iterations=r["iterations"], cost=r["cost"],
                max_gap=r["max_gap"], solve_time_s=r["solve_time_s"], solver=r.get("solver"))


def passes(r):
    """Converged, and final frame error < 1 cm (pendulums: final state error < 1e-2)."""
    if not r["converged"]:
        return False
    if r["final_position_error_m"] is None:
        return r["final_state_error"] < 1e-2
    return r["final_position_error_m"] < TOL_M


def err_str(r):
    if r["final_position_error_m"] is None:
        return f"state {r['final_state_error']:.1e}"
    return f"{1000 * r['final_position_error_m']:.3f}"


# ---------------------------------------------------------------------------------------
def _pd(r, key):
    if not r:
        return "-"
    if "error" in r:
        return "error"
    v = r[key]
    return f"{v:.4g}" if key == "cost" else (f"{v}" if r["converged"] else f"{v} (not conv.)")


def readme(fixed, excluded, failed, tasks, results, pinddp_results):
    L = ["# Bundled robot catalogue", "",
         "One default task per fixed-base robot of example-robot-data 5.0.0: `robots/NAME.toml`, "
         "run with `pinddp solve NAME`. The task-file format is docs/design.md section 2 (plus "
         "`reference` on `state` / `control` costs). Files are generated by `robots/_survey.py`, "
         "which also writes the raw survey to `robots/_survey.json` (joints, limits, frames, "
         "SRDF configurations, gravity torques, armature, Crocoddyl results).", "",
         "## The tasks", "",
         "- Arms and hands: reach a target that is the forward kinematics of an in-limit "
         "configuration `q_target = q0 (+) offsets` (0.3-0.5 rad on a few joints; written in each "
         "file's comments). `frame_placement` (weight 1, terminal 1000) for tool/hand frames, "
         "`frame_translation` for fingertips and the 2-dof planar arm; `state` weight 0.1 "
         "(reference x0); `control` weight the largest of 0.1 / 1e-2 / 1e-3 / 1e-4 for which "
         "the Crocoddyl check below reaches < 1 cm. T = 100, dt = 0.01, euler, forward.",
         "- Dual-arm robots (baxter, alex_*, tiago_dual, tiago_pro) get one frame_placement per hand; "
         "the allegro hands get one frame_translation per fingertip.",
         "- Pendulums: swing-up from hanging (th1 = pi) to upright, T = 150, dt = 0.01: `state` cost "
         "with `reference` = upright state, weight 0.01, terminal weight 1e4; small control weight. "
         "**q = 0 is upright** for all three (links along +z: potential energy 0.955 J at q = 0 vs "
         "-0.544 J at th1 = pi for double_pendulum). `double_pendulum_continuous` uses continuous "
         "joints, nq = 4: q = (cos th1, sin th1, cos th2, sin th2), upright = [1, 0, 1, 0], hanging "
         "= [-1, 0, 1, 0]; its state reference has nx = 6 entries.",
         "- Locked joints (gripper / finger / head / wheel / caster / suspension joints that are "
         "not part of the task) are frozen at the loader's q0 (pinddp.multibody.robots does the same). "
         "When `q0` is a list and joints are locked, the list has the nq of the model *after* "
         "locking (as `Robot.configuration` checks it).",
         "- Targets were checked: q_target inside the position limits, and no collision pair "
         "(all pairs of the collision model) that touches at q_target and not at q0.", "",
         "## Crocoddyl check (Crocoddyl 3.2.1 SolverFDDP, pin 4.0.0, quasi-static guess)", "",
         "Same problem as the file: DifferentialActionModelFreeFwdDynamics + ActuationModelFull, "
         "IntegratedActionModelEuler (running costs times dt), CostModelResidual with "
         "FramePlacement / FrameTranslation / State / Control residuals; guess xs = [x0] * (T+1), "
         "us = [g(q0)] * T. Cost is Crocoddyl's (running knots already scaled by dt). Error = "
         "final position error of the worst target frame in mm (pendulums: norm of the final "
         "state error `x_T (-) x_upright`).", "",
         "The last two columns are `pinddp solve NAME --json` (FDDP, same file) when the package is "
         "importable: same converged cost to ~1e-15 relative; pinddp's iteration count is "
         "Crocoddyl's + 1 (it counts the final iteration that meets the stopping test).", "",
         "| robot | nq | nv | locked | q0 | frame(s) | w_u | converged | iterations | cost | final error [mm] | rot. error [rad] | pinddp it. | pinddp cost |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in sorted(results):
        r, t = results[name], tasks[name]
        q0 = t["q0"] if isinstance(t["q0"], str) else "list"
        fr = ", ".join(f for f, _ in SPECS[name].get("ee", [])) or "(state)"
        re_ = "" if r["final_rotation_error_rad"] is None else f"{r['final_rotation_error_rad']:.1e}"
        L.append(f"| {name} | {t['nq']} | {t['nv']} | {len(t['locked_joints'])} | {q0} | {fr} | {t['w_u']:g} | "
                 f"{'yes' if r['converged'] else 'NO'} | {r['iterations']} | {r['cost']:.4g} | "
                 f"{err_str(r)} | {re_} | {_pd(pinddp_results.get(name), 'iterations')} | "
                 f"{_pd(pinddp_results.get(name), 'cost')} |")
    L += ["", "## Excluded robots (not fixed-base)", "",
          "| robot | why |", "|---|---|"]
    for n, why in sorted(excluded.items()):
        L.append(f"| {n} | {why} |")
    L += ["", "## Robots that fail to load", ""]
    for n, why in sorted(failed.items()):
        L.append(f"- `{n}`: {why} (it would be a free-flyer robot anyway).")
    L += ["", "## Oddities found by the survey", ""]
    L += [
        "- `ur3` loads **UR5** (example-robot-data 5.0.0 maps `\"ur3\": UR5Loader`); `ur3_gripper` "
        "and `ur3_limited` are real UR3 models.",
        "- `ur5_gripper` / `ur3_gripper` have no gripper joints (nq = 6).",
        "- No SRDF reference configuration for the UR family, tiago*, allegro*, alex_nub_hands, "
        "asr_twodof and the pendulums: q0 lists are given instead (their neutral configurations are "
        "stretched / singular, at a limit or outside limits). xarm7 `home` (used) is all zeros, arm "
        "straight up. The ur3/ur5 SRDFs exist but hold no group_state.",
        "- Loaders without an SRDF still carry a `ref_posture` class attribute (\"half_sitting\" by "
        "default, e.g. allegro*): pinddp.multibody.robots exposes the neutral q0 under that name.",
        "- `baxter` at `neutral` (arms stretched forward): |g| of left_s1 / right_s1 = 56.4 N m exceeds "
        "the 50 N m effort limit; tiago_dual's suspension joints (locked) likewise (116 > 100 N).",
        "- `panda_collision`: the loader discards its SRDF path and sets q0 = neutral, which puts "
        "panda_joint4 = 0 outside [-3.07, -0.07]; the task writes the panda default posture out.",
        "- `kinova` SRDF `arm_up` has joint_3 = -pi/2 outside its limits [0.33, 5.95] (limits use "
        "[0, 2 pi)); the task uses the equivalent 3 pi/2.",
        "- `alex_psyonic_hands` SRDF `default` has the thumb_q1 joints at 0.001 above their upper "
        "limit 0 (they are locked in the task).",
        "- `bravo7_*`: continuous joints 1, 4, 6 have infinite velocity and effort limits; the "
        "gravity torque of joint2 at `standing` (9.67 N m) exceeds its effort limit (9 N m).",
        "- Pendulums: position, velocity *and effort* limits are all zero in the URDFs (no limits "
        "given): a `torque_limits` or `joint_position_limits` constraint would be infeasible.",
        "- Placeholder limits: baxter head_pan (velocity 1e4, effort 5e4), finger_edu (1000 / 1000), "
        "alex right shoulder / elbow (100 / 1000).",
        "- Armature is zero for every fixed-base robot except talos_arm (0.1 on the arm joints).",
        "- tiago / tiago_dual / tiago_pro / tiago_no_hand are fixed-base in example-robot-data "
        "(wheels, casters and suspension are ordinary joints on a fixed base_footprint; no planar "
        "root joint): included, with everything but the arm joints locked (the torso lift too).",
        "- so100 / so101 are arms but their loaders add a free-flyer root: excluded.",
        "- bravo7_gripper's grasp frame is spelled `grasping_poing` in the URDF.",
        "- z1 has two frames named `gripperStator` (FIXED_JOINT and BODY, same placement).",
    ]
    L.append("")
    L.append("Per-robot limit flags, out-of-limit SRDF configurations and gravity torques are in "
             "`_survey.json` (`survey.fixed_base.NAME`).")
    (HERE / "README.md").write_text("\n".join(L) + "\n")


def main():
    only_check = "--check" in sys.argv
    fixed, excluded, failed = survey_all()
    missing = sorted(set(fixed) - set(SPECS))
    assert not missing, f"no task spec for fixed-base robots {missing}"
    tasks, results = {}, {}
    for name in sorted(SPECS):
        spec, info = SPECS[name], fixed[name]
        tried = []
        for w_u in ([None] if only_check else spec.get("control_weights", CONTROL_WEIGHTS)):
            meta = {} if only_check else write_task(name, spec, info, w_u)
            r = croc_check(HERE / f"{name}.toml")
            tried.append(dict(w_u=w_u, **{k: r[k] for k in ("converged", "iterations", "final_position_error_m")}))
            if passes(r):
                break
        task = tomllib.loads((HERE / f"{name}.toml").read_text())
        wu = [c for c in task["cost"] if c["kind"] == "control"][0]["weight"]
        m, _, _ = build_robot(name, task["robot"].get("locked_joints"), task["robot"]["q0"])
        tasks[name] = dict(q0=task["robot"]["q0"], nq=m.nq, nv=m.nv, w_u=wu, tried=tried,
                           **{**meta, "locked_joints": task["robot"].get("locked_joints", [])})
        results[name] = r
        print(f"{name:28s} w_u={wu:<7g} conv={r['converged']!s:5s} it={r['iterations']:3d} "
              f"cost={r['cost']:.4g} err={err_str(r)} "
              f"rot={r['final_rotation_error_rad']} coll={meta.get('new_collisions_at_target')}", flush=True)
    pinddp_results = {}
    if "--no-pinddp" not in sys.argv:
        for name in sorted(SPECS):
            try:
                pinddp_results[name] = pinddp_check(HERE / f"{name}.toml")
            except Exception as exc:  # pinddp not importable / not yet written
                pinddp_results[name] = dict(error=f"{type(exc).__name__}: {exc}")
            print(name, "pinddp:", pinddp_results[name], flush=True)
    out = dict(generator="robots/_survey.py",
               versions=dict(pinocchio=pin.__version__, **_versions()),
               survey=dict(fixed_base=fixed, excluded=excluded, failed_to_load=failed),
               tasks=tasks, crocoddyl_check=results, pinddp_check=pinddp_results)
    (HERE / "_survey.json").write_text(json.dumps(out, indent=1, default=float) + "\n")
    readme(fixed, excluded, failed, tasks, results, pinddp_results)
    bad = [n for n, r in results.items() if not passes(r)]
    print("FAILING:", bad)


def _versions():
    import importlib.metadata as md

    v = {}
    for p in ("crocoddyl", "example-robot-data"):
        try:
            v[p] = md.version(p)
        except Exception:
            v[p] = None
    return v


if __name__ == "__main__":
    main()
