"""The owner pipe: the embedding client's link to its private server, beside ZeroMQ.

Real server processes, real pipes. Each test also checks that the server still serves
(over the pipe and over its ZeroMQ endpoint) after what it did.
"""
import os
import struct
import time

import gymnasium as gym
import msgpack
import numpy as np
import pytest

from conftest import connect, served

from cpggym.client import Connection, PipeConnection, f32_bin
from cpggym.env import open_server
from cpggym.errors import ServerError, ServerUnavailable

pytestmark = pytest.mark.skipif(os.name != "posix", reason="pipes are a POSIX facility")

CPG = {"cmd": "make", "env_id": "cpggym/BioloidCPG-v0", "kwargs": {"preset": "bioloid8-arm"}}


def step(conn, h):
    return conn.request({"cmd": "step", "env": h, "action": f32_bin(np.zeros(24)), "dtype": "float32"})


def test_the_link_follows_the_transport_and_both_give_the_same_episode():
    envs = {t: gym.make("cpggym/BioloidCPG-v0", preset="bioloid8-arm", transport=t, pin=True)
            for t in ("pipe", "zmq", "auto")}
    try:
        assert isinstance(envs["pipe"].unwrapped._conn, PipeConnection)
        assert isinstance(envs["zmq"].unwrapped._conn, Connection)
        pinned = envs["auto"].unwrapped._server.pin_cpu is not None
        assert isinstance(envs["auto"].unwrapped._conn, PipeConnection if pinned else Connection)
        rng = np.random.default_rng(3)
        actions = [rng.uniform(-1, 1, envs["pipe"].action_space.shape).astype(np.float32) for _ in range(20)]
        traces = {}
        for t, env in envs.items():
            obs, _ = env.reset(seed=11)
            traces[t] = [obs]
            for a in actions:
                obs, reward, terminated, truncated, _ = env.step(a)
                traces[t] += [obs, reward]
                if terminated or truncated:
                    break
        assert len(traces["pipe"]) > 3
        for t in ("zmq", "auto"):
            assert len(traces[t]) == len(traces["pipe"]), t
            assert all(np.array_equal(a, b) for a, b in zip(traces["pipe"], traces[t])), t
    finally:
        for env in envs.values():
            env.close()


def test_bad_transport_values_are_clear_errors():
    with pytest.raises(ValueError, match="transport must be one of"):
        open_server(None, 10.0, None, None, None, "carrier-pigeon")
    with pytest.raises(ValueError, match="cannot be used with an endpoint"):
        open_server("tcp://127.0.0.1:1", 10.0, None, None, None, "pipe")


def test_others_reach_the_server_over_zeromq_and_cannot_touch_the_owners_envs():
    srv, owner = open_server(None, 30.0, None, None, None, "pipe")
    try:
        h = owner.request(CPG)["env"]
        owner.request({"cmd": "reset", "env": h, "seed": 0})
        with connect(srv.endpoint) as other:
            with pytest.raises(ServerError) as e:
                step(other, h)
            assert e.value.code == "unknown_env"
            assert other.request({"cmd": "info"})["envs"] == 1
        assert served(srv.endpoint)
        step(owner, h)
    finally:
        owner.close()
        srv.stop()


def test_closing_the_pipe_ends_the_owners_session_and_its_envs():
    srv, owner = open_server(None, 30.0, None, None, None, "pipe")
    try:
        for _ in range(3):
            owner.request(CPG)
        with connect(srv.endpoint) as other:
            assert other.request({"cmd": "info"})["envs"] == 3
            owner.close()
            deadline = time.monotonic() + 5
            while other.request({"cmd": "info"})["envs"] != 0:
                assert time.monotonic() < deadline, "the owner's envs outlived its pipe"
                time.sleep(0.02)
        assert srv.proc.poll() is None, "the server keeps serving ZeroMQ clients"
        with pytest.raises(ServerUnavailable, match="closed"):
            owner.request({"cmd": "info"})
    finally:
        srv.stop()


def raw_frame(conn, payload: bytes):
    os.write(conn._wfd, struct.pack("<I", len(payload)) + payload)


def test_garbage_and_oversized_frames_get_error_replies_and_the_pipe_goes_on():
    srv, owner = open_server(None, 30.0, None, None, None, "pipe")
    try:
        for payload, code in ((b"\xc1\xc1 not msgpack", "bad_message"), (msgpack.packb([1, 2]), "bad_message"),
                              (b"", "bad_message"), (msgpack.packb({"cmd": "fly"}), "unknown_command")):
            raw_frame(owner, payload)
            assert owner._ready(10_000)
            reply = msgpack.unpackb(owner._recv())
            assert reply["ok"] is False and reply["error"]["code"] == code, (payload, reply)
        # A header announcing 64 MiB, then only a little of it: refused at once, and the
        # server skips the announced bytes instead of buffering them.
        limit = 16 << 20  # the server's default --max-message-bytes
        announced = 64 << 20
        body = b"x" * 100
        os.write(owner._wfd, struct.pack("<I", announced) + body)
        assert owner._ready(10_000)
        reply = msgpack.unpackb(owner._recv())
        assert reply["error"]["code"] == "bad_message" and "over the limit" in reply["error"]["message"]
        # Then the rest of the announced bytes in pieces, as a flood would.
        rss0 = _rss_kb(srv.proc.pid)
        left = announced - len(body)
        chunk = b"\0" * (1 << 20)
        while left > 0:
            n = min(left, len(chunk))
            owner._send_rest(memoryview(chunk)[:n])
            left -= n
        h = owner.request(CPG)["env"]
        owner.request({"cmd": "reset", "env": h, "seed": 0})
        step(owner, h)
        assert _rss_kb(srv.proc.pid) - rss0 < 64 * 1024, "skipped bytes were not held"
        assert announced > limit
    finally:
        owner.close()
        srv.stop()


def _rss_kb(pid) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def test_a_timed_out_reply_is_never_taken_for_the_next_one():
    srv, owner = open_server(None, 30.0, None, None, None, "pipe")
    try:
        gait = owner.request({"cmd": "make", "env_id": "cpggym/BioloidGait-v0",
                              "kwargs": {"preset": "bioloid8-arm", "episode_seconds": 20.0}})
        g = gait["env"]
        owner.request({"cmd": "reset", "env": g, "seed": 0})
        genome = f32_bin(np.zeros(gait["action_space"]["shape"][0]))
        with pytest.raises(ServerUnavailable, match="no answer to `step`"):
            owner.request({"cmd": "step", "env": g, "action": genome, "dtype": "float32"}, timeout=0.01)
        # The episode's reply comes late and is dropped; this reply is info's own.
        r = owner.request({"cmd": "info"})
        assert "workers" in r and r["my_envs"] == 1
    finally:
        owner.close()
        srv.stop()


def test_a_server_that_dies_is_a_clear_error_naming_it_not_a_hang():
    srv, owner = open_server(None, 30.0, None, None, None, "pipe")
    try:
        h = owner.request(CPG)["env"]
        owner.request({"cmd": "reset", "env": h, "seed": 0})
        srv.proc.kill()
        srv.proc.wait()
        t = time.monotonic()
        with pytest.raises(ServerUnavailable) as e:
            step(owner, h)
        assert time.monotonic() - t < 5
        assert srv.endpoint in str(e.value) and "pipe" in str(e.value)
    finally:
        owner.close()
        srv.stop()


def test_vector_envs_take_the_link_too_and_step_many_gives_the_same_bits_over_both():
    from cpggym.vec import CpggymVectorEnv
    out = {}
    for t in ("pipe", "zmq"):
        venv = CpggymVectorEnv(mode="cpg", num_envs=3, preset="bioloid8-arm", transport=t, pin=True)
        try:
            assert isinstance(venv._b.conn, PipeConnection if t == "pipe" else Connection)
            obs, _ = venv.reset(seed=5)
            rng = np.random.default_rng(8)
            trace = [obs]
            for _ in range(6):
                a = rng.uniform(-0.3, 0.3, venv.action_space.shape).astype(np.float32)
                o, r, term, trunc, _ = venv.step(a)
                trace += [o, r, term, trunc]
            out[t] = trace
        finally:
            venv.close()
    assert all(np.array_equal(a, b) for a, b in zip(out["pipe"], out["zmq"]))


def test_an_owner_that_sends_without_reading_neither_stalls_others_nor_grows_the_server():
    srv, owner = open_server(None, 30.0, None, None, None, "pipe")
    try:
        h = owner.request(CPG)["env"]
        owner.request({"cmd": "reset", "env": h, "seed": 0})
        rss0 = _rss_kb(srv.proc.pid)
        # 20 000 requests, never reading: the server must not block on the full reply
        # pipe, and what it cannot deliver is capped (queue of 64, unread replies).
        info = struct.pack("<I", len(m := msgpack.packb({"cmd": "info"}))) + m
        sent = 0
        deadline = time.monotonic() + 20
        while sent < 20_000 and time.monotonic() < deadline:
            try:
                os.write(owner._wfd, info * 100)
                sent += 100
            except BlockingIOError:
                time.sleep(0.001)
        assert sent == 20_000, "the server stopped reading its pipe"
        assert served(srv.endpoint), "a ZeroMQ client is still served meanwhile"
        assert _rss_kb(srv.proc.pid) - rss0 < 64 * 1024
        assert srv.proc.poll() is None
    finally:
        owner.close()
        srv.stop()


def test_an_idle_owner_keeps_its_envs_while_idle_zeromq_sessions_are_reclaimed():
    from cpggym.server import EmbeddedServer
    srv = EmbeddedServer(extra_args=["--idle-timeout", "0.3"], owner_pipe=True)
    try:
        r, w = srv.take_pipe()
        owner = PipeConnection(srv.endpoint, r, w, timeout=30.0, alive=srv.dead)
        h = owner.request(CPG)["env"]
        owner.request({"cmd": "reset", "env": h, "seed": 0})
        other = connect(srv.endpoint)
        other.request(CPG)
        assert other.request({"cmd": "info"})["envs"] == 2
        time.sleep(2.5)  # the server sweeps idle sessions once a second
        step(owner, h)
        assert owner.request({"cmd": "info"})["envs"] == 1, "the idle ZeroMQ session went, the owner's stayed"
        other.close()
        owner.close()
    finally:
        srv.stop()


def test_an_embedded_server_over_zeromq_gives_its_owner_a_long_idle_timeout():
    srv, conn = open_server(None, 30.0, None, None, False, "zmq")
    try:
        assert conn.request({"cmd": "info"})["idle_timeout_s"] >= 24 * 3600
    finally:
        conn.close()
        srv.stop()
