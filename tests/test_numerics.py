"""The float-kernel pin: set in every artifact process before the libraries load, recorded with every step,
and giving the same bits for torch's and numpy's kernels on another x86-64 CPU design (an emulated Intel CPU)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from safenav_artifact.numerics import PIN, PIN_NAME, REQUIRED_FLAGS, _cpu_flags, is_pinned
from safenav_artifact.pipeline import Pipeline, Step

AVX2 = set(REQUIRED_FLAGS) <= (_cpu_flags() or set())
needs_avx2 = pytest.mark.skipif(not AVX2, reason="the pin names the AVX2 level; this CPU lacks it")


def _numerics(*args, env=None, prefix=()):
    env = {**os.environ, **(env or {})}
    for k in PIN:  # the child must choose for itself, not inherit this process's pin
        env.pop(k, None)
    out = subprocess.run([*prefix, sys.executable, "-m", "safenav_artifact.cli", "numerics", "--json", *args],
                         env=env, capture_output=True, text=True, check=True, timeout=900)
    return json.loads(out.stdout)


@needs_avx2
def test_every_artifact_process_pins_the_kernels_before_they_load():
    state = _numerics()["numerics"]
    assert state == {"pin": PIN_NAME, "env": PIN}
    assert is_pinned(state)


@needs_avx2
def test_the_pin_reaches_mkl_and_can_be_turned_off():
    pinned = _numerics("--probe", "--no-world")
    native = _numerics("--probe", "--no-world", env={"SAFENAV_NUMERICS": "native"})
    assert native["numerics"]["pin"] is None and native["numerics"]["env"] == {}
    assert not is_pinned(native["numerics"])
    # MKL's COMPATIBLE path sums a 64-deep product in another order than its native kernels.
    assert pinned["probe"]["torch_mm_64"] != native["probe"]["torch_mm_64"]
    assert pinned["probe"]["numpy_trig"] == native["probe"]["numpy_trig"]  # no AVX-512 here to switch off


def test_every_step_record_names_its_cpu_and_numerics(tmp_path):
    records = Pipeline([Step("n/a", "pipeline_steps:make_number", {"value": 1})], tmp_path).run(jobs=1)
    machine = records["n/a"]["machine"]
    assert machine["cpu"]["model"] and "numerics" in machine
    if Path("/proc/cpuinfo").exists():  # the design tells apart CPUs sold under one model name
        assert {"vendor", "family", "model"} <= set(machine["cpu"]["design"])
    assert machine["numerics"]["pin"] == (PIN_NAME if AVX2 else None)


@needs_avx2
@pytest.mark.skipif(shutil.which("qemu-x86_64") is None, reason="needs qemu-user (apt-get install qemu-user)")
def test_the_pinned_kernels_give_the_same_bits_on_an_emulated_intel_cpu():
    """QEMU runs this machine's binaries as an Intel Haswell (vendor, CPUID and AVX2 as that CPU reports
    them), so MKL and torch choose their code paths as they would there. Its arithmetic is exact IEEE, as
    the hardware's is for these kernels."""
    native = _numerics("--probe", "--no-world")["probe"]
    intel = _numerics("--probe", "--no-world", prefix=("qemu-x86_64", "-cpu", "Haswell-v4"))["probe"]
    assert intel == native


@needs_avx2
def test_compare_names_the_kernels_that_differ_from_another_machine(tmp_path):
    here = _numerics("--probe", "--no-world")
    there = json.loads(json.dumps(here))
    (tmp_path / "same.json").write_text(json.dumps(there))
    there["probe"]["torch_mm_6"] = "0" * 16
    (tmp_path / "other.json").write_text(json.dumps(there))
    run = [sys.executable, "-m", "safenav_artifact.cli", "numerics", "--no-world", "--compare"]
    same = subprocess.run([*run, str(tmp_path / "same.json")], capture_output=True, text=True, timeout=300)
    assert same.returncode == 0 and "every pinned kernel agrees" in same.stdout
    other = subprocess.run([*run, str(tmp_path / "other.json")], capture_output=True, text=True, timeout=300)
    assert other.returncode == 1 and "torch_mm_6" in other.stdout and "DIFFERS" in other.stdout


@needs_avx2
@pytest.mark.parametrize("fingerprint", sorted((Path(__file__).resolve().parents[1] / "docs" / "numerics-probes")
                                               .glob("*.json")), ids=lambda p: p.stem)
def test_the_pinned_kernels_give_the_bits_recorded_on_another_cpu_design(fingerprint):
    """`artifact numerics --probe` as recorded on real CPUs of other designs (docs/numerics-probes/): under the
    pin every kernel it decides gives the same bits here, whatever this CPU is."""
    from safenav_artifact.numerics_probe import KERNEL_KEYS

    there = json.loads(fingerprint.read_text())
    here = _numerics("--probe")["probe"]  # with the world: the numba lidar is a pinned kernel too
    assert {k: here[k] for k in KERNEL_KEYS} == {k: there["probe"][k] for k in KERNEL_KEYS}

