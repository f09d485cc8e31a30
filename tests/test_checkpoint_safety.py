"""Opening a checkpoint never runs code: a crafted file is refused by every command that opens one,
committed (older-format) checkpoints still load through the same safe path with identical tensors,
and the source tree holds no unsafe loader."""

from __future__ import annotations

import ast
import builtins
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

os.environ["WANDB_MODE"] = "disabled"

from safenav_recipes.checkpoint import LEGACY_NUMPY_GLOBALS, CheckpointError, check_plain, load_checkpoint  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ARTIFACT = str(Path(sys.executable).parent / "artifact")
COMMITTED = ROOT / "results" / "quick" / "runs" / "tol-s1" / "checkpoints" / "best-1.pt"


class _Payload:
    """Unpickled, it runs `code` (here: writes a marker file)."""

    def __init__(self, code: str):
        self.code = code

    def __reduce__(self):
        return (builtins.exec, (self.code,))


def craft(path: Path, marker: Path) -> Path:
    """A real checkpoint (weights, meta) with a `__reduce__` payload tucked into its meta."""
    data = torch.load(COMMITTED, weights_only=True)
    data["meta"]["note"] = _Payload(f"open({str(marker)!r}, 'w').write('the payload ran')")
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        torch.save(data, f)
    return path


def one_error_line(stderr: str, name: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    assert name in lines[0] and "refused" in lines[0], lines[0]
    return lines[0]


def test_the_payload_is_real(tmp_path):
    """Control: an unrestricted load of the crafted file does run its payload."""
    marker = tmp_path / "marker"
    evil = craft(tmp_path / "evil.pt", marker)
    code = f"import torch; torch.load({str(evil)!r}, weights_only=False)"
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
    assert marker.read_text() == "the payload ran"


def _train_resume(d: Path, evil_name: str) -> tuple[list[str], list[Path]]:
    craft(d / "run" / "checkpoints" / "last.pt", d / "marker")
    return (["train", "--method", "tol", "--profile", "quick", "--out", str(d / "run"), "--resume", "--quiet"],
            [d / "run" / "config.json", d / "run" / "metrics.csv", d / "run" / "done.json"])


COMMANDS = {
    "evaluate": lambda d, f: (["evaluate", f, "--rooms", "finalEnv", "--seeds", "0", "--episodes", "2",
                               "--out", str(d / "eval")], [d / "eval"]),
    "verify": lambda d, f: (["verify", "--model", f, "--theta", "all", "--out", str(d / "v.json")], [d / "v.json"]),
    "export-onnx": lambda d, f: (["export-onnx", f, str(d / "out.onnx")], [d / "out.onnx"]),
    "train --resume": _train_resume,
}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_crafted_checkpoint_refused_by_every_command(tmp_path, command):
    marker = tmp_path / "marker"
    evil = craft(tmp_path / "evil.pt", marker)
    args, outputs = COMMANDS[command](tmp_path, str(evil))
    r = subprocess.run([ARTIFACT, *args], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    one_error_line(r.stderr, "last.pt" if command.startswith("train") else "evil.pt")
    assert not marker.exists(), "the payload ran"
    assert not any(p.exists() for p in outputs), [str(p) for p in outputs if p.exists()]


def test_crafted_checkpoint_refused_by_pipeline_steps(tmp_path):
    """The evaluate and verify steps of reproduce-all, over a results folder whose best checkpoint is crafted."""
    from safenav_artifact.pipeline import Pipeline, Step, StepFailed
    from safenav_artifact.steps import evaluate_step, verify_step
    from safenav_recipes.evaluation import EvaluationError

    out, marker = tmp_path / "results", tmp_path / "marker"
    ckpts = out / "runs" / "tol-s0" / "checkpoints"
    craft(ckpts / "best-1.pt", marker)
    (ckpts / "best.json").write_text(json.dumps([{"file": "best-1.pt", "step": 60000, "rolling_success": 1.0}]))
    ev = {"run": "tol-s0", "model": "best", "rooms": ["finalEnv"], "eval_seeds": [0], "episodes": 2}
    ver = {"run": "tol-s0", "models": 1, "half_width": 0.01, "confidence": 0.99, "bracket_boxes": 10,
           "estimate_seed": 0}
    for step, config, error in ((evaluate_step, ev, EvaluationError), (verify_step, ver, CheckpointError)):
        with pytest.raises(error, match="best-1.pt: refused: its pickle asks for") as e:
            step(config, out)
        assert "\n" not in str(e.value)
    with pytest.raises(StepFailed, match="best-1.pt: refused"):  # and as a step of the pipeline itself
        Pipeline([Step("evaluate/tol-s0", "safenav_artifact.steps:evaluate_step", ev)], out).run()
    assert not marker.exists(), "the payload ran"
    assert not (out / "eval").exists() and not (out / "verify").exists()


def test_damaged_and_foreign_files_get_one_line_errors(tmp_path):
    good = COMMITTED.read_bytes()
    cases = {"half.pt": good[: len(good) // 2], "text.pt": b"not a checkpoint",
             "pickle.pt": __import__("pickle").dumps({"format": "safenav-checkpoint-v1"})}
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(CheckpointError, match=f"{name}: not a readable checkpoint") as e:
            load_checkpoint(tmp_path / name)
        assert "\n" not in str(e.value)
    with open(tmp_path / "other.pt", "wb") as f:
        torch.save({"weights": torch.zeros(2)}, f)
    with pytest.raises(CheckpointError, match="not a safenav-checkpoint-v1 file"):
        load_checkpoint(tmp_path / "other.pt")


# -- real checkpoints --------------------------------------------------------------

def _identical(a, b) -> bool:
    import numpy as np

    if isinstance(a, dict):
        return type(a) is type(b) and a.keys() == b.keys() and all(_identical(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_identical(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, torch.Tensor):
        return (isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape
                and a.stride() == b.stride() and a.numpy().tobytes() == b.numpy().tobytes())  # NaN too
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
    return a == b or (a != a and b != b)  # NaN floats in best lists and stats


@pytest.mark.parametrize("rel", [
    "quick/runs/tol-s1/checkpoints/best-1.pt", "quick/runs/tol-s1/checkpoints/last.pt",
    "quick/runs/ft-s0/checkpoints/stage-1-intEnv.pt", "paper/runs/e2e-s2/checkpoints/last.pt",
    "paper/runs/tol-s0/checkpoints/stage-0-baseEnv.pt", "paper/runs/ft-s1/checkpoints/best-3.pt",
])
def test_committed_checkpoints_load_safely_and_identically(rel):
    """Files written before the all-tensor format: the safe path gives exactly what an unrestricted load gives."""
    path = ROOT / "results" / rel
    trusted = torch.load(path, map_location="cpu", weights_only=False)  # our own committed files
    assert _identical(trusted, load_checkpoint(path))


def test_new_checkpoints_hold_only_tensors_and_plain_data(tmp_path):
    """A fresh training checkpoint (optimizer, RNGs, in-flight episodes, statistics) loads with no allowlist."""
    from safenav_recipes.train import TrainConfig, train

    cur = tmp_path / "c.toml"
    cur.write_text('name = "c"\n[[stages]]\nroom = "intEnv"\nsteps = 1200\nfreeze = []\n')
    train(TrainConfig(method=str(cur), profile="paper", num_envs=20, frames_per_batch=600, minibatch=300, epochs=1,
                      checkpoint_every=600, out=str(tmp_path / "r")), quiet=True, stop_after=600)
    data = torch.load(tmp_path / "r" / "checkpoints" / "last.pt", weights_only=True)  # no safe_globals
    assert {"optimizer", "torch_rng", "episodes", "stats", "best", "config"} <= set(data)
    check_plain(data)
    assert data["episodes"]["world"]["pose"].dtype == torch.float64
    assert _identical(data, load_checkpoint(tmp_path / "r" / "checkpoints" / "last.pt"))
    import numpy as np

    with pytest.raises(TypeError, match=r"checkpoint\['extra'\]\[0\]: numpy.ndarray is not a tensor"):
        check_plain({"extra": [np.zeros(2)]})


def test_legacy_allowlist_is_narrow():
    """Only numpy's array reconstruction and the numeric dtypes of older files: no object dtype, no callables."""
    import numpy as np

    names = {f"{g.__module__}.{g.__qualname__}" for g in LEGACY_NUMPY_GLOBALS}
    assert names == {"numpy._core.multiarray._reconstruct", "numpy.ndarray", "numpy.dtype",
                     "numpy.dtypes.Float64DType", "numpy.dtypes.Float32DType", "numpy.dtypes.Int64DType",
                     "numpy.dtypes.Int8DType", "numpy.dtypes.BoolDType"}
    import io

    buf = io.BytesIO()
    torch.save({"format": "safenav-checkpoint-v1", "x": np.array([{"a": 1}], dtype=object)}, buf)
    buf.seek(0)
    with pytest.raises(Exception, match="ObjectDType|Unsupported|not an allowed"), \
            torch.serialization.safe_globals(LEGACY_NUMPY_GLOBALS):
        torch.load(buf, weights_only=True)


# -- the source tree ----------------------------------------------------------------

_ERRORS = {"UnpicklingError", "PicklingError", "PickleError"}  # importing an exception class loads nothing
UNSAFE_MODULES = {"pickle", "_pickle", "cPickle", "dill", "cloudpickle", "marshal", "shelve", "joblib"}


def unsafe_uses(source: str, filename: str = "<source>") -> list[str]:
    """Loaders that can run code from a file: pickle and friends, torch.load without weights_only=True,
    eval/exec, yaml.load without a safe loader, numpy loads with allow_pickle, pandas read_pickle."""
    tree = ast.parse(source, filename)
    alias: dict[str, str] = {}  # local name -> module it stands for
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                alias[a.asname or a.name.split(".")[0]] = a.name if a.asname else a.name.split(".")[0]
                if a.name.split(".")[0] in UNSAFE_MODULES:
                    found.append(f"{filename}:{node.lineno}: import {a.name}")
        elif isinstance(node, ast.ImportFrom) and node.module:
            if node.module.split(".")[0] in UNSAFE_MODULES and not all(a.name in _ERRORS for a in node.names):
                found.append(f"{filename}:{node.lineno}: from {node.module} import ...")
            for a in node.names:
                alias[a.asname or a.name] = f"{node.module}.{a.name}"

    def dotted(f: ast.expr) -> str:
        if isinstance(f, ast.Name):
            return alias.get(f.id, f.id)
        if isinstance(f, ast.Attribute):
            return f"{dotted(f.value)}.{f.attr}"
        return "?"

    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        name = dotted(node.func)
        kw = {k.arg: k.value for k in node.keywords if k.arg}
        const = {k: v.value for k, v in kw.items() if isinstance(v, ast.Constant)}.get
        where = f"{filename}:{node.lineno}: {name}"
        if name in ("eval", "exec", "builtins.eval", "builtins.exec"):
            found.append(where)
        elif name == "torch.load" and const("weights_only") is not True:
            found.append(f"{where} without weights_only=True")
        elif name in ("yaml.load", "yaml.load_all") and dotted(kw.get("Loader", ast.Name("?"))) not in (
                "yaml.SafeLoader", "yaml.CSafeLoader"):
            found.append(f"{where} without a safe Loader")
        elif name in ("yaml.unsafe_load", "yaml.full_load", "yaml.unsafe_load_all", "yaml.full_load_all"):
            found.append(where)
        elif name in ("numpy.load", "np.load") and const("allow_pickle") not in (None, False):
            found.append(f"{where} with allow_pickle")
        elif name.endswith(".read_pickle") or name in ("torch.serialization.add_safe_globals",):
            found.append(where)
    return found


def test_scanner_finds_unsafe_loaders():
    bad = """
import pickle
from pickle import loads
from pickle import UnpicklingError
import torch as th
import numpy as np
import yaml
from joblib import load
th.load(p)
th.load(p, weights_only=False)
eval(text)
yaml.load(f)
yaml.load(f, Loader=yaml.Loader)
np.load(p, allow_pickle=True)
pd.read_pickle(p)
"""
    assert len(unsafe_uses(bad)) == 10, unsafe_uses(bad)
    good = """
import torch, yaml, numpy as np
torch.load(p, map_location="cpu", weights_only=True)
actor.eval()
yaml.safe_load(f)
yaml.load(f, Loader=yaml.SafeLoader)
np.load(p)
"""
    assert unsafe_uses(good) == []


def test_source_tree_has_no_unsafe_loader():
    files = sorted(p for d in ("envs", "recipes", "artifact") for p in (ROOT / d).rglob("*.py"))
    assert len(files) > 20
    found = [u for p in files for u in unsafe_uses(p.read_text(), str(p.relative_to(ROOT)))]
    assert not found, "\n".join(found)
