#!/usr/bin/env python3
"""Runs cpggym's own Bioloid URDF in MuJoCo and PyBullet, where installed, and prints
simulated seconds per wall second as JSON. `cpggym-server sim-bench` calls it once per
round, between its own engines' runs, and puts their figures beside these.

The model is the same URDF: MuJoCo's URDF compiler (plus a free joint, a floor and
position actuators: kp 9 N m/rad, torque limit 1.5 N m, joint armature 0.01 kg m^2, as
cpggym's AX-12A model), and PyBullet's URDF loader with position-controlled motors at
1.5 N m. The motion is sim-bench's `sine` scenario: the stand pose plus a 1 Hz sinusoid of
0.1 rad on every joint, free-standing, one core, no rendering, at the step `--dt` (sim-bench
passes its own). Robot links do not collide with each other in any engine, as in ours
(`sim.self_collision = false`); they collide with the floor. MuJoCo's contact options
come from one place, MUJOCO_SETTINGS below (the fidelity suite's choice: the elliptic cone
at impratio 100, the rest MuJoCo's defaults), which every MuJoCo model of bench/ gets
(apply_settings); the speed anchors alone are timed with MuJoCo's own defaults (pyramidal
cone, impratio 1), its fastest, unless
`--mujoco-contact calibrated`. Each MuJoCo figure names the options it was timed with.

With `--goals FILE` the motion is instead a recorded gait's goals (what `cpggym-server
sim-bench` writes for its CPG gait: the corpus's goal record, as bench/corpus_mujoco.py
reads it): the robot starts in the gait's pose with its lowest point on the floor, on its
support (none, or the arm), and the goals pass through the AX-12A's rate limit into the
position actuators. The commands are precomputed before the clock starts (the limit is
open-loop), so the anchors time MuJoCo's step alone, as ours time our step alone.
PyBullet is not run on a gait.

Each anchor is timed separately, each the way its best users drive it (no per-joint
Python loop: that is how this script once timed MuJoCo, and it halved MuJoCo's figure):
- `mujoco_vector`: the controls precomputed, set as one vector per step, `mj_step`;
- `mujoco_rollout`: the whole control sequence handed to `mujoco.rollout`, all in C;
- `pybullet_array`: precomputed targets through `setJointMotorControlArray`.
"""
import argparse
import json
import math
import os
import sys
import tempfile
import time
import xml.etree.ElementTree as ET

STAND = {"shoulder_roll": 0.15, "elbow": 0.3, "hip_pitch": 0.3, "knee": 0.6, "ankle_pitch": 0.3}


def stand_angle(name):
    return STAND.get(name[2:], 0.0)


def target(name, t):
    q = stand_angle(name) + 0.1 * math.sin(2 * math.pi * 1.0 * t)
    return q


# MuJoCo's contact and solver options for every model of bench/ (the fidelity suite's,
# the corpus replay's and the arbiter's; the speed anchors' under `--mujoco-contact
# calibrated`, since they time MuJoCo's faster defaults otherwise), chosen by the closed-form
# fidelity suite alone, never by the corpus (docs/benchmarks.md, "MuJoCo's settings"):
# the fewest keys changed from MuJoCo's defaults under which it passes every case it can
# pass at MUJOCO_DT, the step it is used at, and among those the nearest to the closed
# forms (the sum of each passing case's error over its tolerance). The defaults (pyramidal
# cone, impratio 1) creep 10 mm on the suite's stick incline, where friction should hold
# the box, and on the diagonal incline they slide 1.1 m: a pyramid on four edges bounds
# friction by mu/sqrt(2) at 45 degrees to its edges, so no pyramidal setting passes the
# diagonal cases. The elliptic (Coulomb) cone with frictional impedance 100 times the
# normal one (`impratio`) holds the box to 0.1 mm on both; `impratio` 10 and noslip
# iterations with the elliptic cone pass too, further from the closed forms. No point
# passes the `slide-lift` cases: the sliding box hops 6-130 mm clear in MuJoCo at 1 ms
# under every setting tried, so those cases are MuJoCo's finding, not a choice between
# settings. The keys are the cone, `impratio`, `noslip_iterations`, the integrator, and
# every geom's `solref`, `solimp` and `condim` (all geoms alike, so MuJoCo's mixing of a
# pair changes nothing).
MUJOCO_DEFAULTS = {
    "cone": "pyramidal",
    "impratio": 1.0,
    "noslip_iterations": 0,
    "integrator": "euler",
    "solref": (0.02, 1.0),
    "solimp": (0.9, 0.95, 0.001, 0.5, 2.0),
    "condim": 3,
}
MUJOCO_SETTINGS = {**MUJOCO_DEFAULTS, "cone": "elliptic", "impratio": 100.0}
# What `--mujoco-contact` names.
MUJOCO_CONTACTS = {"calibrated": MUJOCO_SETTINGS, "default": MUJOCO_DEFAULTS}
# MuJoCo's own step wherever it stands in for the robot (the fidelity suite, the corpus
# replay): finer than our 5 ms, because the position servo (kp 9 N m/rad) is stiff against
# the 0.01 kg m^2 armature and the soft contacts' time constant is a few of MuJoCo's
# steps. The fidelity suite judges MuJoCo at this step, since this is the step the corpus
# replays at. The speed anchors run at sim-bench's own step instead.
MUJOCO_DT = 0.001


def apply_settings(model, settings=None):
    """Sets `settings` (default: MUJOCO_SETTINGS, read at call time) on a compiled
    MjModel, before its MjData is made: the one place every MuJoCo model of bench/ gets
    its contact options, so no script can run MuJoCo otherwise by omission. Returns the
    model."""
    import mujoco

    s = MUJOCO_SETTINGS if settings is None else settings
    unknown = set(s) - set(MUJOCO_DEFAULTS)
    if unknown:
        raise ValueError(f"unknown MuJoCo settings {sorted(unknown)} (known: {sorted(MUJOCO_DEFAULTS)})")
    s = {**MUJOCO_DEFAULTS, **s}
    model.opt.cone = getattr(mujoco.mjtCone, "mjCONE_" + s["cone"].upper())
    model.opt.impratio = s["impratio"]
    model.opt.noslip_iterations = s["noslip_iterations"]
    model.opt.integrator = getattr(mujoco.mjtIntegrator, "mjINT_" + s["integrator"].upper())
    model.geom_solref[:] = s["solref"]
    model.geom_solimp[:] = s["solimp"]
    model.geom_condim[:] = s["condim"]
    return model


def mujoco_model(urdf_text, dt, height=0.289, floor="5 5 0.1", locked=None, self_contacts=True, base="none",
                 settings=None):
    """Our URDF in MuJoCo with a free joint at `height`, a floor, and the AX-12A as
    position actuators (kp 9, clamped at 1.5 N m) with joint damping and armature.
    `locked` (joint name -> angle) holds those joints at those angles by equality
    constraints: the robot made one rigid body, for the fidelity suite's toe pivot.
    `self_contacts=False` keeps robot geoms from colliding with each other (they still
    touch the floor), as cpggym's engines do by default; the fidelity and arbiter
    scripts keep MuJoCo's default. `base="arm"` holds the torso as cpggym's support arm
    does: free in x, z and pitch only (slide, slide, hinge), instead of a free joint.
    `settings`: MuJoCo's contact options (default MUJOCO_SETTINGS; see apply_settings)."""
    import mujoco

    # MuJoCo's URDF compiler drops collision-only links' geoms unless told otherwise.
    urdf_text = urdf_text.replace("<robot name=\"bioloid_typea\">",
                                  "<robot name=\"bioloid_typea\"><mujoco><compiler discardvisual=\"false\" fusestatic=\"false\" balanceinertia=\"true\"/></mujoco>")
    m = mujoco.MjModel.from_xml_string(urdf_text)  # only to be saved as MJCF below: never stepped
    # A file of this call's own: the GA runs several of these scripts at once.
    with tempfile.TemporaryDirectory(prefix="cpggym_mj_") as d:
        path = os.path.join(d, "bioloid.xml")
        mujoco.mj_saveLastXML(path, m)
        tree = ET.parse(path)
    root = tree.getroot()
    wb = root.find("worldbody")
    torso = wb.find("body")
    torso.set("pos", f"0 0 {height}")
    if base == "arm":
        for k, (kind, axis) in enumerate([("slide", "1 0 0"), ("slide", "0 0 1"), ("hinge", "0 1 0")]):
            torso.insert(k, ET.Element("joint", name=f"arm_{k}", type=kind, axis=axis, armature="0", damping="0"))
    else:
        torso.insert(0, ET.Element("freejoint", name="root"))
    if not self_contacts:
        # A pair collides if either geom's contype meets the other's conaffinity: robot
        # geoms (contype 1, conaffinity 0) meet the floor (1, 1) but not each other.
        for g in wb.iter("geom"):
            g.set("contype", "1")
            g.set("conaffinity", "0")
    ET.SubElement(wb, "geom", name="floor", type="plane", size=floor, friction="1 0.005 0.0001")
    opt = root.find("option")
    if opt is None:
        opt = ET.SubElement(root, "option")
    opt.set("timestep", str(dt))
    default = root.find("default")
    if default is None:
        default = ET.SubElement(root, "default")
    ET.SubElement(default, "joint", armature="0.01", damping="0.242")
    act = ET.SubElement(root, "actuator")
    names = [j.get("name") for j in root.iter("joint") if j.get("name") and j.tag == "joint" and not j.get("name").startswith("arm_")]
    for n in names:
        ET.SubElement(act, "position", joint=n, kp="9", forcerange="-1.5 1.5", forcelimited="true")
    if locked:
        eq = ET.SubElement(root, "equality")
        for n, q in locked.items():
            ET.SubElement(eq, "joint", joint1=n, polycoef=f"{q} 0 0 0 0")
    xml = ET.tostring(root, encoding="unicode")
    model = apply_settings(mujoco.MjModel.from_xml_string(xml), settings)
    return model, mujoco.MjData(model)




def lowest_point(model, data):
    """Height of the lowest corner of any robot box (MuJoCo box geoms, not the floor),
    after mj_forward: what the robot is lowered by to stand just on the floor."""
    import math

    lowest = math.inf
    for g in range(model.ngeom):
        if model.geom_bodyid[g] == 0:
            continue
        r = data.geom_xmat[g].reshape(3, 3)
        for sx in (-1, 1):
            for sy in (-1, 1):
                for sz in (-1, 1):
                    off = r @ (model.geom_size[g] * [sx, sy, sz])
                    lowest = min(lowest, data.geom_xpos[g][2] + off[2])
    return lowest


def mujoco_stand(urdf_text, dt, settings=None):
    """The benchmark's MuJoCo model in its stand pose, robot-robot contacts off, with
    the actuated joints' names in actuator order."""
    import mujoco

    model, data = mujoco_model(urdf_text, dt, self_contacts=False, settings=settings)
    names = [model.joint(model.actuator_trnid[i][0]).name for i in range(model.nu)]
    for n in names:
        data.qpos[model.jnt_qposadr[model.joint(n).id]] = stand_angle(n)
    mujoco.mj_forward(model, data)
    return model, data, names


def control_table(names, steps, dt):
    """Every step's targets, computed before the clock starts (steps x joints)."""
    import numpy as np

    t = np.arange(steps) * dt
    wave = 0.1 * np.sin(2 * math.pi * 1.0 * t)
    return np.array([stand_angle(n) for n in names])[None, :] + wave[:, None]


SPEED, MARGIN = 6.2, 0.005


def gait_setup(urdf_text, dt, g, sub=1, settings=None):
    """The benchmark's MuJoCo model at step ``dt`` in the gait's start pose on its
    support, robot-robot contacts off unless the gait's ``self_collision`` (as cpggym's
    ``sim.self_collision``) keeps them, lowered onto the floor, and the actuator command of
    every MuJoCo step: each of the gait's goals held for ``sub`` steps (MuJoCo finer than
    the gait's own step), through the AX-12A's rate limit (env-server/src/robot/servo.rs:
    6.2 rad/s outside a 0.005 rad margin). The limit is open-loop, so the whole table is
    known before the first step. bench/corpus_mujoco.py replays the corpus with it.
    `settings` as mujoco_model's."""
    import mujoco
    import numpy as np

    model, data = mujoco_model(urdf_text, dt, height=0.5, floor="50 50 0.1", self_contacts=g.get("self_collision", False),
                               base=g["support"], settings=settings)
    start = dict(g["joints"])
    names = [n for n, _ in g["joints"]][: g["driven"]]
    act = [model.joint(model.actuator_trnid[i][0]).name for i in range(model.nu)]
    missing = set(start) - set(act)
    if missing:
        raise SystemExit(f"{g['name']}: joints {sorted(missing)} are not in the MuJoCo model")
    for n in act:
        data.qpos[model.jnt_qposadr[model.joint(n).id]] = start[n]
    # MuJoCo gives a pair of geoms the larger of their frictions: the floor's alone would
    # leave the robot's default 1 in charge of every world below 1. Ours give both sides
    # the world's friction, so MuJoCo gets it on both.
    model.geom_friction[:, 0] = g["friction"]
    mujoco.mj_forward(model, data)
    # The lowest robot point just on the floor, at rest, as our engines start.
    data.qpos[2 if g["support"] == "none" else 1] -= lowest_point(model, data)
    mujoco.mj_forward(model, data)
    col = np.array([names.index(n) if n in names else -1 for n in act])
    held = np.array([start[n] for n in act])
    goals = np.asarray(g["goals"], dtype=float)
    table = np.empty((len(goals) * sub, model.nu))
    command = held.copy()
    step_limit = SPEED * dt
    for k in range(len(goals)):
        goal = np.where(col >= 0, goals[k][np.maximum(col, 0)], held)
        for s in range(sub):
            d = goal - command
            command = np.where(np.abs(d) > MARGIN, command + np.clip(d, -step_limit, step_limit), command)
            table[k * sub + s] = command
    return model, data, table


def mujoco_figure(model, torso_z, seconds, wall, dt):
    import mujoco

    # The contact options the figure was timed with, read back from the model.
    contact = {"cone": mujoco.mjtCone(model.opt.cone).name[len("mjCONE_"):].lower(), "impratio": float(model.opt.impratio),
               "noslip_iterations": int(model.opt.noslip_iterations)}
    return {"dt": dt, "nu": model.nu, "nv": model.nv, "sim_per_wall": seconds / wall,
            "torso_height_end": float(torso_z), "version": mujoco.__version__, "contact": contact}


def motion(urdf_text, seconds, dt, gait, settings=None):
    """The model, its data and the control table of every step: the sine, or the gait's."""
    if gait is None:
        model, data, names = mujoco_stand(urdf_text, dt, settings)
        return model, data, control_table(names, int(round(seconds / dt)), dt)
    model, data, table = gait_setup(urdf_text, dt, gait, settings=settings)
    return model, data, table[: int(round(seconds / dt))]


def torso_height(model, qpos):
    """The torso's height from qpos: a free joint's z, or the arm's vertical slide."""
    import mujoco

    return qpos[model.jnt_qposadr[0] + (2 if model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE else 1)]


def run_mujoco_vector(urdf_text, seconds, dt, gait=None, settings=None):
    """One vector assignment and one `mj_step` per step: what is left of Python is a
    loop iteration and two calls."""
    import mujoco

    model, data, ctrl = motion(urdf_text, seconds, dt, gait, settings)
    steps = len(ctrl)
    seconds = steps * dt
    t0 = time.perf_counter()
    for k in range(steps):
        data.ctrl[:] = ctrl[k]
        mujoco.mj_step(model, data)
    wall = time.perf_counter() - t0
    return mujoco_figure(model, torso_height(model, data.qpos), seconds, wall, dt)


def run_mujoco_rollout(urdf_text, seconds, dt, gait=None, settings=None):
    """The whole open-loop control sequence stepped in C by `mujoco.rollout` (MuJoCo
    3.2 and later), one rollout on one thread."""
    import mujoco
    import numpy as np
    from mujoco import rollout

    model, data, table = motion(urdf_text, seconds, dt, gait, settings)
    steps = len(table)
    seconds = steps * dt
    ctrl = table[None, :, :]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state0, spec)
    out = np.empty((1, steps, state0.size))
    t0 = time.perf_counter()
    rollout.rollout(model, data, state0[None, :], ctrl, state=out)
    wall = time.perf_counter() - t0
    # The full-physics state is time, then qpos.
    return mujoco_figure(model, torso_height(model, out[0, -1, 1:1 + model.nq]), seconds, wall, dt)


def run_pybullet_array(urdf_path, seconds, dt):
    """PyBullet with one array call for the 18 targets per step. loadURDF without
    URDF_USE_SELF_COLLISION: robot links do not collide with each other."""
    import pybullet as p

    cid = p.connect(p.DIRECT)
    try:
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        p.setTimeStep(dt, physicsClientId=cid)
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        p.createMultiBody(0, plane, physicsClientId=cid)
        robot = p.loadURDF(urdf_path, [0, 0, 0.289], physicsClientId=cid)
        joints = []
        for i in range(p.getNumJoints(robot, physicsClientId=cid)):
            info = p.getJointInfo(robot, i, physicsClientId=cid)
            if info[2] == p.JOINT_REVOLUTE:
                joints.append((i, info[1].decode()))
        for i, n in joints:
            p.resetJointState(robot, i, stand_angle(n), physicsClientId=cid)
        steps = int(round(seconds / dt))
        idx = [i for i, _ in joints]
        table = control_table([n for _, n in joints], steps, dt).tolist()
        forces = [1.5] * len(idx)
        t0 = time.perf_counter()
        for k in range(steps):
            p.setJointMotorControlArray(robot, idx, p.POSITION_CONTROL, targetPositions=table[k], forces=forces,
                                        physicsClientId=cid)
            p.stepSimulation(physicsClientId=cid)
        wall = time.perf_counter() - t0
        z = p.getBasePositionAndOrientation(robot, physicsClientId=cid)[0][2]
        return {"dt": dt, "nu": len(idx), "sim_per_wall": seconds / wall, "torso_height_end": float(z),
                "version": p.getAPIVersion()}
    finally:
        p.disconnect(cid)


ANCHORS = {
    "mujoco_vector": (run_mujoco_vector, "text"),
    "mujoco_rollout": (run_mujoco_rollout, "text"),
    "pybullet_array": (run_pybullet_array, "path"),
}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--urdf", required=True)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--dt", type=float, default=1 / 200, help="physics step (s); sim-bench passes its own")
    ap.add_argument("--anchors", default=",".join(ANCHORS), help="comma-separated subset of " + ", ".join(ANCHORS))
    ap.add_argument("--goals", help="a recorded gait's goals (JSON, as sim-bench writes them) to replay instead of the sine")
    # The speed anchors time MuJoCo at its fastest, its own defaults: the calibrated
    # options are slower (0.64-0.97 of the defaults' speed on the sine, docs/benchmarks.md,
    # "MuJoCo's settings"), and a slower anchor would flatter our engines.
    ap.add_argument("--mujoco-contact", choices=sorted(MUJOCO_CONTACTS), default="default",
                    help="MuJoCo's contact options: its own defaults (the speed anchors', fastest) or "
                         "`calibrated`, the fidelity suite's MUJOCO_SETTINGS that the other scripts use")
    a = ap.parse_args()
    settings = MUJOCO_CONTACTS[a.mujoco_contact]
    with open(a.urdf) as f:
        text = f.read()
    gait = None
    if a.goals:
        with open(a.goals) as f:
            gait = json.load(f)
        if abs(gait["dt"] - a.dt) > 1e-9:
            ap.error(f"--goals were recorded at dt {gait['dt']}, not --dt {a.dt}")
    scenario = "sine-18dof-free" if gait is None else f"gait-{gait['driven']}dof-{gait['support']} ({gait['name']})"
    out = {"scenario": scenario, "dt": a.dt, "seconds": a.seconds, "engines": {}, "missing": []}
    for name in a.anchors.split(","):
        if name not in ANCHORS:
            ap.error(f"unknown anchor {name!r} (known: {', '.join(ANCHORS)})")
        fn, arg = ANCHORS[name]
        if gait is not None and arg != "text":
            out["missing"].append(f"{name}: not run on a gait")
            continue
        try:
            args = (text if arg == "text" else a.urdf, a.seconds, a.dt)
            if arg == "text":
                out["engines"][name] = fn(*args, gait, settings)
            else:
                out["engines"][name] = fn(*args)
        except ImportError as e:
            out["missing"].append(f"{name}: {e}")
    json.dump(out, sys.stdout, indent=1)


if __name__ == "__main__":
    main()
