"""A connection to a cpggym-server: MessagePack requests over a ZeroMQ DEALER socket, or,
for the client that started the server, over the server's owner pipe."""
from __future__ import annotations

import abc
import os
import select
import struct
import time
from pathlib import Path
from typing import Any, Callable, Optional, Union

import msgpack
import numpy as np
import zmq

from ._version import __version__
from .errors import CpggymError, ServerError, ServerUnavailable

# The wire protocol's version (docs/protocol.md), which hello checks on both sides. It
# changes only when the messages do; the package version (one for the workspace, the
# wheel and the server's --version) rides along in hello's free-text names.
PROTOCOL_VERSION = 1
CLIENT_NAME = f"cpggym-python {__version__}"


# The Z85 alphabet (ZeroMQ RFC 32), in which CURVE keys are written as 40 characters.
_Z85 = frozenset("0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ.-:+=^!/*?&<>()[]{}@%$#")


def _z85_key(text: str, where: str) -> bytes:
    text = text.strip().strip('"')
    if len(text) != 40 or not set(text) <= _Z85:
        raise CpggymError(f"{where}: a CURVE key is 40 Z85 characters, got {len(text)} characters"
                          + ("" if set(text) <= _Z85 else " with some outside Z85"))
    return text.encode("ascii")


def load_server_key(server_key: Union[str, os.PathLike]) -> bytes:
    """A server's CURVE public key (Z85 bytes) from its 40 Z85 characters or a key file:
    the ``server.key`` that ``cpggym-server keygen`` writes, another CZMQ or pyzmq
    certificate (``public-key = "…"``), or one bare Z85 line. A missing or malformed file
    is a :class:`CpggymError` naming it."""
    text = os.fspath(server_key)
    path = Path(text)
    if len(text) == 40 and not path.exists():
        return _z85_key(text, "server_key")
    try:
        lines = [ln.strip() for ln in path.read_text().splitlines()]
    except (OSError, UnicodeDecodeError) as e:
        raise CpggymError(f"server_key {text!r} is neither a readable key file nor 40 Z85 characters: {e}") from None
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    for ln in lines:
        key, eq, value = ln.partition("=")
        if eq and key.strip() == "public-key":
            return _z85_key(value, f"the CURVE key file {path}")
    if len(lines) == 1 and "=" not in lines[0]:
        return _z85_key(lines[0], f"the CURVE key file {path}")
    raise CpggymError(f"the CURVE key file {path} has no `public-key = \"…\"` line and is not one bare Z85 key")


def load_client_key(client_key: Union[str, os.PathLike]) -> tuple:
    """A client's own CURVE key pair ``(public, secret)``, Z85 bytes, from its secret
    certificate (``NAME.key_secret`` of ``cpggym-server keygen DIR --name NAME``), for a
    server that admits only listed clients (``serve --curve-clients``)."""
    import zmq.auth
    path = Path(os.fspath(client_key))
    try:
        public, secret = zmq.auth.load_certificate(str(path))
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise CpggymError(f"client_key {path}: not a readable CURVE certificate: {e}") from None
    if secret is None:
        raise CpggymError(f"client_key {path} has no secret-key: give the NAME.key_secret file, not NAME.key")
    return _z85_key(public.decode("ascii"), f"client_key {path}"), _z85_key(secret.decode("ascii"), f"client_key {path}")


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


class _Session(abc.ABC):
    """The request/reply discipline shared by both transports.

    Requests are answered in order, one at a time. A request that gets no answer within
    ``timeout`` seconds raises :class:`ServerUnavailable` naming the endpoint; the late
    reply, should it come, is then never mistaken for the next one.
    """

    endpoint: str
    pin: Any = None

    def _setup(self, endpoint: str, timeout: float, token: Optional[str], alive: Optional[Callable[[], Optional[str]]],
               pin: Any) -> None:
        self.endpoint = endpoint
        self.timeout = float(timeout)
        self._token = token if token is not None else os.environ.get("CPGGYM_TOKEN")
        self._alive = alive
        self.pin = pin

    def _hello(self, hello_timeout: float) -> None:
        """The handshake. A server of another protocol version refuses it
        (``protocol_mismatch``, naming both); one that answers with another version
        anyway is refused here, also naming both."""
        info = self.request({"cmd": "hello", "protocol": PROTOCOL_VERSION, "client": CLIENT_NAME, "token": self._token},
                            timeout=hello_timeout)
        theirs = info.get("protocol")
        if theirs != PROTOCOL_VERSION:
            raise ServerError("protocol_mismatch", f"this client ({CLIENT_NAME}) speaks protocol {PROTOCOL_VERSION}, "
                              f"the server ({info.get('server', 'unnamed')}) answered hello with protocol {theirs}: "
                              "upgrade the older side", self.endpoint)
        self.server_info = info

    # The transport: bytes out, whether a reply is there within a time, bytes in, and
    # what to do about a reply that did not come.
    @abc.abstractmethod
    def _send(self, data: bytes) -> None:
        ...

    @abc.abstractmethod
    def _ready(self, timeout_ms: int) -> bool:
        ...

    @abc.abstractmethod
    def _recv(self) -> bytes:
        ...

    @abc.abstractmethod
    def _abandon(self) -> None:
        ...

    @abc.abstractmethod
    def _is_open(self) -> bool:
        ...

    def request(self, msg: dict, timeout: Optional[float] = None, spin: float = 0.0) -> dict:
        """Sends one request and returns the reply's fields; raises on an error reply.

        ``spin`` seconds are spent polling without sleeping before the blocking wait: for
        replies expected within about a millisecond (a cpg-mode step), waking a sleeping
        thread on a VM costs more than the wait.
        """
        self.send_request(msg)
        return self.wait_reply(msg, timeout, spin)

    def send_request(self, msg: dict) -> None:
        """The first half of :meth:`request`: sends, and returns without the reply, which
        :meth:`wait_reply` then collects (to have several servers work at once)."""
        if not self._is_open():
            raise ServerUnavailable("connection is closed", self.endpoint)
        self._send(msgpack.packb(msg, use_bin_type=True))

    def wait_reply(self, msg: dict, timeout: Optional[float] = None, spin: float = 0.0) -> dict:
        """The second half of :meth:`request`: the reply to ``msg``, sent by :meth:`send_request`."""
        t = self.timeout if timeout is None else timeout
        if spin > 0:
            end = time.perf_counter() + spin
            while time.perf_counter() < end:
                if self._ready(0):
                    return self._receive()
        deadline_ms = int(t * 1000)
        waited = 0
        while True:
            slice_ms = min(500, deadline_ms - waited)
            if slice_ms <= 0:
                self._abandon()
                raise ServerUnavailable(f"no answer to `{msg.get('cmd')}` within {t:g} s", self.endpoint)
            if self._ready(slice_ms):
                break
            waited += slice_ms
            if self._alive is not None:
                why = self._alive()
                if why:
                    self._abandon()
                    raise ServerUnavailable(f"server process died while waiting for `{msg.get('cmd')}`: {why}", self.endpoint)
        return self._receive()

    def _receive(self) -> dict:
        reply = msgpack.unpackb(self._recv(), raw=False)
        if not reply.get("ok", False):
            err = reply.get("error") or {}
            raise ServerError(err.get("code", "unknown"), err.get("message", str(reply)), self.endpoint)
        return reply

    @abc.abstractmethod
    def close(self) -> None:
        """Ends the session and releases the transport and the pin."""

    def _release_pin(self) -> None:
        if self.pin is not None:
            self.pin.release()
            self.pin = None

    def __enter__(self):
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class Connection(_Session):
    """One client session on a server, over a ZeroMQ DEALER socket.

    After a timeout the socket is replaced, so that a late reply cannot be mistaken for
    the next one.
    """

    def __init__(self, endpoint: str, timeout: float = 120.0, token: Optional[str] = None,
                 alive: Optional[Callable[[], Optional[str]]] = None, hello_timeout: float = 10.0,
                 context: Optional[zmq.Context] = None, pin: Any = None,
                 server_key: Optional[Union[str, os.PathLike]] = None,
                 client_key: Optional[Union[str, os.PathLike]] = None):
        """``context``, if given, is owned by the connection and terminated on close;
        ``pin`` (a :class:`~cpggym.server.ThreadPin`) is released on close.

        ``server_key`` (a server started with ``--curve-keys``: its public key, as 40 Z85
        characters or the path of its ``server.key``) encrypts the link with CURVE, with
        a client key pair made for this connection. A server with another key drops the
        handshake, so that shows as no answer to ``hello`` within ``hello_timeout``.
        ``client_key`` (with ``server_key``, for a server with ``--curve-clients``) is this
        client's secret certificate, used instead of a fresh key pair."""
        self._setup(endpoint, timeout, token, alive, pin)
        self._server_key = load_server_key(server_key) if server_key is not None else None
        if client_key is not None and server_key is None:
            raise ValueError("client_key is the client's half of a CURVE link: it needs server_key")
        self._client_key = load_client_key(client_key) if client_key is not None else None
        if self._server_key is not None and not zmq.has("curve"):
            raise CpggymError(f"server_key: this pyzmq's libzmq {zmq.zmq_version()} has no CURVE")
        self._own_ctx = context is not None
        self._ctx = context if context is not None else zmq.Context.instance()
        self._sock: Optional[zmq.Socket] = None
        self._open()
        try:
            self._hello(hello_timeout)
        except ServerUnavailable as e:
            self.close()
            if self._server_key is None:
                raise
            raise ServerUnavailable(f"{e.message}: over CURVE that is what a wrong server_key "
                                    "looks like (the server drops the handshake), as does a client_key not on its "
                                    "--curve-clients list, or the server is down or not started with --curve-keys",
                                    self.endpoint) from None
        except Exception:
            self.close()
            raise

    def _open(self) -> None:
        if self._sock is not None:
            self._sock.close(linger=0)
        s = self._ctx.socket(zmq.DEALER)
        s.setsockopt(zmq.LINGER, 0)
        if self._server_key is not None:
            public, secret = self._client_key or zmq.curve_keypair()
            s.curve_serverkey = self._server_key
            s.curve_publickey = public
            s.curve_secretkey = secret
        s.connect(self.endpoint)
        self._sock = s

    def _is_open(self) -> bool:
        return self._sock is not None

    def _send(self, data: bytes) -> None:
        self._sock.send(data)

    def _ready(self, timeout_ms: int) -> bool:
        return bool(self._sock.poll(timeout_ms, zmq.POLLIN))

    def _recv(self) -> bytes:
        return self._sock.recv()

    def _abandon(self) -> None:
        self._open()

    def close(self) -> None:
        """Closes the socket (the server reclaims the session's envs after its idle timeout,
        or at once for envs closed explicitly)."""
        if self._sock is not None:
            self._sock.close(linger=0)
            self._sock = None
        if self._own_ctx:
            self._ctx.term()
            self._own_ctx = False
        self._release_pin()


_HEADER = struct.Struct("<I")


class PipeConnection(_Session):
    """The session of the client that started the server, over its owner pipe
    (``cpggym-server serve --owner-pipe``): the same requests and replies, each framed
    by a 4-byte little-endian length, with two thread hand-offs a round trip where
    ZeroMQ takes six (docs/protocol.md).

    ``read_fd`` carries replies in and ``write_fd`` requests out; the connection owns
    both and closes them on :meth:`close`, which ends the session on the server. After
    a timeout the late reply is read and dropped when it comes.
    """

    def __init__(self, endpoint: str, read_fd: int, write_fd: int, timeout: float = 120.0, token: Optional[str] = None,
                 alive: Optional[Callable[[], Optional[str]]] = None, hello_timeout: float = 10.0, pin: Any = None):
        self._setup(endpoint, timeout, token, alive, pin)
        self._rfd: Optional[int] = read_fd
        self._wfd: Optional[int] = write_fd
        os.set_blocking(read_fd, False)
        os.set_blocking(write_fd, False)
        self._in = bytearray()
        self._stale = 0
        self._poll_in = select.poll()
        self._poll_in.register(read_fd, select.POLLIN)
        self._poll_out = select.poll()
        self._poll_out.register(write_fd, select.POLLOUT)
        try:
            self._hello(hello_timeout)
        except Exception:
            self.close()
            raise

    def _is_open(self) -> bool:
        return self._rfd is not None

    def _gone(self, why: str) -> ServerUnavailable:
        dead = self._alive() if self._alive is not None else None
        return ServerUnavailable(f"{why}: {dead}" if dead else why, self.endpoint)

    def _send(self, data: bytes) -> None:
        msg = _HEADER.pack(len(data)) + data
        try:
            n = os.write(self._wfd, msg)
        except BlockingIOError:
            n = 0
        except BrokenPipeError:
            raise self._gone("the server closed its pipe") from None
        if n < len(msg):
            self._send_rest(memoryview(msg)[n:])

    def _send_rest(self, view: memoryview) -> None:
        # The pipe is full (a large request, or a server busy elsewhere): wait for room,
        # within the timeout.
        deadline = time.monotonic() + self.timeout
        while view:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ServerUnavailable(f"the server took no request for {self.timeout:g} s", self.endpoint)
            self._poll_out.poll(min(500, int(left * 1000) + 1))
            try:
                view = view[os.write(self._wfd, view):]
            except BlockingIOError:
                pass
            except BrokenPipeError:
                raise self._gone("the server closed its pipe") from None

    def _frame_len(self) -> Optional[int]:
        if len(self._in) < 4:
            return None
        n = _HEADER.unpack_from(self._in)[0]
        return n if len(self._in) >= 4 + n else None

    def _ready(self, timeout_ms: int) -> bool:
        deadline = None
        while True:
            n = self._frame_len()
            if n is not None:
                if self._stale == 0:
                    return True
                del self._in[:4 + n]  # the reply to a request given up on
                self._stale -= 1
                continue
            wait_ms = timeout_ms if deadline is None else max(0, int((deadline - time.monotonic()) * 1000))
            if not self._poll_in.poll(wait_ms):
                return False
            if deadline is None:
                deadline = time.monotonic() + timeout_ms / 1000  # for the rest of a partial frame
            try:
                # Under 128 KiB: a larger buffer is an mmap and munmap per read.
                chunk = os.read(self._rfd, 65536)
            except BlockingIOError:
                continue
            if not chunk:
                raise self._gone("the server closed its pipe")
            self._in += chunk

    def _recv(self):
        n = _HEADER.unpack_from(self._in)[0]
        if len(self._in) == 4 + n:
            # The usual case, one reply buffered: hand over the buffer without a copy.
            buf, self._in = self._in, bytearray()
            return memoryview(buf)[4:]
        data = self._in[4:4 + n]
        del self._in[:4 + n]
        return data

    def _abandon(self) -> None:
        self._stale += 1

    def close(self) -> None:
        """Closes both pipes: the server ends this session and drops its envs."""
        for fd in (self._rfd, self._wfd):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._rfd = self._wfd = None
        self._release_pin()
