"""What an evaluation writes: episodes.parquet, summary.csv and summary.json, each atomically.

summary.json is written last and names the episode file it summarises by its SHA-256, so a
summary never points at a half-written or different table. A results folder names its
checkpoints relative to itself (`relabel`), so its files hold no path of the machine that
made them. Non-finite numbers become null in JSON; floats are written with `repr` in CSV, so
they read back bit for bit.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa
import pyarrow.parquet as pq

from ..atomic import atomic_path, write_json, write_text
from .policies import file_sha256

if TYPE_CHECKING:
    from .run import EvalResult

EPISODES_FILE, SUMMARY_CSV, SUMMARY_JSON = "episodes.parquet", "summary.csv", "summary.json"
SUMMARY_FORMAT = "safenav-evaluation-v1"


def relabel(result: EvalResult, names: dict[str, str]) -> EvalResult:
    """The same result with each checkpoint (path as given -> new name) renamed in every table.

    A results folder names its checkpoints relative to itself, so its files hold no path of
    the machine that made them and are the same bytes wherever the folder was.
    """
    def name(path: str) -> str:
        return names.get(path, path)

    col = result.episodes.schema.get_field_index("checkpoint")
    renamed = pa.array([name(p) for p in result.episodes.column(col).to_pylist()], pa.string())
    meta = {**result.meta, "checkpoints": [{**c, "path": name(c["path"])} for c in result.meta.get("checkpoints", [])]}
    return dataclasses.replace(result, episodes=result.episodes.set_column(col, "checkpoint", renamed),
                               summary=[{**r, "checkpoint": name(r["checkpoint"])} for r in result.summary],
                               meta=meta)


def _csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def _json_safe(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_safe(x) for x in v]
    return v


def summary_document(result: EvalResult, episodes_sha256: str | None = None) -> dict[str, Any]:
    """The summary as one JSON-ready dict (non-finite numbers become null)."""
    doc = {**result.meta, "summary": result.summary}
    if episodes_sha256 is not None:
        doc["episodes_file"], doc["episodes_sha256"] = EPISODES_FILE, episodes_sha256
    return _json_safe(doc)


def write_results(result: EvalResult, out_dir: str | Path) -> dict[str, Path]:
    """Write episodes.parquet, summary.csv and summary.json into `out_dir`, each atomically."""
    return rewrite_results(out_dir, result.episodes, result.summary, result.meta)


def rewrite_results(out_dir: str | Path, episodes: pa.Table, summary: list[dict[str, Any]],
                    meta: dict[str, Any]) -> dict[str, Path]:
    """Write an episode table, its summary rows and the record of how they were made (summary.json's other
    keys) into `out_dir`, each file atomically, summary.json last."""
    out = Path(out_dir)
    paths = {"episodes": out / EPISODES_FILE, "summary_csv": out / SUMMARY_CSV, "summary_json": out / SUMMARY_JSON}
    with atomic_path(paths["episodes"]) as tmp:
        pq.write_table(episodes, tmp)
        digest = file_sha256(tmp)
    write_text(paths["summary_csv"], _csv(summary))
    # Written last: a summary.json names the episode file (by hash) that it summarises.
    doc = {**meta, "summary": summary, "episodes_file": EPISODES_FILE, "episodes_sha256": digest}
    write_json(paths["summary_json"], _json_safe(doc))
    umask = os.umask(0)
    os.umask(umask)
    for p in paths.values():  # the temporary files were private (mkstemp); results are for reading
        p.chmod(0o666 & ~umask)
    return paths
