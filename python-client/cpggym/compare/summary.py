"""The comparison's files: ``summary.json`` (per algorithm ``iqm``, ``ci``, ``mean``,
``seeds``, ``budget_sim_seconds``, ``sim_seconds_used`` and more), ``summary.md``,
``curves.png`` and ``profiles.png``, all made from the runs' result files alone.

Everything in ``summary.json`` but its ``cost`` entries (wall-clock and CPU seconds,
which no two runs share) follows from the seeds and the budget, so a resumed comparison
summarises exactly as an uninterrupted one.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List

import numpy as np

from . import plots, statistics
from .runner import write_json_atomic


def _median(xs):
    xs = [x for x in xs if x is not None]
    return float(np.median(xs)) if xs else None


def build(results: List[Dict[str, Any]], algorithms: List[str], task: Dict[str, Any], budget: float,
          workers: int, reps: int = statistics.DEFAULT_REPS) -> Dict[str, Any]:
    """The summary of every run's result."""
    ok = {a: [r for r in results if r["algorithm"] == a and r.get("status") == "ok"] for a in algorithms}
    agg = statistics.aggregates(ok, reps)
    dist = statistics.distances(ok)
    per_alg: Dict[str, Any] = {}
    for a in algorithms:
        mine = sorted((r for r in results if r["algorithm"] == a), key=lambda r: r["seed"])
        failed = [{"seed": r["seed"], "error": r.get("error")} for r in mine if r.get("status") != "ok"]
        used = [r.get("sim_seconds_used") for r in mine if r.get("sim_seconds_used") is not None]
        entry: Dict[str, Any] = {
            "seeds": [r["seed"] for r in ok[a]],
            "scores": [r["score"] for r in ok[a]],
            "failed": failed,
            "budget_sim_seconds": budget,
            "sim_seconds_used": used,
            "sim_seconds_used_max": max(used) if used else None,
            "env_steps": [r.get("env_steps") for r in mine],
            "sim_seconds_to": {k: {"runs_reached": v["runs_reached"], "runs": v["runs"],
                                   "median_sim_seconds": v["median_sim_seconds"]} for k, v in dist[a].items()},
            "eval_falls": sum(e["fell"] for r in ok[a] for e in r["eval"]["episodes"]),
            "eval_episodes": sum(len(r["eval"]["episodes"]) for r in ok[a]),
            "cost": {"wall_seconds": [r["cost"]["wall_seconds"] for r in mine if "cost" in r],
                     "cpu_seconds": [r["cost"]["cpu_seconds"] for r in mine if "cost" in r],
                     # The server's own time stepping envs (no transport): against
                     # wall_seconds, what the environment cost every contender.
                     "server_compute_seconds": [r.get("server_compute_seconds") for r in mine]},
        }
        times = [r["details"].get("time") for r in ok[a] if r.get("details", {}).get("time")]
        if times:
            entry["cost"]["env_fraction_median"] = _median([t["env_fraction"] for t in times])
            entry["cost"]["env_seconds"] = [t["env_seconds"] for t in times]
            entry["cost"]["learner_seconds"] = [t["learner_seconds"] for t in times]
            entry["envs_per_step_many"] = _median([t["envs_per_step_many"] for t in times])
            entry["step_many_calls"] = [t["step_many_calls"] for t in times]
        if a in agg:
            entry.update(agg[a])
        else:
            entry.update({"iqm": None, "mean": None, "ci": None})
        if ok[a]:
            entry["hyperparameters"] = ok[a][0].get("details", {}).get("hyperparameters")
        per_alg[a] = entry
    curves = statistics.curves(ok, budget, reps)
    return {
        "task": task, "budget_sim_seconds": budget, "workers_per_run": workers,
        "score": "mean fitness of the best genome or deterministic policy over held-out reset seeds",
        "algorithms": per_alg,
        "bootstrap_reps": reps,
        "probability_of_improvement": statistics.improvement(ok, reps),
        "performance_profiles": statistics.profiles(ok, reps),
        "curves": curves,
    }


def _fmt(x, nd=4):
    return "—" if x is None else f"{x:.{nd}f}"


def markdown(s: Dict[str, Any]) -> str:
    """The summary's tables as Markdown."""
    t = s["task"]
    engine = f"{t['engine']} engine" + (f", {t['tree_friction']} friction" if t["engine"] == "tree" and "tree_friction" in t else "")
    lines = [f"# Comparison on `{t['preset']}` ({engine}, fitness `{t['fitness']}`)", "",
             f"Budget {s['budget_sim_seconds']:g} simulated seconds per run, counted by the server; "
             f"{s['workers_per_run']} worker(s) per run. Score: {s['score']}.", "",
             "| algorithm | seeds | IQM [95 % CI] | mean [95 % CI] | failed | sim-s used (max) | env steps (median) | wall s (median) | CPU s (median) | server compute s (median) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for a, e in s["algorithms"].items():
        ci = e.get("ci") or {}
        iqm = f"{_fmt(e['iqm'])} [{_fmt(ci['iqm'][0])}, {_fmt(ci['iqm'][1])}]" if ci else "—"
        mean = f"{_fmt(e['mean'])} [{_fmt(ci['mean'][0])}, {_fmt(ci['mean'][1])}]" if ci else "—"
        lines.append(f"| {a} | {len(e['seeds'])} | {iqm} | {mean} | {len(e['failed'])} | "
                     f"{_fmt(e['sim_seconds_used_max'], 1)} | {_fmt(_median(e['env_steps']), 0)} | "
                     f"{_fmt(_median(e['cost']['wall_seconds']), 1)} | {_fmt(_median(e['cost']['cpu_seconds']), 1)} | "
                     f"{_fmt(_median(e['cost']['server_compute_seconds']), 1)} |")
    lines += ["", "Simulated seconds until the best solution so far covered a distance (median over the runs that did; runs that did / runs):", "",
              "| algorithm | " + " | ".join(f"{d:g} m" for d in statistics.DISTANCES_M) + " |",
              "|---|" + "---|" * len(statistics.DISTANCES_M)]
    for a, e in s["algorithms"].items():
        cells = [f"{_fmt(v['median_sim_seconds'], 0)} ({v['runs_reached']}/{v['runs']})" for v in e["sim_seconds_to"].values()]
        lines.append(f"| {a} | " + " | ".join(cells) + " |")
    per_step = {a: e for a, e in s["algorithms"].items() if "env_fraction_median" in e["cost"]}
    if per_step:
        lines += ["", "Where the per-step learners' time goes (medians):", "",
                  "| algorithm | env share of the search's wall time | envs per step_many |", "|---|---|---|"]
        for a, e in per_step.items():
            lines.append(f"| {a} | {_fmt(e['cost']['env_fraction_median'], 2)} | {_fmt(e.get('envs_per_step_many'), 1)} |")
    if s["probability_of_improvement"]:
        lines += ["", "Probability of improvement P(X > Y) [95 % CI]:", "", "| pair | P | CI |", "|---|---|---|"]
        for k, v in s["probability_of_improvement"].items():
            lines.append(f"| {k} | {_fmt(v['p'], 2)} | [{_fmt(v['ci'][0], 2)}, {_fmt(v['ci'][1], 2)}] |")
    failures = [(a, f) for a, e in s["algorithms"].items() for f in e["failed"]]
    if failures:
        lines += ["", "Failed runs:", ""] + [f"- {a}, seed {f['seed']}: {f['error']}" for a, f in failures]
    lines += ["", "Figures: `curves.png` (best so far against simulated seconds), `profiles.png` (performance profiles).", ""]
    return "\n".join(lines)


def write(out: Path, s: Dict[str, Any]) -> None:
    """Writes summary.json, summary.md and the two figures into ``out``."""
    write_json_atomic(out / "summary.json", s)
    (out / "summary.md").write_text(markdown(s))
    title = f"{s['task']['preset']}, {s['task']['engine']}, {s['task']['fitness']}"
    plots.curves_png(out / "curves.png", s["curves"], title)
    plots.profiles_png(out / "profiles.png", s["performance_profiles"], title)


def load(out: Path) -> Dict[str, Any]:
    """A written summary."""
    return json.loads((out / "summary.json").read_text())
