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
"""

from __future__ import annotations

import ctypes
import graphlib
import hashlib
import importlib
import json
import os
import platform
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from safenav_artifact.numerics import numerics_state
from safenav_recipes.atomic import write_json
from safenav_recipes.records import SCHEMA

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


ISA_FLAGS = ("avx512f", "avx512_bf16", "avx512_vnni", "amx_tile", "avx2", "fma")
"""CPU features that decide which float kernels torch and PhysX run: where they differ, results differ in rounding."""


def cpu_type() -> dict[str, Any]:
    """The CPU's model name, its vector features and its design, as /proc/cpuinfo gives them.

    The design (vendor, family, model, stepping) tells apart CPUs that report one model name: two
    generations of "AMD EPYC" round PhysX's approximate reciprocals in their own ways, or may.
    """
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return {"model": platform.processor(), "isa": []}
    fields = dict(line.split(":", 1) for line in info.split("\n\n")[0].splitlines() if ":" in line)
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    flags = set(fields.get("flags", "").split())
    design = {k: fields[f] for k, f in (("vendor", "vendor_id"), ("family", "cpu family"), ("model", "model"),
                                        ("stepping", "stepping")) if f in fields}
    return {"model": fields.get("model name", platform.processor()), "isa": [f for f in ISA_FLAGS if f in flags],
            **({"design": design} if design else {})}


def cpu_name(cpu: dict[str, Any] | None) -> str:
    """A CPU record as people read it: "AMD EPYC (avx2 fma; AuthenticAMD family 25 model 1)"."""
    if not cpu:
        return "a CPU it does not record"
    d = cpu.get("design")
    design = f"; {d.get('vendor', '?')} family {d.get('family', '?')} model {d.get('model', '?')}" if d else ""
    return f"{cpu.get('model') or 'an unnamed CPU'} ({' '.join(cpu.get('isa') or []) or 'no AVX'}{design})"


def same_cpu_type(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two CPU records name one CPU type: one design where both record it, else one model and feature set.

    Stepping is left out: a stepping fixes errata, not the float units.
    """
    if a.get("design") and b.get("design"):
        key = ("vendor", "family", "model")
        return [a["design"].get(k) for k in key] == [b["design"].get(k) for k in key] and a.get("isa") == b.get("isa")
    return a.get("model") == b.get("model") and a.get("isa") == b.get("isa")


def machine() -> dict[str, Any]:
    """What a manifest records of the machine: its CPU type and the float-kernel pin in force beside it."""
    return {"node": platform.node(), "python": platform.python_version(), "cpus": os.cpu_count(),
            "platform": platform.platform(), "cpu": cpu_type(), "numerics": numerics_state()}


def record_pin(rec: dict[str, Any]) -> str | None:
    """The float-kernel pin a step record was made under (None: none, or a record from before pins)."""
    return ((rec.get("machine") or {}).get("numerics") or {}).get("pin")


def step_machine() -> dict[str, Any]:
    """What each step record holds of the machine that made it: CPU type and numerics pin."""
    return {"cpu": cpu_type(), "numerics": numerics_state()}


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
        pool = _make_pool(executor, jobs)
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


def run_step(step: Step, out_dir: str) -> tuple[dict, float, dict, str]:
    """Run one step in this process; returns (outputs, seconds, the CPU and numerics it ran with, and the code
    version read as it started: the code a step imports is the code on disk then, whatever changes later)."""
    version = code_version()
    module, name = step.func.split(":")
    fn = getattr(importlib.import_module(module), name)
    start = time.perf_counter()
    extra = {"inputs": dict(step.inputs)} if step.inputs else {}
    outputs = fn(step.config, Path(out_dir), **extra) or {}
    return outputs, time.perf_counter() - start, step_machine(), version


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




def _die_with_parent(parent: int) -> None:
    """Worker initializer: end this worker as soon as the pipeline process that started it is gone.

    Without it, a killed (SIGKILL) pipeline leaves its workers running their steps to the
    end, writing into a folder nobody owns any more. On Linux the kernel sends the worker
    SIGKILL when its parent dies (PR_SET_PDEATHSIG): immediate, and it needs neither the
    GIL nor a Python thread, so a worker deep in a torch or SAPIEN call dies at once and
    cannot write another byte. The signal fires when the parent *thread* that forked the
    worker exits; ProcessPoolExecutor starts workers from the thread that submits, which
    shuts the pool down (joining the workers) before it returns, and replaces a worker that
    has run its step from its manager thread, which joins every worker before it ends: both
    threads outlive the workers they start. The getppid() check covers a parent that died before prctl ran, and a thread
    that polls getppid() is the fallback where prctl is not available.
    """
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent:
        os._exit(1)
    if not armed:
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="watch-parent").start()


_PR_SET_PDEATHSIG = 1  # from <linux/prctl.h>


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:  # a dead parent's children are re-parented: the id changes
        time.sleep(0.1)
    os._exit(1)


class _LocalPool:
    """Steps on this machine's cores: a fresh process for each step (SAPIEN scenes do not pickle).

    A fresh process imports the code as it is when the step starts; a long-lived worker would keep the
    modules it imported for an earlier step, so a code edit during a long run would give a later step a mix
    of two versions, or fail it on an import. Starting a process costs about a second, against steps of
    seconds to hours.
    """

    def __init__(self, jobs: int):
        self.jobs = jobs
        self.pool = ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"), max_tasks_per_child=1,
                                        initializer=_die_with_parent, initargs=(os.getpid(),)) if jobs > 1 else None

    def submit(self, step: Step, out_dir: str):
        if self.pool is None:
            fut: Future = Future()
            try:
                fut.set_result(run_step(step, out_dir))
            except Exception as e:  # surfaced by result() like a pool future
                fut.set_exception(e)
            return fut
        return self.pool.submit(run_step, step, out_dir)

    def wait_any(self, futures):
        finished, _ = wait(futures, return_when=FIRST_COMPLETED)
        return finished

    def result(self, fut):
        return fut.result()

    def shutdown(self):
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)


class _RayPool:
    """Steps marked "remote" as Ray tasks (on a cluster or a local Ray instance); the rest here."""

    def __init__(self, jobs: int):
        try:
            import ray
        except ImportError:
            raise RuntimeError("--executor ray needs Ray: pip install 'safenav-artifact[ray]'") from None
        self.ray = ray
        if not ray.is_initialized():
            address = os.environ.get("RAY_ADDRESS")
            # A local instance's workers see this process's import path (step modules included);
            # on a cluster the artifact is installed on every node.
            env = None if address else {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p), **numerics_state()["env"]}}
            ray.init(address=address, num_cpus=None if address else jobs, include_dashboard=False,
                     log_to_driver=False, runtime_env=env)
        self.remote = ray.remote(num_cpus=1, max_calls=1)(run_step)  # a fresh worker per step, as locally
        self.local = _LocalPool(1)

    def submit(self, step: Step, out_dir: str):
        if step.kind == "remote":
            return self.remote.remote(step, out_dir)
        return self.local.submit(step, out_dir)

    def wait_any(self, futures):
        refs = [f for f in futures if not isinstance(f, Future)]
        local = [f for f in futures if isinstance(f, Future)]
        if local:
            return local
        ready, _ = self.ray.wait(refs, num_returns=1)
        return ready

    def result(self, ref):
        return ref.result() if isinstance(ref, Future) else self.ray.get(ref)

    def shutdown(self):
        self.local.shutdown()


def _make_pool(executor: str, jobs: int):
    if executor == "local":
        return _LocalPool(jobs)
    if executor == "ray":
        return _RayPool(jobs)
    raise ValueError(f"unknown executor {executor!r}; use 'local' or 'ray'")
