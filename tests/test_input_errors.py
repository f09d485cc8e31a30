"""One base class for bad input: every input error derives from InputError, and only those exit with 2.

The classes are found by importing every module of the three packages, so a new error
class must be sorted into one of the two lists below before this test passes.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import subprocess
import sys

import pytest

from safenav.errors import InputError

# Errors that mean "the input is wrong": each must derive from InputError.
INPUT_ERRORS = {
    "safenav.room.RoomFileError",
    "safenav.robots.RobotFileError",
    "safenav.preset.PresetFileError",
    "safenav_recipes.checkpoint.CheckpointError",
    "safenav_recipes.authors.AuthorsNetError",
    "safenav_recipes.curriculum.CurriculumError",
    "safenav_recipes.shared_prefix.PrefixError",
    "safenav_recipes.run_lock.OutFolderError",
    "safenav_recipes.run_lock.FolderBusy",
    "safenav_recipes.train_config.ConfigError",
    "safenav_recipes.verification.errors.VerificationInputError",
    "safenav_artifact.compare.CompareError",
    "safenav_artifact.profiles.ProfileError",
    "safenav_recipes.evaluation.config.EvaluationError",
    "safenav_recipes.evaluation.replay.FillError",
    "safenav_artifact.report.data.ReportError",
}
# A failed run or an internal signal, not bad input: none may derive from InputError.
OTHER_ERRORS = {
    "safenav_recipes.utils_ppo.TrainingError",
    "safenav_recipes.export_onnx.ExportMismatch",
    "safenav_recipes.verification.prove_mode._OutOfTime",
    "safenav_artifact.compare_files._Unreadable",
    "safenav_artifact.pipeline.StepFailed",
}
# Bad input as well, mapped to exit 2 by the commands that run it; a ValueError of its own.
MAPPED_BY_COMMANDS: set[str] = set()


def _project_exceptions() -> dict[str, type]:
    found = {}
    for package in ("safenav", "safenav_recipes", "safenav_artifact"):
        root = importlib.import_module(package)
        for info in pkgutil.walk_packages(root.__path__, f"{package}."):
            module = importlib.import_module(info.name)
            for _, cls in inspect.getmembers(module, inspect.isclass):
                if issubclass(cls, BaseException) and cls.__module__ == info.name:
                    found[f"{cls.__module__}.{cls.__qualname__}"] = cls
    return found


def test_every_error_class_is_sorted_and_input_errors_derive_from_the_base():
    found = _project_exceptions()
    assert "safenav.errors.InputError" in found
    unsorted = set(found) - INPUT_ERRORS - OTHER_ERRORS - MAPPED_BY_COMMANDS - {"safenav.errors.InputError"}
    assert not unsorted, f"sort these into INPUT_ERRORS or OTHER_ERRORS: {sorted(unsorted)}"
    assert not (INPUT_ERRORS | OTHER_ERRORS | MAPPED_BY_COMMANDS) - set(found), "a listed class no longer exists"
    assert [n for n in INPUT_ERRORS if not issubclass(found[n], InputError)] == []
    assert [n for n in OTHER_ERRORS if issubclass(found[n], InputError)] == []
    assert all(issubclass(found[n], ValueError) for n in MAPPED_BY_COMMANDS)


def test_the_cli_name_is_the_base_class():
    from safenav_artifact import cli, errors

    assert errors.BadInput is InputError and cli.BadInput is InputError


@pytest.mark.parametrize("first", ["safenav", "safenav_recipes.errors"])
def test_one_class_in_every_import_order_and_no_gymnasium_for_the_light_path(first):
    code = (f"import sys, {first}; import safenav_recipes.errors as r; "
            "light = 'gymnasium' not in sys.modules; import safenav, safenav.errors; "
            "assert r.InputError is safenav.errors.InputError is safenav.InputError; print(light)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ("True" if first == "safenav_recipes.errors" else "False")


def test_missing_model_exits_2_with_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "safenav_artifact.cli", "verify", "--model", "missing.onnx",
                           "--theta", "0"], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == ["error: missing.onnx: checkpoint not found"]


def _summarize_raising(error: str) -> subprocess.CompletedProcess:
    """`artifact summarize` in a fresh interpreter, its command replaced by one that raises `error`."""
    code = (f"import sys\nimport safenav_artifact.commands.summarize as s\nfrom safenav_recipes.curriculum import "
            f"CurriculumError\ndef fail(args):\n    raise {error}\ns.run = fail\n"
            "from safenav_artifact.cli import main\nsys.exit(main(['summarize']))\n")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)


def test_an_error_that_is_not_bad_input_keeps_its_traceback_and_exits_1():
    # A plain ValueError, as a bug raises it: not bad input, so Python prints the traceback.
    proc = _summarize_raising("ValueError('a bug, not bad input')")
    assert proc.returncode == 1
    assert proc.stderr.startswith("Traceback (most recent call last):")
    assert proc.stderr.rstrip().endswith("ValueError: a bug, not bad input")


def test_any_module_input_error_exits_2_with_one_line():
    proc = _summarize_raising("CurriculumError('x.toml: needs at least one [[stages]] table')")
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == ["error: x.toml: needs at least one [[stages]] table"]
