#!/usr/bin/env python3
"""The contact-fidelity suite's scenarios in MuJoCo (cpggym-server fidelity --engines mujoco).

Reads the request cpggym-server writes on stdin (the boxes, the robot's stand angles,
start poses and push rule) and prints the trajectories as JSON; cpggym-server judges them
with the same code as its own engines'. The robot is compare_engines.mujoco_model, the
model the speed comparison and the arbiter use; the boxes and the robot alike get
compare_engines.MUJOCO_SETTINGS, the contact options this suite chose (docs/benchmarks.md,
"MuJoCo's settings"), so the suite judges the MuJoCo the other scripts run.

MuJoCo steps at compare_engines.MUJOCO_DT (1 ms), the step the corpus replays it at,
not at the suite's step: an arbiter is judged at the step it is used at. The samples
are still one per suite step (several MuJoCo steps each), so the judge in cpggym-server
reads them as it reads ours.
"""
import json
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

try:
    import mujoco
except ImportError:
    sys.exit("mujoco is not installed in this Python (pip install mujoco)")

from compare_engines import MUJOCO_DT, apply_settings, mujoco_model


def sample(data, t, pos, quat_wxyz, vel):
    w, x, y, z = (float(v) for v in quat_wxyz)
    return {"t": t, "pos": [float(v) for v in pos], "quat": [x, y, z, w], "vel": [float(v) for v in vel]}


def free_sample(data):
    """The free joint's state: position, orientation and world linear velocity."""
    return sample(data, float(data.time), data.qpos[0:3], data.qpos[3:7], data.qvel[0:3])


def box_model(b):
    """A free box on a plane, with the box's friction on both (MuJoCo takes the larger),
    under the shared contact options."""
    mu = b["friction"]
    hx, hy, hz = b["half"]
    x, y, z = b["pos"]
    qx, qy, qz, qw = b["quat"]
    gx, gy, gz = b["gravity"]
    m, fr = b["mass"], f'friction="{mu} 0.005 0.0001"'
    if b.get("welded"):
        # Two halves, the upper one a child body without a joint: welded, as MuJoCo welds.
        geoms = (f'<geom type="box" pos="0 0 {-hz / 2}" size="{hx} {hy} {hz / 2}" mass="{m / 2}" {fr}/>'
                 f'<body pos="0 0 {hz / 2}"><geom type="box" size="{hx} {hy} {hz / 2}" mass="{m / 2}" {fr}/></body>')
    else:
        geoms = f'<geom type="box" size="{hx} {hy} {hz}" mass="{m}" {fr}/>'
    xml = f"""<mujoco><option timestep="{MUJOCO_DT}" gravity="{gx} {gy} {gz}"/>
    <worldbody><geom type="plane" size="5 5 0.1" friction="{mu} 0.005 0.0001"/>
    <body pos="{x} {y} {z}" quat="{qw} {qx} {qy} {qz}"><freejoint/>{geoms}</body>
    </worldbody></mujoco>"""
    return apply_settings(mujoco.MjModel.from_xml_string(xml))


def substeps(dt):
    """MuJoCo steps per suite step `dt` (at least one)."""
    return max(1, int(round(dt / MUJOCO_DT)))


def run_box(b):
    """The box's trajectory, one sample per suite step from the start state."""
    model = box_model(b)
    data = mujoco.MjData(model)
    spin = b.get("spin", 0.0)
    if spin:
        # A free joint's angular velocity is in the body's frame: the world's z, turned in.
        r = np.zeros(9)
        mujoco.mju_quat2Mat(r, data.qpos[3:7])
        data.qvel[3:6] = r[6:9] * spin
    mujoco.mj_forward(model, data)
    out = [free_sample(data)]
    sub = substeps(b["dt"])
    for _ in range(int(round(b["seconds"] / b["dt"]))):
        for _ in range(sub):
            mujoco.mj_step(model, data)
        out.append(free_sample(data))
    return out


class Robot:
    """The robot at a start pose, every joint at its stand angle, servoed or locked."""

    def __init__(self, req, height, quat_xyzw, locked):
        angles = dict(req["joints"])
        text = open(req["urdf"]).read()
        self.model, self.data = mujoco_model(text, MUJOCO_DT, height=height, locked=angles if locked else None)
        self.dt, self.sub = req["dt"], substeps(req["dt"])
        m, d = self.model, self.data
        for n, q in angles.items():
            d.qpos[m.jnt_qposadr[m.joint(n).id]] = q
        qx, qy, qz, qw = quat_xyzw
        d.qpos[0:3] = [0.0, 0.0, height]
        d.qpos[3:7] = [qw, qx, qy, qz]
        for i in range(m.nu):
            d.ctrl[i] = angles[m.joint(m.actuator_trnid[i][0]).name]
        # The free joint's body is the torso.
        self.torso = int(m.jnt_bodyid[m.joint("root").id])
        mujoco.mj_forward(m, d)

    def step(self):
        """One suite step: `sub` MuJoCo steps."""
        for _ in range(self.sub):
            mujoco.mj_step(self.model, self.data)

    def record(self, seconds, out):
        """Steps `seconds`, appending one sample per suite step (and one before)."""
        out.append(free_sample(self.data))
        for _ in range(int(round(seconds / self.dt))):
            self.step()
            out.append(free_sample(self.data))
        return out


def tilt(s):
    x, y, _, _ = s["quat"]
    return math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y))))


def push_falls(req, impulse):
    """As robot::push_falls: settle, push forward for one step, watch; fell by the env's rule."""
    p = req["push"]
    r = Robot(req, req["stand_height"], [0, 0, 0, 1], False)
    traj = r.record(p["settle"], [])
    # The impulse as a force held over one suite step (its MuJoCo substeps), as ours.
    r.data.xfrc_applied[r.torso, 0] = impulse / req["dt"]
    r.step()
    r.data.xfrc_applied[r.torso, :] = 0.0
    traj.append(free_sample(r.data))
    r.record(p["watch"] - req["dt"], traj)
    floor = p["fall_height_fraction"] * traj[0]["pos"][2]
    limit = math.radians(p["fall_tilt_deg"])
    return any(s["pos"][2] < floor or tilt(s) > limit for s in traj)


def push_threshold(req):
    p = req["push"]
    if not push_falls(req, p["max"]):
        return None
    lo, hi = 0.0, p["max"]
    for _ in range(p["halvings"]):
        mid = 0.5 * (lo + hi)
        if push_falls(req, mid):
            hi = mid
        else:
            lo = mid
    return hi


def main():
    req = json.load(sys.stdin)
    out = {"version": mujoco.__version__, "boxes": {}, "toe": {}}
    for b in req["boxes"]:
        out["boxes"][b["name"]] = run_box(b)
    out["standing"] = Robot(req, req["stand_height"], [0, 0, 0, 1], False).record(req["stand_seconds"], [])
    for t in req["toe"]:
        out["toe"][t["name"]] = Robot(req, t["height"], t["quat"], True).record(t["seconds"], [])
    out["push_threshold"] = push_threshold(req)
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
