"""The phase clock of the `--phases` profiles: wall and CPU milliseconds of each phase of a run.

A phase is a function, timed by wrapping it in place (`Clock.wrap`), or a block of code
(`with clock.phase(name)`). Phases nest as they run: each reports its own time, without the
time of the phases that ran inside it, so the phases of a run add up to the run's total
whichever function calls which. The clock counts CPU time of the calling thread
(`time.thread_time`), which a loaded machine inflates far less than wall clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

_MISSING = object()


class Clock:
    """Accumulates wall and CPU (this thread) milliseconds per phase, each phase without its children."""

    def __init__(self) -> None:
        self.wall: dict[str, float] = {}
        self.cpu: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._inner: list[list[float]] = []  # per running phase: [wall s, cpu s] of the phases inside it
        self._patched: list[tuple[Any, str, Any]] = []

    def timed(self, fn: Callable, phase: str) -> Callable:
        """`fn` with each call counted as `phase`; what it returns and raises is unchanged."""
        enter, leave = self._enter, self._leave

        def timed(*a, **kw):
            start = enter()
            try:
                return fn(*a, **kw)
            finally:
                leave(phase, start)

        return timed

    def wrap(self, obj: Any, name: str, phase: str) -> None:
        """Replace `obj.name` (a function of a module, class or instance) by its timed version, until `restore`."""
        self._patched.append((obj, name, vars(obj).get(name, _MISSING) if hasattr(obj, "__dict__") else _MISSING))
        setattr(obj, name, self.timed(getattr(obj, name), phase))

    def restore(self) -> None:
        """Put back everything `wrap` replaced, last first."""
        while self._patched:
            obj, name, old = self._patched.pop()
            if old is _MISSING:
                delattr(obj, name)  # it was inherited (or bound from the class): drop the instance's copy
            else:
                setattr(obj, name, old)

    @contextmanager
    def phase(self, name: str) -> Iterator[None]:
        """Count the block's time, less that of the timed phases inside it, as `name`."""
        start = self._enter()
        try:
            yield
        finally:
            self._leave(name, start)

    def _enter(self) -> tuple[float, float]:
        self._inner.append([0.0, 0.0])
        return time.perf_counter(), time.thread_time()

    def _leave(self, phase: str, start: tuple[float, float]) -> None:
        wall, cpu = time.perf_counter() - start[0], time.thread_time() - start[1]
        inner = self._inner.pop()
        self.wall[phase] = self.wall.get(phase, 0.0) + 1000 * (wall - inner[0])
        self.cpu[phase] = self.cpu.get(phase, 0.0) + 1000 * (cpu - inner[1])
        self.calls[phase] = self.calls.get(phase, 0) + 1
        if self._inner:
            self._inner[-1][0] += wall
            self._inner[-1][1] += cpu

    def rows(self, per: float, digits: int = 1) -> dict[str, dict[str, float]]:
        """{phase: {"wall_ms", "cpu_ms"}}, each divided by `per` (batches, thousands of steps, episodes)."""
        return {ph: {"wall_ms": round(self.wall[ph] / per, digits), "cpu_ms": round(self.cpu[ph] / per, digits)}
                for ph in sorted(self.wall)}
