"""Faults with real processes and real signals: SIGKILL mid-write, a killed pipeline, two writers in one folder.

To kill a process at an exact point of a write (not wherever a timer lands), `_KILL_AT`
runs the real command line in a process that sends itself SIGKILL when it is about to
rename its n-th temporary file onto a given name: the temporary file is complete, the
rename has not happened, and nothing of the process survives to clean up.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from safenav_artifact.cli import main
from safenav_recipes.checkpoint import load_checkpoint
from safenav_recipes.run_lock import LOCK_NAME, hold_folder

TESTS = Path(__file__).resolve().parent
ENV = {**os.environ, "WANDB_MODE": "disabled", "PYTHONWARNINGS": "ignore",
       "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}


@pytest.fixture(autouse=True)
def _no_wandb(monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "disabled")  # the in-process runs too; only for this module's tests

_KILL_AT = r"""
import os, signal, sys
name, nth = sys.argv[1], int(sys.argv[2])
seen, real = 0, os.replace
def replace(src, dst, *args, **kwargs):
    global seen
    if os.path.basename(dst) == name:
        seen += 1
        if seen == nth:
            os.kill(os.getpid(), signal.SIGKILL)
    return real(src, dst, *args, **kwargs)
os.replace = replace
from safenav_artifact.cli import main
sys.exit(main(sys.argv[3:]))
"""

# A reproduce-all of two steps that start, say so, and wait for the test's go.
_TINY_PIPELINE = r"""
import sys
from safenav_artifact import steps
from safenav_artifact.cli import main
from safenav_artifact.pipeline import Step
steps.build_steps = lambda profile: [Step(f"wait/{n}", "pipeline_steps:wait_for_release", {"name": n}) for n in "ab"]
sys.exit(main(["reproduce-all", "--profile", "quick", "--jobs", "2", "--out", sys.argv[1]]))
"""


def _train_args(tmp: Path, out: Path, steps: int) -> list[str]:
    cur = tmp / f"c{steps}.toml"
    cur.write_text(f'name = "tiny"\n[[stages]]\nroom = "baseEnv"\nsteps = {steps}\nfreeze = []\n')
    return ["train", "--curriculum", str(cur), "--profile", "paper", "--num-envs", "20", "--frames-per-batch", "300",
            "--minibatch", "150", "--epochs", "1", "--checkpoint-every", "300", "--quiet", "--out", str(out)]


def _wait_for(cond, proc: subprocess.Popen, what: str, timeout: float = 240) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if proc.poll() is not None:
            raise AssertionError(f"the process ended (exit {proc.returncode}) before {what}: "
                                 f"{proc.stderr.read() if proc.stderr else ''}")
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def _alive(pid: int) -> bool:
    """Running or sleeping (a zombie waiting to be reaped has ended)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


def _weights(path: Path) -> dict[str, torch.Tensor]:
    data = load_checkpoint(path)
    return {f"{net}.{k}": v for net in ("actor", "critic") for k, v in data[net].items()}


# -- training ------------------------------------------------------------------


def test_kill_during_a_checkpoint_write_then_resume(tmp_path):
    """SIGKILL while last.pt is being replaced: the old one stays whole, and --resume ends as a run with no kill."""
    out = tmp_path / "killed"
    args = _train_args(tmp_path, out, 1200)
    proc = subprocess.run([sys.executable, "-c", _KILL_AT, "last.pt", "2", *args], env=ENV, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    ckpt = out / "checkpoints"
    assert list(ckpt.glob(".last.pt.*.tmp")), "the kill did not land inside the write"
    assert load_checkpoint(ckpt / "last.pt")["step"] == 300  # the previous checkpoint, intact
    assert not (out / "done.json").exists()

    assert main([*args, "--resume"]) == 0
    assert not list(ckpt.glob(".*.tmp")), "a half-written file survived the resume"
    assert not (out / LOCK_NAME).exists()
    ref = tmp_path / "reference"
    assert main(_train_args(tmp_path, ref, 1200)) == 0
    a, b = _weights(ckpt / "last.pt"), _weights(ref / "checkpoints" / "last.pt")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), "resumed weights differ"
    steps = [r.split(",")[0] for r in (out / "metrics.csv").read_text().splitlines()[1:]]
    assert steps == ["300", "600", "900", "1200"], "every update logged once"


def test_a_second_trainer_in_one_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    args = _train_args(tmp_path, out, 1800)
    first = subprocess.Popen([sys.executable, "-m", "safenav_artifact.cli", *args], env=ENV,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        lock = out / LOCK_NAME
        _wait_for(lambda: lock.exists() and lock.read_text().strip() == str(first.pid), first, "the lock")
        capsys.readouterr()
        assert main(args) == 2  # same seed: the rows would all be doubled
        err = capsys.readouterr().err.splitlines()
        assert err == [f"error: {out} is being written by another process (pid {first.pid}); "
                       "wait for it to finish, or pick another output folder"]
        assert main([*args, "--seed", "1", "--resume"]) == 2  # nor a different run into the same folder
        assert first.wait(timeout=300) == 0, first.stderr.read()
    finally:
        first.kill()
    steps = [r.split(",")[0] for r in (out / "metrics.csv").read_text().splitlines()[1:]]
    assert steps == [str(300 * k) for k in range(1, 7)], "rows of one run, once each"
    assert not lock.exists(), "the lock outlived its run"


def test_a_stale_lock_is_taken_over(tmp_path):
    """A holder killed by SIGKILL cannot release: the kernel does (flock), and the next writer takes over."""
    folder = tmp_path / "f"
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time\nfrom safenav_recipes.run_lock import "
                               "hold_folder\nwith hold_folder(sys.argv[1]):\n    print('held', flush=True)\n"
                               "    time.sleep(600)\n", str(folder)], stdout=subprocess.PIPE, text=True, env=ENV)
    try:
        assert holder.stdout.readline() == "held\n"
        with pytest.raises(ValueError, match=f"pid {holder.pid}"), hold_folder(folder):
            pass
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert (folder / LOCK_NAME).read_text().strip() == str(holder.pid)  # left behind by the kill
    with hold_folder(folder):
        assert (folder / LOCK_NAME).read_text() == f"{os.getpid()}\n"
    assert not (folder / LOCK_NAME).exists()


def test_a_pipeline_lock_and_its_run_locks_nest(tmp_path):
    """reproduce-all holds its folder while its training steps lock their run folders below it."""
    pipeline, run = tmp_path / "p", tmp_path / "p" / "runs" / "tol-s0"
    with hold_folder(pipeline), hold_folder(run):
        assert (pipeline / LOCK_NAME).exists() and (run / LOCK_NAME).exists()
        with pytest.raises(ValueError, match=f"pid {os.getpid()}"), hold_folder(run):
            pass  # the same folder twice is refused, even within one process
    assert not (pipeline / LOCK_NAME).exists() and not (run / LOCK_NAME).exists()


# -- evaluation ----------------------------------------------------------------


def test_kill_while_writing_evaluation_results_leaves_no_half_file(tmp_path):
    import pyarrow.parquet as pq

    from safenav.preset import PAPER
    from safenav_recipes.checkpoint import save_checkpoint
    from safenav_recipes.policy import mlp

    torch.manual_seed(0)
    ckpt = tmp_path / "actor.pt"
    save_checkpoint(ckpt, actor=mlp(PAPER.sensor.obs_size, PAPER.hidden_layers, PAPER.n_actions), critic=None,
                    meta={"preset": PAPER.name, "obs_size": PAPER.sensor.obs_size, "n_actions": PAPER.n_actions,
                          "hidden": list(PAPER.hidden_layers)})
    out = tmp_path / "eval"
    args = ["evaluate", str(ckpt), "--rooms", "baseEnv", "--seeds", "0", "--episodes", "3", "--num-envs", "3",
            "--workers", "1", "--no-progress", "--json", "--out", str(out)]
    proc = subprocess.run([sys.executable, "-c", _KILL_AT, "summary.csv", "1", *args], env=ENV,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    visible = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    assert visible == ["episodes.parquet"], visible  # written whole; the summaries that name it are not there
    assert pq.read_table(out / "episodes.parquet").num_rows == 3
    assert main(args) == 0  # a rerun completes the folder
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "episodes.parquet", "summary.csv", "summary.json"]


# -- the pipeline --------------------------------------------------------------


def test_a_killed_pipeline_takes_its_workers_and_refuses_a_second_writer(tmp_path, capsys):
    out = tmp_path / "pipeline"
    parent = subprocess.Popen([sys.executable, "-c", _TINY_PIPELINE, str(out)], env=ENV,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    pidfiles = [out / "started-a.pid", out / "started-b.pid"]
    try:
        _wait_for(lambda: all(p.exists() and p.read_text() for p in pidfiles), parent, "both steps to start")
        workers = [int(p.read_text()) for p in pidfiles]
        assert all(_alive(w) for w in workers) and parent.pid not in workers

        capsys.readouterr()
        assert main(["reproduce-all", "--profile", "quick", "--out", str(out)]) == 2
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and f"{out} is being written by another process (pid {parent.pid})" in err[0]
    finally:
        parent.send_signal(signal.SIGKILL)
        parent.wait()

    deadline = time.monotonic() + 5
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [w for w in workers if _alive(w)], "pool workers outlived the killed pipeline"
    (out / "release").write_text("")  # a surviving step would now write its output
    time.sleep(1.0)
    assert not list(out.glob("finished-*")) and not (out / "steps").exists(), "a worker wrote after the kill"
