"""python -m cpggym.compare: bad input, the server's budget, a tiny end-to-end comparison
of every contender, and resuming after a kill."""
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, RunningServer, connect

pytest.importorskip("sb3_contrib")
pytest.importorskip("rliable")
pytest.importorskip("cma")

PY_PATH = str(ROOT / "python-client")
EPISODE = 2.0  # seconds: tiny episodes keep the end-to-end run to seconds
BUDGET = 90.0  # simulated seconds: one GA generation of 30 such episodes fits
TINY = ["--seeds", "1", "--budget-sim-seconds", str(BUDGET), "--jobs", "2"]  # every contender


def compare(out, *extra, check=True, env_extra=None, background=False):
    cmd = [sys.executable, "-m", "cpggym.compare", "--task", "bioloid8-arm", "--engine", "tree", "--bootstrap-reps", "100",
           "--episode-seconds", str(EPISODE), "--eval-episodes", "1", "--no-progress", "--out", str(out), *extra]
    env = dict(os.environ, PYTHONPATH=PY_PATH + os.pathsep + os.environ.get("PYTHONPATH", ""), **(env_extra or {}))
    if background:
        # Its own process group, so that a kill takes the pool and the servers with it.
        return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    if check:
        assert p.returncode == 0, p.stdout + p.stderr
    return p


def without_cost(summary):
    """The summary less what no two runs share: wall-clock and CPU seconds."""
    s = json.loads(json.dumps(summary))
    for a in s["algorithms"].values():
        a.pop("cost", None)
    return s


@pytest.mark.parametrize("args,expect", [
    (["--algorithms", "ga,sgd", "--budget-sim-seconds", "10"], "unknown algorithm(s) sgd: choose from ga, ga-report, cmaes, ppo, ars, random"),
    (["--task", "bioloid3-moon", "--budget-sim-seconds", "10"], "unknown task 'bioloid3-moon': choose one of bioloid8-arm, bioloid18-rods4, bioloid18-free"),
    (["--budget-sim-seconds", "0"], "--budget-sim-seconds must be positive"),
    (["--budget-sim-seconds", "-5"], "--budget-sim-seconds must be positive"),
    (["--tree-friction", "corners", "--budget-sim-seconds", "10"], "unknown tree friction 'corners': choose one of patch, points"),
])
def test_bad_input_gets_the_valid_choices(tmp_path, args, expect):
    p = compare(tmp_path / "c", *args, check=False)
    assert p.returncode == 2 and expect in p.stderr, p.stderr
    assert not (tmp_path / "c").exists(), "nothing is run or written on bad input"


def test_the_server_holds_the_budget_to_one_step_past_it():
    budget = 3.0
    s = RunningServer("--workers", "1", "--budget-sim-seconds", str(budget))
    try:
        from cpggym.client import f32_bin
        from cpggym.errors import ServerError
        c = connect(s.endpoint)
        # cpg mode: steps of one control period (0.05 s) until the server says no.
        spec = c.request({"cmd": "make", "env_id": "cpggym/BioloidCPG-v0",
                          "kwargs": {"preset": "bioloid8-arm", "sim.engine": "tree", "episode_seconds": 100.0}})
        h, n_act, dt = spec["env"], spec["action_space"]["shape"][0], spec["dt"]
        c.request({"cmd": "reset", "env": h, "seed": 0})
        steps = 0
        with pytest.raises(ServerError) as e:
            for _ in range(10_000):
                c.request({"cmd": "step", "env": h, "action": f32_bin(np.zeros(n_act)), "dtype": "float32"})
                steps += 1
        assert e.value.code == "budget_exhausted"
        st = c.request({"cmd": "stats"})
        assert st["budget_sim_seconds"] == budget
        assert budget <= st["sim_seconds"] < budget + dt + 1e-9, st
        assert st["session"]["sim_seconds"] == st["sim_seconds"] and st["session"]["steps"] == steps == st["steps"]
        # A second session sees the whole count, and its own (nothing).
        other = connect(s.endpoint)
        mine = other.request({"cmd": "stats"})
        assert mine["sim_seconds"] == st["sim_seconds"] and mine["session"]["steps"] == 0
        other.close()
        c.close()
    finally:
        s.stop()


def test_a_step_many_of_episodes_stops_one_episode_past_the_budget(monkeypatch):
    # Four 2-s gait episodes against a 3-s budget, run one after another (one thread
    # for step_many): two start with budget left, the other two are refused.
    monkeypatch.setenv("RAYON_NUM_THREADS", "1")
    s = RunningServer("--workers", "1", "--budget-sim-seconds", "3")
    try:
        from cpggym.client import f32_bin
        c = connect(s.endpoint)
        kw = {"preset": "bioloid18-rods4", "sim.engine": "tree", "episode_seconds": EPISODE}
        specs = [c.request({"cmd": "make", "env_id": "cpggym/BioloidGait-v0", "kwargs": kw}) for _ in range(4)]
        hs = [sp["env"] for sp in specs]
        for h in hs:
            c.request({"cmd": "reset", "env": h, "seed": 0})
        n = specs[0]["action_space"]["shape"][0]
        r = c.request({"cmd": "step_many", "envs": hs, "actions": [f32_bin(np.zeros(n))] * 4, "dtype": "float32"})
        codes = ["ok" if x.get("ok", True) else x["error"]["code"] for x in r["results"]]
        st = c.request({"cmd": "stats"})
        served = sum(x["info"]["time"] for x in r["results"] if x.get("ok", True))
        assert codes == ["ok", "ok", "budget_exhausted", "budget_exhausted"], codes
        assert st["sim_seconds"] == pytest.approx(served)
        assert 3.0 <= st["sim_seconds"] <= 3.0 + EPISODE, st
        c.close()
    finally:
        s.stop()


def test_a_runs_server_has_its_workers_and_budget_and_the_caller_keeps_its_environment():
    from cpggym.compare.budget import BudgetedServer
    before = os.environ.get("RAYON_NUM_THREADS")
    with BudgetedServer(5.0, 1) as b:
        env = Path(f"/proc/{b.server.proc.pid}/environ").read_bytes().split(b"\0")
        assert b"RAYON_NUM_THREADS=1" in env
        st = b.stats()
        assert st["budget_sim_seconds"] == 5.0 and st["sim_seconds"] == 0.0
        info = b._meter.request({"cmd": "info"})
        assert info["workers"] == 1
    assert os.environ.get("RAYON_NUM_THREADS") == before


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Every contender, one seed, a tiny budget: the whole command end to end."""
    out = tmp_path_factory.mktemp("compare") / "c"
    t0 = time.monotonic()
    compare(out, *TINY)
    return out, time.monotonic() - t0


def test_every_contender_runs_within_the_budget_the_server_counted(tiny):
    out, _ = tiny
    s = json.loads((out / "summary.json").read_text())
    assert sorted(s["algorithms"]) == sorted(["ga", "ga-report", "cmaes", "ppo", "ars", "random"])
    for name, a in s["algorithms"].items():
        for key in ("iqm", "ci", "mean", "seeds", "budget_sim_seconds", "sim_seconds_used"):
            assert key in a, (name, key)
        assert a["failed"] == [] and a["seeds"] == [0], (name, a["failed"])
        assert a["budget_sim_seconds"] == BUDGET
        (used,) = a["sim_seconds_used"]
        # Spent, and past it by at most one episode: the server's own count.
        assert BUDGET <= used <= BUDGET + EPISODE, (name, used)
        r = json.loads((out / name / "seed-0" / "result.json").read_text())
        assert r["sim_seconds_used"] == used and r["env_steps"] > 0
        assert np.isfinite(a["iqm"]) and a["ci"]["iqm"][0] <= a["iqm"] <= a["ci"]["iqm"][1]
        assert r["curve"], name
        assert max(p["sim_seconds"] for p in r["curve"]) <= used + 1e-9
    for name in ("ppo", "ars"):
        e = s["algorithms"][name]
        assert e["envs_per_step_many"] == 4 and 0 < e["cost"]["env_fraction_median"] <= 1
    assert "ga > random" in s["probability_of_improvement"]
    for f in ("summary.md", "curves.png", "profiles.png"):
        assert (out / f).stat().st_size > 0


def test_a_crashing_contender_is_recorded_and_the_others_go_on(tmp_path):
    out = tmp_path / "c"
    p = compare(out, "--algorithms", "ga,random", "--seeds", "1", "--budget-sim-seconds", str(BUDGET), check=False,
                env_extra={"CPGGYM_GA": "/bin/false"})
    assert p.returncode == 1, p.stderr
    s = json.loads((out / "summary.json").read_text())
    (f,) = s["algorithms"]["ga"]["failed"]
    assert "cpggym-ga exited with 1" in f["error"]
    assert s["algorithms"]["ga"]["iqm"] is None
    assert s["algorithms"]["random"]["failed"] == [] and s["algorithms"]["random"]["seeds"] == [0]
    assert "Failed runs" in (out / "summary.md").read_text()
    # A rerun keeps the failure (the run is finished) unless asked to retry it; the
    # good run is not repeated either way.
    kept = (out / "random" / "seed-0" / "result.json").stat().st_mtime_ns
    args = ["--algorithms", "ga,random", "--seeds", "1", "--budget-sim-seconds", str(BUDGET)]
    assert compare(out, *args, check=False, env_extra={"CPGGYM_GA": "/bin/false"}).returncode == 1
    compare(out, *args, "--retry-failed")
    s = json.loads((out / "summary.json").read_text())
    assert s["algorithms"]["ga"]["failed"] == [] and s["algorithms"]["ga"]["seeds"] == [0]
    assert (out / "random" / "seed-0" / "result.json").stat().st_mtime_ns == kept


def test_resuming_after_a_kill_gives_the_uninterrupted_summary(tiny, tmp_path):
    whole, _ = tiny
    cut = tmp_path / "cut"
    # The same command as the uninterrupted one, killed once its first run is done.
    p = compare(cut, *TINY, background=True)
    deadline = time.monotonic() + 300
    while not list(cut.glob("*/seed-*/result.json")):
        assert p.poll() is None, p.stderr.read().decode()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    finished = {r: r.stat().st_mtime_ns for r in cut.glob("*/seed-*/result.json")}
    assert not (cut / "summary.json").exists() and len(finished) < 6
    compare(cut, *TINY)
    for r, mtime in finished.items():
        assert r.stat().st_mtime_ns == mtime, f"{r} was run again"
    a = json.loads((whole / "summary.json").read_text())
    b = json.loads((cut / "summary.json").read_text())
    assert without_cost(a) == without_cost(b)


def test_other_settings_in_the_same_folder_are_refused(tiny):
    out, _ = tiny
    p = compare(out, "--seeds", "1", "--budget-sim-seconds", str(BUDGET * 2), check=False)
    assert p.returncode == 2 and "holds a comparison with other settings" in p.stderr, p.stderr


def test_the_tree_friction_reaches_the_env_and_an_older_folder_ran_on_the_corners(tmp_path):
    sys.path.insert(0, PY_PATH)
    from cpggym.compare.__main__ import SETTINGS, check_settings
    from cpggym.compare.tasks import make_task
    assert make_task("bioloid8-arm").kwargs("gait")["sim.contact.tree.friction"] == "patch"
    assert make_task("bioloid8-arm", tree_friction="points").kwargs("cpg")["sim.contact.tree.friction"] == "points"
    assert "sim.contact.tree.friction" not in make_task("bioloid8-arm", engine="rapier").kwargs("gait")
    # A comparison.json written before the setting: its task has no tree_friction.
    task = dataclasses.asdict(make_task("bioloid8-arm", tree_friction="points"))
    settings = {"task": task, "budget_sim_seconds": 10.0, "workers_per_run": 1, "eval_episodes": 1}
    old = json.loads(json.dumps(settings))
    del old["task"]["tree_friction"]
    (tmp_path / SETTINGS).write_text(json.dumps(old))
    assert check_settings(tmp_path, settings) is None
    patch = dict(settings, task=dict(task, tree_friction="patch"))
    why = check_settings(tmp_path, patch)
    assert why and "points" in why and "patch" in why, why
