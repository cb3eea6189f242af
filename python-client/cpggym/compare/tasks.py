"""The tasks: an environment preset, the engine, and the one fitness every contender
maximises and is scored on."""
from __future__ import annotations

import dataclasses
from typing import Any, Dict, Optional

# Tasks the comparison knows. `bioloid18-free` waits for a credible free walk from the
# contact-physics work (issue 13), but is accepted so that it can be run when it does.
TASKS = ("bioloid8-arm", "bioloid18-rods4", "bioloid18-free")
FITNESSES = ("distance_x_min_height", "gait", "forward_distance")
ENGINES = ("tree", "rapier")
# The tree's friction (`sim.contact.tree.friction`): its default since session 14, the
# patch, or the corners every comparison before then ran on.
TREE_FRICTIONS = ("patch", "points")


@dataclasses.dataclass(frozen=True)
class Task:
    """One environment configuration, the same for every contender.

    ``kwargs`` are the env's config keys (``make`` kwargs): the preset, the engine, the
    fitness and the episode length. A contender adds only its mode (gait or cpg) and,
    for genome searches, the genome layout the GA uses.
    """
    preset: str
    engine: str = "tree"
    fitness: str = "distance_x_min_height"
    episode_seconds: float = 20.0
    # Genome layout of the genome searches (ga, ga-report, cmaes, random): the full
    # genome, as the tuned GA of docs/results.md evolves.
    genome: str = "full"
    # The env's `reset_noise` (0, the presets': every reset is the same start, and the
    # held-out evaluation seeds then replay the search's episode).
    reset_noise: float = 0.0
    # The tree's friction model; rapier ignores it.
    tree_friction: str = "patch"

    @property
    def name(self) -> str:
        """The folder name of this task's runs."""
        return f"{self.preset}-{self.fitness}" if self.fitness != "distance_x_min_height" else self.preset

    def kwargs(self, mode: str) -> Dict[str, Any]:
        """The env kwargs for ``mode`` ("gait" or "cpg")."""
        kw: Dict[str, Any] = {"preset": self.preset, "sim.engine": self.engine, "fitness": self.fitness,
                              "episode_seconds": self.episode_seconds}
        if mode == "gait":
            kw["genome"] = self.genome
        if self.reset_noise:
            kw["reset_noise"] = self.reset_noise
        if self.engine == "tree":
            kw["sim.contact.tree.friction"] = self.tree_friction
        return kw


def make_task(preset: str, engine: str = "tree", fitness: str = "distance_x_min_height",
              episode_seconds: Optional[float] = None, reset_noise: float = 0.0,
              tree_friction: str = "patch") -> Task:
    """A checked task; a bad name gets an error listing the valid choices."""
    if preset not in TASKS:
        raise ValueError(f"unknown task {preset!r}: choose one of {', '.join(TASKS)}")
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}: choose one of {', '.join(ENGINES)}")
    if fitness not in FITNESSES:
        raise ValueError(f"unknown fitness {fitness!r}: choose one of {', '.join(FITNESSES)}")
    if not 0 <= reset_noise <= 0.5:  # the env's own range (env/config.rs)
        raise ValueError(f"reset noise must be in [0, 0.5], got {reset_noise}")
    if tree_friction not in TREE_FRICTIONS:
        raise ValueError(f"unknown tree friction {tree_friction!r}: choose one of {', '.join(TREE_FRICTIONS)}")
    t = Task(preset=preset, engine=engine, fitness=fitness, reset_noise=float(reset_noise), tree_friction=tree_friction)
    if episode_seconds is not None:
        if not (episode_seconds > 0):
            raise ValueError(f"episode seconds must be positive, got {episode_seconds}")
        t = dataclasses.replace(t, episode_seconds=float(episode_seconds))
    return t
