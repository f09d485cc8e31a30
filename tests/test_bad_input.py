"""Bad input through the real command line: exit 2, one line naming the field or file, nothing left behind.

Each row of BAD_INPUT gives the arguments, the exit code, a fragment of the error line and
the paths that must not exist afterwards; each row runs as its own process.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import fields, replace
from pathlib import Path

import pytest

from safenav_artifact.cli import COMMANDS, build_parser
from safenav_recipes.train import ConfigError, TrainConfig

_ENTRY = Path(sys.executable).with_name("artifact")
ARTIFACT = [str(_ENTRY)] if _ENTRY.exists() else [sys.executable, "-m", "safenav_artifact.cli"]

# A run that would take seconds, were it not refused: a one-stage curriculum of two small batches.
TRAIN = ["train", "--curriculum", "{d}/tiny.toml", "--profile", "paper", "--num-envs", "20",
         "--frames-per-batch", "300", "--minibatch", "150", "--epochs", "1", "--checkpoint-every", "300", "--quiet"]
EVAL = ["evaluate", "{d}/actor.pt", "--rooms", "baseEnv", "--seeds", "0", "--episodes", "2", "--num-envs", "2",
        "--no-progress"]
VERIFY = ["verify", "--model", "{d}/actor.pt", "--theta", "0", "--mode", "estimate", "--half-width", "0.2"]

# (id, arguments, exit code, fragment of the one error line, paths that must not exist afterwards)
BAD_INPUT = [
    ("numerics-compare-missing-file", ["numerics", "--compare", "{d}/there.json"], 2, "there.json: no such file", []),
    # train: every refused value leaves no folder (so no config.json, no header-only metrics.csv)
    ("train-frames-per-batch-0", [*TRAIN, "--frames-per-batch", "0", "--out", "{d}/t1"], 2,
     "frames_per_batch must be an integer > 0, got 0", ["t1"]),
    ("train-frames-per-batch-negative", [*TRAIN, "--frames-per-batch", "-6000", "--out", "{d}/t2"], 2,
     "frames_per_batch must be an integer > 0", ["t2"]),
    ("train-threads-0", [*TRAIN, "--threads", "0", "--out", "{d}/t3"], 2, "threads must be an integer >= 1", ["t3"]),
    ("train-lr-nan", [*TRAIN, "--lr", "nan", "--out", "{d}/t4"], 2, "lr must be a finite number > 0, got nan", ["t4"]),
    ("train-lr-negative", [*TRAIN, "--lr", "-1", "--out", "{d}/t5"], 2, "lr must be a finite number > 0, got -1",
     ["t5"]),
    ("train-seed-negative", [*TRAIN, "--seed", "-1", "--out", "{d}/t6"], 2, "seed must be an integer >= 0", ["t6"]),
    ("train-epochs-0", [*TRAIN, "--epochs", "0", "--out", "{d}/t7"], 2, "epochs must be an integer >= 1", ["t7"]),
    ("train-gamma-2", [*TRAIN, "--gamma", "2", "--out", "{d}/t8"], 2, "gamma must be a finite number in (0, 1]",
     ["t8"]),
    ("train-minibatch-not-dividing", [*TRAIN, "--minibatch", "7", "--out", "{d}/t9"], 2,
     "minibatch=7 must divide frames_per_batch=300", ["t9"]),
    ("train-out-is-a-file", [*TRAIN, "--out", "{d}/a-file"], 2, "names an existing file, not a folder", []),
    ("train-out-under-a-file", [*TRAIN, "--out", "{d}/a-file/run"], 2, "which is a file", []),
    ("train-unknown-method", [*TRAIN[:1], "--method", "e3e", "--out", "{d}/t10"], 2, "unknown method 'e3e'",
     ["t10"]),
    ("train-missing-curriculum", [*TRAIN, "--curriculum", "{d}/none.toml", "--out", "{d}/t11"], 2, "none.toml",
     ["t11"]),
    # evaluate: refused before any episode runs
    ("evaluate-negative-seed", [*EVAL, "--seeds", "-1", "--out", "{d}/e1"], 2,
     "evaluation seeds must be integers >= 0, got [-1]", ["e1"]),
    ("evaluate-duplicate-seed", [*EVAL, "--seeds", "0,1,0", "--out", "{d}/e2"], 2,
     "an evaluation seed is listed twice", ["e2"]),
    ("evaluate-empty-rooms", [*EVAL, "--rooms", ",", "--out", "{d}/e3"], 2, "no rooms given", ["e3"]),
    ("evaluate-out-is-a-file", [*EVAL, "--out", "{d}/a-file"], 2, "names an existing file, not a folder", []),
    ("evaluate-zero-episodes", [*EVAL, "--episodes", "0", "--out", "{d}/e4"], 2, "episodes must be at least 1",
     ["e4"]),
    ("evaluate-missing-checkpoint", ["evaluate", "{d}/none.pt", "--out", "{d}/e5"], 2, "checkpoint not found", ["e5"]),
    ("evaluate-negative-workers", [*EVAL, "--workers", "-1", "--out", "{d}/e6"], 2, "workers must be at least 0",
     ["e6"]),
    # export-onnx
    ("export-out-is-a-folder", ["export-onnx", "{d}/actor.pt", "{d}/a-folder"], 2,
     "names an existing folder, not a file", []),
    ("export-out-under-a-file", ["export-onnx", "{d}/actor.pt", "{d}/a-file/actor.onnx"], 2, "which is a file", []),
    ("export-damaged-checkpoint", ["export-onnx", "{d}/damaged.pt", "{d}/x1.onnx"], 2, "not a readable checkpoint",
     ["x1.onnx"]),
    ("export-tol-0", ["export-onnx", "{d}/actor.pt", "{d}/x2.onnx", "--tol", "0"], 2, "--tol must be > 0",
     ["x2.onnx"]),
    # verify
    ("verify-theta-out-of-range", [*VERIFY, "--theta", "9", "--out", "{d}/v1.json"], 2, "out of range", ["v1.json"]),
    ("verify-out-under-a-file", [*VERIFY, "--out", "{d}/a-file/v.json"], 2, "which is a file", []),
    ("verify-out-is-a-folder", [*VERIFY, "--out", "{d}/a-folder"], 2, "names an existing folder, not a file", []),
    ("verify-threads-0", [*VERIFY, "--threads", "0", "--out", "{d}/v2.json"], 2, "--threads must be at least 1",
     ["v2.json"]),
    ("verify-missing-model", ["verify", "--model", "{d}/none.onnx", "--theta", "all", "--out", "{d}/v3.json"], 2,
     "none.onnx", ["v3.json"]),
    # reproduce-all: refused before a manifest or a lock is written
    ("reproduce-out-is-a-file", ["reproduce-all", "--profile", "quick", "--out", "{d}/a-file"], 2,
     "names an existing file, not a folder", []),
    ("reproduce-damaged-manifest", ["reproduce-all", "--profile", "quick", "--out", "{d}/damaged-pipeline"], 2,
     "manifest.json is damaged", ["damaged-pipeline/.lock", "damaged-pipeline/steps"]),
    ("reproduce-unknown-profile", ["reproduce-all", "--profile", "huge", "--out", "{d}/p1"], 2,
     "unknown profile 'huge'", ["p1"]),
    ("reproduce-jobs-0", ["reproduce-all", "--profile", "quick", "--jobs", "0", "--out", "{d}/p2"], 2,
     "--jobs must be at least 1", ["p2"]),
    # envs
    ("envs-show-unknown-room", ["envs", "show", "nowhere", "--out", "{d}/r1.png"], 2, "nowhere", ["r1.png"]),
    ("envs-show-out-is-a-folder", ["envs", "show", "baseEnv", "--out", "{d}/a-folder.png"], 2,
     "names an existing folder, not a file", []),
    ("envs-show-not-png", ["envs", "show", "baseEnv", "--out", "{d}/r2.txt"], 2, "must name a .png file", ["r2.txt"]),
    # bench
    ("bench-evaluate-negative-seed", ["bench", "evaluate", "--seeds", "-1", "--episodes", "1"], 2,
     "evaluation seeds must be integers >= 0", []),
    ("bench-evaluate-phases-no-episodes", ["bench", "evaluate", "--phases", "--episodes", "0"], 2,
     "episodes must be at least 1", []),
    ("bench-train-partial-batch", ["bench", "train", "--steps", "5"], 2, "not a multiple of frames_per_batch", []),
    # compare
    ("compare-missing-reference", ["compare", "{d}/nowhere", "{d}/nowhere2"], 2, "no such folder", []),
    ("compare-not-a-results-folder", ["compare", "{d}/a-folder.png", "{d}/a-folder.png"], 2,
     "not a results folder", []),
    # show-episode: refused before any episode is replayed or a file written
    ("show-episode-not-a-video", ["show-episode", "{d}/actor.pt", "--room", "baseEnv", "--seed", "0", "--episode", "0",
                                  "--out", "{d}/v.avi"], 2, "must name a .gif or .mp4 file", ["v.avi"]),
    ("show-episode-no-such-episode", ["show-episode", "{d}/actor.pt", "--room", "baseEnv", "--seeds", "0",
                                      "--episodes", "2", "--seed", "0", "--episode", "5", "--out", "{d}/v.gif"], 2,
     "is not an episode of the evaluation", ["v.gif"]),
    ("evaluate-final-poses-of-nothing", ["evaluate", "--final-poses-for", "{d}/a-folder"], 2, "no episodes.parquet",
     []),
    # weights
    ("weights-no-such-network", ["weights", "{d}/nowhere.pt"], 2, "no such file", []),
    ("weights-bad-preset", ["weights", "{d}/actor.pt", "--preset", "papers"], 2, "unknown preset", []),
    # summarize
    ("summarize-missing-folder", ["summarize", "--results", "{d}/nowhere"], 2, "no such folder", ["nowhere"]),
]


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Path:
    """The files the rows point at: a real (untrained) checkpoint, a damaged one, a file and a folder in the way."""
    import torch

    from safenav.preset import PAPER
    from safenav_recipes.checkpoint import save_checkpoint
    from safenav_recipes.policy import mlp

    d = tmp_path_factory.mktemp("bad")
    (d / "tiny.toml").write_text('name = "tiny"\n[[stages]]\nroom = "baseEnv"\nsteps = 600\nfreeze = []\n')
    torch.manual_seed(0)
    save_checkpoint(d / "actor.pt", actor=mlp(PAPER.sensor.obs_size, PAPER.hidden_layers, PAPER.n_actions),
                    critic=None, meta={"preset": PAPER.name, "obs_size": PAPER.sensor.obs_size,
                                       "n_actions": PAPER.n_actions, "hidden": list(PAPER.hidden_layers)})
    (d / "damaged.pt").write_bytes((d / "actor.pt").read_bytes()[:500])
    (d / "a-file").write_text("in the way\n")
    (d / "a-folder").mkdir()
    (d / "a-folder.png").mkdir()
    (d / "damaged-pipeline").mkdir()
    (d / "damaged-pipeline" / "manifest.json").write_text('{"profile": {"name": "qui')
    return d


# The rows run as processes forked from one that imported the command line once: each is a
# separate process with its own exit code and stderr, running the `artifact` entry point
# (safenav_artifact.cli:main), without paying the interpreter and torch start-up per row.
# test_a_fresh_process_agrees runs a row through the installed `artifact` script too.
_FORKER = r"""
import json, os, sys, traceback
from safenav_artifact import cli
cli.build_parser()
# What the commands import when they run (the parser itself stays light), once, before the forks.
import safenav.gym_env, safenav_recipes.evaluation, safenav_recipes.export_onnx, safenav_recipes.train
import safenav_recipes.verification
for line in sys.stdin:
    job = json.loads(line)
    sys.stdout.flush(); sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        os.chdir(job["cwd"])
        for fd, path in ((1, job["stdout"]), (2, job["stderr"])):
            os.dup2(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644), fd)
        try:
            rc = cli.main(job["argv"])
        except SystemExit as e:
            rc = e.code if isinstance(e.code, int) else 1
        except BaseException:
            traceback.print_exc()
            rc = 1
        sys.stdout.flush(); sys.stderr.flush()
        os._exit(rc)
    _, status = os.waitpid(pid, 0)
    print(json.dumps({"id": job["id"], "rc": os.waitstatus_to_exitcode(status)}), flush=True)
"""

ENV = {**os.environ, "WANDB_MODE": "disabled", "PYTHONWARNINGS": "ignore"}


def _argv(row, world: Path) -> list[str]:
    return [a.format(d=world) for a in row[1]]


@pytest.fixture(scope="module")
def outcomes(world) -> dict[str, subprocess.CompletedProcess]:
    """Every row's process: exit code, stdout and stderr."""
    logs = world / ".logs"
    logs.mkdir()
    jobs = "".join(json.dumps({"id": r[0], "argv": _argv(r, world), "cwd": str(world),
                               "stdout": str(logs / f"{r[0]}.out"), "stderr": str(logs / f"{r[0]}.err")}) + "\n"
                   for r in BAD_INPUT)
    done = subprocess.run([sys.executable, "-c", _FORKER], input=jobs, capture_output=True, text=True, env=ENV,
                          cwd=world, timeout=600)
    assert done.returncode == 0, done.stderr
    codes = {j["id"]: j["rc"] for j in map(json.loads, done.stdout.splitlines())}
    return {rid: subprocess.CompletedProcess([], rc, (logs / f"{rid}.out").read_text(),
                                             (logs / f"{rid}.err").read_text()) for rid, rc in codes.items()}


@pytest.mark.parametrize("row", BAD_INPUT, ids=[r[0] for r in BAD_INPUT])
def test_bad_input_is_refused_in_one_line(row, outcomes, world):
    rid, _, code, fragment, absent = row
    proc = outcomes[rid]
    lines = proc.stderr.splitlines()
    assert proc.returncode == code, f"exit {proc.returncode}, stderr:\n{proc.stderr}"
    assert len(lines) == 1 and lines[0].startswith("error: "), f"not one error line:\n{proc.stderr}"
    assert fragment in lines[0]
    assert "\n" not in lines[0] and "Traceback" not in proc.stderr
    for rel in absent:
        assert not (world / rel).exists(), f"{rel} left behind"
    assert not list(world.rglob(".*.tmp")), "a temporary file was left behind"


def test_a_fresh_process_agrees(outcomes, world):
    """The installed `artifact` script, started afresh, answers as the forked process did."""
    rid = "train-lr-nan"
    row = next(r for r in BAD_INPUT if r[0] == rid)
    proc = subprocess.run([*ARTIFACT, *_argv(row, world)], capture_output=True, text=True, env=ENV, cwd=world,
                          timeout=300)
    assert (proc.returncode, proc.stderr) == (outcomes[rid].returncode, outcomes[rid].stderr)


def test_damaged_manifest_is_left_as_found(outcomes, world):
    assert outcomes["reproduce-damaged-manifest"].returncode == 2
    assert (world / "damaged-pipeline" / "manifest.json").read_text() == '{"profile": {"name": "qui'
    assert sorted(p.name for p in (world / "damaged-pipeline").iterdir()) == ["manifest.json"]


def test_every_command_has_a_bad_input_row():
    missing = sorted(set(COMMANDS) - {r[1][0] for r in BAD_INPUT})
    assert not missing, f"commands without a bad-input row: {missing}"


def test_every_help_text_renders():
    """`artifact C --help` for every command and sub-command (argparse formats help text with %)."""
    import argparse

    def walk(parser: argparse.ArgumentParser):
        yield parser
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub in action.choices.values():
                    yield from walk(sub)

    parsers = list(walk(build_parser()))
    assert len(parsers) > len(COMMANDS)
    for p in parsers:
        assert p.format_help()


# -- the configuration's ranges, field by field (in-process: no start-up to pay) -------------

BAD_VALUES = {
    "seed": [-1, 1.5], "num_envs": [0, -3], "frames_per_batch": [0, -6000], "lr": [0.0, -1.0, math.nan, math.inf],
    "critic_lr": [0.0, math.nan], "gamma": [0.0, 1.5, math.nan], "gae_lambda": [-0.1, 1.01, math.nan],
    "clip": [0.0, math.inf], "epochs": [0, 2.0], "minibatch": [0], "entropy_coef": [-0.01, math.nan],
    "value_coef": [-1.0, math.inf], "max_grad_norm": [-1.0, math.nan], "reward_scale": [0.0, math.inf],
    "checkpoint_every": [0, 1000], "threads": [0], "freeze_critic": [1, "yes"], "method": ["", "e3e"],
    "profile": ["huge"], "preset": ["mine"], "out": [""], "learner": ["mine"], "returns": ["td"],
    "optimizer_scope": ["epoch"], "robot": ["r2d2", "", 3, "/nonexistent/robot"], "engine": ["fast"], "rule_success_e2e": [1.5, -0.1, math.nan, True, "high"],
    "rule_success_curriculum": [2.0, math.inf],
}


@pytest.mark.parametrize("name", [f.name for f in fields(TrainConfig)])
def test_every_config_field_has_a_range(name):
    assert name in BAD_VALUES, f"TrainConfig.{name} has no bad values here: add its range to validate() and here"
    for value in BAD_VALUES[name]:
        with pytest.raises(ConfigError, match=name):
            TrainConfig(**{name: value})
    with pytest.raises(ConfigError, match=name):  # also when changed after construction
        replace(TrainConfig(), **{name: BAD_VALUES[name][0]})


def test_edge_values_are_accepted():
    TrainConfig(gamma=1.0, gae_lambda=0.0, entropy_coef=0.0, value_coef=0.0, seed=0, lr=1)
    TrainConfig(gae_lambda=1.0, num_envs=1, minibatch=6000, epochs=1, threads=2)


def test_a_refused_curriculum_leaves_no_folder(tmp_path):
    """Refused after the run folder's lock was taken: the folder it created goes again."""
    from safenav_recipes.curriculum import CurriculumError
    from safenav_recipes.train import train

    cfg = TrainConfig(method=str(tmp_path / "none.toml"), out=str(tmp_path / "a" / "run"))
    with pytest.raises(CurriculumError):
        train(cfg)
    assert not (tmp_path / "a").exists()


def test_the_evaluation_api_refuses_repeated_negative_seeds_and_no_rooms(world):
    from safenav_recipes.evaluation import EvalConfig, EvaluationError, evaluate

    ckpt = [str(world / "actor.pt")]
    for cfg, match in ((EvalConfig(seeds=(0, 1, 0)), "listed twice"), (EvalConfig(seeds=(-1,)), ">= 0"),
                       (EvalConfig(seeds=(True,)), ">= 0"), (EvalConfig(rooms=()), "no rooms"),
                       (EvalConfig(workers=-2), "workers")):
        with pytest.raises(EvaluationError, match=match):
            evaluate(ckpt, cfg)


def test_verify_out_has_the_usual_file_mode(world, capsys):
    """Like every other output: 0666 less the umask (a private temporary file used to leak its 0600)."""
    from safenav_artifact.cli import main

    out = world / "verify-mode" / "v.json"
    assert main([*(a.format(d=world) for a in VERIFY), "--out", str(out), "--json"]) == 0
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~umask
    assert json.loads(out.read_text())["properties"][0]["estimate"]["samples"] > 0


def test_python_m_cli_maps_bad_input_to_exit_2(tmp_path):
    """Run as `python -m safenav_artifact.cli`, the module is __main__: bad input must still exit 2, one line."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "safenav_artifact.cli", "verify", "--model", "missing.onnx",
                        "--theta", "0"], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "missing.onnx" in r.stderr
