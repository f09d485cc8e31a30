"""What a training run reports: episode statistics, metrics.csv, wandb (when installed), a progress bar.

CSV is always written (one row per PPO batch). wandb runs too, offline unless the
user's WANDB_MODE says otherwise, and not at all with WANDB_MODE=disabled or
WANDB_DISABLED=true. It is quiet: wandb's own console lines are off, and the
commands print one line saying where the offline runs are and how to sync them.

The run is written with wandb.init directly rather than TorchRL's WandbLogger:
that logger switches WANDB_MODE for the whole process once it has started and
records the machine's editable source paths in the run's config.
"""

from __future__ import annotations

import csv
import os
import re
import sys
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

CSV_FIELDS = ("step", "stage", "room", "episodes", "rolling_success", "rolling_collision", "rolling_timeout",
              "rolling_return", "overall_success", "overall_collision", "overall_timeout",
              "loss_objective", "loss_critic", "loss_entropy", "entropy", "kl", "clip_fraction",
              "steps_per_s", "collect_s", "update_s")
WINDOW = 100  # episodes in the rolling rates (the paper's "last 100 episodes" of a success rate)


class EpisodeStats:
    """Rolling (last 100 episodes, per stage) and overall outcome rates, from collector batches."""

    def __init__(self, num_envs: int):
        self.running = np.zeros(num_envs)  # return of each slot's episode so far
        self.window: deque = deque(maxlen=WINDOW)  # (outcome, return); outcome: safenav.world's OUTCOME_* code
        # Whole run: episodes at index 0, then the episodes of each outcome at its code (1 success, 2 collision,
        # 3 timeout).
        self.totals = np.zeros(4, np.int64)

    def new_stage(self, num_envs: int) -> None:
        self.running = np.zeros(num_envs)
        self.window.clear()

    def update(self, data) -> list[tuple[int, int]]:
        """Fold one [N, T] TorchRL batch in; the episodes that ended in it (see `update_arrays`)."""
        shape = data.shape
        return self.update_arrays(*(data["next", k].reshape(shape).numpy()
                                    for k in ("reward", "done", "success", "collision")))

    def update_arrays(self, reward: np.ndarray, done: np.ndarray, success: np.ndarray,
                      collision: np.ndarray) -> list[tuple[int, int]]:
        """Fold one batch in, (N, T) arrays, time step by time step; the ended episodes as (t, outcome),
        in the order they ended (by time step, then slot)."""
        # Imported here, not at the top: artifact.tracking imports this module without the simulator.
        from safenav.world import OUTCOME_COLLISION, OUTCOME_SUCCESS, OUTCOME_TIMEOUT

        reward = reward.astype(np.float64)
        ended = []
        for t in range(reward.shape[1]):
            self.running += reward[:, t]
            for k in np.flatnonzero(done[:, t]):
                outcome = OUTCOME_SUCCESS if success[k, t] else OUTCOME_COLLISION if collision[k, t] else OUTCOME_TIMEOUT
                self.window.append((outcome, float(self.running[k])))
                self.totals[0] += 1
                self.totals[outcome] += 1
                self.running[k] = 0.0
                ended.append((t, outcome))
        return ended

    def rates(self) -> dict[str, float]:
        from safenav.world import OUTCOME_COLLISION, OUTCOME_SUCCESS, OUTCOME_TIMEOUT

        n = len(self.window)
        out = np.array([o for o, _ in self.window])
        tot = max(int(self.totals[0]), 1)
        nan = float("nan")
        return {
            "episodes": int(self.totals[0]),
            "rolling_success": float(np.mean(out == OUTCOME_SUCCESS)) if n else nan,
            "rolling_collision": float(np.mean(out == OUTCOME_COLLISION)) if n else nan,
            "rolling_timeout": float(np.mean(out == OUTCOME_TIMEOUT)) if n else nan,
            "rolling_return": float(np.mean([r for _, r in self.window])) if n else nan,
            "overall_success": float(self.totals[OUTCOME_SUCCESS] / tot),
            "overall_collision": float(self.totals[OUTCOME_COLLISION] / tot),
            "overall_timeout": float(self.totals[OUTCOME_TIMEOUT] / tot),
        }

    def state_dict(self) -> dict:
        """Tensors and plain data (checkpoints hold nothing else): the window as (outcome, return) pairs, oldest first."""
        import torch

        return {"running": torch.from_numpy(self.running.copy()), "window": [(int(o), float(r)) for o, r in self.window],
                "totals": torch.from_numpy(self.totals.copy())}

    def load_state_dict(self, s: dict) -> None:
        """Put back a `state_dict()` (its arrays as tensors, or as numpy arrays in older checkpoints)."""
        self.running = np.array(_numpy(s["running"]), np.float64)
        self.window = deque([(int(o), float(r)) for o, r in s["window"]], maxlen=WINDOW)
        self.totals = np.array(_numpy(s["totals"]), np.int64)


RULE_EVERY = 100
"""Episodes between two checks of the authors' rule: their `i_episode % 100 == 0`, with i_episode counting every
episode of the room from 0, checks after its 1st, 101st, 201st, ... episode."""


class AuthorsRule:
    """The authors' checkpoint rule (their train_e2e.py and train_CL.py), over one room's episodes.

    Their rolling success is the number of successes among the last WINDOW episodes that ended in a crash
    or at the goal (timeouts never enter the list), divided by WINDOW even while fewer have ended. It is
    checked every RULE_EVERY episodes, timeouts counted; when it is >= `threshold` and >= the best saved so
    far, the networks are saved and it becomes the best. The network they released is the last one saved.
    `saved` keeps that network (state dicts) with where it was saved, so a checkpoint can carry it.
    """

    def __init__(self, threshold: float):
        self.threshold = float(threshold)
        self.episodes = 0  # of this room, timeouts included
        self.window: deque = deque(maxlen=WINDOW)  # 1 goal, 0 crash
        self.best = 0.0
        self.checks = self.fired = 0
        self.saved: dict | None = None  # {"episode", "rolling_success", "step", "meta", "actor", "critic"}

    def observe(self, outcomes: list[int]) -> tuple[int, float] | None:
        """Fold ended episodes in (safenav.world OUTCOME_* codes, in the order they ended); (episode,
        rolling success) of the last check among them that saves, None when none does."""
        from safenav.world import OUTCOME_SUCCESS, OUTCOME_TIMEOUT

        fire = None
        for outcome in outcomes:
            if outcome != OUTCOME_TIMEOUT:
                self.window.append(int(outcome == OUTCOME_SUCCESS))
            self.episodes += 1
            if (self.episodes - 1) % RULE_EVERY == 0:
                self.checks += 1
                success = sum(self.window) / WINDOW
                if success >= self.threshold and success >= self.best:
                    self.best, fire = success, (self.episodes, success)
                    self.fired += 1
        return fire

    def save(self, episode: int, success: float, step: int, nets: dict[str, Any]) -> dict[str, Any]:
        """Keep `nets` ({"meta", "actor", "critic"}: modules) as the rule's network; the checkpoint payload."""
        self.saved = {"episode": episode, "rolling_success": success, "step": step, "meta": dict(nets["meta"]),
                      "actor": {k: v.detach().clone() for k, v in nets["actor"].state_dict().items()},
                      "critic": {k: v.detach().clone() for k, v in nets["critic"].state_dict().items()}}
        return self.payload()

    def payload(self) -> dict[str, Any]:
        """The saved network as `save_checkpoint` arguments: meta, actor and critic state dicts, the rule's record."""
        s = self.saved
        return {"meta": s["meta"], "actor": s["actor"], "critic": s["critic"],
                "authors_rule": {"threshold": self.threshold, "episode": s["episode"],
                                 "rolling_success": s["rolling_success"], "step": s["step"]}}

    def summary(self) -> dict[str, Any]:
        """What done.json records: the threshold, the checks, and where the kept network was saved (None: never)."""
        s = self.saved
        return {"threshold": self.threshold, "episodes": self.episodes, "checks": self.checks, "fired": self.fired,
                "best": self.best, "saved": None if s is None else
                {k: s[k] for k in ("episode", "rolling_success", "step")}}

    def state_dict(self) -> dict[str, Any]:
        """Tensors and plain data: everything the rule's future depends on."""
        return {"threshold": self.threshold, "episodes": self.episodes, "window": list(self.window),
                "best": self.best, "checks": self.checks, "fired": self.fired, "saved": self.saved}

    def load_state_dict(self, s: dict[str, Any]) -> None:
        self.threshold, self.episodes, self.best = float(s["threshold"]), int(s["episodes"]), float(s["best"])
        self.window = deque((int(v) for v in s["window"]), maxlen=WINDOW)
        self.checks, self.fired, self.saved = int(s["checks"]), int(s["fired"]), s["saved"]


def _numpy(x: Any) -> np.ndarray:
    return x.numpy() if hasattr(x, "numpy") else np.asarray(x)


class RunLog:
    """metrics.csv plus, when available, a wandb run; `resume_step` drops rows logged after a checkpoint."""

    def __init__(self, out: Path, config: dict[str, Any], *, resume_step: int | None, group: str | None = None):
        self.path = Path(out) / "metrics.csv"
        if resume_step is not None and self.path.exists():
            _truncate(self.path, resume_step)
        else:
            with open(self.path, "w", newline="") as f:
                csv.writer(f).writerow(CSV_FIELDS)
        self.wandb = _start_wandb(Path(out), config, group)

    def log(self, row: dict[str, Any]) -> None:
        with open(self.path, "a", newline="") as f:
            csv.writer(f).writerow([_fmt(row.get(k, "")) for k in CSV_FIELDS])
        if self.wandb is not None:
            self.wandb.config.update({"stage": row["stage"], "room": row["room"]}, allow_val_change=True)
            self.wandb.log({k: v for k, v in row.items() if k != "room"}, step=int(row["step"]))

    def close(self) -> None:
        if self.wandb is not None:
            finish_wandb(self.wandb, self.path.parent)


def progress_bar(total: int, initial: int, quiet: bool):
    """tqdm with steps/s and time left; off when quiet or when stderr is not a terminal."""
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="step", unit_scale=True, dynamic_ncols=True,
                disable=quiet or not sys.stderr.isatty(), smoothing=0.1)


def wandb_and_mode() -> tuple[Any, str] | None:
    """(the wandb module, its mode), or None when the user disabled it; offline unless WANDB_MODE says."""
    mode = os.environ.get("WANDB_MODE", "offline")
    if mode == "disabled" or os.environ.get("WANDB_DISABLED", "").lower() in ("1", "true", "yes"):
        return None
    import wandb  # imported here: it costs about a second, and --help must not pay it

    return wandb, mode


def wandb_settings(wandb: Any) -> Any:
    """Quiet runs: no banner, no console capture (the progress bar and the CSV are the console), and no
    system metadata, which names this machine's paths (command line, interpreter, checkout); the step
    records say which code and machine made a run."""
    return wandb.Settings(silent=True, console="off", x_disable_meta=True, disable_git=True)


def finish_wandb(run: Any, folder: Path) -> None:
    """Finish a run and keep its files free of this machine's paths: wandb's own logs name the run's folder
    absolutely, so they are rewritten relative to `folder`, and the link into wandb's cache is removed."""
    files = getattr(run, "dir", None)  # <run folder>/files; a run object without one has no logs here
    run.finish()
    if not files:
        return
    logs = Path(files).parent / "logs"
    roots = sorted({os.path.abspath(folder), str(Path(folder).resolve())}, key=len, reverse=True)
    for log in logs.iterdir() if logs.is_dir() else ():
        if log.is_symlink():
            log.unlink()
        elif log.suffix == ".log":
            text = log.read_text(errors="replace")
            for root in roots:
                text = text.replace(root, ".")
            log.write_text(text)


def _start_wandb(out: Path, config: dict[str, Any], group: str | None):
    found = wandb_and_mode()
    if found is None:
        return None
    wandb, mode = found
    method = re.sub(r"[^A-Za-z0-9_-]", "_", config["curriculum"]["name"])  # a user file's name may hold anything
    return wandb.init(project=os.environ.get("WANDB_PROJECT", "safenav-curriculum"), mode=mode,
                      group=group or method, name=f"{method}-seed{config['seed']}",
                      id=f"{method}-s{config['seed']}-{config['config_hash'][:8]}", resume="allow",
                      # "out" is this machine's path to the run folder, which holds the wandb run itself.
                      config={**{k: v for k, v in config.items() if k != "out"}, "method": method},
                      dir=str(out), job_type="train",
                      tags=[config.get("preset", "paper"), config.get("profile", "quick")],
                      settings=wandb_settings(wandb))


def _truncate(path: Path, step: int) -> None:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    keep = [rows[0]] + [r for r in rows[1:] if r and int(r[0]) <= step]
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(keep)


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return f"{v:.6g}"
    return v

