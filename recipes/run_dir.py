"""A training run's folder: which file holds what, and the rules for keeping them.

    <run>/config.json                   the resolved config, its hash and the curriculum (written at start)
    <run>/metrics.csv                   one row per update (written by train_logging.RunLog)
    <run>/checkpoints/last.pt           every checkpoint_every steps and at every stage end: what --resume reads
    <run>/checkpoints/stage-<i>-<room>.pt   the networks at the end of stage i
    <run>/checkpoints/best-<k>.pt       the N_BEST checkpoints of the last stage by rolling success ...
    <run>/checkpoints/best.json         ... listed best first (file, step, rolling_success)
    <run>/checkpoints/authors-rule.pt   the last network the authors' checkpoint rule saved (learners with the rule)
    <run>/done.json                     the run's summary, written last: the run is finished
    <run>/.lock                         held while a process writes the folder (run_lock)

Training (safenav_recipes.train) and the pipeline (safenav_artifact.steps) both go through
`RunDir`, so the layout and the config-hash check live here only. Importing this module
does not import torch (reports read run folders too); the checkpoint functions are
imported where a checkpoint is read or written.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import shutil
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .atomic import write_json
from .records import without_defaults
from .run_lock import hold_folder

if TYPE_CHECKING:
    from .curriculum import Curriculum
    from .train_config import TrainConfig

N_BEST = 5
"""Best checkpoints kept of the last stage."""

RULE_CHECKPOINT = "authors-rule"
"""The stem of the authors' checkpoint rule's file (an evaluation picks it by this name)."""

_RESUME_KEYS = ("config", "step", "optimizer", "episodes", "torch_rng")


def config_hash(cfg: TrainConfig, curriculum: Curriculum) -> str:
    """sha256 of the canonical JSON of the config (minus `out`) and the resolved curriculum.

    A file the run reads counts by what it holds, not by where it is: a curriculum file by its stages, a
    room file and a robot folder by their bytes. So an edited room or robot is another run, and a study
    folder that moves keeps its runs. Fields added after runs were committed stay out at their defaults
    (safenav_recipes.records), so old runs keep their hashes."""
    d = without_defaults({k: v for k, v in asdict(cfg).items() if k != "out"}, "run")
    d["curriculum"] = curriculum.as_dict()
    if cfg.method.endswith(".toml"):
        d["method"] = curriculum.name  # its stages are d["curriculum"]
    for stage in d["curriculum"]["stages"]:
        if stage["room"].endswith(".toml"):
            stage["room"] = {"file": Path(stage["room"]).name, "sha256": _file_sha(Path(stage["room"]))}
    if cfg.robot is not None:
        d["robot"] = _robot_content(cfg.robot)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()


def _file_sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _robot_content(robot: str) -> dict[str, Any]:
    """A robot (a shipped name or a folder) by name and the bytes of its data files."""
    from safenav.robots import load_robot, robot_folder

    spec = load_robot(robot)
    folder = Path(str(robot_folder(spec)))
    files = sorted(f for f in folder.rglob("*") if f.is_file() and f.suffix not in (".py", ".pyc"))
    return {"name": spec.name, "files": {f.relative_to(folder).as_posix(): _file_sha(f) for f in files}}


class RunDir:
    """One training run's folder (see the module docstring for its files)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.checkpoints = self.path / "checkpoints"
        self.config = self.path / "config.json"
        self.metrics = self.path / "metrics.csv"
        self.done = self.path / "done.json"
        self.last = self.checkpoints / "last.pt"
        self.best_index = self.checkpoints / "best.json"
        self.rule = self.checkpoints / f"{RULE_CHECKPOINT}.pt"

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    def stage(self, index: int, room: str) -> Path:
        """The checkpoint at the end of stage `index` (a room given as a file is named by its stem)."""
        return self.checkpoints / f"stage-{index}-{Path(room).stem}.pt"

    def checkpoint(self, name: str) -> Path:
        """A checkpoint by name: "last", "stage-0-baseEnv", "best-1", ..."""
        return self.checkpoints / f"{name}.pt"

    @contextlib.contextmanager
    def lock(self) -> Iterator[RunDir]:
        """Create the folder if needed and hold its lock (FolderBusy if another process writes it)."""
        with hold_folder(self.path):
            yield self

    # -- config.json and its hash ------------------------------------------------------

    def write_config(self, run_info: dict[str, Any]) -> None:
        write_json(self.config, run_info)

    def discard_if_stale(self, wanted: str) -> bool:
        """Remove the whole folder if its config.json records another config hash (a pipeline's stale cache)."""
        if not self.config.exists() or json.loads(self.config.read_text()).get("config_hash") == wanted:
            return False
        shutil.rmtree(self.path)
        return True

    def resume_state(self, cfg: TrainConfig, curriculum: Curriculum, chash: str) -> dict | None:
        """last.pt's training state, checked to be one and to be of this config; None when there is none."""
        import torch

        from .checkpoint import CheckpointError, load_checkpoint

        if not self.last.exists():
            return None  # killed before the first checkpoint: start from scratch, same result
        path, state = self.last, load_checkpoint(self.last)
        for key in _RESUME_KEYS:
            if key not in state:
                raise CheckpointError(f"{path}: not a resumable training checkpoint (no {key!r})")
        rng, saved = state["torch_rng"], state["config"]
        if not (isinstance(rng, torch.Tensor) and rng.dtype == torch.uint8) or not isinstance(saved, dict) \
                or not isinstance(state["step"], int) or not isinstance(state["episodes"], dict):
            raise CheckpointError(f"{path}: not a resumable training checkpoint (torch_rng, config, step or "
                                  "episodes of the wrong type)")
        if saved.get("config_hash") != chash:
            now = asdict(cfg)
            diff = sorted(k for k in now if k != "out" and saved.get(k) != now[k])
            if saved.get("curriculum") != curriculum.as_dict():
                diff.append("curriculum")
            detail = ", ".join(f"{k}: checkpoint {saved.get(k)!r} vs now {now.get(k, '(stages)')!r}"
                               for k in diff) or "unknown fields"
            raise CheckpointError(f"{path}: refusing to resume with a different configuration ({detail})")
        return state

    # -- checkpoints -----------------------------------------------------------------

    def save(self, nets: dict[str, Any], extra: dict[str, Any], *, stage_end: tuple[int, str] | None) -> None:
        """Write last.pt, and first the stage's own checkpoint when `stage_end` = (index, room)."""
        from .checkpoint import save_checkpoint

        if stage_end is not None:
            save_checkpoint(self.stage(*stage_end), **nets, **extra)
        save_checkpoint(self.last, **nets, **extra)

    def keep_best(self, best: list[dict], step: int, success: float, payload: dict) -> list[dict]:
        """Keep the N_BEST checkpoints of the last stage with the highest rolling success (earlier wins ties)."""
        from .checkpoint import save_checkpoint

        if len(best) >= N_BEST and success <= min(b["rolling_success"] for b in best):
            return best
        used = {b["file"] for b in best}
        if len(best) < N_BEST:
            file = next(f"best-{k}.pt" for k in range(1, N_BEST + 1) if f"best-{k}.pt" not in used)
            kept = list(best)
        else:
            worst = min(best, key=lambda b: (b["rolling_success"], -b["step"]))
            file = worst["file"]
            kept = [b for b in best if b is not worst]
        save_checkpoint(self.checkpoints / file, **payload)
        kept.append({"file": file, "step": step, "rolling_success": success})
        kept.sort(key=lambda b: (-b["rolling_success"], b["step"]))
        write_json(self.best_index, kept)
        return kept

    def clean_after_kill(self, best: list[dict]) -> None:
        """On resume: drop half-written temp files and best files newer than the checkpoint (a run with no kill has none)."""
        for tmp in self.checkpoints.glob(".*.tmp"):
            tmp.unlink()
        write_json(self.best_index, best)
        keep = {b["file"] for b in best}
        for k in range(1, N_BEST + 1):
            f = self.checkpoints / f"best-{k}.pt"
            if f.name not in keep and f.exists():
                f.unlink()

    def best(self, k: int = N_BEST) -> list[Path]:
        """The k best checkpoints of the last stage, best first (best.json is kept sorted)."""
        paths = [self.checkpoints / e["file"] for e in json.loads(self.best_index.read_text())[:k]]
        if not paths:
            raise RuntimeError(f"run {self.path.name} kept no best checkpoints")
        return paths

    # -- done.json ---------------------------------------------------------------------

    def is_done(self) -> bool:
        return self.done.exists()

    def read_done(self) -> dict[str, Any]:
        return json.loads(self.done.read_text())

    def write_done(self, summary: dict[str, Any]) -> None:
        write_json(self.done, summary)
