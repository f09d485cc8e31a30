"""`artifact bench {env,vector,train,evaluate,verify}`: the artifact's speed goals, measured on this machine.

Each benchmark lives in safenav_artifact.benchmarks.<name> with `add_arguments(parser)`
and `run(args) -> dict`; this command prints the dict (as JSON with --json).
"""

from __future__ import annotations

import argparse
import importlib
import json

BENCHMARKS = ("env", "vector", "train", "evaluate", "verify")


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="measure speed against the artifact's goals",
                       description="Measure the speed of the environments, training, evaluation and verification "
                                   "on this machine, against the artifact's goals. Each benchmark prints its "
                                   "measurements (one JSON object with --json).")
    bsub = p.add_subparsers(dest="benchmark", metavar="BENCHMARK", required=True)
    for b in BENCHMARKS:
        mod = importlib.import_module(f"safenav_artifact.benchmarks.{b}")
        # argparse %-formats help strings: a docstring's "%" (as in "+-0.1 %") must be doubled.
        summary = (mod.__doc__ or "").strip().splitlines()[0].replace("%", "%%")
        bp = bsub.add_parser(b, help=summary, description=mod.__doc__,
                             formatter_class=argparse.RawDescriptionHelpFormatter)
        bp.add_argument("--json", action="store_true", help="print one JSON object")
        mod.add_arguments(bp)
        bp.set_defaults(func=_runner(mod))


def _runner(mod):
    def run(args: argparse.Namespace) -> int:
        result = mod.run(args)
        if args.json:
            print(json.dumps(result, sort_keys=True))
        else:
            width = max(len(k) for k in result)
            for k, v in result.items():
                print(f"{k:<{width}}  {v}")
        return 0

    return run
