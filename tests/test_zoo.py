"""RL Zoo (rl_zoo3, from PyPI) trains, replays and films both ids as its users run it:
`python -m rl_zoo3.train/enjoy --gym-packages cpggym`, and `record_video` through
`python -m cpggym.zoo` (RL Zoo's own has no --gym-packages). Each run is a separate
process on a tiny budget in a temporary log folder; the envs start their own servers."""
import subprocess
import sys

import imageio_ffmpeg
import numpy as np
import pytest
import yaml

from cpggym import zoo

CPG, GAIT = "cpggym/BioloidCPG-v0", "cpggym/BioloidGait-v0"
# The kwargs RL Zoo hands the env, in its `--env-kwargs key:python-literal` form.
CPG_KWARGS = ["dof:8", "support:'arm'", "episode_seconds:2.0"]
GAIT_KWARGS = ["dof:8", "support:'arm'", "episode_seconds:0.5"]


def run(cwd, *args, timeout=150):
    """`python -m ARGS` in `cwd`; its output, once it has succeeded."""
    r = subprocess.run([sys.executable, "-m", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                       stdin=subprocess.DEVNULL)
    assert r.returncode == 0, f"{' '.join(args)} exited {r.returncode}:\n{r.stdout[-4000:]}\n{r.stderr[-4000:]}"
    return r


def episode_lengths(stdout):
    return [int(line.split()[-1]) for line in stdout.splitlines() if line.startswith("Episode Length")]


def video_frames(path):
    """Frames in an MP4 as ffmpeg decodes them (moviepy's own count is its duration × fps)."""
    n, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3) for f in reader]
    assert len(frames) == n
    return (w, h), frames


@pytest.fixture(scope="module")
def cpg_run(tmp_path_factory):
    """A PPO agent trained on the cpg id from this package's hyperparameters (-conf cpggym.zoo),
    cut down with -params to two rollouts of one env, with observation and reward
    normalisation as the hyperparameters have it."""
    d = tmp_path_factory.mktemp("zoo-cpg")
    r = run(d, "rl_zoo3.train", "--algo", "ppo", "--env", CPG, "--gym-packages", "cpggym", "-conf", "cpggym.zoo",
            "-params", "n_envs:1", "n_steps:64", "batch_size:32", "n_epochs:1", "-n", "128",
            "--env-kwargs", *CPG_KWARGS, "--seed", "3", "--device", "cpu", "-f", str(d / "logs"))
    return d, r


def test_train_on_the_cpg_id_saves_a_model_with_its_env_kwargs_and_normalisation(cpg_run):
    d, r = cpg_run
    run_dir = d / "logs" / "ppo" / "cpggym-BioloidCPG-v0_1"
    assert (run_dir / "cpggym-BioloidCPG-v0.zip").is_file(), r.stdout[-2000:]
    params = run_dir / "cpggym-BioloidCPG-v0"
    assert (params / "vecnormalize.pkl").is_file(), "normalize: True in cpggym.zoo's hyperparameters"
    args = yaml.load((params / "args.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert dict(args)["env_kwargs"] == {"dof": 8, "support": "arm", "episode_seconds": 2.0}
    config = dict(yaml.load((params / "config.yml").read_text(), Loader=yaml.UnsafeLoader))
    assert config["n_steps"] == 64 and config["gae_lambda"] == 0.95, config
    # The monitor's episodes: two seconds at the default control rate, or a fall before.
    rows = (run_dir / "0.monitor.csv").read_text().splitlines()[2:]
    assert rows and all(0 < int(row.split(",")[1]) <= 40 for row in rows), rows


def test_enjoy_replays_the_cpg_agent_in_the_live_view(cpg_run):
    d, _ = cpg_run
    # enjoy renders by default: render_mode="human", the server's live view, whose URL the env prints.
    r = run(d, "rl_zoo3.enjoy", "--algo", "ppo", "--env", CPG, "--gym-packages", "cpggym", "-f", "logs", "-n", "50",
            "--device", "cpu")
    assert "is live at http://127.0.0.1:" in r.stderr, r.stderr[-2000:]
    lengths = episode_lengths(r.stdout)
    assert lengths and all(0 < n <= 40 for n in lengths), r.stdout[-2000:]


def test_record_video_films_the_cpg_agent_a_frame_a_step(cpg_run):
    d, _ = cpg_run
    steps = 40
    run(d, "cpggym.zoo", "record_video", "--algo", "ppo", "--env", CPG, "-f", "logs", "-n", str(steps),
        "-o", str(d / "videos"), "--env-kwargs", "render_size:(160,120)")
    videos = list((d / "videos").glob("*.mp4"))
    assert len(videos) == 1, videos
    size, frames = video_frames(videos[0])
    # The command-line render size on top of the env kwargs the agent was trained with.
    assert size == (160, 120)
    # A frame at reset and one after each step (at 20 frames a second, 41 frames fill
    # 2.05 s exactly; moviepy drops the last frame of some lengths that do not).
    assert len(frames) == steps + 1
    assert (frames[0] != frames[-1]).any(axis=-1).sum() > 50, "the robot did not move in the video"


def test_the_gait_id_trains_replays_and_films_from_a_hyperparameters_file(tmp_path):
    conf = tmp_path / "hyperparams.yml"
    conf.write_text(yaml.safe_dump({GAIT: {"policy": "MlpPolicy", "n_timesteps": 32, "n_steps": 16, "batch_size": 16,
                                           "n_epochs": 1}}))
    run(tmp_path, "rl_zoo3.train", "--algo", "ppo", "--env", GAIT, "--gym-packages", "cpggym", "-conf", str(conf),
        "--env-kwargs", *GAIT_KWARGS, "--seed", "5", "--device", "cpu", "-f", "logs")
    assert (tmp_path / "logs" / "ppo" / "cpggym-BioloidGait-v0_1" / "cpggym-BioloidGait-v0.zip").is_file()
    # A gait step is a whole episode from a genome: one step an episode.
    r = run(tmp_path, "rl_zoo3.enjoy", "--algo", "ppo", "--env", GAIT, "--gym-packages", "cpggym", "-f", "logs",
            "-n", "3", "--device", "cpu")
    assert episode_lengths(r.stdout) == [1, 1, 1], r.stdout[-2000:]
    run(tmp_path, "cpggym.zoo", "record_video", "--algo", "ppo", "--env", GAIT, "-f", "logs", "-n", "3",
        "-o", "videos", "--env-kwargs", "render_size:(96,72)")
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1, videos
    size, frames = video_frames(videos[0])
    assert size == (96, 72) and len(frames) == 4


def test_the_launcher_names_the_scripts_it_runs(capsys):
    assert zoo.main(["plot_train"]) == 2
    err = capsys.readouterr().err
    assert "unknown RL Zoo script 'plot_train'" in err and "record_video" in err
    assert zoo.main([]) == 2


def test_the_hyperparameters_cover_both_registered_ids():
    import gymnasium
    import cpggym  # noqa: F401
    ours = sorted(k for k in gymnasium.registry if k.startswith("cpggym/"))
    assert sorted(zoo.hyperparams) == ours == [CPG, GAIT]
