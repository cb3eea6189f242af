"""MuJoCo as one of the GA's robust-scoring engines (`[ga.robust] engines = [..., "mujoco"]`):
bench/corpus_mujoco.py sums MuJoCo's episode as cpggym's environment sums its own, and
cpggym-ga scores that summary with the run's fitness function, in the run's worlds."""
import json
import os
import subprocess
import sys

import pytest

from conftest import ROOT, server_binary

mujoco = pytest.importorskip("mujoco")
sys.path.insert(0, str(ROOT / "bench"))
import compare_engines as ce  # noqa: E402
import corpus_mujoco  # noqa: E402

URDF = ROOT / "models" / "bioloid_typea.urdf"


def ga_binary():
    return str(os.path.join(os.path.dirname(server_binary()), "cpggym-ga"))


def stand_gait(steps, **fields):
    """A corpus request's gait that holds every joint at its stand angle for `steps` steps
    of 5 ms, unsupported, with `fields` added or replaced; and the stand angles."""
    model, _ = ce.mujoco_model(URDF.read_text(), 0.001)
    names = [model.joint(model.actuator_trnid[i][0]).name for i in range(model.nu)]
    stand = [ce.stand_angle(n) for n in names]
    gait = {"name": "stand", "support": "none", "joints": [[n, a] for n, a in zip(names, stand)], "driven": len(names),
            "friction": 1.0, "goals": [stand] * steps, "dt": 0.005, **fields}
    return gait, stand


def test_a_held_stand_pose_is_summed_as_the_env_sums_it():
    gait, stand = stand_gait(200, fall_height_fraction=0.6, fall_tilt_deg=50.0)
    out = corpus_mujoco.replay(URDF.read_text(), gait)
    s = out["summary"]
    assert not out["fell"] and not s["fell"]
    assert s["duration"] == pytest.approx(1.0)
    # Both soles carry the robot the whole second.
    assert s["contact_right"] == pytest.approx(1.0) and s["contact_left"] == pytest.approx(1.0)
    assert abs(s["max_forward"]) < 0.01 and abs(s["final_forward"]) < 0.01 and abs(s["final_lateral"]) < 0.01
    assert s["start_height"] - 0.01 < s["min_height"] <= s["start_height"]
    assert s["tilt_integral"] < 0.05
    # Holding a pose against gravity is work the servos' |tau * qdot| barely sees.
    assert 0.0 < s["energy"] < 0.5
    # A robot with its feet in the air touches nothing.
    gait["friction"], gait["goals"] = 1.0, [stand] * 2
    model2, data2, _ = ce.gait_setup(URDF.read_text(), corpus_mujoco.DT, gait, 5)
    data2.qpos[2] += 0.1
    mujoco.mj_forward(model2, data2)
    feet = [model2.body("r_foot").id, model2.body("l_foot").id]
    assert corpus_mujoco.foot_contacts(model2, data2, model2.geom("floor").id, feet) == [False, False]


def evolve(tmp_path, name, *extra, python=sys.executable):
    env = {**os.environ, "CPGGYM_PYTHON": python}
    out = tmp_path / name
    cmd = [ga_binary(), "evolve", "--preset", "bioloid18-free", "--population", "4", "--generations", "1", "--seed", "1",
           "--robust-engines", "tree,mujoco", "--robust-worlds", "2", "--set", "episode_seconds=2",
           "--set", 'fitness="forward_distance"', "--set", "randomise.friction=[0.7,1.3]", "--out", str(out), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600), out


def test_the_ga_scores_genomes_in_mujoco_in_the_runs_worlds(tmp_path):
    r, out = evolve(tmp_path, "a")
    assert r.returncode == 0, r.stderr
    best = json.loads((out / "best.json").read_text())
    worlds = best["worlds"]
    assert [w["engine"] for w in worlds] == ["tree", "tree", "mujoco", "mujoco"]
    assert best["fitness"] == min(w["fitness"] for w in worlds)
    # MuJoCo runs each world's ground friction, the one the tree ran.
    assert [w["world"]["friction"] for w in worlds[:2]] == [w["world"]["friction"] for w in worlds[2:]]
    assert worlds[2]["world"]["friction"] != worlds[3]["world"]["friction"]
    # The GA's MuJoCo episode of seed 0 is the corpus replay's of the same best.json.
    (tmp_path / "corpus.toml").write_text(f'bests = ["{out / "best.json"}"]\n')
    rep = subprocess.run([server_binary(), "fidelity", "--corpus", str(tmp_path / "corpus.toml"), "--corpus-only",
                          "--engines", "tree,mujoco", "--python", sys.executable, "--json"],
                         capture_output=True, text=True, check=True, timeout=600)
    outcomes = dict((e, o) for e, o in json.loads(rep.stdout)["corpus"]["gaits"][0]["outcomes"])
    assert outcomes["mujoco"]["distance"] == worlds[2]["fitness"]
    assert outcomes["tree"]["distance"] == worlds[0]["fitness"]
    # Same seed, same config: the same run, bit for bit.
    r2, out2 = evolve(tmp_path, "b")
    assert r2.returncode == 0, r2.stderr
    assert json.loads((out2 / "best.json").read_text()) == best
    assert (out2 / "history.csv").read_text().split("\n")[1].split(",")[:5] == \
        (out / "history.csv").read_text().split("\n")[1].split(",")[:5]


def test_mujoco_missing_is_a_clear_error(tmp_path):
    r, out = evolve(tmp_path, "c", python=str(tmp_path / "no-python"))
    assert r.returncode != 0
    assert "mujoco" in r.stderr.lower() and "CPGGYM_PYTHON" in r.stderr, r.stderr
    r, _ = evolve(tmp_path, "d", "--set", "randomise.mass_scale=[0.9,1.1]")
    assert r.returncode != 0
    assert "ga.robust.engines" in r.stderr and "randomise.mass_scale" in r.stderr, r.stderr


@pytest.mark.parametrize("friction", [0.4, 1.0, 1.3])
def test_the_floor_contacts_get_the_worlds_friction(friction):
    # MuJoCo takes the larger friction of a pair: a world below the robot's own default
    # of 1 must reach the contacts too, not only the floor geom.
    gait, _ = stand_gait(4, friction=friction)
    model2, data2, table = ce.gait_setup(URDF.read_text(), corpus_mujoco.DT, gait, 5)
    for row in table:
        data2.ctrl[:] = row
        mujoco.mj_step(model2, data2)
    assert data2.ncon > 0
    assert [float(f) for f in data2.contact.friction[: data2.ncon, 0]] == pytest.approx([friction] * data2.ncon)


@pytest.mark.parametrize("self_collision", [False, True])
def test_the_corpus_keeps_the_robots_own_contacts_only_for_a_self_colliding_gait(self_collision):
    # cpggym's engines let the links pass through each other unless `sim.self_collision`;
    # MuJoCo replays a gait the same way.
    gait, _ = stand_gait(2, self_collision=self_collision)
    model2, _, _ = ce.gait_setup(URDF.read_text(), corpus_mujoco.DT, gait, 5)
    floor = model2.geom("floor").id
    robot = [g for g in range(model2.ngeom) if g != floor]
    # A pair of robot geoms can touch if one's contype meets the other's conaffinity.
    meets = any(model2.geom_contype[a] & model2.geom_conaffinity[b] for a in robot for b in robot if a != b)
    assert meets == self_collision


def test_the_corpus_script_replays_at_the_step_it_is_asked_for():
    # `fidelity --corpus-self` asks for half the suite's step: the same stand, computed
    # twice as finely, and the script says which step it ran.
    gait, _ = stand_gait(40, fall_height_fraction=0.6, fall_tilt_deg=50.0)
    request = {"urdf": str(URDF), "gaits": [gait]}
    script = str(ROOT / "bench" / "corpus_mujoco.py")

    def ask(**extra):
        done = subprocess.run([sys.executable, script], input=json.dumps({**request, **extra}), capture_output=True,
                              text=True, timeout=120)
        return done

    coarse, fine = ask(), ask(mujoco_dt=corpus_mujoco.DT / 2)
    assert coarse.returncode == 0 and fine.returncode == 0, coarse.stderr + fine.stderr
    a, b = json.loads(coarse.stdout), json.loads(fine.stdout)
    assert (a["step"], b["step"]) == (corpus_mujoco.DT, corpus_mujoco.DT / 2)
    assert not a["outcomes"][0]["fell"] and not b["outcomes"][0]["fell"]
    # The same physics, another step: the held stand's energy is summed per MuJoCo step.
    assert a["outcomes"][0]["summary"]["energy"] != b["outcomes"][0]["summary"]["energy"]
    # A coarser step than the suite's is refused, by name.
    for step in (0.01, 0.0, 0.0003):  # coarser than the suite's, none, not dividing 5 ms
        bad = ask(mujoco_dt=step)
        assert bad.returncode != 0 and "mujoco_dt" in bad.stderr, (step, bad.stderr)


def test_several_starts_reach_mujoco_gait_by_gait(tmp_path):
    # `fidelity --corpus-worlds 3`: three starts of each gait go to MuJoCo in one request,
    # and their answers come back to the right gait. The uncoupled network tips over within
    # a second from any start; the arm holds its gait up.
    def short(src, name, seconds):
        best = json.loads((ROOT / src).read_text())
        cfg = best["env_config"]
        cfg = cfg.replace("episode_seconds = 20.0", f"episode_seconds = {seconds}") if "episode_seconds" in cfg \
            else cfg + f"\nepisode_seconds = {seconds}\n"
        best["env_config"] = cfg
        (tmp_path / name).write_text(json.dumps(best))

    short("docs/runs/zero-weights-18dof.json", "free.json", 2.0)
    short("data/corpus/evolved/arm8-tree-g0.15-s1.json", "arm.json", 1.0)
    (tmp_path / "corpus.toml").write_text('bests = ["free.json", "arm.json"]\n')
    rep = subprocess.run([server_binary(), "fidelity", "--corpus", str(tmp_path / "corpus.toml"), "--corpus-only",
                          "--engines", "tree,mujoco", "--python", sys.executable, "--json", "--corpus-worlds", "3",
                          "--corpus-self"], capture_output=True, text=True, timeout=600)
    assert rep.returncode == 0, rep.stderr
    corpus = json.loads(rep.stdout)["corpus"]
    assert (corpus["worlds"], corpus["reset_noise"]) == (3, 0.002)
    free, arm = (dict((e, o) for e, o in g["outcomes"]) for g in corpus["gaits"])
    assert free["mujoco"]["fell"] and free["mujoco"]["fell_at"] < 1.5, free
    assert not arm["mujoco"]["fell"] and arm["mujoco"]["fell_at"] is None, arm
    assert [(p["engine"], p["n"]) for p in corpus["self_pairs"]] == [("tree", 2), ("mujoco", 2)]
    assert corpus["self_pairs"][1]["change"] == "mujoco step 0.001 -> 0.0005 s"
