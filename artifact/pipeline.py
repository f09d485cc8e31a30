"""A graph of steps with cached outputs: what `artifact reproduce-all` runs.

Each step has an id, a JSON configuration, the ids it depends on, the data files it
reads (`inputs`, labelled: safenav_artifact.inputs) and the dotted name of the function
that runs it. A step's key is the hash of its function, its configuration, the content
of its input files and its dependencies' keys, so a changed configuration or file reruns
exactly the steps that read it and those downstream of them (a step's `after` ids only order it). A finished step leaves a
record (`<out>/steps/<id>.json`: schema, key, configuration, input hashes, seeds, code
version, seconds, outputs), written atomically after its outputs; a rerun skips steps
whose record carries the current key, and an interrupted run resumes from there. A step
whose dependency reruns reruns too.

Records of schema 1 (written before input hashes existed) hold a key over the function,
configuration and dependencies only. Such a record stays valid while that key matches,
each of its inputs is as the shipped file was then (`inputs.LEGACY_FILE`) and every step
it read stays valid the same way; so a folder of committed results made before input
hashes is not recomputed, and an edited file still reruns what read it.

Code is not part of a key: each record names the code version that made it (`code_version`),
`Pipeline.plan` marks the records made by another one, and `code_difference` says which
files of the code differ. Reusing them is the default; `rerun_changed_code` reruns them.

Where steps run is safenav_artifact.executors'; code versions are code_version's, and the CPU a
record was made on is numerics' (beside the float-kernel pin).
"""

from __future__ import annotations

import graphlib
import hashlib
import json
import time
import traceback
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from safenav_artifact.numerics import numerics_state, record_pin
from safenav_recipes.atomic import write_json
from safenav_recipes.records import SCHEMA

from .code_version import code_version, short_version
from .executors import make_pool
from .inputs import added_inputs, as_read, digest, keyed_inputs, legacy_inputs
from .layout import ResultsDir


@dataclass(frozen=True)
class Step:
    """One node of the pipeline."""

    id: str
    """Unique id, also the record's file name, e.g. "train/tol-s0"."""
    func: str
    """Dotted path "module:function"; called as function(config, out_dir) -> dict of outputs."""
    config: dict[str, Any]
    """Everything the step's result depends on (JSON); hashed into its key."""
    deps: tuple[str, ...] = ()
    """Ids of steps whose outputs this one reads: their keys are part of its key, and it reruns when they do."""
    after: tuple[str, ...] = ()
    """Ids of steps that must finish first although this one's result does not depend on their keys: a run
    that starts from another run's shared prefix reads stages that its own configuration fixes already
    (safenav_recipes.shared_prefix), so the other run's later stages may change without rerunning it."""
    kind: str = "local"
    """"remote" steps may run on a Ray cluster; "local" ones always run here."""
    inputs: tuple[tuple[str, str], ...] = ()
    """(label, path) of every data file the step reads: their content is hashed into its key, their paths
    are not; the function gets them as the keyword `inputs` (label -> path)."""


@dataclass(frozen=True)
class Planned:
    """What a run would do with one step, and why."""

    id: str
    run: bool
    reason: str
    """Why it runs ("" when it is skipped)."""
    other_code: str | None = None
    """The code version of a record made by other code than this (None: this code, or no record)."""


@dataclass
class StepFailed(Exception):
    """A step raised; finished steps stay valid."""

    step_id: str
    error: str
    details: str = field(default="", repr=False)

    def __str__(self) -> str:
        return f"step {self.step_id} failed: {self.error}"


def canonical_hash(data: Any) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]


class Pipeline:
    """Steps in dependency order, run with caching under one output folder."""

    def __init__(self, steps: list[Step], out_dir: str | Path):
        self.steps = {s.id: s for s in steps}
        if len(self.steps) != len(steps):
            raise ValueError("duplicate step ids")
        for s in steps:
            for d in (*s.deps, *s.after):
                if d not in self.steps:
                    raise ValueError(f"step {s.id} depends on unknown step {d}")
        try:  # up front: the keys and the order below recurse through the dependencies
            graphlib.TopologicalSorter({s.id: (*s.deps, *s.after) for s in steps}).prepare()
        except graphlib.CycleError as e:
            raise ValueError(f"dependency cycle: {' -> '.join(e.args[1])}") from None
        self.out = Path(out_dir)
        self.layout = ResultsDir(self.out)
        self.digests = self._digests()
        self.keys = self._keys(legacy=False)
        self.legacy_keys = self._keys(legacy=True)
        self.dependents = self._dependents()
        self._fresh: dict[str, dict[str, Any]] = {}
        self._planned = False

    def _dependents(self) -> dict[str, int]:
        """How many steps depend on each step, directly or not."""
        below: dict[str, set[str]] = {sid: set() for sid in self.steps}
        for sid in reversed(self.order()):  # a step's dependents are all done before it is reached
            for d in (*self.steps[sid].deps, *self.steps[sid].after):
                below[d] |= below[sid] | {sid}
        return {sid: len(v) for sid, v in below.items()}

    def _digests(self) -> dict[str, dict[str, str]]:
        """Per step: label -> content hash of each input file (each file read once)."""
        seen: dict[str, str] = {}
        out = {}
        for sid, s in self.steps.items():
            for label, path in s.inputs:
                if path not in seen:
                    try:
                        seen[path] = digest(path)
                    except FileNotFoundError:
                        raise ValueError(f"step {sid}: input {label} ({path}) not found") from None
            out[sid] = {label: seen[path] for label, path in s.inputs}
        return out

    def _keys(self, legacy: bool) -> dict[str, str]:
        """Every step's key; `legacy`: the key of schema-1 records (no input hashes)."""
        keys: dict[str, str] = {}

        def key(sid: str) -> str:
            if sid not in keys:
                s = self.steps[sid]
                what = {"func": s.func, "config": s.config, "deps": [key(d) for d in s.deps]}
                keyed = keyed_inputs(self.digests[sid])
                if keyed and not legacy:  # a step that reads no file keeps the key it had
                    what["inputs"] = keyed
                keys[sid] = canonical_hash(what)
            return keys[sid]

        for sid in self.steps:
            key(sid)
        return keys

    def record_path(self, sid: str) -> Path:
        return self.layout.record(sid)

    def _read_record(self, sid: str) -> dict[str, Any] | None | bool:
        """The record on disk; None when there is none, False when it is not one."""
        try:
            rec = json.loads(self.record_path(sid).read_text())
        except FileNotFoundError:
            return None
        except (json.JSONDecodeError, UnicodeDecodeError):
            return False
        return rec if isinstance(rec, dict) else False

    def record(self, sid: str) -> dict[str, Any] | None:
        """The step's record when it is valid for the step as it is now (see `plan`), else None."""
        if not self._planned:
            self.plan()
        return self._fresh.get(sid)

    def plan(self, rerun_changed_code: bool = False) -> list[Planned]:
        """Per step in dependency order: whether a run would run it, why, and whether other code made its record."""
        now = code_version()
        items: dict[str, Planned] = {}
        legacy_valid: set[str] = set()  # steps whose valid record is a schema-1 one
        self._fresh = {}
        for sid in self.order():
            s = self.steps[sid]
            rec = self._read_record(sid)
            rerun = [d for d in s.deps if items[d].run]
            reason = ""
            if rec is None:
                reason = "not run yet"
            elif rec is False:
                reason = "its record is damaged"
            elif rerun:
                reason = f"it reads {rerun[0]}, which runs" + (f" (and {len(rerun) - 1} more)" if len(rerun) > 1 else "")
            elif rec.get("schema", 1) < 2:
                reason = self._legacy_change(sid, rec, legacy_valid)
            elif rec.get("key") != self.keys[sid]:
                reason = self._change(sid, rec)
            other = None
            if not reason:
                version = rec.get("code_version", "unknown")
                other = None if version == now else version
                if other is not None and rerun_changed_code:
                    reason = f"made by other code ({short_version(version)})"
                elif rerun_changed_code and record_pin(rec) != numerics_state()["pin"]:
                    reason = f"made under other numerics ({record_pin(rec) or 'no pin'})"
            if not reason:
                self._fresh[sid] = rec
                if rec.get("schema", 1) < 2:
                    legacy_valid.add(sid)
            items[sid] = Planned(sid, bool(reason), reason, other)
        self._planned = True
        return list(items.values())

    def _change(self, sid: str, rec: dict[str, Any]) -> str:
        """Why a record of this schema no longer fits the step."""
        s = self.steps[sid]
        inputs = as_read(rec.get("inputs", {}), self.digests[sid])
        changed = sorted(k for k in set(inputs) | set(self.digests[sid]) if inputs.get(k) != self.digests[sid].get(k))
        if changed:
            return "input changed: " + ", ".join(changed)
        return _config_change(rec, s) or "a step it reads was computed again"

    def _legacy_change(self, sid: str, rec: dict[str, Any], legacy_valid: set[str]) -> str:
        """Why a record without input hashes no longer fits the step ("" when it still does)."""
        s = self.steps[sid]
        if rec.get("key") != self.legacy_keys[sid]:
            return _config_change(rec, s) or "its key changed"
        before = {**added_inputs(), **legacy_inputs()}
        changed = sorted(k for k, h in self.digests[sid].items() if k in before and before[k] != h)
        if changed:
            return "input changed since it ran: " + ", ".join(changed)
        redone = [d for d in s.deps if d not in legacy_valid]
        if redone:
            return f"{redone[0]}, which it reads, was computed again since"
        return ""

    def pending(self, rerun_changed_code: bool = False) -> list[str]:
        return [p.id for p in self.plan(rerun_changed_code) if p.run]

    def order(self) -> list[str]:
        seen: list[str] = []

        def visit(sid: str) -> None:
            if sid in seen:
                return
            for d in (*self.steps[sid].deps, *self.steps[sid].after):
                visit(d)
            seen.append(sid)

        for sid in self.steps:
            visit(sid)
        return seen

    def run(self, jobs: int = 1, executor: str = "local", progress: Callable[[str, str], None] | None = None,
            rerun_changed_code: bool = False) -> dict[str, dict]:
        """Run every step whose record is missing or stale (see `plan`); returns all records."""
        todo = set(self.pending(rerun_changed_code))
        done = {sid for sid in self.steps if sid not in todo}
        running: dict[Future | Any, str] = {}
        pool = make_pool(executor, jobs)
        try:
            while todo or running:
                ready = [sid for sid in self.order()
                         if sid in todo and all(d in done for d in (*self.steps[sid].deps, *self.steps[sid].after))]
                # Steps that others wait on go first (trainings before the evaluations of finished
                # runs), so that the long steps do not end up alone on the critical path.
                ready.sort(key=lambda sid: -self.dependents[sid])
                for sid in ready:
                    if len(running) >= jobs:
                        break
                    todo.discard(sid)
                    if progress:
                        progress(sid, "start")
                    running[pool.submit(self.steps[sid], str(self.out))] = sid
                if not running:  # cannot happen: the graph was checked for cycles when the pipeline was built
                    raise RuntimeError(f"cannot schedule {sorted(todo)}")
                for fut in pool.wait_any(list(running)):
                    sid = running.pop(fut)
                    try:
                        outputs, seconds, machine_of_step, version = pool.result(fut)
                    except StepFailed:
                        raise
                    except Exception as e:
                        raise StepFailed(sid, f"{type(e).__name__}: {e}", traceback.format_exc()) from e
                    s = self.steps[sid]
                    rec = {
                        "schema": SCHEMA, "id": sid, "key": self.keys[sid], "config": s.config, "deps": list(s.deps),
                        **({"after": list(s.after)} if s.after else {}), "inputs": self.digests[sid],
                        "seeds": {k: v for k, v in s.config.items() if "seed" in k},
                        "code_version": version, "machine": machine_of_step, "seconds": round(seconds, 2),
                        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "outputs": outputs,
                    }
                    write_json(self.record_path(sid), rec)
                    self._fresh[sid] = rec
                    done.add(sid)
                    if progress:
                        progress(sid, f"done in {seconds:.1f} s")
        finally:
            pool.shutdown()
        return {sid: self.record(sid) for sid in self.steps}



def _config_change(rec: dict[str, Any], step: Step) -> str:
    """The configuration fields in which a record and its step differ, in words ("" when none)."""
    old, new = rec.get("config", {}), step.config
    if not isinstance(old, dict):
        return "its configuration changed"
    diff = sorted(k for k in set(old) | set(new) if old.get(k, "(none)") != new.get(k, "(none)"))
    if not diff:
        return "" if rec.get("deps", list(step.deps)) == list(step.deps) else "it reads other steps"
    shown = [f"{k}: {_brief(old.get(k, '(none)'))} -> {_brief(new.get(k, '(none)'))}" for k in diff[:3]]
    return "configuration changed (" + "; ".join(shown) + (f"; {len(diff) - 3} more" if len(diff) > 3 else "") + ")"


def _brief(v: Any) -> str:
    text = json.dumps(v, sort_keys=True) if not isinstance(v, str) else v
    return text if len(text) <= 40 else text[:37] + "..."
