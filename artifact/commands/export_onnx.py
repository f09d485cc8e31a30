"""`artifact export-onnx CHECKPOINT OUT.onnx`: the actor as ONNX (logits out), checked with onnxruntime."""

from __future__ import annotations

import argparse
import json
import sys

from safenav_artifact.errors import EXIT_FAILED, BadInput


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="export a checkpoint's actor to ONNX", description=__doc__)
    p.add_argument("checkpoint", help="a training checkpoint (.pt), or authors:e2e, authors:tol, authors:ft")
    p.add_argument("out", help="ONNX file to write")
    p.add_argument("--tol", type=float, default=1e-5, help="largest allowed |onnx - torch| logit difference")
    p.add_argument("--json", action="store_true", help="print the check as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from safenav_recipes.export_onnx import ExportMismatch, export_onnx
    from safenav_recipes.run_lock import check_out_file

    if not args.tol > 0:
        raise BadInput(f"--tol must be > 0, got {args.tol}")
    try:
        check_out_file(args.out, "OUT")
        result = export_onnx(args.checkpoint, args.out, tol=args.tol)
    except ExportMismatch as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_FAILED
    if args.json:
        print(json.dumps(result, sort_keys=True))
    else:
        print(f"wrote {result['onnx']} ({result['inputs']} inputs -> {result['outputs']} logits); "
              f"max |onnx - torch| = {result['max_abs_diff']:.2e} on {result['samples']} observations")
    return 0
