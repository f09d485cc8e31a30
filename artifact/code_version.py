"""Which code made a record: the checkout's git commit, and which code files differ from it.

Code is not part of a step's key (a refactor that keeps every bit must not recompute days of training);
each record names the code version that made it, and `artifact reproduce-all` says where that differs.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from typing import Any


def code_version(root: Path | None = None) -> str:
    """The git commit of the artifact's checkout (root: this code's own), with "+dirty" when its code
    (CODE_PATHS) has uncommitted changes, or "unknown". A results folder growing in the checkout, or an
    edited doc or test, changes no result and leaves the version clean."""
    root = root or _checkout()
    # Only a source checkout has a commit: an installed package's folder may sit inside another repository.
    if root is None:
        return os.environ.get("ARTIFACT_CODE_VERSION", "unknown")
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS],
                               cwd=root, capture_output=True, text=True, check=True).stdout.strip()
        return commit + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return os.environ.get("ARTIFACT_CODE_VERSION", "unknown")


CODE_PATHS = ("envs", "recipes", "artifact", "pyproject.toml", "constraints.txt")
"""What counts as the artifact's code when two versions are compared (not tests, docs or results)."""


def _checkout() -> Path | None:
    """The source checkout this code runs from, or None (an installed package)."""
    here = Path(__file__).resolve()
    root = here.parents[1]
    return root if here.parent.name == "artifact" and (root / "pyproject.toml").is_file() else None


def code_difference(recorded: str) -> dict[str, Any]:
    """Which files of the code differ between a recorded code version and the code here.

    {"version": recorded, "files": [paths] or None, "note": words}: `files` lists the code files that
    differ between the recorded commit and this checkout's working tree (git); None where no git history
    can say (an installed package, an unknown version, a commit this checkout lacks).
    """
    commit, _, dirty = recorded.partition("+")
    root = _checkout()
    note = " (it also had uncommitted changes, which no record holds)" if dirty else ""
    if root is None or commit == "unknown" or not commit:
        return {"version": recorded, "files": None,
                "note": "no git history here to say which files differ" + note}
    try:
        diff = subprocess.run(["git", "diff", "--name-only", commit, "--", *CODE_PATHS], cwd=root,
                              capture_output=True, text=True, check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        return {"version": recorded, "files": None,
                "note": f"commit {short_version(commit)} is not in this checkout's history" + note}
    # Data files are inputs, hashed into the keys; what is listed here is code.
    code = [f for f in diff if f.endswith(".py") or f in CODE_PATHS]
    return {"version": recorded, "files": code, "note": note.strip(" ()")}


def describe_files(files: list[str], per_package: int = 4) -> str:
    """Changed files by package, e.g. "envs (2): room.py, scene.py; recipes (9): train.py, ... and 5 more"."""
    if not files:
        return "none"
    groups: dict[str, list[str]] = {}
    for f in files:
        top, _, rest = f.partition("/")
        groups.setdefault(top, []).append(rest or top)
    parts = []
    for top, names in groups.items():
        if names == [top]:
            parts.append(top)
            continue
        more = f" and {len(names) - per_package} more" if len(names) > per_package else ""
        parts.append(f"{top} ({len(names)}): {', '.join(names[:per_package])}{more}")
    return "; ".join(parts)


def short_version(version: str) -> str:
    """A code version as people read it: a short commit (and "+dirty")."""
    commit, plus, rest = version.partition("+")
    return (commit[:8] if len(commit) == 40 else commit) + plus + rest
