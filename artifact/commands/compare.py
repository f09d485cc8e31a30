"""`artifact compare REFERENCE CANDIDATE`: do two results folders of one profile hold the same results?

Every weight, episode table, verification result, table and figure of the
reference is set beside the candidate's: byte-identical, equal (the content, once
the paths and times that files record are left out; numbers within the stated
tolerance), or different, with the file, row or key, column and both values.
Figures are compared by bytes and reported, they do not fail the comparison.
Not compared: steps/ and manifest.json (times, machine, code version).

Same seeds give the same bits on the same CPU type. Where the folders were made
on different CPU types (each manifest records its CPU's model and vector
features), or the reference records none, floats round differently: the run is
REPRODUCED IN ITS TABLES when every table matches, its differing weights and
episodes listed. --exact asks for every file on any CPU.

Exit codes: 0 reproduced (every file matches, or on another CPU type every
table), 1 a table differs beyond the tolerance or a file is missing (on the
reference's CPU type, or with --exact: any weight, episode or number), 2 bad
input (a folder that is missing or is not a results folder of `artifact
reproduce-all`, or folders of two profiles).
"""

from __future__ import annotations

import argparse
import json

from safenav_artifact.errors import EXIT_FAILED, BadInput


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="compare two results folders: weights, episodes, numbers, tables, figures",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("reference", help="the results folder to compare with, e.g. results/quick")
    p.add_argument("candidate", help="the results folder to check, e.g. runs/reproduce/quick")
    p.add_argument("--rtol", type=float, default=1e-9, help="relative tolerance for numbers (default: 1e-9)")
    p.add_argument("--atol", type=float, default=1e-12, help="absolute tolerance for numbers (default: 1e-12)")
    p.add_argument("--all", action="store_true", help="list every file that is not byte-identical")
    p.add_argument("--exact", action="store_true",
                   help="reproduced only when every file matches, also on another CPU type (default: there, "
                        "matching tables suffice)")
    p.add_argument("--json", action="store_true", help="print the whole comparison as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from safenav_artifact.compare import Tolerance, compare_folders, format_comparison

    for name in ("rtol", "atol"):
        value = getattr(args, name)
        if not value >= 0:  # also refuses NaN
            raise BadInput(f"--{name} must be a number >= 0, got {value}")
    cmp = compare_folders(args.reference, args.candidate, Tolerance(rtol=args.rtol, atol=args.atol), exact=args.exact)
    if args.json:
        print(json.dumps(cmp.as_dict(), sort_keys=True))
    else:
        print(format_comparison(cmp, listed=10**9 if args.all else 10))
    return 0 if cmp.ok else EXIT_FAILED
