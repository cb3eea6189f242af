"""Train an agent against cpggym-server and evaluate it on the env's own fitness.

    python -m cpggym.train ppo --env cpggym/BioloidCPG-v0 --timesteps 20000 --n-envs 4 \\
        --kwargs '{"dof": 8, "support": "arm"}' --out runs/ppo-arm

On a Ray cluster (``pip install 'cpggym[ray]'``):

    python -m cpggym.train ppo --ray HEAD:6379 --n-envs 8 --out runs/ppo-ray

The envs are then spread over cpggym-servers on the cluster's nodes: those of a running
``python -m cpggym.ray serve``, or, if none runs, one server per node started for this
run (``--ray-servers N`` to choose; ``--ray-curve`` to encrypt their links). Servers with
CURVE keys (``serve --curve``) are reached over CURVE, each with its own key. Every step
goes to all servers at once. This is SB3 over remote servers, not RLlib, on purpose:
PPO here has one learner and a small policy, and its time goes to the physics, so what
a cluster should spread is the physics, which lives in the servers, not the learner;
and the run stays the same PPO code, hyperparameters and numbers as on one machine (an
env's transitions depend on its seeds and actions only, not on the server it runs on),
where RLlib would be a second PPO implementation, with its own defaults, to compare
against the first.

Writes TensorBoard logs (``OUT/tb``), the model (``OUT/model.zip``), the run's
settings (``OUT/config.json``) and the evaluation (``OUT/result.json``): the mean
episode fitness under the env's configured fitness function, the number GA runs report
too, so the two compare on one scale.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any, Dict, Optional

from .errors import CpggymError


@dataclasses.dataclass
class PPOConfig:
    """Hyperparameters and run settings of a PPO run (CleanRL style: one typed config)."""
    env: str = "cpggym/BioloidCPG-v0"
    kwargs: Dict[str, Any] = dataclasses.field(default_factory=lambda: {"dof": 8, "support": "arm"})
    timesteps: int = 20_000
    n_envs: int = 4
    n_steps: int = 256
    batch_size: int = 256
    learning_rate: float = 3e-4
    gamma: float = 0.99
    seed: int = 0
    eval_episodes: int = 3
    endpoint: Optional[str] = None
    ray: Optional[str] = None
    ray_servers: int = 0
    ray_curve: bool = False
    out: str = "runs/ppo"
    progress: bool = True


def evaluate(model, cfg: PPOConfig, endpoint: Optional[str] = None, token: Optional[str] = None,
             server_key: Optional[str] = None) -> Dict[str, Any]:
    """Runs deterministic episodes on a fresh env (on ``endpoint``, default
    ``cfg.endpoint``; over CURVE with ``server_key``); returns fitness and return
    statistics."""
    import gymnasium as gym
    import numpy as np

    endpoint = endpoint if endpoint is not None else cfg.endpoint
    env = gym.make(cfg.env, endpoint=endpoint, token=token, server_key=server_key, **cfg.kwargs)
    fitness, returns, lengths, falls = [], [], [], 0
    try:
        for ep in range(cfg.eval_episodes):
            obs, _ = env.reset(seed=10_000 + ep)
            done, total, n, info = False, 0.0, 0, {}
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, r, term, trunc, info = env.step(action)
                total += r
                n += 1
                done = term or trunc
            fitness.append(info.get("fitness"))
            returns.append(total)
            lengths.append(n)
            falls += bool(info.get("fell"))
    finally:
        env.close()
    f = np.array([x for x in fitness if x is not None], dtype=float)
    return {"fitness_name": info.get("fitness_name"), "fitness_mean": float(f.mean()) if f.size else None,
            "fitness": fitness, "return_mean": float(np.mean(returns)), "episode_steps": lengths, "falls": falls}


def train_ppo(cfg: PPOConfig) -> Dict[str, Any]:
    """Trains SB3 PPO on a CpggymVecEnv, saves it, evaluates it and returns the summary."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    endpoint: Any = cfg.endpoint
    token = None
    keys: Optional[list] = None
    owned: list = []  # server actors this run started, stopped at its end
    settings = dataclasses.asdict(cfg)
    if cfg.ray is not None:
        endpoint, token, keys, owned = ray_servers(cfg)
        settings["ray_endpoints"] = endpoint
        # Public keys: no secret, and they say which links were encrypted.
        settings["ray_server_keys"] = keys
    (out / "config.json").write_text(json.dumps(settings, indent=2))
    try:
        return _train(cfg, out, endpoint, token, keys)
    finally:
        if owned:
            import ray

            for a in owned:
                ray.kill(a, no_restart=True)


def ray_servers(cfg: PPOConfig):
    """The endpoints, token and CURVE public keys (None for a plain server) of servers on
    the Ray cluster ``cfg.ray``, and the actors started for this run (none when it uses a
    running ``cpggym.ray serve``)."""
    from . import ray as cr

    cr.connect(cfg.ray)
    if cfg.ray_servers == 0:
        try:
            _, found = cr.find_servers()
            # More servers than envs: the first ones (each env is on one server for good).
            return found.endpoints[:cfg.n_envs], found.token, found.server_keys[:cfg.n_envs], []
        except cr.NoServers:
            pass
    import ray

    n = cfg.ray_servers or max(1, sum(1 for node in ray.nodes() if node.get("Alive")))
    n = min(n, cfg.n_envs)
    actors, started = cr.start_servers(n, named=False, curve=cfg.ray_curve)
    return started.endpoints, started.token, started.server_keys, actors


def _train(cfg: PPOConfig, out: Path, endpoint: Any, token: Optional[str], keys: Optional[list] = None) -> Dict[str, Any]:
    import torch
    from stable_baselines3 import PPO

    from .vec import CpggymVecEnv

    # One torch thread: measured faster than two on a 2-core machine that also runs the
    # server's physics.
    torch.set_num_threads(1)
    venv = CpggymVecEnv(cfg.env, num_envs=cfg.n_envs, endpoint=endpoint, token=token, server_key=keys, **cfg.kwargs)
    try:
        venv.seed(cfg.seed)
        model = PPO("MlpPolicy", venv, n_steps=cfg.n_steps, batch_size=cfg.batch_size, learning_rate=cfg.learning_rate,
                    gamma=cfg.gamma, seed=cfg.seed, tensorboard_log=str(out / "tb"), verbose=0, device="cpu")
        t0 = time.perf_counter()
        model.learn(total_timesteps=cfg.timesteps, progress_bar=cfg.progress and sys.stderr.isatty(), tb_log_name="ppo")
        wall = time.perf_counter() - t0
        model.save(out / "model.zip")
    finally:
        venv.close()
    result = {"algorithm": "ppo", "env": cfg.env, "kwargs": cfg.kwargs, "timesteps": cfg.timesteps,
              "train_seconds": wall, "steps_per_second": cfg.timesteps / wall,
              "evaluation": evaluate(model, cfg, endpoint[0] if isinstance(endpoint, list) else endpoint, token,
                                     keys[0] if keys else None)}
    (out / "result.json").write_text(json.dumps(result, indent=2))
    return result


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m cpggym.train", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="algo", required=True)
    ppo = sub.add_parser("ppo", help="stable-baselines3 PPO")
    d = PPOConfig()
    ppo.add_argument("--env", default=d.env)
    ppo.add_argument("--kwargs", default=json.dumps(d.kwargs), help="env kwargs as JSON")
    for name in ("timesteps", "n_envs", "n_steps", "batch_size", "seed", "eval_episodes"):
        ppo.add_argument("--" + name.replace("_", "-"), type=int, default=getattr(d, name))
    ppo.add_argument("--learning-rate", type=float, default=d.learning_rate)
    ppo.add_argument("--gamma", type=float, default=d.gamma)
    ppo.add_argument("--endpoint", default=None, help="a running server (or several, comma-separated); "
                     "default: start a private one")
    ppo.add_argument("--ray", default=None, metavar="ADDR",
                     help="spread the envs over cpggym-servers on this Ray cluster (its GCS HOST:PORT)")
    ppo.add_argument("--ray-servers", type=int, default=0,
                     help="with --ray: start this many servers for the run (default: a running serve's, else one a node)")
    ppo.add_argument("--ray-curve", action="store_true",
                     help="with --ray, for servers started for the run: encrypt their links with CURVE (a running "
                          "serve's servers are reached as they serve: over CURVE if it runs with --curve)")
    ppo.add_argument("--out", default=d.out)
    ppo.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    try:
        kwargs = json.loads(a.kwargs)
    except json.JSONDecodeError as e:
        p.error(f"--kwargs is not JSON: {e}")
    if not isinstance(kwargs, dict):
        p.error("--kwargs must be a JSON object")
    cfg = PPOConfig(env=a.env, kwargs=kwargs, timesteps=a.timesteps, n_envs=a.n_envs, n_steps=a.n_steps,
                    batch_size=a.batch_size, learning_rate=a.learning_rate, gamma=a.gamma, seed=a.seed,
                    eval_episodes=a.eval_episodes, endpoint=a.endpoint, ray=a.ray, ray_servers=a.ray_servers,
                    ray_curve=a.ray_curve, out=a.out,
                    progress=not a.no_progress)
    if a.ray is not None and a.endpoint is not None:
        p.error("--ray and --endpoint: give one")
    if cfg.endpoint is not None and "," in cfg.endpoint:
        cfg.endpoint = [e.strip() for e in cfg.endpoint.split(",") if e.strip()]  # type: ignore[assignment]
    try:
        result = train_ppo(cfg)
    except CpggymError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    ev = result["evaluation"]
    print(f"PPO on {cfg.env} {cfg.kwargs}: {cfg.timesteps} steps in {result['train_seconds']:.1f} s "
          f"({result['steps_per_second']:.0f} steps/s)")
    print(f"evaluation over {cfg.eval_episodes} episodes: mean {ev['fitness_name']} fitness {ev['fitness_mean']:.4f}, "
          f"mean return {ev['return_mean']:.4f}, falls {ev['falls']}")
    print(f"model, TensorBoard logs and result.json in {cfg.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
