"""A connection to a cpggym-server: MessagePack requests over a ZeroMQ DEALER socket."""
from __future__ import annotations

import os
import time
from typing import Any, Callable, Optional

import msgpack
import numpy as np
import zmq

from .errors import ServerError, ServerUnavailable

PROTOCOL_VERSION = 1


def f32_bin(x) -> bytes:
    """Little-endian float32 bytes of an array, as the protocol carries arrays."""
    return np.ascontiguousarray(x, dtype="<f4").tobytes()


def from_f32_bin(b: bytes) -> np.ndarray:
    """A fresh float32 array from protocol bytes (a copy: never a shared buffer)."""
    return np.frombuffer(b, dtype="<f4").astype(np.float32, copy=True)


# A cpg-mode reply comes within about a millisecond: the client spins (polls without
# sleeping) for a little longer than the last round trip took, capped, because a thread
# that sleeps takes hundreds of µs to wake on a VM. Not when it shares the server's CPU:
# the spin would take that CPU from the physics.
FIRST_SPIN = 0.003
MAX_SPIN = 0.02


def next_spin(last_round_trip: float) -> float:
    """Seconds to spin for the next cpg-mode reply, after one took ``last_round_trip``."""
    return min(MAX_SPIN, 1.5 * last_round_trip)


class Connection:
    """One client session on a server.

    Requests are answered in order, one at a time. A request that gets no answer within
    ``timeout`` seconds raises :class:`ServerUnavailable` naming the endpoint; the socket
    is then replaced, so a late reply cannot be mistaken for the next one.
    """

    def __init__(self, endpoint: str, timeout: float = 120.0, token: Optional[str] = None,
                 alive: Optional[Callable[[], Optional[str]]] = None, hello_timeout: float = 10.0,
                 context: Optional[zmq.Context] = None, pin: Any = None):
        """``context``, if given, is owned by the connection and terminated on close;
        ``pin`` (a :class:`~cpggym.server.ThreadPin`) is released on close."""
        self.endpoint = endpoint
        self.timeout = float(timeout)
        self._token = token if token is not None else os.environ.get("CPGGYM_TOKEN")
        self._alive = alive
        self._own_ctx = context is not None
        self._ctx = context if context is not None else zmq.Context.instance()
        self.pin = pin
        self._sock: Optional[zmq.Socket] = None
        self._open()
        self.server_info = self.request({"cmd": "hello", "protocol": PROTOCOL_VERSION, "client": "cpggym-python",
                                         "token": self._token}, timeout=hello_timeout)

    def _open(self) -> None:
        if self._sock is not None:
            self._sock.close(linger=0)
        s = self._ctx.socket(zmq.DEALER)
        s.setsockopt(zmq.LINGER, 0)
        s.connect(self.endpoint)
        self._sock = s

    def request(self, msg: dict, timeout: Optional[float] = None, spin: float = 0.0) -> dict:
        """Sends one request and returns the reply's fields; raises on an error reply.

        ``spin`` seconds are spent polling without sleeping before the blocking wait: for
        replies expected within about a millisecond (a cpg-mode step), waking a sleeping
        thread on a VM costs more than the wait.
        """
        if self._sock is None:
            raise ServerUnavailable("connection is closed", self.endpoint)
        t = self.timeout if timeout is None else timeout
        self._sock.send(msgpack.packb(msg, use_bin_type=True))
        if spin > 0:
            end = time.perf_counter() + spin
            while time.perf_counter() < end:
                if self._sock.poll(0, zmq.POLLIN):
                    return self._receive()
        deadline_ms = int(t * 1000)
        waited = 0
        while True:
            slice_ms = min(500, deadline_ms - waited)
            if slice_ms <= 0:
                self._open()
                raise ServerUnavailable(f"no answer to `{msg.get('cmd')}` within {t:g} s", self.endpoint)
            if self._sock.poll(slice_ms, zmq.POLLIN):
                break
            waited += slice_ms
            if self._alive is not None:
                why = self._alive()
                if why:
                    self._open()
                    raise ServerUnavailable(f"server process died while waiting for `{msg.get('cmd')}`: {why}", self.endpoint)
        return self._receive()

    def _receive(self) -> dict:
        reply = msgpack.unpackb(self._sock.recv(), raw=False)
        if not reply.get("ok", False):
            err = reply.get("error") or {}
            raise ServerError(err.get("code", "unknown"), err.get("message", str(reply)), self.endpoint)
        return reply

    def close(self) -> None:
        """Closes the socket (the server reclaims the session's envs after its idle timeout,
        or at once for envs closed explicitly)."""
        if self._sock is not None:
            self._sock.close(linger=0)
            self._sock = None
        if self._own_ctx:
            self._ctx.term()
            self._own_ctx = False
        if self.pin is not None:
            self.pin.release()
            self.pin = None

    def __enter__(self) -> "Connection":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
