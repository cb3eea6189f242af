"""A VecEnv over several servers (what `train ppo --ray` and `--endpoint a,b` use) steps
them all at once and returns, bit for bit, what the same envs on one server return."""
import numpy as np
import pytest

from conftest import RunningServer

KW = {"dof": 8, "support": "arm", "episode_seconds": 0.3}


@pytest.fixture(scope="module")
def two_servers():
    a, b = RunningServer(), RunningServer()
    yield a, b
    a.stop()
    b.stop()


def rollout(endpoint, steps=60, n=3, server_key=None):
    from cpggym.vec import CpggymVecEnv
    venv = CpggymVecEnv("cpggym/BioloidCPG-v0", num_envs=n, endpoint=endpoint, server_key=server_key, **KW)
    try:
        venv.seed(7)
        rng = np.random.default_rng(0)
        out = [venv.reset()]
        dones = 0
        for _ in range(steps):
            obs, rew, done, infos = venv.step(rng.uniform(-1, 1, size=(n,) + venv.action_space.shape))
            dones += int(done.sum())
            out += [obs, rew, done.astype(np.float32)]
            out += [i["terminal_observation"] for i in infos if "terminal_observation" in i]
        assert dones > 0, "the rollout crosses episode ends (autoreset)"
        return out
    finally:
        venv.close()


def test_envs_over_two_servers_are_the_envs_on_one(two_servers):
    a, b = two_servers
    one = rollout(a.endpoint)
    both = rollout([a.endpoint, b.endpoint])
    assert len(one) == len(both)
    for x, y in zip(one, both):
        assert np.array_equal(x, y)


def test_more_servers_than_envs_is_refused(two_servers):
    from cpggym.vec import CpggymVecEnv
    a, b = two_servers
    with pytest.raises(ValueError, match="at least one env"):
        CpggymVecEnv("cpggym/BioloidCPG-v0", num_envs=1, endpoint=[a.endpoint, b.endpoint], **KW)



def test_a_fleet_of_curve_servers_takes_one_key_a_server(two_servers, tmp_path):
    """As the servers of a `cpggym.ray serve --curve` are reached: each with its own key,
    here beside a plain one (None); the numbers are still those of one server. (One key
    for all would fail: each CURVE server drops a handshake with another's key.)"""
    import subprocess

    from conftest import server_binary
    from cpggym.client import load_server_key
    from cpggym.vec import CpggymVecEnv
    dirs = [tmp_path / "a", tmp_path / "b"]
    for d in dirs:
        o = subprocess.run([server_binary(), "keygen", str(d)], capture_output=True, text=True, timeout=30)
        assert o.returncode == 0, o.stderr
    keys = [load_server_key(d / "server.key").decode() for d in dirs]
    servers = [RunningServer("--curve-keys", str(d), "--workers", "1") for d in dirs]
    try:
        eps = [s.endpoint for s in servers] + [two_servers[0].endpoint]
        one = rollout(two_servers[0].endpoint)
        fleet = rollout(eps, server_key=keys + [None])
        assert len(one) == len(fleet)
        for x, y in zip(one, fleet):
            assert np.array_equal(x, y)
        with pytest.raises(ValueError, match="2 server keys for 3 endpoints"):
            CpggymVecEnv("cpggym/BioloidCPG-v0", num_envs=3, endpoint=eps, server_key=keys, **KW)
    finally:
        for s in servers:
            s.stop()
