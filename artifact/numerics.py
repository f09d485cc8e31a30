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
import platform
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


# -- the CPU a result was made on: which float kernels ran, beside the pin that chose them -----------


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
