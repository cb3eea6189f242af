#!/usr/bin/env python3
"""Runs cpggym's own Bioloid URDF in MuJoCo and PyBullet, where installed, and prints
simulated seconds per wall second as JSON. `cpggym-server sim-bench` calls it and puts
rapier's figure beside it.

The model is the same URDF: MuJoCo's URDF compiler (plus a free joint, a floor and
position actuators: kp 9 N m/rad, torque limit 1.5 N m, joint armature 0.01 kg m^2, as
cpggym's AX-12A model), and PyBullet's URDF loader with position-controlled motors at
1.5 N m. The motion is the rapier `sine` scenario's: the stand pose plus a 1 Hz sinusoid of
0.1 rad on every joint, free-standing, one core, no rendering.
"""
import argparse
import json
import math
import re
import sys
import time
import xml.etree.ElementTree as ET

STAND = {"shoulder_roll": 0.15, "elbow": 0.3, "hip_pitch": 0.3, "knee": 0.6, "ankle_pitch": 0.3}


def stand_angle(name):
    return STAND.get(name[2:], 0.0)


def target(name, t):
    q = stand_angle(name) + 0.1 * math.sin(2 * math.pi * 1.0 * t)
    return q


def mujoco_model(urdf_text, dt, height=0.289, floor="5 5 0.1", locked=None):
    """Our URDF in MuJoCo with a free joint at `height`, a floor, and the AX-12A as
    position actuators (kp 9, clamped at 1.5 N m) with joint damping and armature.
    `locked` (joint name -> angle) holds those joints at those angles by equality
    constraints: the robot made one rigid body, for the fidelity suite's toe pivot."""
    import mujoco

    # MuJoCo's URDF compiler drops collision-only links' geoms unless told otherwise.
    urdf_text = urdf_text.replace("<robot name=\"bioloid_typea\">",
                                  "<robot name=\"bioloid_typea\"><mujoco><compiler discardvisual=\"false\" fusestatic=\"false\" balanceinertia=\"true\"/></mujoco>")
    m = mujoco.MjModel.from_xml_string(urdf_text)
    path = "/tmp/cpggym_bioloid_mj.xml"
    mujoco.mj_saveLastXML(path, m)
    tree = ET.parse(path)
    root = tree.getroot()
    wb = root.find("worldbody")
    torso = wb.find("body")
    torso.set("pos", f"0 0 {height}")
    torso.insert(0, ET.Element("freejoint", name="root"))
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
    names = [j.get("name") for j in root.iter("joint") if j.get("name") and j.tag == "joint"]
    for n in names:
        ET.SubElement(act, "position", joint=n, kp="9", forcerange="-1.5 1.5", forcelimited="true")
    if locked:
        eq = ET.SubElement(root, "equality")
        for n, q in locked.items():
            ET.SubElement(eq, "joint", joint1=n, polycoef=f"{q} 0 0 0 0")
    xml = ET.tostring(root, encoding="unicode")
    model = mujoco.MjModel.from_xml_string(xml)
    return model, mujoco.MjData(model)


def run_mujoco(urdf_text, seconds, dt):
    import mujoco

    model, data = mujoco_model(urdf_text, dt)
    jn = [model.joint(model.actuator_trnid[i][0]).name for i in range(model.nu)]
    for i, n in enumerate(jn):
        data.qpos[model.jnt_qposadr[model.joint(n).id]] = stand_angle(n)
    steps = int(round(seconds / dt))
    t0 = time.perf_counter()
    for k in range(steps):
        t = k * dt
        for i, n in enumerate(jn):
            data.ctrl[i] = target(n, t)
        mujoco.mj_step(model, data)
    wall = time.perf_counter() - t0
    return {"dt": dt, "nu": model.nu, "nv": model.nv, "sim_per_wall": seconds / wall,
            "torso_height_end": float(data.qpos[2]), "version": mujoco.__version__}


def run_pybullet(urdf_path, seconds, dt):
    import pybullet as p

    cid = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81)
    p.setTimeStep(dt)
    plane = p.createCollisionShape(p.GEOM_PLANE)
    p.createMultiBody(0, plane)
    robot = p.loadURDF(urdf_path, [0, 0, 0.289])
    joints = [(i, p.getJointInfo(robot, i)[1].decode()) for i in range(p.getNumJoints(robot))]
    for i, n in joints:
        p.resetJointState(robot, i, stand_angle(n))
    steps = int(round(seconds / dt))
    idx = [i for i, _ in joints]
    t0 = time.perf_counter()
    for k in range(steps):
        t = k * dt
        p.setJointMotorControlArray(robot, idx, p.POSITION_CONTROL, targetPositions=[target(n, t) for _, n in joints],
                                    forces=[1.5] * len(idx))
        p.stepSimulation()
    wall = time.perf_counter() - t0
    p.disconnect(cid)
    return {"dt": dt, "sim_per_wall": seconds / wall}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--urdf", required=True)
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args()
    text = open(a.urdf).read()
    out = {"engines": {}, "missing": []}
    for name, fn, arg in (("mujoco_1/240", run_mujoco, text), ("pybullet_1/240", run_pybullet, a.urdf)):
        try:
            out["engines"][name] = fn(arg, a.seconds, 1 / 240)
        except ImportError as e:
            out["missing"].append(f"{name}: {e}")
    json.dump(out, sys.stdout, indent=1)


if __name__ == "__main__":
    main()
