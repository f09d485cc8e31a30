"""A graph of steps with cached outputs: what `artifact reproduce-all` runs.

Each step has an id, a JSON configuration, the ids it depends on and the
dotted name of the function that runs it. A step's key is the hash of its
configuration and of its dependencies' keys, so a changed configuration reruns
exactly the steps downstream of it. A finished step leaves a record
(`<out>/steps/<id>.json`: key, configuration, seeds, code version, seconds,
outputs), written atomically after its outputs; a rerun skips steps whose
record carries the current key, and an interrupted run resumes from there.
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
    """Ids of steps whose outputs this one reads."""
    kind: str = "local"
    """"remote" steps may run on a Ray cluster; "local" ones always run here."""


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


def code_version() -> str:
    """The git commit of the artifact (with "+dirty" when the tree has changes), or "unknown"."""
    here = Path(__file__).resolve()
    root = here.parents[1]
    # Only a source checkout has a commit: an installed package's folder may sit inside another repository.
    if here.parent.name != "artifact" or not (root / "pyproject.toml").is_file():
        return os.environ.get("ARTIFACT_CODE_VERSION", "unknown")
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, check=True).stdout.strip()
        return commit + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return os.environ.get("ARTIFACT_CODE_VERSION", "unknown")


ISA_FLAGS = ("avx512f", "avx512_bf16", "avx512_vnni", "amx_tile", "avx2", "fma")
"""CPU features that decide which float kernels torch and PhysX run: where they differ, results differ in rounding."""


def cpu_type() -> dict[str, Any]:
    """The CPU's model name and its vector features, as /proc/cpuinfo gives them (empty where it is absent)."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return {"model": platform.processor(), "isa": []}
    fields = dict(line.split(":", 1) for line in info.split("\n\n")[0].splitlines() if ":" in line)
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    flags = set(fields.get("flags", "").split())
    return {"model": fields.get("model name", platform.processor()), "isa": [f for f in ISA_FLAGS if f in flags]}


def machine() -> dict[str, Any]:
    """What a manifest records of the machine: its CPU type and the float-kernel pin in force beside it."""
    return {"node": platform.node(), "python": platform.python_version(), "cpus": os.cpu_count(),
            "platform": platform.platform(), "cpu": cpu_type(), "numerics": numerics_state()}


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
            for d in s.deps:
                if d not in self.steps:
                    raise ValueError(f"step {s.id} depends on unknown step {d}")
        try:  # up front: the keys and the order below recurse through the dependencies
            graphlib.TopologicalSorter({s.id: s.deps for s in steps}).prepare()
        except graphlib.CycleError as e:
            raise ValueError(f"dependency cycle: {' -> '.join(e.args[1])}") from None
        self.out = Path(out_dir)
        self.keys = self._keys()
        self.dependents = self._dependents()

    def _dependents(self) -> dict[str, int]:
        """How many steps depend on each step, directly or not."""
        below: dict[str, set[str]] = {sid: set() for sid in self.steps}
        for sid in reversed(self.order()):  # a step's dependents are all done before it is reached
            for d in self.steps[sid].deps:
                below[d] |= below[sid] | {sid}
        return {sid: len(v) for sid, v in below.items()}

    def _keys(self) -> dict[str, str]:
        keys: dict[str, str] = {}

        def key(sid: str) -> str:
            if sid not in keys:
                s = self.steps[sid]
                keys[sid] = canonical_hash({"func": s.func, "config": s.config, "deps": [key(d) for d in s.deps]})
            return keys[sid]

        for sid in self.steps:
            key(sid)
        return keys

    def record_path(self, sid: str) -> Path:
        return self.out / "steps" / f"{sid}.json"

    def record(self, sid: str) -> dict[str, Any] | None:
        p = self.record_path(sid)
        try:
            rec = json.loads(p.read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return None
        return rec if rec.get("key") == self.keys[sid] else None

    def pending(self) -> list[str]:
        return [sid for sid in self.order() if self.record(sid) is None]

    def order(self) -> list[str]:
        seen: list[str] = []

        def visit(sid: str) -> None:
            if sid in seen:
                return
            for d in self.steps[sid].deps:
                visit(d)
            seen.append(sid)

        for sid in self.steps:
            visit(sid)
        return seen

    def run(self, jobs: int = 1, executor: str = "local", progress: Callable[[str, str], None] | None = None,
            ) -> dict[str, dict]:
        """Run every step whose record is missing or stale; returns all records."""
        todo = set(self.pending())
        done = {sid for sid in self.steps if sid not in todo}
        running: dict[Future | Any, str] = {}
        pool = _make_pool(executor, jobs)
        try:
            while todo or running:
                ready = [sid for sid in self.order() if sid in todo and all(d in done for d in self.steps[sid].deps)]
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
                        outputs, seconds, machine_of_step = pool.result(fut)
                    except StepFailed:
                        raise
                    except Exception as e:
                        raise StepFailed(sid, f"{type(e).__name__}: {e}", traceback.format_exc()) from e
                    s = self.steps[sid]
                    write_json(self.record_path(sid), {
                        "id": sid, "key": self.keys[sid], "config": s.config, "deps": list(s.deps),
                        "seeds": {k: v for k, v in s.config.items() if "seed" in k},
                        "code_version": code_version(), "machine": machine_of_step, "seconds": round(seconds, 2),
                        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "outputs": outputs,
                    })
                    done.add(sid)
                    if progress:
                        progress(sid, f"done in {seconds:.1f} s")
        finally:
            pool.shutdown()
        return {sid: self.record(sid) for sid in self.steps}


def run_step(step: Step, out_dir: str) -> tuple[dict, float, dict]:
    """Run one step in this process; returns (outputs, seconds, the CPU and numerics it ran with)."""
    module, name = step.func.split(":")
    fn = getattr(importlib.import_module(module), name)
    start = time.perf_counter()
    outputs = fn(step.config, Path(out_dir)) or {}
    return outputs, time.perf_counter() - start, step_machine()


def _die_with_parent(parent: int) -> None:
    """Worker initializer: end this worker as soon as the pipeline process that started it is gone.

    Without it, a killed (SIGKILL) pipeline leaves its workers running their steps to the
    end, writing into a folder nobody owns any more. On Linux the kernel sends the worker
    SIGKILL when its parent dies (PR_SET_PDEATHSIG): immediate, and it needs neither the
    GIL nor a Python thread, so a worker deep in a torch or SAPIEN call dies at once and
    cannot write another byte. The signal fires when the parent *thread* that forked the
    worker exits; ProcessPoolExecutor starts workers from the thread that submits, which
    shuts the pool down (joining the workers) before it returns, so that thread outlives
    them. The getppid() check covers a parent that died before prctl ran, and a thread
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
    """Steps on this machine's cores: one process per step (SAPIEN scenes do not pickle)."""

    def __init__(self, jobs: int):
        self.jobs = jobs
        self.pool = ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"),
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
        self.remote = ray.remote(num_cpus=1)(run_step)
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
