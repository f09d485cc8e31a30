"""Compare two files of one kind, by what they mean: what `artifact compare` does per file.

A file whose bytes match is byte-identical. Otherwise it is compared by what it
means, leaving out what records the machine and the moment (paths and times):

- weights: runs/*/checkpoints/*.pt, read with `load_checkpoint`: every tensor,
  array and number of the checkpoint (the run's recorded `out` left out);
- training: runs/*/metrics.csv, config.json, done.json and checkpoints/best.json
  (their timing columns and keys and `out` left out);
- episodes: eval/*/episodes.parquet: schema and every row (the checkpoint path left out);
- evaluation: eval/*/summary.csv and summary.json (checkpoint paths and the episode
  file's hash left out: the episode rows are compared themselves);
- verification: verify/*.json;
- tables: tables/*.csv, *.md, *.tex: text cell by cell, every number in it as a number;
- figures: figures/*: bytes only; a figure that differs is reported, it does not fail;
- report: REPORT.md, as the tables, its step-time section left out; reported, it does not fail.

Files written before a field or key was added compare by what both hold, and say so ("older
format"): config fields the config hash leaves out at their defaults (`safenav_recipes.records`) may be
absent from one side; a last or stage checkpoint written before checkpoints held the stage's
action log keeps its resume state (the episodes in flight, the world) in another layout, so it
is left out, an episode table written before final poses were recorded lacks final_x, final_y
and final_yaw (and a summary.json's `final_poses` record of how they were filled in is left out),
as is the optimizer's `foreach` option (how the update runs, not what it computes).
Networks, optimizer moments, RNG states and every result file are always compared.

Numbers are equal within a tolerance `|candidate - reference| <= atol + rtol * |reference|`;
integers and text must match exactly.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

IDENTICAL, EQUAL, DIFFERENT, MISSING, EXTRA = "byte-identical", "equal", "different", "missing", "extra"
STATUSES = (IDENTICAL, EQUAL, DIFFERENT, MISSING, EXTRA)
KINDS = ("weights", "training", "episodes", "evaluation", "verification", "tables", "figures", "report")
INFORMATIONAL = frozenset({"figures", "report"})
DATA = frozenset({"training", "episodes", "evaluation", "verification"})
"""Kinds the tables and claims are computed from (the report reads them, not the weights)."""
"""Kinds whose differences are reported but do not fail a comparison (renderer bytes, step times)."""

LISTED = 20
"""Differences listed per file (all are counted)."""

_ADDED_COLUMNS = ("final_x", "final_y", "final_yaw")
"""Episode-table columns added after tables were first written (an older table lacks them)."""

# What records where and when a file was made, not what it holds.
_TIMING = frozenset({"steps_per_s", "collect_s", "update_s", "wall_s"})
_SKIP = {
    "weights": frozenset({"out"}),
    "training": frozenset({"out"}) | _TIMING,
    "episodes": frozenset({"checkpoint"}),
    # final_poses: how an older evaluation's final poses were filled in later (a rerun on some machine).
    "evaluation": frozenset({"checkpoint", "path", "episodes_sha256", "final_poses"}),
    "verification": frozenset(),
    "tables": frozenset(),
    "report": frozenset(),
}
_EQUAL_NOTES = {
    "weights": "every tensor and number equal, bytes differ",
    "training": "equal once timings and the run's recorded folder are left out",
    "episodes": "every row equal once the checkpoint path is left out",
    "evaluation": "equal once checkpoint paths and the episode file's hash are left out",
    "verification": "every number equal, bytes differ",
    "tables": "every number equal, bytes differ",
    "report": "equal once step times are left out",
}
_LABELS = ("room", "seed", "episode", "property", "model", "file", "step")
"""Fields that name a row or list element in a difference's location."""
_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?|[-+]?(?:nan|inf)\b")


@dataclass(frozen=True)
class Tolerance:
    """Numbers a, b (reference a) are equal when |b - a| <= atol + rtol * |a|; NaN equals NaN."""

    rtol: float = 1e-9
    atol: float = 1e-12

    def deviation(self, a: float, b: float) -> float | None:
        """|b - a| when the two are equal within the tolerance (0 when exactly equal), else None."""
        if a == b or (math.isnan(a) and math.isnan(b)):
            return 0.0
        dev = abs(b - a)
        return dev if dev <= self.atol + self.rtol * abs(a) else None

    def describe(self) -> str:
        return f"|candidate - reference| <= {self.atol:g} + {self.rtol:g} * |reference|"


@dataclass
class Difference:
    """One value that differs: where (row, key path or tensor), which column or key, and the two values."""

    where: str
    column: str | None
    reference: Any
    candidate: Any

    def __str__(self) -> str:
        col = f" {self.column}" if self.column else ""
        return f"{self.where}{col}: {_show(self.reference)} (reference) vs {_show(self.candidate)} (candidate)"


@dataclass
class Item:
    """The comparison of one file."""

    kind: str
    file: str
    """Path relative to the results folders."""
    status: str
    """byte-identical, equal (content, within `tolerance`), different, missing (in the candidate) or extra."""
    fatal: bool
    """Whether this item fails the comparison (different or missing, not informational)."""
    tolerance: str = ""
    """For equal: "exact" (content equal once paths and times are left out) or the tolerance that was needed."""
    note: str = ""
    differences: list[Difference] = field(default_factory=list)
    n_differences: int = 0
    older_format: bool = False
    """Equal in what both hold, one side written in an older file format (see the module's docstring)."""


def kind_of(rel: Path) -> str | None:
    """The kind of a file of a results folder (None: not compared)."""
    parts = rel.parts
    if any(x.startswith(".") for x in parts) or any(x in ("wandb", "wandb-runs") for x in parts):
        return None  # temporary files of an interrupted write; wandb's own logs
    top, name = parts[0], rel.name
    if top == "runs" and len(parts) >= 3:
        if name.endswith(".pt"):
            return "weights"
        if name in ("metrics.csv", "config.json", "done.json", "best.json"):
            return "training"
    if (top == "eval" or top.startswith("eval-")) and len(parts) == 3:  # eval-<model>/: further checkpoints
        return "episodes" if name.endswith(".parquet") else "evaluation" if name.startswith("summary.") else None
    if top == "verify" and name.endswith(".json"):
        return "verification"
    if top == "tables" and rel.suffix in (".csv", ".md", ".tex"):
        return "tables"
    if top == "figures":
        return "figures"
    if rel == Path("REPORT.md"):
        return "report"
    return None


def inventory(root: Path) -> dict[str, str]:
    """relative path -> kind, for every compared file under root."""
    out = {}
    for p in root.rglob("*"):
        if p.is_file():
            rel = p.relative_to(root)
            kind = kind_of(rel)
            if kind is not None:
                out[rel.as_posix()] = kind
    return out


def compare_file(kind: str, ref: Path, cand: Path, tol: Tolerance, rel: str | None = None) -> Item:
    """Compare one file of a kind (see the module's docstring)."""
    rel = rel or cand.name
    if ref.read_bytes() == cand.read_bytes():
        return Item(kind, rel, IDENTICAL, False)
    if kind == "figures":
        return Item(kind, rel, DIFFERENT, False, note="bytes differ (figures are compared by bytes only)")
    c = _Collector(tol)
    try:
        _COMPARERS[kind](c, ref, cand, _SKIP[kind])
    except _Unreadable as e:
        c.add("(file)", None, "readable", str(e))
    if c.n:
        return Item(kind, rel, DIFFERENT, kind not in INFORMATIONAL, differences=c.diffs, n_differences=c.n,
                    note=f"{c.n} value(s) differ")
    older = "older format: left out " + "; ".join(c.left_out) if c.left_out else ""
    if c.max_dev > 0:
        return Item(kind, rel, EQUAL, False, tolerance=tol.describe(), older_format=bool(older),
                    note=f"largest difference {c.max_dev:.3g}" + (f"; {older}" if older else ""))
    return Item(kind, rel, EQUAL, False, tolerance="exact", note=older or _EQUAL_NOTES[kind], older_format=bool(older))


# -- values -----------------------------------------------------------------------


class _Unreadable(Exception):
    pass


class _Collector:
    """Differences found in one file, the first LISTED kept."""

    def __init__(self, tol: Tolerance):
        self.tol = tol
        self.diffs: list[Difference] = []
        self.n = 0
        self.max_dev = 0.0
        self.left_out: list[str] = []
        """What an older file format lacks and the comparison therefore left out."""

    def add(self, where: str, column: str | None, ref: Any, cand: Any, count: int = 1) -> None:
        self.n += count
        if len(self.diffs) < LISTED:
            self.diffs.append(Difference(where, column, _plain(ref), _plain(cand)))

    def number(self, where: str, column: str | None, a: Any, b: Any) -> None:
        if type(a) is bool or type(b) is bool or isinstance(a, int) and isinstance(b, int):
            if a != b:
                self.add(where, column, a, b)
            return
        dev = self.tol.deviation(float(a), float(b))
        if dev is None:
            self.add(where, column, a, b)
        else:
            self.max_dev = max(self.max_dev, dev)


def _plain(v: Any) -> Any:
    if hasattr(v, "item") and getattr(v, "ndim", 1) == 0:
        v = v.item()
    if isinstance(v, str | int | float | bool) or v is None:
        return v
    return repr(v)


def _show(v: Any) -> str:
    return repr(v) if isinstance(v, str) else str(v)


def json_safe(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [json_safe(x) for x in v]
    return v


def _label(v: Any) -> str:
    if isinstance(v, dict):
        named = [f"{k}={v[k]}" for k in _LABELS if k in v and isinstance(v[k], str | int)]
        if named:
            return " (" + ", ".join(named) + ")"
    return ""


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) or (hasattr(v, "dtype") and getattr(v, "ndim", 1) == 0)


def _walk(c: _Collector, a: Any, b: Any, path: list[str], skip: frozenset[str]) -> None:
    """Compare two nested values (dicts, lists, tensors, arrays, numbers, text)."""
    where, column = (".".join(path[:-1]) or "(top)", path[-1]) if path else ("(top)", None)
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            if k in skip:
                continue
            if k not in a or k not in b:
                c.add(".".join(path) or "(top)", str(k), a.get(k, "(absent)"), b.get(k, "(absent)"))
            else:
                _walk(c, a[k], b[k], [*path, str(k)], skip)
        return
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        if len(a) != len(b):
            c.add(where, f"{column} (length)" if column else "length", len(a), len(b))
        stem = path[-1] if path else ""
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            _walk(c, x, y, [*path[:-1], f"{stem}[{i}]{_label(x)}"], skip)
        return
    if _is_tensor(a) or _is_tensor(b) or _is_array(a) or _is_array(b):
        _array(c, a, b, ".".join(path) or "(top)")
        return
    if _is_number(a) and _is_number(b):
        c.number(where, column, a, b)
        return
    if a != b and not (a is None and b is None):
        c.add(where, column, a, b)


def _is_tensor(v: Any) -> bool:
    return type(v).__module__.startswith("torch") and hasattr(v, "detach")


def _is_array(v: Any) -> bool:
    return type(v).__module__ == "numpy" and hasattr(v, "shape") and getattr(v, "ndim", 0) > 0


def _array(c: _Collector, a: Any, b: Any, where: str) -> None:
    """Tensors and arrays: same shape and type, then every element (within the tolerance for floats)."""
    import numpy as np

    def as_np(v):
        return v.detach().cpu().numpy() if _is_tensor(v) else np.asarray(v)

    try:
        x, y = as_np(a), as_np(b)
    except (TypeError, ValueError, RuntimeError):
        if repr(a) != repr(b):
            c.add(where, None, repr(a), repr(b))
        return
    if x.shape != y.shape or x.dtype != y.dtype:
        c.add(where, "shape/dtype", f"{x.dtype}{list(x.shape)}", f"{y.dtype}{list(y.shape)}")
        return
    if x.dtype.kind in "fc":
        same = (x == y) | (np.isnan(x) & np.isnan(y))
        if same.all():
            return
        close = same | (np.abs(y - x) <= c.tol.atol + c.tol.rtol * np.abs(x))
        if close.all():
            c.max_dev = max(c.max_dev, float(np.nanmax(np.abs(y - x)[~same])))
            return
        bad = ~close
    else:
        bad = x != y
        if not bad.any():
            return
    idx = tuple(int(i) for i in np.argwhere(bad)[0])
    c.add(f"{where}[{', '.join(map(str, idx))}]", f"({int(bad.sum())} of {x.size} elements differ)",
          x[idx].item(), y[idx].item(), count=int(bad.sum()))


# -- files ------------------------------------------------------------------------


def _weights(c: _Collector, ref: Path, cand: Path, skip: frozenset[str]) -> None:
    from safenav_recipes.checkpoint import CheckpointError, load_checkpoint

    try:
        a = load_checkpoint(ref)
    except CheckpointError as e:
        raise _Unreadable(f"reference unreadable: {e}") from None
    try:
        b = load_checkpoint(cand)
    except CheckpointError as e:
        raise _Unreadable(str(e)) from None
    a, b = _common_format(c, a, b)
    _walk(c, a, b, [], skip)


def _common_format(c: _Collector, a: Any, b: Any) -> tuple[Any, Any]:
    """What both sides hold when one was written in an older format; `c.left_out` says what was left out."""
    if not (isinstance(a, dict) and isinstance(b, dict)):
        return a, b
    if "config" in a and "config" in b:
        a["config"], b["config"] = _without_neutral(c, a["config"], b["config"])
    episodes = [d.get("episodes") for d in (a, b)]
    if all(isinstance(e, dict) for e in episodes) and sum("actions" in e for e in episodes) == 1:
        # One side predates the action log: its resume state has another layout and makes no result.
        a, b = ({k: v for k, v in d.items() if k != "episodes"} for d in (a, b))
        for d in (a, b):
            if isinstance(d.get("optimizer"), dict):
                d["optimizer"] = {**d["optimizer"], "param_groups": [
                    {k: v for k, v in g.items() if k != "foreach"} for g in d["optimizer"].get("param_groups", [])]}
        c.left_out.append("the resume state (episodes in flight, world) and the optimizer's foreach option")
    return a, b


def _without_neutral(c: _Collector, a: Any, b: Any) -> tuple[Any, Any]:
    """Two configs without the fields one side lacks and the other holds at the value the config hash ignores."""
    from safenav_recipes.records import defaults

    if not (isinstance(a, dict) and isinstance(b, dict)):
        return a, b
    drop = sorted(k for k, v in defaults("run").items() if (k in a) != (k in b) and a.get(k, b.get(k)) == v)
    if not drop:
        return a, b
    c.left_out.append(", ".join(drop) + " (absent on one side, at their defaults on the other)")
    return {k: v for k, v in a.items() if k not in drop}, {k: v for k, v in b.items() if k not in drop}


def _read_json(p: Path) -> Any:
    try:
        return json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise _Unreadable(f"{p.name}: not JSON ({e})") from None


def _json(c: _Collector, ref: Path, cand: Path, skip: frozenset[str]) -> None:
    _walk(c, _read_json(ref), _read_json(cand), [], skip)


def _parquet(c: _Collector, ref: Path, cand: Path, skip: frozenset[str]) -> None:
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    tables = []
    for p in (ref, cand):
        try:
            tables.append(pq.read_table(p))
        except (pa.ArrowInvalid, OSError) as e:
            raise _Unreadable(f"{p.name}: not a Parquet file ({e})") from None
    a, b = tables
    sa = {f.name: str(f.type) for f in a.schema if f.name not in skip}
    sb = {f.name: str(f.type) for f in b.schema if f.name not in skip}
    later = sorted(k for k in _ADDED_COLUMNS if (k in sa) != (k in sb))
    if later:  # a table written before these columns existed: compared by what both hold
        c.left_out.append(", ".join(later) + " (columns absent on one side)")
        skip = skip | set(later)
        sa, sb = ({k: v for k, v in d.items() if k not in later} for d in (sa, sb))
    if sa != sb:
        for col in sorted(set(sa) | set(sb)):
            if sa.get(col) != sb.get(col):
                c.add("schema", col, sa.get(col, "(absent)"), sb.get(col, "(absent)"))
        return
    if a.num_rows != b.num_rows:
        c.add("table", "rows", a.num_rows, b.num_rows)
        return
    keys = [k for k in _LABELS if k in sa]

    def label(i: int) -> str:
        named = ", ".join(f"{k}={a.column(k)[i].as_py()}" for k in keys)
        return f"row {i}" + (f" ({named})" if named else "")

    for col in [f.name for f in a.schema if f.name not in skip]:
        x, y = a.column(col).to_numpy(zero_copy_only=False), b.column(col).to_numpy(zero_copy_only=False)
        if x.dtype.kind == "f":
            same = (x == y) | (np.isnan(x) & np.isnan(y))
            close = same | (np.abs(y - x) <= c.tol.atol + c.tol.rtol * np.abs(x))
            if (~same & close).any():
                c.max_dev = max(c.max_dev, float(np.max(np.abs(y - x)[~same & close])))
            bad = np.flatnonzero(~close)
        else:
            bad = np.flatnonzero(x != y)
        for i in bad[:LISTED]:
            c.add(label(int(i)), col, x[i], y[i])
        c.n += max(0, len(bad) - LISTED)


def _delimited(ref: Path, text: str) -> list[list[str]]:
    """Rows of cells: CSV by its rules, Markdown tables by '|', LaTeX by '&'; other lines are one cell."""
    if ref.suffix == ".csv":
        return [r for r in csv.reader(io.StringIO(text))]
    rows = []
    for line in text.split("\n"):
        if ref.suffix == ".md" and line.startswith("|"):
            rows.append([x.strip() for x in line.strip().strip("|").split("|")])
        elif ref.suffix == ".tex" and " & " in line:
            rows.append([x.strip() for x in line.removesuffix(r"\\").split(" & ")])
        else:
            rows.append([line])
    return rows


def _without_step_times(text: str) -> str:
    """REPORT.md minus its wall-time section (times differ between any two runs)."""
    return re.sub(r"(?ms)^## Wall time per step.*?(?=^## |\Z)", "", text)


def _text_table(c: _Collector, ref: Path, cand: Path, skip: frozenset[str]) -> None:
    texts = [p.read_text(errors="replace") for p in (ref, cand)]
    if ref.name == "REPORT.md":
        texts = [_without_step_times(t) for t in texts]
    ra, rb = _delimited(ref, texts[0]), _delimited(ref, texts[1])
    if len(ra) != len(rb):
        c.add("file", "lines" if ref.suffix != ".csv" else "rows", len(ra), len(rb))
    header = next((r for r in ra if len(r) > 1), None)
    for i, (x, y) in enumerate(zip(ra, rb, strict=False)):
        unit = "row" if ref.suffix == ".csv" else "line"
        where = f"{unit} {i + 1}" + (f" ({x[0]})" if len(x) > 1 and x[0] else "")
        if len(x) != len(y):
            c.add(where, "cells", " | ".join(x), " | ".join(y))
            continue
        for j, (u, v) in enumerate(zip(x, y, strict=True)):
            if u == v:
                continue
            column = header[j] if header and len(header) == len(x) and len(x) > 1 else None
            _text_cell(c, where, column, u, v)


def _text_cell(c: _Collector, where: str, column: str | None, a: str, b: str) -> None:
    """Text equal outside its numbers, the numbers equal within the tolerance; else the cell differs."""
    na, nb = _NUMBER.findall(a), _NUMBER.findall(b)
    if _NUMBER.split(a) != _NUMBER.split(b) or len(na) != len(nb):
        c.add(where, column, a, b)
        return
    devs = [c.tol.deviation(float(u), float(v)) for u, v in zip(na, nb, strict=True)]
    if any(d is None for d in devs):
        c.add(where, column, a, b)
    else:
        c.max_dev = max(c.max_dev, *devs)


def _training(c: _Collector, ref: Path, cand: Path, skip: frozenset[str]) -> None:
    if ref.suffix == ".csv":
        _csv_numbers(c, ref, cand, skip)
    elif ref.name == "config.json":
        _walk(c, *_without_neutral(c, _read_json(ref), _read_json(cand)), [], skip)
    else:
        _json(c, ref, cand, skip)


def _csv_numbers(c: _Collector, ref: Path, cand: Path, skip: frozenset[str]) -> None:
    """CSV with a header: cells compared as numbers where both parse, else as text."""
    rows = []
    for p in (ref, cand):
        with open(p, newline="") as f:
            rows.append(list(csv.DictReader(f)))
    a, b = rows
    cols_a = list(a[0]) if a else []
    cols_b = list(b[0]) if b else []
    if [k for k in cols_a if k not in skip] != [k for k in cols_b if k not in skip]:
        c.add("header", None, ",".join(cols_a), ",".join(cols_b))
        return
    if len(a) != len(b):
        c.add("table", "rows", len(a), len(b))
    first = cols_a[0] if cols_a else ""
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        where = f"row {i + 1} ({first}={x.get(first)})"
        for k in cols_a:
            if k in skip or x[k] == y[k]:
                continue
            try:
                c.number(where, k, float(x[k]), float(y[k]))
            except (TypeError, ValueError):
                c.add(where, k, x[k], y[k])


def _evaluation(c: _Collector, ref: Path, cand: Path, skip: frozenset[str]) -> None:
    if ref.suffix == ".csv":
        _csv_numbers(c, ref, cand, skip)
    else:
        _json(c, ref, cand, skip)


_COMPARERS: dict[str, Callable[[_Collector, Path, Path, frozenset[str]], None]] = {
    "weights": _weights, "training": _training, "episodes": _parquet, "evaluation": _evaluation,
    "verification": _json, "tables": _text_table, "report": _text_table,
}
