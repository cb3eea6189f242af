"""RL Zoo (rl_zoo3) with the cpggym ids: hyperparameters to start from, and a launcher.

``train`` and ``enjoy`` take ``--gym-packages cpggym``, which imports this package and so
registers both ids. RL Zoo finds no hyperparameters of its own for them; this module holds
a set, for ``-conf cpggym.zoo``::

    python -m rl_zoo3.train --algo ppo --env cpggym/BioloidCPG-v0 --gym-packages cpggym \\
        -conf cpggym.zoo --env-kwargs dof:8 "support:'arm'" -f logs
    python -m rl_zoo3.enjoy --algo ppo --env cpggym/BioloidCPG-v0 --gym-packages cpggym -f logs -n 400

RL Zoo's ``record_video`` (and ``record_training``) have no ``--gym-packages`` (an open
request upstream), so run on their own they know neither id. ``python -m cpggym.zoo
SCRIPT ARGS…`` imports cpggym first and then runs ``rl_zoo3.SCRIPT`` with ARGS, unchanged::

    python -m cpggym.zoo record_video --algo ppo --env cpggym/BioloidCPG-v0 -f logs -n 400

The video has a frame at reset and one after each step (moviepy, which writes it, may
drop the last one when the clip's length in seconds does not come out exact).
"""
from __future__ import annotations

import runpy
import sys
from typing import Any, Dict, List, Optional

# The cpg-mode entry is what `python -m cpggym.compare` runs as its `ppo` contender (see
# cpggym/compare/contenders/ppo.py): the PPO paper's MuJoCo settings, which are also
# SB3's defaults, with RL Zoo's MuJoCo observation and reward normalisation. In gait mode
# a step is a whole episode from a genome (an episode of one step: a bandit), so a
# rollout is shorter and there is nothing to discount; normalising the reward still
# helps, since fitness scales differ between tasks. Neither is tuned for the task:
# they are a known-sound start for `-conf cpggym.zoo`, to be overridden with `-params`.
hyperparams: Dict[str, Dict[str, Any]] = {
    "cpggym/BioloidCPG-v0": {
        "n_timesteps": 1_000_000, "policy": "MlpPolicy", "n_envs": 4, "n_steps": 512, "batch_size": 64,
        "n_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95, "learning_rate": 3e-4, "clip_range": 0.2,
        "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5, "normalize": True,
    },
    "cpggym/BioloidGait-v0": {
        "n_timesteps": 20_000, "policy": "MlpPolicy", "n_envs": 4, "n_steps": 64, "batch_size": 64,
        "n_epochs": 10, "gamma": 0.0, "gae_lambda": 1.0, "learning_rate": 3e-4, "clip_range": 0.2,
        "ent_coef": 0.0, "normalize": {"norm_obs": False, "norm_reward": True},
    },
}

# The RL Zoo scripts that run as `python -m rl_zoo3.NAME`.
SCRIPTS = ("train", "enjoy", "record_video", "record_training")

USAGE = f"usage: python -m cpggym.zoo {{{','.join(SCRIPTS)}}} [rl_zoo3 arguments...]"


def main(argv: Optional[List[str]] = None) -> int:
    """Runs ``rl_zoo3.<script>`` as ``python -m`` would, with the cpggym ids registered."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE, file=sys.stderr)
        return 0 if argv else 2
    script, rest = argv[0], argv[1:]
    if script not in SCRIPTS:
        print(f"{USAGE}\nunknown RL Zoo script {script!r}: one of {', '.join(SCRIPTS)}", file=sys.stderr)
        return 2
    try:
        import rl_zoo3  # noqa: F401
    except ImportError:
        print("cpggym.zoo needs RL Zoo: pip install 'cpggym[zoo]'", file=sys.stderr)
        return 2
    import cpggym  # noqa: F401  registers cpggym/BioloidCPG-v0 and cpggym/BioloidGait-v0
    sys.argv = [f"rl_zoo3.{script}", *rest]
    try:
        runpy.run_module(f"rl_zoo3.{script}", run_name="__main__", alter_sys=True)
    except SystemExit as e:
        # argparse's --help and errors end the script this way: its code is ours.
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
