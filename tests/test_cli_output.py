"""What the commands show: verify's progress, tables that cut nothing, the picture of `envs show`."""

from __future__ import annotations

import os
import pty
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import matplotlib.image
import numpy as np

import safenav_recipes.verification as V
from safenav.gym_env import SafeNavEnv
from safenav.preset import PAPER
from safenav.render import draw_room
from safenav.room import get_room
from safenav.spawn import draw_spawn
from safenav_artifact.cli import main
from safenav_recipes.checkpoint import save_checkpoint
from safenav_recipes.policy import mlp

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
LONG_NAME = "front_sector_obstacle_close_must_turn_left_before_the_goal"


def _onnx(tmp_path: Path) -> str:
    path = tmp_path / "actor.onnx"
    V.to_onnx(V.from_torch(mlp(53, (16, 16), 6)), path)
    return str(path)


def _run_with_terminal_stderr(args: list[str]) -> tuple[int, str, str]:
    """Run `artifact ARGS` with stderr on a pseudo-terminal, stdout on a pipe."""
    master, slave = pty.openpty()
    env = {**os.environ, "TERM": "xterm-256color", "COLUMNS": "100"}
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from safenav_artifact.cli import main; "
                             "sys.exit(main(sys.argv[1:]))", *args],
                            stdout=subprocess.PIPE, stderr=slave, env=env, text=True)
    os.close(slave)
    chunks: list[bytes] = []

    def read() -> None:  # drain the terminal as it fills, or a long run would block on it
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the child closed its end
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    out, _ = proc.communicate(timeout=300)
    reader.join(timeout=10)
    os.close(master)
    return proc.returncode, out, ANSI.sub("", b"".join(chunks).decode(errors="replace"))


def test_verify_shows_progress_on_a_terminal_and_nowhere_else(tmp_path, capsys):
    model = _onnx(tmp_path)
    args = ["verify", "--model", model, "--theta", "0,1", "--mode", "estimate,bracket", "--half-width", "0.02",
            "--time-budget", "0.3"]
    rc, out, err = _run_with_terminal_stderr(args)
    assert rc == 0, err[-2000:]
    # One estimate step for both properties, one bracket step each: 3 steps.
    assert "estimate (2 properties)" in err and "Theta1: bracket" in err and "/3" in err
    assert "Theta0" in out and "Theta1" in out  # the table, on stdout
    rc, out, err = _run_with_terminal_stderr([*args, "--json"])
    assert rc == 0 and "bracket" not in err and "/3" not in err
    # stderr not a terminal (here: pytest's capture): no progress either.
    assert main(args) == 0
    assert capsys.readouterr().err == ""


def test_verify_table_keeps_a_long_property_name_whole(tmp_path, capsys):
    model = _onnx(tmp_path)
    assert main(["verify", "--model", model, "--theta", "0", "--mode", "estimate", "--half-width", "0.05",
                 "--write-vnnlib", str(tmp_path)]) == 0
    long_file = tmp_path / f"{LONG_NAME}.vnnlib"
    shutil.copy(tmp_path / "Theta0.vnnlib", long_file)
    capsys.readouterr()
    assert main(["verify", "--model", model, "--property", str(long_file), "--mode", "estimate,bracket",
                 "--half-width", "0.05", "--time-budget", "0.2"]) == 0
    out = capsys.readouterr().out
    assert LONG_NAME in out and "…" not in out
    assert "estimate [interval]" in out  # the header's brackets are text, not markup


def test_evaluate_table_keeps_checkpoint_paths_whole(tmp_path, capsys):
    deep = tmp_path / "a_rather_long_folder_name_for_the_runs" / "tol-s0" / "checkpoints"
    deep.mkdir(parents=True)
    ckpt = deep / "best-1.pt"
    save_checkpoint(ckpt, actor=mlp(PAPER.sensor.obs_size, PAPER.hidden_layers, PAPER.n_actions), critic=None,
                    meta={"preset": "paper", "obs_size": PAPER.sensor.obs_size, "n_actions": PAPER.n_actions,
                          "hidden": list(PAPER.hidden_layers)})
    assert main(["evaluate", str(ckpt), "--rooms", "baseEnv", "--seeds", "0", "--episodes", "1", "--num-envs", "1",
                 "--workers", "1", "--out", str(tmp_path / "out"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert any(str(ckpt) in line and "baseEnv" in line for line in out.splitlines())  # one row, one line
    assert "…" not in out


def _dark(image: np.ndarray) -> np.ndarray:
    """Pixels of the text and the scale bar: near black (walls, floor, obstacles, robot are lighter)."""
    return image.max(axis=2) < 60


def test_envs_show_draws_the_rgb_array_frame_beams_scale_and_name(tmp_path):
    png = tmp_path / "room.png"
    proc = subprocess.run([sys.executable, "-c", "import sys; from safenav_artifact.cli import main; "
                           "sys.exit(main(sys.argv[1:]))", "envs", "show", "finalEnv", "--seed", "3",
                           "--out", str(png)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    picture = np.round(matplotlib.image.imread(png)[:, :, :3] * 255).astype(np.uint8)

    room = get_room("finalEnv")
    spawn = draw_spawn(room, np.random.default_rng(3))
    env = SafeNavEnv(room, render_mode="rgb_array")
    env.reset(seed=3, options={"spawn": spawn})
    frame = env.render()
    assert np.array_equal(picture, frame)  # the env's own rgb_array frame

    no_beams = draw_room(room, pose=spawn.robot, goal=spawn.goal)
    beam_red = np.all(np.abs(frame.astype(int) - (214, 39, 40)) < 40, axis=2)
    assert beam_red.sum() > 200 and beam_red.sum() > 10 * np.all(
        np.abs(no_beams.astype(int) - (214, 39, 40)) < 40, axis=2).sum()
    h, w = frame.shape[:2]
    assert _dark(frame[: h // 8, : w // 3]).sum() > 30  # the name, top left
    assert _dark(frame[-h // 6:, : w // 3]).sum() > 30  # the scale bar and its length, bottom left
    unlabelled = draw_room(room, pose=spawn.robot, goal=spawn.goal, label=" ")
    assert _dark(unlabelled[: h // 8, : w // 3]).sum() < _dark(frame[: h // 8, : w // 3]).sum()


def test_envs_show_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    assert main(["envs", "show", "finalEnv", "--out", str(tmp_path / "room.jpg")]) == 2
    assert main(["envs", "show", "finalEnv", "--preset", "nope", "--out", str(tmp_path / "room.png")]) == 2
    assert main(["envs", "show", "kitchen", "--out", str(tmp_path / "room.png")]) == 2
    assert capsys.readouterr().err.count("error:") == 3
    assert not list(tmp_path.iterdir())
