#!/usr/bin/env python3
"""The gait corpus in MuJoCo (cpggym-server fidelity --corpus ... --engines mujoco).

Reads the request cpggym-server writes on stdin: the URDF and, per gait, the goals its
CPG commanded every physics step of our engine, with the joints' start angles, the
support (none, or the arm: the torso kept to x, z and pitch) and the fall rule. Replays
them open-loop with the AX-12A law (compare_engines.gait_setup: the goal rate-limited to
6.2 rad/s outside a 0.005 rad margin; kp 9 N m/rad clamped at 1.5 N m; damping and
armature as compare_engines.mujoco_model) and prints one outcome per gait as JSON:
whether it fell, when, the forward travel of the torso at the end, and the episode's
summary (what cpggym's fitness functions read). Robot-robot
contacts are off, as in our engines, unless the gait's config collides the robot's links
(`sim.self_collision`, rapier's). MuJoCo's contact options are
compare_engines.MUJOCO_SETTINGS (the elliptic cone at frictional impedance ratio 100), the ones the
closed-form fidelity suite chose; the rest of its contact model is its default.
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

from compare_engines import MUJOCO_DT, gait_setup

# MuJoCo's own step (compare_engines.MUJOCO_DT: the servo is stiff against the armature,
# so finer than ours), the step the fidelity suite judges it at.
DT = MUJOCO_DT


def torso_state(data, torso):
    """Torso height, tilt (deg) and forward position."""
    r = data.xmat[torso].reshape(3, 3)
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, r[2, 2]))))
    return float(data.xpos[torso][2]), tilt, float(data.xpos[torso][0])


def foot_contacts(model, data, floor, feet):
    """Whether each foot body (right, left) touches the floor geom."""
    n = data.ncon
    g1, g2 = data.contact.geom1[:n], data.contact.geom2[:n]
    b1, b2 = model.geom_bodyid[g1], model.geom_bodyid[g2]
    return [bool(np.any(((g1 == floor) & (b2 == f)) | ((g2 == floor) & (b1 == f)))) for f in feet]


def replay(urdf_text, g, step=DT):
    """One gait to its end or its fall: the outcome, with the episode's summary as
    cpggym's environment accumulates it (env-server/src/env/mod.rs: once per gait step,
    the energy on every MuJoCo step), so that cpggym-ga can score MuJoCo's episode with
    its own fitness function."""
    sub = max(1, round(g["dt"] / step))
    model, data, table = gait_setup(urdf_text, step, g, sub)
    torso = int(model.jnt_bodyid[0])
    floor = model.geom("floor").id
    feet = [model.body("r_foot").id, model.body("l_foot").id]
    dof = model.jnt_dofadr[model.actuator_trnid[:, 0]]
    z0, _, x0 = torso_state(data, torso)
    y0 = float(data.xpos[torso][1])
    floor_z, max_tilt = g["fall_height_fraction"] * z0, g["fall_tilt_deg"]
    s = {"duration": 0.0, "max_forward": 0.0, "final_forward": 0.0, "final_lateral": 0.0, "min_height": z0,
         "start_height": z0, "tilt_integral": 0.0, "energy": 0.0, "contact_right": 0.0, "contact_left": 0.0,
         "fell": False}
    dt = g["dt"]
    for k in range(len(g["goals"])):
        for i in range(sub):
            data.ctrl[:] = table[k * sub + i]
            mujoco.mj_step(model, data)
            s["energy"] += float(np.abs(data.actuator_force * data.qvel[dof]).sum()) * step
        z, tilt, x = torso_state(data, torso)
        s["duration"] = (k + 1) * dt
        s["final_forward"] = x - x0
        s["final_lateral"] = float(data.xpos[torso][1]) - y0
        s["max_forward"] = max(s["max_forward"], x - x0)
        s["min_height"] = min(s["min_height"], z)
        s["tilt_integral"] += math.radians(tilt) * dt
        right, left = foot_contacts(model, data, floor, feet)
        s["contact_right"] += dt if right else 0.0
        s["contact_left"] += dt if left else 0.0
        if z < floor_z or tilt > max_tilt:
            s["fell"] = True
            return {"fell": True, "fell_at": (k + 1) * dt, "distance": x - x0, "summary": s}
    return {"fell": False, "fell_at": None, "distance": s["final_forward"], "summary": s}


def main():
    req = json.load(sys.stdin)
    text = open(req["urdf"]).read()
    # A finer step than the suite's (`mujoco_dt`) is how the corpus's noise floor asks
    # MuJoCo for the same physics computed another way.
    step = req.get("mujoco_dt")
    step = DT if step is None else step
    if not 0.0 < step <= DT:
        sys.exit(f"mujoco_dt must be in (0, {DT}] s, got {step}")
    for g in req["gaits"]:
        # A step that does not divide the gait's would stretch its goals in time.
        if abs(g["dt"] / step - round(g["dt"] / step)) > 1e-6:
            sys.exit(f"mujoco_dt {step} s does not divide gait {g['name']}'s step of {g['dt']} s")
    json.dump({"version": mujoco.__version__, "step": step, "outcomes": [replay(text, g, step) for g in req["gaits"]]},
              sys.stdout)


if __name__ == "__main__":
    main()
