"""``python -m cpggym.compare``: every algorithm × seed on one task, on equal
simulated-time budgets counted by the server; resumable; then the statistics.

    python -m cpggym.compare --task bioloid8-arm --algorithms ga,ga-report,cmaes,ppo,ars,random \\
        --seeds 10 --budget-sim-seconds 42000 --engine tree --out runs/compare
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path
from typing import List, Optional

from .contenders import CONTENDERS, parse_algorithms
from .runner import RunSpec, run_all, write_json_atomic
from .tasks import ENGINES, FITNESSES, TASKS, make_task

SETTINGS = "comparison.json"


def parser() -> argparse.ArgumentParser:
    """The command line."""
    p = argparse.ArgumentParser(prog="python -m cpggym.compare", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="bioloid8-arm", help=f"one of {', '.join(TASKS)}")
    p.add_argument("--algorithms", default=",".join(CONTENDERS), help=f"comma-separated, of {', '.join(CONTENDERS)}")
    p.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 per algorithm")
    p.add_argument("--budget-sim-seconds", type=float, required=True,
                   help="simulated seconds per run, counted and enforced by the run's server")
    p.add_argument("--engine", default="tree", help=f"one of {', '.join(ENGINES)}")
    p.add_argument("--fitness", default="distance_x_min_height", help=f"the one objective, of {', '.join(FITNESSES)}")
    p.add_argument("--episode-seconds", type=float, default=None, help="episode length (default: the env's 20 s)")
    p.add_argument("--tree-friction", default="patch",
                   help="the tree's friction: patch (its default) or points (its corners, as every comparison before session 14)")
    p.add_argument("--reset-noise", type=float, default=0.0,
                   help="the env's reset_noise (default 0: every start the same, so held-out seeds replay it)")
    p.add_argument("--workers-per-run", type=int, default=1, help="server worker threads of every run (default 1)")
    p.add_argument("--jobs", type=int, default=0, help="runs at once (default: cores / workers per run)")
    p.add_argument("--eval-episodes", type=int, default=3, help="held-out evaluation episodes per run (not charged)")
    p.add_argument("--bootstrap-reps", type=int, default=2000, help="bootstrap samples of every CI (default 2000)")
    p.add_argument("--out", default="runs/compare", help="the comparison's folder")
    p.add_argument("--retry-failed", action="store_true", help="run again the runs recorded as failed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def specs_from(args: argparse.Namespace, p: argparse.ArgumentParser) -> List[RunSpec]:
    """The runs the arguments ask for, checked; a bad value exits with the valid choices."""
    try:
        algorithms = parse_algorithms(args.algorithms)
        task = make_task(args.task, args.engine, args.fitness, args.episode_seconds, args.reset_noise, args.tree_friction)
    except ValueError as e:
        p.error(str(e))
    if not args.budget_sim_seconds > 0:
        p.error(f"--budget-sim-seconds must be positive, got {args.budget_sim_seconds:g}")
    if args.seeds < 1:
        p.error(f"--seeds must be at least 1, got {args.seeds}")
    if args.workers_per_run < 1 or args.eval_episodes < 1 or args.bootstrap_reps < 1:
        p.error("--workers-per-run, --eval-episodes and --bootstrap-reps must be at least 1")
    return [RunSpec(task=task, algorithm=a, seed=s, budget_sim_seconds=float(args.budget_sim_seconds),
                    workers=args.workers_per_run, eval_episodes=args.eval_episodes, out=args.out)
            for a in algorithms for s in range(args.seeds)]


def check_settings(out: Path, settings: dict) -> Optional[str]:
    """Why ``out`` cannot take these runs (it holds runs made with other settings), or None."""
    p = out / SETTINGS
    if not p.is_file():
        return None
    old = json.loads(p.read_text())
    # A comparison from before the tree's friction was a setting ran on its corners.
    if isinstance(old.get("task"), dict):
        old["task"].setdefault("tree_friction", "points")
    if old != settings:
        diff = ", ".join(f"{k}: {old.get(k)!r} there, {v!r} now" for k, v in settings.items() if old.get(k) != v)
        return f"{out} holds a comparison with other settings ({diff}): rerun with those, or pick another --out"
    return None


def main(argv: Optional[List[str]] = None) -> int:
    """Runs what is missing, then writes the summary; 0 when every run succeeded."""
    from . import summary

    p = parser()
    args = p.parse_args(argv)
    specs = specs_from(args, p)
    out = Path(args.out)
    s0 = specs[0]
    settings = {"task": dataclasses.asdict(s0.task), "budget_sim_seconds": s0.budget_sim_seconds,
                "workers_per_run": s0.workers, "eval_episodes": s0.eval_episodes}
    why = check_settings(out, settings)
    if why:
        p.error(why)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / SETTINGS, settings)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    jobs = args.jobs if args.jobs > 0 else max(1, cores // args.workers_per_run)
    results = run_all(specs, jobs, progress=not args.no_progress, retry_failed=args.retry_failed)
    algorithms = list(dict.fromkeys(sp.algorithm for sp in specs))
    s = summary.build(results, algorithms, settings["task"], s0.budget_sim_seconds, s0.workers, args.bootstrap_reps)
    summary.write(out, s)
    print(summary.markdown(s))
    failed = [r for r in results if r.get("status") != "ok"]
    if failed:
        print(f"{len(failed)} of {len(results)} runs failed; see the summary", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
