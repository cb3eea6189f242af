"""CURVE-encrypted links (`serve --curve-keys`): keygen, a session through the Python
client and the GA, a wrong key refused while the server serves on, a relay on loopback
that records every byte and finds neither the token nor the observations in them (and
finds both without CURVE), and bad key directories as clear errors."""
import os
import socket
import stat
import subprocess
import threading
import time
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import zmq

import cpggym  # noqa: F401  (registers the env ids)
from conftest import RunningServer, free_port, server_binary
from cpggym.client import Connection, load_server_key
from cpggym.errors import CpggymError, ServerUnavailable

FAST = {"dof": 8, "support": "arm", "episode_seconds": 1.0}
TOKEN = "tok-7f3c1e9a-curve-capture-probe"


def keygen(d: Path) -> str:
    o = subprocess.run([server_binary(), "keygen", str(d)], capture_output=True, text=True, timeout=30)
    assert o.returncode == 0, o.stderr
    return o.stdout.strip()


@pytest.fixture(scope="module")
def keys(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("curve") / "keys"
    keygen(d)
    return d


@pytest.fixture(scope="module")
def curve_server(keys):
    s = RunningServer("--curve-keys", str(keys), "--workers", "1")
    yield s
    s.stop()


def test_pyzmq_has_curve():
    # The client's half: pyzmq's wheels bundle libzmq with libsodium.
    assert zmq.has("curve")


def test_keygen_writes_a_public_key_and_a_private_secret(tmp_path):
    d = tmp_path / "k"
    public = keygen(d)
    assert len(public) == 40
    assert load_server_key(d / "server.key") == public.encode()
    assert stat.S_IMODE((d / "server.key_secret").stat().st_mode) == 0o600
    assert "secret-key" not in (d / "server.key").read_text()
    # pyzmq reads the same certificates.
    import zmq.auth
    pub, sec = zmq.auth.load_certificate(str(d / "server.key_secret"))
    assert pub == public.encode() and sec is not None and len(sec) == 40
    # Keys in use are never replaced.
    again = subprocess.run([server_binary(), "keygen", str(d)], capture_output=True, text=True, timeout=30)
    assert again.returncode != 0 and "exists" in again.stderr
    assert load_server_key(d / "server.key") == public.encode()


def test_a_curve_session_resets_and_steps_through_gymnasium(curve_server, keys):
    env = gymnasium.make("cpggym/BioloidCPG-v0", endpoint=curve_server.endpoint, server_key=str(keys / "server.key"),
                         **FAST)
    try:
        info = env.unwrapped._conn.server_info
        assert info["curve"] is True and info["auth"] == "curve" and info["curve_available"] is True
        obs, _ = env.reset(seed=3)
        for _ in range(5):
            obs, reward, term, trunc, _ = env.step(env.action_space.sample())
        assert obs.shape == env.observation_space.shape and np.isfinite(obs).all()
    finally:
        env.close()
    # The key as Z85 text works the same.
    c = Connection(curve_server.endpoint, server_key=(keys / "server.key").read_text().split('"')[1])
    assert c.server_info["curve"] is True
    c.close()


def test_a_wrong_server_key_gets_a_bounded_error_and_the_server_serves_on(curve_server, keys, tmp_path):
    other = keygen(tmp_path / "other")
    t = time.monotonic()
    with pytest.raises(ServerUnavailable) as e:
        Connection(curve_server.endpoint, server_key=other, hello_timeout=1.5)
    assert time.monotonic() - t < 6, "a wrong key must time out, not hang"
    assert "wrong server_key" in str(e.value) and curve_server.endpoint in str(e.value)
    # Nor does a client without CURVE get through.
    with pytest.raises(ServerUnavailable):
        Connection(curve_server.endpoint, hello_timeout=1.0)
    assert curve_server.alive()
    c = Connection(curve_server.endpoint, server_key=keys / "server.key")
    try:
        spec = c.request({"cmd": "make", "env_id": "cpggym/BioloidCPG-v0", "kwargs": FAST})
        c.request({"cmd": "reset", "env": spec["env"], "seed": 1})
    finally:
        c.close()


def test_bad_server_keys_on_the_client_side_name_what_is_wrong(tmp_path):
    with pytest.raises(CpggymError, match="neither a readable key file"):
        load_server_key(tmp_path / "missing.key")
    bad = tmp_path / "bad.key"
    bad.write_text('public-key = "too-short"\n')
    with pytest.raises(CpggymError, match=str(bad)):
        load_server_key(bad)
    with pytest.raises(CpggymError, match="40 Z85"):
        load_server_key("~" * 40)
    with pytest.raises(ValueError, match="needs an endpoint"):
        gymnasium.make("cpggym/BioloidCPG-v0", server_key="x" * 40, **FAST)


class Relay:
    """A TCP relay on loopback that records every byte it forwards, both ways: what a
    capture on the wire between client and server would see."""

    def __init__(self, target_port: int):
        self.target = target_port
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.endpoint = f"tcp://127.0.0.1:{self.port}"
        self.recorded = bytearray()
        self.lock = threading.Lock()
        self.socks = []
        self.running = True
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        self.listener.settimeout(0.2)
        while self.running:
            try:
                client, _ = self.listener.accept()
            except socket.timeout:
                continue
            except OSError:
                return
            server = socket.create_connection(("127.0.0.1", self.target), timeout=5)
            self.socks += [client, server]
            for a, b in ((client, server), (server, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, src, dst):
        src.settimeout(None)
        while True:
            try:
                data = src.recv(65536)
            except OSError:
                return
            if not data:
                try:
                    dst.shutdown(socket.SHUT_WR)
                except OSError:
                    pass
                return
            with self.lock:
                self.recorded += data
            try:
                dst.sendall(data)
            except OSError:
                return

    def close(self) -> bytes:
        self.running = False
        self.listener.close()
        for s in self.socks:
            s.close()
        with self.lock:
            return bytes(self.recorded)


def session_through_relay(relay: Relay, server_key):
    """hello with the token, make, reset, three steps: returns the observations' wire bytes."""
    env = gymnasium.make("cpggym/BioloidCPG-v0", endpoint=relay.endpoint, token=TOKEN, server_key=server_key, **FAST)
    try:
        seen = []
        obs, _ = env.reset(seed=5)
        seen.append(obs)
        for _ in range(3):
            obs, *_ = env.step(env.action_space.sample())
            seen.append(obs)
        return [np.ascontiguousarray(o, dtype="<f4").tobytes() for o in seen]
    finally:
        env.close()


PLAINTEXT = [TOKEN.encode(), b"observation", b"hello", b"env_id", b"BioloidCPG", b"cpggym-python"]


@pytest.mark.parametrize("curve", [True, False], ids=["curve", "plain"])
def test_a_capture_on_loopback_sees_no_token_or_observation_under_curve(curve, keys):
    extra = ["--curve-keys", str(keys)] if curve else []
    s = RunningServer("--token", TOKEN, "--workers", "1", *extra)
    relay = Relay(s.port)
    try:
        observations = session_through_relay(relay, keys / "server.key" if curve else None)
    finally:
        wire = relay.close()
        s.stop()
    assert len(wire) > 2000, f"the relay carried only {len(wire)} bytes: the session did not go through it"
    found = [p for p in PLAINTEXT if p in wire]
    leaked_obs = [i for i, o in enumerate(observations) if o in wire]
    if curve:
        assert b"CURVE" in wire[:200], "the ZMTP greeting names the mechanism"
        assert not found, f"plaintext on a CURVE link: {found}"
        assert not leaked_obs, f"observations {leaked_obs} on a CURVE link in clear"
    else:
        # The same capture without CURVE sees it all: what the check above would catch.
        assert found == PLAINTEXT, f"a plain link should show everything, missing {set(PLAINTEXT) - set(found)}"
        assert leaked_obs == list(range(len(observations)))


def test_off_loopback_curve_is_a_credential_and_bad_key_dirs_are_clear_errors(keys, tmp_path):
    def serve(*args):
        return subprocess.run([server_binary(), "serve", *args], capture_output=True, text=True, timeout=20,
                              env={"PATH": "/usr/bin:/bin"})
    missing = serve("--curve-keys", str(tmp_path / "nowhere"))
    assert missing.returncode == 2 and "nowhere" in missing.stderr and "keygen" in missing.stderr, missing.stderr
    assert "panicked" not in missing.stderr
    d = tmp_path / "corrupt"
    keygen(d)
    (d / "server.key_secret").write_text("secret-key = \"garbage\"\n")
    corrupt = serve("--curve-keys", str(d))
    assert corrupt.returncode == 2 and "server.key_secret" in corrupt.stderr, corrupt.stderr
    d2 = tmp_path / "open"
    keygen(d2)
    os.chmod(d2 / "server.key_secret", 0o644)
    readable = serve("--curve-keys", str(d2))
    assert readable.returncode == 2 and "chmod 600" in readable.stderr, readable.stderr
    # Binding every interface is allowed with CURVE as the credential; the test talks to
    # it on loopback only.
    port = free_port()
    p = subprocess.Popen([server_binary(), "serve", "--bind", f"tcp://0.0.0.0:{port}", "--curve-keys", str(keys),
                          "--workers", "1"], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         env={"PATH": "/usr/bin:/bin"})
    try:
        deadline = time.monotonic() + 20
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                assert p.poll() is None, p.stderr.read().decode()
                assert time.monotonic() < deadline, "the server did not start"
                time.sleep(0.05)
        c = Connection(f"tcp://127.0.0.1:{port}", server_key=keys / "server.key")
        assert c.server_info["auth"] == "curve"
        c.close()
    finally:
        from cpggym.server import terminate
        terminate(p)


def ga_binary() -> str:
    from cpggym.server import find_server
    return str(find_server().parent / "cpggym-ga")


GA = ["--preset", "bioloid8-arm", "--population", "4", "--generations", "1", "--set", "episode_seconds=1"]


def test_the_ga_evolves_over_curve_and_a_wrong_key_is_a_clear_error(curve_server, keys, tmp_path):
    ok = subprocess.run([ga_binary(), "evolve", "--endpoint", curve_server.endpoint, "--server-key",
                         str(keys / "server.key"), "--out", str(tmp_path / "run"), *GA],
                        capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr[-3000:]
    other = keygen(tmp_path / "other")
    t = time.monotonic()
    bad = subprocess.run([ga_binary(), "evolve", "--endpoint", curve_server.endpoint, "--server-key", other,
                          "--out", str(tmp_path / "bad"), *GA], capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "no CURVE session" in bad.stderr, bad.stderr[-3000:]
    assert time.monotonic() - t < 60
    assert curve_server.alive()


def test_an_allow_list_admits_listed_clients_only(keys, tmp_path):
    clients = tmp_path / "clients"
    keygen_named = lambda d, name: subprocess.run([server_binary(), "keygen", str(d), "--name", name],  # noqa: E731
                                                  capture_output=True, text=True, timeout=30)
    assert keygen_named(clients, "alice").returncode == 0
    mine = tmp_path / "mine"
    assert keygen_named(mine, "alice").returncode == 0 and keygen_named(mine, "mallory").returncode == 0
    # The server lists alice's public certificate only (the one in `clients`).
    s = RunningServer("--curve-keys", str(keys), "--curve-clients", str(clients), "--workers", "1", "--verbose")
    try:
        c = Connection(s.endpoint, server_key=keys / "server.key", client_key=clients / "alice.key_secret")
        assert c.server_info["curve"] is True
        c.close()
        for who in (mine / "alice.key_secret", mine / "mallory.key_secret", None):
            t = time.monotonic()
            with pytest.raises(ServerUnavailable, match="curve-clients"):
                Connection(s.endpoint, server_key=keys / "server.key", client_key=who, hello_timeout=1.5)
            assert time.monotonic() - t < 6
        assert s.alive()
        env = gymnasium.make("cpggym/BioloidCPG-v0", endpoint=s.endpoint, server_key=keys / "server.key",
                             client_key=clients / "alice.key_secret", **FAST)
        env.reset(seed=1)
        env.step(env.action_space.sample())
        env.close()
        ok = subprocess.run([ga_binary(), "evolve", "--endpoint", s.endpoint, "--server-key", str(keys / "server.key"),
                             "--client-key", str(clients / "alice.key_secret"), "--out", str(tmp_path / "run"), *GA],
                            capture_output=True, text=True, timeout=300)
        assert ok.returncode == 0, ok.stderr[-3000:]
        bad = subprocess.run([ga_binary(), "evolve", "--endpoint", s.endpoint, "--server-key", str(keys / "server.key"),
                              "--client-key", str(mine / "mallory.key_secret"), "--out", str(tmp_path / "bad"), *GA],
                             capture_output=True, text=True, timeout=120)
        assert bad.returncode != 0 and "no CURVE session" in bad.stderr, bad.stderr[-3000:]
    finally:
        s.stop()
    assert b"not in --curve-clients" in s.proc.stderr.read()
    with pytest.raises(CpggymError, match="no secret-key"):
        Connection(s.endpoint, server_key=keys / "server.key", client_key=clients / "alice.key")
    # An allow-list without CURVE, or with no keys in it, is refused at start.
    lone = subprocess.run([server_binary(), "serve", "--curve-clients", str(clients)], capture_output=True, text=True,
                          timeout=20)
    assert lone.returncode != 0 and "--curve-keys" in lone.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    none = subprocess.run([server_binary(), "serve", "--curve-keys", str(keys), "--curve-clients", str(empty)],
                          capture_output=True, text=True, timeout=20)
    assert none.returncode == 2 and "no *.key" in none.stderr, none.stderr
