"""cpggym on a Ray cluster: a local two-node cluster (ray.cluster_utils.Cluster) serving
two cpggym-servers as actors; a GA run over both that loses one mid-generation and still
ends bit for bit as the run in-process; PPO through the cluster's servers; and a clear
error for an address where no cluster is; and the same cluster serving over CURVE
(``serve --curve``), each server with its own key, to a GA run and to PPO."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT

ray = pytest.importorskip("ray", reason="Ray is the optional [ray] extra (pip install 'cpggym[ray]'); "
                                        "scripts/test.sh installs it")

PY = sys.executable
SLOW = ["--preset", "bioloid8-arm", "--population", "8", "--engine", "rapier", "--set", "episode_seconds=12",
        "--set", "stop_on_fall=false", "--generations", "3"]


def ga_binary() -> str:
    from cpggym.server import find_server
    return str(find_server().parent / "cpggym-ga")


def env() -> dict:
    # The GA runs `python -m cpggym.ray` with this interpreter, which has cpggym and Ray.
    return {**os.environ, "CPGGYM_PYTHON": PY, "PYTHONPATH": str(ROOT / "python-client")}


def deterministic_part(run: Path) -> dict:
    """checkpoint.json without wall-clock fields and the config (which names the servers)."""
    v = json.loads((run / "checkpoint.json").read_text())
    v.pop("wall_seconds", None)
    v.pop("config", None)
    for row in v["history"]:
        row.pop("wall_seconds", None)
    return v


def wait_for(what, cond, timeout=120.0):
    t0 = time.monotonic()
    while True:
        got = cond()
        if got:
            return got
        assert time.monotonic() - t0 < timeout, f"{what}: not within {timeout:g} s"
        time.sleep(0.1)


@pytest.fixture(scope="module")
def cluster():
    from ray.cluster_utils import Cluster
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    c.add_node(num_cpus=1)
    c.wait_for_nodes()
    yield c
    ray.shutdown()
    c.shutdown()


def start_serve(cluster, d: Path, *extra: str):
    """`python -m cpggym.ray serve --servers 2` on the cluster, once both servers are listed."""
    eps = d / "endpoints.txt"
    log = open(d / "serve.log", "w+")
    proc = subprocess.Popen([PY, "-m", "cpggym.ray", "serve", "--address", cluster.address, "--servers", "2",
                             "--endpoints-file", str(eps), "--interval", "0.5", "--health-interval", "1",
                             "--health-timeout", "2", "--health-failures", "2", *extra], stdout=log,
                            stderr=subprocess.STDOUT, env=env())

    def listed():
        assert proc.poll() is None, f"serve exited: {Path(log.name).read_text()}"
        return eps.exists() and len(read_endpoints(eps)) == 2
    wait_for("two endpoints", listed, 180)
    from cpggym import ray as cr
    cr.connect(cluster.address)
    return proc, eps, Path(log.name)


def stop_serve(proc) -> None:
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@pytest.fixture(scope="module")
def serving(cluster, tmp_path_factory):
    """`python -m cpggym.ray serve --servers 2` on the cluster, its endpoints file kept."""
    served = start_serve(cluster, tmp_path_factory.mktemp("serve"))
    yield served
    stop_serve(served[0])


def read_endpoints(path: Path):
    from cpggym import ray as cr
    return [ep for ep, _ in cr.read_endpoints(path)]


def test_serve_spreads_two_healthy_servers_over_the_two_nodes(cluster, serving):
    from cpggym import ray as cr
    proc, eps, log = serving
    actors, found = cr.find_servers()
    assert sorted(found.endpoints) == sorted(read_endpoints(eps))
    assert len({i["node_id"] for i in found.infos}) == 2, f"SPREAD puts one server on each node: {found.infos}"
    assert "2 servers on 2 node(s)" in log.read_text()
    for ep in found.endpoints:
        assert ep.startswith("tcp://"), ep
        assert cr.check_health(ep, found.token, 10) is None
        # Off loopback the token is required: without it hello is refused.
        assert cr.check_health(ep, None, 10) is not None
    # Another driver finds them by name.
    o = subprocess.run([PY, "-m", "cpggym.ray", "endpoints", "--address", cluster.address], capture_output=True,
                       text=True, env=env(), timeout=120)
    assert o.returncode == 0, o.stderr
    assert sorted(o.stdout.split()) == sorted(found.endpoints)


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """The GA run in-process: what every run through the cluster must equal."""
    local = tmp_path_factory.mktemp("ga") / "local"
    o = subprocess.run([ga_binary(), "evolve", "--out", str(local), *SLOW], capture_output=True, text=True, timeout=600)
    assert o.returncode == 0, o.stderr
    return local


def test_ga_over_the_cluster_survives_a_killed_server_bit_identical(cluster, serving, local_run, tmp_path):
    from cpggym import ray as cr
    proc, eps, log = serving
    local, remote = local_run, tmp_path / "remote"
    actors, found = cr.find_servers()
    victim = found.infos[0]
    run = subprocess.Popen([ga_binary(), "evolve", "--ray", cluster.address, "--out", str(remote), *SLOW],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env())
    wait_for("the run's first generation", lambda: (remote / "checkpoint.json").exists() or run.poll() is not None, 300)
    os.kill(victim["pid"], signal.SIGKILL)  # the server process, not its actor: Ray restarts the actor
    out, err = run.communicate(timeout=600)
    assert run.returncode == 0, err
    assert f"lost {victim['endpoint']}" in err, err
    assert deterministic_part(local) == deterministic_part(remote), "the run with a lost server is the run in-process"
    # Ray restarted the actor, which started a new server; the endpoints file says so.
    def restarted():
        infos = cr.current(actors, 5)
        return len(infos) == 2 and any(i["restarted"] for i in infos) and infos

    infos = wait_for("the restarted server", restarted, 120)
    new = [i for i in infos if i["restarted"]][0]
    assert new["pid"] != victim["pid"]
    wait_for("the endpoints file to list the new server", lambda: new["endpoint"] in read_endpoints(eps), 30)
    assert cr.check_health(new["endpoint"], found.token, 10) is None


def test_a_ga_run_killed_resumes_through_the_cluster_to_the_same_end(cluster, serving, local_run, tmp_path):
    run_dir = tmp_path / "killed"
    run = subprocess.Popen([ga_binary(), "evolve", "--ray", cluster.address, "--out", str(run_dir), *SLOW],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env())
    wait_for("the run's first generation", lambda: (run_dir / "checkpoint.json").exists() or run.poll() is not None, 300)
    run.kill()
    run.wait()
    o = subprocess.run([ga_binary(), "resume", str(run_dir), "--ray", cluster.address], capture_output=True, text=True,
                       env=env(), timeout=600)
    assert o.returncode == 0, o.stderr
    assert deterministic_part(local_run) == deterministic_part(run_dir)


def test_without_ray_in_its_python_the_ga_says_what_to_install(tmp_path):
    # A Python without site-packages: no cpggym, no Ray.
    bare = tmp_path / "bare-python"
    bare.write_text(f"#!/bin/sh\nexec {sys.executable} -I -S \"$@\"\n")
    bare.chmod(0o755)
    o = subprocess.run([ga_binary(), "evolve", "--ray", "127.0.0.1:9", "--out", str(tmp_path / "run"), "--generations", "1"],
                       capture_output=True, text=True, env={**env(), "CPGGYM_PYTHON": str(bare)}, timeout=120)
    assert o.returncode != 0, o.stderr
    assert "cpggym[ray]" in o.stderr and "CPGGYM_PYTHON" in o.stderr, o.stderr


PPO_ARGS = ["ppo", "--kwargs", json.dumps({"dof": 8, "support": "arm", "episode_seconds": 1.0}), "--timesteps", "256",
            "--n-envs", "2", "--n-steps", "128", "--batch-size", "64", "--eval-episodes", "1", "--no-progress"]


def ppo(out: Path, *extra: str) -> dict:
    o = subprocess.run([PY, "-m", "cpggym.train", *PPO_ARGS, "--out", str(out), *extra], capture_output=True,
                       text=True, env=env(), timeout=600)
    assert o.returncode == 0, o.stderr
    return json.loads((out / "result.json").read_text())


@pytest.fixture(scope="module")
def local_ppo(tmp_path_factory):
    """The short PPO run on one machine: what every PPO run through the cluster must equal."""
    return ppo(tmp_path_factory.mktemp("ppo") / "local")


def test_ppo_trains_through_the_cluster_servers_with_the_single_machine_numbers(cluster, serving, local_ppo, tmp_path):
    result = ppo(tmp_path / "ray", "--ray", cluster.address)
    cfg = json.loads((tmp_path / "ray" / "config.json").read_text())
    assert len(cfg["ray_endpoints"]) == 2, "the envs were spread over both servers"
    assert cfg["ray_server_keys"] == [None, None], "a plain serve's servers are plain"
    assert result["timesteps"] == 256
    # The same PPO with the same seeds: the same numbers, wherever the physics ran.
    assert result["evaluation"] == local_ppo["evaluation"]


def test_a_server_that_stops_answering_is_restarted_by_the_health_checks(cluster, serving):
    from cpggym import ray as cr
    proc, eps, log = serving
    actors, found = cr.find_servers()
    hung = [i for i in found.infos if i["index"] == 1][0]
    os.kill(hung["pid"], signal.SIGSTOP)  # alive to Ray, silent to clients
    try:
        def replaced():
            infos = [i for i in cr.current(actors, 5) if i["index"] == 1]
            return infos and infos[0]["pid"] != hung["pid"] and infos[0]

        new = wait_for("the hung server's replacement", replaced, 120)
    finally:
        try:
            os.kill(hung["pid"], signal.SIGCONT)
        except ProcessLookupError:
            pass
    assert f"restarting {hung['endpoint']}" in log.read_text()
    assert cr.check_health(new["endpoint"], found.token, 10) is None
    wait_for("the endpoints file to list the replacement", lambda: new["endpoint"] in read_endpoints(eps), 30)


def test_an_unreachable_ray_address_is_a_clear_error_naming_it(tmp_path):
    addr = "127.0.0.1:9"  # discard: nothing listens
    t0 = time.monotonic()
    o = subprocess.run([PY, "-m", "cpggym.ray", "serve", "--address", addr, "--servers", "1"], capture_output=True,
                       text=True, env=env(), timeout=120)
    assert o.returncode == 2 and f"cannot reach the Ray cluster at {addr}" in o.stderr, o.stderr
    o = subprocess.run([ga_binary(), "evolve", "--ray", addr, "--out", str(tmp_path / "run"), "--generations", "1"],
                       capture_output=True, text=True, env=env(), timeout=120)
    assert o.returncode != 0 and addr in o.stderr, o.stderr
    o = subprocess.run([PY, "-m", "cpggym.train", "ppo", "--ray", addr, "--out", str(tmp_path / "ppo")],
                       capture_output=True, text=True, env=env(), timeout=120)
    assert o.returncode == 2 and addr in o.stderr, o.stderr
    assert time.monotonic() - t0 < 90, "each refusal comes within seconds"
    # Something listens there, but no Ray: ray.init would wait for long; the wait is bounded.
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        addr = f"127.0.0.1:{s.getsockname()[1]}"
        t0 = time.monotonic()
        o = subprocess.run([PY, "-m", "cpggym.ray", "endpoints", "--address", addr, "--connect-timeout", "5"],
                           capture_output=True, text=True, env=env(), timeout=120)
    assert o.returncode == 2 and f"the Ray cluster at {addr} did not accept" in o.stderr, o.stderr
    assert time.monotonic() - t0 < 60


def test_endpoint_lines_carry_curve_keys_and_a_bad_line_is_named(tmp_path):
    from cpggym import ray as cr
    from cpggym.errors import CpggymError
    zmq = pytest.importorskip("zmq")
    # A key with a # in it (a Z85 character): it must not start a comment.
    key = next(k for k in (zmq.curve_keypair()[0].decode() for _ in range(1000)) if "#" in k)
    f = tmp_path / "endpoints.txt"
    cr.write_endpoints(f, [cr.endpoint_line({"endpoint": "tcp://10.0.0.1:5000", "server_key": key}),
                           cr.endpoint_line({"endpoint": "tcp://10.0.0.2:5001", "server_key": None})])
    f.write_text(f.read_text() + "tcp://10.0.0.3:5002  # a comment\n")
    assert cr.read_endpoints(f) == [("tcp://10.0.0.1:5000", key), ("tcp://10.0.0.2:5001", None),
                                    ("tcp://10.0.0.3:5002", None)]
    for bad in (f"tcp://h:1 curve={key[:39]}", "tcp://h:1 key=x", f"curve={key}", f"tcp://h:1 curve={key} curve={key}"):
        f.write_text(f"tcp://h:0\n{bad}\n")
        with pytest.raises(CpggymError, match="line 2") as e:
            cr.read_endpoints(f)
        assert bad in str(e.value) and str(f) in str(e.value)


@pytest.fixture(scope="module")
def curve_serving(cluster, serving, tmp_path_factory):
    """`serve --curve --servers 2` on the cluster, in place of the plain serve, which is
    stopped first: one set of named servers a cluster, and its CPUs are all taken."""
    from cpggym import ray as cr
    stop_serve(serving[0])
    wait_for("the plain servers to be gone", lambda: not cr._named_actors(), 60)
    served = start_serve(cluster, tmp_path_factory.mktemp("curve-serve"), "--curve")
    yield served
    stop_serve(served[0])


def test_a_curve_serve_lists_each_servers_key_and_takes_no_plain_link(cluster, curve_serving):
    from cpggym import ray as cr
    proc, eps, log = curve_serving
    listed = dict(cr.read_endpoints(eps))
    actors, found = cr.find_servers()
    assert dict(zip(found.endpoints, found.server_keys)) == listed
    assert all(listed.values()) and len(set(listed.values())) == 2, f"a key pair of its own for each server: {listed}"
    assert "CURVE-encrypted" in log.read_text()
    for ep, key in listed.items():
        assert cr.check_health(ep, found.token, 10, key) is None
        # The token alone, in clear text, gets no answer: the server speaks CURVE only.
        assert cr.check_health(ep, found.token, 2) is not None
    o = subprocess.run([PY, "-m", "cpggym.ray", "endpoints", "--address", cluster.address], capture_output=True,
                       text=True, env=env(), timeout=120)
    assert o.returncode == 0, o.stderr
    assert sorted(o.stdout.splitlines()) == sorted(f"{ep} curve={k}" for ep, k in listed.items())
    # The health checks (every second here) greet each server with its key: none is
    # restarted for failing them.
    pids = sorted(i["pid"] for i in found.infos)
    time.sleep(4)
    assert "failed a health check" not in log.read_text(), log.read_text()
    assert sorted(i["pid"] for i in cr.current(actors, 5)) == pids


def test_ga_and_ppo_over_a_curve_cluster_are_the_runs_on_one_machine(cluster, curve_serving, local_run, local_ppo,
                                                                     tmp_path):
    remote = tmp_path / "ga"
    o = subprocess.run([ga_binary(), "evolve", "--ray", cluster.address, "--out", str(remote), *SLOW],
                       capture_output=True, text=True, env=env(), timeout=600)
    assert o.returncode == 0, o.stderr
    assert " curve=" in (remote / "ray-endpoints.txt").read_text(), "the GA read the servers' keys"
    assert deterministic_part(local_run) == deterministic_part(remote)
    result = ppo(tmp_path / "ppo", "--ray", cluster.address)
    cfg = json.loads((tmp_path / "ppo" / "config.json").read_text())
    assert len(cfg["ray_server_keys"]) == 2 and all(cfg["ray_server_keys"]), cfg
    assert result["evaluation"] == local_ppo["evaluation"]
