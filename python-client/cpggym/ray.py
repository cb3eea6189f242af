"""cpggym-servers on a Ray cluster: placed by Ray, restarted by Ray, found by name.

    python -m cpggym.ray serve --address HOST:6379 --servers 4 --endpoints-file servers.txt
    python -m cpggym.ray endpoints --address HOST:6379

Each server is one ``cpggym-server serve`` process inside one Ray actor. The actors are
placed with Ray's SPREAD strategy (over the nodes, not packed on one), are named
``cpggym-server-<i>`` in the Ray namespace ``cpggym`` so that another driver finds them,
and have ``max_restarts=-1``: when a server process dies, its actor exits with it, and Ray
starts the actor again, which starts a new server on a new port and reports the new
endpoint. ``serve`` also says hello to each server every 15 s from the driver, and has
Ray restart one that fails three checks in a row (hung, or unreachable from there). Each server binds ``tcp://<its node's IP>:<free port>`` and, being off
loopback, requires an access token: ``--token``, ``$CPGGYM_TOKEN``, or one made up at
start; the actors hand it to drivers of the cluster (who could run any code there
anyway), never to the endpoints file.

With ``--curve`` each server also makes its own CURVE key pair on its node
(``cpggym-server keygen`` into a private temporary folder; the secret key never leaves
the node) and serves with ``--curve-keys``: every link is then encrypted, and the token
travels inside it. The public keys go with the endpoints, one line each::

    tcp://10.0.0.7:41233 curve=<the server's public key, 40 Z85 characters>

A line without ``curve=`` is a plain server, as before. The GA's ``--endpoints-file``
reader, :func:`read_endpoints` and ``cpggym.train --ray`` read this; a comment starts at
a field that starts with ``#`` (``#`` alone is a Z85 character).

``serve`` keeps its servers as long as it runs (the actors are owned by it; Ctrl-C stops
them all). Clients: ``cpggym-ga evolve --ray ADDR`` (it runs ``endpoints --watch``
beside it, so restarted servers join between generations), ``python -m cpggym.train
ppo --ray ADDR``, or, from Python, :func:`find_servers`.

The server binary is looked for on each node the way the client looks for it
(:func:`cpggym.server.find_server`): beside the worker's Python interpreter, on PATH,
in the cargo target folders, or ``$CPGGYM_SERVER``.

Ray is the optional ``[ray]`` extra: it is imported only when a function here needs it.
"""
from __future__ import annotations

import argparse
import os
import secrets
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

from .errors import CpggymError

NAMESPACE = "cpggym"
"""The Ray namespace the server actors are named in."""
NAME_PREFIX = "cpggym-server-"
"""Server actor names: this prefix and the server's index."""


class NoServers(CpggymError):
    """No ``cpggym.ray serve`` runs on the cluster."""


def _ray():
    try:
        import ray  # the top-level package: absolute imports do not see this module
    except ImportError as e:
        raise CpggymError("cpggym.ray needs Ray: pip install 'cpggym[ray]' (or pip install ray)") from e
    return ray


def _split_address(address: str) -> Optional[Tuple[str, int]]:
    """(host, port) of a ``HOST:PORT`` or ``ray://HOST:PORT`` address; None for ``auto``
    and the like, which Ray resolves itself."""
    a = address
    if "://" in a:
        a = a.split("://", 1)[1]
    host, sep, port = a.rpartition(":")
    if not sep or not port.isdigit():
        return None
    return host.strip("[]"), int(port)


def connect(address: str, timeout: float = 30.0) -> None:
    """Joins this process to the Ray cluster at ``address`` as a driver in the cpggym
    namespace. A cluster that cannot be reached within ``timeout`` seconds is a
    :class:`CpggymError` naming the address: ``ray.init`` itself may wait much longer on
    an address where nothing answers."""
    hp = _split_address(address)
    if hp is not None:
        try:
            socket.create_connection(hp, timeout=min(timeout, 5.0)).close()
        except OSError as e:
            raise CpggymError(f"cannot reach the Ray cluster at {address}: {e} "
                              f"(start one with `ray start --head`, or pass the head's GCS address)") from None
    ray = _ray()  # after the check: importing Ray takes seconds
    if ray.is_initialized():
        return
    failure: List[BaseException] = []

    def init() -> None:
        try:
            ray.init(address=address, namespace=NAMESPACE, log_to_driver=False, logging_level="ERROR",
                     include_dashboard=False)
        except BaseException as e:  # reported by the caller's thread
            failure.append(e)

    t = threading.Thread(target=init, name="cpggym-ray-init", daemon=True)
    t.start()
    t.join(timeout)
    if t.is_alive():
        raise CpggymError(f"the Ray cluster at {address} did not accept this driver within {timeout:g} s "
                          f"(is it a Ray GCS address, and the same Ray version?)")
    if failure:
        raise CpggymError(f"cannot join the Ray cluster at {address}: {failure[0]}") from failure[0]


class ServerProcess:
    """The body of a server actor: one ``cpggym-server serve`` process on this node.

    The actor exits when its server does, so that Ray restarts both (``max_restarts``).
    """

    def __init__(self, token: str, workers: int, extra_args: Optional[List[str]] = None, startup_timeout: float = 60.0,
                 curve: bool = False):
        import subprocess

        import ray

        from .client import load_server_key
        from .server import find_server, _set_pdeathsig

        self._token = token
        self.node_ip = ray.util.get_node_ip_address()
        self.node_id = ray.get_runtime_context().get_node_id()
        self.restarted = bool(ray.get_runtime_context().was_current_actor_reconstructed)
        self._dir = tempfile.mkdtemp(prefix="cpggym-ray-")
        ready = Path(self._dir) / "ready"
        self._log_path = Path(self._dir) / "server.log"
        log = open(self._log_path, "wb")
        host = f"[{self.node_ip}]" if ":" in self.node_ip else self.node_ip
        server = str(find_server())
        self.server_key: Optional[str] = None
        curve_args: List[str] = []
        if curve:
            # A fresh pair for each start (a restarted actor too): the secret key stays in
            # this node's private temporary folder (mkdtemp: mode 0700, the file 0600).
            keys = Path(self._dir) / "keys"
            made = subprocess.run([server, "keygen", str(keys)], stdin=subprocess.DEVNULL, capture_output=True, text=True)
            if made.returncode != 0:
                raise RuntimeError(f"cpggym-server keygen on {self.node_ip} failed: {made.stderr.strip()}")
            self.server_key = load_server_key(keys / "server.key").decode("ascii")
            curve_args = ["--curve-keys", str(keys)]
        args = [server, "serve", "--bind", f"tcp://{host}:*", "--ready-file", str(ready),
                "--exit-with-parent", str(os.getpid()), "--workers", str(max(1, int(workers)))] + curve_args + list(extra_args or [])
        # The token goes by environment, not argv, which other users of the node can read.
        self.proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                                     env={**os.environ, "CPGGYM_TOKEN": token}, preexec_fn=_set_pdeathsig)
        deadline = time.monotonic() + startup_timeout
        while not ready.exists():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"cpggym-server on {self.node_ip} did not start (exit code {self.proc.poll()}): "
                                   f"{self.log_tail()}")
            time.sleep(0.02)
        self.endpoint = ready.read_text().strip()
        threading.Thread(target=self._watch, name="cpggym-server-watch", daemon=True).start()

    def _watch(self) -> None:
        self.proc.wait()
        # The server is gone: so goes this actor, and Ray starts both again.
        sys.stderr.write(f"cpggym.ray: server {self.endpoint} exited with {self.proc.returncode}: {self.log_tail()}\n")
        # The restarted actor makes a new key pair: this one's secret serves no one now.
        shutil.rmtree(Path(self._dir) / "keys", ignore_errors=True)
        os._exit(1)

    def log_tail(self, n: int = 1000) -> str:
        """The end of the server's log."""
        try:
            return self._log_path.read_bytes()[-n:].decode(errors="replace").strip()
        except OSError:
            return ""

    def info(self) -> Dict[str, Any]:
        """Where the server listens and what it runs on."""
        return {"endpoint": self.endpoint, "server_key": self.server_key, "node_ip": self.node_ip,
                "node_id": self.node_id, "pid": self.proc.pid, "restarted": self.restarted}

    def token(self) -> str:
        """The servers' access token (for drivers of the cluster)."""
        return self._token

    def restart(self) -> None:
        """Kills the server (one that no longer answers): the actor goes with it, and Ray
        starts both again."""
        self.proc.kill()


@dataclass
class Servers:
    """Servers found on a cluster: their endpoints, in actor order, and the token;
    ``server_keys`` has each one's CURVE public key (Z85), None for a plain server."""
    endpoints: List[str]
    token: str
    infos: List[Dict[str, Any]]

    @property
    def server_keys(self) -> List[Optional[str]]:
        """Each server's CURVE public key (Z85), in the order of ``endpoints``."""
        return [i.get("server_key") for i in self.infos]

    @property
    def lines(self) -> List[str]:
        """The endpoints-file lines of the servers (see :func:`endpoint_line`)."""
        return [endpoint_line(i) for i in self.infos]


def endpoint_line(info: Dict[str, Any]) -> str:
    """A server's line in the endpoints file: its endpoint, and ``curve=KEY`` for a CURVE one."""
    key = info.get("server_key")
    return info["endpoint"] + (f" curve={key}" if key else "")


def parse_endpoint_line(line: str, where: str = "an endpoints line") -> Optional[Tuple[str, Optional[str]]]:
    """``(endpoint, server key or None)`` of one endpoints-file line, None for a blank or
    comment line; anything else is a :class:`CpggymError` naming ``where`` and the line.
    The GA's reader (agents/src/remote.rs) takes the same lines."""
    from .client import _z85_key

    fields = []
    for f in line.split():
        if f.startswith("#"):
            break
        fields.append(f)
    if not fields:
        return None
    ep, key = fields[0], None
    if "://" not in ep:
        raise CpggymError(f"{where}: {line.strip()!r}: {ep!r} is not an endpoint (TRANSPORT://ADDRESS)")
    for f in fields[1:]:
        name, eq, value = f.partition("=")
        if name != "curve" or not eq or key is not None:
            raise CpggymError(f"{where}: {line.strip()!r}: {f!r} is not one `curve=KEY` "
                              "(a line is `ENDPOINT [curve=KEY]`, a comment starts with #)")
        key = _z85_key(value, f"{where}: {line.strip()!r}: its curve= key").decode("ascii")
    return ep, key


def read_endpoints(path: Path) -> List[Tuple[str, Optional[str]]]:
    """The ``(endpoint, server key or None)`` of each server an endpoints file lists."""
    out = []
    for n, line in enumerate(Path(path).read_text().splitlines(), 1):
        got = parse_endpoint_line(line, f"{path} line {n}")
        if got is not None:
            out.append(got)
    return out


def _actor_class(cpus: float):
    ray = _ray()
    # max_task_retries: a call made while the actor restarts waits for the new one.
    return ray.remote(num_cpus=cpus, max_restarts=-1, max_task_retries=-1)(ServerProcess)


def start_servers(n: int, token: Optional[str] = None, cpus_per_server: float = 1.0, named: bool = True,
                  timeout: float = 120.0, extra_args: Optional[List[str]] = None,
                  curve: bool = False) -> Tuple[List[Any], Servers]:
    """Starts ``n`` server actors spread over the nodes (call :func:`connect` first) and
    waits for their endpoints. ``named`` names them ``cpggym-server-<i>`` in the cpggym
    namespace, for other drivers; a second named set on one cluster is refused. Each
    server runs ``ceil(cpus_per_server)`` worker threads, the CPUs Ray gives its actor.
    ``curve``: each server makes its own CURVE key pair and serves encrypted links only.
    Returns the actor handles (the servers live as long as they) and the servers."""
    ray = _ray()
    if n < 1:
        raise ValueError("at least one server")
    if named:
        taken = _named_actors()
        if taken:
            raise CpggymError(f"servers are already served on this cluster ({', '.join(taken)} in namespace "
                              f"{NAMESPACE!r}): use `python -m cpggym.ray endpoints`, or stop that serve first")
    token = token or os.environ.get("CPGGYM_TOKEN") or secrets.token_hex(16)
    cls = _actor_class(cpus_per_server)
    workers = max(1, int(-(-cpus_per_server // 1)))
    actors = []
    for i in range(n):
        opts: Dict[str, Any] = {"scheduling_strategy": "SPREAD"}
        if named:
            opts.update(name=f"{NAME_PREFIX}{i}", namespace=NAMESPACE)
        actors.append(cls.options(**opts).remote(token, workers, extra_args, curve=curve))
    try:
        infos = ray.get([a.info.remote() for a in actors], timeout=timeout)
    except ray.exceptions.GetTimeoutError:
        for a in actors:
            ray.kill(a, no_restart=True)
        raise CpggymError(f"{n} cpggym-server actors did not start within {timeout:g} s: the cluster may lack "
                          f"{cpus_per_server:g} free CPUs for each (see `ray status`)") from None
    return actors, Servers([i["endpoint"] for i in infos], token, infos)


def _named_actors() -> List[str]:
    ray = _ray()
    names = [a["name"] if isinstance(a, dict) else a for a in ray.util.list_named_actors(all_namespaces=True)
             if not isinstance(a, dict) or a.get("namespace") == NAMESPACE]
    return sorted((x for x in names if x.startswith(NAME_PREFIX)), key=lambda x: int(x[len(NAME_PREFIX):] or 0))


def current(actors: List[Any], timeout: float = 5.0) -> List[Dict[str, Any]]:
    """The info of each actor that answers within ``timeout`` (a restarting one does not:
    it is left out until its new server is up)."""
    ray = _ray()
    refs = [a.info.remote() for a in actors]
    ready, _ = ray.wait(refs, num_returns=len(refs), timeout=timeout)
    out = []
    for k, r in enumerate(refs):
        if r in ready:
            try:
                out.append({**ray.get(r), "index": k})
            except Exception:  # an actor that died meanwhile
                pass
    return out


def find_servers(timeout: float = 10.0) -> Tuple[List[Any], Servers]:
    """The actors of a running ``serve`` on the cluster joined by :func:`connect`."""
    ray = _ray()
    names = _named_actors()
    if not names:
        raise NoServers(f"no cpggym servers on this Ray cluster (no {NAME_PREFIX}* actors in namespace "
                          f"{NAMESPACE!r}): start them with `python -m cpggym.ray serve --address ADDR --servers N`")
    actors = [ray.get_actor(x, namespace=NAMESPACE) for x in names]
    infos = current(actors, timeout)
    if not infos:
        raise CpggymError(f"none of the {len(names)} cpggym server actors answered within {timeout:g} s")
    token = ray.get(actors[0].token.remote(), timeout=timeout)
    return actors, Servers([i["endpoint"] for i in infos], token, infos)


def check_health(endpoint: str, token: Optional[str], timeout: float = 5.0,
                 server_key: Optional[str] = None) -> Optional[str]:
    """None if the server at ``endpoint`` answers hello within ``timeout`` seconds (over
    CURVE with ``server_key``, its public key), else why not."""
    from .client import Connection

    try:
        Connection(endpoint, timeout=timeout, token=token, hello_timeout=timeout, server_key=server_key).close()
        return None
    except Exception as e:
        return str(e)


def write_endpoints(path: Path, endpoints: List[str]) -> None:
    """Writes the endpoints file atomically (a reader never sees half of it): one line
    per server, as :func:`endpoint_line` makes them."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text("# cpggym-server endpoints, kept by python -m cpggym.ray\n" + "".join(e + "\n" for e in endpoints))
    os.replace(tmp, path)


def write_token(path: Path, token: str) -> None:
    """Writes the token, atomically, to a file only its owner can read."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    os.replace(tmp, path)  # whole or not at all, for a reader polling for it


class HealthWatch:
    """Says hello to every server every ``interval`` seconds, from this driver (so through
    the network the clients use); a server that fails ``failures`` checks in a row (no
    answer within ``timeout``, refused, unreachable) is restarted through its actor. A
    server whose process died needs no check: its actor is already being restarted."""

    def __init__(self, actors: List[Any], token: str, interval: float = 15.0, timeout: float = 10.0, failures: int = 3):
        self.actors, self.token = actors, token
        self.interval, self.timeout, self.failures = interval, timeout, failures
        self.strikes: Dict[str, int] = {}
        self._next = time.monotonic() + interval

    def tick(self, infos: List[Dict[str, Any]]) -> None:
        if self.interval <= 0 or time.monotonic() < self._next:
            return
        self._next = time.monotonic() + self.interval
        from concurrent.futures import ThreadPoolExecutor

        # A CURVE server is greeted with its own key: without it, it drops the handshake.
        with ThreadPoolExecutor(max_workers=max(1, min(16, len(infos)))) as pool:
            whys = list(pool.map(lambda i: check_health(i["endpoint"], self.token, self.timeout, i.get("server_key")),
                                 infos))
        for info, why in zip(infos, whys):
            ep = info["endpoint"]
            if why is None:
                self.strikes.pop(ep, None)
                continue
            self.strikes[ep] = self.strikes.get(ep, 0) + 1
            print(f"cpggym.ray: {ep} failed a health check ({self.strikes[ep]}/{self.failures}): {why}", flush=True)
            if self.strikes[ep] >= self.failures:
                print(f"cpggym.ray: restarting {ep}", flush=True)
                self.strikes.pop(ep)
                self.actors[info["index"]].restart.remote()


def follow(actors: List[Any], path: Optional[Path], interval: float = 1.0, on_change=None,
           stop: Optional[threading.Event] = None, parent: Optional[int] = None,
           health: Optional[HealthWatch] = None) -> None:
    """Keeps the endpoints file current until ``stop`` is set (or the process ``parent``
    is no longer this one's parent): an actor being restarted drops out, and comes back
    with its new endpoint. With ``health``, also checks the servers."""
    last: Optional[List[str]] = None
    while not (stop is not None and stop.is_set()):
        if parent is not None and os.getppid() != parent:
            return
        infos = current(actors, timeout=min(5.0, max(interval, 0.5)))
        if health is not None:
            health.tick(infos)
        # Lines, not endpoints: a server restarted on the same port has another key.
        eps = [endpoint_line(i) for i in infos]
        if eps != last:
            if path is not None:
                write_endpoints(path, eps)
            if on_change is not None:
                on_change(eps, last)
            last = eps
        time.sleep(interval)


def _serve(a: argparse.Namespace) -> int:
    connect(a.address, a.connect_timeout)
    ray = _ray()
    actors, servers = start_servers(a.servers, token=a.token, cpus_per_server=a.cpus_per_server, timeout=a.start_timeout,
                                    curve=a.curve)
    nodes = len({i["node_id"] for i in servers.infos})
    for ep, key in zip(servers.endpoints, servers.server_keys):
        why = check_health(ep, servers.token, a.health_timeout, key)
        if why:
            for x in actors:
                ray.kill(x, no_restart=True)
            raise CpggymError(f"server {ep} started but does not answer from here: {why}")
    how = "CURVE-encrypted, " if a.curve else ""
    print(f"cpggym.ray: {len(actors)} servers on {nodes} node(s) of {a.address}, {how}healthy:", flush=True)
    for line in servers.lines:
        print(line, flush=True)
    if a.token_file:
        write_token(Path(a.token_file), servers.token)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())

    def changed(eps: List[str], last: Optional[List[str]]) -> None:
        if last is not None:
            print(f"cpggym.ray: servers now {' '.join(eps) or '(none: restarting)'}", flush=True)

    try:
        follow(actors, Path(a.endpoints_file) if a.endpoints_file else None, a.interval, changed, stop,
               health=HealthWatch(actors, servers.token, a.health_interval, a.health_timeout, a.health_failures))
    except KeyboardInterrupt:
        pass
    for x in actors:
        ray.kill(x, no_restart=True)
    print("cpggym.ray: servers stopped", flush=True)
    return 0


def _endpoints(a: argparse.Namespace) -> int:
    connect(a.address, a.connect_timeout)
    actors, servers = find_servers()
    if a.token_file:
        write_token(Path(a.token_file), servers.token)
    if a.endpoints_file:
        write_endpoints(Path(a.endpoints_file), servers.lines)
    for line in servers.lines:
        print(line, flush=True)
    if a.watch:
        try:
            follow(actors, Path(a.endpoints_file) if a.endpoints_file else None, a.interval,
                   parent=os.getppid() if a.exit_with_parent else None)
        except KeyboardInterrupt:
            pass
    return 0


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m cpggym.ray", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("serve", help="start N servers on the cluster and keep them until interrupted")
    e = sub.add_parser("endpoints", help="print the endpoints of a running serve")
    for q in (s, e):
        q.add_argument("--address", required=True, help="the Ray cluster: its GCS HOST:PORT (as `ray start --head` prints), or auto")
        q.add_argument("--endpoints-file", help="keep the endpoints in this file, one a line (`ENDPOINT [curve=KEY]`)")
        q.add_argument("--token-file", help="write the servers' access token to this file (mode 600)")
        q.add_argument("--connect-timeout", type=float, default=30.0, help="seconds to wait for the cluster")
        q.add_argument("--interval", type=float, default=1.0, help="seconds between looks at the actors")
    s.add_argument("--servers", type=int, required=True)
    s.add_argument("--cpus-per-server", type=float, default=1.0,
                   help="CPUs Ray reserves for each server, and its worker threads (default 1)")
    s.add_argument("--token", default=None, help="access token (default $CPGGYM_TOKEN, else a random one)")
    s.add_argument("--curve", action="store_true",
                   help="encrypt every link with CURVE: each server makes its own key pair on its node, and the "
                        "endpoints carry the public keys (`ENDPOINT curve=KEY`)")
    s.add_argument("--start-timeout", type=float, default=120.0)
    s.add_argument("--health-timeout", type=float, default=10.0, help="seconds a server has to answer hello")
    s.add_argument("--health-interval", type=float, default=15.0, help="seconds between health checks (0: none)")
    s.add_argument("--health-failures", type=int, default=3, help="failed checks in a row that restart a server")
    e.add_argument("--watch", action="store_true", help="keep --endpoints-file current until interrupted")
    e.add_argument("--exit-with-parent", action="store_true", help="with --watch: stop when the parent process does")
    a = p.parse_args(argv)
    try:
        return _serve(a) if a.cmd == "serve" else _endpoints(a)
    except CpggymError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    # Through the package module, so that Ray pickles the actor class by reference.
    from cpggym.ray import main as _main

    sys.exit(_main())
