"""bench/'s MuJoCo scripts: every model they step gets compare_engines.MUJOCO_SETTINGS,
the contact options the fidelity suite chose (docs/benchmarks.md, "MuJoCo's settings"),
so the suite judges the same MuJoCo the corpus replay and the arbiter run. A new path
that compiles a model without apply_settings fails here."""
import json
import math
import re
import subprocess
import sys

import pytest

from conftest import ROOT

mujoco = pytest.importorskip("mujoco")
BENCH = ROOT / "bench"
sys.path.insert(0, str(BENCH))
import compare_engines as ce  # noqa: E402
import corpus_mujoco  # noqa: E402
import fidelity_mujoco  # noqa: E402

URDF = ROOT / "models" / "bioloid_typea.urdf"


def assert_settings(model, settings):
    assert mujoco.mjtCone(model.opt.cone).name == "mjCONE_" + settings["cone"].upper()
    assert model.opt.impratio == settings["impratio"]
    assert model.opt.noslip_iterations == settings["noslip_iterations"]
    assert mujoco.mjtIntegrator(model.opt.integrator).name == "mjINT_" + settings["integrator"].upper()
    assert (model.geom_condim == settings["condim"]).all()
    assert (model.geom_solref == settings["solref"]).all()
    assert (model.geom_solimp == settings["solimp"]).all()


def test_the_calibrated_settings_are_not_mujocos_defaults():
    # What the suite chose at MuJoCo's 1 ms step: the elliptic cone at impratio 100 (the
    # diagonal incline rules out the pyramid); the test below would pass vacuously if the
    # shared settings were MuJoCo's own.
    assert ce.MUJOCO_SETTINGS == {**ce.MUJOCO_DEFAULTS, "cone": "elliptic", "impratio": 100.0}
    default = mujoco.MjModel.from_xml_string("<mujoco/>")
    assert default.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and default.opt.impratio == 1.0


@pytest.mark.parametrize("welded", [False, True])
def test_the_suites_boxes_get_the_settings(welded):
    box = {"friction": 1.0, "half": [0.03, 0.05, 0.01], "pos": [0, 0, 0.01], "quat": [0, 0, 0, 1],
           "gravity": [0, 0, -9.81], "mass": 0.1, "dt": 0.005, "seconds": 0.01, "welded": welded}
    assert_settings(fidelity_mujoco.box_model(box), ce.MUJOCO_SETTINGS)


@pytest.mark.parametrize("locked", [False, True])
def test_the_suites_robot_gets_the_settings(locked):
    model, _ = ce.mujoco_model(URDF.read_text(), 0.005)
    names = [model.joint(model.actuator_trnid[i][0]).name for i in range(model.nu)]
    req = {"joints": [[n, ce.stand_angle(n)] for n in names], "urdf": str(URDF), "dt": 0.005}
    robot = fidelity_mujoco.Robot(req, 0.3, [0, 0, 0, 1], locked)
    assert_settings(robot.model, ce.MUJOCO_SETTINGS)


def test_the_suite_steps_mujoco_at_the_corpus_step_and_samples_at_its_own():
    # The arbiter is judged at the step it replays the corpus at (1 ms), while the
    # samples stay one per suite step (5 ms), which is what cpggym-server's judge reads.
    assert corpus_mujoco.DT == ce.MUJOCO_DT == 0.001
    box = {"friction": 1.0, "half": [0.03, 0.05, 0.01], "pos": [0, 0, 0.01], "quat": [0, 0, 0, 1],
           "gravity": [0, 0, -9.81], "mass": 0.1, "dt": 0.005, "seconds": 0.02, "welded": False}
    assert fidelity_mujoco.box_model(box).opt.timestep == ce.MUJOCO_DT
    traj = fidelity_mujoco.run_box(box)
    assert [round(x["t"], 9) for x in traj] == [0.0, 0.005, 0.01, 0.015, 0.02]
    model, _ = ce.mujoco_model(URDF.read_text(), 0.005)
    names = [model.joint(model.actuator_trnid[i][0]).name for i in range(model.nu)]
    req = {"joints": [[n, ce.stand_angle(n)] for n in names], "urdf": str(URDF), "dt": 0.005}
    robot = fidelity_mujoco.Robot(req, 0.3, [0, 0, 0, 1], False)
    assert robot.model.opt.timestep == ce.MUJOCO_DT
    assert [round(x["t"], 9) for x in robot.record(0.01, [])] == [0.0, 0.005, 0.01]


@pytest.mark.parametrize("support", ["none", "arm"])
def test_the_corpus_replay_gets_the_settings(support):
    model, _ = ce.mujoco_model(URDF.read_text(), 0.001)
    names = [model.joint(model.actuator_trnid[i][0]).name for i in range(model.nu)]
    gait = {"name": "t", "support": support, "joints": [[n, ce.stand_angle(n)] for n in names], "driven": len(names),
            "friction": 1.0, "goals": [[ce.stand_angle(n) for n in names]], "dt": 0.005}
    model, _, _ = ce.gait_setup(URDF.read_text(), corpus_mujoco.DT, gait, 5)
    assert_settings(model, ce.MUJOCO_SETTINGS)
    # The arbiter builds its model with mujoco_model's default, as the suite's robot.
    assert_settings(ce.mujoco_model(URDF.read_text(), 0.001)[0], ce.MUJOCO_SETTINGS)


@pytest.mark.parametrize("contact", ["default", "calibrated"])
def test_the_speed_anchors_name_the_options_they_were_timed_with(contact):
    out = subprocess.run([sys.executable, str(BENCH / "compare_engines.py"), "--urdf", str(URDF), "--seconds", "0.02",
                          "--anchors", "mujoco_vector,mujoco_rollout", "--mujoco-contact", contact],
                         capture_output=True, text=True, check=True)
    settings = ce.MUJOCO_CONTACTS[contact]
    for figure in json.loads(out.stdout)["engines"].values():
        assert figure["contact"] == {"cone": settings["cone"], "impratio": settings["impratio"],
                                     "noslip_iterations": settings["noslip_iterations"]}


def test_every_stepped_model_in_bench_goes_through_apply_settings():
    # Source-level guard for a path the tests above do not build: a model compiled from
    # XML is stepped unless the line says it never is.
    for script in sorted(BENCH.glob("*.py")):
        for n, line in enumerate(script.read_text().splitlines(), 1):
            if re.search(r"MjModel\.from_(xml_string|xml_path|binary_path)\(", line):
                assert "apply_settings(" in line or "never stepped" in line, f"{script.name}:{n}: {line.strip()}"


def test_unknown_settings_are_refused():
    model = mujoco.MjModel.from_xml_string("<mujoco/>")
    with pytest.raises(ValueError, match="unknown MuJoCo settings"):
        ce.apply_settings(model, {"cone": "elliptic", "impratoi": 100})


@pytest.mark.parametrize("quat", [[0, 0, 0, 1], [0, 0, 0.38268343, 0.92387953]])
def test_the_twist_boxs_spin_reaches_mujoco_about_the_worlds_vertical(quat):
    # The suite's twist case starts the sole spinning at 40 rad/s about the world's z;
    # MuJoCo's free joint takes its angular velocity in the body's frame. Its corners then
    # stop it after about 0.535 of the uniform face's 169.8 degrees, whatever its start yaw.
    box = {"friction": 1.0, "half": [0.03, 0.05, 0.01], "pos": [0, 0, 0.01], "quat": quat, "spin": 40.0,
           "gravity": [0, 0, -9.81], "mass": 0.1, "dt": 0.005, "seconds": 0.5, "welded": False}
    traj = fidelity_mujoco.run_box(box)

    def yaw(s):
        x, y, z, w = s["quat"]
        return 2.0 * math.atan2(z, w)

    turned = sum((yaw(b) - yaw(a) + math.pi) % math.tau - math.pi for a, b in zip(traj, traj[1:]))
    assert 80.0 < math.degrees(turned) < 100.0
    # Flat all the while: the spin is about the vertical, not a tumble.
    assert all(abs(s["quat"][0]) < 0.01 and abs(s["quat"][1]) < 0.01 for s in traj)
