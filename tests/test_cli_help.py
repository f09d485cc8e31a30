"""Every `artifact ... --help` works and answers in under a second, as a real subprocess.

The commands are discovered from the parser itself, so a new command or subcommand is
covered without editing this file. Speed is asserted two ways: the median wall time of
a few runs (the median, so one stall of a shared CI machine does not fail the test),
and, independent of the machine's load, that no heavy package is imported at all.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

import pytest

from safenav_artifact.cli import build_parser

# Packages whose import alone takes from 0.2 s to several seconds; none is needed to print help.
HEAVY = ("torch", "torchrl", "tensordict", "sapien", "numba", "matplotlib", "onnx", "onnxruntime",
         "scipy", "pyarrow", "gymnasium", "numpy", "shapely", "ray", "wandb")
RUNS = 3
LIMIT_S = 1.0


def _commands(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Every command path of the parser: (), ("envs",), ("envs", "list"), ..."""
    found = [prefix]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                found += _commands(sub, (*prefix, name))
    return found


COMMANDS = _commands(build_parser())
_CODE = "import sys; from safenav_artifact.cli import main; sys.exit(main(sys.argv[1:]))"


def _run(args: list[str], *flags: str) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, *flags, "-c", _CODE, *args], capture_output=True, text=True,
                          timeout=60)
    return proc, time.perf_counter() - t0


def test_discovery_finds_nested_commands():
    names = {" ".join(c) for c in COMMANDS}
    assert {"", "train", "evaluate", "verify", "reproduce-all", "envs show", "bench verify"} <= names
    assert len(COMMANDS) >= 15


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: " ".join(c) or "artifact")
def test_help_exits_0_fast_and_imports_nothing_heavy(command):
    args = [*command, "--help"]
    proc, _ = _run(args, "-X", "importtime")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith("usage: artifact"), proc.stdout[:200]
    # -X importtime writes one line per module to stderr: "import time: self | cumulative | name".
    imported = {line.rsplit("|", 1)[1].strip().split(".")[0] for line in proc.stderr.splitlines()
                if line.startswith("import time:") and "|" in line}
    assert not imported & set(HEAVY), f"`artifact {' '.join(args)}` imports {sorted(imported & set(HEAVY))}"
    times = [_run(args)[1] for _ in range(RUNS)]
    assert statistics.median(times) < LIMIT_S, f"`artifact {' '.join(args)}` took {times} s"


def test_console_script_help():
    """The installed `artifact` entry point itself (what a user types), not only the module."""
    import shutil
    from pathlib import Path

    beside = Path(sys.executable).with_name("artifact")
    exe = str(beside) if beside.exists() else shutil.which("artifact")
    if exe is None:
        pytest.skip("the artifact console script is not on PATH")
    proc = subprocess.run([exe, "bench", "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "verify" in proc.stdout and "0.1 %" in proc.stdout


def test_train_help_lists_every_config_flag_with_its_docstring():
    """`artifact train --help` is TrainConfig read by tyro: every field a flag, its docstring the help."""
    import re
    from dataclasses import fields

    from safenav_recipes.train_config import TrainConfig

    proc, _ = _run(["train", "--help"])
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = " ".join(re.sub(r"[│╭╮╰╯─]", " ", proc.stdout).split())  # the box and the wrapping undone
    import typing

    import tyro

    hints = typing.get_type_hints(TrainConfig, include_extras=True)
    for f in fields(TrainConfig):
        # A field marked Suppress is no flag of its own (`out` is TrainArgs's --out; `robot` comes from profiles).
        if tyro.conf.Suppress in getattr(hints[f.name], "__metadata__", ()) and f.name != "out":
            assert f"--{f.name.replace('_', '-')} " not in text, f.name
            continue
        assert f"--{f.name.replace('_', '-')} " in text, f.name
    for flag in ("--out", "--curriculum", "--resume", "--quiet", "--json"):
        assert f"{flag} " in text, flag
    # three docstrings, word for word (the flags' help is nowhere else in the code)
    assert "--threads INT torch threads; bit-identical results need the same count" in text
    assert "--freeze-critic {true,false} Freeze the critic's layers too (False = actor only)" in text
    assert "--learner STR Named learner the PPO settings start from (recipes/learners.py)" in text
