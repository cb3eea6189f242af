"""The Gymnasium environment: a cpggym-server env seen through a :class:`gymnasium.Env`."""
from __future__ import annotations

import os
import sys
import time
from typing import Any, Dict, List, Optional, Tuple

import gymnasium as gym
import numpy as np
import zmq

from .client import FIRST_SPIN, Connection, PipeConnection, f32_bin, from_f32_bin, next_spin
from .server import EmbeddedServer, ThreadPin, pin_cpu_for

ENV_IDS = {"gait": "cpggym/BioloidGait-v0", "cpg": "cpggym/BioloidCPG-v0"}


def box_from_spec(spec: Dict[str, Any]) -> gym.spaces.Box:
    """A float32 Box from the server's space description."""
    low, high = from_f32_bin(spec["low"]), from_f32_bin(spec["high"])
    return gym.spaces.Box(low=low, high=high, shape=tuple(spec["shape"]), dtype=np.float32)


def decode_info(info: Optional[Dict[str, Any]]) -> Dict[str, Any]:
    """The server's step info as a plain dict (``fitness`` is None until episode end)."""
    return dict(info or {})


TRANSPORTS = ("auto", "pipe", "zmq")

# "human": the env is shown live in the server's browser view (``serve --viewer``),
# whose URL the env announces; nothing is drawn in this process.
RENDER_MODES = ["rgb_array", "human"]
# The vector env draws frames only: its envs are each in the live view already.
VEC_RENDER_MODES = ["rgb_array"]


def check_render_mode(render_mode: Optional[str], modes: List[str] = RENDER_MODES) -> None:
    """Refuses a render mode the envs do not offer, naming the ones they do."""
    if render_mode is None or render_mode in modes:
        return
    if render_mode == "human":
        raise ValueError("render_mode='human' is the live view of single envs (cpggym.BioloidCPGEnv); a vector env "
                         f"renders {modes}: open the server's live view (cpggym-server serve --viewer) to watch its envs")
    raise ValueError(f"unknown render_mode {render_mode!r}: cpggym envs render {modes} or None")


def render_fps(mode: str, dt: float) -> int:
    """Frames a second of a video of one frame a step: a cpg-mode step is one control
    period, so it plays in real time; a gait-mode step is a whole episode, one a second."""
    return max(1, round(1.0 / dt)) if mode == "cpg" else 1


def frame_from_reply(r: Dict[str, Any]) -> np.ndarray:
    """The H×W×3 uint8 frame of a ``render`` reply."""
    return np.frombuffer(r["frame"], dtype=np.uint8).reshape(tuple(r["shape"]))


def open_server(endpoint: Optional[str], timeout: float, server_path: Optional[str], token: Optional[str],
                pin: Any = None, transport: str = "auto", viewer: bool = False, server_key: Any = None,
                client_key: Any = None):
    """A connection to `endpoint`, or to a private embedded server when it is None.

    An embedded server's I/O thread and the calling thread share one CPU (``pin``, see
    :func:`cpggym.server.pin_cpu_for`) until the connection closes. ``transport`` says
    how this client talks to an embedded server: ``"pipe"`` (its owner pipe),
    ``"zmq"`` (its ipc:// socket), or ``"auto"``: the pipe when pinned, since a pipe
    between threads on one CPU is the fastest link; ZeroMQ otherwise. Other clients
    reach an embedded server at its ``endpoint`` over ZeroMQ either way. ``server_key``
    (with an ``endpoint`` only) is the server's CURVE public key: see
    :class:`~cpggym.client.Connection`, as is ``client_key``.
    """
    if transport not in TRANSPORTS:
        raise ValueError(f"transport must be one of {TRANSPORTS}, got {transport!r}")
    if endpoint is not None and transport == "pipe":
        raise ValueError("transport='pipe' is for a private server: it cannot be used with an endpoint")
    if (server_key is not None or client_key is not None) and endpoint is None:
        raise ValueError("server_key is the CURVE key of a running server: it needs an endpoint (a private server "
                         "is on this machine and needs none)")
    if transport == "pipe" and os.name != "posix":
        raise ValueError("transport='pipe' needs a POSIX system (the server inherits the pipes); use 'zmq'")
    server = None
    cpu = None
    if endpoint is None:
        cpu = pin_cpu_for(pin)
        use_pipe = transport == "pipe" or (transport == "auto" and cpu is not None)
        server = EmbeddedServer(server_path=server_path, pin_cpu=cpu, owner_pipe=use_pipe,
                                extra_args=["--viewer", "127.0.0.1:0"] if viewer else None)
        endpoint = server.endpoint
    thread_pin = None
    try:
        if cpu is not None:
            # After the server started (a child inherits its parent's pin whole), and
            # before a context, whose I/O thread inherits it.
            thread_pin = ThreadPin(cpu)
        if server is not None and server.pipe_fds is not None:
            r, w = server.take_pipe()
            conn = PipeConnection(endpoint, r, w, timeout=timeout, token=token, alive=server.dead, pin=thread_pin)
        elif thread_pin is not None:
            conn = Connection(endpoint, timeout=timeout, token=token, alive=server.dead, context=zmq.Context(), pin=thread_pin)
        else:
            conn = Connection(endpoint, timeout=timeout, token=token, alive=server.dead if server else None,
                              server_key=server_key, client_key=client_key)
    except Exception:
        if thread_pin is not None:
            thread_pin.release()
        if server is not None:
            server.stop()
        raise
    return server, conn


class CpggymEnv(gym.Env):
    """A Bioloid CPG environment served by cpggym-server.

    ``mode`` is ``"gait"`` (one step runs a whole episode from a genome) or ``"cpg"``
    (one step is one control period of oscillator modulation). Other keyword arguments
    are the environment's config keys, e.g. ``dof``, ``support``, ``fitness``,
    ``genome``, ``input_model``, ``tonic``, ``episode_seconds``, ``control_hz``,
    ``servo``, ``friction``, or ``preset``. ``endpoint`` connects to a running server
    (``server_key``: its CURVE public key, the Z85 text or the path of the ``server.key``
    of ``cpggym-server keygen``, for a server run with ``--curve-keys``; ``client_key``:
    this client's ``NAME.key_secret``, for one that also has ``--curve-clients``);
    without it a private one is started and stopped on :meth:`close`, and (Linux) this
    thread shares one CPU with that server's I/O thread while the env is open: ``pin``
    is None (auto, ``CPGGYM_PIN=0`` disables), False, or a CPU number. ``transport``
    (``"auto"``, ``"pipe"`` or ``"zmq"``) is how this env talks to its private server:
    see :func:`open_server`. ``render_mode="rgb_array"`` makes :meth:`render` return the
    current state as an H×W×3 uint8 frame drawn by the server (``render_size`` =
    (width, height), default 480×360); nothing is drawn unless :meth:`render` is called.
    ``render_mode="human"`` shows the env live in the server's browser view: a private
    server is started with one on a free loopback port, a running server must have been
    started with ``--viewer``; the page's URL is :attr:`viewer_url`, printed to stderr
    once. :meth:`snapshot` is the state as that view draws it (see :mod:`cpggym.viewer`).
    """

    metadata = {"render_modes": RENDER_MODES, "render_fps": 40}

    def __init__(self, mode: str = "cpg", endpoint: Optional[str] = None, timeout: float = 120.0,
                 server_path: Optional[str] = None, token: Optional[str] = None, render_mode: Optional[str] = None,
                 pin: Any = None, transport: str = "auto", render_size: Tuple[int, int] = (480, 360),
                 server_key: Any = None, client_key: Any = None, **kwargs: Any):
        if mode not in ENV_IDS:
            raise ValueError(f"mode must be one of {sorted(ENV_IDS)}, got {mode!r}")
        check_render_mode(render_mode)
        self.render_mode = render_mode
        self.render_size = (int(render_size[0]), int(render_size[1]))
        self._server, self._conn = open_server(endpoint, timeout, server_path, token, pin, transport,
                                               viewer=render_mode == "human", server_key=server_key,
                                               client_key=client_key)
        self.endpoint = self._conn.endpoint
        self.viewer_url: Optional[str] = None
        if render_mode == "human" and not (self._conn.server_info or {}).get("viewer"):
            self._shutdown()
            raise ValueError(f"render_mode='human' shows the env in the server's live view, and the server at "
                             f"{endpoint} has none: start it with `cpggym-server serve --viewer 127.0.0.1:8080`")
        try:
            spec = self._conn.request({"cmd": "make", "env_id": ENV_IDS[mode], "kwargs": kwargs})
        except Exception:
            self._shutdown()
            raise
        self._handle = spec["env"]
        if render_mode == "human":
            self.viewer_url = f"{self._conn.server_info['viewer']}?env={self._handle}"
            print(f"cpggym: env {self._handle} is live at {self.viewer_url}", file=sys.stderr, flush=True)
        self.mode = spec["mode"]
        self.dt = float(spec["dt"])
        self.joint_names = list(spec["joint_names"])
        self.action_names = list(spec["action_names"])
        self.observation_names = list(spec["observation_names"])
        self.config_toml = spec["config"]
        self.observation_space = box_from_spec(spec["observation_space"])
        self.action_space = box_from_spec(spec["action_space"])
        self._n_act = int(np.prod(self.action_space.shape))
        self.metadata = {**type(self).metadata, "render_fps": render_fps(self.mode, self.dt)}
        # Spin for cpg-mode replies (see cpggym.client.next_spin) unless this thread
        # shares the server's CPU. A gait-mode step is a whole episode: sleep.
        self._spin = FIRST_SPIN if self.mode == "cpg" and self._conn.pin is None else 0.0

    def reset(self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None
              ) -> Tuple[np.ndarray, Dict[str, Any]]:
        super().reset(seed=seed)
        r = self._conn.request({"cmd": "reset", "env": self._handle, "seed": seed, "options": options or None})
        # info["world"]: the episode's physical parameters, randomised ones as drawn.
        return from_f32_bin(r["obs"]), dict(r.get("info") or {})

    def step(self, action) -> Tuple[np.ndarray, float, bool, bool, Dict[str, Any]]:
        a = np.asarray(action, dtype=np.float32).reshape(-1)
        if a.size != self._n_act:
            raise ValueError(f"action has {a.size} elements, the action space {self.action_space.shape}")
        t0 = time.perf_counter()
        r = self._conn.request({"cmd": "step", "env": self._handle, "action": f32_bin(a), "dtype": "float32"},
                               spin=self._spin)
        if self._spin > 0:
            self._spin = next_spin(time.perf_counter() - t0)
        return from_f32_bin(r["obs"]), float(r["reward"]), bool(r["terminated"]), bool(r["truncated"]), decode_info(r["info"])

    def render(self) -> Optional[np.ndarray]:
        """The current state as an H×W×3 uint8 frame with ``render_mode="rgb_array"``;
        None without a render mode, as Gymnasium has it, and with ``"human"``, whose
        frames the live view at :attr:`viewer_url` shows by itself."""
        if self.render_mode is None or self.render_mode == "human":
            return None
        w, h = self.render_size
        return frame_from_reply(self._conn.request({"cmd": "render", "env": self._handle, "width": w, "height": h}))

    def snapshot(self, scene: bool = False) -> Dict[str, Any]:
        """The current state as the browser views draw it (``{"snapshot": …, "scene": …}``:
        link poses, sole contacts, CPG outputs, support bars; the scene, the links'
        boxes, only if ``scene``). :class:`cpggym.viewer.EpisodeRecorder` records an
        episode of them for a replay page."""
        r = self._conn.request({"cmd": "snapshot", "env": self._handle, "scene": bool(scene)})
        return {"snapshot": r["snapshot"], "scene": r.get("scene")}

    def _shutdown(self) -> None:
        if getattr(self, "_conn", None) is not None:
            self._conn.close()
            self._conn = None
        if getattr(self, "_server", None) is not None:
            self._server.stop()
            self._server = None

    def close(self) -> None:
        if getattr(self, "_conn", None) is not None and getattr(self, "_handle", None) is not None:
            try:
                self._conn.request({"cmd": "close", "env": self._handle}, timeout=5.0)
            except Exception:
                pass
            self._handle = None
        self._shutdown()

    def __del__(self):
        try:
            self._shutdown()
        except Exception:
            pass


class BioloidGaitEnv(CpggymEnv):
    """``cpggym/BioloidGait-v0``: the action is a whole genome; one step is one episode."""

    def __init__(self, **kwargs: Any):
        super().__init__(mode="gait", **kwargs)


class BioloidCPGEnv(CpggymEnv):
    """``cpggym/BioloidCPG-v0``: the action modulates each oscillator every control period."""

    def __init__(self, **kwargs: Any):
        super().__init__(mode="cpg", **kwargs)
