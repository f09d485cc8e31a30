"""`artifact numerics`: the float-kernel pin in force, and a fingerprint to compare machines by.

Every `artifact` process pins the kernels of MKL, torch, oneDNN, numpy and numba to one
choice for x86-64 CPUs with AVX2 (`safenav_artifact.numerics`; docs/numerics.md) before they
load, so the same seeds give the same bits across CPU types for everything those libraries
compute. PhysX's contact solver uses the CPU's approximate reciprocal instructions, whose
bits differ between CPU designs: nothing can pin those, and a run with contacts (every
training) can round differently on another CPU design. `--probe` hashes each library's part
of the work on fixed inputs; two machines whose fingerprints agree compute the same bits.

`--compare FILE.json` sets this machine's fingerprint beside another machine's (the output of
`artifact numerics --probe --json` there) and names the entries that differ.

`SAFENAV_NUMERICS=native` turns the pin off (each library's fastest kernels for this CPU).
Exit codes: 0; 1 when --compare finds a pinned entry (torch, numpy, numba) that differs; 2 for
bad arguments or an unreadable fingerprint file.
"""

from __future__ import annotations

import argparse
import json


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="the float-kernel pin in force, and a fingerprint of the kernels (--probe)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--probe", action="store_true", help="also hash each library's kernels on fixed inputs")
    p.add_argument("--no-world", action="store_true", help="with --probe: only torch and numpy (no SAPIEN: fast, and runs under an emulator)")
    p.add_argument("--compare", metavar="FILE.json", help="another machine's `--probe --json` output to compare with")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from safenav_artifact.numerics import cpu_name, cpu_type, numerics_state

    other = _read_fingerprint(args.compare) if args.compare else None
    result = {"cpu": cpu_type(), "numerics": numerics_state()}
    if args.probe or other is not None:
        from safenav_artifact.numerics_probe import probe

        result["probe"] = probe(world=not args.no_world)
    differ: list[str] = []
    if other is not None:
        from safenav_artifact.numerics_probe import KERNEL_KEYS

        shared = [k for k in result["probe"] if k in other["probe"]]
        result["differ"] = [k for k in shared if result["probe"][k] != other["probe"][k]]
        differ = [k for k in result["differ"] if k in KERNEL_KEYS]
    if args.json:
        print(json.dumps(result, sort_keys=True))
        return 1 if differ else 0
    cpu, num = result["cpu"], result["numerics"]
    print(f"cpu       {cpu_name(cpu)}")
    print(f"pin       {num['pin'] or 'none'}" + (f" ({num['reason']})" if num.get("reason") else ""))
    for k, v in num["env"].items():
        print(f"  {k}={v}")
    for k, v in result.get("probe", {}).items():
        mark = "" if other is None or k not in other["probe"] else (
            "  same" if other["probe"][k] == v else f"  DIFFERS (there {other['probe'][k]})")
        print(f"{k:<18}{v}{mark}")
    if other is not None:
        print(f"compared with {args.compare} ({cpu_name(other.get('cpu'))}): "
              + (f"{len(differ)} pinned kernel(s) differ" if differ else "every pinned kernel agrees"))
    return 1 if differ else 0


def _read_fingerprint(path: str) -> dict:
    """Another machine's `artifact numerics --probe --json` output."""
    from pathlib import Path

    from safenav_artifact.errors import BadInput

    try:
        doc = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise BadInput(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise BadInput(f"{path}: not the JSON of `artifact numerics --probe --json` ({e})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("probe"), dict):
        raise BadInput(f"{path}: has no \"probe\" object; make it with `artifact numerics --probe --json`")
    return doc
