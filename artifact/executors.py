"""Where a pipeline's steps run: a fresh local process per step, or Ray tasks.

Each step runs in a process of its own (SAPIEN scenes do not pickle, and a fresh process imports the code
as it is when the step starts); a worker dies with the pipeline process that started it.
"""

from __future__ import annotations

import ctypes
import importlib
import os
import signal
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path
from typing import TYPE_CHECKING

from .code_version import code_version
from .numerics import numerics_state, step_machine

if TYPE_CHECKING:
    from .pipeline import Step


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


def make_pool(executor: str, jobs: int):
    if executor == "local":
        return _LocalPool(jobs)
    if executor == "ray":
        return _RayPool(jobs)
    raise ValueError(f"unknown executor {executor!r}; use 'local' or 'ray'")
