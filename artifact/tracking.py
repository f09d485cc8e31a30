"""wandb runs of the pipeline's steps, and a reader for the offline runs on disk.

Training logs its own run (safenav_recipes.train_logging), one point per PPO
update; the evaluation and verification steps log their summaries here. All runs
are offline unless the user's WANDB_MODE says otherwise, and absent with
WANDB_MODE=disabled. Runs are grouped "<profile>/<method>" with job types train, states,
evaluate and verify, so the wandb UI shows the methods of one profile side by
side once the runs are synced. The report reads the local files, never wandb.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path
from typing import Any

from safenav_recipes.train_logging import finish_wandb, wandb_and_mode, wandb_settings


def log_step_summary(out: Path, job_type: str, method: str, seed: int, config: dict[str, Any],
                     metrics: dict[str, float], group: str | None = None) -> bool:
    """Log one step's summary metrics as a wandb run; returns whether anything was logged."""
    found = wandb_and_mode()
    if found is None:
        return False
    wandb, mode = found
    folder = Path(out) / "wandb-runs"
    folder.mkdir(parents=True, exist_ok=True)
    run = wandb.init(project=os.environ.get("WANDB_PROJECT", "safenav-curriculum"), mode=mode,
                     group=group or method, name=f"{method}-seed{seed}-{job_type}", job_type=job_type,
                     dir=str(folder), reinit="create_new",
                     config={**config, "method": method, "seed": seed, "stage": job_type},
                     settings=wandb_settings(wandb))
    run.log(metrics)
    run.summary.update(metrics)
    finish_wandb(run, out)
    return True


def pipeline_group(out: Path, method: str) -> str:
    """"<profile>/<method>" for a pipeline folder (its manifest names the profile; else the folder's name)."""
    manifest = Path(out) / "manifest.json"
    try:
        profile = json.loads(manifest.read_text())["profile"]["name"]
    except (OSError, ValueError, KeyError, TypeError):
        profile = Path(out).name
    return f"{profile}/{method}"


def offline_runs(folder: Path) -> list[Path]:
    """The offline wandb run folders under `folder`, sorted."""
    return sorted(p for p in Path(folder).rglob("offline-run-*") if p.is_dir())


def sync_hint(folder: Path) -> str | None:
    """One line saying where the offline runs are and how to upload them, or None when there are none."""
    runs = offline_runs(folder)
    if not runs:
        return None
    return (f"wandb: {len(runs)} offline run(s) under {folder}; upload them with "
            f"`find {folder} -type d -name 'offline-run-*' -exec wandb sync {{}} +`")


# -- reading an offline run -----------------------------------------------------------

_BLOCK = 32 * 1024  # the .wandb file is a LevelDB-style log: 32 KiB blocks of framed records
_FULL, _FIRST, _MIDDLE, _LAST = 1, 2, 3, 4


def read_offline_run(run_dir: Path) -> dict[str, Any]:
    """What an offline run holds: {"group", "job_type", "name", "config", "history", "summary", "exited"}.

    Reads the run's .wandb file with wandb's own record definitions (protobuf), so a
    user can check what was logged without uploading anything.
    """
    from wandb.proto import wandb_internal_pb2 as pb

    files = sorted(Path(run_dir).glob("run-*.wandb"))
    if not files:
        raise FileNotFoundError(f"{run_dir}: no run-*.wandb file")
    out: dict[str, Any] = {"group": None, "job_type": None, "name": None, "config": {}, "history": [],
                           "summary": {}, "exited": False}
    for raw in _records(files[0].read_bytes()):
        rec = pb.Record()
        rec.ParseFromString(raw)
        kind = rec.WhichOneof("record_type")
        if kind == "run":
            out.update(group=rec.run.run_group, job_type=rec.run.job_type, name=rec.run.display_name)
            out["config"].update(_items(rec.run.config.update))
        elif kind == "config":
            out["config"].update(_items(rec.config.update))
        elif kind == "history":
            out["history"].append(_items(rec.history.item))
        elif kind == "summary":
            out["summary"].update(_items(rec.summary.update))
        elif kind == "exit":
            out["exited"] = True
    return out


def _items(items: Any) -> dict[str, Any]:
    # A key is either `key` or, for names with a slash, the parts in `nested_key`.
    return {i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in items}


def _records(data: bytes) -> list[bytes]:
    if data[:4] != b":W&B":
        raise ValueError("not a wandb run file")
    records, pending, pos = [], b"", 7  # 7-byte file header: magic, identifier, version
    while pos + 7 <= len(data):
        left = _BLOCK - pos % _BLOCK
        if left < 7:  # a block's tail too short for a record header is padding
            pos += left
            continue
        _crc, length, kind = struct.unpack("<IHB", data[pos:pos + 7])
        chunk = data[pos + 7:pos + 7 + length]
        pos += 7 + length
        if kind == _FULL:
            records.append(chunk)
        elif kind == _FIRST:
            pending = chunk
        elif kind == _MIDDLE:
            pending += chunk
        elif kind == _LAST:
            records.append(pending + chunk)
    return records
