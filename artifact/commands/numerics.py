"""`artifact numerics`: the float-kernel pin in force, and a fingerprint to compare machines by.

Every `artifact` process pins the kernels of MKL, torch, oneDNN, numpy and numba to one
choice for x86-64 CPUs with AVX2 (`safenav_artifact.numerics`; docs/numerics.md) before they
load, so the same seeds give the same bits across CPU types for everything those libraries
compute. PhysX's contact solver uses the CPU's approximate reciprocal instructions, whose
bits differ between CPU designs: nothing can pin those, and a run with contacts (every
training) can round differently on another CPU design. `--probe` hashes each library's part
of the work on fixed inputs; two machines whose fingerprints agree compute the same bits.

`SAFENAV_NUMERICS=native` turns the pin off (each library's fastest kernels for this CPU).
Exit codes: 0, or 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import json


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="the float-kernel pin in force, and a fingerprint of the kernels (--probe)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--probe", action="store_true", help="also hash each library's kernels on fixed inputs")
    p.add_argument("--no-world", action="store_true", help="with --probe: only torch and numpy (no SAPIEN: fast, and runs under an emulator)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from safenav_artifact.numerics import numerics_state
    from safenav_artifact.pipeline import cpu_type

    result = {"cpu": cpu_type(), "numerics": numerics_state()}
    if args.probe:
        from safenav_artifact.numerics_probe import probe

        result["probe"] = probe(world=not args.no_world)
    if args.json:
        print(json.dumps(result, sort_keys=True))
        return 0
    cpu, num = result["cpu"], result["numerics"]
    print(f"cpu       {cpu['model']} ({' '.join(cpu['isa']) or 'no AVX'})")
    print(f"pin       {num['pin'] or 'none'}" + (f" ({num['reason']})" if num.get("reason") else ""))
    for k, v in num["env"].items():
        print(f"  {k}={v}")
    for k, v in result.get("probe", {}).items():
        print(f"{k:<18}{v}")
    return 0
