"""Vectorised envs: N server-side envs stepped in one ``step_many`` round trip.

Autoreset: the server resets a finished env within the same ``step_many`` call
(Gymnasium's SAME_STEP mode). The returned observation is then the new episode's first,
and the finished episode's last observation travels separately: SB3's
``infos[i]["terminal_observation"]``, Gymnasium's ``infos["final_obs"]``.
"""
from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence, Tuple

import gymnasium as gym
import numpy as np

from .client import f32_bin, from_f32_bin
from .env import (ENV_IDS, VEC_RENDER_MODES, box_from_spec, check_render_mode, decode_info, frame_from_reply, open_server,
                  render_fps)
from .errors import ServerError


class _Batch:
    """The shared part: one connection, N env handles, batched step and reset."""

    def __init__(self, mode: str, num_envs: int, endpoint: Optional[str], timeout: float,
                 server_path: Optional[str], token: Optional[str], kwargs: Dict[str, Any], pin: Any = None,
                 transport: str = "auto", render_mode: Optional[str] = None, render_size: Tuple[int, int] = (480, 360),
                 server_key: Any = None, client_key: Any = None):
        if num_envs < 1:
            raise ValueError("num_envs must be at least 1")
        check_render_mode(render_mode, VEC_RENDER_MODES)
        self.render_mode = render_mode
        self.render_size = (int(render_size[0]), int(render_size[1]))
        self.server, self.conn = open_server(endpoint, timeout, server_path, token, pin, transport,
                                             server_key=server_key, client_key=client_key)
        try:
            specs = [self.conn.request({"cmd": "make", "env_id": ENV_IDS[mode], "kwargs": kwargs}) for _ in range(num_envs)]
        except Exception:
            self.shutdown()
            raise
        self.handles = [s["env"] for s in specs]
        self.observation_space = box_from_spec(specs[0]["observation_space"])
        self.action_space = box_from_spec(specs[0]["action_space"])
        self.dt = float(specs[0]["dt"])

    def reset(self, seeds: Sequence[Optional[int]]) -> Tuple[np.ndarray, List[Dict[str, Any]]]:
        """The first observations, and each env's reset info (``world``: its episode's
        physical parameters)."""
        replies = [self.conn.request({"cmd": "reset", "env": h, "seed": s}) for h, s in zip(self.handles, seeds)]
        return np.stack([from_f32_bin(r["obs"]) for r in replies]), [dict(r.get("info") or {}) for r in replies]

    def step_msg(self, actions: np.ndarray) -> Dict[str, Any]:
        """The ``step_many`` request of one step of every env."""
        a = np.asarray(actions, dtype=np.float32).reshape(len(self.handles), -1)
        return {"cmd": "step_many", "envs": self.handles, "actions": [f32_bin(x) for x in a], "dtype": "float32",
                "autoreset": True}

    def step(self, actions: np.ndarray) -> List[Dict[str, Any]]:
        return self.conn.request(self.step_msg(actions))["results"]

    def frames(self) -> List[np.ndarray]:
        """Each env's current state as an H×W×3 uint8 frame, in order."""
        w, h = self.render_size
        return [frame_from_reply(self.conn.request({"cmd": "render", "env": e, "width": w, "height": h})) for e in self.handles]

    def shutdown(self) -> None:
        if self.conn is not None:
            for h in getattr(self, "handles", []):
                try:
                    self.conn.request({"cmd": "close", "env": h}, timeout=5.0)
                except Exception:
                    break
            self.conn.close()
            self.conn = None
        if self.server is not None:
            self.server.stop()
            self.server = None


class _Fleet:
    """Envs spread over several servers (say, the nodes of a cluster), one :class:`_Batch`
    each: a step sends every server its share, then collects the replies, so that the
    servers simulate at once. Env i is on one server for good, in blocks: the first
    ``ceil(N / S)`` envs on the first server, and so on. What an env returns depends only
    on its seeds and actions, not on its server, so the numbers are those of one server."""

    def __init__(self, mode: str, num_envs: int, endpoints: Sequence[str], timeout: float, server_path: Optional[str],
                 token: Optional[str], kwargs: Dict[str, Any], render_mode: Optional[str], render_size: Tuple[int, int],
                 server_key: Any = None, client_key: Any = None):
        s = len(endpoints)
        if num_envs < s:
            raise ValueError(f"{num_envs} envs over {s} servers: give each server at least one env")
        counts = [num_envs // s + (k < num_envs % s) for k in range(s)]
        keys = _per_server(server_key, endpoints)
        self.batches: List[_Batch] = []
        try:
            for ep, n, key in zip(endpoints, counts, keys):
                self.batches.append(_Batch(mode, n, ep, timeout, server_path, token, kwargs, render_mode=render_mode,
                                           render_size=render_size, server_key=key, client_key=client_key if key else None))
        except Exception:
            self.shutdown()
            raise
        first = self.batches[0]
        for b in self.batches[1:]:
            if b.observation_space != first.observation_space or b.action_space != first.action_space:
                raise ValueError(f"{b.conn.endpoint} makes envs with other spaces than {first.conn.endpoint}: "
                                 "a different server version?")
        self.observation_space, self.action_space, self.dt = first.observation_space, first.action_space, first.dt
        self.render_mode = render_mode
        self.endpoint = ",".join(endpoints)
        self.handles = [h for b in self.batches for h in b.handles]

    def _split(self, xs: Sequence[Any]):
        i = 0
        for b in self.batches:
            yield b, xs[i:i + len(b.handles)]
            i += len(b.handles)

    def reset(self, seeds: Sequence[Optional[int]]) -> Tuple[np.ndarray, List[Dict[str, Any]]]:
        obs, infos = [], []
        for b, part in self._split(list(seeds)):
            o, inf = b.reset(part)
            obs.append(o)
            infos += inf
        return np.concatenate(obs), infos

    def step(self, actions: np.ndarray) -> List[Dict[str, Any]]:
        a = np.asarray(actions, dtype=np.float32).reshape(len(self.handles), -1)
        sent = []
        for b, part in self._split(a):
            msg = b.step_msg(part)
            b.conn.send_request(msg)
            sent.append((b, msg))
        results: List[Dict[str, Any]] = []
        for b, msg in sent:
            results += b.conn.wait_reply(msg)["results"]
        return results

    def frames(self) -> List[np.ndarray]:
        return [f for b in self.batches for f in b.frames()]

    def shutdown(self) -> None:
        for b in self.batches:
            b.shutdown()
        self.batches = []


def _per_server(server_key: Any, endpoints: Sequence[str]) -> List[Any]:
    """``server_key`` for each of ``endpoints``: one key (or None) for all, or a list or
    tuple of one a server (None for a plain one), as the servers of a CURVE Ray cluster
    have."""
    if isinstance(server_key, (list, tuple)):
        if len(server_key) != len(endpoints):
            raise ValueError(f"{len(server_key)} server keys for {len(endpoints)} endpoints: give one a server")
        return list(server_key)
    return [server_key] * len(endpoints)


def _open(mode: str, num_envs: int, endpoint: Any, timeout: float, server_path: Optional[str], token: Optional[str],
          kwargs: Dict[str, Any], pin: Any, transport: str, render_mode: Optional[str], render_size: Tuple[int, int],
          server_key: Any = None, client_key: Any = None):
    """One server's batch, or, for a list of endpoints, a fleet over them (``server_key``:
    their CURVE public key, one for all of them, or a list of one a server)."""
    if endpoint is not None and not isinstance(endpoint, str):
        eps = list(endpoint)
        if not eps:
            raise ValueError("an empty list of endpoints")
        if len(eps) > 1:
            check_render_mode(render_mode, VEC_RENDER_MODES)
            return _Fleet(mode, num_envs, eps, timeout, server_path, token, kwargs, render_mode, render_size, server_key,
                          client_key)
        endpoint = eps[0]
        server_key = _per_server(server_key, eps)[0]
    b = _Batch(mode, num_envs, endpoint, timeout, server_path, token, kwargs, pin, transport, render_mode, render_size,
               server_key, client_key)
    b.endpoint = b.conn.endpoint
    return b


def _results(results: List[Dict[str, Any]], endpoint: str):
    for res in results:
        if not res.get("ok", True):
            # Typed, like a refused request: a caller can tell, say, a spent
            # simulated-time budget (`budget_exhausted`) from a failure.
            err = res.get("error", {})
            raise ServerError(err.get("code", "unknown"), f"step_many: {err.get('message')}", endpoint)
    obs = np.stack([from_f32_bin(r["obs"]) for r in results])
    rew = np.array([r["reward"] for r in results], dtype=np.float32)
    term = np.array([r["terminated"] for r in results], dtype=bool)
    trunc = np.array([r["truncated"] for r in results], dtype=bool)
    return obs, rew, term, trunc


try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    class CpggymVecEnv(VecEnv):
        """An SB3 VecEnv over ``num_envs`` server-side envs of one id and config.

        ``endpoint`` may be a list: the envs are then spread over those servers and
        stepped on all of them at once (see ``_Fleet``); ``server_key`` may then be a
        list too, each server's CURVE public key (None for a plain one)."""

        def __init__(self, env_id: str = "cpggym/BioloidCPG-v0", num_envs: int = 4, endpoint: Optional[str] = None,
                     timeout: float = 120.0, server_path: Optional[str] = None, token: Optional[str] = None,
                     pin: Any = None, transport: str = "auto", render_mode: Optional[str] = None,
                     render_size: Tuple[int, int] = (480, 360), server_key: Any = None, client_key: Any = None, **kwargs: Any):
            mode = {v: k for k, v in ENV_IDS.items()}.get(env_id)
            if mode is None:
                raise ValueError(f"unknown env id {env_id!r} (known: {sorted(ENV_IDS.values())})")
            self._b = _open(mode, num_envs, endpoint, timeout, server_path, token, kwargs, pin, transport,
                            render_mode, render_size, server_key, client_key)
            self.endpoint = self._b.endpoint
            super().__init__(num_envs, self._b.observation_space, self._b.action_space)
            self._actions = None

        def reset(self):
            seeds = list(self._seeds) if self._seeds else [None] * self.num_envs
            obs, self.reset_infos = self._b.reset(seeds)
            self._reset_seeds()
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = actions

        def step_wait(self):
            results = self._b.step(self._actions)
            obs, rew, term, trunc = _results(results, self.endpoint)
            infos = []
            for i, r in enumerate(results):
                info = decode_info(r["info"])
                if term[i] or trunc[i]:
                    info["terminal_observation"] = from_f32_bin(r["final_obs"])
                    info["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
                infos.append(info)
            return obs, rew, term | trunc, infos

        def close(self) -> None:
            self._b.shutdown()

        def get_images(self) -> Sequence[Optional[np.ndarray]]:
            if self._b.render_mode != "rgb_array":
                return [None for _ in range(self.num_envs)]
            return self._b.frames()

        def get_attr(self, attr_name: str, indices=None) -> List[Any]:
            return [getattr(self._b, attr_name) for _ in self._get_indices(indices)]

        def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
            raise AttributeError("cpggym server-side envs have no settable attributes")

        def env_method(self, method_name: str, *args, indices=None, **kwargs) -> List[Any]:
            raise AttributeError(f"cpggym server-side envs have no method {method_name!r}")

        def env_is_wrapped(self, wrapper_class, indices=None) -> List[bool]:
            return [False for _ in self._get_indices(indices)]

except ImportError:  # stable-baselines3 is the optional [sb3] extra
    CpggymVecEnv = None  # type: ignore[assignment,misc]


class CpggymVectorEnv(gym.vector.VectorEnv):
    """A Gymnasium VectorEnv (SAME_STEP autoreset) over server-side envs."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}

    def __init__(self, mode: str = "cpg", num_envs: int = 4, endpoint: Optional[str] = None, timeout: float = 120.0,
                 server_path: Optional[str] = None, token: Optional[str] = None, pin: Any = None,
                 transport: str = "auto", render_mode: Optional[str] = None, render_size: Tuple[int, int] = (480, 360),
                 server_key: Any = None, client_key: Any = None, **kwargs: Any):
        self._b = _open(mode, num_envs, endpoint, timeout, server_path, token, kwargs, pin, transport,
                        render_mode, render_size, server_key, client_key)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_modes": VEC_RENDER_MODES, "render_fps": render_fps(mode, self._b.dt)}
        self.num_envs = num_envs
        self.single_observation_space = self._b.observation_space
        self.single_action_space = self._b.action_space
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)

    def reset(self, *, seed=None, options=None):
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
        return self._b.reset(seeds)[0], {}

    def step(self, actions):
        results = self._b.step(actions)
        obs, rew, term, trunc = _results(results, self._b.endpoint)
        done = term | trunc
        infos: Dict[str, Any] = {}
        if done.any():
            infos["final_obs"] = np.array([from_f32_bin(r["final_obs"]) if d else None for r, d in zip(results, done)],
                                          dtype=object)
            infos["_final_obs"] = done.copy()
            infos["final_info"] = [decode_info(r["info"]) if d else {} for r, d in zip(results, done)]
            infos["_final_info"] = done.copy()
        infos["fitness"] = np.array([r["info"].get("fitness") if r["info"].get("fitness") is not None else np.nan
                                     for r in results], dtype=np.float64)
        infos["_fitness"] = done.copy()
        return obs, rew.astype(np.float64), term, trunc, infos

    def render(self) -> Optional[Tuple[np.ndarray, ...]]:
        """Each env's current state as an H×W×3 uint8 frame, with ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            return None
        return tuple(self._b.frames())

    def close_extras(self, **kwargs):
        self._b.shutdown()


def make_gait_vector(num_envs: int = 4, **kwargs: Any) -> CpggymVectorEnv:
    """Vector entry point of ``cpggym/BioloidGait-v0``."""
    return CpggymVectorEnv(mode="gait", num_envs=num_envs, **kwargs)


def make_cpg_vector(num_envs: int = 4, **kwargs: Any) -> CpggymVectorEnv:
    """Vector entry point of ``cpggym/BioloidCPG-v0``."""
    return CpggymVectorEnv(mode="cpg", num_envs=num_envs, **kwargs)
