"""`artifact show-episode`: a video of one evaluation episode, one frame per step plus the start."""

import numpy as np
import pytest
import torch
from PIL import Image

from safenav.preset import PAPER
from safenav.render import episode_frame
from safenav.room import get_room
from safenav_artifact.cli import main
from safenav_recipes.checkpoint import save_checkpoint
from safenav_recipes.evaluation import EvalConfig, evaluate, write_results
from safenav_recipes.evaluation.seeding import episode_spawn
from safenav_recipes.policy import mlp

ARGS = ["--room", "envTest3", "--seeds", "0", "--episodes", "3", "--num-envs", "2", "--size", "96"]


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "actor.pt"
    torch.manual_seed(3)
    actor = mlp(PAPER.sensor.obs_size, PAPER.hidden_layers, PAPER.n_actions)
    save_checkpoint(path, actor=actor, critic=None, meta={"preset": "paper", "obs_size": PAPER.sensor.obs_size,
                                                          "n_actions": PAPER.n_actions,
                                                          "hidden": list(PAPER.hidden_layers)})
    return str(path)


@pytest.fixture(scope="module")
def rows(ckpt):
    config = EvalConfig(rooms=("envTest3",), seeds=(0,), episodes=3, num_envs=2, workers=1)
    result = evaluate([ckpt], config)
    return {r["episode"]: r for r in result.episodes.to_pylist()}, result


def _frames(path) -> list[np.ndarray]:
    import imageio.v3 as iio

    return list(iio.imiter(path))


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_video_has_one_frame_per_step_and_the_start(ckpt, rows, tmp_path, suffix, capsys):
    by_episode, _ = rows
    episode = min(by_episode, key=lambda e: by_episode[e]["steps"])  # the shortest: a small file
    out = tmp_path / f"ep{suffix}"
    assert main(["show-episode", ckpt, *ARGS, "--seed", "0", "--episode", str(episode), "--out", str(out)]) == 0
    frames = _frames(out)
    assert len(frames) == by_episode[episode]["steps"] + 1
    assert by_episode[episode]["outcome"] in capsys.readouterr().out
    assert frames[0].shape[:2] == (96, 96)


def test_first_frame_is_the_environments_picture_of_the_start(ckpt, rows, tmp_path):
    """The GIF's first frame is `episode_frame` of the episode's start (the renderer of the env's rgb_array), up
    to the GIF's 64-colour palette."""
    by_episode, _ = rows
    episode = min(by_episode, key=lambda e: by_episode[e]["steps"])
    out = tmp_path / "first.gif"
    assert main(["show-episode", ckpt, *ARGS, "--seed", "0", "--episode", str(episode), "--out", str(out)]) == 0
    room = get_room("envTest3")
    spawn = episode_spawn(room, 0, episode)
    from safenav.world import NavWorld

    world = NavWorld([room], PAPER, shortest_paths=False)
    world.reset_slots(np.array([0]), spawns=[spawn])
    dist, _ = world.scan()
    want = episode_frame(room, world.pose[0], spawn.goal, (world.beam_angles, dist[0]), PAPER.sensor.max_range, 0,
                         PAPER.max_steps, title=f"actor  envTest3  seed 0  episode {episode}", size_px=96).astype(int)
    got = np.asarray(Image.open(out).convert("RGB")).astype(int)
    assert np.mean(np.abs(got - want)) < 6


def test_the_episode_of_an_evaluation_folder(ckpt, rows, tmp_path, capsys):
    """--eval reads the run's settings from its summary.json; a model it did not evaluate is refused (exit 2)."""
    by_episode, result = rows
    episode = min(by_episode, key=lambda e: by_episode[e]["steps"])
    write_results(result, tmp_path / "eval")
    out = tmp_path / "e.gif"
    code = main(["show-episode", ckpt, "--room", "envTest3", "--seed", "0", "--episode", str(episode), "--eval",
                 str(tmp_path / "eval"), "--size", "96", "--out", str(out)])
    assert code == 0 and len(_frames(out)) == by_episode[episode]["steps"] + 1
    assert main(["show-episode", "authors:tol", "--room", "envTest3", "--seed", "0", "--episode", "2", "--eval",
                 str(tmp_path / "eval"), "--out", str(tmp_path / "x.gif")]) == 2
    assert "is not one of the checkpoints" in capsys.readouterr().err


def test_bad_video_arguments_exit_2(ckpt, tmp_path, capsys):
    assert main(["show-episode", ckpt, *ARGS, "--seed", "0", "--episode", "0", "--out", str(tmp_path / "a.avi")]) == 2
    assert ".gif or .mp4" in capsys.readouterr().err
    assert main(["show-episode", ckpt, *ARGS, "--seed", "5", "--episode", "0", "--out", str(tmp_path / "a.gif")]) == 2
    assert "not an episode" in capsys.readouterr().err
