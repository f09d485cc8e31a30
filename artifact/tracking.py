"""wandb for the evaluation and verification steps (training logs its own run, see train_logging).

Offline unless the user's WANDB_MODE says otherwise; nothing at all when wandb is
not installed or WANDB_MODE=disabled. Runs are grouped by method, with seed and
stage in the config, so `wandb sync` shows the methods side by side. The report
reads the local files, never wandb.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from safenav_recipes.train_logging import wandb_and_mode


def log_step_summary(out: Path, job_type: str, method: str, seed: int, config: dict[str, Any],
                     metrics: dict[str, float]) -> bool:
    """Log one step's summary metrics as a wandb run; returns whether anything was logged."""
    found = wandb_and_mode()
    if found is None:
        return False
    wandb, mode = found
    folder = Path(out) / "wandb-runs"
    folder.mkdir(parents=True, exist_ok=True)
    run = wandb.init(project=os.environ.get("WANDB_PROJECT", "safenav-curriculum"), mode=mode, group=method,
                     name=f"{method}-seed{seed}-{job_type}", job_type=job_type, dir=str(folder), reinit="create_new",
                     config={**config, "method": method, "seed": seed, "stage": job_type},
                     settings=wandb.Settings(silent=True))
    run.log(metrics)
    run.summary.update(metrics)
    run.finish()
    return True
