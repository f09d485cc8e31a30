"""One choice of float kernels for every x86-64 CPU with AVX2, so that the same seeds give the same bits.

torch, MKL, numpy and numba each pick their float kernels by the CPU they find, so the same
computation rounds differently on another CPU type, and over a 6M-step training that rounding
grows into another run. Each library reads an environment variable that fixes its choice; they
are read when the library loads, so `pin_numerics` runs when `safenav_artifact` is imported,
before numpy or torch are (the `artifact` command imports nothing else first). Worker
processes (the pipeline's spawned workers, Ray's local workers) inherit the variables.

What each variable decides, measured (docs/numerics.md has the table):

- `MKL_CBWR=COMPATIBLE`: MKL's matrix products and vector maths (torch's `mm`, `linear`, `exp`
  go through MKL). On an AMD CPU, MKL ignores the `AVX2` and `AVX` code-path branches; only
  `COMPATIBLE` gave the same bits on AMD and on an Intel CPU with AVX2. It runs SSE2 kernels:
  the matrix products cost about 2-3 times as much.
- `ATEN_CPU_CAPABILITY=avx2`: torch's own vectorised kernels (tanh, softmax, ...): on a CPU with
  AVX-512 torch would otherwise take its AVX-512 kernels.
- `ONEDNN_MAX_CPU_ISA=AVX2`: oneDNN's JIT kernels, for the torch operations that use them.
- `NPY_DISABLE_CPU_FEATURES`: numpy's AVX-512 loops (its X86_V4 group and above).
- `NUMBA_CPU_NAME=haswell`, `NUMBA_DISABLE_INTEL_SVML=1`: the fast lidar's numba code is
  compiled for one AVX2 CPU and never with Intel's vector maths library.

Not pinned, because nothing can pin them: PhysX (compiled code of its own) and onnxruntime
(only used for ONNX actors a user hands in, and to check an export). `SAFENAV_NUMERICS=native`
leaves every library to its own choice (faster, not reproducible across CPU types).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

PIN_NAME = "x86-64-avx2-compatible-1"
"""Name of this set of settings; recorded beside the CPU in every manifest and step record."""

PIN: dict[str, str] = {
    "MKL_CBWR": "COMPATIBLE",
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "NUMBA_CPU_NAME": "haswell",
    "NUMBA_DISABLE_INTEL_SVML": "1",
}
"""The environment each library reads for its choice of kernels."""

OPT_OUT = "SAFENAV_NUMERICS"
"""Set to "native" to leave every library's own choice of kernels."""

REQUIRED_FLAGS = ("avx2", "fma")
"""The pin names the AVX2 level: a CPU without these flags runs unpinned (and says so)."""

_LIBRARIES = ("numpy", "torch", "numba")
_state: dict[str, Any] = {}


def _cpu_flags() -> set[str] | None:
    """The CPU's feature flags from /proc/cpuinfo, or None where there is no such file."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


def pin_numerics() -> dict[str, Any]:
    """Set the pin's variables in this process's environment (once); returns `numerics_state()`."""
    if _state:
        return numerics_state()
    # A library loaded before this call read the environment it started with: late only where that lacked the pin.
    inherited = all(os.environ.get(k) == v for k, v in PIN.items())
    loaded = [] if inherited else [m for m in _LIBRARIES if m in sys.modules]
    flags = _cpu_flags()
    if os.environ.get(OPT_OUT, "").lower() == "native":
        _state.update(pin=None, reason=f"{OPT_OUT}=native")
    elif flags is None or not set(REQUIRED_FLAGS) <= flags:
        _state.update(pin=None, reason="this CPU lacks " + " and ".join(REQUIRED_FLAGS) if flags is not None
                      else "no /proc/cpuinfo: not an x86-64 Linux machine")
    else:
        os.environ.update(PIN)
        # Libraries loaded before the pin chose their kernels already: the pin holds only for
        # processes started from here on (workers), and the record says so.
        _state.update(pin=PIN_NAME, reason="" if not loaded else f"set after {', '.join(loaded)} loaded")
    _state["late"] = bool(loaded) and _state["pin"] is not None
    return numerics_state()


def numerics_state() -> dict[str, Any]:
    """What a manifest records: the pin's name (None when unpinned), why not, and the variables in force."""
    if not _state:
        return {"pin": None, "reason": "not pinned in this process", "env": _env()}
    state = {"pin": _state["pin"], "env": _env()}
    if _state["reason"]:
        state["reason"] = _state["reason"]
    if _state.get("late"):
        state["late"] = True
    return state


def _env() -> dict[str, str]:
    return {k: os.environ[k] for k in PIN if k in os.environ}


def is_pinned(state: dict[str, Any] | None) -> bool:
    """Whether a recorded numerics state is the current pin, in force from the start of its process."""
    return bool(state) and state.get("pin") == PIN_NAME and not state.get("late") \
        and all(state.get("env", {}).get(k) == v for k, v in PIN.items())
